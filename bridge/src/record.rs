//! Recording frames: append-only JSON lines, one frame per line, flushed per frame and
//! synced to the disk every [`SYNC_EVERY`]; and a reader that tolerates a torn last
//! line (a recording cut off mid-write).

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use meshtwin::Frame;

/// What is wrong with a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Reading or writing the file failed.
    #[error("recording: {0}")]
    Io(#[from] std::io::Error),
    /// A frame [`Recorder::write`] refused, as the reader would refuse its line (a time or
    /// reading that is not finite); nothing of it was written.
    #[error("recording: frame not written: {0}")]
    Frame(#[from] meshtwin::Error),
    /// A line other than a torn last one is not a frame.
    #[error("recording line {line}: {message}")]
    BadLine {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// How often a recording is synced to the disk: the frame written when the last sync is this
/// old syncs the file, and so does dropping the [`Recorder`]. A power cut loses at most the
/// frames written since the last sync (a crash of the process loses none, as each frame is
/// flushed to the operating system at once). Syncing every frame would cost a disk round
/// trip per frame, at frame rates of tens a second.
pub const SYNC_EVERY: Duration = Duration::from_secs(1);

/// Appends frames to a file, one JSON line each. Dropping it syncs what it wrote.
pub struct Recorder {
    out: BufWriter<File>,
    /// When the file was last synced.
    synced: Instant,
    /// Whether it is a regular file (a pipe or a device is not synced).
    regular: bool,
}

impl Recorder {
    /// Opens `path` for appending (creating it). A torn last line left by an earlier run is
    /// ended with a newline first, so it stays one bad line and does not swallow the next
    /// frame.
    ///
    /// A path that is not a regular file (a named pipe, `/dev/stdout`) is written as it is:
    /// not read first (opening a pipe to read waits for a writer) and not synced.
    pub fn append(path: &Path) -> Result<Self, RecordError> {
        let regular = std::fs::metadata(path).map_or(true, |m| m.is_file());
        let ends_torn = match regular.then(|| File::open(path)) {
            Some(Ok(mut f)) if f.metadata()?.len() > 0 => {
                f.seek(SeekFrom::End(-1))?;
                let mut last = [0u8];
                f.read_exact(&mut last)?;
                last[0] != b'\n'
            }
            _ => false,
        };
        let file = OpenOptions::new().create(true).append(true).open(path)?;
        let regular = file.metadata()?.is_file();
        let mut out = BufWriter::new(file);
        if ends_torn {
            out.write_all(b"\n")?;
            out.flush()?;
        }
        Ok(Self {
            out,
            synced: Instant::now(),
            regular,
        })
    }

    /// Writes one frame as a line and flushes it; syncs the file to the disk when the last
    /// sync is [`SYNC_EVERY`] old. A frame [`read_recording`] would refuse (a time or reading
    /// that is not finite, which JSON can only write as `null`) is refused with
    /// [`RecordError::Frame`] and nothing of it is written: a complete line the reader
    /// refuses would make the whole recording unreadable.
    pub fn write(&mut self, frame: &Frame) -> Result<(), RecordError> {
        // The whole line is made before any of it is written.
        let mut line = Vec::new();
        frame.write(&mut line)?;
        line.push(b'\n');
        self.out.write_all(&line)?;
        self.out.flush()?;
        if self.synced.elapsed() >= SYNC_EVERY {
            self.sync()?;
        }
        Ok(())
    }

    /// Syncs every frame written so far to the disk (a pipe or a device: flushes them).
    pub fn sync(&mut self) -> Result<(), RecordError> {
        self.out.flush()?;
        if self.regular {
            self.out.get_ref().sync_data()?;
        }
        self.synced = Instant::now();
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Err(e) = self.sync() {
            tracing::warn!("recording: the last frames may not be on the disk: {e}");
        }
    }
}

/// A recording read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The frames, in file order.
    pub frames: Vec<Frame>,
    /// Line numbers (1-based) of torn lines skipped: the last line when it does not parse,
    /// and lines ended by [`Recorder::append`] after an interrupted run.
    pub torn: Vec<usize>,
}

/// Reads a recording. A line that does not parse is skipped as torn when it is the last
/// line, when it lacks the closing brace of a JSON object, or when it is cut short anywhere
/// else (the start of a JSON document, as an interrupted write leaves it and a later run
/// ends it: [`Recorder::append`]); any other bad line, one that is not UTF-8 among them, is
/// an error naming its line number.
pub fn read_recording(mut reader: impl BufRead) -> Result<Recording, RecordError> {
    let mut bytes = Vec::new();
    reader.read_to_end(&mut bytes)?;
    let mut lines: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
    if lines.last().is_some_and(|l| l.is_empty()) {
        // The newline that ends the last line starts no line of its own.
        lines.pop();
    }
    let mut rec = Recording {
        frames: Vec::new(),
        torn: Vec::new(),
    };
    for (i, line) in lines.iter().enumerate() {
        if line.trim_ascii().is_empty() {
            continue;
        }
        match Frame::read(*line) {
            Ok(f) => rec.frames.push(f),
            Err(e) => {
                let last = i + 1 == lines.len();
                if last || !line.trim_ascii_end().ends_with(b"}") || cut_short(line) {
                    rec.torn.push(i + 1);
                } else {
                    let message = match std::str::from_utf8(line) {
                        Ok(_) => e.to_string(),
                        Err(u) => format!("not UTF-8 text ({u})"),
                    };
                    return Err(RecordError::BadLine {
                        line: i + 1,
                        message,
                    });
                }
            }
        }
    }
    Ok(rec)
}

/// Whether `line` is the start of a JSON document cut off (its text ends before the document
/// does), as a write interrupted anywhere leaves it, even just after an inner `}`.
fn cut_short(line: &[u8]) -> bool {
    match serde_json::from_slice::<serde::de::IgnoredAny>(line) {
        Ok(_) => false,
        Err(e) => e.is_eof(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshtwin::Reading;

    fn frame(seq: u64) -> Frame {
        let mut f = Frame::new(
            seq as f64 * 0.1,
            vec![Some(Reading::Length { length: 0.3 }), None],
        );
        f.seq = Some(seq);
        f
    }

    #[test]
    fn appends_and_reads_back_past_a_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(0)).unwrap();
        r.write(&frame(1)).unwrap();
        drop(r);
        // Cut the file in the middle of a third frame, as a crash would.
        let mut text = std::fs::read_to_string(&path).unwrap();
        let third = serde_json::to_string(&frame(2)).unwrap();
        text.push_str(&third[..third.len() / 2]);
        std::fs::write(&path, &text).unwrap();
        let rec = read_recording(std::fs::read(&path).unwrap().as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0), frame(1)]);
        assert_eq!(rec.torn, vec![3]);
        // A later run appends after the torn line.
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(3)).unwrap();
        drop(r);
        let rec = read_recording(std::fs::read(&path).unwrap().as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0), frame(1), frame(3)]);
        assert_eq!(rec.torn, vec![3]);
    }

    #[test]
    fn a_line_torn_just_after_an_inner_brace_is_skipped_when_a_later_run_appends() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(0)).unwrap();
        drop(r);
        // A crash cuts the second frame right after the closing brace of its first reading.
        let second = serde_json::to_string(&frame(1)).unwrap();
        let cut = second.find('}').unwrap() + 1;
        assert!(cut < second.len() - 1, "{second}");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str(&second[..cut]);
        std::fs::write(&path, &text).unwrap();
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(2)).unwrap();
        drop(r);
        let rec = read_recording(std::fs::read(&path).unwrap().as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0), frame(2)]);
        assert_eq!(rec.torn, vec![2]);
    }

    #[test]
    fn a_line_that_is_not_utf8_is_named_by_its_number() {
        let good = serde_json::to_string(&frame(0)).unwrap();
        let mut bytes = format!("{good}\n{good}\n").into_bytes();
        bytes.extend_from_slice(b"{\"format\":\"\xff\xfe\"}\n");
        bytes.extend_from_slice(format!("{good}\n").as_bytes());
        let err = read_recording(bytes.as_slice()).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("UTF-8"), "{err}");
        // A torn last line of any bytes is only torn.
        let mut torn = format!("{good}\n").into_bytes();
        torn.extend_from_slice(b"{\"format\":\"meshtw\xe2\x82");
        let rec = read_recording(torn.as_slice()).unwrap();
        assert_eq!((rec.frames.len(), rec.torn), (1, vec![2]));
    }

    #[test]
    fn a_frame_written_when_the_last_sync_is_old_syncs_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut r = Recorder::append(&path).unwrap();
        let opened = r.synced;
        r.write(&frame(0)).unwrap();
        assert_eq!(
            r.synced, opened,
            "a frame within SYNC_EVERY of the last sync waits"
        );
        r.synced = Instant::now() - SYNC_EVERY;
        let old = r.synced;
        r.write(&frame(1)).unwrap();
        assert!(
            r.synced > old,
            "the frame that finds the last sync old syncs"
        );
        drop(r);
        let rec = read_recording(std::fs::read(&path).unwrap().as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0), frame(1)]);
    }

    #[test]
    fn a_frame_that_is_not_finite_is_refused_and_the_recording_stays_readable() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.jsonl");
        let mut r = Recorder::append(&path).unwrap();
        r.write(&frame(0)).unwrap();
        // JSON has no NaN: written as it is, `null` would make a complete line the reader
        // refuses, and no frame of the recording could be replayed.
        let mut bad = frame(1);
        bad.t = f64::NAN;
        let err = r.write(&bad).unwrap_err().to_string();
        assert!(err.contains("not finite"), "{err}");
        let mut bad = frame(1);
        bad.edges[0] = Some(Reading::Length {
            length: f64::INFINITY,
        });
        let err = r.write(&bad).unwrap_err().to_string();
        assert!(
            err.contains("edge 0") && err.contains("not finite"),
            "{err}"
        );
        r.write(&frame(2)).unwrap();
        drop(r);
        let rec = read_recording(std::fs::read(&path).unwrap().as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0), frame(2)]);
        assert!(rec.torn.is_empty(), "{:?}", rec.torn);
    }

    #[cfg(unix)]
    #[test]
    fn a_named_pipe_is_recorded_to_without_being_opened_for_reading() {
        // Opening a pipe to read it blocks until something writes to it: the recorder would
        // wait for itself for ever, and the program reading the pipe with it.
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("rec.pipe");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        let mut r = Recorder::append(&fifo).unwrap();
        r.write(&frame(0)).unwrap();
        // A pipe is not synced (it cannot be: EINVAL), only flushed.
        r.sync().unwrap();
        drop(r);
        let got = reader.join().unwrap();
        let rec = read_recording(got.as_slice()).unwrap();
        assert_eq!(rec.frames, vec![frame(0)]);
    }

    #[test]
    fn a_bad_complete_line_is_an_error_with_its_number() {
        let good = serde_json::to_string(&frame(0)).unwrap();
        let text = format!("{good}\n{{\"format\":\"meshtwin/frame@1\",\"edges\":7}}\n{good}\n");
        let err = read_recording(text.as_bytes()).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
    }
}
