//! Packets and messages: the byte layout of every frame body (see `docs/protocol.md`).

use crate::calibration::BandCalibration;
use crate::control::{ControlFault, ControlState};
use crate::wire::{BufferFull, DecodeError, Reader, Writer};

/// Protocol version carried in byte 0 of every frame body.
pub const PROTOCOL_VERSION: u8 = 1;
/// Largest packet body (before CRC and COBS).
pub const MAX_BODY: usize = 512;
/// Largest hop list (and return path) a routed packet carries.
pub const MAX_HOPS: usize = 128;
/// Longest route a command can take and be answered: the target's reply route is the port the
/// command came in on plus the return path, which must fit [`MAX_HOPS`].
pub const MAX_ROUTE: usize = MAX_HOPS - 1;
/// Largest number of records in one sweep reply (also bounded by [`MAX_BODY`]).
pub const MAX_RECORDS: usize = 42;
/// UART ports of a T-Module (0..=3).
pub const UART_PORTS: usize = 4;
/// Port number of the USB link to the computer (the relay's fifth port).
pub const USB_PORT: u8 = 4;
/// All ports, UART and USB.
pub const PORT_COUNT: usize = 5;
/// Bands per T-Module: 0 outer a, 1 inner a, 2 outer b, 3 inner b.
pub const BANDS: usize = 4;

/// A hop list or return path: one port number (0..=4) per hop.
pub type Hops = heapless::Vec<u8, MAX_HOPS>;

/// Packet type byte (offset 1).
mod ptype {
    pub const ROUTED: u8 = 0x01;
    pub const SWEEP_REQUEST: u8 = 0x02;
    pub const SWEEP_REPLY: u8 = 0x03;
    pub const HELLO: u8 = 0x04;
}

/// Message type byte of routed packets.
pub mod mtype {
    /// Identify request.
    pub const IDENTIFY: u8 = 0x01;
    /// List-neighbours request.
    pub const LIST_NEIGHBOURS: u8 = 0x02;
    /// Read-lengths request.
    pub const READ_LENGTHS: u8 = 0x03;
    /// Read-raw-ADC request.
    pub const READ_RAW: u8 = 0x04;
    /// Calibrate request.
    pub const CALIBRATE: u8 = 0x05;
    /// Set-targets request (actuated T-Modules).
    pub const SET_TARGETS: u8 = 0x06;
    /// Configure request.
    pub const CONFIGURE: u8 = 0x07;
    /// Stop request (actuated T-Modules).
    pub const STOP: u8 = 0x08;
    /// Read-calibration request.
    pub const READ_CALIBRATION: u8 = 0x09;
    /// Read-control request (the band controllers' states).
    pub const READ_CONTROL: u8 = 0x0A;
    /// Identity reply.
    pub const IDENTITY: u8 = 0x81;
    /// Neighbours reply.
    pub const NEIGHBOURS: u8 = 0x82;
    /// Lengths reply.
    pub const LENGTHS: u8 = 0x83;
    /// Raw ADC reply.
    pub const RAW: u8 = 0x84;
    /// Calibration reply.
    pub const CALIBRATION: u8 = 0x85;
    /// Acknowledgement.
    pub const ACK: u8 = 0x86;
    /// Control reply.
    pub const CONTROL: u8 = 0x87;
    /// Negative acknowledgement.
    pub const NACK: u8 = 0xE0;
    /// Routing error from a module on the path.
    pub const ROUTE_ERROR: u8 = 0xE1;
}

/// One frame body.
// No heap on the board: variants stay inline rather than boxed.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Packet {
    /// A source-routed packet (a command or its reply).
    Routed(Routed),
    /// A mesh-wide sweep request, flooded down the tree one hop at a time.
    SweepRequest(SweepRequest),
    /// A batch of sweep records travelling one hop up the tree.
    SweepReply(SweepReply),
    /// Neighbour discovery on one link.
    Hello(Hello),
}

/// A source-routed packet: hop list, hop counter and the return path built on the way.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Routed {
    /// Request tag chosen by the sender; the reply carries the same tag.
    pub tag: u16,
    /// Hop counter: index in `route` of the next port to send on; equal to `route.len()` at
    /// the target.
    pub hop: u8,
    /// Out-port at each module along the path, starting at the first module.
    pub route: Hops,
    /// In-port at each module passed so far (appended by each module): the return address.
    pub ret: Hops,
    /// The command or reply.
    pub message: Message,
}

/// What a sweep collects from every T-Module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum Query {
    /// [`Identity`] records.
    Identity = 1,
    /// [`NeighbourTable`] records (the topology in one sweep).
    Neighbours = 2,
    /// [`Lengths`] records.
    Lengths = 3,
    /// [`RawAdc`] records.
    Raw = 4,
    /// [`ControlStatus`] records: what each band controller is doing, and why one stopped.
    Control = 5,
}

impl Query {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::Identity,
            2 => Self::Neighbours,
            3 => Self::Lengths,
            4 => Self::Raw,
            5 => Self::Control,
            _ => return None,
        })
    }

    /// Encoded size of one record of this kind (module ID included).
    pub const fn record_len(self) -> usize {
        8 + match self {
            Self::Identity => 8,
            Self::Neighbours => 36,
            Self::Lengths => 15,
            Self::Raw => 32,
            Self::Control => 5 * BANDS,
        }
    }

    /// Records of this kind that fit one sweep reply.
    pub const fn records_per_frame(self) -> usize {
        let n = (MAX_BODY - SWEEP_REPLY_HEADER) / self.record_len();
        if n < MAX_RECORDS { n } else { MAX_RECORDS }
    }
}

