//! Property test of source routing: along any walk through a random mesh, a command reaches
//! the module at the walk's end and its reply comes back along the return path.

mod common;

use common::InstantMesh;
use meshtwin_firmware::host::Event;
use meshtwin_firmware::packet::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// A random connected mesh: a random tree plus extra cables, at most four ports per module.
fn mesh_strategy() -> impl Strategy<Value = (usize, Vec<common::Cable>)> {
    (2usize..14, any::<u64>()).prop_map(|(n, seed)| {
        use rand::rngs::SmallRng;
        use rand::{RngExt, SeedableRng};
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut free: Vec<Vec<u8>> = (0..n).map(|_| vec![0, 1, 2, 3]).collect();
        for f in &mut free {
            for i in (1..4).rev() {
                let j = rng.random_range(0..=i);
                f.swap(i, j);
            }
        }
        let mut cables = Vec::new();
        for i in 1..n {
            // Attach to a random earlier module with a free port.
            let cands: Vec<usize> = (0..i).filter(|&j| !free[j].is_empty()).collect();
            let j = cands[rng.random_range(0..cands.len())];
            let (pi, pj) = (free[i].pop().unwrap(), free[j].pop().unwrap());
            cables.push(((i, pi), (j, pj)));
        }
        for _ in 0..n {
            let (a, b) = (rng.random_range(0..n), rng.random_range(0..n));
            if a != b && !free[a].is_empty() && !free[b].is_empty() {
                let (pa, pb) = (free[a].pop().unwrap(), free[b].pop().unwrap());
                cables.push(((a, pa), (b, pb)));
            }
        }
        (n, cables)
    })
}

proptest! {
    #![proptest_config(Config { cases: 48, rng_seed: RngSeed::Fixed(7), failure_persistence: None, ..Config::default() })]

    #[test]
    fn commands_reach_the_end_of_any_walk_and_replies_return(
        (n, cables) in mesh_strategy(),
        walk_seed in any::<u64>(),
        steps in 0usize..20,
    ) {
        use rand::rngs::SmallRng;
        use rand::{RngExt, SeedableRng};
        let ids: Vec<u64> = (0..n as u64).map(|i| 0xA000 + i).collect();
        let mut mesh = InstantMesh::new(&ids, &cables, 0);
        // Every module learnt its neighbours (id and far port) from hellos.
        for &((a, pa), (b, pb)) in &cables {
            let t = mesh.modules[a].neighbours();
            prop_assert_eq!(t.ports[pa as usize], Some(Neighbour { id: ids[b], port: pb }));
        }
        let mut rng = SmallRng::seed_from_u64(walk_seed);
        let mut at = 0usize;
        let mut route = Vec::new();
        for _ in 0..steps {
            let exits: Vec<_> = cables
                .iter()
                .flat_map(|&(x, y)| [(x, y), (y, x)])
                .filter(|((m, _), _)| *m == at)
                .collect();
            let ((_, p), (next, _)) = exits[rng.random_range(0..exits.len())];
            route.push(p);
            at = next;
        }
        let tag = mesh.host.send(&route, Message::Identify, mesh.now_us).unwrap();
        mesh.settle();
        let reply = mesh.events.iter().find_map(|e| match e {
            Event::Reply { tag: t, message: Message::Reply(r), .. } if *t == tag => Some(*r),
            _ => None,
        });
        prop_assert_eq!(reply.map(|r| r.id), Some(ids[at]), "route {:?}", route);
    }
}

#[test]
fn a_route_over_a_missing_link_returns_a_route_error() {
    // 0 --(0,1)-- 1 ; module 1 has nothing on port 3.
    let mut mesh = InstantMesh::new(&[10, 11], &[((0, 0), (1, 1))], 0);
    let tag = mesh
        .host
        .send(&[0, 3], Message::Identify, mesh.now_us)
        .unwrap();
    mesh.settle();
    let e = mesh
        .events
        .iter()
        .find(|e| matches!(e, Event::Reply { tag: t, .. } if *t == tag));
    match e {
        Some(Event::Reply { message, .. }) => assert_eq!(
            *message,
            Message::RouteError {
                id: 11,
                hop: 1,
                port: 3,
                code: RouteErrorCode::NoLink
            }
        ),
        other => panic!("expected a route error, got {other:?}"),
    }
}

