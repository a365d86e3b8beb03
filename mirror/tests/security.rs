//! The secured mirror on loopback (issue 8): studio A's router with mutual TLS, logins and the
//! access-control list of `mirror/security/studio-a.json5`; studio B a client with
//! `mirror/security/studio-b.json5`; a CA, certificates and logins made here at test time.
//!
//! Studio C has a certificate from the same CA and a valid login, but the ACL does not list
//! it: it must neither read A's stream nor publish under A's prefix. The same scenario with the
//! ACL turned off is the control: there C gets through. Sessions that fail TLS or the login
//! must not connect at all; the same builders with the right values do.
#![cfg(feature = "zenoh")]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use meshtwin::Scene;
use meshtwin::generate::wall;
use meshtwin_mirror::net::{
    self, Credentials, LocalStudio, Mode, NetConfig, Presence, RemoteStudio, StudioKey, TlsFiles,
};
use meshtwin_mirror::studio::{FrameSource, Sculptor};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use tempfile::TempDir;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// How long anything that should arrive may take.
const WAIT: Duration = Duration::from_secs(10);
/// How long we listen for something that must not arrive.
const QUIET: Duration = Duration::from_millis(1500);
/// Frames studio A publishes in the scenario.
const FRAMES: usize = 10;
/// Marker puts each party sends.
const MARKS: usize = 3;

/// A throwaway certificate authority, per-studio certificates and logins, in a temp dir.
struct Pki {
    dir: TempDir,
}

/// A certificate (CN `name`, valid for `localhost` and `127.0.0.1`) signed by `issuer`,
/// written as `<stem>.pem` / `<stem>.key`.
fn issue(dir: &Path, stem: &str, name: &str, issuer: &Issuer<'_, KeyPair>) {
    let key = KeyPair::generate().unwrap();
    let mut p =
        CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()]).unwrap();
    p.distinguished_name.push(DnType::CommonName, name);
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![
        ExtendedKeyUsagePurpose::ServerAuth,
        ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let cert = p.signed_by(&key, issuer).unwrap();
    std::fs::write(dir.join(format!("{stem}.pem")), cert.pem()).unwrap();
    std::fs::write(dir.join(format!("{stem}.key")), key.serialize_pem()).unwrap();
}

/// A CA written as `<stem>.pem`, and its issuer.
fn ca(dir: &Path, stem: &str, name: &str) -> Issuer<'static, KeyPair> {
    let key = KeyPair::generate().unwrap();
    let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name.push(DnType::CommonName, name);
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let cert = p.self_signed(&key).unwrap();
    std::fs::write(dir.join(format!("{stem}.pem")), cert.pem()).unwrap();
    Issuer::new(p, key)
}

impl Pki {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let mirror = ca(d, "ca", "meshtwin test CA");
        for s in ["studio-a", "studio-b", "studio-c"] {
            issue(d, s, s, &mirror);
        }
        // A certificate that claims to be studio B, from a CA nobody trusts.
        let rogue = ca(d, "rogue-ca", "rogue CA");
        issue(d, "rogue-b", "studio-b", &rogue);
        std::fs::write(
            d.join("users.txt"),
            "studio-a:pw-a-7f3e\nstudio-b:pw-b-91c2\nstudio-c:pw-c-44d0\n",
        )
        .unwrap();
        Pki { dir }
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// The TLS files of `stem`, trusting the mirror's CA.
    fn tls(&self, stem: &str) -> TlsFiles {
        TlsFiles {
            root_ca: self.path("ca.pem"),
            certificate: self.path(&format!("{stem}.pem")),
            private_key: self.path(&format!("{stem}.key")),
        }
    }
}

fn login(user: &str, password: &str) -> Option<Credentials> {
    Some(Credentials {
        user: user.into(),
        password: password.into(),
    })
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("security")
        .join(name)
}

fn tls_port(port: u16) -> Vec<String> {
    vec![format!("tls/127.0.0.1:{port}")]
}

/// Studio A's router: the example configuration with the test's files and port; the ACL off
/// when `acl` is false (the control).
fn router_a(pki: &Pki, port: u16, acl: bool) -> Session {
    let net = NetConfig {
        mode: Some(Mode::Router),
        listen: tls_port(port),
        file: Some(example("studio-a.json5")),
        tls: Some(pki.tls("studio-a")),
        users_file: Some(pki.path("users.txt")),
        ..Default::default()
    };
    let mut config = net.to_zenoh().unwrap();
    if !acl {
        config
            .insert_json5("access_control/enabled", "false")
            .unwrap();
    }
    zenoh::open(config).wait().unwrap()
}