/// Header bytes of a sweep reply before its records.
pub const SWEEP_REPLY_HEADER: usize = 7;

/// A sweep request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepRequest {
    /// Sweep number chosen by the computer; a module joins each sweep number once.
    pub sweep: u16,
    /// What to collect.
    pub query: Query,
    /// Hops from the relay of the module that receives this request (0 at the relay).
    pub depth: u8,
    /// Time the receiving module has to deliver its whole subtree, microseconds.
    pub budget_us: u32,
    /// Budget each level keeps back for itself when it forwards, microseconds.
    pub margin_us: u16,
}

/// Flag bits of a sweep reply.
pub mod sweep_flags {
    /// The sender's subtree is complete: no more replies for this sweep from it.
    pub const LAST: u8 = 0x01;
    /// The sender had already joined this sweep from another port: it is not a child.
    pub const DECLINE: u8 = 0x02;
    /// A part of the sender's subtree did not answer before its budget ran out.
    pub const INCOMPLETE: u8 = 0x04;
}

/// A batch of sweep records sent one hop toward the relay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SweepReply {
    /// Sweep number.
    pub sweep: u16,
    /// What the records are.
    pub query: Query,
    /// [`sweep_flags`] bits.
    pub flags: u8,
    /// Records, all of the query's kind.
    pub records: heapless::Vec<Record, MAX_RECORDS>,
}

/// Neighbour discovery: "I am `id` and this is my port `port`".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    /// Sender's module ID.
    pub id: u64,
    /// Sender's port number (0..=3) this frame left from.
    pub port: u8,
    /// The sender knows no neighbour on that port (it has just started, or the link is new):
    /// the receiver answers with its own hello at once. Bit 7 of the port byte on the wire.
    pub answer: bool,
}

/// Bit of a hello's port byte that carries [`Hello::answer`].
pub const HELLO_ANSWER: u8 = 0x80;

/// Kind of T-Module.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ModuleKind {
    /// Sensing only (bands moved by hand).
    Sensing = 0,
    /// Band motors driven by the local controller.
    Actuated = 1,
}

/// Identity record body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    /// Sensing or actuated.
    pub kind: ModuleKind,
    /// Firmware major and minor version.
    pub firmware: [u8; 2],
    /// Bit mask of fitted band sensors (bit i = band i).
    pub bands: u8,
    /// Milliseconds since the module (re)started, wrapping after 49.7 days: a computer that
    /// sees it go back knows the module restarted and forgot its state.
    pub uptime_ms: u32,
}

/// Module on the far side of one port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Neighbour {
    /// Far module's ID.
    pub id: u64,
    /// Far module's port number (0..=3).
    pub port: u8,
}

/// Neighbours record body: per UART port, the module on the far side if known.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NeighbourTable {
    /// Index = this module's port.
    pub ports: [Option<Neighbour>; UART_PORTS],
}

/// Reading state of one band (two bits on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum BandStatus {
    /// A valid, settled reading.
    Ok = 0,
    /// Both probes floating: the head touches no pad.
    Floating = 1,
    /// The two probes read nodes that cannot occur together.
    Inconsistent = 2,
    /// No reading yet, or the last one is stale.
    NoReading = 3,
}

impl BandStatus {
    fn from_bits(v: u8) -> Self {
        match v & 3 {
            0 => Self::Ok,
            1 => Self::Floating,
            2 => Self::Inconsistent,
            _ => Self::NoReading,
        }
    }
}

/// Value of [`Lengths::length`] when the length is unknown.
pub const LENGTH_UNKNOWN: u16 = 0xFFFF;
/// Value of [`Lengths::bend`] when a side's bend is unknown.
pub const BEND_UNKNOWN: i16 = i16::MIN;

/// Lengths record body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lengths {
    /// Per band reading state.
    pub status: [BandStatus; BANDS],
    /// Band extensions, 0.01 mm (valid where `status` is `Ok`, else 0).
    pub extension: [u16; BANDS],
    /// Member length vertex centre to vertex centre, 0.01 mm, or [`LENGTH_UNKNOWN`].
    pub length: u16,
    /// Turning angle of the span of side a and side b, milliradians, positive when the outer
    /// band is longer; [`BEND_UNKNOWN`] when a band of that side has no valid reading.
    pub bend: [i16; 2],
}

impl Lengths {
    /// Band extensions in metres (None where the band has no valid reading).
    pub fn extensions_m(&self) -> [Option<f64>; BANDS] {
        core::array::from_fn(|b| {
            (self.status[b] == BandStatus::Ok).then(|| self.extension[b] as f64 / 100_000.0)
        })
    }

    /// Member length in metres, if known.
    pub fn length_m(&self) -> Option<f64> {
        (self.length != LENGTH_UNKNOWN).then(|| self.length as f64 / 100_000.0)
    }

    /// Turning angle of side a and side b in radians, where known.
    pub fn bend_rad(&self) -> [Option<f64>; 2] {
        self.bend
            .map(|b| (b != BEND_UNKNOWN).then(|| b as f64 / 1000.0))
    }
}

/// Raw ADC record body: per band `[a_pull_down, a_pull_up, b_pull_down, b_pull_up]`, 12-bit
/// counts after the oversampling filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawAdc {
    /// Index = band.
    pub counts: [[u16; 4]; BANDS],
}

