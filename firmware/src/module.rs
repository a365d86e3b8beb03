//! The T-Module state machine: frames in on five ports, frames out, hardware actions.
//!
//! Feed received bytes with [`Module::receive`], ADC conversions with [`Module::adc_sample`];
//! call [`Module::poll`] until it returns `None` whenever time has passed or input arrived, and
//! drain each port's output with [`Module::pop_tx`]. [`Module::next_deadline_us`] says when the
//! module next needs a poll without new input.

use crate::calibration::{BandCalibration, PAGE_SIZE, SCALE_RANGE_PPM, StoredState};
use crate::config::Settings;
use crate::control::{BandController, ControlParams, ControlState};
use crate::frame::{FrameDecoder, MAX_WIRE, encode_into, max_frame_len};
use crate::ladder::Pull;
use crate::packet::*;
use crate::scan::{ScanAction, Scanner};
use crate::sensing::{Sensor, TRAVEL_UM};
use crate::wire::DecodeError;

/// Firmware version reported by identify.
pub const FIRMWARE_VERSION: [u8; 2] = [0, 2];
/// Bytes of output buffered per port (a power of two).
pub const TX_CAPACITY: usize = 16 * 1024;
const _: () = assert!(TX_CAPACITY.is_power_of_two());
/// A neighbour not heard from for this many hello periods is forgotten; the hello sent after
/// one period less asks it to answer, so a live neighbour with a longer hello period of its
/// own (a configure command) answers in time and is kept.
pub const NEIGHBOUR_EXPIRY_PERIODS: u64 = 3;
/// Sweep numbers a module remembers having joined (a later copy of one is declined).
pub const RECENT_SWEEPS: usize = 4;
/// A joined sweep number is remembered for its budget plus this long, then forgotten (so a
/// restarted computer numbering its sweeps from the start again is not declined).
pub const SWEEP_MEMORY_US: u64 = 1_000_000;
/// Deepest module that forwards a sweep request: a route reaches no further
/// ([`MAX_ROUTE`]).
pub const MAX_SWEEP_DEPTH: u8 = MAX_ROUTE as u8;

/// Something the board must do.
// No heap on the board: variants stay inline rather than boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Action {
    /// Drive the analog switch select lines and ADC pad pulls.
    SetSwitch {
        /// Band 0..=3 on select lines S1:S0.
        select: u8,
        /// Pulls of both ADC pads.
        pull: Pull,
    },
    /// Convert both ADC inputs and call [`Module::adc_sample`].
    SampleAdc,
    /// Set a band motor's drive.
    Motor {
        /// Band 0..=3.
        band: u8,
        /// Duty per mille, positive = extend.
        duty: i16,
    },
    /// Write this page to the calibration flash sector.
    WriteFlash([u8; PAGE_SIZE]),
}

/// Counters for diagnosis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Frames decoded.
    pub frames_in: u32,
    /// Frames rejected by the decoder (CRC, COBS, layout).
    pub frames_bad: u32,
    /// Routed packets forwarded to another port.
    pub forwarded: u32,
    /// Frames dropped because an output buffer was full.
    pub tx_dropped: u32,
    /// Packets dropped for other reasons (see [`DropReason`]).
    pub dropped: u32,
    /// Why the last of those was dropped.
    pub last_drop: Option<DropReason>,
    /// Last decode error seen.
    pub last_error: Option<DecodeError>,
}

/// Why a valid packet was dropped rather than acted on (counted in [`Stats::dropped`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// A routed packet whose return path is full (128): this module's port cannot be added.
    ReturnPathFull,
    /// A routed packet to forward whose body would grow past 512 bytes with the return port.
    BodyFull,
    /// A reply (or error) whose route ends at this module: only the computer takes replies.
    ReplyAtModule,
    /// The answer to a command does not fit a body along its return path.
    AnswerTooLong,
    /// A sweep request older than the running sweep (abandoned by the computer).
    OlderSweep,
    /// A sweep reply for no running sweep, another sweep or query, from the parent or USB, or
    /// from a port not waited on (declined, done, or never asked).
    StraySweepReply,
}

/// Static description of one T-Module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModuleConfig {
    /// 64-bit unique ID (RP2040 flash unique ID).
    pub id: u64,
    /// Sensing or actuated.
    pub kind: ModuleKind,
    /// Fitted band sensors (bit i = band i).
    pub bands: u8,
}

#[derive(Debug, Clone)]
struct Sweep {
    sweep: u16,
    query: Query,
    parent: u8,
    pending: u8,
    deadline_us: u64,
    incomplete: bool,
    /// This module's own record is still to be added (at the first poll after the request,
    /// so that the request's forwarding goes out before the record is computed).
    own_due: bool,
    /// Time the request arrived (the own record's time).
    requested_us: u64,
    /// Records not yet sent up, encoded as they go on the wire ([`Query::record_len`] each).
    batch: heapless::Vec<u8, { MAX_BODY - SWEEP_REPLY_HEADER }>,
    /// Records in `batch`.
    count: u8,
}

/// One port's output: a ring of wire bytes, frames COBS-encoded straight into it.
struct TxQueue {
    buf: [u8; TX_CAPACITY],
    head: usize,
    len: usize,
}

impl TxQueue {
    const MASK: usize = TX_CAPACITY - 1;

