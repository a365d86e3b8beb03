//! The bridge against the mesh simulator: over an in-memory pipe and over a real
//! pseudo-terminal opened by path, clean and with faults.

use std::collections::BTreeSet;
use std::time::Instant;

use meshtwin::{ModuleParams, Reading, Scene, Sensors};
use meshtwin_bridge::simulate::SETTLE_US;
use meshtwin_bridge::{
    Bridge, BridgeConfig, Fault, Link, Mismatch, SerialLink, check_id_map, pipe, start_sim_on_link,
    start_sim_relay,
};
use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::packet::Query;
use meshtwin_meshsim::{MeshSim, SimConfig, SimHost, Topology};

fn ids(t: &Topology) -> Vec<u64> {
    t.modules.iter().map(|m| m.id).collect()
}

/// The scene whose edge k is grid module k.
fn grid_scene(t: &Topology, rows: usize, cols: usize) -> Scene {
    let vertices = (0..rows * cols)
        .map(|i| [(i % cols) as f64 * 0.3, 0.0, -((i / cols) as f64) * 0.3])
        .collect();
    let edges: Vec<[usize; 2]> = t
        .edges
        .as_ref()
        .unwrap()
        .iter()
        .map(|e| [e.a.0 * cols + e.a.1, e.b.0 * cols + e.b.1])
        .collect();
    Scene::new(
        vertices,
        Some(&edges),
        &[],
        (0..cols).collect(),
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .unwrap()
}

/// Every cable of the topology is in the enumerated map, from both ends, and nothing else.
fn assert_map_matches<L: Link>(b: &Bridge<L>, t: &Topology) {
    let map = b.map();
    assert_eq!(map.relay, t.modules[t.relay].id);
    let got: BTreeSet<u64> = map.modules.keys().copied().collect();
    assert_eq!(got, ids(t).into_iter().collect());
    let mut want = BTreeSet::new();
    for m in &t.modules {
        for (p, l) in m.ports.iter().enumerate() {
            if let Some(l) = l {
                want.insert(((m.id, p as u8), (t.modules[l.module].id, l.port)));
            }
        }
    }
    let links: BTreeSet<_> = map.links().into_iter().collect();
    assert_eq!(links, want);
    assert!(b.unreached().is_empty());
}

#[test]
fn enumerates_and_sweeps_over_a_pipe() {
    let t = Topology::quad_grid(3, 3);
    let (host, relay_end) = pipe();
    let sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    assert!(sim.path().is_none());
    let mut b = Bridge::connect(host, BridgeConfig::default()).unwrap();
    assert_map_matches(&b, &t);
    assert!(check_id_map(&ids(&t), b.map(), &grid_scene(&t, 3, 3)).is_empty());
    let order = ids(&t);
    let mut sweeps = BTreeSet::new();
    let mut last_t = -1.0;
    for k in 0..5 {
        let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
        assert_eq!(f.frame.seq, Some(k));
        assert!(f.frame.t > last_t);
        last_t = f.frame.t;
        assert!(sweeps.insert(f.sweep));
        assert_eq!((f.missing, f.incomplete, f.timed_out), (0, false, false));
        assert_eq!(f.frame.edges.len(), 12);
        for e in &f.frame.edges {
            // The simulator's bands all sit at 50 mm; the ladder reads to its 2 mm cell.
            let Some(Reading::Bands {
                outer,
                inner: Some(inner),
            }) = e
            else {
                panic!("expected four bands, got {e:?}");
            };
            for x in outer.iter().chain(inner) {
                assert!((x - 0.05).abs() <= 0.002, "band reads {x} m");
            }
        }
    }
    let s = b.stats();
    assert_eq!(s.frames, 5);
    assert_eq!(s.missing_readings, 0);
    assert_eq!(s.rejected_frames, 0);
    // A module not in the order is counted, and a module missing from the mesh is `null`.
    let mut order = order[1..].to_vec();
    order.push(0xDEAD);
    let f = b.next_frame(&order, Sensors::Outer).unwrap();
    assert_eq!(f.missing, 1);
    assert_eq!(f.frame.edges[11], None);
    assert_eq!(b.stats().unexpected_records, 1);
    let report = sim.stop();
    assert!(report.bytes_in > 0 && report.bytes_out > report.bytes_in);
}

#[test]
fn health_check_intervals_at_the_ends_of_their_range_do_not_overflow_the_clock() {
    let t = Topology::quad_grid(2, 2);
    let (host, relay_end) = pipe();
    let sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    let config = BridgeConfig {
        check_interval_us: Some(u64::MAX),
        hello_period_us: u64::MAX,
        ..BridgeConfig::default()
    };
    let mut b = Bridge::connect(host, config).unwrap();
    let order = ids(&t);
    b.check().unwrap();
    for _ in 0..2 {
        let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
        assert_eq!(f.missing, 0);
    }
    // Only the check asked for ran: the interval is as good as never.
    assert_eq!(b.stats().health_checks, 1);
    sim.stop();
}

#[test]
fn a_fault_scheduled_past_the_simulated_clock_never_happens() {
    let t = Topology::quad_grid(2, 2);
    let (host, relay_end) = pipe();
    let sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    // 2^64 microseconds and 48 384 more: wrapped into the clock's range, 48 ms in.
    let past = std::time::Duration::from_secs(18_446_744_073_709)
        + std::time::Duration::from_micros(600_000);
    sim.schedule(past, Fault::Restart { module: t.relay });
    let mut b = Bridge::connect(host, BridgeConfig::default()).unwrap();
    let order = ids(&t);
    let started = Instant::now();
    while started.elapsed() < std::time::Duration::from_millis(300) {
        b.next_frame(&order, Sensors::OuterInner).unwrap();
    }
    let report = sim.stop();
    // The simulation ran past the time a wrapped schedule would have said.
    assert!(report.sim_us > SETTLE_US + 48_384, "{report:?}");
    assert_eq!(report.restarts, 0, "{report:?}");
}

#[test]
fn id_map_mismatches_are_named() {
    let t = Topology::quad_grid(3, 3);
    let (host, relay_end) = pipe();
    let _sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    let b = Bridge::connect(host, BridgeConfig::default()).unwrap();
    let scene = grid_scene(&t, 3, 3);
    let good = ids(&t);
    // Edges 0 ((0,0)-(0,1)) and 11 ((1,2)-(2,2)) swapped: cables no longer match the scene.
    let mut swapped = good.clone();
    swapped.swap(0, 11);
    let m = check_id_map(&swapped, b.map(), &scene);
    assert!(!m.is_empty());
    assert!(
        m.iter()
            .all(|m| matches!(m, Mismatch::CableNotInScene { .. }))
    );
    let text = m[0].to_string();
    assert!(text.contains("share no vertex"), "{text}");
    // One ID wrong: not in the mesh, and the real module in no edge.
    let mut wrong = good.clone();
    wrong[4] = 7;
    let m = check_id_map(&wrong, b.map(), &scene);
    assert!(m.contains(&Mismatch::NotInMesh { edge: 4, id: 7 }));
    assert!(m.contains(&Mismatch::NotInScene { id: good[4] }));
    // Short and duplicated.
    let mut short = good[..11].to_vec();
    short[1] = short[0];
    let m = check_id_map(&short, b.map(), &scene);
    assert_eq!(m[0], Mismatch::EdgeCount { map: 11, scene: 12 });
    assert_eq!(
        m[1],
        Mismatch::DuplicateId {
            id: good[0],
            edges: [0, 1]
        }
    );
}

#[test]
fn reads_the_wall_through_a_pseudo_terminal() {
    let t = Topology::wall();
    let sim = start_sim_relay(t.clone(), SimConfig::default()).unwrap();
    let path = sim.path().unwrap().to_string();
    let link = SerialLink::open(&path, 1_000_000).unwrap();
    let t0 = Instant::now();
    let mut b = Bridge::connect(link, BridgeConfig::default()).unwrap();
    let enumerate_s = t0.elapsed().as_secs_f64();
    assert_map_matches(&b, &t);
    assert!(check_id_map(&ids(&t), b.map(), &grid_scene(&t, 6, 6)).is_empty());
    let order = ids(&t);
    let n = 20;
    let t0 = Instant::now();
    for _ in 0..n {
        let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
        assert_eq!(f.frame.edges.len(), 60);
        assert_eq!(f.missing, 0, "sweep {}: {f:?}", f.sweep);
    }
    let fps = n as f64 / t0.elapsed().as_secs_f64();
    let report = sim.stop();
    // The same sweep on the simulated clock alone: the pty, paced to wall time, cannot beat it.
    let mut host = SimHost::new(
        MeshSim::new(t.clone(), SimConfig::default()).unwrap(),
        RequesterConfig::default(),
    );
    host.sim.advance(20_000);
    let s = host.sweep(Query::Lengths, 200_000, 2_000, 1_000_000);
    assert_eq!(s.records.len(), 60);
    let sim_fps = 1e6 / s.duration_us as f64;
    println!(
        "wall over {path}: enumerated 60 modules in {enumerate_s:.3} s, {fps:.1} frames/s \
         (one sweep on the simulated clock alone: {} us = {sim_fps:.0} frames/s), max sim lag {} us",
        s.duration_us, report.max_lag_us
    );
    assert!(
        fps < sim_fps * 1.05,
        "{fps} frames/s beats the simulated link"
    );
}

#[test]
fn faults_give_counted_gaps_never_a_panic() {
    let t = Topology::quad_grid(3, 3);
    let sim = start_sim_relay(t.clone(), SimConfig::default()).unwrap();
    let link = SerialLink::open(sim.path().unwrap(), 1_000_000).unwrap();
    let config = BridgeConfig {
        budget_us: Some(30_000),
        ..BridgeConfig::default()
    };
    let mut b = Bridge::connect(link, config).unwrap();
    assert_map_matches(&b, &t);
    sim.set_faults(0.003, 0.003);
    sim.set_usb_faults(0.002, 0.002);
    let order = ids(&t);
    let n = 40;
    let mut sweeps = BTreeSet::new();
    let mut missing = 0;
    for k in 0..n {
        let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
        assert_eq!(f.frame.seq, Some(k));
        assert_eq!(f.frame.edges.len(), 12);
        assert!(sweeps.insert(f.sweep), "sweep {} reused", f.sweep);
        assert_eq!(
            f.missing,
            f.frame.edges.iter().filter(|e| e.is_none()).count()
        );
        missing += f.missing;
    }
    let s = b.stats();
    // Clean again: complete frames come back without reconnecting.
    sim.set_faults(0.0, 0.0);
    sim.set_usb_faults(0.0, 0.0);
    let complete = (0..10).any(|_| b.next_frame(&order, Sensors::OuterInner).unwrap().missing == 0);
    let report = sim.stop();
    println!("faults: {s:?}; {report:?}");
    assert!(complete, "no complete frame after the faults were cleared");
    assert_eq!(s.frames, n);
    assert_eq!(s.missing_readings, missing as u64);
    assert!(report.usb_corrupted > 0 && report.usb_lost > 0);
    assert!(s.rejected_frames > 0, "{s:?}");
    assert!(s.missing_readings > 0, "{s:?}");
}

#[test]
fn an_unplugged_module_reads_null_and_comes_back_when_plugged_in() {
    let t = Topology::quad_grid(3, 3);
    let (host, relay_end) = pipe();
    let sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    let config = BridgeConfig {
        budget_us: Some(30_000),
        ..BridgeConfig::default()
    };
    let mut b = Bridge::connect(host, config).unwrap();
    let order = ids(&t);
    assert_eq!(
        b.next_frame(&order, Sensors::OuterInner).unwrap().missing,
        0
    );
    // Pull every cable of a module that is not the relay, in both directions.
    let victim = (0..t.modules.len()).find(|&i| i != t.relay).unwrap();
    let cables: Vec<(usize, u8, usize, u8)> = t.modules[victim]
        .ports
        .iter()
        .enumerate()
        .filter_map(|(p, l)| l.map(|l| (victim, p as u8, l.module, l.port)))
        .collect();
    assert!(!cables.is_empty());
    let plug = |loss: f64| {
        for &(i, p, j, q) in &cables {
            sim.set_link_faults(i, p, 0.0, loss);
            sim.set_link_faults(j, q, 0.0, loss);
        }
    };
    plug(1.0);
    let gone = (0..20).find_map(|_| {
        let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
        (f.frame.edges[victim].is_none()).then_some(f)
    });
    let gone = gone.expect("the unplugged module still reads");
    assert_eq!(gone.missing, 1, "only the unplugged module is missing");
    plug(0.0);
    // Neighbours hear its hello within one hello period (500 ms) and sweeps reach it again.
    let back = (0..200).any(|_| b.next_frame(&order, Sensors::OuterInner).unwrap().missing == 0);
    assert!(back, "the module did not come back: {:?}", b.stats());
    assert!(b.stats().missing_readings >= 1);
}

#[test]
fn garbage_from_the_relay_fails_connect_cleanly() {
    let (host, mut noise) = pipe();
    // Bytes that are not frames: a LCG stream with delimiters sprinkled in.
    let writer = std::thread::spawn(move || {
        let mut x: u32 = 12345;
        for _ in 0..200 {
            let chunk: Vec<u8> = (0..64)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    let b = (x >> 16) as u8;
                    if b < 16 { 0 } else { b }
                })
                .collect();
            if noise.write_all_bytes(&chunk).is_err() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    });
    let config = BridgeConfig {
        requester: RequesterConfig {
            timeout_us: 10_000,
            retries: 1,
            ..RequesterConfig::default()
        },
        connect_attempts: 2,
        ..BridgeConfig::default()
    };
    let err = match Bridge::connect(host, config) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("connected to noise"),
    };
    assert!(
        err.contains("did not answer identify after 2 attempts"),
        "{err}"
    );
    writer.join().unwrap();
}

