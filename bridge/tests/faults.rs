//! A relay reset and a swapped cable injected mid-stream: each detected (counted in the stats,
//! given as a notice), recovered from without reconnecting, and no frame mixing two moments.
//!
//! Every band of the simulated mesh follows one ramp in time (30 mm/s), so a reading says
//! when it was taken: a frame built from one sweep has all its readings within a few ladder
//! cells of each other, while readings half a second apart (a relay's hello period) differ by
//! 15 mm.

use std::collections::BTreeSet;
use std::time::Duration;

use meshtwin::generate::{Grid, Sides};
use meshtwin::{Reading, Scene, Sensors};
use meshtwin_bridge::{
    Bridge, BridgeConfig, Fault, Link, LinkEvent, MatchOptions, Mismatch, Notice, PipeEnd,
    ReopenPolicy, ReopeningLink, SerialLink, SimRelay, SourceFactory, SweepFrame, TopologyMatch,
    check_cabling, match_topology, mesh_of_scene, pipe, start_sim_relay_at, start_sim_with_source,
};
use meshtwin_meshsim::{SimConfig, Topology};

/// Band extension at simulated time `t` seconds: 20 mm + 30 mm/s, held after 4.5 s.
fn ramp(t: f64) -> f64 {
    0.02 + 0.03 * t.min(4.5)
}

fn ramp_source() -> SourceFactory {
    Box::new(|| Box::new(|_, _, t| [ramp(t); 4]))
}

/// Largest difference between two band readings of one frame, metres.
fn spread(f: &SweepFrame) -> f64 {
    let values: Vec<f64> = f
        .frame
        .edges
        .iter()
        .flatten()
        .flat_map(|r| match r {
            Reading::Bands { outer, inner } => {
                let mut v = outer.to_vec();
                v.extend(inner.iter().flatten());
                v
            }
            Reading::Length { .. } => Vec::new(),
        })
        .collect();
    let max = values.iter().copied().fold(f64::MIN, f64::max);
    let min = values.iter().copied().fold(f64::MAX, f64::min);
    if values.is_empty() { 0.0 } else { max - min }
}

/// One ladder cell is 2 mm; readings of one sweep are at most a few milliseconds apart.
const ONE_MOMENT: f64 = 0.0045;

/// A 4 x 4 vertex grid framed on three sides (its frame sides rigid, not modules): 15
/// modules, no rotation symmetry, so the cabling alone places every module.
fn scene() -> Scene {
    let mut g = Grid::new(4, 4, 0.3, Sides::WALL);
    g.frame_edges_are_rigid = true;
    g.build().unwrap()
}

/// The scene's mesh with IDs no map knows.
fn fresh(scene: &Scene) -> Topology {
    let mut t = mesh_of_scene(scene.topology(), 0);
    for (i, m) in t.modules.iter_mut().enumerate() {
        m.id = 0xF00D_0000_0000 + (i as u64 * 7919) % 1013;
    }
    t
}

fn config() -> BridgeConfig {
    BridgeConfig {
        budget_us: Some(30_000),
        check_interval_us: Some(250_000),
        ..BridgeConfig::default()
    }
}

fn start(t: &Topology) -> (SimRelay, Bridge<PipeEnd>) {
    let (host, relay_end) = pipe();
    let sim = start_sim_with_source(
        t.clone(),
        SimConfig::default(),
        relay_end,
        Some(ramp_source()),
    )
    .unwrap();
    let b = Bridge::connect(host, config()).unwrap();
    (sim, b)
}