    const fn new() -> Self {
        Self {
            buf: [0; TX_CAPACITY],
            head: 0,
            len: 0,
        }
    }

    fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    fn len(&self) -> usize {
        self.len
    }

    fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Queues the frame of the body made of `parts` (CRC, COBS and delimiter added); false,
    /// and nothing queued, when it does not fit.
    fn push_frame(&mut self, parts: &[&[u8]]) -> bool {
        let body_len: usize = parts.iter().map(|p| p.len()).sum();
        let worst = max_frame_len(body_len);
        let free = TX_CAPACITY - self.len;
        let tail = (self.head + self.len) & Self::MASK;
        let contiguous = free.min(TX_CAPACITY - tail);
        if contiguous >= worst {
            // The usual case: encoded in place at the ring's tail.
            return match encode_into(parts, &mut self.buf[tail..tail + contiguous]) {
                Some(n) => {
                    self.len += n;
                    true
                }
                None => false,
            };
        }
        // Across the ring's end, or nearly full: encode aside, then copy if it fits.
        let mut frame = [0u8; MAX_WIRE];
        let Some(n) = encode_into(parts, &mut frame) else {
            return false;
        };
        if n > free {
            return false;
        }
        let first = n.min(TX_CAPACITY - tail);
        self.buf[tail..tail + first].copy_from_slice(&frame[..first]);
        self.buf[..n - first].copy_from_slice(&frame[first..n]);
        self.len += n;
        true
    }

    /// Moves up to `out.len()` queued bytes into `out` (with `at_delimiter`, no further than
    /// the first frame delimiter); returns how many.
    fn pop(&mut self, out: &mut [u8], at_delimiter: bool) -> usize {
        if self.len == 0 {
            return 0;
        }
        let mut n = out.len().min(self.len);
        let first = n.min(TX_CAPACITY - self.head);
        if at_delimiter {
            let (a, b) = (
                &self.buf[self.head..self.head + first],
                &self.buf[..n - first],
            );
            if let Some(k) = a.iter().chain(b).position(|&x| x == 0) {
                n = k + 1;
            }
        }
        let first = n.min(TX_CAPACITY - self.head);
        out[..first].copy_from_slice(&self.buf[self.head..self.head + first]);
        out[first..n].copy_from_slice(&self.buf[..n - first]);
        self.head = (self.head + n) & Self::MASK;
        self.len -= n;
        n
    }
}

/// One T-Module's firmware logic.
pub struct Module {
    /// Per-port frame decoders: a frame's body is handled where it was decoded.
    rx: [FrameDecoder; PORT_COUNT],
    node: Node,
}

/// Everything of a module but its frame decoders (so that a body held by a decoder can be
/// handled without copying it out).
struct Node {
    config: ModuleConfig,
    state: StoredState,
    tx: [TxQueue; PORT_COUNT],
    neighbours: [Option<(Neighbour, u64)>; UART_PORTS],
    /// A frame came in on the USB port since the start: this module is the relay, and its USB
    /// port leads to the computer.
    usb_seen: bool,
    next_hello_us: u64,
    scanner: Scanner,
    sensor: Sensor,
    controllers: [BandController; BANDS],
    sweep: Option<Sweep>,
    /// Sweep numbers joined recently, each with the time it is forgotten.
    recent_sweeps: [Option<(u16, u64)>; RECENT_SWEEPS],
    /// Bands whose motor drive changed since the board was last told (bit i = band i): the
    /// board is given each band's current duty, so a change is never lost to a full queue.
    motor_due: u8,
    /// The stored state changed since the last page write: one write of the current state is
    /// due (several changes between two polls are written once, the last one included).
    flash_due: bool,
    stats: Stats,
    started_us: u64,
    /// Encoding space for bodies built here (replies), reused rather than zeroed per frame.
    scratch: [u8; MAX_BODY],
}

impl Module {
    /// Starts a module at time `now_us`, with the calibration page read from flash if valid.
    pub fn new(config: ModuleConfig, page: Option<&[u8; PAGE_SIZE]>, now_us: u64) -> Self {
        let mut m = Self::new_static(config);
        m.start(config, page, now_us);
        m
    }

    /// A module built at compile time, for a `static` on the board (the module is about
    /// 94 KB: building it at run time would need that much stack). Call [`Module::start`]
    /// before use.
    pub const fn new_static(config: ModuleConfig) -> Self {
        Self {
            rx: [const { FrameDecoder::new() }; PORT_COUNT],
            node: Node::new_static(config),
        }
    }

    /// (Re)starts the module in place at `now_us` with `config` and the calibration page read
    /// from flash (if valid): clears queues, neighbours, sweeps and readings.
    pub fn start(&mut self, config: ModuleConfig, page: Option<&[u8; PAGE_SIZE]>, now_us: u64) {
        for r in &mut self.rx {
            r.clear();
        }
        self.node.start(config, page, now_us);
    }

    /// Module ID.
    pub fn id(&self) -> u64 {
        self.node.config.id
    }

    /// Static description.
    pub fn config(&self) -> &ModuleConfig {
        &self.node.config
    }

    /// Diagnostic counters.
    pub fn stats(&self) -> &Stats {
        &self.node.stats
    }

    /// Current settings.
    pub fn settings(&self) -> &Settings {
        &self.node.state.settings
    }

    /// Current calibration.
    pub fn calibration(&self) -> &[BandCalibration; BANDS] {
        &self.node.state.bands
    }