/// Studio B: the example configuration with the test's files, port and password.
fn studio_b(pki: &Pki, port: u16) -> Session {
    net::open(&NetConfig {
        mode: Some(Mode::Client),
        connect: tls_port(port),
        file: Some(example("studio-b.json5")),
        tls: Some(pki.tls("studio-b")),
        credentials: login("studio-b", "pw-b-91c2"),
        ..Default::default()
    })
    .unwrap()
}

/// Any other client of A's router, with the given TLS files and login.
fn client(
    connect: Vec<String>,
    tls: Option<TlsFiles>,
    credentials: Option<Credentials>,
) -> zenoh::Result<Session> {
    let config = NetConfig {
        mode: Some(Mode::Client),
        connect,
        tls,
        credentials,
        ..Default::default()
    }
    .to_zenoh()
    .unwrap();
    zenoh::open(config).wait()
}

fn scene_and_frames() -> (Scene, Vec<meshtwin::Frame>) {
    let mut s = Sculptor::new(wall(), FRAMES as u64, 10.0, 0.12).unwrap();
    let mut out = Vec::new();
    while let Some(f) = s.next_frame().unwrap() {
        out.push(f);
    }
    (s.scene().clone(), out)
}

/// Everything `sub` receives until it has been quiet for `QUIET`.
fn drain(sub: &Subscriber<FifoChannelHandler<Sample>>) -> Vec<Sample> {
    let mut out = Vec::new();
    while let Ok(Some(s)) = sub.recv_timeout(QUIET) {
        out.push(s);
    }
    out
}

/// How many of `samples` carry exactly `marker`.
fn count(samples: &[Sample], marker: &str) -> usize {
    samples
        .iter()
        .filter(|s| s.payload().to_bytes().as_ref() == marker.as_bytes())
        .count()
}

/// What each party saw in one run of the scenario.
#[derive(Debug)]
struct Observed {
    /// A's frames that reached B's mirror inbox.
    b_frames: usize,
    /// A's frame puts that reached C's subscriber on `meshtwin/studio-a/**`.
    c_frames: usize,
    /// Replies C got to a query on A's late-joiner queryable.
    c_replies: usize,
    /// Whether C could join A as a mirror (topology by query).
    c_joined: bool,
    /// Whether A saw C's presence token.
    c_present: bool,
    /// C's puts under A's prefix that reached A / B.
    a_saw_c: usize,
    b_saw_c: usize,
    /// B's puts under A's prefix that reached A.
    a_saw_b_forgery: usize,
    /// B's puts under its own prefix that reached A.
    a_saw_b_own: usize,
    /// Puts under A's prefix by another of A's sessions (logged in as studio-a) that reached B.
    b_saw_a_client: usize,
}

