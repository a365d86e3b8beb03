//! Property tests of framing: round trips, and corruption never accepted as the original.

mod common;

use meshtwin_firmware::frame::{
    CRC_INIT, FrameDecoder, crc16_update, decode_frame, encode_frame, encode_into, frame_body,
    max_frame_len, unframe,
};
use meshtwin_firmware::packet::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config() -> Config {
    Config {
        cases: 400,
        rng_seed: RngSeed::Fixed(0x6d65_7368),
        failure_persistence: None,
        ..Config::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn every_packet_round_trips(p in common::packet_strategy()) {
        let wire = encode_frame(&p);
        prop_assert_eq!(*wire.last().unwrap(), 0u8);
        prop_assert!(!wire[..wire.len() - 1].contains(&0));
        prop_assert_eq!(decode_frame(&wire), Ok(p.clone()));
        // Streamed byte by byte through the port decoder, with idle delimiters around it.
        let mut d = FrameDecoder::new();
        prop_assert_eq!(d.push(0), None);
        let mut out = None;
        for &b in wire.iter() {
            if let Some(r) = d.push(b) {
                out = Some(r);
            }
        }
        prop_assert_eq!(out, Some(Ok(p)));
    }

    #[test]
    fn corrupted_frames_are_rejected_or_differ(
        p in common::packet_strategy(),
        pos in any::<prop::sample::Index>(),
        xor in 1u8..=255,
    ) {
        let wire = encode_frame(&p);
        let mut bad = wire.to_vec();
        let i = pos.index(bad.len() - 1);
        bad[i] ^= xor;
        match decode_frame(&bad) {
            Err(_) => {}
            Ok(q) => {
                // Only a different, canonical frame may be accepted (a COBS code byte that
                // moved the frame's zeros and still met the CRC): never the original.
                prop_assert_ne!(&q, &p);
                prop_assert_eq!(encode_frame(&q).to_vec(), bad);
            }
        }
    }
}

#[test]
fn every_single_bit_flip_of_a_frame_is_detected() {
    let p = common_frame();
    let wire = encode_frame(&p);
    let mut undetected = 0;
    for i in 0..wire.len() - 1 {
        for bit in 0..8 {
            let mut bad = wire.to_vec();
            bad[i] ^= 1 << bit;
            if decode_frame(&bad).is_ok() {
                undetected += 1;
            }
        }
    }
    assert_eq!(undetected, 0, "of {} flips", (wire.len() - 1) * 8);
}

fn common_frame() -> Packet {
    meshtwin_firmware::examples::documented()
        .into_iter()
        .find(|(n, _)| *n == "sweep-reply")
        .unwrap()
        .1
}

#[test]
fn decode_errors_name_the_field_and_offset() {
    // Version 2 is refused.
    let mut body = [0u8; MAX_BODY];
    let n = Packet::Hello(Hello {
        id: 1,
        port: 0,
        answer: false,
    })
    .encode(&mut body)
    .unwrap();
    body[0] = 2;
    assert_eq!(
        Packet::decode(&body[..n]),
        Err(meshtwin_firmware::DecodeError::Version {
            found: 2,
            expected: 1
        })
    );
    // Hello port 4 (USB) is not a UART port.
    body[0] = 1;
    body[10] = 4;
    let e = Packet::decode(&body[..n]).unwrap_err();
    assert_eq!(
        e,
        meshtwin_firmware::DecodeError::Invalid {
            field: "hello port",
            offset: 10,
            value: 4
        }
    );
    assert!(e.to_string().contains("hello port"));
    // A hop counter beyond the route.
    let r = Packet::Routed(Routed {
        tag: 1,
        hop: 0,
        route: Hops::from_slice(&[1, 2]).unwrap(),
        ret: Hops::new(),
        message: Message::Identify,
    });
    let n = r.encode(&mut body).unwrap();
    body[5] = 3;
    assert_eq!(
        Packet::decode(&body[..n]),
        Err(meshtwin_firmware::DecodeError::Invalid {
            field: "hop counter",
            offset: 5,
            value: 3
        })
    );
    // Trailing bytes.
    let n = Packet::Hello(Hello {
        id: 1,
        port: 0,
        answer: false,
    })
    .encode(&mut body)
    .unwrap();
    assert_eq!(
        Packet::decode(&body[..n + 1]),
        Err(meshtwin_firmware::DecodeError::Trailing {
            offset: n,
            count: 1
        })
    );
}

#[test]
fn a_control_record_with_a_state_or_duty_no_controller_has_is_refused() {
    use meshtwin_firmware::control::ControlState;
    let idle = BandControl {
        state: ControlState::Idle,
        target: 0,
        duty: 0,
    };
    let reply = Packet::Routed(Routed {
        tag: 1,
        hop: 0,
        route: Hops::new(),
        ret: Hops::new(),
        message: Message::Reply(Record {
            id: 9,
            data: RecordData::Control(ControlStatus { bands: [idle; 4] }),
        }),
    });
    let mut body = [0u8; MAX_BODY];
    let n = reply.encode(&mut body).unwrap();
    assert_eq!(Packet::decode(&body[..n]).as_ref(), Ok(&reply));
    // The header (7 bytes with empty paths: version, type, tag, route length, hop counter,
    // return length), the message type, the ID; then band 0's state, target and duty.
    let band0 = 7 + 1 + 8;
    let mut bad = body;
    bad[band0] = 0x16;
    assert_eq!(
        Packet::decode(&bad[..n]),
        Err(meshtwin_firmware::DecodeError::Invalid {
            field: "control state",
            offset: band0,
            value: 0x16
        })
    );
    // An idle band that drives its motor.
    let mut bad = body;
    bad[band0 + 3..band0 + 5].copy_from_slice(&200i16.to_le_bytes());
    assert!(matches!(
        Packet::decode(&bad[..n]),
        Err(meshtwin_firmware::DecodeError::Invalid {
            field: "motor duty",
            offset,
            ..
        }) if offset == band0 + 3
    ));
    // A driving band beyond full duty.
    let mut bad = body;
    bad[band0] = 1;
    bad[band0 + 3..band0 + 5].copy_from_slice(&1001i16.to_le_bytes());
    assert!(matches!(
        Packet::decode(&bad[..n]),
        Err(meshtwin_firmware::DecodeError::Invalid {
            field: "motor duty",
            ..
        })
    ));
    bad[band0 + 3..band0 + 5].copy_from_slice(&(-1000i16).to_le_bytes());
    assert!(Packet::decode(&bad[..n]).is_ok());
}

/// Bytes for COBS stress: mostly non-zero, so that full (0xFF) blocks occur.
fn body_bytes(max: usize) -> impl Strategy<Value = Vec<u8>> {
    proptest::collection::vec(prop_oneof![9 => 1u8..=255, 1 => Just(0u8)], 0..=max)
}

/// Feeds `raw` and a delimiter through a fresh decoder's in-place path.
fn stream_body(raw: &[u8]) -> Option<Result<Vec<u8>, meshtwin_firmware::DecodeError>> {
    let mut d = FrameDecoder::new();
    let mut out = None;
    for &b in raw.iter().chain(&[0]) {
        if let Some(r) = d.push_body(b) {
            out = Some(r.map(|n| d.body()[..n].to_vec()));
        }
    }
    out
}

/// The two-pass reference (`unframe`: COBS decode, re-encode to check canonicity, CRC).
fn reference_body(raw: &[u8]) -> Option<Result<Vec<u8>, meshtwin_firmware::DecodeError>> {
    if raw.is_empty() {
        return None;
    }
    let mut buf = [0u8; MAX_BODY + meshtwin_firmware::frame::CRC_LEN];
    Some(unframe(raw, &mut buf).map(|n| buf[..n].to_vec()))
}

/// COBS of `body ++ crc` by the cobs crate (the reference encoder), without the delimiter.
fn cobs_reference(body: &[u8]) -> Vec<u8> {
    let mut raw = body.to_vec();
    raw.extend_from_slice(&meshtwin_firmware::frame::crc16(body).to_le_bytes());
    let mut out = vec![0u8; raw.len() + raw.len() / 254 + 2];
    let n = cobs::try_encode(&raw, &mut out).unwrap();
    out.truncate(n);
    out
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn one_pass_encoder_matches_the_cobs_crate(body in body_bytes(MAX_BODY), cut in any::<prop::sample::Index>()) {
        let mut expected = cobs_reference(&body);
        expected.push(0);
        prop_assert_eq!(frame_body(&body).to_vec(), expected.clone());
        // The same frame from two parts, and nothing when it does not fit.
        let k = cut.index(body.len() + 1);
        let mut out = vec![0u8; max_frame_len(body.len())];
        let n = encode_into(&[&body[..k], &body[k..]], &mut out);
        prop_assert_eq!(n, Some(expected.len()));
        prop_assert_eq!(&out[..expected.len()], &expected[..]);
        let mut small = vec![0u8; max_frame_len(body.len()) - 1];
        prop_assert_eq!(encode_into(&[&body], &mut small), None);
    }

    #[test]
    fn streaming_decoder_agrees_with_the_two_pass_reference(raw in proptest::collection::vec(1u8..=255, 0..560)) {
        prop_assert_eq!(stream_body(&raw), reference_body(&raw));
    }

    #[test]
    fn streaming_decoder_agrees_on_damaged_valid_frames(
        body in body_bytes(MAX_BODY),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255, 0u8..3), 0..3),
    ) {
        let mut raw = cobs_reference(&body);
        prop_assert_eq!(stream_body(&raw), reference_body(&raw));
        prop_assert_eq!(stream_body(&raw), Some(Ok(body.clone())));
        for (at, v, how) in edits {
            let i = at.index(raw.len());
            match how {
                0 => raw[i] = v,
                1 => { raw.remove(i); }
                _ => raw.insert(i, v),
            }
        }
        // An empty block after a frame's last block (non-canonical after a full one).
        let mut longer = raw.clone();
        longer.push(1);
        prop_assert_eq!(stream_body(&longer), reference_body(&longer));
        prop_assert_eq!(stream_body(&raw), reference_body(&raw));
    }
}