    /// The neighbour table learnt from hello frames.
    pub fn neighbours(&self) -> NeighbourTable {
        self.node.neighbours()
    }

    /// State of the band controllers.
    pub fn control_states(&self) -> [ControlState; BANDS] {
        core::array::from_fn(|b| self.node.controllers[b].state())
    }

    /// A reading is stale after three scan periods (or three scan durations) plus 1 ms.
    pub fn stale_us(&self) -> u64 {
        self.node.stale_us()
    }

    /// Feeds bytes received on `port` (0..=3 UART, 4 USB) at `now_us`.
    ///
    /// A frame is handled at its delimiter, from its decoder's buffer: a routed packet passing
    /// through is re-framed from its received bytes with the hop counter and return path
    /// patched, and sweep records are appended to the batch as they came, so no [`Packet`]
    /// value is built on the way.
    pub fn receive(&mut self, port: u8, bytes: &[u8], now_us: u64) {
        let Module { rx, node } = self;
        let Some(rx) = rx.get_mut(port as usize) else {
            return;
        };
        for &b in bytes {
            match rx.push_body(b) {
                None => {}
                Some(Ok(n)) => node.on_body(port, &rx.body()[..n], now_us),
                Some(Err(e)) => node.bad_frame(e),
            }
        }
    }

    /// Hands over one conversion of ADC inputs 0 (probe A) and 1 (probe B).
    pub fn adc_sample(&mut self, a: u16, b: u16) {
        self.node.scanner.sample(a, b);
    }

    /// Bytes waiting to be sent on `port`.
    pub fn tx_len(&self, port: u8) -> usize {
        self.node.tx.get(port as usize).map_or(0, |q| q.len())
    }

    /// Moves up to `out.len()` bytes to send on `port` into `out`; returns how many.
    pub fn pop_tx(&mut self, port: u8, out: &mut [u8]) -> usize {
        self.node
            .tx
            .get_mut(port as usize)
            .map_or(0, |q| q.pop(out, false))
    }

    /// Moves bytes to send on `port` into `out`, stopping after the first frame delimiter
    /// (0x00) or when `out` is full; returns how many. Suits DMA of one frame at a time.
    pub fn pop_tx_frame(&mut self, port: u8, out: &mut [u8]) -> usize {
        self.node
            .tx
            .get_mut(port as usize)
            .map_or(0, |q| q.pop(out, true))
    }

    /// When the module next needs [`Module::poll`] without new input.
    pub fn next_deadline_us(&self) -> u64 {
        self.node.next_deadline_us()
    }

    /// Runs timers and the scan; returns the next hardware action, or `None` when idle.
    pub fn poll(&mut self, now_us: u64) -> Option<Action> {
        self.node.poll(now_us)
    }
}

impl Node {
    const fn new_static(config: ModuleConfig) -> Self {
        let s = Settings::DEFAULT;
        Self {
            config,
            state: StoredState::DEFAULT,
            tx: [const { TxQueue::new() }; PORT_COUNT],
            neighbours: [None; UART_PORTS],
            usb_seen: false,
            next_hello_us: 0,
            scanner: Scanner::new(s.settle_us, s.oversample, s.scan_period_us, 0),
            sensor: Sensor::new(config.bands),
            controllers: [const { BandController::new(ControlParams::DEFAULT) }; BANDS],
            sweep: None,
            recent_sweeps: [None; RECENT_SWEEPS],
            motor_due: 0,
            flash_due: false,
            stats: Stats {
                frames_in: 0,
                frames_bad: 0,
                forwarded: 0,
                tx_dropped: 0,
                dropped: 0,
                last_drop: None,
                last_error: None,
            },
            started_us: 0,
            scratch: [0; MAX_BODY],
        }
    }

    fn start(&mut self, config: ModuleConfig, page: Option<&[u8; PAGE_SIZE]>, now_us: u64) {
        let state = page
            .and_then(|p| StoredState::from_page(p).ok())
            .unwrap_or_default();
        let s = state.settings;
        self.config = config;
        self.state = state;
        for q in &mut self.tx {
            q.clear();
        }
        self.neighbours = [None; UART_PORTS];
        self.usb_seen = false;
        self.next_hello_us = now_us;
        self.scanner = Scanner::new(s.settle_us, s.oversample, s.scan_period_us, now_us);
        self.sensor = Sensor::new(config.bands);
        for c in &mut self.controllers {
            *c = BandController::new(ControlParams::DEFAULT);
        }
        self.sweep = None;
        self.recent_sweeps = [None; RECENT_SWEEPS];
        self.motor_due = 0;
        self.flash_due = false;
        self.stats = Stats::default();
        self.started_us = now_us;
        self.apply_settings();
    }

    fn drop_packet(&mut self, reason: DropReason) {
        self.stats.dropped += 1;
        self.stats.last_drop = Some(reason);
    }

    fn bad_frame(&mut self, e: DecodeError) {
        self.stats.frames_bad += 1;
        self.stats.last_error = Some(e);
    }

    fn on_body(&mut self, port: u8, body: &[u8], now_us: u64) {
        match PacketRef::parse(body) {
            Ok(p) => {
                self.stats.frames_in += 1;
                self.usb_seen |= port == USB_PORT;
                self.handle(port, p, now_us);
            }
            Err(e) => self.bad_frame(e),
        }
    }

