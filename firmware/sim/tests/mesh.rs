//! The simulated mesh end to end: discovery, polling with real timing, sweeps, faults.

use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::packet::*;
use meshtwin_meshsim::{MeshSim, SimConfig, SimHost, Topology};

fn host(t: Topology, config: SimConfig) -> SimHost {
    let mut h = SimHost::new(MeshSim::new(t, config).unwrap(), RequesterConfig::default());
    // Hellos at start, answered at once.
    h.sim.advance(5_000);
    h
}

#[test]
fn the_wall_is_discovered_and_read_by_sweep_and_by_polling() {
    let mut h = host(Topology::wall(), SimConfig::default());
    let topo = h.sim.topology().clone();
    let map = h.discover(200_000).expect("discovery");
    assert_eq!(map.modules.len(), 60);
    // Every cable of the description is found from both ends, and nothing else.
    let mut links: Vec<_> = map.links();
    links.sort();
    let mut expect = Vec::new();
    for (i, m) in topo.modules.iter().enumerate() {
        for (p, l) in m.ports.iter().enumerate() {
            if let Some(l) = l {
                expect.push(((m.id, p as u8), (topo.modules[l.module].id, l.port)));
            }
        }
        let _ = i;
    }
    expect.sort();
    assert_eq!(links, expect);
    // The paper's polled breadth-first enumeration finds the same map.
    let (polled, failed) = h.enumerate_polled(100_000);
    assert!(failed.is_empty());
    assert_eq!(polled.modules.len(), 60);
    for (id, m) in &polled.modules {
        assert_eq!(m.neighbours, map.modules[id].neighbours);
        assert_eq!(m.depth, map.modules[id].depth);
    }

    // Band model: module i has all bands at 20 + (i % 50) * 2 mm.
    h.sim.set_band_source(Box::new(|i, _, _| {
        [0.020 + (i % 50) as f64 * 0.002 + 0.0005; 4]
    }));
    h.sim.advance(10_000);
    let s = h.sweep(Query::Lengths, 100_000, 2_000, 200_000);
    assert_eq!(s.last_flags, Some(sweep_flags::LAST));
    assert_eq!(s.records.len(), 60);
    // Under load records are merged: far fewer frames than records reach the computer.
    assert!(s.batches * 2 < s.records.len(), "{} batches", s.batches);
    for r in &s.records {
        let i = topo.modules.iter().position(|m| m.id == r.id).unwrap();
        let RecordData::Lengths(l) = r.data else {
            panic!()
        };
        // 20.5 mm + 2k mm lies in cell 10 + k, centre 21 + 2k mm.
        let e = (2100 + (i % 50) * 200) as u16;
        assert_eq!(l.extension, [e; 4], "module {i}");
    }

    // Polling: round trip grows with depth, by at least one frame time per hop each way.
    let mut by_depth = std::collections::BTreeMap::<usize, u64>::new();
    for m in map.modules.values() {
        let (reply, rtt) = h
            .request(&m.route, Message::ReadLengths, 100_000)
            .expect("reply");
        assert!(matches!(
            reply,
            Message::Reply(Record {
                data: RecordData::Lengths(_),
                ..
            })
        ));
        by_depth.entry(m.depth).or_insert(rtt);
    }
    let depths: Vec<_> = by_depth.iter().collect();
    for w in depths.windows(2) {
        let (d0, t0) = w[0];
        let (d1, t1) = w[1];
        let per_hop = (t1 - t0) / (d1 - d0) as u64;
        // Request >= 13 bytes, reply >= 32 bytes at 10 us per byte, both growing by 2 bytes
        // per hop (hop list and return path), stored and forwarded at every module.
        assert!(
            per_hop > 400 && per_hop < 1_500,
            "per hop {per_hop} us at depth {d1}"
        );
    }
}

#[test]
fn retries_recover_commands_on_a_noisy_mesh() {
    let cfg = SimConfig {
        corruption: 5e-4,
        loss: 2e-4,
        seed: 9,
        ..SimConfig::default()
    };
    let mut h = host(Topology::quad_grid(3, 4), cfg);
    h.sim.advance(600_000); // hellos repeat, so every link is known despite faults
    h.requester = meshtwin_firmware::host::Requester::new(RequesterConfig {
        timeout_us: 20_000,
        retries: 8,
        sweep_slack_us: 10_000,
    });
    let map = h.discover(100_000).expect("discovery on a noisy mesh");
    let mut ok = 0;
    for _ in 0..5 {
        for m in map.modules.values() {
            if h.request(&m.route, Message::Identify, 1_000_000).is_some() {
                ok += 1;
            }
        }
    }
    assert_eq!(ok, 5 * map.modules.len());
    let bad: u32 = (0..h.sim.topology().modules.len())
        .map(|i| h.sim.module(i).stats().frames_bad)
        .sum();
    let corrupted: u64 = (0..h.sim.topology().modules.len())
        .flat_map(|i| (0..4).map(move |p| (i, p)))
        .map(|(i, p)| h.sim.link_stats(i, p).corrupted)
        .sum();
    assert!(
        corrupted > 0 && bad > 0,
        "faults were injected: {corrupted} bytes, {bad} frames"
    );
}

