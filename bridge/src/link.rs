//! The byte link to the relay: a [`Link`] trait, implemented for a serial port
//! ([`SerialLink`]), for an in-memory pipe ([`pipe`]), and for a port that is opened again
//! when it vanishes ([`ReopeningLink`]: a relay that resets drops off USB and comes back).

use std::io::{self, Read, Write};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, channel};
use std::time::{Duration, Instant};

/// A byte stream to the relay.
pub trait Link {
    /// Reads available bytes into `buf`, waiting at most `timeout`; `Ok(0)` when nothing
    /// arrived in time.
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
    /// Writes all of `bytes`.
    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// What happened to the link itself since the last call (lost, opened again); a link
    /// that cannot vanish has nothing to say.
    fn take_events(&mut self) -> Vec<LinkEvent> {
        Vec::new()
    }
}

/// A boxed link is a link (so that callers can hold links of different kinds as one type).
impl<L: Link + ?Sized> Link for Box<L> {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        (**self).read_timeout(buf, timeout)
    }
    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        (**self).write_all_bytes(bytes)
    }
    fn take_events(&mut self) -> Vec<LinkEvent> {
        (**self).take_events()
    }
}

/// Something that happened to a [`ReopeningLink`]'s port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkEvent {
    /// The port failed (a USB device gone: hang-up, EIO, no such device).
    Lost {
        /// The error that showed it.
        error: String,
    },
    /// The port was opened again.
    Reopened {
        /// How long it was gone.
        after: Duration,
        /// Open attempts that failed meanwhile.
        attempts: u32,
    },
}

impl std::fmt::Display for LinkEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LinkEvent::Lost { error } => write!(f, "port lost ({error}); opening it again"),
            LinkEvent::Reopened { after, attempts } => write!(
                f,
                "port open again after {:.2} s ({attempts} failed attempt(s))",
                after.as_secs_f64()
            ),
        }
    }
}

/// How a [`ReopeningLink`] retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReopenPolicy {
    /// Time between open attempts while the port is gone.
    pub retry: Duration,
    /// Give up (reads fail with [`io::ErrorKind::NotConnected`]) after the port has been gone
    /// this long; `None`: never.
    pub give_up_after: Option<Duration>,
}

impl Default for ReopenPolicy {
    /// Every 100 ms, for at most 30 s (a USB CDC device re-enumerates in well under a second).
    fn default() -> Self {
        Self {
            retry: Duration::from_millis(100),
            give_up_after: Some(Duration::from_secs(30)),
        }
    }
}

/// A link opened by `open` and opened again whenever it fails.
///
/// A real relay that resets drops off USB and comes back as a new serial device: the old file
/// descriptor hangs up. Give the bridge a path that names the device rather than the order it
/// enumerated in (on Linux `/dev/serial/by-id/usb-...`, which udev points at the new
/// `/dev/ttyACMn`) and this link finds it again. While the port is gone, reads wait and return
/// nothing, and writes are dropped (as bytes lost on a cable: the requester's timeouts and
/// retries cover them); [`Link::take_events`] says when it went and came back.
pub struct ReopeningLink<L, F> {
    open: F,
    link: Option<L>,
    policy: ReopenPolicy,
    gone_since: Option<Instant>,
    /// Since when every read or write has failed, across reopens: a port that opens again
    /// but fails at once is one outage, which the give-up limit counts from its start.
    failing_since: Option<Instant>,
    next_try: Instant,
    attempts: u32,
    last_error: String,
    events: Vec<LinkEvent>,
}

impl<L: Link, F: FnMut() -> io::Result<L>> ReopeningLink<L, F> {
    /// Opens the link once with `open` (its error is returned: a port that is not there at the
    /// start is a mistake, not a reset), keeping `open` for later.
    pub fn new(mut open: F, policy: ReopenPolicy) -> io::Result<Self> {
        let link = open()?;
        Ok(Self {
            open,
            link: Some(link),
            policy,
            gone_since: None,
            failing_since: None,
            next_try: Instant::now(),
            attempts: 0,
            last_error: String::new(),
            events: Vec::new(),
        })
    }

    /// Whether the port is open now.
    pub fn is_open(&self) -> bool {
        self.link.is_some()
    }

