//! Sweeps: one request floods the tree, every module's record comes back exactly once.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::InstantMesh;
use meshtwin_firmware::host::{Event, MeshMap};
use meshtwin_firmware::packet::*;

/// A ring of `n` modules (port 0 to the next module's port 1) plus chords on ports 2/3.
fn ring_with_chords(n: usize) -> Vec<common::Cable> {
    let mut c: Vec<_> = (0..n).map(|i| ((i, 0), ((i + 1) % n, 1))).collect();
    for i in (0..n / 2).step_by(2) {
        c.push(((i, 2), (i + n / 2, 3)));
    }
    c
}

fn run_sweep(mesh: &mut InstantMesh, query: Query) -> (Vec<Record>, u8, usize) {
    mesh.events.clear();
    let sweep = mesh.host.sweep(query, 200_000, 2_000, mesh.now_us).unwrap();
    mesh.settle();
    let mut records = Vec::new();
    let mut last_flags = None;
    let mut batches = 0;
    for e in &mesh.events {
        if let Event::SweepBatch(b) = e {
            assert_eq!(b.sweep, sweep);
            batches += 1;
            records.extend(b.records.iter().copied());
            if b.flags & sweep_flags::LAST != 0 {
                last_flags = Some(b.flags);
            }
        }
    }
    (records, last_flags.expect("no last batch"), batches)
}

#[test]
fn a_sweep_collects_every_module_once_and_rebuilds_the_topology() {
    let n = 30;
    let ids: Vec<u64> = (0..n as u64).map(|i| 0xB000 + i).collect();
    let cables = ring_with_chords(n);
    let mut mesh = InstantMesh::new(&ids, &cables, 0);
    let (records, flags, batches) = run_sweep(&mut mesh, Query::Neighbours);
    assert_eq!(flags & sweep_flags::INCOMPLETE, 0);
    let got: BTreeSet<u64> = records.iter().map(|r| r.id).collect();
    assert_eq!(records.len(), n, "duplicates or losses");
    assert_eq!(got, ids.iter().copied().collect());
    // 30 neighbour records of 44 bytes need at least 3 frames of 11; with instant links every
    // parent link is idle, so records go up as they come (merging happens only under load,
    // see the simulator's tests).
    assert!((3..=n).contains(&batches), "{batches} batches");

    // The topology the computer builds from the records matches the cables.
    let tables: BTreeMap<u64, NeighbourTable> = records
        .iter()
        .map(|r| match r.data {
            RecordData::Neighbours(t) => (r.id, t),
            _ => panic!("wrong record kind"),
        })
        .collect();
    let map = MeshMap::build(ids[0], &tables);
    assert_eq!(map.modules.len(), n);
    assert_eq!(map.problems(&tables), vec![]);
    let mut links: BTreeSet<_> = map.links().into_iter().collect();
    for &((a, pa), (b, pb)) in &cables {
        assert!(links.remove(&((ids[a], pa), (ids[b], pb))));
        assert!(links.remove(&((ids[b], pb), (ids[a], pa))));
    }
    assert!(links.is_empty());
    // Breadth-first routes from the map reach the right modules.
    for (id, m) in &map.modules {
        let tag = mesh
            .host
            .send(&m.route, Message::Identify, mesh.now_us)
            .unwrap();
        mesh.settle();
        let got = mesh.events.iter().rev().find_map(|e| match e {
            Event::Reply {
                tag: t,
                message: Message::Reply(r),
                ..
            } if *t == tag => Some(r.id),
            _ => None,
        });
        assert_eq!(got, Some(*id));
    }
    // The ring's far side is n/2 hops away without chords; chords shorten it.
    let depth = map.modules.values().map(|m| m.depth).max().unwrap();
    assert!(depth < n / 2, "depth {depth}");

    // A second sweep (new number) works again; lengths records carry the head positions.
    mesh.advance(10_000);
    let (records, _, _) = run_sweep(&mut mesh, Query::Lengths);
    assert_eq!(records.len(), n);
    for r in &records {
        let RecordData::Lengths(l) = r.data else {
            panic!()
        };
        assert_eq!(l.status, [BandStatus::Ok; 4]);
        // Probe A on node 5 (819) and B on node 4 (655): cell 20, 41 mm.
        assert_eq!(l.extension, [4100; 4]);
        assert_eq!(l.length, 22_000 + 2 * 4100);
    }

    // A control sweep: every module answers, its controllers idle (no target was set).
    mesh.advance(10_000);
    let (records, _, _) = run_sweep(&mut mesh, Query::Control);
    assert_eq!(records.len(), n);
    for r in &records {
        let RecordData::Control(c) = r.data else {
            panic!("{r:?}")
        };
        assert!(
            c.bands
                .iter()
                .all(|b| b.state == meshtwin_firmware::control::ControlState::Idle && b.duty == 0)
        );
    }
}