#[test]
fn link_timing_follows_the_baud_rate() {
    // Two modules: identify the far one; one byte is 10 bits.
    for baud in [115_200u32, 1_000_000] {
        let cfg = SimConfig {
            baud,
            processing_ns: 0,
            usb_bytes_per_s: 1_000_000_000,
            ..SimConfig::default()
        };
        let mut h = host(Topology::quad_grid(2, 2), cfg);
        let (_, rtt_relay) = h.request(&[], Message::Identify, 1_000_000).unwrap();
        let relay = h.sim.topology().relay;
        let port = h.sim.topology().modules[relay]
            .ports
            .iter()
            .position(|p| p.is_some())
            .unwrap() as u8;
        let (_, rtt_far) = h.request(&[port], Message::Identify, 1_000_000).unwrap();
        // Request body 9 bytes + CRC + COBS + delimiter = 13 bytes; identity reply 27 + 4 = 31.
        let expect_us = (13 + 31) as f64 * 10.0 / baud as f64 * 1e6;
        let got = (rtt_far - rtt_relay) as f64;
        assert!(
            (got - expect_us).abs() < 2.0,
            "{baud} baud: {got} us vs {expect_us} us"
        );
    }
}

#[test]
fn an_actuated_module_drives_its_bands_to_targets_set_over_the_mesh() {
    let mut t = Topology::quad_grid(3, 3);
    let target_index = 0;
    t.modules[target_index].kind = ModuleKind::Actuated;
    let id = t.modules[target_index].id;
    let mut h = host(t, SimConfig::default());
    let map = h.discover(100_000).unwrap();
    let route = map.modules[&id].route.clone();
    h.sim.advance(20_000);
    let targets = Targets {
        mask: 0b0011,
        extension: [9_000, 7_000, 0, 0],
        timeout_ms: 5_000,
    };
    let (ack, _) = h
        .request(&route, Message::SetTargets(targets), 100_000)
        .unwrap();
    assert_eq!(
        ack,
        Message::Ack {
            id,
            command: mtype::SET_TARGETS
        }
    );
    // A sensing module refuses.
    let other = map
        .modules
        .iter()
        .find(|(k, _)| **k != id)
        .unwrap()
        .1
        .route
        .clone();
    let (nack, _) = h
        .request(&other, Message::SetTargets(targets), 100_000)
        .unwrap();
    assert!(matches!(
        nack,
        Message::Nack {
            code: NackCode::NotActuated,
            ..
        }
    ));
    h.sim.advance(3_000_000);
    let e = h.sim.band_extensions(target_index);
    assert!((e[0] - 0.090).abs() <= 0.002, "band 0 at {} m", e[0]);
    assert!((e[1] - 0.070).abs() <= 0.002, "band 1 at {} m", e[1]);
    assert!((e[2] - 0.050).abs() < 1e-9, "band 2 moved to {} m", e[2]);
    let (reply, _) = h.request(&route, Message::ReadLengths, 100_000).unwrap();
    let Message::Reply(Record {
        data: RecordData::Lengths(l),
        ..
    }) = reply
    else {
        panic!()
    };
    assert!(
        (l.extension[0] as i32 - 9_000).abs() <= 100,
        "{:?}",
        l.extension
    );
    assert!(
        (l.extension[1] as i32 - 7_000).abs() <= 100,
        "{:?}",
        l.extension
    );
}

#[test]
fn a_dead_link_is_routed_around_by_rediscovery() {
    let mut h = host(Topology::quad_grid(3, 3), SimConfig::default());
    let map = h.discover(100_000).unwrap();
    // Kill both directions of one of the relay's cables.
    let relay = h.sim.topology().relay;
    let port = h.sim.topology().modules[relay]
        .ports
        .iter()
        .position(|p| p.is_some())
        .unwrap() as u8;
    let far = h.sim.topology().modules[relay].ports[port as usize].unwrap();
    h.sim.set_link_faults(relay, port, 0.0, 1.0);
    h.sim.set_link_faults(far.module, far.port, 0.0, 1.0);
    // After three hello periods the neighbour is forgotten on both ends.
    h.sim.advance(2_000_000);
    let map2 = h.discover(100_000).unwrap();
    assert_eq!(
        map2.modules.len(),
        map.modules.len(),
        "mesh still connected"
    );
    assert!(
        map2.modules
            .values()
            .all(|m| m.route.first() != Some(&port))
    );
    assert!(map2.modules[&h.sim.module(relay).id()].neighbours.ports[port as usize].is_none());
    for (id, m) in &map2.modules {
        let (r, _) = h.request(&m.route, Message::Identify, 100_000).unwrap();
        assert!(matches!(r, Message::Reply(Record { id: got, .. }) if got == *id));
    }
}