    /// The neighbour table learnt from hello frames.
    fn neighbours(&self) -> NeighbourTable {
        NeighbourTable {
            ports: self.neighbours.map(|n| n.map(|(n, _)| n)),
        }
    }

    /// State of the band controllers.
    /// A reading is stale after three scan periods (or three scan durations) plus 1 ms.
    fn stale_us(&self) -> u64 {
        let s = &self.state.settings;
        let duration = 8 * (s.settle_us as u64 + 4 * s.oversample as u64);
        3 * (s.scan_period_us as u64).max(duration) + 1_000
    }

    fn apply_settings(&mut self) {
        let s = self.state.settings;
        self.scanner.settle_us = s.settle_us;
        self.scanner.oversample = s.oversample;
        self.scanner.period_us = s.scan_period_us;
        let stale = self.stale_us();
        for c in &mut self.controllers {
            c.params.gain_per_mille = s.gain_per_mille;
            c.params.max_speed_um_s = s.max_speed_um_s;
            c.params.stale_us = stale;
        }
    }

    /// When the module next needs [`Module::poll`] without new input.
    fn next_deadline_us(&self) -> u64 {
        let mut t = self.next_hello_us.min(self.scanner.next_deadline_us());
        if let Some(s) = &self.sweep {
            t = t.min(if s.own_due { 0 } else { s.deadline_us });
        }
        if self.motor_due != 0 || self.flash_due {
            t = 0;
        }
        if self
            .controllers
            .iter()
            .any(|c| matches!(c.state(), ControlState::Driving | ControlState::Holding))
        {
            let last = self.sensor.last_scan_us().unwrap_or(0);
            t = t.min(last + self.stale_us() + 1);
        }
        t
    }

    /// Runs timers and the scan; returns the next hardware action, or `None` when idle.
    fn poll(&mut self, now_us: u64) -> Option<Action> {
        if let Some(a) = self.due_action() {
            return Some(a);
        }
        if now_us >= self.next_hello_us {
            self.send_hellos(now_us);
        }
        if self.add_own_record() {
            self.flush_if_idle();
        }
        if self.sweep.as_ref().is_some_and(|s| now_us >= s.deadline_us) {
            if let Some(s) = &mut self.sweep {
                s.incomplete = true;
            }
            self.finish_sweep();
        }
        for b in 0..BANDS {
            let before = self.controllers[b].duty();
            let d = self.controllers[b].tick(now_us);
            if d != before {
                self.motor_due |= 1 << b;
            }
        }
        if let Some(a) = self.due_action() {
            return Some(a);
        }
        loop {
            match self.scanner.poll(now_us) {
                ScanAction::SetSwitch { select, pull } => {
                    return Some(Action::SetSwitch { select, pull });
                }
                ScanAction::Sample => return Some(Action::SampleAdc),
                ScanAction::Idle { .. } => return self.due_action(),
                ScanAction::Complete(raw) => {
                    self.sensor
                        .update(&raw, now_us, self.state.settings.confirm_scans);
                    self.run_controllers(now_us);
                    if let Some(a) = self.due_action() {
                        return Some(a);
                    }
                }
            }
        }
    }

    /// The next hardware action owed to the board: a changed motor drive (the band's current
    /// duty) first, then the page write of the current stored state.
    fn due_action(&mut self) -> Option<Action> {
        if self.motor_due != 0 {
            let b = self.motor_due.trailing_zeros() as usize;
            self.motor_due &= !(1 << b);
            return Some(Action::Motor {
                band: b as u8,
                duty: self.controllers[b].duty(),
            });
        }
        if self.flash_due {
            self.flash_due = false;
            return Some(Action::WriteFlash(self.state.to_page()));
        }
        None
    }

    fn run_controllers(&mut self, now_us: u64) {
        if self.config.kind != ModuleKind::Actuated {
            return;
        }
        let stale = self.stale_us();
        for b in 0..BANDS {
            let r = self.sensor.reading(b, now_us, stale);
            let ext = self.state.bands[b].apply(r.position_um);
            let before = self.controllers[b].duty();
            let d = self.controllers[b].update(&r, ext, now_us);
            if d != before {
                self.motor_due |= 1 << b;
            }
        }
    }

    fn send_hellos(&mut self, now_us: u64) {
        let period = self.state.settings.hello_period_ms as u64 * 1000;
        self.next_hello_us = now_us + period;
        for p in 0..UART_PORTS as u8 {
            if let Some((_, seen)) = self.neighbours[p as usize]
                && now_us.saturating_sub(seen) > NEIGHBOUR_EXPIRY_PERIODS * period
            {
                self.neighbours[p as usize] = None;
            }
            // Nothing known on the port, or the neighbour is about to be forgotten: ask.
            let answer = self.neighbours[p as usize].is_none_or(|(_, seen)| {
                now_us.saturating_sub(seen) > (NEIGHBOUR_EXPIRY_PERIODS - 1) * period
            });
            self.send_hello(p, answer);
        }
    }

    fn send_hello(&mut self, port: u8, answer: bool) {
        let mut b = [0u8; 16];
        let n = Hello {
            id: self.config.id,
            port,
            answer,
        }
        .encode(&mut b)
        .unwrap_or(0);
        self.send_parts(port, &[&b[..n]]);
    }

