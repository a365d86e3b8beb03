//! Firmware in the loop: the real RP2040 board binary (`firmware/board`, built with
//! `--features emulator`) run in the rp2040js emulator, several emulated T-Modules wired UART
//! to UART, and the computer side ([`meshtwin_firmware::host::Requester`]) talking to the
//! relay's emulated USB CDC link.
//!
//! The emulator runs in a node process (`harness/harness.mjs`, see `harness/mesh.mjs` for what
//! it models); [`Harness`] speaks its JSON-lines protocol over the child's stdin/stdout and
//! [`EmuHost`] drives a [`Requester`] against it in emulated time. [`locate`] finds node, the
//! harness's npm packages and the built binary, and says which is missing.

#![warn(missing_docs)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use meshtwin_firmware::host::{Enumerator, Event, MeshMap, Requester, RequesterConfig};
use meshtwin_firmware::ladder::{Pull, probe_count, probes_at};
use meshtwin_firmware::packet::{Hops, Message, Query, Record, RecordData, sweep_flags};
use serde::Deserialize;
use serde_json::{Value, json};

/// Why the emulator could not be used or a command failed.
#[derive(Debug, thiserror::Error)]
pub enum EmuError {
    /// Something the emulator needs is not installed or not built.
    #[error("firmware-in-the-loop unavailable: {0}")]
    Unavailable(String),
    /// Starting or talking to the node process failed.
    #[error("harness I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The harness answered something that is not its protocol.
    #[error("harness protocol: {0}")]
    Protocol(String),
    /// The harness refused a command.
    #[error("harness refused {op}: {message}")]
    Refused {
        /// The command.
        op: String,
        /// The harness's error text.
        message: String,
    },
}

/// Where the pieces of the emulator are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Toolchain {
    /// The node executable.
    pub node: PathBuf,
    /// The harness directory (with `node_modules/rp2040js`).
    pub harness_dir: PathBuf,
    /// The board ELF built with `--features emulator`.
    pub firmware: PathBuf,
}

/// The harness directory in this crate.
pub fn harness_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("harness")
}

/// Places the emulator build of the board binary is looked for, in order: `MESHTWIN_EMU_FIRMWARE`,
/// then `board-emu/thumbv6m-none-eabi/release/meshtwin-board` under `CARGO_TARGET_DIR` and
/// under the workspace's `target/` (where `.ci/run` and the README's command put it).
pub fn firmware_candidates() -> Vec<PathBuf> {
    let rel = Path::new("board-emu/thumbv6m-none-eabi/release/meshtwin-board");
    let mut v = Vec::new();
    if let Some(p) = std::env::var_os("MESHTWIN_EMU_FIRMWARE") {
        v.push(PathBuf::from(p));
    }
    if let Some(t) = std::env::var_os("CARGO_TARGET_DIR") {
        v.push(Path::new(&t).join(rel));
    }
    v.push(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../target")
            .join(rel),
    );
    v
}