fn uptime_ms(h: &mut SimHost, route: &[u8]) -> u32 {
    match h.request(route, Message::Identify, 1_000_000) {
        Some((
            Message::Reply(Record {
                data: RecordData::Identity(i),
                ..
            }),
            _,
        )) => i.uptime_ms,
        other => panic!("no identity from {route:?}: {other:?}"),
    }
}

#[test]
fn a_restarted_relay_forgets_its_state_and_relearns_its_neighbours() {
    let t = Topology::quad_grid(3, 3);
    let relay = t.relay;
    let mut h = host(t.clone(), SimConfig::default());
    h.sim.advance(1_200_000);
    let before = uptime_ms(&mut h, &[]);
    assert!(before >= 1_200, "uptime {before} ms after 1.2 s");
    assert_eq!(
        h.sim
            .module(relay)
            .neighbours()
            .ports
            .iter()
            .flatten()
            .count(),
        t.degree(relay)
    );
    assert!(h.sim.restart_module(relay));
    assert!(!h.sim.restart_module(t.modules.len()));
    assert_eq!(h.sim.disturbances(), (1, 0));
    // Forgotten at once: no neighbours, no counters, uptime from 0.
    assert!(
        h.sim
            .module(relay)
            .neighbours()
            .ports
            .iter()
            .all(|p| p.is_none())
    );
    assert_eq!(h.sim.module(relay).stats().frames_in, 0);
    let after = uptime_ms(&mut h, &[]);
    assert!(
        after < before,
        "uptime {after} ms after a restart, {before} ms before"
    );
    // Its first hellos ask its neighbours to answer at once (their entries for it did not
    // change, so they would otherwise wait for their next period, up to 500 ms): a hello round
    // trip later the whole mesh is back. (On the board USB enumeration alone takes longer.)
    h.sim.advance(2_000);
    let s = h.sweep(Query::Lengths, 50_000, 2_000, 200_000);
    assert_eq!(s.records.len(), t.modules.len());
    assert_eq!(s.last_flags, Some(sweep_flags::LAST));
}

#[test]
fn swapped_cables_are_relearnt_from_hellos() {
    let t = Topology::quad_grid(3, 3);
    let mut h = host(t.clone(), SimConfig::default());
    h.sim.advance(600_000);
    // Two cabled ports of one module that is not the relay: swap their plugs.
    let m = (0..t.modules.len())
        .find(|&i| i != t.relay && t.degree(i) >= 2)
        .unwrap();
    let ports: Vec<u8> = (0..4u8)
        .filter(|&p| t.modules[m].ports[p as usize].is_some())
        .collect();
    let (p, q) = (ports[0], ports[1]);
    let (fp, fq) = (
        t.modules[m].ports[p as usize].unwrap(),
        t.modules[m].ports[q as usize].unwrap(),
    );
    h.sim.swap_cables((m, p), (m, q)).unwrap();
    assert_eq!(h.sim.disturbances(), (0, 1));
    let now = h.sim.topology().clone();
    now.validate().unwrap();
    assert_eq!(now.modules[m].ports[p as usize], Some(fq));
    assert_eq!(now.modules[m].ports[q as usize], Some(fp));
    assert!(h.sim.swap_cables((m, 9), (m, q)).is_err());
    // Within one hello period plus the expiry of the old entries, every table tells the truth.
    h.sim.advance(2_000_000);
    let id = |i: usize| t.modules[i].id;
    let table = h.sim.module(m).neighbours();
    assert_eq!(
        table.ports[p as usize].map(|n| (n.id, n.port)),
        Some((id(fq.module), fq.port))
    );
    assert_eq!(
        table.ports[q as usize].map(|n| (n.id, n.port)),
        Some((id(fp.module), fp.port))
    );
    let far = h.sim.module(fp.module).neighbours();
    assert_eq!(
        far.ports[fp.port as usize].map(|n| (n.id, n.port)),
        Some((id(m), q))
    );
    let map = h.discover(100_000).unwrap();
    assert_eq!(map.modules.len(), t.modules.len());
}
