//! Randomised decoder test (runs in `cargo test`; the fuzz targets under `fuzz/` go deeper, and
//! the requester's and the module ports' targets run here too):
//! random and mutated byte strings never panic a decoder, and every accepted frame re-encodes
//! to exactly the bytes that were accepted.

use meshtwin_firmware::calibration::{PAGE_SIZE, StoredState};
use meshtwin_firmware::frame::{FrameDecoder, decode_frame, encode_frame, frame_body};
use meshtwin_firmware::packet::{MAX_BODY, Packet};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

fn seeds() -> Vec<Vec<u8>> {
    meshtwin_firmware::examples::documented()
        .into_iter()
        .map(|(_, p)| {
            let mut b = [0u8; MAX_BODY];
            let n = p.encode(&mut b).unwrap();
            b[..n].to_vec()
        })
        .collect()
}

fn mutate(rng: &mut SmallRng, v: &mut Vec<u8>) {
    for _ in 0..rng.random_range(1..4) {
        match rng.random_range(0..5) {
            0 if !v.is_empty() => {
                let i = rng.random_range(0..v.len());
                v[i] = rng.random();
            }
            1 if !v.is_empty() => {
                let i = rng.random_range(0..v.len());
                v[i] ^= 1 << rng.random_range(0..8);
            }
            2 if !v.is_empty() => {
                let i = rng.random_range(0..v.len());
                v.remove(i);
            }
            3 if v.len() < MAX_BODY => {
                let i = rng.random_range(0..=v.len());
                v.insert(i, rng.random());
            }
            _ => {
                let n = rng.random_range(0..=v.len());
                v.truncate(n);
            }
        }
    }
}

/// Checks one candidate body both as a bare body and as a CRC-valid frame.
fn check_body(body: &[u8], accepted: &mut usize) {
    if let Ok(p) = Packet::decode(body) {
        *accepted += 1;
        let mut again = [0u8; MAX_BODY];
        let n = p.encode(&mut again).unwrap();
        assert_eq!(&again[..n], body, "accepted body does not re-encode: {p:?}");
    }
    if body.len() <= MAX_BODY {
        let wire = frame_body(body);
        if let Ok(p) = decode_frame(&wire) {
            assert_eq!(encode_frame(&p), wire, "accepted frame does not re-encode");
        }
    }
}

#[test]
fn random_and_mutated_inputs_never_panic_and_accepted_frames_re_encode() {
    let mut rng = SmallRng::seed_from_u64(42);
    let seeds = seeds();
    let mut accepted_bodies = 0;
    let mut accepted_wire = 0;
    let mut stream = FrameDecoder::new();
    for round in 0..30_000 {
        // Bodies: mutated valid ones (framed with a correct CRC so the parser is exercised).
        let mut body = seeds[round % seeds.len()].clone();
        mutate(&mut rng, &mut body);
        check_body(&body, &mut accepted_bodies);

        // Wire bytes: pure noise, or mutated valid frames (CRC then almost always fails).
        let original = frame_body(&seeds[round % seeds.len()]).to_vec();
        let wire: Vec<u8> = if round % 2 == 0 {
            let n = rng.random_range(0..700);
            (0..n).map(|_| rng.random()).collect()
        } else {
            let mut w = original.clone();
            mutate(&mut rng, &mut w);
            w
        };
        if let Ok(p) = decode_frame(&wire) {
            // Dropping only the delimiter is not a corruption of the contents.
            if wire.strip_suffix(&[0]).unwrap_or(&wire) != &original[..original.len() - 1] {
                accepted_wire += 1;
            }
            let canonical = encode_frame(&p);
            let trimmed = wire.strip_suffix(&[0]).unwrap_or(&wire);
            assert_eq!(&canonical[..canonical.len() - 1], trimmed);
        }
        for &b in &wire {
            if let Some(Ok(p)) = stream.push(b) {
                let _ = encode_frame(&p);
            }
        }
        // Flash pages from noise.
        let mut page = [0xFFu8; PAGE_SIZE];
        for b in page.iter_mut().take(rng.random_range(0..64)) {
            *b = rng.random();
        }
        page[..4].copy_from_slice(b"MTC1");
        let _ = StoredState::from_page(&page);
    }
    // The mutations must exercise the accept path too, not only rejections.
    assert!(
        accepted_bodies > 1_000,
        "only {accepted_bodies} mutated bodies accepted"
    );
    assert!(
        accepted_wire <= 2,
        "{accepted_wire} corrupted wire frames accepted"
    );
}

