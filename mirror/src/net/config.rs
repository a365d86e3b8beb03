//! How a studio's Zenoh session is set up: its mode, the endpoints it listens on and
//! connects to, scouting, and (for a secured mirror) TLS files and logins.

use std::path::PathBuf;
use std::str::FromStr;

use zenoh::config::EndPoint;

use crate::error::{MirrorError, Result};

/// The Zenoh mode of a studio's session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Mode {
    /// A peer: talks to other peers directly (and to routers it connects to); nothing else
    /// has to run.
    #[default]
    Peer,
    /// A client: everything goes through the router it connects to.
    Client,
    /// A router: routes for clients and peers (a studio can be the others' router).
    Router,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// A studio's network configuration.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NetConfig {
    /// The session's mode; `None`: the configuration file's mode, or peer without a file.
    pub mode: Option<Mode>,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`. Empty: Zenoh's default for the
    /// mode (for a peer, a random TCP port on every interface).
    pub listen: Vec<String>,
    /// Endpoints of peers or routers to connect to, e.g. `tcp/studio-a.example.org:7447`.
    pub connect: Vec<String>,
    /// Whether to discover peers by UDP multicast on the local network (off by default:
    /// studios connect to each other explicitly).
    pub multicast_scouting: bool,
    /// A Zenoh configuration file (JSON5) to start from, for what the fields here do not
    /// cover (access control, timeouts); the fields here override it where set.
    pub file: Option<PathBuf>,
    /// TLS for `tls/...` endpoints, listening and connecting, with client certificates
    /// (mutual TLS) required and presented.
    pub tls: Option<TlsFiles>,
    /// The login this session presents when it connects (Zenoh user/password authentication).
    pub credentials: Option<Credentials>,
    /// A `user:password` file, one a line, that logins to this session's listeners are checked
    /// against: with it, a session that presents no valid login is refused.
    pub users_file: Option<PathBuf>,
}

/// The PEM files of a studio's TLS identity.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate authority that signs every studio's certificate: the peer's
    /// certificate must chain to it, in both directions.
    pub root_ca: PathBuf,
    /// The studio's certificate; its common name is what access-control subjects match
    /// (`cert_common_names`), and a listener's must name the host its peers connect to.
    pub certificate: PathBuf,
    /// The studio's private key (PKCS#8, RSA or EC PEM).
    pub private_key: PathBuf,
}

/// A Zenoh login (user/password authentication).
#[derive(Clone, PartialEq, Eq)]
pub struct Credentials {
    /// The user name; what access-control subjects match (`usernames`).
    pub user: String,
    /// The password.
    pub password: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials")
            .field("user", &self.user)
            .field("password", &"<hidden>")
            .finish()
    }
}

/// A path as a JSON string, or a clear error if it is not UTF-8.
fn path_json(what: &str, path: &std::path::Path) -> Result<String> {
    let s = path.to_str().ok_or_else(|| {
        MirrorError::Config(format!("{what} {} is not a UTF-8 path", path.display()))
    })?;
    serde_json::to_string(s).map_err(|e| MirrorError::Config(e.to_string()))
}

/// Checks that a file the configuration names can be read, naming it if not: it opens, and
/// it is not a directory (which opens as well, and fails only when Zenoh reads it).
fn check_readable(what: &str, path: &std::path::Path) -> Result<()> {
    let error =
        |e: &dyn std::fmt::Display| MirrorError::Config(format!("{what} {}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(|e| error(&e))?;
    match file.metadata() {
        Ok(m) if m.is_dir() => Err(error(&"is a directory, not a file")),
        Ok(_) => Ok(()),
        Err(e) => Err(error(&e)),
    }
}

impl NetConfig {
    /// A peer listening on `tcp/127.0.0.1:<port>` and connecting to the given loopback ports,
    /// with multicast scouting off: for tests and the in-process demo.
    pub fn loopback(listen_port: Option<u16>, connect_ports: &[u16]) -> Self {
        NetConfig {
            listen: listen_port
                .map(|p| vec![format!("tcp/127.0.0.1:{p}")])
                .unwrap_or_default(),
            connect: connect_ports
                .iter()
                .map(|p| format!("tcp/127.0.0.1:{p}"))
                .collect(),
            ..Default::default()
        }
    }

    /// The Zenoh configuration, every endpoint checked.
    pub fn to_zenoh(&self) -> Result<zenoh::Config> {
        let mut config = match &self.file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| {
                MirrorError::Config(format!("zenoh configuration {}: {e}", path.display()))
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &str, value: String| {
            config
                .insert_json5(key, &value)
                .map_err(|e| MirrorError::Config(format!("{key} = {value}: {e}")))
        };
        match (self.mode, &self.file) {
            (Some(mode), _) => set(&mut config, "mode", format!("{:?}", mode.name()))?,
            (None, None) => set(&mut config, "mode", format!("{:?}", Mode::Peer.name()))?,
            (None, Some(_)) => {}
        }
        for (what, list) in [("listen", &self.listen), ("connect", &self.connect)] {
            for e in list {
                EndPoint::from_str(e).map_err(|err| {
                    MirrorError::Config(format!("{what} endpoint {e:?} is not valid: {err}"))
                })?;
            }
            if !list.is_empty() {
                let json =
                    serde_json::to_string(list).map_err(|e| MirrorError::Config(e.to_string()))?;
                set(&mut config, &format!("{what}/endpoints"), json)?;
            }
        }
        set(
            &mut config,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        if let Some(tls) = &self.tls {
            let tls_key = "transport/link/tls";
            for (what, path, keys) in [
                ("TLS root CA", &tls.root_ca, &["root_ca_certificate"][..]),
                (
                    "TLS certificate",
                    &tls.certificate,
                    &["listen_certificate", "connect_certificate"][..],
                ),
                (
                    "TLS private key",
                    &tls.private_key,
                    &["listen_private_key", "connect_private_key"][..],
                ),
            ] {
                check_readable(what, path)?;
                let json = path_json(what, path)?;
                for k in keys {
                    set(&mut config, &format!("{tls_key}/{k}"), json.clone())?;
                }
            }
            set(
                &mut config,
                &format!("{tls_key}/enable_mtls"),
                "true".into(),
            )?;
        }
        if self.credentials.is_some() || self.users_file.is_some() {
            // The user/password block is set whole: Zenoh refuses a user without a password,
            // so the two cannot be set one after the other.
            let key = "transport/auth/usrpwd";
            let mut usrpwd = match config.get_json(key) {
                Ok(json) => {
                    serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(&json)
                        .unwrap_or_default()
                }
                Err(_) => serde_json::Map::new(),
            };
            if let Some(c) = &self.credentials {
                if c.user.is_empty() || c.password.is_empty() {
                    return Err(MirrorError::Config(
                        "a login needs a non-empty user and password (the CLI reads the password from MESHTWIN_ZENOH_PASSWORD)".into(),
                    ));
                }
                usrpwd.insert("user".into(), c.user.clone().into());
                usrpwd.insert("password".into(), c.password.clone().into());
            }
            if let Some(path) = &self.users_file {
                check_readable("users file", path)?;
                let s = path.to_str().ok_or_else(|| {
                    MirrorError::Config(format!(
                        "users file {} is not a UTF-8 path",
                        path.display()
                    ))
                })?;
                usrpwd.insert("dictionary_file".into(), s.into());
            }
            let json = serde_json::Value::Object(usrpwd).to_string();
            // Not through `set`: its error would print the password.
            config
                .insert_json5(key, &json)
                .map_err(|e| MirrorError::Config(format!("{key}: {e}")))?;
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked_and_named() {
        let c = NetConfig {
            connect: vec!["tcp/127.0.0.1:7447".into(), "nonsense".into()],
            ..Default::default()
        };
        let err = c.to_zenoh().unwrap_err().to_string();
        assert!(err.contains("connect endpoint \"nonsense\""), "{err}");
        NetConfig::loopback(Some(7447), &[7448]).to_zenoh().unwrap();
    }

    #[test]
    fn tls_files_and_a_users_file_that_are_directories_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let pem = dir.path().join("a.pem");
        std::fs::write(&pem, "not checked here").unwrap();
        let with = |root_ca: &std::path::Path, users: Option<&std::path::Path>| NetConfig {
            tls: Some(TlsFiles {
                root_ca: root_ca.into(),
                certificate: pem.clone(),
                private_key: pem.clone(),
            }),
            users_file: users.map(Into::into),
            ..Default::default()
        };
        let err = with(dir.path(), None).to_zenoh().unwrap_err().to_string();
        assert!(
            err.contains("TLS root CA") && err.contains("is a directory"),
            "{err}"
        );
        let err = with(&pem, Some(dir.path()))
            .to_zenoh()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("users file") && err.contains("is a directory"),
            "{err}"
        );
        with(&pem, Some(&pem)).to_zenoh().unwrap();
    }

    #[test]
    fn a_missing_config_file_is_named() {
        let c = NetConfig {
            file: Some("/nonexistent/zenoh.json5".into()),
            ..Default::default()
        };
        let err = c.to_zenoh().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/zenoh.json5"), "{err}");
    }

    #[test]
    fn the_mode_is_the_files_unless_given() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("router.json5");
        std::fs::write(&file, r#"{ mode: "router" }"#).unwrap();
        let mode = |c: &NetConfig| c.to_zenoh().unwrap().get_json("mode").unwrap();
        let mut c = NetConfig {
            file: Some(file),
            ..Default::default()
        };
        assert_eq!(mode(&c), r#""router""#);
        c.mode = Some(Mode::Client);
        assert_eq!(mode(&c), r#""client""#);
        assert_eq!(mode(&NetConfig::default()), r#""peer""#);
    }

    fn tls_in(dir: &std::path::Path) -> TlsFiles {
        let f = |name: &str| {
            let p = dir.join(name);
            std::fs::write(&p, "not read here").unwrap();
            p
        };
        TlsFiles {
            root_ca: f("ca.pem"),
            certificate: f("studio.pem"),
            private_key: f("studio.key"),
        }
    }

    #[test]
    fn tls_files_go_to_both_roles_with_mutual_tls() {
        let dir = tempfile::tempdir().unwrap();
        let tls = tls_in(dir.path());
        let c = NetConfig {
            listen: vec!["tls/127.0.0.1:7447".into()],
            tls: Some(tls.clone()),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap();
        let get = |k: &str| c.get_json(&format!("transport/link/tls/{k}")).unwrap();
        let q = |p: &std::path::Path| serde_json::to_string(p.to_str().unwrap()).unwrap();
        assert_eq!(get("root_ca_certificate"), q(&tls.root_ca));
        assert_eq!(get("listen_certificate"), q(&tls.certificate));
        assert_eq!(get("connect_certificate"), q(&tls.certificate));
        assert_eq!(get("listen_private_key"), q(&tls.private_key));
        assert_eq!(get("connect_private_key"), q(&tls.private_key));
        assert_eq!(get("enable_mtls"), "true");
    }

    #[test]
    fn a_missing_tls_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut tls = tls_in(dir.path());
        tls.private_key = dir.path().join("absent.key");
        let err = NetConfig {
            tls: Some(tls),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("TLS private key") && err.contains("absent.key"),
            "{err}"
        );
    }

    #[test]
    fn logins_are_set_whole_and_never_printed() {
        let dir = tempfile::tempdir().unwrap();
        let users = dir.path().join("users.txt");
        std::fs::write(&users, "studio-b:secret-b\n").unwrap();
        let creds = Credentials {
            user: "studio-a".into(),
            password: "secret-a".into(),
        };
        assert!(!format!("{creds:?}").contains("secret-a"));
        let c = NetConfig {
            credentials: Some(creds),
            users_file: Some(users.clone()),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap();
        let get = |k: &str| c.get_json(&format!("transport/auth/usrpwd/{k}")).unwrap();
        assert_eq!(get("user"), "\"studio-a\"");
        assert_eq!(get("password"), "\"secret-a\"");
        assert_eq!(
            get("dictionary_file"),
            serde_json::to_string(users.to_str().unwrap()).unwrap()
        );
        // A login from a file is kept when only the users file is added, and the other way.
        let file = dir.path().join("zenoh.json5");
        std::fs::write(
            &file,
            r#"{ transport: { auth: { usrpwd: { user: "u", password: "p" } } } }"#,
        )
        .unwrap();
        let c = NetConfig {
            file: Some(file),
            users_file: Some(users),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap();
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "\"u\"");
        let err = NetConfig {
            credentials: Some(Credentials {
                user: "studio-a".into(),
                password: String::new(),
            }),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap_err()
        .to_string();
        assert!(err.contains("non-empty"), "{err}");
        let err = NetConfig {
            users_file: Some(dir.path().join("nobody.txt")),
            ..Default::default()
        }
        .to_zenoh()
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("users file") && err.contains("nobody.txt"),
            "{err}"
        );
    }
}