/// Finds node (`MESHTWIN_NODE` or `node` on the path), the harness's installed packages and the
/// emulator build of the board binary; [`EmuError::Unavailable`] names what is missing and how
/// to get it.
pub fn locate() -> Result<Toolchain, EmuError> {
    let node = std::env::var_os("MESHTWIN_NODE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("node"));
    let ok = Command::new(&node)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false);
    if !ok {
        return Err(EmuError::Unavailable(format!(
            "node ({}) does not run; install Node.js 18 or later or set MESHTWIN_NODE",
            node.display()
        )));
    }
    let harness_dir = harness_dir();
    if !harness_dir
        .join("node_modules/rp2040js/package.json")
        .exists()
    {
        return Err(EmuError::Unavailable(format!(
            "rp2040js is not installed: run `npm ci` in {}",
            harness_dir.display()
        )));
    }
    let candidates = firmware_candidates();
    let Some(firmware) = candidates.iter().find(|p| p.is_file()).cloned() else {
        return Err(EmuError::Unavailable(format!(
            "no emulator build of the board binary (looked at {}); build it with \
             `cd firmware/board && cargo build --release --features emulator --target-dir \
             <target>/board-emu` or set MESHTWIN_EMU_FIRMWARE",
            candidates
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    Ok(Toolchain {
        node,
        harness_dir,
        firmware,
    })
}

/// One emulated module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModuleSpec {
    /// Module ID (written where the emulator build reads it).
    pub id: u64,
    /// Kind strap: actuated (motor drivers) or sensing.
    pub actuated: bool,
    /// The relay (USB CDC to the computer). Exactly one module is.
    pub relay: bool,
}

/// A UART link between (module, port) and (module, port); ports 0 and 1 only.
pub type Link = ((usize, u8), (usize, u8));

/// Drive of one band motor as the emulated pins show it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub struct MotorPins {
    /// PWM compare level (high counts per period).
    pub level: u32,
    /// PWM counter top.
    pub top: u32,
    /// PWM slice enabled.
    pub enabled: bool,
    /// The PWM GPIO is switched to the PWM function.
    pub pwm_pin: bool,
    /// Direction output (high = extend).
    pub dir: bool,
}

impl MotorPins {
    /// Signed duty per mille the pins encode.
    pub fn duty_per_mille(&self) -> i32 {
        let period = self.top as u64 + 1;
        let d = ((self.level as u64 * 1000 + period / 2) / period) as i32;
        if self.dir { d } else { -d }
    }
}

/// What the harness reports about one module.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModuleStatus {
    /// Motor drives of bands 0..=3.
    pub motors: [MotorPins; 4],
    /// The calibration flash page as stored.
    pub calib_page: [u8; 256],
    /// ADC conversions done so far.
    pub adc_reads: u64,
}

/// Counters of the whole emulated mesh.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct MeshStats {
    /// Emulated time, microseconds.
    pub now_us: f64,
    /// Instructions executed by all chips.
    pub instructions: u64,
    /// Wall time spent emulating, milliseconds.
    pub wall_ms: u64,
    /// Bytes delivered over UART links.
    pub wire_bytes: u64,
    /// Bytes lost to full receive FIFOs.
    pub overruns: u64,
    /// Bytes that arrived after their due time (a slicing error; should stay 0).
    pub late: u64,
}

/// One byte put on a UART line, as the harness's byte trace records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireByte {
    /// Emulated time the byte's start bit went on the line, nanoseconds.
    pub start_ns: u64,
    /// Sending module.
    pub from: usize,
    /// Sending module's UART (= port, 0 or 1).
    pub from_port: u8,
    /// Receiving module.
    pub to: usize,
    /// The byte.
    pub byte: u8,
}

/// One frame seen on a UART line: its bytes (delimiter included) and when they were sent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WireFrame {
    /// Sending module.
    pub from: usize,
    /// Sending module's port.
    pub from_port: u8,
    /// Receiving module.
    pub to: usize,
    /// Start of the first byte, nanoseconds.
    pub first_start_ns: u64,
    /// End of the delimiter's stop bit (its arrival at the far UART), nanoseconds.
    pub end_ns: u64,
    /// The frame's bytes, the 0x00 delimiter last.
    pub bytes: Vec<u8>,
}

/// Cuts a byte trace into frames per directed line (at each 0x00 delimiter); bytes of a frame
/// still open at the end of the trace are left out. `byte_ns` is one byte time on the line.
pub fn split_frames(trace: &[WireByte], byte_ns: u64) -> Vec<WireFrame> {
    let mut open: std::collections::BTreeMap<(usize, u8), WireFrame> = Default::default();
    let mut out = Vec::new();
    for b in trace {
        let f = open
            .entry((b.from, b.from_port))
            .or_insert_with(|| WireFrame {
                from: b.from,
                from_port: b.from_port,
                to: b.to,
                first_start_ns: b.start_ns,
                end_ns: 0,
                bytes: Vec::new(),
            });
        f.bytes.push(b.byte);
        if b.byte == 0
            && let Some(mut f) = open.remove(&(b.from, b.from_port))
        {
            f.end_ns = b.start_ns + byte_ns;
            out.push(f);
        }
    }
    out.sort_by_key(|f| f.first_start_ns);
    out
}

/// ADC counts of a band whose probe head sits at ladder position `x_um` (None = lifted off):
/// [probe A pull-down, A pull-up, B pull-down, B pull-up], the ideal ladder model.
pub fn probe_counts(x_um: Option<i32>) -> [u16; 4] {
    let (a, b) = x_um.map_or((None, None), probes_at);
    [
        probe_count(a, Pull::Down),
        probe_count(a, Pull::Up),
        probe_count(b, Pull::Down),
        probe_count(b, Pull::Up),
    ]
}

/// The node process running the emulated mesh.
pub struct Harness {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    now_us: u64,
    usb: bool,
}