    /// The port failed: it is closed, to be opened again. The first failure of an outage is
    /// retried at once; a port that fails again after opening is retried at the policy's
    /// pace, and past the give-up limit (counted from the outage's first failure) the error
    /// is returned.
    fn lose(&mut self, e: &io::Error) -> io::Result<()> {
        tracing::warn!("relay port lost: {e}");
        self.link = None;
        let now = Instant::now();
        let first = self.failing_since.is_none();
        let since = *self.failing_since.get_or_insert(now);
        self.gone_since = Some(since);
        self.next_try = if first { now } else { now + self.policy.retry };
        self.events.push(LinkEvent::Lost {
            error: e.to_string(),
        });
        self.give_up_past_limit(since, |s| {
            format!(
                "the relay's port has failed for {s:.1} s: it opens again, but reading or \
                 writing fails ({e})"
            )
        })
    }

    /// The policy's give-up: an error saying `what` (given the seconds since `since`) once
    /// the outage that began at `since` has lasted the limit.
    fn give_up_past_limit(
        &self,
        since: Instant,
        what: impl FnOnce(f64) -> String,
    ) -> io::Result<()> {
        match self.policy.give_up_after {
            Some(limit) if since.elapsed() >= limit => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                what(since.elapsed().as_secs_f64()),
            )),
            _ => Ok(()),
        }
    }

    /// Tries to open the port again if it is gone and an attempt is due; an error once the
    /// policy gives up.
    fn try_reopen(&mut self) -> io::Result<()> {
        let Some(since) = self.gone_since else {
            return Ok(());
        };
        let now = Instant::now();
        if now < self.next_try {
            return Ok(());
        }
        match (self.open)() {
            Ok(link) => {
                let after = since.elapsed();
                tracing::info!("relay port open again after {:.2} s", after.as_secs_f64());
                self.link = Some(link);
                self.gone_since = None;
                self.events.push(LinkEvent::Reopened {
                    after,
                    attempts: self.attempts,
                });
                Ok(())
            }
            Err(e) => {
                self.attempts += 1;
                self.last_error = e.to_string();
                self.next_try = now + self.policy.retry;
                let attempts = self.attempts;
                self.give_up_past_limit(since, |s| {
                    format!(
                        "the relay's port has been gone for {s:.1} s ({attempts} attempts to open \
                         it again; the last: {e})"
                    )
                })
            }
        }
    }
}

impl<L: Link, F: FnMut() -> io::Result<L>> Link for ReopeningLink<L, F> {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.try_reopen()?;
        match self.link.as_mut() {
            Some(link) => match link.read_timeout(buf, timeout) {
                Ok(n) => {
                    self.failing_since = None;
                    Ok(n)
                }
                Err(e) => {
                    self.lose(&e)?;
                    Ok(0)
                }
            },
            None => {
                let wait = self.next_try.saturating_duration_since(Instant::now());
                std::thread::sleep(wait.min(timeout));
                Ok(0)
            }
        }
    }

    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.try_reopen()?;
        if let Some(link) = self.link.as_mut() {
            match link.write_all_bytes(bytes) {
                Ok(()) => self.failing_since = None,
                Err(e) => self.lose(&e)?,
            }
        }
        Ok(())
    }

    fn take_events(&mut self) -> Vec<LinkEvent> {
        std::mem::take(&mut self.events)
    }
}

/// A serial port (the relay's USB CDC device, or a pseudo-terminal).
pub struct SerialLink {
    port: Box<dyn serialport::SerialPort>,
    timeout: Duration,
}

impl SerialLink {
    /// Opens `path` at `baud` (8N1). Modem-line setup failing (ENOTTY on a pseudo-terminal)
    /// is not an error: a CDC device ignores those lines anyway.
    pub fn open(path: &str, baud: u32) -> serialport::Result<Self> {
        let mut port = serialport::new(path, baud)
            .timeout(Duration::from_millis(10))
            .open()?;
        if let Err(e) = port.write_data_terminal_ready(true) {
            tracing::debug!("{path}: DTR not set ({e}); continuing");
        }
        Ok(Self::from_port(port))
    }

