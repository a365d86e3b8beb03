//! The Zenoh transport on loopback: two peer sessions in one process over
//! `tcp/127.0.0.1`, multicast scouting off.
#![cfg(feature = "zenoh")]

use std::time::Duration;

use meshtwin::generate::wall;
use meshtwin::measure::displaced;
use meshtwin::{Frame, Reading, Scene};
use meshtwin_mirror::demo::{
    ActuatedConfig, MirrorConfig, Pace, run_actuated, run_mirror, run_source,
};
use meshtwin_mirror::net::{
    self, Kind, LocalStudio, NetConfig, Presence, PresenceEvent, RemoteStudio, Stamp, StudioKey,
};
use meshtwin_mirror::studio::{FrameSource, Sculptor};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::{Session, Wait};

const WAIT: Duration = Duration::from_secs(10);

/// Two connected peer sessions: A listens, B connects.
fn pair() -> (Session, Session) {
    let port = net::free_loopback_port().unwrap();
    let a = net::open(&NetConfig::loopback(Some(port), &[])).unwrap();
    let b = net::open(&NetConfig::loopback(None, &[port])).unwrap();
    (a, b)
}

fn key(studio: &str) -> StudioKey {
    StudioKey::new(studio, "wall").unwrap()
}

fn frames(n: u64) -> (Scene, Vec<Frame>) {
    let mut s = Sculptor::new(wall(), n, 10.0, 0.12).unwrap();
    let mut out = Vec::new();
    while let Some(f) = s.next_frame().unwrap() {
        out.push(f);
    }
    (s.scene().clone(), out)
}

/// Waits until `watcher` sees `who` present.
fn wait_present(session: &Session, who: &StudioKey) {
    Presence::watch(session)
        .unwrap()
        .wait_for(who, WAIT)
        .unwrap();
}

#[test]
fn frames_arrive_in_order_with_their_sequence_numbers() {
    let (sa, sb) = pair();
    let (scene, sent) = frames(20);
    let a = LocalStudio::open(&sa, key("a"), &scene).unwrap();
    let remote = RemoteStudio::join(&sb, key("a"), WAIT).unwrap();
    assert_eq!(remote.scene(), &scene);
    let inbox = remote.frames().unwrap();
    let _b = LocalStudio::open(&sb, key("b"), &scene).unwrap();
    // B's token is declared after its subscription: once A sees it, nothing is lost.
    wait_present(&sa, &key("b"));
    let mut stamps = Vec::new();
    for f in &sent {
        stamps.push(a.publish_frame(f).unwrap().stamp);
    }
    for (f, stamp) in sent.iter().zip(&stamps) {
        let m = inbox.recv_timeout(WAIT).unwrap().expect("frame arrives");
        assert_eq!(&m.value, f);
        assert_eq!(m.stamp, *stamp);
        assert_eq!(m.value.seq, Some(m.stamp.seq));
    }
    let c = inbox.counts();
    assert_eq!((c.received, c.rejected, c.missed), (20, 0, 0));
    assert!(c.bytes > 20 * 1000, "{} bytes", c.bytes);
}

#[test]
fn a_late_joiner_gets_the_topology_and_the_latest_state() {
    let (sa, sb) = pair();
    let (scene, sent) = frames(3);
    let a = LocalStudio::open(&sa, key("a"), &scene).unwrap();
    for f in &sent {
        a.publish_frame(f).unwrap();
    }
    let flat = displaced(&scene, |_| 0.0).unwrap();
    a.publish_geometry(&flat, 2, None).unwrap();
    // B joins after everything was published.
    let remote = RemoteStudio::join(&sb, key("a"), WAIT).unwrap();
    assert_eq!(remote.scene(), &scene);
    let latest = remote.latest_frame(WAIT).unwrap().expect("a current frame");
    assert_eq!(latest.value, sent[2]);
    assert_eq!(latest.stamp.seq, 2);
    let g = remote
        .latest_geometry(WAIT)
        .unwrap()
        .expect("a current geometry");
    assert_eq!(g.value, flat);
    assert_eq!(remote.counts().rejected, 0);
    // A studio that never published is not there.
    let err = RemoteStudio::join(&sb, key("nobody"), Duration::from_millis(300))
        .err()
        .expect("nobody answers");
    assert!(err.to_string().contains("meshtwin/nobody/wall"), "{err}");
}