/// What one band's controller is doing (one entry of a [`ControlStatus`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BandControl {
    /// Its state; [`ControlState::Stopped`] names the fault that stopped the motor.
    pub state: ControlState,
    /// Its target extension, 0.01 mm (the last one set; 0 before any).
    pub target: u16,
    /// Its motor duty, per mille, signed; 0 unless [`ControlState::Driving`].
    pub duty: i16,
}

impl BandControl {
    /// The state's byte on the wire: 0 idle, 1 driving, 2 holding, `0x10 + n` stopped by
    /// fault `n` (sensor, implausible jump, stale, timeout, stall, wrong way).
    pub const fn state_code(state: ControlState) -> u8 {
        match state {
            ControlState::Idle => 0,
            ControlState::Driving => 1,
            ControlState::Holding => 2,
            ControlState::Stopped(f) => {
                0x10 + match f {
                    ControlFault::Sensor => 0,
                    ControlFault::ImplausibleJump => 1,
                    ControlFault::Stale => 2,
                    ControlFault::Timeout => 3,
                    ControlFault::Stall => 4,
                    ControlFault::WrongWay => 5,
                }
            }
        }
    }

    /// The state of a wire byte, `None` for a byte no state has.
    pub const fn state_of_code(code: u8) -> Option<ControlState> {
        Some(match code {
            0 => ControlState::Idle,
            1 => ControlState::Driving,
            2 => ControlState::Holding,
            0x10 => ControlState::Stopped(ControlFault::Sensor),
            0x11 => ControlState::Stopped(ControlFault::ImplausibleJump),
            0x12 => ControlState::Stopped(ControlFault::Stale),
            0x13 => ControlState::Stopped(ControlFault::Timeout),
            0x14 => ControlState::Stopped(ControlFault::Stall),
            0x15 => ControlState::Stopped(ControlFault::WrongWay),
            _ => return None,
        })
    }
}

/// Control record body: the band controllers of a T-Module (all idle on a sensing one), so
/// the computer learns when an actuated module stopped a motor on its own, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlStatus {
    /// Index = band.
    pub bands: [BandControl; BANDS],
}

impl ControlStatus {
    /// The bands stopped by a fault, with the fault.
    pub fn faults(&self) -> impl Iterator<Item = (usize, ControlFault)> + '_ {
        self.bands
            .iter()
            .enumerate()
            .filter_map(|(b, c)| match c.state {
                ControlState::Stopped(f) => Some((b, f)),
                _ => None,
            })
    }
}

/// A record body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordData {
    /// Identity.
    Identity(Identity),
    /// Neighbours.
    Neighbours(NeighbourTable),
    /// Lengths.
    Lengths(Lengths),
    /// Raw ADC counts.
    Raw(RawAdc),
    /// Band controllers.
    Control(ControlStatus),
}

impl RecordData {
    /// The query that collects this kind of record.
    pub fn query(&self) -> Query {
        match self {
            Self::Identity(_) => Query::Identity,
            Self::Neighbours(_) => Query::Neighbours,
            Self::Lengths(_) => Query::Lengths,
            Self::Raw(_) => Query::Raw,
            Self::Control(_) => Query::Control,
        }
    }
}

/// One T-Module's answer: its 64-bit ID and a record body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record {
    /// Module ID (RP2040 flash unique ID).
    pub id: u64,
    /// Body.
    pub data: RecordData,
}

/// Calibration operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrateOp {
    /// Set the offset of `band` (0..=3, or 0xFF for all) so its current reading becomes
    /// `extension` (0.01 mm).
    ZeroAt {
        /// Band index or 0xFF.
        band: u8,
        /// Known extension, 0.01 mm.
        extension: u16,
    },
    /// Set the calibration of one band.
    Set {
        /// Band index 0..=3.
        band: u8,
        /// New calibration.
        cal: BandCalibration,
    },
    /// Restore the default calibration of every band.
    Reset,
}

/// Target extensions for an actuated T-Module.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Targets {
    /// Bit i set: drive band i to `extension[i]`.
    pub mask: u8,
    /// Targets, 0.01 mm (0 where the mask bit is clear).
    pub extension: [u16; BANDS],
    /// Give up (safe stop) if not reached within this many milliseconds.
    pub timeout_ms: u16,
}

/// Keys of the configure command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ConfigKey {
    /// ADC samples per probe and pull state (1..=16).
    Oversample = 1,
    /// Analog switch settle time, microseconds (1..=10 000).
    SettleUs = 2,
    /// Successive scans a new cell must be seen in before it is reported (1..=16).
    ConfirmScans = 3,
    /// Time between the starts of two scans, microseconds (100..=1 000 000).
    ScanPeriodUs = 4,
    /// Period of neighbour hello frames, milliseconds (10..=60 000).
    HelloPeriodMs = 5,
    /// Actuator rate limit, micrometres per second (1..=1 000 000).
    MaxSpeedUmPerS = 6,
    /// Controller gain: motor duty per mm of error, per mille (1..=1000).
    GainPerMille = 7,
}

impl ConfigKey {
    /// The setting's name, for errors.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Oversample => "oversample",
            Self::SettleUs => "settle time",
            Self::ConfirmScans => "confirm scans",
            Self::ScanPeriodUs => "scan period",
            Self::HelloPeriodMs => "hello period",
            Self::MaxSpeedUmPerS => "actuator rate limit",
            Self::GainPerMille => "controller gain",
        }
    }

    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::Oversample,
            2 => Self::SettleUs,
            3 => Self::ConfirmScans,
            4 => Self::ScanPeriodUs,
            5 => Self::HelloPeriodMs,
            6 => Self::MaxSpeedUmPerS,
            7 => Self::GainPerMille,
            _ => return None,
        })
    }
}