/// Frames until `done` holds for one (giving up after `limit_s` seconds of wall time: the
/// mesh's hellos and the health checks run on the clock, not per frame), each checked to be
/// one moment and one sweep; returns them.
fn frames_until<L: Link>(
    b: &mut Bridge<L>,
    order: &[Option<u64>],
    reversed: &[bool],
    limit_s: u64,
    sweeps: &mut BTreeSet<u16>,
    mut done: impl FnMut(&SweepFrame, &Bridge<L>) -> bool,
) -> Vec<SweepFrame> {
    let mut out = Vec::new();
    let until = std::time::Instant::now() + Duration::from_secs(limit_s);
    while std::time::Instant::now() < until {
        let f = b
            .next_frame_oriented(order, reversed, Sensors::OuterInner)
            .unwrap();
        assert!(sweeps.insert(f.sweep), "sweep {} in two frames", f.sweep);
        assert!(
            spread(&f) <= ONE_MOMENT,
            "frame {:?} mixes moments: readings {:.1} mm apart",
            f.frame.seq,
            spread(&f) * 1e3
        );
        assert_eq!(
            f.missing,
            f.frame.edges.iter().filter(|e| e.is_none()).count()
        );
        let stop = done(&f, b);
        out.push(f);
        if stop {
            return out;
        }
    }
    panic!("condition not reached in {limit_s} s: {:?}", b.stats());
}

/// A bridge's mesh matched to the scene by cabling (exactly), then a clean stream past two
/// health checks: every frame complete.
struct Clean {
    m: TopologyMatch,
    order: Vec<Option<u64>>,
    reversed: Vec<bool>,
    sweeps: BTreeSet<u16>,
    frames: Vec<SweepFrame>,
}

fn match_and_stream<L: Link>(b: &mut Bridge<L>, scene: &Scene) -> Clean {
    let m = match_topology(b.map(), scene, MatchOptions::default());
    assert!(m.is_exact(), "{:?}", m.mismatches);
    let order = m.assignment.order();
    let reversed = m.assignment.reversed.clone();
    let mut sweeps = BTreeSet::new();
    let frames = frames_until(b, &order, &reversed, 20, &mut sweeps, |_, b| {
        b.stats().health_checks >= 2
    });
    assert!(frames.iter().all(|f| f.missing == 0));
    Clean {
        m,
        order,
        reversed,
        sweeps,
        frames,
    }
}

#[test]
fn a_relay_reset_is_detected_and_the_stream_recovers_without_reconnecting() {
    let scene = scene();
    let t = fresh(&scene);
    let (sim, mut b) = start(&t);
    // A clean stream first, past a few health checks.
    let Clean {
        m,
        order,
        reversed,
        mut sweeps,
        ..
    } = match_and_stream(&mut b, &scene);
    assert_eq!(b.stats().relay_resets, 0);

    sim.inject(Fault::Restart { module: t.relay });
    // The relay forgot its neighbours: frames lose the mesh until their next hellos.
    let mut saw_gap = false;
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |f, b| {
        saw_gap |= f.missing > 0;
        b.stats().relay_resets > 0
    });
    assert!(saw_gap, "the reset left no trace in the frames");
    let notices = b.take_notices();
    assert!(
        matches!(notices.as_slice(), [Notice::RelayReset { relay, .. }] if *relay == t.modules[t.relay].id),
        "{notices:?}"
    );
    assert!(notices[0].to_string().contains("restarted"));
    // Complete frames again, same order, same connection.
    let seq_before = b.stats().frames;
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |f, _| {
        f.missing == 0
    });
    // Past the quiet time (three hello periods) the checks find the same cabling: no change.
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |f, b| {
        f.missing == 0 && b.stats().health_checks >= 10
    });
    let s = b.stats();
    assert_eq!(s.relay_resets, 1, "{s:?}");
    assert_eq!(s.topology_changes, 0, "{s:?}");
    assert!(s.frames > seq_before);
    assert!(check_cabling(&m.assignment, b.map(), &scene).is_empty());
    let report = sim.stop();
    assert_eq!(report.restarts, 1);
}