fn scenario(acl: bool) -> Observed {
    let pki = Pki::new();
    let port = net::free_loopback_port().unwrap();
    let sa = router_a(&pki, port, acl);
    let (scene, frames) = scene_and_frames();
    let ka = StudioKey::new("studio-a", "wall").unwrap();
    let kb = StudioKey::new("studio-b", "wall").unwrap();
    let kc = StudioKey::new("studio-c", "wall").unwrap();
    let a = LocalStudio::open(&sa, ka.clone(), &scene).unwrap();
    let a_sub_a = sa
        .declare_subscriber("meshtwin/studio-a/**")
        .wait()
        .unwrap();
    let a_sub_b = sa
        .declare_subscriber("meshtwin/studio-b/**")
        .wait()
        .unwrap();
    let a_watch = Presence::watch(&sa).unwrap();

    // B mirrors A, and publishes its own presence (declared after its subscriptions).
    let sb = studio_b(&pki, port);
    let remote = RemoteStudio::join(&sb, ka.clone(), WAIT).unwrap();
    let inbox = remote.frames().unwrap();
    let b_sub = sb
        .declare_subscriber("meshtwin/studio-a/**")
        .wait()
        .unwrap();
    let _b = LocalStudio::open(&sb, kb.clone(), &scene).unwrap();
    a_watch.wait_for(&kb, WAIT).unwrap();

    // C: same CA, valid login, not in the ACL. It subscribes, then says it is there.
    let sc = client(
        tls_port(port),
        Some(pki.tls("studio-c")),
        login("studio-c", "pw-c-44d0"),
    )
    .expect("C's TLS and login are valid: it connects");
    let c_sub = sc
        .declare_subscriber("meshtwin/studio-a/**")
        .wait()
        .unwrap();
    let _c = LocalStudio::open(&sc, kc.clone(), &scene).unwrap();
    let c_present = a_watch
        .wait_for(&kc, if acl { QUIET } else { WAIT })
        .is_ok();

    // Another of studio A's sessions (say, its source process beside a standalone router).
    let sa2 = client(
        tls_port(port),
        Some(pki.tls("studio-a")),
        login("studio-a", "pw-a-7f3e"),
    )
    .unwrap();

    for f in &frames {
        a.publish_frame(f).unwrap();
    }
    let mut b_frames = 0;
    while b_frames < FRAMES {
        match inbox.recv_timeout(WAIT).unwrap() {
            Some(m) => {
                assert_eq!(m.value, frames[b_frames]);
                b_frames += 1;
            }
            None => break,
        }
    }
    // C listened while B got every frame, and a while after.
    let c_frames = drain(&c_sub)
        .iter()
        .filter(|s| s.key_expr().as_str() == ka.key(net::Kind::Frames))
        .count();
    let c_replies = sc
        .get(ka.every_kind())
        .timeout(QUIET)
        .wait()
        .unwrap()
        .iter()
        .filter(|r| r.result().is_ok())
        .count();
    let c_joined = RemoteStudio::join(&sc, ka.clone(), QUIET).is_ok();

    let frames_key = ka.key(net::Kind::Frames);
    let status_key = ka.key(net::Kind::Status);
    // Another client's puts reach B through the router before anything is counted: A's
    // second session (allowed with or without the ACL) probes until B has one. In one run B
    // saw none of C's marks nor of this session's while A saw all of them: the route from
    // the router's other clients to B was not yet in place.
    let deadline = Instant::now() + WAIT;
    let mut routed = false;
    while !routed && Instant::now() < deadline {
        sa2.put(&status_key, "probe")
            .congestion_control(CongestionControl::Block)
            .wait()
            .unwrap();
        while let Ok(Some(s)) = b_sub.recv_timeout(Duration::from_millis(200)) {
            routed |= s.payload().to_bytes().as_ref() == b"probe";
        }
    }
    assert!(routed, "B never saw A's second session's probe");
    // Blocking puts: a put's default congestion control drops a message it cannot queue
    // within a millisecond, and on a loaded machine a mark was lost that way (B saw 1 of 3):
    // what is counted here is the ACL's doing only.
    for _ in 0..MARKS {
        let block = CongestionControl::Block;
        sc.put(&frames_key, "from-c")
            .congestion_control(block)
            .wait()
            .unwrap();
        sb.put(&frames_key, "from-b")
            .congestion_control(block)
            .wait()
            .unwrap();
        sb.put(kb.key(net::Kind::Status), "from-b-own")
            .congestion_control(block)
            .wait()
            .unwrap();
        sa2.put(&status_key, "from-a-client")
            .congestion_control(block)
            .wait()
            .unwrap();
    }
    let at_a = drain(&a_sub_a);
    let at_a_b = drain(&a_sub_b);
    let at_b = drain(&b_sub);
    Observed {
        b_frames,
        c_frames,
        c_replies,
        c_joined,
        c_present,
        a_saw_c: count(&at_a, "from-c"),
        b_saw_c: count(&at_b, "from-c"),
        a_saw_b_forgery: count(&at_a, "from-b"),
        a_saw_b_own: count(&at_a_b, "from-b-own"),
        b_saw_a_client: count(&at_b, "from-a-client"),
    }
}

#[test]
fn only_listed_studios_get_through_the_acl() {
    let o = scenario(true);
    eprintln!("ACL on: {o:?}");
    // B mirrors A; B publishes under its own prefix; A's other session publishes to B.
    assert_eq!(o.b_frames, FRAMES, "{o:?}");
    assert_eq!(o.a_saw_b_own, MARKS, "{o:?}");
    assert_eq!(o.b_saw_a_client, MARKS, "{o:?}");
    // B cannot put under A's prefix.
    assert_eq!(o.a_saw_b_forgery, 0, "{o:?}");
    // C reads nothing: no frame, no reply, no join, and its presence is not seen.
    assert_eq!(o.c_frames, 0, "{o:?}");
    assert_eq!(o.c_replies, 0, "{o:?}");
    assert!(!o.c_joined, "{o:?}");
    assert!(!o.c_present, "{o:?}");
    // C publishes nothing that A or B sees.
    assert_eq!((o.a_saw_c, o.b_saw_c), (0, 0), "{o:?}");
}