/// Reasons for a negative acknowledgement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum NackCode {
    /// The command needs an actuated T-Module.
    NotActuated = 1,
    /// An argument is out of range.
    BadArgument = 2,
    /// The sensors needed for the command have a fault.
    SensorFault = 3,
}

impl NackCode {
    fn from_u8(v: u8) -> Option<Self> {
        Some(match v {
            1 => Self::NotActuated,
            2 => Self::BadArgument,
            3 => Self::SensorFault,
            _ => return None,
        })
    }
}

/// Reasons a module on the path could not forward a routed packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum RouteErrorCode {
    /// The next hop's port has no known neighbour.
    NoLink = 1,
    /// The return path is full.
    HopLimit = 2,
}

/// The message of a routed packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// Ask for the [`Identity`] record.
    Identify,
    /// Ask for the [`NeighbourTable`] record.
    ListNeighbours,
    /// Ask for the [`Lengths`] record.
    ReadLengths,
    /// Ask for the [`RawAdc`] record.
    ReadRaw,
    /// Change the calibration (answered with [`Message::Calibration`]).
    Calibrate(CalibrateOp),
    /// Drive bands to targets (answered with [`Message::Ack`]).
    SetTargets(Targets),
    /// Change a setting (answered with [`Message::Ack`]).
    Configure {
        /// Setting.
        key: ConfigKey,
        /// New value.
        value: u32,
    },
    /// Stop all band motors (answered with [`Message::Ack`]).
    Stop,
    /// Ask for the calibration.
    ReadCalibration,
    /// Ask for the [`ControlStatus`] record.
    ReadControl,
    /// A record (reply to identify, list neighbours, read lengths, read raw or read
    /// control).
    Reply(Record),
    /// The calibration of all four bands.
    Calibration {
        /// Module ID.
        id: u64,
        /// Per band.
        bands: [BandCalibration; BANDS],
    },
    /// The command was carried out.
    Ack {
        /// Module ID.
        id: u64,
        /// Message type of the command.
        command: u8,
    },
    /// The command was refused.
    Nack {
        /// Module ID.
        id: u64,
        /// Message type of the command.
        command: u8,
        /// Why.
        code: NackCode,
    },
    /// A module on the path could not forward the packet.
    RouteError {
        /// ID of the module that gave up.
        id: u64,
        /// Hop counter when it gave up.
        hop: u8,
        /// Port it could not send on.
        port: u8,
        /// Why.
        code: RouteErrorCode,
    },
}

impl Message {
    /// Message type byte.
    pub fn type_byte(&self) -> u8 {
        use mtype::*;
        match self {
            Self::Identify => IDENTIFY,
            Self::ListNeighbours => LIST_NEIGHBOURS,
            Self::ReadLengths => READ_LENGTHS,
            Self::ReadRaw => READ_RAW,
            Self::Calibrate(_) => CALIBRATE,
            Self::SetTargets(_) => SET_TARGETS,
            Self::Configure { .. } => CONFIGURE,
            Self::Stop => STOP,
            Self::ReadCalibration => READ_CALIBRATION,
            Self::ReadControl => READ_CONTROL,
            Self::Reply(r) => match r.data {
                RecordData::Identity(_) => IDENTITY,
                RecordData::Neighbours(_) => NEIGHBOURS,
                RecordData::Lengths(_) => LENGTHS,
                RecordData::Raw(_) => RAW,
                RecordData::Control(_) => CONTROL,
            },
            Self::Calibration { .. } => CALIBRATION,
            Self::Ack { .. } => ACK,
            Self::Nack { .. } => NACK,
            Self::RouteError { .. } => ROUTE_ERROR,
        }
    }

    /// True for commands (sent toward a module), false for replies.
    pub fn is_request(&self) -> bool {
        self.type_byte() < 0x80
    }

    fn encode(&self, w: &mut Writer<'_>) -> Result<(), BufferFull> {
        w.u8(self.type_byte())?;
        match self {
            Self::Identify
            | Self::ListNeighbours
            | Self::ReadLengths
            | Self::ReadRaw
            | Self::Stop
            | Self::ReadCalibration
            | Self::ReadControl => Ok(()),
            Self::Calibrate(op) => match op {
                CalibrateOp::ZeroAt { band, extension } => {
                    w.u8(0)?;
                    w.u8(*band)?;
                    w.u16(*extension)
                }
                CalibrateOp::Set { band, cal } => {
                    w.u8(1)?;
                    w.u8(*band)?;
                    w.i32(cal.offset_um)?;
                    w.u32(cal.scale_ppm)
                }
                CalibrateOp::Reset => w.u8(2),
            },
            Self::SetTargets(t) => {
                w.u8(t.mask)?;
                for e in t.extension {
                    w.u16(e)?;
                }
                w.u16(t.timeout_ms)
            }
            Self::Configure { key, value } => {
                w.u8(*key as u8)?;
                w.u32(*value)
            }
            Self::Reply(r) => r.encode(w),
            Self::Calibration { id, bands } => {
                w.u64(*id)?;
                for b in bands {
                    w.i32(b.offset_um)?;
                    w.u32(b.scale_ppm)?;
                }
                Ok(())
            }
            Self::Ack { id, command } => {
                w.u64(*id)?;
                w.u8(*command)
            }
            Self::Nack { id, command, code } => {
                w.u64(*id)?;
                w.u8(*command)?;
                w.u8(*code as u8)
            }
            Self::RouteError {
                id,
                hop,
                port,
                code,
            } => {
                w.u64(*id)?;
                w.u8(*hop)?;
                w.u8(*port)?;
                w.u8(*code as u8)
            }
        }
    }

