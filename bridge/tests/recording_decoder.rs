//! The recording reader on cut and mutated recordings (runs in `cargo test`; the fuzz target
//! `fuzz/fuzz_targets/recording.rs` goes deeper with the same checks): a recording cut off
//! anywhere keeps every frame before the cut, also after a later run appended to it; mutated
//! bytes never panic the reader, and what it accepts obeys the fuzz target's assertions.

use meshtwin::{Frame, Reading};
use meshtwin_bridge::{Recorder, read_recording};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

fn frame(seq: u64) -> Frame {
    let mut f = Frame::new(
        seq as f64 * 0.125,
        vec![
            Some(Reading::Length {
                length: 0.3 + seq as f64 * 1e-3,
            }),
            None,
            Some(Reading::Bands {
                outer: [0.07, 0.065],
                inner: Some([0.06, 0.0625]),
            }),
        ],
    );
    f.seq = Some(seq);
    f
}

/// A recording of `n` frames as the recorder writes it.
fn recording(n: u64) -> (tempfile::TempDir, std::path::PathBuf, Vec<u8>) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rec.jsonl");
    let mut r = Recorder::append(&path).unwrap();
    for s in 0..n {
        r.write(&frame(s)).unwrap();
    }
    drop(r);
    let bytes = std::fs::read(&path).unwrap();
    (dir, path, bytes)
}

/// The fuzz target's checks on one input.
fn check(data: &[u8]) -> bool {
    match read_recording(data) {
        Ok(r) => {
            assert!(r.torn.windows(2).all(|w| w[0] < w[1]));
            let lines = data.split(|&b| b == b'\n').count();
            assert!(r.frames.len() + r.torn.len() <= lines);
            true
        }
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains("line "), "an error names its line: {e}");
            false
        }
    }
}

#[test]
fn a_recording_cut_anywhere_keeps_every_frame_before_the_cut_also_after_a_later_run() {
    let (_dir, path, bytes) = recording(3);
    let ends: Vec<usize> = bytes
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .map(|(i, _)| i)
        .collect();
    for cut in 0..=bytes.len() {
        let kept = &bytes[..cut];
        // Frames whose line is whole (a last line cut just before its newline is whole too).
        let whole = ends.iter().filter(|&&e| e <= cut).count();
        let rec = read_recording(kept).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let want: Vec<Frame> = (0..whole as u64).map(frame).collect();
        assert_eq!(rec.frames, want, "cut at {cut}");
        // A later run appends a frame after the cut.
        std::fs::write(&path, kept).unwrap();
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(9)).unwrap();
        drop(r);
        let again = std::fs::read(&path).unwrap();
        let rec = read_recording(again.as_slice())
            .unwrap_or_else(|e| panic!("cut at {cut}, then appended: {e}"));
        let mut want = want;
        want.push(frame(9));
        assert_eq!(rec.frames, want, "cut at {cut}, then appended");
    }
}

#[test]
fn mutated_recordings_never_panic_the_reader() {
    let (_dir, _path, seed) = recording(4);
    let mut rng = SmallRng::seed_from_u64(7);
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..4_000 {
        let mut v = seed.clone();
        for _ in 0..rng.random_range(1..4) {
            let i = rng.random_range(0..v.len());
            match rng.random_range(0..5) {
                0 => v[i] = rng.random(),
                1 => v[i] ^= 1 << rng.random_range(0..8),
                2 => {
                    v.remove(i);
                }
                3 => v.insert(i, *b"\n}{\"0 ,:".get(rng.random_range(0..8)).unwrap()),
                _ => v.truncate(i),
            }
            if v.is_empty() {
                v.push(b'\n');
            }
        }
        if check(&v) {
            accepted += 1;
        } else {
            refused += 1;
        }
    }
    // Pure noise too.
    for _ in 0..500 {
        let n = rng.random_range(0..300);
        let v: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        check(&v);
    }
    assert!(
        accepted > 500 && refused > 100,
        "{accepted} accepted, {refused} refused"
    );
}