    /// Queues the frame of the body made of `parts` on `port`; false (and counted) when the
    /// port's buffer is full.
    fn send_parts(&mut self, port: u8, parts: &[&[u8]]) -> bool {
        let Some(q) = self.tx.get_mut(port as usize) else {
            return false;
        };
        if q.push_frame(parts) {
            true
        } else {
            self.stats.tx_dropped += 1;
            false
        }
    }

    /// Whether `port` leads somewhere: a UART port with a known neighbour, the USB port once
    /// the computer has been heard on it.
    fn link_up(&self, port: u8) -> bool {
        (port == USB_PORT && self.usb_seen)
            || self
                .neighbours
                .get(port as usize)
                .is_some_and(|n| n.is_some())
    }

    fn handle(&mut self, port: u8, p: PacketRef<'_>, now_us: u64) {
        match p {
            PacketRef::Hello(h) => {
                if (port as usize) < UART_PORTS {
                    let n = Neighbour {
                        id: h.id,
                        port: h.port,
                    };
                    let known = self.neighbours[port as usize].map(|(k, _)| k);
                    self.neighbours[port as usize] = Some((n, now_us));
                    if known != Some(n) || h.answer {
                        // Answer at once so the far side learns this link without waiting a
                        // period: a new link here, or the far side asks (it restarted and
                        // knows nothing on its port while this side's entry is unchanged).
                        // The answer does not ask back: this side now knows the port.
                        self.send_hello(port, false);
                    }
                }
            }
            PacketRef::Routed(r) => self.on_routed(port, &r, now_us),
            PacketRef::SweepRequest(s) => self.on_sweep_request(port, s, now_us),
            PacketRef::SweepReply(s) => self.on_sweep_reply(port, &s),
        }
    }

    fn on_routed(&mut self, port: u8, r: &RoutedRef<'_>, now_us: u64) {
        // The return path must take `port`.
        if r.ret.len() >= MAX_HOPS {
            self.drop_packet(DropReason::ReturnPathFull);
            return;
        }
        if (r.hop as usize) < r.route.len() {
            let out = r.route[r.hop as usize];
            if !self.link_up(out) {
                let message = Message::RouteError {
                    id: self.config.id,
                    hop: r.hop,
                    port: out,
                    code: RouteErrorCode::NoLink,
                };
                self.reply(r.tag, r.ret, port, &message);
                return;
            }
            // The received body with the hop counter bumped and `port` appended to the return
            // path: the message goes on as it came.
            let head = routed_header(r.tag, r.route.len() as u8, r.hop + 1);
            let len = head.len() + r.route.len() + 1 + r.ret.len() + 1 + r.message_bytes.len();
            if len > MAX_BODY {
                // No room for the return path's new byte.
                self.drop_packet(DropReason::BodyFull);
                return;
            }
            self.stats.forwarded += 1;
            let ret_len = [r.ret.len() as u8 + 1];
            self.send_parts(
                out,
                &[&head, r.route, &ret_len, r.ret, &[port], r.message_bytes],
            );
            return;
        }
        if !r.message.is_request() {
            self.drop_packet(DropReason::ReplyAtModule);
            return;
        }
        let answer = self.execute(r.message, now_us);
        self.reply(r.tag, r.ret, port, &answer);
    }

    /// Sends `message` back along the return path `ret` of a packet that came in on `port`
    /// (the route is `port` then `ret` reversed).
    fn reply(&mut self, tag: u16, ret: &[u8], port: u8, message: &Message) {
        let mut route = Hops::new();
        let _ = route.push(port);
        for p in ret.iter().rev() {
            let _ = route.push(*p);
        }
        let Ok(n) = encode_routed(
            &mut self.scratch,
            tag,
            1,
            route.iter().copied(),
            &[],
            message,
        ) else {
            self.drop_packet(DropReason::AnswerTooLong);
            return;
        };
        let Node {
            tx, scratch, stats, ..
        } = self;
        if !tx[port as usize].push_frame(&[&scratch[..n]]) {
            stats.tx_dropped += 1;
        }
    }

    fn record(&self, query: Query, now_us: u64) -> Record {
        let data = match query {
            Query::Identity => RecordData::Identity(Identity {
                kind: self.config.kind,
                firmware: FIRMWARE_VERSION,
                bands: self.config.bands & 0x0F,
                uptime_ms: (now_us.saturating_sub(self.started_us) / 1000) as u32,
            }),
            Query::Neighbours => RecordData::Neighbours(self.neighbours()),
            Query::Lengths => RecordData::Lengths(self.sensor.lengths(
                &self.state.bands,
                now_us,
                self.stale_us(),
            )),
            Query::Raw => RecordData::Raw(self.sensor.raw()),
            Query::Control => RecordData::Control(ControlStatus {
                bands: core::array::from_fn(|b| {
                    let c = &self.controllers[b];
                    BandControl {
                        state: c.state(),
                        // Targets come in 0.01 mm as a u16 (`Targets`), so they fit again.
                        target: (c.target_um() / 10).clamp(0, u16::MAX as i32) as u16,
                        duty: c.duty(),
                    }
                }),
            }),
        };
        Record {
            id: self.config.id,
            data,
        }
    }

    fn persist(&mut self) {
        self.flash_due = true;
    }