    fn decode(r: &mut Reader<'_>) -> Result<Self, DecodeError> {
        use mtype::*;
        let t = r.u8("message type")?;
        Ok(match t {
            IDENTIFY => Self::Identify,
            LIST_NEIGHBOURS => Self::ListNeighbours,
            READ_LENGTHS => Self::ReadLengths,
            READ_RAW => Self::ReadRaw,
            STOP => Self::Stop,
            READ_CALIBRATION => Self::ReadCalibration,
            READ_CONTROL => Self::ReadControl,
            CALIBRATE => {
                let op = r.u8("calibrate op")?;
                match op {
                    0 => {
                        let band = read_band(r, true)?;
                        let extension = r.u16("calibrate extension")?;
                        Self::Calibrate(CalibrateOp::ZeroAt { band, extension })
                    }
                    1 => {
                        let band = read_band(r, false)?;
                        let offset_um = r.i32("calibration offset")?;
                        let scale_ppm = r.u32("calibration scale")?;
                        Self::Calibrate(CalibrateOp::Set {
                            band,
                            cal: BandCalibration {
                                offset_um,
                                scale_ppm,
                            },
                        })
                    }
                    2 => Self::Calibrate(CalibrateOp::Reset),
                    v => return Err(r.invalid("calibrate op", 1, v)),
                }
            }
            SET_TARGETS => {
                let mask = r.u8("target mask")?;
                if mask > 0x0F {
                    return Err(r.invalid("target mask", 1, mask));
                }
                let mut extension = [0u16; BANDS];
                for (i, e) in extension.iter_mut().enumerate() {
                    *e = r.u16("target extension")?;
                    if mask & (1 << i) == 0 && *e != 0 {
                        return Err(r.invalid("unmasked target extension", 2, *e as u8));
                    }
                }
                let timeout_ms = r.u16("target timeout")?;
                Self::SetTargets(Targets {
                    mask,
                    extension,
                    timeout_ms,
                })
            }
            CONFIGURE => {
                let k = r.u8("config key")?;
                let key = ConfigKey::from_u8(k).ok_or_else(|| r.invalid("config key", 1, k))?;
                let value = r.u32("config value")?;
                Self::Configure { key, value }
            }
            IDENTITY => Self::Reply(Record::decode(r, Query::Identity)?),
            NEIGHBOURS => Self::Reply(Record::decode(r, Query::Neighbours)?),
            LENGTHS => Self::Reply(Record::decode(r, Query::Lengths)?),
            RAW => Self::Reply(Record::decode(r, Query::Raw)?),
            CONTROL => Self::Reply(Record::decode(r, Query::Control)?),
            CALIBRATION => {
                let id = r.u64("module id")?;
                let mut bands = [BandCalibration::default(); BANDS];
                for b in &mut bands {
                    b.offset_um = r.i32("calibration offset")?;
                    b.scale_ppm = r.u32("calibration scale")?;
                }
                Self::Calibration { id, bands }
            }
            ACK => {
                let id = r.u64("module id")?;
                let command = read_command(r)?;
                Self::Ack { id, command }
            }
            NACK => {
                let id = r.u64("module id")?;
                let command = read_command(r)?;
                let c = r.u8("nack code")?;
                let code = NackCode::from_u8(c).ok_or_else(|| r.invalid("nack code", 1, c))?;
                Self::Nack { id, command, code }
            }
            ROUTE_ERROR => {
                let id = r.u64("module id")?;
                let hop = r.u8("route error hop")?;
                let port = read_port(r, "route error port", true)?;
                let c = r.u8("route error code")?;
                let code = match c {
                    1 => RouteErrorCode::NoLink,
                    2 => RouteErrorCode::HopLimit,
                    v => return Err(r.invalid("route error code", 1, v)),
                };
                Self::RouteError {
                    id,
                    hop,
                    port,
                    code,
                }
            }
            v => return Err(r.invalid("message type", 1, v)),
        })
    }
}

fn read_band(r: &mut Reader<'_>, allow_all: bool) -> Result<u8, DecodeError> {
    let b = r.u8("band")?;
    if (b as usize) < BANDS || (allow_all && b == 0xFF) {
        Ok(b)
    } else {
        Err(r.invalid("band", 1, b))
    }
}

fn read_command(r: &mut Reader<'_>) -> Result<u8, DecodeError> {
    let c = r.u8("acknowledged command")?;
    if (mtype::IDENTIFY..=mtype::READ_CONTROL).contains(&c) {
        Ok(c)
    } else {
        Err(r.invalid("acknowledged command", 1, c))
    }
}

fn read_port(r: &mut Reader<'_>, field: &'static str, allow_usb: bool) -> Result<u8, DecodeError> {
    let p = r.u8(field)?;
    if (p as usize) < UART_PORTS || (allow_usb && p == USB_PORT) {
        Ok(p)
    } else {
        Err(r.invalid(field, 1, p))
    }
}

/// Checks `n` port bytes (0..=4) and returns them.
fn read_hops<'a>(
    r: &mut Reader<'a>,
    field: &'static str,
    n: usize,
) -> Result<&'a [u8], DecodeError> {
    let start = r.pos();
    for _ in 0..n {
        read_port(r, field, true)?;
    }
    Ok(r.since(start))
}