    /// Wraps a port already open.
    pub fn from_port(port: Box<dyn serialport::SerialPort>) -> Self {
        let timeout = port.timeout();
        Self { port, timeout }
    }
}

impl Link for SerialLink {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if timeout != self.timeout {
            self.port.set_timeout(timeout).map_err(io::Error::other)?;
            self.timeout = timeout;
        }
        match self.port.read(buf) {
            // The port said it was readable and gave nothing: the other end hung up.
            Ok(0) if !buf.is_empty() => Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the serial port hung up",
            )),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Ok(0),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(e),
        }
    }

    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes)?;
        self.port.flush()
    }
}

/// One end of an in-memory byte pipe (see [`pipe`]).
pub struct PipeEnd {
    tx: Sender<Vec<u8>>,
    rx: Receiver<Vec<u8>>,
    pending: Vec<u8>,
}

/// Two connected in-memory link ends: bytes written to one are read from the other.
pub fn pipe() -> (PipeEnd, PipeEnd) {
    let (a_tx, b_rx) = channel();
    let (b_tx, a_rx) = channel();
    (
        PipeEnd {
            tx: a_tx,
            rx: a_rx,
            pending: Vec::new(),
        },
        PipeEnd {
            tx: b_tx,
            rx: b_rx,
            pending: Vec::new(),
        },
    )
}