#[test]
fn a_dead_subtree_ends_the_sweep_incomplete_within_its_budget() {
    let n = 8;
    let ids: Vec<u64> = (0..n as u64).map(|i| 0xC000 + i).collect();
    // A chain 0-1-2-...-7.
    let cables: Vec<_> = (0..n - 1).map(|i| ((i, 0), (i + 1, 1))).collect();
    let mut mesh = InstantMesh::new(&ids, &cables, 0);
    // Cut the far end silently: module 5 keeps module 6 as a neighbour but nothing arrives.
    mesh.links.remove(&(5, 0));
    mesh.links.remove(&(6, 1));
    mesh.events.clear();
    mesh.host
        .sweep(Query::Identity, 20_000, 1_000, mesh.now_us)
        .unwrap();
    mesh.settle();
    assert!(
        !mesh
            .events
            .iter()
            .any(|e| matches!(e, Event::SweepBatch(b) if b.flags & sweep_flags::LAST != 0))
    );
    mesh.advance(20_000);
    let mut ids_seen = BTreeSet::new();
    let mut last = None;
    for e in &mesh.events {
        if let Event::SweepBatch(b) = e {
            ids_seen.extend(b.records.iter().map(|r| r.id));
            if b.flags & sweep_flags::LAST != 0 {
                last = Some(b.flags);
            }
        }
    }
    assert_eq!(last, Some(sweep_flags::LAST | sweep_flags::INCOMPLETE));
    assert_eq!(ids_seen, ids[..6].iter().copied().collect());
}

