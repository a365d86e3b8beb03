//! `meshtwin replay`: play a recording back, one frame a line, with its original timing.

use std::io::{BufReader, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use meshtwin_bridge::read_recording;

/// Arguments of `meshtwin replay`.
#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording (`meshtwin bridge --record`).
    pub file: PathBuf,
    /// Play as fast as possible instead of at the recorded pace.
    #[arg(long)]
    pub fast: bool,
}

/// The longest wait between two frames at the recorded pace: a longer gap (a recording left
/// running overnight, or a clock that jumped) is shortened to it, with a note.
pub const MAX_GAP_S: f64 = 60.0;

/// Runs the subcommand: writes each frame@1 document as a line on standard output.
pub fn run(args: &ReplayArgs) -> Result<()> {
    let f = std::fs::File::open(&args.file)
        .with_context(|| format!("cannot open {}", args.file.display()))?;
    let rec = read_recording(BufReader::new(f))
        .with_context(|| format!("recording {}", args.file.display()))?;
    if rec.frames.is_empty() {
        // Only torn lines: no interrupted recording of frames, a file that never held one.
        // No line at all: a recording stopped before its first frame, or the wrong file;
        // either way a replay of nothing is not what was asked for.
        if rec.torn.is_empty() {
            anyhow::bail!(
                "recording {}: no frame in it; the file is empty or blank",
                args.file.display()
            );
        }
        anyhow::bail!(
            "recording {}: no frame in it; its {} line(s) are none of them a frame@1 document",
            args.file.display(),
            rec.torn.len()
        );
    }
    if !rec.torn.is_empty() {
        let lines: Vec<String> = rec.torn.iter().map(|l| l.to_string()).collect();
        eprintln!(
            "note: skipped {} torn line(s) ({}), as left by an interrupted write",
            rec.torn.len(),
            lines.join(", ")
        );
    }
    let started = Instant::now();
    let due = schedule(rec.frames.iter().map(|f| f.t), |i, gap| {
        eprintln!("note: the gap of {gap:.3e} s before frame {i} is shortened to {MAX_GAP_S} s")
    });
    let mut out = std::io::stdout().lock();
    for (frame, due) in rec.frames.iter().zip(due) {
        if !args.fast
            && let Some(wait) = Duration::from_secs_f64(due).checked_sub(started.elapsed())
        {
            std::thread::sleep(wait);
        }
        frame.write(&mut out)?;
        writeln!(out)?;
    }
    eprintln!("{} frames", rec.frames.len());
    Ok(())
}

/// When each frame is due, in seconds from the first, from the frames' times `t`: the
/// recorded gaps, each at most [`MAX_GAP_S`] (`long(i, gap)` is told of every gap it
/// shortens), a gap backwards (a clock set back) as none. Always finite and non-decreasing.
fn schedule(t: impl Iterator<Item = f64>, mut long: impl FnMut(usize, f64)) -> Vec<f64> {
    let mut due = Vec::new();
    let mut last: Option<f64> = None;
    let mut at = 0.0;
    for (i, t) in t.enumerate() {
        if let Some(prev) = last {
            let gap = t - prev;
            if gap.is_nan() || gap > MAX_GAP_S {
                long(i, gap);
                at += MAX_GAP_S;
            } else if gap > 0.0 {
                at += gap;
            }
        }
        last = Some(t);
        due.push(at);
    }
    due
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error of replaying a file named `name` holding `text`.
    fn replay_error(name: &str, text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join(name);
        std::fs::write(&file, text).unwrap();
        run(&ReplayArgs { file, fast: true })
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_file_of_no_frame_is_an_error_not_an_empty_replay() {
        let err = replay_error("notes.txt", "not a recording\nat all\n");
        assert!(
            err.contains("no frame in it") && err.contains("notes.txt"),
            "{err}"
        );
        for (name, text) in [("empty.jsonl", ""), ("blank.jsonl", "\n \n\n")] {
            let err = replay_error(name, text);
            assert!(
                err.contains("no frame in it")
                    && err.contains("empty or blank")
                    && err.contains(name),
                "{err}"
            );
        }
    }

    #[test]
    fn long_and_backward_gaps_are_bounded() {
        let mut told = Vec::new();
        let t = [0.0, 0.5, 1e300, 1e300 + 1.0, -1.7e308, 1.7e308, 2.0];
        let due = schedule(t.into_iter(), |i, _| told.push(i));
        // 1e300 + 1.0 rounds to 1e300: a gap of zero.
        assert_eq!(due, vec![0.0, 0.5, 60.5, 60.5, 60.5, 120.5, 120.5]);
        assert_eq!(told, vec![2, 5]);
        assert!(due.iter().all(|d| Duration::try_from_secs_f64(*d).is_ok()));
    }
}