/// Wire bytes: pure noise, or documented frames (sweep replies and replies of every kind, the
/// control record among them) mutated, some of them concatenated.
fn wire_stream(rng: &mut SmallRng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut wire = Vec::new();
    for _ in 0..rng.random_range(1..6) {
        if rng.random_range(0..4) == 0 {
            let n = rng.random_range(0..200);
            wire.extend((0..n).map(|_| rng.random::<u8>()));
        } else {
            let mut body = seeds[rng.random_range(0..seeds.len())].clone();
            if rng.random_range(0..2) == 0 {
                mutate(rng, &mut body);
            }
            let mut w = frame_body(&body[..body.len().min(MAX_BODY)]).to_vec();
            if rng.random_range(0..4) == 0 {
                mutate(rng, &mut w);
            }
            wire.extend(w);
        }
    }
    wire
}

/// The body of the fuzz target `firmware/fuzz/fuzz_targets/requester.rs` in `cargo test`:
/// bytes from the relay never panic the computer-side requester.
#[test]
fn random_and_mutated_relay_bytes_never_panic_the_requester() {
    use meshtwin_firmware::host::{Requester, RequesterConfig};
    use meshtwin_firmware::packet::{Message, Query};
    let mut rng = SmallRng::seed_from_u64(11);
    let seeds = seeds();
    for round in 0..5_000 {
        let mut r = Requester::new(RequesterConfig::default());
        let _ = r.send(&[1, 2], Message::Identify, 0);
        let query = [Query::Lengths, Query::Control, Query::Identity][round % 3];
        let _ = r.sweep(query, 1000, 100, 0);
        for (i, &b) in wire_stream(&mut rng, &seeds).iter().enumerate() {
            let _ = r.receive_byte(b, i as u64);
            while r.poll(i as u64 * 1000).is_some() {}
        }
    }
}

/// The body of the fuzz target `firmware/fuzz/fuzz_targets/module_ports.rs` in `cargo test`:
/// bytes on any port of an actuated module, with time passing, never panic it, and what it
/// sends on every port is valid frames.
#[test]
fn random_and_mutated_port_bytes_never_panic_a_module_and_it_sends_valid_frames() {
    use meshtwin_firmware::packet::{ModuleKind, PORT_COUNT};
    use meshtwin_firmware::{Action, Module, ModuleConfig};
    let mut rng = SmallRng::seed_from_u64(12);
    let seeds = seeds();
    for _ in 0..1_000 {
        let cfg = ModuleConfig {
            id: 0x1234,
            kind: ModuleKind::Actuated,
            bands: 0x0F,
        };
        let mut m = Module::new(cfg, None, 0);
        let mut now = 0u64;
        let mut out: [FrameDecoder; PORT_COUNT] = core::array::from_fn(|_| FrameDecoder::new());
        let mut buf = [0u8; 1024];
        let wire = wire_stream(&mut rng, &seeds);
        for chunk in wire.chunks(rng.random_range(1..40)) {
            let port = rng.random_range(0..PORT_COUNT as u8);
            now += rng.random_range(0..5_000u64);
            m.receive(port, chunk, now);
            while let Some(a) = m.poll(now) {
                if a == Action::SampleAdc {
                    let v = rng.random_range(0..4096u16);
                    m.adc_sample(v, 4095 - v);
                }
            }
            for p in 0..PORT_COUNT as u8 {
                let n = m.pop_tx(p, &mut buf);
                for &b in &buf[..n] {
                    if let Some(r) = out[p as usize].push(b) {
                        assert!(r.is_ok(), "module sent an invalid frame: {r:?}");
                    }
                }
            }
        }
    }
}