#[test]
fn unanswered_commands_are_retried_then_reported_failed() {
    use meshtwin_firmware::host::{Requester, RequesterConfig};
    let mut r = Requester::new(RequesterConfig {
        timeout_us: 100,
        retries: 2,
        sweep_slack_us: 0,
    });
    let tag = r.send(&[1], Message::ReadLengths, 0).unwrap();
    let mut buf = [0u8; 256];
    let first = r.pop_tx(&mut buf);
    assert!(first > 0);
    let sent = buf[..first].to_vec();
    assert_eq!(r.poll(50), None);
    assert_eq!(r.poll(100), None);
    assert_eq!(
        r.pop_tx(&mut buf),
        first,
        "first retry resends the same frame"
    );
    assert_eq!(&buf[..first], &sent[..]);
    assert_eq!(r.poll(200), None);
    assert_eq!(r.pop_tx(&mut buf), first, "second retry");
    assert_eq!(
        r.poll(300),
        Some(Event::Failed {
            tag,
            route: Hops::from_slice(&[1]).unwrap()
        })
    );
    assert_eq!(r.in_flight(), 0);
}

/// A module whose four UART links are up (it heard a hello on each) and whose USB port leads to
/// the computer (a frame came in on it: it is the relay), its output drained.
fn linked_module() -> meshtwin_firmware::Module {
    use meshtwin_firmware::{Module, ModuleConfig, encode_frame};
    let mut m = Module::new(
        ModuleConfig {
            id: 0x51,
            kind: ModuleKind::Sensing,
            bands: 0x0F,
        },
        None,
        0,
    );
    for p in 0..UART_PORTS as u8 {
        let h = encode_frame(&Packet::Hello(Hello {
            id: 0x100 + p as u64,
            port: 1,
            answer: false,
        }));
        m.receive(p, &h, 0);
    }
    let identify = Packet::Routed(Routed {
        tag: 1,
        hop: 0,
        route: Hops::new(),
        ret: Hops::new(),
        message: Message::Identify,
    });
    m.receive(USB_PORT, &encode_frame(&identify), 0);
    let mut buf = [0u8; 256];
    for p in 0..PORT_COUNT as u8 {
        while m.pop_tx(p, &mut buf) != 0 {}
    }
    m
}

proptest! {
    #![proptest_config(Config { cases: 256, rng_seed: RngSeed::Fixed(11), failure_persistence: None, ..Config::default() })]

    /// A module passes a routed packet on by patching the received bytes: the frame it sends
    /// is exactly the encoding of the packet with the hop counter advanced and the in-port
    /// appended to the return path (or nothing, counted as dropped, when that path is full).
    #[test]
    fn a_forwarded_frame_is_the_packet_with_hop_and_return_path_advanced(
        tag in any::<u16>(),
        route in common::hops_strategy(MAX_HOPS + 1),
        ret in prop_oneof![
            4 => common::hops_strategy(MAX_HOPS + 1),
            1 => Just(Hops::from_slice(&[2u8; MAX_HOPS]).unwrap()),
        ],
        message in common::message_strategy(),
        at in any::<prop::sample::Index>(),
        in_port in 0u8..=USB_PORT,
    ) {
        use meshtwin_firmware::encode_frame;
        prop_assume!(!route.is_empty());
        let hop = at.index(route.len()) as u8;
        let p = Routed { tag, hop, route, ret, message };
        let mut m = linked_module();
        let before = *m.stats();
        m.receive(in_port, &encode_frame(&Packet::Routed(p.clone())), 10);
        prop_assert_eq!(m.stats().frames_in, before.frames_in + 1);
        let out = p.route[hop as usize];
        let mut expected = p.clone();
        expected.hop += 1;
        let mut buf = vec![0u8; 4096];
        let n = m.pop_tx_frame(out, &mut buf);
        if expected.ret.push(in_port).is_ok() {
            prop_assert_eq!(&buf[..n], &encode_frame(&Packet::Routed(expected))[..]);
            prop_assert_eq!(m.stats().forwarded, before.forwarded + 1);
        } else {
            prop_assert_eq!(n, 0);
            prop_assert_eq!(m.stats().dropped, before.dropped + 1);
        }
        for q in 0..PORT_COUNT as u8 {
            prop_assert_eq!(m.tx_len(q), 0, "port {}", q);
        }
    }
}