#[test]
fn without_the_acl_the_same_stranger_gets_through() {
    let o = scenario(false);
    eprintln!("ACL off: {o:?}");
    assert_eq!(o.b_frames, FRAMES, "{o:?}");
    assert_eq!(o.c_frames, FRAMES, "{o:?}");
    assert!(o.c_replies >= 1, "{o:?}");
    assert!(o.c_joined && o.c_present, "{o:?}");
    assert_eq!((o.a_saw_c, o.b_saw_c), (MARKS, MARKS), "{o:?}");
    assert_eq!(o.a_saw_b_forgery, MARKS, "{o:?}");
}

#[test]
fn bad_certificates_and_logins_are_refused_at_connection() {
    let pki = Pki::new();
    let port = net::free_loopback_port().unwrap();
    let _a = router_a(&pki, port, true);
    let ok_login = || login("studio-b", "pw-b-91c2");
    // The control: the right certificate and login connect.
    client(tls_port(port), Some(pki.tls("studio-b")), ok_login())
        .expect("studio B's certificate and login connect");
    let mut rogue_client = pki.tls("studio-b");
    rogue_client.certificate = pki.path("rogue-b.pem");
    rogue_client.private_key = pki.path("rogue-b.key");
    let mut untrusted_server = pki.tls("studio-b");
    untrusted_server.root_ca = pki.path("rogue-ca.pem");
    let cases: Vec<(&str, zenoh::Result<Session>)> = vec![
        (
            "wrong password",
            client(
                tls_port(port),
                Some(pki.tls("studio-b")),
                login("studio-b", "guess"),
            ),
        ),
        (
            "unknown user",
            client(
                tls_port(port),
                Some(pki.tls("studio-b")),
                login("studio-x", "pw-b-91c2"),
            ),
        ),
        (
            "no login",
            client(tls_port(port), Some(pki.tls("studio-b")), None),
        ),
        (
            "a client certificate from another CA",
            client(tls_port(port), Some(rogue_client), ok_login()),
        ),
        (
            "a server certificate the client does not trust",
            client(tls_port(port), Some(untrusted_server), ok_login()),
        ),
        (
            "no TLS files at all",
            client(tls_port(port), None, ok_login()),
        ),
        (
            "plain TCP to the TLS port",
            client(vec![format!("tcp/127.0.0.1:{port}")], None, ok_login()),
        ),
    ];
    for (what, result) in cases {
        assert!(result.is_err(), "{what}: connected");
    }
    // No client certificate at all: TLS that trusts A but presents nothing.
    let mut config = NetConfig {
        mode: Some(Mode::Client),
        connect: tls_port(port),
        credentials: ok_login(),
        ..Default::default()
    }
    .to_zenoh()
    .unwrap();
    config
        .insert_json5(
            "transport/link/tls/root_ca_certificate",
            &serde_json::to_string(pki.path("ca.pem").to_str().unwrap()).unwrap(),
        )
        .unwrap();
    assert!(
        zenoh::open(config).wait().is_err(),
        "no client certificate: connected"
    );
}

/// Figures for docs/mirror.md (printed, not asserted): the time to open a client session and
/// connect it over TLS with a login, against plain TCP with none, to a router on loopback.
#[test]
fn connection_setup_time_tls_and_tcp() {
    const N: usize = 15;
    let pki = Pki::new();
    let tls = net::free_loopback_port().unwrap();
    let tcp = net::free_loopback_port().unwrap();
    let _a = router_a(&pki, tls, true);
    let _plain = net::open(&NetConfig {
        mode: Some(Mode::Router),
        listen: vec![format!("tcp/127.0.0.1:{tcp}")],
        ..Default::default()
    })
    .unwrap();
    let time = |open: &dyn Fn() -> Session| {
        let mut ms: Vec<f64> = (0..N)
            .map(|_| {
                let t = Instant::now();
                let s = open();
                let dt = t.elapsed().as_secs_f64() * 1e3;
                s.close().wait().unwrap();
                dt
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        (ms[N / 2], ms[N - 1])
    };
    let (tls_p50, tls_max) = time(&|| {
        client(
            tls_port(tls),
            Some(pki.tls("studio-b")),
            login("studio-b", "pw-b-91c2"),
        )
        .unwrap()
    });
    let (tcp_p50, tcp_max) =
        time(&|| client(vec![format!("tcp/127.0.0.1:{tcp}")], None, None).unwrap());
    eprintln!(
        "client session open + connect, {N} runs: TLS 1.3 + mTLS + login p50 {tls_p50:.2} ms \
         (max {tls_max:.2}); TCP p50 {tcp_p50:.2} ms (max {tcp_max:.2})"
    );
    assert!(tls_p50.is_finite() && tcp_p50.is_finite());
}