#[test]
fn records_lost_to_a_full_buffer_mark_the_sweep_incomplete() {
    use meshtwin_firmware::frame::{FrameDecoder, encode_frame};
    use meshtwin_firmware::{Module, ModuleConfig};
    let cfg = |id| ModuleConfig {
        id,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    let mut relay = Module::new(cfg(1), None, 0);
    // The child on port 0 says hello, then the computer starts a sweep.
    relay.receive(
        0,
        &encode_frame(&Packet::Hello(Hello {
            id: 2,
            port: 1,
            answer: false,
        })),
        0,
    );
    let req = SweepRequest {
        sweep: 9,
        query: Query::Lengths,
        depth: 0,
        budget_us: 1_000_000,
        margin_us: 1_000,
    };
    relay.receive(USB_PORT, &encode_frame(&Packet::SweepRequest(req)), 0);
    let mut buf = vec![0u8; 64 * 1024];
    let _ = relay.pop_tx(0, &mut buf); // hello answer and the forwarded request
    let lengths = Lengths {
        status: [BandStatus::Ok; 4],
        extension: [1; 4],
        length: 2,
        bend: [0, 0],
    };
    let mut sent = 0u64;
    // The child floods full batches while nobody reads the relay's USB output.
    for k in 0..60u64 {
        let records = (0..21u64)
            .map(|j| Record {
                id: 100 + k * 21 + j,
                data: RecordData::Lengths(lengths),
            })
            .collect::<Vec<_>>();
        sent += records.len() as u64;
        let batch = SweepReply {
            sweep: 9,
            query: Query::Lengths,
            flags: 0,
            records: heapless::Vec::from_slice(&records).unwrap(),
        };
        relay.receive(0, &encode_frame(&Packet::SweepReply(batch)), 1);
    }
    assert!(relay.stats().tx_dropped > 0, "the USB buffer never filled");
    let mut out = Vec::new();
    let n = relay.pop_tx(USB_PORT, &mut buf);
    out.extend_from_slice(&buf[..n]);
    let last = SweepReply {
        sweep: 9,
        query: Query::Lengths,
        flags: sweep_flags::LAST,
        records: heapless::Vec::new(),
    };
    relay.receive(0, &encode_frame(&Packet::SweepReply(last)), 2);
    let n = relay.pop_tx(USB_PORT, &mut buf);
    out.extend_from_slice(&buf[..n]);
    let mut d = FrameDecoder::new();
    let (mut got, mut final_flags) = (0u64, None);
    for b in out {
        if let Some(Ok(Packet::SweepReply(r))) = d.push(b) {
            got += r.records.len() as u64;
            if r.flags & sweep_flags::LAST != 0 {
                final_flags = Some(r.flags);
            }
        }
    }
    assert!(got < sent + 1, "{got} of {}", sent + 1);
    assert_eq!(
        final_flags,
        Some(sweep_flags::LAST | sweep_flags::INCOMPLETE)
    );
}

/// A module that has heard a neighbour's hello on ports 0 and 1 (IDs 2 and 3), its answers
/// drained.
fn module_with_two_neighbours(cfg: meshtwin_firmware::ModuleConfig) -> meshtwin_firmware::Module {
    use meshtwin_firmware::frame::encode_frame;
    let mut m = meshtwin_firmware::Module::new(cfg, None, 0);
    for p in 0..2u8 {
        let hello = Hello {
            id: 2 + p as u64,
            port: 0,
            answer: false,
        };
        m.receive(p, &encode_frame(&Packet::Hello(hello)), 0);
    }
    let mut buf = vec![0u8; 4096];
    for p in 0..2 {
        while m.pop_tx(p, &mut buf) != 0 {}
    }
    m
}

#[test]
fn a_sweep_is_not_forwarded_beyond_the_deepest_routable_module_and_says_so() {
    use meshtwin_firmware::ModuleConfig;
    use meshtwin_firmware::frame::{FrameDecoder, encode_frame};
    use meshtwin_firmware::module::MAX_SWEEP_DEPTH;
    let cfg = ModuleConfig {
        id: 1,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    for (depth, forwarded) in [(MAX_SWEEP_DEPTH - 1, true), (MAX_SWEEP_DEPTH, false)] {
        let mut m = module_with_two_neighbours(cfg);
        let mut buf = vec![0u8; 4096];
        let req = SweepRequest {
            sweep: 3,
            query: Query::Identity,
            depth,
            budget_us: 100_000,
            margin_us: 1_000,
        };
        m.receive(0, &encode_frame(&Packet::SweepRequest(req)), 10);
        while m.poll(20).is_some() {}
        let mut packets = |port| {
            let n = m.pop_tx(port, &mut buf);
            let mut d = FrameDecoder::new();
            buf[..n]
                .iter()
                .filter_map(|&b| d.push(b).and_then(Result::ok))
                .collect::<Vec<_>>()
        };
        let down = packets(1);
        let up = packets(0);
        assert_eq!(
            down.iter()
                .any(|p| matches!(p, Packet::SweepRequest(r) if r.depth == depth + 1)),
            forwarded,
            "depth {depth}: {down:?}"
        );
        let last = up.iter().find_map(|p| match p {
            Packet::SweepReply(r) if r.flags & sweep_flags::LAST != 0 => Some(r.flags),
            _ => None,
        });
        let expected = (!forwarded).then_some(sweep_flags::LAST | sweep_flags::INCOMPLETE);
        assert_eq!(last, expected, "depth {depth}");
    }
}

#[test]
fn a_late_copy_of_an_older_sweep_does_not_displace_the_running_one() {
    use meshtwin_firmware::ModuleConfig;
    use meshtwin_firmware::frame::{FrameDecoder, encode_frame};
    let cfg = ModuleConfig {
        id: 1,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    let mut m = module_with_two_neighbours(cfg);
    let mut buf = vec![0u8; 4096];
    let request = |sweep| {
        encode_frame(&Packet::SweepRequest(SweepRequest {
            sweep,
            query: Query::Identity,
            depth: 0,
            budget_us: 100_000,
            margin_us: 1_000,
        }))
    };
    // Sweep 10 from port 0; then the first copy of the abandoned sweep 9 reaches port 1.
    m.receive(0, &request(10), 10);
    m.receive(1, &request(9), 20);
    let last = SweepReply {
        sweep: 10,
        query: Query::Identity,
        flags: sweep_flags::LAST,
        records: heapless::Vec::new(),
    };
    m.receive(1, &encode_frame(&Packet::SweepReply(last)), 30);
    while m.poll(40).is_some() {}
    let n = m.pop_tx(0, &mut buf);
    let mut d = FrameDecoder::new();
    let replies: Vec<_> = buf[..n]
        .iter()
        .filter_map(|&b| match d.push(b) {
            Some(Ok(Packet::SweepReply(r))) => Some((r.sweep, r.flags, r.records.len())),
            _ => None,
        })
        .collect();
    assert_eq!(replies, vec![(10, sweep_flags::LAST, 1)]);
}

#[test]
fn a_sweep_number_the_relay_declines_ends_the_sweep_incomplete() {
    use meshtwin_firmware::host::{Requester, RequesterConfig};
    let n = 6;
    let ids: Vec<u64> = (0..n as u64).map(|i| 0xC000 + i).collect();
    let mut mesh = InstantMesh::new(&ids, &ring_with_chords(n), 0);
    let (records, flags, _) = run_sweep(&mut mesh, Query::Identity);
    assert_eq!((records.len(), flags), (n, sweep_flags::LAST));
    // The computer's program restarts at once and numbers its sweeps from 1 again: within
    // the relay's memory of sweep 1, so the relay declines it and nothing is read.
    mesh.host = Requester::new(RequesterConfig::default());
    let (records, flags, _) = run_sweep(&mut mesh, Query::Identity);
    assert!(records.is_empty());
    assert_ne!(flags & sweep_flags::INCOMPLETE, 0, "flags {flags:#04x}");
    assert_ne!(flags & sweep_flags::DECLINE, 0, "flags {flags:#04x}");
    // The next number is new to every module.
    let (records, flags, _) = run_sweep(&mut mesh, Query::Identity);
    assert_eq!((records.len(), flags), (n, sweep_flags::LAST));
    // A restart that numbers from elsewhere (the bridge takes its clock's milliseconds) is
    // answered at once, across the wrap of the 16-bit numbers as well.
    mesh.host = Requester::with_first_sweep(RequesterConfig::default(), u16::MAX);
    for _ in 0..2 {
        let (records, flags, _) = run_sweep(&mut mesh, Query::Identity);
        assert_eq!((records.len(), flags), (n, sweep_flags::LAST));
    }
}

#[test]
fn a_sweep_reply_of_another_query_is_stray_and_does_not_end_the_sweep() {
    use meshtwin_firmware::frame::encode_frame;
    use meshtwin_firmware::host::{Requester, RequesterConfig};
    let mut host = Requester::new(RequesterConfig::default());
    let sweep = host.sweep(Query::Control, 200_000, 2_000, 0).unwrap();
    let reply = |query, records: &[Record]| {
        encode_frame(&Packet::SweepReply(SweepReply {
            sweep,
            query,
            flags: sweep_flags::LAST,
            records: heapless::Vec::from_slice(records).unwrap(),
        }))
    };
    let feed = |host: &mut Requester, wire: &[u8]| {
        let events: Vec<Event> = wire
            .iter()
            .filter_map(|&b| host.receive_byte(b, 10))
            .collect();
        events
    };
    // The number of the running sweep, but records of another kind (a module's reply to a
    // sweep of the same number from before a restart, or a faulty one): not this sweep's
    // answer, so it neither ends it nor passes for a complete sweep of no record.
    let identity = Record {
        id: 7,
        data: RecordData::Identity(Identity {
            kind: ModuleKind::Sensing,
            firmware: [0, 2],
            bands: 0x0F,
            uptime_ms: 5,
        }),
    };
    let events = feed(&mut host, &reply(Query::Identity, &[identity]));
    assert!(
        matches!(events.as_slice(), [Event::Stray(Packet::SweepReply(_))]),
        "{events:?}"
    );
    // The sweep's own reply still ends it.
    let control = Record {
        id: 7,
        data: RecordData::Control(ControlStatus {
            bands: [BandControl {
                state: meshtwin_firmware::control::ControlState::Idle,
                target: 0,
                duty: 0,
            }; 4],
        }),
    };
    let events = feed(&mut host, &reply(Query::Control, &[control]));
    assert!(
        matches!(events.as_slice(), [Event::SweepBatch(b)] if b.records.len() == 1),
        "{events:?}"
    );
    assert_eq!(host.next_deadline_us(), None);
}