#[test]
fn the_longest_route_the_requester_takes_is_answered() {
    use meshtwin_firmware::host::RequestError;
    // Two modules: back and forth between them, 127 hops end at module 1.
    let mut mesh = InstantMesh::new(&[20, 21], &[((0, 1), (1, 0))], 0);
    let route: Vec<u8> = (0..MAX_HOPS - 1).map(|i| [1, 0][i % 2]).collect();
    let tag = mesh
        .host
        .send(&route, Message::Identify, mesh.now_us)
        .unwrap();
    mesh.settle();
    let reply = mesh.events.iter().find_map(|e| match e {
        Event::Reply {
            tag: t,
            message: Message::Reply(r),
            ..
        } if *t == tag => Some(r.id),
        _ => None,
    });
    assert_eq!(reply, Some(21));
    // One more hop leaves the target no room for the port its reply goes out on.
    let mut longer = route.clone();
    longer.push(1);
    assert_eq!(
        mesh.host.send(&longer, Message::Identify, mesh.now_us),
        Err(RequestError::BadRoute)
    );
}

#[test]
fn a_route_out_of_the_usb_port_of_a_module_that_is_not_the_relay_returns_a_route_error() {
    // 0 --(0,1)-- 1 ; only module 0 is on USB. Framed by hand: the Requester refuses it.
    let mut mesh = InstantMesh::new(&[10, 11], &[((0, 0), (1, 1))], 0);
    assert_eq!(
        mesh.host.send(&[0, USB_PORT, 2], Message::Identify, 0),
        Err(meshtwin_firmware::host::RequestError::BadRoute)
    );
    let command = Packet::Routed(Routed {
        tag: 77,
        hop: 0,
        route: Hops::from_slice(&[0, USB_PORT, 2]).unwrap(),
        ret: Hops::new(),
        message: Message::Identify,
    });
    let frame = meshtwin_firmware::encode_frame(&command);
    let now = mesh.now_us;
    mesh.modules[0].receive(USB_PORT, &frame, now);
    mesh.settle();
    let reply = mesh.events.iter().find_map(|e| match e {
        Event::Stray(Packet::Routed(r)) if r.tag == 77 => Some(r.message),
        _ => None,
    });
    assert_eq!(
        reply,
        Some(Message::RouteError {
            id: 11,
            hop: 1,
            port: USB_PORT,
            code: RouteErrorCode::NoLink
        })
    );
    assert_eq!(mesh.modules[1].tx_len(USB_PORT), 0);
}

#[test]
fn retries_due_while_the_output_is_full_wait_even_with_a_zero_timeout() {
    use meshtwin_firmware::host::{RequestError, Requester, RequesterConfig};
    let mut r = Requester::new(RequesterConfig {
        timeout_us: 0,
        retries: 2,
        sweep_slack_us: 0,
    });
    let tag = r.send(&[1], Message::ReadLengths, 0).unwrap();
    // Nobody drains the output: sweeps fill it until it refuses more.
    let mut filled = false;
    for _ in 0..10_000 {
        if r.sweep(Query::Lengths, 1, 0, 0) == Err(RequestError::Busy) {
            filled = true;
            break;
        }
    }
    assert!(filled);
    // The retry cannot be queued: poll returns (no event yet) instead of retrying at once for
    // ever, and the command is still in flight.
    let mut events = Vec::new();
    while let Some(e) = r.poll(10) {
        events.push(e);
        assert!(events.len() < 100, "{events:?}");
    }
    assert_eq!(r.in_flight(), 1);
    assert!(r.next_deadline_us().is_some_and(|t| t > 10));
    // Drained, the retries go out and the command fails after them.
    let mut buf = [0u8; 16 * 1024];
    while r.pop_tx(&mut buf) != 0 {}
    let mut failed = false;
    for now in 11..100 {
        while let Some(e) = r.poll(now) {
            failed |= matches!(e, Event::Failed { tag: t, .. } if t == tag);
        }
    }
    assert!(failed);
}