    fn execute(&mut self, m: Message, now_us: u64) -> Message {
        let id = self.config.id;
        let command = m.type_byte();
        let nack = |code| Message::Nack { id, command, code };
        let ack = Message::Ack { id, command };
        match m {
            Message::Identify => Message::Reply(self.record(Query::Identity, now_us)),
            Message::ListNeighbours => Message::Reply(self.record(Query::Neighbours, now_us)),
            Message::ReadLengths => Message::Reply(self.record(Query::Lengths, now_us)),
            Message::ReadRaw => Message::Reply(self.record(Query::Raw, now_us)),
            Message::ReadControl => Message::Reply(self.record(Query::Control, now_us)),
            Message::ReadCalibration => Message::Calibration {
                id,
                bands: self.state.bands,
            },
            Message::Calibrate(op) => {
                match op {
                    CalibrateOp::ZeroAt { band, extension } => {
                        let stale = self.stale_us();
                        let bands = if band == 0xFF {
                            0..BANDS
                        } else {
                            band as usize..band as usize + 1
                        };
                        // Every band named must read; `ff` names the fitted ones (at least one).
                        let fitted = |b: usize| self.config.bands & (1 << b) != 0;
                        if band == 0xFF && !bands.clone().any(fitted) {
                            return nack(NackCode::SensorFault);
                        }
                        for b in bands.clone() {
                            if (band != 0xFF || fitted(b))
                                && self.sensor.reading(b, now_us, stale).status != BandStatus::Ok
                            {
                                return nack(NackCode::SensorFault);
                            }
                        }
                        for b in bands {
                            let r = self.sensor.reading(b, now_us, stale);
                            if r.status == BandStatus::Ok {
                                let c = &mut self.state.bands[b];
                                c.offset_um = c.offset_for(r.position_um, extension as i32 * 10);
                            }
                        }
                    }
                    CalibrateOp::Set { cal, band } => {
                        if !SCALE_RANGE_PPM.contains(&cal.scale_ppm) {
                            return nack(NackCode::BadArgument);
                        }
                        self.state.bands[band as usize] = cal;
                    }
                    CalibrateOp::Reset => self.state.bands = [BandCalibration::default(); BANDS],
                }
                self.persist();
                Message::Calibration {
                    id,
                    bands: self.state.bands,
                }
            }
            Message::SetTargets(t) => {
                if self.config.kind != ModuleKind::Actuated {
                    return nack(NackCode::NotActuated);
                }
                if t.extension.iter().any(|&e| e as i32 * 10 > TRAVEL_UM) {
                    return nack(NackCode::BadArgument);
                }
                let stale = self.stale_us();
                let mut current = [0i32; BANDS];
                for (b, cur) in current.iter_mut().enumerate() {
                    if t.mask & (1 << b) == 0 {
                        continue;
                    }
                    let r = self.sensor.reading(b, now_us, stale);
                    if r.status != BandStatus::Ok {
                        return nack(NackCode::SensorFault);
                    }
                    *cur = self.state.bands[b].apply(r.position_um);
                }
                for (b, cur) in current.iter().enumerate() {
                    if t.mask & (1 << b) != 0 {
                        self.controllers[b].set_target(
                            t.extension[b] as i32 * 10,
                            *cur,
                            now_us,
                            t.timeout_ms as u64 * 1000,
                        );
                    }
                }
                ack
            }
            Message::Stop => {
                if self.config.kind != ModuleKind::Actuated {
                    return nack(NackCode::NotActuated);
                }
                for c in &mut self.controllers {
                    c.stop();
                }
                // Every band told 0, whatever the board was told last.
                self.motor_due = (1 << BANDS) - 1;
                ack
            }
            Message::Configure { key, value } => {
                if !self.state.settings.set(key, value) {
                    return nack(NackCode::BadArgument);
                }
                self.apply_settings();
                self.persist();
                ack
            }
            // Replies are filtered out before execute.
            _ => nack(NackCode::BadArgument),
        }
    }

    fn on_sweep_request(&mut self, port: u8, s: SweepRequest, now_us: u64) {
        let joined = self
            .recent_sweeps
            .iter()
            .flatten()
            .any(|&(n, until)| n == s.sweep && now_us < until);
        if joined {
            let decline = sweep_reply_header(
                s.sweep,
                s.query,
                sweep_flags::DECLINE | sweep_flags::LAST,
                0,
            );
            self.send_parts(port, &[&decline]);
            return;
        }
        if let Some(running) = &self.sweep
            && (s.sweep.wrapping_sub(running.sweep) as i16) < 0
        {
            // An older sweep than the running one (the computer abandoned it): not joined, or
            // copies of overlapping sweeps would keep displacing each other around the mesh's
            // cycles. No decline either: its sender gives this port up at its deadline and
            // reports that sweep incomplete.
            self.drop_packet(DropReason::OlderSweep);
            return;
        }
        // Replaces an expired entry, else the one forgotten first.
        let slot = (0..RECENT_SWEEPS)
            .min_by_key(|&i| self.recent_sweeps[i].map_or(0, |(_, until)| until))
            .unwrap_or(0);
        self.recent_sweeps[slot] = Some((s.sweep, now_us + s.budget_us as u64 + SWEEP_MEMORY_US));
        let child_budget = s.budget_us.saturating_sub(s.margin_us as u32);
        let wait = s.budget_us.saturating_sub(s.margin_us as u32 / 2);
        let mut pending = 0u8;
        let mut fwd = [0u8; 16];
        let n = SweepRequest {
            depth: s.depth.saturating_add(1),
            budget_us: child_budget,
            ..s
        }
        .encode(&mut fwd)
        .unwrap_or(0);
        let mut beyond_reach = false;
        for q in 0..UART_PORTS as u8 {
            if q != port && self.link_up(q) {
                if s.depth >= MAX_SWEEP_DEPTH {
                    beyond_reach = true;
                    continue;
                }
                pending |= 1 << q;
                self.send_parts(q, &[&fwd[..n]]);
            }
        }
        self.sweep = Some(Sweep {
            sweep: s.sweep,
            query: s.query,
            parent: port,
            pending,
            deadline_us: now_us + wait as u64,
            // Neighbours left unread at the depth limit.
            incomplete: beyond_reach,
            own_due: true,
            requested_us: now_us,
            batch: heapless::Vec::new(),
            count: 0,
        });
        if pending == 0 {
            // A leaf: nothing to forward, answer at once.
            self.finish_sweep();
        }
    }