#[test]
fn a_swapped_cable_is_detected_rematched_and_named() {
    let scene = scene();
    let t = fresh(&scene);
    let (sim, mut b) = start(&t);
    let m = match_topology(b.map(), &scene, MatchOptions::default());
    assert!(m.is_exact(), "{:?}", m.mismatches);
    let order = m.assignment.order();
    let reversed = m.assignment.reversed.clone();
    let mut sweeps = BTreeSet::new();
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |_, b| {
        b.stats().health_checks >= 1
    });
    // Two plugs of a module that is not the relay.
    let victim = (0..t.modules.len())
        .find(|&i| i != t.relay && t.degree(i) >= 2)
        .unwrap();
    let ports: Vec<u8> = (0..4u8)
        .filter(|&p| t.modules[victim].ports[p as usize].is_some())
        .collect();
    let (p, q) = (ports[0], ports[1]);
    let far = |port: u8| t.modules[victim].ports[port as usize].unwrap();
    let id = |i: usize| t.modules[i].id;
    let want: BTreeSet<(u64, u8)> = [
        (id(victim), p),
        (id(victim), q),
        (id(far(p).module), far(p).port),
        (id(far(q).module), far(q).port),
    ]
    .into();
    sim.inject(Fault::SwapCables {
        a: (victim, p),
        b: (victim, q),
    });
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |_, b| {
        b.stats().topology_changes > 0
    });
    let notices = b.take_notices();
    let Some(Notice::TopologyChanged { added, removed, .. }) = notices.first() else {
        panic!("{notices:?}");
    };
    // Four cable ends moved: each listed new and gone from both ends.
    assert_eq!((added.len(), removed.len()), (4, 4), "{notices:?}");
    // The IDs did not move: the same assignment, and the four ends named as wrong.
    let wrong = |mm: &[Mismatch]| -> BTreeSet<(u64, u8)> {
        mm.iter()
            .map(|m| match m {
                Mismatch::WrongCable { at, .. } => *at,
                other => panic!("unexpected {other}"),
            })
            .collect()
    };
    assert_eq!(wrong(&check_cabling(&m.assignment, b.map(), &scene)), want);
    let again = match_topology(b.map(), &scene, MatchOptions::default());
    assert_eq!(again.assignment, m.assignment);
    assert_eq!(wrong(&again.mismatches), want);
    // Frames stay complete (sweeps follow the new cables by themselves).
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |f, _| {
        f.missing == 0
    });
    // Swapped back: another change, and the mesh agrees with the scene again.
    sim.inject(Fault::SwapCables {
        a: (victim, p),
        b: (victim, q),
    });
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |_, b| {
        b.stats().topology_changes > 1
    });
    assert!(check_cabling(&m.assignment, b.map(), &scene).is_empty());
    assert_eq!(b.stats().relay_resets, 0);
    let report = sim.stop();
    assert_eq!(report.cable_swaps, 2);
}

#[test]
fn a_scheduled_fault_plan_runs_on_the_simulated_clock() {
    let scene = scene();
    let t = fresh(&scene);
    let (sim, mut b) = start(&t);
    let m = match_topology(b.map(), &scene, MatchOptions::default());
    let order = m.assignment.order();
    sim.schedule(Duration::from_millis(300), Fault::Unplug { module: 5 });
    sim.schedule(Duration::from_millis(900), Fault::Replug { module: 5 });
    sim.schedule(Duration::from_millis(100), Fault::Restart { module: 999 });
    let mut sweeps = BTreeSet::new();
    let mut gone = false;
    frames_until(
        &mut b,
        &order,
        &m.assignment.reversed,
        20,
        &mut sweeps,
        |f, _| {
            let k = order
                .iter()
                .position(|&id| id == Some(t.modules[5].id))
                .unwrap();
            gone |= f.frame.edges[k].is_none() && f.missing == 1;
            gone && f.missing == 0
        },
    );
    let report = sim.stop();
    assert_eq!((report.unplugs, report.refused), (1, 1));
}