#[test]
fn dropped_packets_are_counted_with_their_reason() {
    use meshtwin_firmware::encode_frame;
    use meshtwin_firmware::module::DropReason;
    let mut m = linked_module();
    // A reply whose route ends here.
    let reply = Packet::Routed(Routed {
        tag: 5,
        hop: 0,
        route: Hops::new(),
        ret: Hops::new(),
        message: Message::Ack {
            id: 9,
            command: mtype::STOP,
        },
    });
    m.receive(0, &encode_frame(&reply), 10);
    assert_eq!(m.stats().dropped, 1);
    assert_eq!(m.stats().last_drop, Some(DropReason::ReplyAtModule));
    // A sweep reply while no sweep runs.
    let batch = Packet::SweepReply(SweepReply {
        sweep: 4,
        query: Query::Identity,
        flags: sweep_flags::LAST,
        records: heapless::Vec::new(),
    });
    m.receive(1, &encode_frame(&batch), 20);
    assert_eq!(m.stats().dropped, 2);
    assert_eq!(m.stats().last_drop, Some(DropReason::StraySweepReply));
    // A full return path.
    let full = Packet::Routed(Routed {
        tag: 6,
        hop: 0,
        route: Hops::from_slice(&[1]).unwrap(),
        ret: Hops::from_slice(&[2; MAX_HOPS]).unwrap(),
        message: Message::Identify,
    });
    m.receive(0, &encode_frame(&full), 30);
    assert_eq!(m.stats().dropped, 3);
    assert_eq!(m.stats().last_drop, Some(DropReason::ReturnPathFull));
}

#[test]
fn a_neighbour_with_a_longer_hello_period_stays_known() {
    use meshtwin_firmware::calibration::StoredState;
    use meshtwin_firmware::{Module, ModuleConfig};
    // 0 --(0,1)-- 1; module 1 is configured for 10 s hellos, module 0 keeps 500 ms.
    let mut mesh = InstantMesh::new(&[30, 31], &[((0, 0), (1, 1))], 0);
    let mut slow = StoredState::default();
    slow.settings.hello_period_ms = 10_000;
    let cfg = ModuleConfig {
        id: 31,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    mesh.modules[1] = Module::new(cfg, Some(&slow.to_page()), mesh.now_us);
    let knows =
        |mesh: &InstantMesh| mesh.modules[0].neighbours().ports[0].is_some_and(|n| n.id == 31);
    // Past its second hello module 0 has seen the interval and keeps the link.
    mesh.advance(10_500_000);
    let mut forgotten = 0;
    for _ in 0..250 {
        mesh.advance(100_000);
        forgotten += usize::from(!knows(&mesh));
    }
    assert_eq!(
        forgotten, 0,
        "forgotten in {forgotten} of 250 samples over 25 s"
    );
}

#[test]
fn a_silent_neighbour_is_asked_before_it_is_forgotten() {
    use meshtwin_firmware::frame::FrameDecoder;
    use meshtwin_firmware::module::NEIGHBOUR_EXPIRY_PERIODS;
    use meshtwin_firmware::{Module, ModuleConfig};
    let cfg = ModuleConfig {
        id: 40,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    let period = 500_000u64;
    let hello_from_41 = meshtwin_firmware::encode_frame(&Packet::Hello(Hello {
        id: 41,
        port: 1,
        answer: false,
    }));
    for answers in [false, true] {
        let mut m = Module::new(cfg, None, 0);
        m.receive(0, &hello_from_41, 0);
        let mut buf = vec![0u8; 4096];
        let mut asked_while_known = false;
        let mut t = 0;
        while t <= (NEIGHBOUR_EXPIRY_PERIODS + 2) * period {
            while let Some(a) = m.poll(t) {
                if a == meshtwin_firmware::Action::SampleAdc {
                    m.adc_sample(0, 4095);
                }
            }
            let n = m.pop_tx(0, &mut buf);
            let mut d = FrameDecoder::new();
            let asks = buf[..n]
                .iter()
                .filter_map(|&b| d.push(b).and_then(Result::ok))
                .any(|p| matches!(p, Packet::Hello(h) if h.answer));
            let known = m.neighbours().ports[0].is_some();
            if asks && known {
                asked_while_known = true;
                if answers {
                    // A live neighbour with a longer hello period answers the question.
                    m.receive(0, &hello_from_41, t);
                }
            }
            t += 10_000;
        }
        assert!(asked_while_known, "never asked before forgetting");
        assert_eq!(
            m.neighbours().ports[0].is_some(),
            answers,
            "answers: {answers}"
        );
    }
}