    /// Adds this module's own record to the sweep's batch if it is still due; true if it was.
    fn add_own_record(&mut self) -> bool {
        let Some((query, at)) = self
            .sweep
            .as_ref()
            .filter(|sw| sw.own_due)
            .map(|sw| (sw.query, sw.requested_us))
        else {
            return false;
        };
        if self
            .sweep
            .as_ref()
            .is_some_and(|sw| sw.count as usize >= query.records_per_frame())
        {
            self.flush_batch(false);
        }
        let mut rec = [0u8; 64];
        let len = self.record(query, at).encode_into(&mut rec).unwrap_or(0);
        if let Some(sw) = &mut self.sweep {
            sw.own_due = false;
            if sw.batch.extend_from_slice(&rec[..len]).is_ok() {
                sw.count += 1;
            }
        }
        true
    }

    fn on_sweep_reply(&mut self, port: u8, r: &SweepReplyRef<'_>) {
        let waited = self.sweep.as_ref().is_some_and(|sw| {
            sw.sweep == r.sweep
                && sw.query == r.query
                && port != sw.parent
                && (port as usize) < UART_PORTS
                && sw.pending & (1 << port) != 0
        });
        if !waited {
            self.drop_packet(DropReason::StraySweepReply);
            return;
        }
        let Some(sw) = &mut self.sweep else { return };
        let bit = 1u8 << port;
        if r.flags & sweep_flags::DECLINE != 0 {
            sw.pending &= !bit;
        } else {
            let cap = sw.query.records_per_frame();
            for rec in r.record_bytes() {
                if self
                    .sweep
                    .as_ref()
                    .is_some_and(|sw| sw.count as usize >= cap)
                {
                    self.flush_batch(false);
                }
                if let Some(sw) = &mut self.sweep
                    && sw.batch.extend_from_slice(rec).is_ok()
                {
                    sw.count += 1;
                }
            }
            let Some(sw) = &mut self.sweep else { return };
            if r.flags & sweep_flags::INCOMPLETE != 0 {
                sw.incomplete = true;
            }
            if r.flags & sweep_flags::LAST != 0 {
                sw.pending &= !bit;
            }
        }
        if self.sweep.as_ref().is_some_and(|s| s.pending == 0) {
            self.finish_sweep();
        } else {
            self.flush_if_idle();
        }
    }

    /// Pipelining: while the parent link has nothing queued, records go up at once; while it
    /// is busy they accumulate and go up merged in one frame (headers amortised under load).
    fn flush_if_idle(&mut self) {
        let Some(sw) = &self.sweep else { return };
        if sw.count != 0 && self.tx[sw.parent as usize].is_empty() {
            self.flush_batch(false);
        }
    }

    fn flush_batch(&mut self, last: bool) {
        let Node {
            sweep, tx, stats, ..
        } = self;
        let Some(sw) = sweep else { return };
        let mut flags = 0;
        if last {
            flags |= sweep_flags::LAST;
            if sw.incomplete {
                flags |= sweep_flags::INCOMPLETE;
            }
        }
        let header = sweep_reply_header(sw.sweep, sw.query, flags, sw.count);
        let sent = tx[sw.parent as usize].push_frame(&[&header, &sw.batch]);
        sw.batch.clear();
        sw.count = 0;
        if !sent {
            stats.tx_dropped += 1;
            // Records lost to a full buffer: the sweep must not end looking complete.
            sw.incomplete = true;
        }
    }