impl Record {
    fn encode(&self, w: &mut Writer<'_>) -> Result<(), BufferFull> {
        w.u64(self.id)?;
        match &self.data {
            RecordData::Identity(i) => {
                w.u8(i.kind as u8)?;
                w.u8(i.firmware[0])?;
                w.u8(i.firmware[1])?;
                w.u8(i.bands)?;
                w.u32(i.uptime_ms)
            }
            RecordData::Neighbours(t) => {
                for p in &t.ports {
                    match p {
                        Some(n) => {
                            w.u8(n.port)?;
                            w.u64(n.id)?;
                        }
                        None => {
                            w.u8(0xFF)?;
                            w.u64(0)?;
                        }
                    }
                }
                Ok(())
            }
            RecordData::Lengths(l) => {
                let mut s = 0u8;
                for (i, st) in l.status.iter().enumerate() {
                    s |= (*st as u8) << (2 * i);
                }
                w.u8(s)?;
                for e in l.extension {
                    w.u16(e)?;
                }
                w.u16(l.length)?;
                w.i16(l.bend[0])?;
                w.i16(l.bend[1])
            }
            RecordData::Raw(raw) => {
                for band in &raw.counts {
                    for c in band {
                        w.u16(*c)?;
                    }
                }
                Ok(())
            }
            RecordData::Control(c) => {
                for b in &c.bands {
                    w.u8(BandControl::state_code(b.state))?;
                    w.u16(b.target)?;
                    w.i16(b.duty)?;
                }
                Ok(())
            }
        }
    }

    fn decode(r: &mut Reader<'_>, query: Query) -> Result<Self, DecodeError> {
        let id = r.u64("module id")?;
        let data = match query {
            Query::Identity => {
                let k = r.u8("module kind")?;
                let kind = match k {
                    0 => ModuleKind::Sensing,
                    1 => ModuleKind::Actuated,
                    v => return Err(r.invalid("module kind", 1, v)),
                };
                let firmware = [r.u8("firmware major")?, r.u8("firmware minor")?];
                let bands = r.u8("band mask")?;
                if bands > 0x0F {
                    return Err(r.invalid("band mask", 1, bands));
                }
                let uptime_ms = r.u32("uptime")?;
                RecordData::Identity(Identity {
                    kind,
                    firmware,
                    bands,
                    uptime_ms,
                })
            }
            Query::Neighbours => {
                let mut t = NeighbourTable::default();
                for slot in &mut t.ports {
                    let p = r.u8("neighbour port")?;
                    let nid = r.u64("neighbour id")?;
                    *slot = match p {
                        0xFF if nid == 0 => None,
                        0xFF => return Err(r.invalid("absent neighbour id", 8, nid as u8)),
                        p if (p as usize) < UART_PORTS => Some(Neighbour { id: nid, port: p }),
                        p => {
                            return Err(DecodeError::Invalid {
                                field: "neighbour port",
                                offset: r.pos() - 9,
                                value: p,
                            });
                        }
                    };
                }
                RecordData::Neighbours(t)
            }
            Query::Lengths => {
                let s = r.u8("band status")?;
                let mut status = [BandStatus::Ok; BANDS];
                for (i, st) in status.iter_mut().enumerate() {
                    *st = BandStatus::from_bits(s >> (2 * i));
                }
                let mut extension = [0u16; BANDS];
                for e in &mut extension {
                    *e = r.u16("band extension")?;
                }
                let length = r.u16("module length")?;
                let bend = [r.i16("bend a")?, r.i16("bend b")?];
                RecordData::Lengths(Lengths {
                    status,
                    extension,
                    length,
                    bend,
                })
            }
            Query::Raw => {
                let mut raw = RawAdc::default();
                for band in &mut raw.counts {
                    for c in band.iter_mut() {
                        *c = r.u16("adc count")?;
                        if *c > 4095 {
                            return Err(r.invalid("adc count", 2, (*c >> 8) as u8));
                        }
                    }
                }
                RecordData::Raw(raw)
            }
            Query::Control => {
                let mut bands = [BandControl {
                    state: ControlState::Idle,
                    target: 0,
                    duty: 0,
                }; BANDS];
                for b in &mut bands {
                    let code = r.u8("control state")?;
                    let state = BandControl::state_of_code(code)
                        .ok_or_else(|| r.invalid("control state", 1, code))?;
                    let target = r.u16("control target")?;
                    let duty = r.i16("motor duty")?;
                    let bad_duty = duty.unsigned_abs() > crate::control::MAX_DUTY as u16
                        || (duty != 0 && state != ControlState::Driving);
                    if bad_duty {
                        return Err(r.invalid("motor duty", 2, duty.to_le_bytes()[1]));
                    }
                    *b = BandControl {
                        state,
                        target,
                        duty,
                    };
                }
                RecordData::Control(ControlStatus { bands })
            }
        };
        Ok(Self { id, data })
    }
}

impl Hello {
    /// Encodes this hello as a complete packet body into `buf`; returns its length.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, BufferFull> {
        let mut w = Writer::new(buf);
        w.u8(PROTOCOL_VERSION)?;
        w.u8(ptype::HELLO)?;
        w.u64(self.id)?;
        w.u8(self.port | if self.answer { HELLO_ANSWER } else { 0 })?;
        Ok(w.len())
    }
}