#[test]
fn malformed_messages_are_refused_and_counted() {
    let (sa, sb) = pair();
    let (scene, sent) = frames(2);
    let a = LocalStudio::open(&sa, key("a"), &scene).unwrap();
    let remote = RemoteStudio::join(&sb, key("a"), WAIT).unwrap();
    let inbox = remote.frames().unwrap();
    let _b = LocalStudio::open(&sb, key("b"), &scene).unwrap();
    wait_present(&sa, &key("b"));
    let topic = key("a").key(Kind::Frames);
    let stamp = |seq| {
        Stamp {
            seq,
            sent_ns: 1,
            frame_sent_ns: None,
        }
        .to_bytes()
    };
    let raw = |payload: Vec<u8>, attachment: Option<Vec<u8>>| {
        let put = sa
            .put(&topic, payload)
            .priority(Priority::DataHigh)
            .congestion_control(CongestionControl::Block);
        match attachment {
            Some(att) => put.attachment(att).wait().unwrap(),
            None => put.wait().unwrap(),
        }
    };
    let good = |f: &Frame| {
        let mut out = Vec::new();
        f.write(&mut out).unwrap();
        out
    };
    // No stamp; junk bytes; a frame with an edge missing; an impossible reading; a stamp
    // that disagrees with the frame's seq.
    raw(good(&sent[0]), None);
    raw(b"\xff\xfe not json".to_vec(), Some(stamp(0)));
    let mut short = sent[0].clone();
    short.edges.pop();
    raw(good(&short), Some(stamp(0)));
    let mut wild = sent[0].clone();
    wild.edges[3] = Some(Reading::Bands {
        outer: [f64::MAX, 0.0],
        inner: Some([0.0, 0.0]),
    });
    raw(good(&wild), Some(stamp(0)));
    raw(good(&sent[0]), Some(stamp(9)));
    raw(good(&sent[0]), Some(b"{\"seq\":".to_vec()));
    // Then the real stream, which still gets through; a replay of an old frame is refused.
    a.publish_frame(&sent[0]).unwrap();
    a.publish_frame(&sent[1]).unwrap();
    a.publish_frame(&sent[0]).unwrap();
    let m = inbox
        .recv_timeout(WAIT)
        .unwrap()
        .expect("the first good frame");
    assert_eq!(m.value, sent[0]);
    let m = inbox
        .recv_timeout(WAIT)
        .unwrap()
        .expect("the second good frame");
    assert_eq!(m.value, sent[1]);
    assert!(
        inbox
            .recv_timeout(Duration::from_millis(300))
            .unwrap()
            .is_none()
    );
    let c = inbox.counts();
    assert_eq!(c.received, 2);
    assert_eq!(c.rejected, 7, "{c:?}");
    assert!(
        c.last_error.as_deref().unwrap_or("").contains("not after"),
        "{c:?}"
    );
}

#[test]
fn presence_follows_the_studio() {
    let (sa, sb) = pair();
    let watch = Presence::watch(&sb).unwrap();
    let scene = wall();
    let a = LocalStudio::open(&sa, key("a"), &scene).unwrap();
    assert_eq!(
        watch.recv_timeout(WAIT).unwrap(),
        Some(PresenceEvent::Joined(key("a")))
    );
    drop(a);
    assert_eq!(
        watch.recv_timeout(WAIT).unwrap(),
        Some(PresenceEvent::Left(key("a")))
    );
}

#[test]
fn a_source_paced_at_a_rate_no_clock_can_count_is_refused_before_it_publishes() {
    let port = net::free_loopback_port().unwrap();
    let a = net::open(&NetConfig::loopback(Some(port), &[])).unwrap();
    for hz in [1e-300, 1e-19, 0.0, -5.0, f64::NAN] {
        let mut source = Sculptor::new(wall(), 2, 10.0, 0.12).unwrap();
        let err = run_source(
            &a,
            &key("studio-a"),
            &mut source,
            Pace::Rate(hz),
            None,
            &[],
            WAIT,
            Duration::ZERO,
        )
        .err()
        .unwrap_or_else(|| panic!("rate {hz} was taken"))
        .to_string();
        assert!(err.contains("frame rate of"), "{hz}: {err}");
        // Nothing was read from the source.
        assert_eq!(source.next_frame().unwrap().map(|f| f.seq), Some(Some(0)));
    }
    // A fast rate is a period of nearly nothing, taken.
    assert_eq!(
        Pace::Rate(1e300).period().unwrap(),
        Some(Duration::from_secs(0))
    );
    assert_eq!(Pace::Flood.period().unwrap(), None);
}