#[test]
fn a_relay_that_leaves_usb_on_reset_is_found_again_behind_its_device_path() {
    // A real relay that resets drops off USB and comes back as a new serial device: here the
    // pty hangs up, the device path goes, and a new pty appears behind it 300 ms later.
    let scene = scene();
    let t = fresh(&scene);
    let dir = tempfile::tempdir().unwrap();
    let device = dir.path().join("usb-meshtwin-relay");
    let sim = start_sim_relay_at(
        t.clone(),
        SimConfig::default(),
        &device,
        Some(ramp_source()),
    )
    .unwrap();
    let path = sim.path().unwrap().to_string();
    assert!(
        std::fs::symlink_metadata(&device)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    let link = ReopeningLink::new(
        move || SerialLink::open(&path, 1_000_000).map_err(std::io::Error::other),
        ReopenPolicy {
            retry: Duration::from_millis(20),
            give_up_after: Some(Duration::from_secs(10)),
        },
    )
    .unwrap();
    let mut b = Bridge::connect(link, config()).unwrap();
    let Clean {
        order,
        reversed,
        mut sweeps,
        frames: clean,
        ..
    } = match_and_stream(&mut b, &scene);
    let full_rate_s = clean.last().unwrap().frame.t - clean[0].frame.t;
    let full_period = full_rate_s / (clean.len() - 1) as f64;

    sim.inject(Fault::Reenumerate {
        gone: Duration::from_millis(300),
    });
    // Through the reset to complete frames again, on the same Bridge.
    let mut gap = Vec::new();
    frames_until(&mut b, &order, &reversed, 30, &mut sweeps, |f, b| {
        if f.missing * 2 > order.len() {
            gap.push(f.frame.t);
        }
        b.stats().relay_resets > 0 && f.missing == 0
    });
    let s = b.stats();
    assert_eq!(s.port_losses, 1, "{s:?}");
    assert_eq!(s.port_reopens, 1, "{s:?}");
    assert_eq!(s.relay_resets, 1, "{s:?}");
    let notices = b.take_notices();
    let lost = notices
        .iter()
        .position(|n| matches!(n, Notice::Port(LinkEvent::Lost { .. })));
    let back = notices
        .iter()
        .position(|n| matches!(n, Notice::Port(LinkEvent::Reopened { .. })));
    let reset = notices
        .iter()
        .position(|n| matches!(n, Notice::RelayReset { .. }));
    assert!(
        lost < back && back < reset && lost.is_some(),
        "lost, reopened, then the reset found: {notices:?}"
    );
    if let Some(Notice::Port(LinkEvent::Reopened { after, .. })) = back.map(|i| &notices[i]) {
        assert!(*after >= Duration::from_millis(250), "{after:?}");
    }
    eprintln!(
        "reenumeration: {} near-empty frames over {:.3} s (full sweep every {:.1} ms); {notices:?}; {s:?}",
        gap.len(),
        gap.last().zip(gap.first()).map_or(0.0, |(b, a)| b - a),
        full_period * 1e3
    );
    // Near-empty frames came at the pace of full sweeps, not as fast as the bare relay
    // answers (hundreds a second).
    if gap.len() >= 2 {
        let span = gap.last().unwrap() - gap[0];
        let rate_cap = span / full_period + 3.0;
        assert!(
            (gap.len() as f64) <= rate_cap * 1.5,
            "{} near-empty frames in {span:.3} s (full sweeps every {:.1} ms)",
            gap.len(),
            full_period * 1e3
        );
    }
    // Stable afterwards: complete frames, and no cabling change.
    frames_until(&mut b, &order, &reversed, 20, &mut sweeps, |f, b| {
        f.missing == 0 && b.stats().health_checks >= s.health_checks + 8
    });
    assert_eq!(b.stats().topology_changes, 0, "{:?}", b.stats());
    let report = sim.stop();
    assert_eq!(report.reenumerations, 1);
    assert!(
        std::fs::symlink_metadata(&device).is_err(),
        "the device path is removed at stop"
    );
}