impl Link for PipeEnd {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if self.pending.is_empty() {
            match self.rx.recv_timeout(timeout) {
                Ok(v) => self.pending = v,
                Err(RecvTimeoutError::Timeout) => return Ok(0),
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(io::Error::new(
                        io::ErrorKind::BrokenPipe,
                        "the other end of the pipe is gone",
                    ));
                }
            }
        }
        while let Ok(v) = self.rx.try_recv() {
            self.pending.extend(v);
        }
        let n = buf.len().min(self.pending.len());
        buf[..n].copy_from_slice(&self.pending[..n]);
        self.pending.drain(..n);
        Ok(n)
    }

    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.tx.send(bytes.to_vec()).map_err(|_| {
            io::Error::new(
                io::ErrorKind::BrokenPipe,
                "the other end of the pipe is gone",
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pipe_carries_bytes_both_ways_and_times_out_when_empty() {
        let (mut a, mut b) = pipe();
        let mut buf = [0u8; 4];
        assert_eq!(
            b.read_timeout(&mut buf, Duration::from_millis(1)).unwrap(),
            0
        );
        a.write_all_bytes(&[1, 2, 3]).unwrap();
        a.write_all_bytes(&[4, 5]).unwrap();
        assert_eq!(
            b.read_timeout(&mut buf, Duration::from_millis(50)).unwrap(),
            4
        );
        assert_eq!(buf, [1, 2, 3, 4]);
        assert_eq!(
            b.read_timeout(&mut buf, Duration::from_millis(50)).unwrap(),
            1
        );
        assert_eq!(buf[0], 5);
        b.write_all_bytes(&[9]).unwrap();
        assert_eq!(
            a.read_timeout(&mut buf, Duration::from_millis(50)).unwrap(),
            1
        );
        drop(a);
        assert!(b.read_timeout(&mut buf, Duration::from_millis(1)).is_err());
    }

    #[test]
    fn a_reopening_link_rides_out_a_vanished_port_and_says_so() {
        use std::sync::{Arc, Mutex};
        // The "device": each open takes the next queued pipe end, failing while none is there
        // (the USB device not back yet).
        let plugged: Arc<Mutex<Vec<PipeEnd>>> = Arc::new(Mutex::new(Vec::new()));
        let (first, mut relay) = pipe();
        plugged.lock().unwrap().push(first);
        let from = plugged.clone();
        let mut link = ReopeningLink::new(
            move || {
                from.lock()
                    .unwrap()
                    .pop()
                    .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "no such device"))
            },
            ReopenPolicy {
                retry: Duration::from_millis(5),
                give_up_after: Some(Duration::from_secs(5)),
            },
        )
        .unwrap();
        let mut buf = [0u8; 8];
        relay.write_all_bytes(&[7]).unwrap();
        assert_eq!(
            link.read_timeout(&mut buf, Duration::from_millis(50))
                .unwrap(),
            1
        );
        assert!(link.take_events().is_empty());
        // The relay resets: its end goes away.
        drop(relay);
        assert_eq!(
            link.read_timeout(&mut buf, Duration::from_millis(5))
                .unwrap(),
            0
        );
        assert!(!link.is_open());
        let ev = link.take_events();
        assert!(matches!(ev.as_slice(), [LinkEvent::Lost { .. }]), "{ev:?}");
        // Gone for a while: reads wait and return nothing, writes are dropped.
        for _ in 0..4 {
            assert_eq!(
                link.read_timeout(&mut buf, Duration::from_millis(5))
                    .unwrap(),
                0
            );
        }
        link.write_all_bytes(&[1, 2]).unwrap();
        // Back as a new device.
        let (second, mut relay) = pipe();
        plugged.lock().unwrap().push(second);
        std::thread::sleep(Duration::from_millis(6));
        relay.write_all_bytes(&[9, 8]).unwrap();
        assert_eq!(
            link.read_timeout(&mut buf, Duration::from_millis(50))
                .unwrap(),
            2
        );
        assert_eq!(&buf[..2], &[9, 8]);
        let ev = link.take_events();
        match ev.as_slice() {
            [LinkEvent::Reopened { after, attempts }] => {
                assert!(*after >= Duration::from_millis(20), "{after:?}");
                assert!(*attempts >= 1);
            }
            other => panic!("expected one reopen, got {other:?}"),
        }
        link.write_all_bytes(&[3]).unwrap();
        assert_eq!(
            relay
                .read_timeout(&mut buf, Duration::from_millis(50))
                .unwrap(),
            1
        );
        assert_eq!(
            buf[0], 3,
            "the bytes written while the port was gone were dropped"
        );
    }

    #[test]
    fn a_reopening_link_gives_up_with_a_clear_error() {
        let (first, relay) = pipe();
        let mut first = Some(first);
        let mut link = ReopeningLink::new(
            move || {
                first
                    .take()
                    .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "no such device"))
            },
            ReopenPolicy {
                retry: Duration::from_millis(2),
                give_up_after: Some(Duration::from_millis(30)),
            },
        )
        .unwrap();
        drop(relay);
        let mut buf = [0u8; 4];
        let started = Instant::now();
        let err = loop {
            match link.read_timeout(&mut buf, Duration::from_millis(5)) {
                Ok(_) => assert!(started.elapsed() < Duration::from_secs(5), "never gave up"),
                Err(e) => break e,
            }
        };
        assert_eq!(err.kind(), io::ErrorKind::NotConnected);
        let text = err.to_string();
        assert!(
            text.contains("gone for") && text.contains("no such device"),
            "{text}"
        );
        // A port missing at the start is an error at once (below); first, a port that opens
        // again every time but fails at once is one outage, paced and given up on.
        let opens = std::rc::Rc::new(std::cell::Cell::new(0u32));
        let counted = opens.clone();
        let (first, relay) = pipe();
        let mut first = Some(first);
        drop(relay);
        let mut flapping = ReopeningLink::new(
            move || {
                counted.set(counted.get() + 1);
                // Every port it opens is one whose far end is gone: its reads fail.
                Ok(first.take().unwrap_or_else(|| pipe().0))
            },
            ReopenPolicy {
                retry: Duration::from_millis(10),
                give_up_after: Some(Duration::from_millis(100)),
            },
        )
        .unwrap();
        let started = Instant::now();
        let err = loop {
            match flapping.read_timeout(&mut buf, Duration::from_millis(5)) {
                Ok(_) => assert!(started.elapsed() < Duration::from_secs(5), "never gave up"),
                Err(e) => break e,
            }
        };
        assert_eq!(err.kind(), io::ErrorKind::NotConnected);
        assert!(err.to_string().contains("opens again"), "{err}");
        // Paced: about one open per retry over the 100 ms, not one per read.
        assert!(opens.get() <= 30, "{} opens", opens.get());
        // A port missing at the start is an error at once.
        assert!(
            ReopeningLink::<PipeEnd, _>::new(
                || Err(io::Error::new(io::ErrorKind::NotFound, "no such device")),
                ReopenPolicy::default()
            )
            .is_err()
        );
    }
}
