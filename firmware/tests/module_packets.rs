//! Valid packets in any order, on any port, at any time, to one actuated module: it never
//! panics, always goes idle, sends only valid frames and keeps its queues within bounds.

mod common;

use meshtwin_firmware::frame::FrameDecoder;
use meshtwin_firmware::module::TX_CAPACITY;
use meshtwin_firmware::packet::*;
use meshtwin_firmware::{Action, Module, ModuleConfig, encode_frame};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// A packet with its sweep number folded into 0..4, so sweeps, copies and replies meet.
fn folded_packet() -> impl Strategy<Value = Packet> {
    common::packet_strategy().prop_map(|p| match p {
        Packet::SweepRequest(mut s) => {
            s.sweep %= 4;
            s.budget_us %= 200_000;
            Packet::SweepRequest(s)
        }
        Packet::SweepReply(mut s) => {
            s.sweep %= 4;
            Packet::SweepReply(s)
        }
        Packet::Hello(mut h) => {
            h.id %= 8;
            Packet::Hello(h)
        }
        other => other,
    })
}

proptest! {
    #![proptest_config(Config { cases: 256, rng_seed: RngSeed::Fixed(29), failure_persistence: None, ..Config::default() })]

    #[test]
    fn any_valid_packets_leave_the_module_working(
        steps in proptest::collection::vec(
            (0u8..=USB_PORT, folded_packet(), 0u64..50_000, any::<u16>(), any::<u16>()),
            1..60,
        ),
    ) {
        let cfg = ModuleConfig { id: 0x42, kind: ModuleKind::Actuated, bands: 0x0F };
        let mut m = Module::new(cfg, None, 0);
        let mut now = 0u64;
        let mut out: Vec<FrameDecoder> = (0..PORT_COUNT).map(|_| FrameDecoder::new()).collect();
        let mut buf = vec![0u8; 4096];
        for (port, packet, dt, a, b) in steps {
            now += dt;
            m.receive(port, &encode_frame(&packet), now);
            let mut actions = 0;
            while let Some(action) = m.poll(now) {
                actions += 1;
                prop_assert!(actions < 10_000, "poll never went idle");
                if action == Action::SampleAdc {
                    m.adc_sample(a % 4096, b % 4096);
                }
            }
            prop_assert!(m.next_deadline_us() > now, "due again at once after going idle");
            for p in 0..PORT_COUNT as u8 {
                prop_assert!(m.tx_len(p) <= TX_CAPACITY);
                // Drain half the time, so queues also fill.
                if dt % 2 == 0 {
                    loop {
                        let n = m.pop_tx(p, &mut buf);
                        if n == 0 {
                            break;
                        }
                        for &x in &buf[..n] {
                            if let Some(r) = out[p as usize].push(x) {
                                prop_assert!(r.is_ok(), "invalid frame on port {}: {:?}", p, r);
                            }
                        }
                    }
                }
            }
        }
    }
}