#[test]
fn tables_read_before_every_hello_was_heard_are_read_again_at_connect() {
    use meshtwin_bridge::Fault;
    let t = Topology::quad_grid(3, 3);
    // A cable between two modules, neither the relay.
    let (i, p, j) = t
        .modules
        .iter()
        .enumerate()
        .filter(|&(i, _)| i != t.relay)
        .find_map(|(i, m)| {
            m.ports.iter().enumerate().find_map(|(p, l)| {
                l.as_ref()
                    .filter(|l| l.module != t.relay)
                    .map(|l| (i, p as u8, l.module))
            })
        })
        .unwrap();
    let (host, relay_end) = pipe();
    let sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    // Module j restarts while nothing gets from i to j on that cable: i's table lists j, j's
    // has nothing there, until the cable is whole again 300 ms on and j's next hello asks i.
    sim.set_link_faults(i, p, 0.0, 1.0);
    sim.inject(Fault::Restart { module: j });
    sim.schedule(
        std::time::Duration::from_millis(300),
        Fault::Replug { module: i },
    );
    let b = Bridge::connect(host, BridgeConfig::default()).unwrap();
    let tables = b
        .map()
        .modules
        .iter()
        .map(|(&id, m)| (id, m.neighbours))
        .collect();
    assert_eq!(b.map().problems(&tables), vec![]);
    assert_map_matches(&b, &t);
}

#[test]
fn a_module_whose_id_is_0_reads_and_an_edge_of_no_module_reads_null() {
    let mut t = Topology::quad_grid(3, 3);
    let zero = (0..t.modules.len()).find(|&i| i != t.relay).unwrap();
    t.modules[zero].id = 0;
    let (host, relay_end) = pipe();
    let _sim = start_sim_on_link(t.clone(), SimConfig::default(), relay_end).unwrap();
    let mut b = Bridge::connect(host, BridgeConfig::default()).unwrap();
    assert_map_matches(&b, &t);
    // The order of a matched scene: one edge had no module found for it.
    let mut order: Vec<Option<u64>> = ids(&t).into_iter().map(Some).collect();
    let unfound = (0..order.len()).find(|&k| k != zero).unwrap();
    let unfound_id = order[unfound].take().unwrap();
    let f = b.next_frame(&order, Sensors::OuterInner).unwrap();
    assert_eq!(f.missing, 1);
    assert_eq!(
        f.frame.edges[unfound], None,
        "an edge of no module reads null"
    );
    assert!(
        f.frame.edges[zero].is_some(),
        "module 0 reads like any other"
    );
    assert_eq!(
        b.stats().unexpected_records,
        1,
        "{unfound_id} is not in the order"
    );
}