impl SweepRequest {
    /// Encodes this request as a complete packet body into `buf`; returns its length.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, BufferFull> {
        let mut w = Writer::new(buf);
        w.u8(PROTOCOL_VERSION)?;
        w.u8(ptype::SWEEP_REQUEST)?;
        w.u16(self.sweep)?;
        w.u8(self.query as u8)?;
        w.u8(self.depth)?;
        w.u32(self.budget_us)?;
        w.u16(self.margin_us)?;
        Ok(w.len())
    }
}

impl Record {
    /// Encodes this record (ID and body, the layout inside a sweep reply) into `buf`; returns
    /// its length, [`Query::record_len`] of its kind.
    pub fn encode_into(&self, buf: &mut [u8]) -> Result<usize, BufferFull> {
        let mut w = Writer::new(buf);
        self.encode(&mut w)?;
        Ok(w.len())
    }
}

/// The [`SWEEP_REPLY_HEADER`] bytes that start a sweep reply body of `count` records.
pub fn sweep_reply_header(
    sweep: u16,
    query: Query,
    flags: u8,
    count: u8,
) -> [u8; SWEEP_REPLY_HEADER] {
    let [s0, s1] = sweep.to_le_bytes();
    [
        PROTOCOL_VERSION,
        ptype::SWEEP_REPLY,
        s0,
        s1,
        query as u8,
        flags,
        count,
    ]
}

/// The first six bytes of a routed packet body: version, type, tag, route length, hop counter.
pub fn routed_header(tag: u16, route_len: u8, hop: u8) -> [u8; 6] {
    let [t0, t1] = tag.to_le_bytes();
    [PROTOCOL_VERSION, ptype::ROUTED, t0, t1, route_len, hop]
}

/// Encodes a routed packet body into `buf` without building a [`Routed`] value: `route` is
/// given as an iterator (a reply's route is a return path reversed), `ret` as bytes. Returns
/// the body length, or an error if it does not fit `buf` or [`MAX_BODY`] or a list is
/// longer than [`MAX_HOPS`].
pub fn encode_routed(
    buf: &mut [u8],
    tag: u16,
    hop: u8,
    route: impl ExactSizeIterator<Item = u8>,
    ret: &[u8],
    message: &Message,
) -> Result<usize, BufferFull> {
    let cap = buf.len().min(MAX_BODY);
    if route.len() > MAX_HOPS || ret.len() > MAX_HOPS {
        return Err(BufferFull { capacity: cap });
    }
    let mut w = Writer::new(&mut buf[..cap]);
    w.u8(PROTOCOL_VERSION)?;
    w.u8(ptype::ROUTED)?;
    w.u16(tag)?;
    w.u8(route.len() as u8)?;
    w.u8(hop)?;
    for p in route {
        w.u8(p)?;
    }
    w.u8(ret.len() as u8)?;
    w.bytes(ret)?;
    message.encode(&mut w)?;
    Ok(w.len())
}

/// A validated packet body whose variable-length parts stay in the received bytes: what a
/// module works from, so that forwarding or merging never builds a [`Packet`] (4 KiB for the
/// sweep reply variant) and forwarding can copy the message bytes as they came.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PacketRef<'a> {
    /// A source-routed packet.
    Routed(RoutedRef<'a>),
    /// A sweep request.
    SweepRequest(SweepRequest),
    /// A batch of sweep records.
    SweepReply(SweepReplyRef<'a>),
    /// Neighbour discovery.
    Hello(Hello),
}

/// A routed packet in its received bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoutedRef<'a> {
    /// Request tag.
    pub tag: u16,
    /// Hop counter (index in `route` of the next out-port).
    pub hop: u8,
    /// Out-ports along the path.
    pub route: &'a [u8],
    /// Return path so far.
    pub ret: &'a [u8],
    /// The decoded message.
    pub message: Message,
    /// The message's encoded bytes (type byte first): the rest of the body.
    pub message_bytes: &'a [u8],
}

/// A sweep reply in its received bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SweepReplyRef<'a> {
    /// Sweep number.
    pub sweep: u16,
    /// What the records are.
    pub query: Query,
    /// [`sweep_flags`] bits.
    pub flags: u8,
    /// The records' encoded bytes, [`Query::record_len`] each, all valid.
    pub records: &'a [u8],
}

impl<'a> SweepReplyRef<'a> {
    /// Number of records.
    pub fn count(&self) -> usize {
        self.records.len() / self.query.record_len()
    }

    /// Each record's encoded bytes.
    pub fn record_bytes(&self) -> core::slice::ChunksExact<'a, u8> {
        self.records.chunks_exact(self.query.record_len())
    }

    /// The records, decoded.
    pub fn records(&self) -> impl Iterator<Item = Record> + 'a {
        let query = self.query;
        self.record_bytes()
            .filter_map(move |b| Record::decode(&mut Reader::new(b), query).ok())
    }
}