#[test]
fn a_studio_that_names_itself_as_the_studio_it_listens_to_is_refused() {
    let port = net::free_loopback_port().unwrap();
    let a = net::open(&NetConfig::loopback(Some(port), &[])).unwrap();
    let config = MirrorConfig {
        source: key("studio-a"),
        own: key("studio-a"),
        options: meshtwin::Options::default(),
        join_timeout: Duration::from_millis(200),
        latest_only: false,
    };
    let stop = std::sync::atomic::AtomicBool::new(false);
    let err = run_mirror(&a, &config, None, &stop)
        .expect_err("a mirror of itself ran")
        .to_string();
    assert!(
        err.contains("its own key") && err.contains("meshtwin/studio-a/wall"),
        "{err}"
    );
    let mut source = Sculptor::new(wall(), 2, 10.0, 0.12).unwrap();
    let err = run_source(
        &a,
        &key("studio-a"),
        &mut source,
        Pace::Flood,
        Some(&key("studio-a")),
        &[],
        Duration::from_millis(200),
        Duration::ZERO,
    )
    .expect_err("a source waiting for itself ran")
    .to_string();
    assert!(err.contains("its own key"), "{err}");
}

/// A studio C whose mesh takes a geometry's own readings (the library's `measure`, which
/// refuses shapes its modules cannot take) and reaches it exactly; it tells each retarget's
/// outcome on `tried`.
struct Measuring {
    scene: Scene,
    tried: std::sync::mpsc::Sender<bool>,
    reached: Option<meshtwin::Geometry>,
}

impl meshtwin_mirror::studio::ActuatedStudio for Measuring {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn retarget(
        &mut self,
        _source: &Scene,
        geometry: &meshtwin::Geometry,
    ) -> meshtwin_mirror::Result<Frame> {
        let r = meshtwin::measure::measure(&self.scene, geometry)
            .map_err(|e| meshtwin_mirror::MirrorError::mesh("measuring the target", e));
        if r.is_ok() {
            self.reached = Some(geometry.clone());
        }
        let _ = self.tried.send(r.is_ok());
        r
    }

    fn achieved(&mut self) -> meshtwin_mirror::Result<meshtwin::Geometry> {
        Ok(self.reached.clone().expect("a geometry was taken"))
    }
}

#[test]
fn a_geometry_the_actuated_mesh_cannot_take_is_refused_and_the_next_followed() {
    let (a, b) = pair();
    let scene = wall();
    let mirror = LocalStudio::open(&a, key("studio-b"), &scene).unwrap();
    let (tried, outcomes) = std::sync::mpsc::channel();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let config = ActuatedConfig {
        follow: key("studio-b"),
        own: key("studio-c"),
        join_timeout: WAIT,
    };
    let good = displaced(&scene, |_| 0.0).unwrap();
    // The wall collapsed onto one point: a geometry of the scene's layout, finite, but no
    // T-Module is that short.
    let mut collapsed = good.clone();
    for p in collapsed
        .vertices
        .iter_mut()
        .chain(collapsed.members.iter_mut().flatten())
    {
        *p = [0.0; 3];
    }
    let summary = std::thread::scope(|s| {
        let c = s.spawn(|| {
            let mut studio = Measuring {
                scene: scene.clone(),
                tried,
                reached: None,
            };
            run_actuated(&b, &config, &mut studio, &stop)
        });
        wait_present(&a, &key("studio-c"));
        mirror.publish_geometry(&collapsed, 0, None).unwrap();
        assert_eq!(outcomes.recv_timeout(WAIT), Ok(false));
        mirror.publish_geometry(&good, 1, None).unwrap();
        let followed = outcomes.recv_timeout(WAIT);
        // Studio B leaves; C ends.
        drop(mirror);
        assert_eq!(
            followed,
            Ok(true),
            "studio C stopped at the geometry it refused"
        );
        c.join().unwrap()
    })
    .unwrap();
    assert_eq!((summary.refused, summary.frames), (1, 1), "{summary:?}");
}