impl Harness {
    /// Starts node with the harness and boots `modules` wired by `links`.
    pub fn spawn(tc: &Toolchain, modules: &[ModuleSpec], links: &[Link]) -> Result<Self, EmuError> {
        let mut child = Command::new(&tc.node)
            .arg(tc.harness_dir.join("harness.mjs"))
            .current_dir(&tc.harness_dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()?;
        let stdin = child
            .stdin
            .take()
            .ok_or_else(|| EmuError::Protocol("no stdin".into()))?;
        let stdout = BufReader::new(
            child
                .stdout
                .take()
                .ok_or_else(|| EmuError::Protocol("no stdout".into()))?,
        );
        let mut h = Harness {
            child,
            stdin,
            stdout,
            now_us: 0,
            usb: false,
        };
        let mods: Vec<Value> = modules
            .iter()
            .map(|m| json!({"id": format!("0x{:x}", m.id), "actuated": m.actuated, "relay": m.relay}))
            .collect();
        let links: Vec<Value> = links
            .iter()
            .map(|((a, pa), (b, pb))| json!([a, pa, b, pb]))
            .collect();
        h.call(json!({
            "op": "init",
            "firmware": tc.firmware.to_string_lossy(),
            "modules": mods,
            "links": links,
        }))?;
        Ok(h)
    }

    fn call(&mut self, cmd: Value) -> Result<Value, EmuError> {
        let op = cmd["op"].as_str().unwrap_or("?").to_string();
        writeln!(self.stdin, "{cmd}")?;
        self.stdin.flush()?;
        let mut line = String::new();
        if self.stdout.read_line(&mut line)? == 0 {
            return Err(EmuError::Protocol(format!("harness exited during {op}")));
        }
        let v: Value = serde_json::from_str(&line)
            .map_err(|e| EmuError::Protocol(format!("{op}: {e}: {line}")))?;
        if v["ok"] != Value::Bool(true) {
            return Err(EmuError::Refused {
                op,
                message: v["error"].as_str().unwrap_or("no reason given").to_string(),
            });
        }
        Ok(v)
    }

    /// Emulated time, microseconds.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// Whether the computer side has configured the relay's USB CDC device.
    pub fn usb_ready(&self) -> bool {
        self.usb
    }

    /// Sets the ADC counts module `module` reads for each band (see [`probe_counts`]).
    pub fn set_adc(&mut self, module: usize, counts: [[u16; 4]; 4]) -> Result<(), EmuError> {
        self.call(json!({"op": "adc", "module": module, "counts": counts}))?;
        Ok(())
    }

    /// Writes `tx` to the relay's USB CDC link, runs `us` of emulated time (returning early,
    /// at the next UART byte time, once the relay has sent bytes if `until_rx`) and returns
    /// the bytes the relay sent to the computer.
    pub fn run(&mut self, us: u64, tx: &[u8], until_rx: bool) -> Result<Vec<u8>, EmuError> {
        let hex: String = tx.iter().map(|b| format!("{b:02x}")).collect();
        let v = self.call(json!({"op": "run", "us": us, "tx": hex, "until_rx": until_rx}))?;
        self.now_us = v["now_us"].as_f64().unwrap_or(0.0) as u64;
        self.usb = v["usb"].as_bool().unwrap_or(false);
        decode_hex(v["rx"].as_str().unwrap_or(""))
    }

    /// Runs until the relay's USB device is configured, at most `limit_us`; returns whether.
    pub fn wait_usb(&mut self, limit_us: u64) -> Result<bool, EmuError> {
        let end = self.now_us + limit_us;
        while !self.usb && self.now_us < end {
            self.run(1_000.min(end - self.now_us), &[], false)?;
        }
        Ok(self.usb)
    }

    /// Pins and flash of module `module`.
    pub fn status(&mut self, module: usize) -> Result<ModuleStatus, EmuError> {
        let v = self.call(json!({"op": "status", "module": module}))?;
        let motors: Vec<MotorPins> = serde_json::from_value(v["motors"].clone())
            .map_err(|e| EmuError::Protocol(format!("status motors: {e}")))?;
        let motors: [MotorPins; 4] = motors
            .try_into()
            .map_err(|_| EmuError::Protocol("status: not 4 motors".into()))?;
        let page = decode_hex(v["calib_page"].as_str().unwrap_or(""))?;
        let calib_page: [u8; 256] = page
            .try_into()
            .map_err(|_| EmuError::Protocol("status: page is not 256 bytes".into()))?;
        Ok(ModuleStatus {
            motors,
            calib_page,
            adc_reads: v["adc_reads"].as_u64().unwrap_or(0),
        })
    }

    /// Starts (`every` > 0: every `every`-th instruction) or stops (`every` = 0) sampling the
    /// program counter of module `module`; returns the samples taken since the last call as
    /// (address, count) pairs.
    pub fn profile(&mut self, module: usize, every: u32) -> Result<Vec<(u32, u64)>, EmuError> {
        let v = self.call(json!({"op": "profile", "module": module, "every": every}))?;
        serde_json::from_value(v["samples"].clone())
            .map_err(|e| EmuError::Protocol(format!("profile samples: {e}")))
    }

    /// Starts (`on`) or stops recording every byte put on a UART line; returns the bytes
    /// recorded since the last call, in start order, and the line's byte time in nanoseconds.
    pub fn trace(&mut self, on: bool) -> Result<(Vec<WireByte>, u64), EmuError> {
        let v = self.call(json!({"op": "trace", "on": on}))?;
        let raw: Vec<(f64, usize, u8, usize, u8)> = serde_json::from_value(v["events"].clone())
            .map_err(|e| EmuError::Protocol(format!("trace events: {e}")))?;
        let byte_ns = v["byte_ns"].as_f64().unwrap_or(0.0) as u64;
        let events = raw
            .into_iter()
            .map(|(t, from, from_port, to, byte)| WireByte {
                start_ns: t as u64,
                from,
                from_port,
                to,
                byte,
            })
            .collect();
        Ok((events, byte_ns))
    }

    /// Starts recording the time and program counter of every instruction of module
    /// `module` (for [`Harness::timeline_stop`]; memory grows with emulated time: keep it short).
    pub fn timeline_start(&mut self, module: usize) -> Result<(), EmuError> {
        self.call(json!({"op": "timeline", "module": module, "on": true}))?;
        Ok(())
    }

    /// Stops the recording of [`Harness::timeline_start`] and returns the instructions module
    /// `module` executed within `windows` (emulated nanoseconds, start inclusive, end
    /// exclusive) as (address, count) pairs.
    pub fn timeline_stop(
        &mut self,
        module: usize,
        windows: &[(u64, u64)],
    ) -> Result<Vec<(u32, u64)>, EmuError> {
        let w: Vec<[u64; 2]> = windows.iter().map(|&(a, b)| [a, b]).collect();
        let v =
            self.call(json!({"op": "timeline", "module": module, "on": false, "windows": w}))?;
        serde_json::from_value(v["samples"].clone())
            .map_err(|e| EmuError::Protocol(format!("timeline samples: {e}")))
    }

    /// Restarts module `module` (a power cycle: RAM lost, flash kept).
    pub fn restart(&mut self, module: usize) -> Result<(), EmuError> {
        self.call(json!({"op": "restart", "module": module}))?;
        Ok(())
    }

    /// Mesh-wide counters.
    pub fn stats(&mut self) -> Result<MeshStats, EmuError> {
        let v = self.call(json!({"op": "stats"}))?;
        serde_json::from_value(v).map_err(|e| EmuError::Protocol(format!("stats: {e}")))
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "{}", json!({"op": "quit"}));
        let _ = self.stdin.flush();
        for _ in 0..50 {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn decode_hex(s: &str) -> Result<Vec<u8>, EmuError> {
    if !s.len().is_multiple_of(2) {
        return Err(EmuError::Protocol(format!("odd hex length {}", s.len())));
    }
    (0..s.len())
        .step_by(2)
        .map(|i| {
            u8::from_str_radix(&s[i..i + 2], 16)
                .map_err(|e| EmuError::Protocol(format!("hex: {e}")))
        })
        .collect()
}

/// Outcome of a sweep through the emulated mesh.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepOutcome {
    /// Records received, in arrival order.
    pub records: Vec<Record>,
    /// Flags of the last batch (None when the sweep timed out).
    pub last_flags: Option<u8>,
    /// Emulated time from the request to the last batch, microseconds.
    pub duration_us: u64,
}

/// The computer side of an emulated mesh: a [`Requester`] on the relay's USB CDC link.
pub struct EmuHost {
    /// The emulated mesh.
    pub harness: Harness,
    /// The requester talking to the relay.
    pub requester: Requester,
    max_step_us: u64,
    pending: std::collections::VecDeque<Event>,
}

impl EmuHost {
    /// A host on `harness`.
    pub fn new(harness: Harness, config: RequesterConfig) -> Self {
        Self {
            harness,
            requester: Requester::new(config),
            max_step_us: 2_000,
            pending: Default::default(),
        }
    }

    /// Runs until the requester reports an event or `limit_us` of emulated time passes.
    pub fn next_event(&mut self, limit_us: u64) -> Result<Option<Event>, EmuError> {
        let end = self.harness.now_us() + limit_us;
        let mut buf = [0u8; 1024];
        loop {
            if let Some(e) = self.pending.pop_front() {
                return Ok(Some(e));
            }
            let now = self.harness.now_us();
            if let Some(e) = self.requester.poll(now) {
                return Ok(Some(e));
            }
            if now >= end {
                return Ok(None);
            }
            let mut tx = Vec::new();
            loop {
                let n = self.requester.pop_tx(&mut buf);
                if n == 0 {
                    break;
                }
                tx.extend_from_slice(&buf[..n]);
            }
            let step_end = self
                .requester
                .next_deadline_us()
                .map_or(end, |d| d.clamp(now + 1, end))
                .min(now + self.max_step_us);
            let rx = self.harness.run(step_end - now, &tx, true)?;
            let now = self.harness.now_us();
            for b in rx {
                if let Some(e) = self.requester.receive_byte(b, now) {
                    if let Event::Rejected(err) = &e {
                        tracing::warn!(?err, "frame from the relay rejected");
                    }
                    self.pending.push_back(e);
                }
            }
        }
    }

    /// Sends one command and waits for its reply; returns it with the round-trip time (us),
    /// or None when it failed after the requester's retries or `limit_us` passed.
    pub fn request(
        &mut self,
        route: &[u8],
        message: Message,
        limit_us: u64,
    ) -> Result<Option<(Message, u64)>, EmuError> {
        let t0 = self.harness.now_us();
        let tag = self
            .requester
            .send(route, message, t0)
            .map_err(|e| EmuError::Protocol(format!("requester: {e}")))?;
        let end = t0 + limit_us;
        while self.harness.now_us() < end {
            match self.next_event(end - self.harness.now_us())? {
                Some(Event::Reply {
                    tag: t, message, ..
                }) if t == tag => return Ok(Some((message, self.harness.now_us() - t0))),
                Some(Event::Failed { tag: t, .. }) if t == tag => return Ok(None),
                Some(_) => {}
                None => break,
            }
        }
        Ok(None)
    }

    /// Builds the topology the paper's way (breadth-first, one list-neighbours command per
    /// module); returns the map and the routes that did not answer.
    pub fn enumerate_polled(
        &mut self,
        limit_per_module_us: u64,
    ) -> Result<(MeshMap, Vec<Hops>), EmuError> {
        let mut e = Enumerator::new();
        while let Some(route) = e.next_route() {
            match self.request(&route, Message::ListNeighbours, limit_per_module_us)? {
                Some((
                    Message::Reply(Record {
                        id,
                        data: RecordData::Neighbours(t),
                    }),
                    _,
                )) => e.on_table(&route, id, t),
                _ => e.on_failed(route),
            }
        }
        Ok((e.map(), e.failed().to_vec()))
    }

    /// Runs one sweep to its end (or `limit_us`).
    pub fn sweep(
        &mut self,
        query: Query,
        budget_us: u32,
        margin_us: u16,
        limit_us: u64,
    ) -> Result<SweepOutcome, EmuError> {
        let t0 = self.harness.now_us();
        let mut out = SweepOutcome {
            records: Vec::new(),
            last_flags: None,
            duration_us: 0,
        };
        let sweep = self
            .requester
            .sweep(query, budget_us, margin_us, t0)
            .map_err(|e| EmuError::Protocol(format!("requester: {e}")))?;
        let end = t0 + limit_us;
        while self.harness.now_us() < end {
            match self.next_event(end - self.harness.now_us())? {
                Some(Event::SweepBatch(b)) if b.sweep == sweep => {
                    out.records.extend(b.records.iter().copied());
                    if b.flags & sweep_flags::LAST != 0 {
                        out.last_flags = Some(b.flags);
                        break;
                    }
                }
                Some(Event::SweepTimedOut { sweep: s }) if s == sweep => break,
                Some(_) => {}
                None => break,
            }
        }
        out.duration_us = self.harness.now_us() - t0;
        Ok(out)
    }
}