#[test]
fn running_crc_is_the_frame_crc() {
    let check = b"123456789";
    let state = check.iter().fold(CRC_INIT, |c, &b| crc16_update(c, b));
    assert_eq!(!state, 0x906E);
    assert_eq!(!state, meshtwin_firmware::frame::crc16(check));
}

#[test]
fn full_block_frames_match_the_reference_and_a_trailing_empty_block_is_refused() {
    // 254 non-zero body bytes: the encoder's first block is full (0xFF).
    for len in [252usize, 253, 254, 255, 256, 508, 509, 510, 512] {
        let body: Vec<u8> = (0..len).map(|i| (i % 255) as u8 + 1).collect();
        let raw = cobs_reference(&body);
        assert_eq!(stream_body(&raw), Some(Ok(body.clone())), "len {len}");
        assert_eq!(stream_body(&raw), reference_body(&raw), "len {len}");
    }
    // Every length with non-zero bytes: full blocks ending anywhere, the frame's end included.
    for len in 0..=MAX_BODY {
        for fill in [7u8, 0xFF] {
            let body = vec![fill; len];
            let mut expected = cobs_reference(&body);
            expected.push(0);
            assert_eq!(frame_body(&body).to_vec(), expected, "len {len}");
            assert_eq!(
                stream_body(&expected[..expected.len() - 1]),
                reference_body(&expected[..expected.len() - 1]),
                "len {len}"
            );
        }
    }
    // 252 body bytes and two non-zero CRC bytes make exactly one full block: the encoder
    // ends there, and an empty block after it is refused as non-canonical.
    let body: Vec<u8> = vec![7u8; 252];
    let crc = meshtwin_firmware::frame::crc16(&body).to_le_bytes();
    assert!(crc.iter().all(|&b| b != 0), "pick another body");
    let mut raw = cobs_reference(&body);
    assert_eq!((raw[0], raw.len()), (0xFF, 255));
    assert_eq!(frame_body(&body).len(), 256);
    raw.push(1);
    assert_eq!(
        stream_body(&raw),
        Some(Err(meshtwin_firmware::DecodeError::NonCanonicalCobs))
    );
    assert_eq!(stream_body(&raw), reference_body(&raw));
}