    fn finish_sweep(&mut self) {
        self.add_own_record();
        self.flush_batch(true);
        self.sweep = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::frame_body;

    #[test]
    fn tx_ring_keeps_frames_whole_across_its_wrap_and_refuses_what_does_not_fit() {
        let mut q = TxQueue::new();
        let mut expected: heapless::Deque<u8, { 2 * TX_CAPACITY }> = heapless::Deque::new();
        let mut out = [0u8; 700];
        let mut seed = 7u32;
        let mut rand = move || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            seed >> 8
        };
        let (mut refused, mut popped) = (0, 0);
        for round in 0..400 {
            let len = (rand() % MAX_BODY as u32) as usize;
            let mut body = [0u8; MAX_BODY];
            for b in &mut body[..len] {
                *b = (rand() % 4) as u8 * 85;
            }
            let frame = frame_body(&body[..len]);
            let cut = len / 3;
            let fits = TX_CAPACITY - q.len() >= frame.len();
            assert_eq!(q.push_frame(&[&body[..cut], &body[cut..len]]), fits);
            if fits {
                for &b in &frame {
                    expected.push_back(b).unwrap();
                }
            } else {
                refused += 1;
            }
            assert_eq!(q.len(), expected.len());
            // Drain less than was queued, so the ring fills up and wraps.
            let take = (rand() % 300) as usize;
            let at_delimiter = round % 3 == 0;
            let n = q.pop(&mut out[..take], at_delimiter);
            popped += n;
            for (i, &b) in out[..n].iter().enumerate() {
                assert_eq!(Some(b), expected.pop_front());
                if at_delimiter && b == 0 {
                    assert_eq!(i, n - 1, "stopped after the delimiter");
                }
            }
            assert!(n <= take && (at_delimiter || n == take.min(q.len() + n)));
        }
        assert!(
            refused > 0 && popped > TX_CAPACITY,
            "{refused} refused, {popped} popped"
        );
        while let Some(b) = expected.pop_front() {
            assert_eq!(q.pop(&mut out[..1], false), 1);
            assert_eq!(out[0], b);
        }
        assert!(q.is_empty());
    }

    #[test]
    fn own_record_is_sent_after_a_full_batch_from_a_child() {
        use crate::frame::{FrameDecoder, encode_frame};
        let cfg = ModuleConfig {
            id: 0x77,
            kind: ModuleKind::Sensing,
            bands: 0x0F,
        };
        let mut m = Module::new(cfg, None, 0);
        for p in [0u8, 1] {
            let h = encode_frame(&Packet::Hello(Hello {
                id: 0x10 + p as u64,
                port: 0,
                answer: false,
            }));
            m.receive(p, &h, 0);
        }
        let mut sink = [0u8; 1024];
        for p in 0..PORT_COUNT as u8 {
            while m.pop_tx(p, &mut sink) != 0 {}
        }
        let req = Packet::SweepRequest(SweepRequest {
            sweep: 9,
            query: Query::Identity,
            depth: 0,
            budget_us: 100_000,
            margin_us: 1_000,
        });
        m.receive(0, &encode_frame(&req), 10);
        let cap = Query::Identity.records_per_frame();
        let record = |i: usize| Record {
            id: 0x1000 + i as u64,
            data: RecordData::Identity(Identity {
                kind: ModuleKind::Sensing,
                firmware: [0, 1],
                bands: 0x0F,
                uptime_ms: 1,
            }),
        };
        let reply = |flags, recs: &[Record]| {
            encode_frame(&Packet::SweepReply(SweepReply {
                sweep: 9,
                query: Query::Identity,
                flags,
                records: heapless::Vec::from_slice(recs).unwrap(),
            }))
        };
        // A full batch from the child before this module's first poll, then its last (empty).
        let mut full: heapless::Vec<Record, MAX_RECORDS> = heapless::Vec::new();
        for i in 0..cap {
            full.push(record(i)).unwrap();
        }
        // Polls until idle, answering the scan's conversions (bounded: a loop is a failure).
        let idle = |m: &mut Module, now| {
            for _ in 0..1000 {
                match m.poll(now) {
                    None => return,
                    Some(Action::SampleAdc) => m.adc_sample(0, 4095),
                    Some(_) => {}
                }
            }
            panic!("poll never went idle");
        };
        m.receive(1, &reply(0, &full), 20);
        idle(&mut m, 30);
        m.receive(1, &reply(sweep_flags::LAST, &[]), 40);
        idle(&mut m, 50);
        let mut d = FrameDecoder::new();
        let mut ids: heapless::Vec<u64, 64> = heapless::Vec::new();
        let mut last = false;
        loop {
            let n = m.pop_tx(0, &mut sink);
            if n == 0 {
                break;
            }
            for &b in &sink[..n] {
                if let Some(Ok(Packet::SweepReply(r))) = d.push(b) {
                    for rec in &r.records {
                        ids.push(rec.id).unwrap();
                    }
                    last |= r.flags & sweep_flags::LAST != 0;
                }
            }
        }
        assert!(last);
        assert_eq!(ids.len(), cap + 1);
        assert!(ids.contains(&0x77));
    }

    #[test]
    fn a_page_with_a_zero_hello_period_is_not_run() {
        use crate::calibration::StoredState;
        let mut state = StoredState::default();
        state.settings.hello_period_ms = 0;
        let cfg = ModuleConfig {
            id: 0x78,
            kind: ModuleKind::Sensing,
            bands: 0x0F,
        };
        let mut m = Module::new(cfg, Some(&state.to_page()), 0);
        assert_eq!(*m.settings(), Settings::DEFAULT);
        // One round of hellos, then the module is idle until the next period.
        for now in [0, 10, 20] {
            for _ in 0..1000 {
                match m.poll(now) {
                    None => break,
                    Some(Action::SampleAdc) => m.adc_sample(0, 4095),
                    Some(_) => {}
                }
            }
        }
        assert!(m.next_deadline_us() > 20);
        let hello = crate::frame::encode_frame(&Packet::Hello(Hello {
            id: 0x78,
            port: 0,
            answer: true,
        }));
        assert_eq!(m.tx_len(0), hello.len(), "one hello on port 0");
    }
}