impl<'a> PacketRef<'a> {
    /// Decodes and checks a packet body (the bytes between COBS and CRC) as
    /// [`Packet::decode`] does (the same errors), keeping its lists and records in `body`.
    pub fn parse(body: &'a [u8]) -> Result<Self, DecodeError> {
        if body.len() > MAX_BODY {
            return Err(DecodeError::TooLong {
                field: "packet body",
                offset: 0,
                len: body.len(),
                max: MAX_BODY,
            });
        }
        let mut r = Reader::new(body);
        let v = r.u8("protocol version")?;
        if v != PROTOCOL_VERSION {
            return Err(DecodeError::Version {
                found: v,
                expected: PROTOCOL_VERSION,
            });
        }
        let t = r.u8("packet type")?;
        let p = match t {
            ptype::ROUTED => {
                let tag = r.u16("tag")?;
                let at = r.pos();
                let n = r.u8("route length")? as usize;
                if n > MAX_HOPS {
                    return Err(DecodeError::TooLong {
                        field: "route length",
                        offset: at,
                        len: n,
                        max: MAX_HOPS,
                    });
                }
                let hop = r.u8("hop counter")?;
                if hop as usize > n {
                    return Err(r.invalid("hop counter", 1, hop));
                }
                let route = read_hops(&mut r, "route", n)?;
                let at = r.pos();
                let m = r.u8("return path")? as usize;
                if m > MAX_HOPS {
                    return Err(DecodeError::TooLong {
                        field: "return path",
                        offset: at,
                        len: m,
                        max: MAX_HOPS,
                    });
                }
                let ret = read_hops(&mut r, "return path", m)?;
                let start = r.pos();
                let message = Message::decode(&mut r)?;
                Self::Routed(RoutedRef {
                    tag,
                    hop,
                    route,
                    ret,
                    message,
                    message_bytes: &body[start..r.pos()],
                })
            }
            ptype::SWEEP_REQUEST => {
                let sweep = r.u16("sweep")?;
                let q = r.u8("query")?;
                let query = Query::from_u8(q).ok_or_else(|| r.invalid("query", 1, q))?;
                let depth = r.u8("depth")?;
                let budget_us = r.u32("budget")?;
                let margin_us = r.u16("margin")?;
                Self::SweepRequest(SweepRequest {
                    sweep,
                    query,
                    depth,
                    budget_us,
                    margin_us,
                })
            }
            ptype::SWEEP_REPLY => {
                let sweep = r.u16("sweep")?;
                let q = r.u8("query")?;
                let query = Query::from_u8(q).ok_or_else(|| r.invalid("query", 1, q))?;
                let flags = r.u8("sweep flags")?;
                let at = r.pos();
                let n = r.u8("record count")? as usize;
                let valid_flags = flags & !0x07 == 0
                    && (flags & sweep_flags::DECLINE == 0
                        || (flags == sweep_flags::DECLINE | sweep_flags::LAST && n == 0));
                if !valid_flags {
                    return Err(DecodeError::Invalid {
                        field: "sweep flags",
                        offset: at - 1,
                        value: flags,
                    });
                }
                if n > MAX_RECORDS {
                    return Err(DecodeError::TooLong {
                        field: "record count",
                        offset: at,
                        len: n,
                        max: MAX_RECORDS,
                    });
                }
                let start = r.pos();
                for _ in 0..n {
                    Record::decode(&mut r, query)?;
                }
                Self::SweepReply(SweepReplyRef {
                    sweep,
                    query,
                    flags,
                    records: &body[start..r.pos()],
                })
            }
            ptype::HELLO => {
                let id = r.u64("module id")?;
                let b = r.u8("hello port")?;
                let port = b & !HELLO_ANSWER;
                if port as usize >= UART_PORTS {
                    return Err(r.invalid("hello port", 1, b));
                }
                Self::Hello(Hello {
                    id,
                    port,
                    answer: b & HELLO_ANSWER != 0,
                })
            }
            v => return Err(r.invalid("packet type", 1, v)),
        };
        r.finish()?;
        Ok(p)
    }

    /// The owned packet.
    pub fn to_packet(&self) -> Packet {
        match *self {
            Self::Routed(r) => Packet::Routed(Routed {
                tag: r.tag,
                hop: r.hop,
                // Cannot fail: parse checked both lengths against MAX_HOPS.
                route: Hops::from_slice(r.route).unwrap_or_default(),
                ret: Hops::from_slice(r.ret).unwrap_or_default(),
                message: r.message,
            }),
            Self::SweepRequest(s) => Packet::SweepRequest(s),
            Self::SweepReply(s) => Packet::SweepReply(SweepReply {
                sweep: s.sweep,
                query: s.query,
                flags: s.flags,
                records: s.records().collect(),
            }),
            Self::Hello(h) => Packet::Hello(h),
        }
    }
}

impl Packet {
    /// Encodes the packet body (version byte first) into `buf`; returns its length.
    pub fn encode(&self, buf: &mut [u8]) -> Result<usize, BufferFull> {
        let cap = buf.len().min(MAX_BODY);
        let buf = &mut buf[..cap];
        match self {
            Self::Routed(p) => encode_routed(
                buf,
                p.tag,
                p.hop,
                p.route.iter().copied(),
                &p.ret,
                &p.message,
            ),
            Self::SweepRequest(s) => s.encode(buf),
            Self::SweepReply(s) => {
                let mut w = Writer::new(buf);
                w.bytes(&sweep_reply_header(
                    s.sweep,
                    s.query,
                    s.flags,
                    s.records.len() as u8,
                ))?;
                for rec in &s.records {
                    rec.encode(&mut w)?;
                }
                Ok(w.len())
            }
            Self::Hello(h) => h.encode(buf),
        }
    }

    /// Decodes a packet body (the bytes between COBS and CRC). Accepts only the canonical
    /// encoding: re-encoding a decoded packet gives the same bytes.
    pub fn decode(body: &[u8]) -> Result<Self, DecodeError> {
        PacketRef::parse(body).map(|p| p.to_packet())
    }

    /// Encoded body length.
    pub fn encoded_len(&self) -> usize {
        let mut buf = [0u8; MAX_BODY];
        self.encode(&mut buf).unwrap_or(MAX_BODY)
    }
}
