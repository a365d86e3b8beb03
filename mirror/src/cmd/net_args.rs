//! The network arguments shared by the subcommands that open a Zenoh session.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use meshtwin_mirror::net::{Credentials, Mode, NetConfig, TlsFiles};

/// The Zenoh mode of a studio's session.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ModeArg {
    /// Talk to other peers directly; nothing else has to run.
    Peer,
    /// Go through the router given with --connect.
    Client,
    /// Route for the others.
    Router,
}

/// How the studio's Zenoh session is set up.
#[derive(Args, Debug, Clone)]
pub struct NetArgs {
    /// Zenoh mode [default: the --zenoh-config file's mode, or peer].
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a peer or router to connect to, e.g. tcp/studio-a.example.org:7447
    /// (repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Discover peers on the local network by UDP multicast.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// A Zenoh configuration file (JSON5) for TLS, authentication and access control; the
    /// flags above override it where given (multicast scouting: always, off unless asked).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// TLS: the certificate authority (PEM) every studio's certificate chains to. With
    /// --tls-cert and --tls-key: `tls/...` endpoints use mutual TLS.
    #[arg(long, value_name = "FILE", requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// TLS: this studio's certificate (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_ca")]
    pub tls_cert: Option<PathBuf>,
    /// TLS: this studio's private key (PEM).
    #[arg(long, value_name = "FILE", requires = "tls_ca")]
    pub tls_key: Option<PathBuf>,
    /// The Zenoh login to present when connecting; the password is read from the
    /// MESHTWIN_ZENOH_PASSWORD environment variable (never from the command line).
    #[arg(long, value_name = "USER")]
    pub zenoh_user: Option<String>,
    /// A `user:password` file (one a line) that logins to this studio's listeners are
    /// checked against.
    #[arg(long, value_name = "FILE")]
    pub users_file: Option<PathBuf>,
}

/// The environment variable the password of --zenoh-user is read from.
pub const PASSWORD_VAR: &str = "MESHTWIN_ZENOH_PASSWORD";

impl NetArgs {
    /// The library's network configuration.
    pub fn config(&self) -> NetConfig {
        NetConfig {
            mode: self.mode.map(|m| match m {
                ModeArg::Peer => Mode::Peer,
                ModeArg::Client => Mode::Client,
                ModeArg::Router => Mode::Router,
            }),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            multicast_scouting: self.multicast_scouting,
            file: self.zenoh_config.clone(),
            tls: match (&self.tls_ca, &self.tls_cert, &self.tls_key) {
                (Some(ca), Some(cert), Some(key)) => Some(TlsFiles {
                    root_ca: ca.clone(),
                    certificate: cert.clone(),
                    private_key: key.clone(),
                }),
                _ => None,
            },
            // A missing password is left empty: the library refuses the login with a clear
            // error when the session opens.
            credentials: self.zenoh_user.as_ref().map(|user| Credentials {
                user: user.clone(),
                password: std::env::var(PASSWORD_VAR).unwrap_or_default(),
            }),
            users_file: self.users_file.clone(),
        }
    }
}
