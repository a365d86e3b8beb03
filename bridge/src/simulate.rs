//! A simulated relay on a pseudo-terminal: a [`MeshSim`] in a thread, its relay's USB link
//! shuttled to the master side of a pty, so that a bridge (or any serial tool) can open the
//! slave path as if a real relay were plugged in.
//!
//! Simulated time is paced to wall time: the thread moves the simulation's clock to the time
//! elapsed since start, in steps of at most [`STEP`], so the mesh runs at its real byte rates
//! (as long as the machine keeps up; [`SimRelayReport::max_lag_us`] says how far it fell
//! behind).

use std::io;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use meshtwin_meshsim::{BandSource, MeshSim, SimConfig, Topology, TopologyError};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use serialport::TTYPort;

use crate::link::{Link, SerialLink};

/// The longest wait of the shuttle for bytes from the computer.
pub const STEP: Duration = Duration::from_millis(1);

/// Simulated time run before the pseudo-terminal carries bytes, microseconds (the mesh
/// exchanges its first hellos in this time).
pub const SETTLE_US: u64 = 20_000;

/// What can go wrong starting a simulated relay.
#[derive(Debug, thiserror::Error)]
pub enum SimRelayError {
    /// The topology does not validate.
    #[error("topology: {0}")]
    Topology(#[from] TopologyError),
    /// The pseudo-terminal could not be made.
    #[error("pseudo-terminal: {0}")]
    Pty(#[from] serialport::Error),
    /// The device path could not be made to point at the pseudo-terminal.
    #[error("device path {path}: {error}")]
    Device {
        /// The path asked for.
        path: PathBuf,
        /// What went wrong.
        error: String,
    },
}

/// A disturbance of the running mesh ([`SimRelay::inject`], [`SimRelay::schedule`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Corruption (one bit flipped) and loss probabilities per byte on every UART link.
    Faults {
        /// Corruption probability.
        corruption: f64,
        /// Loss probability.
        loss: f64,
    },
    /// Corruption and loss per byte on the USB link toward the computer.
    UsbFaults {
        /// Corruption probability.
        corruption: f64,
        /// Loss probability.
        loss: f64,
    },
    /// Every cable of a module pulled (both directions lose every byte).
    Unplug {
        /// Module index.
        module: usize,
    },
    /// The cables of an unplugged module back in (they follow the mesh-wide faults again).
    Replug {
        /// Module index.
        module: usize,
    },
    /// A module restarts ([`MeshSim::restart_module`]); the relay's index for a relay reset.
    Restart {
        /// Module index.
        module: usize,
    },
    /// The plugs of two ports exchanged ([`MeshSim::swap_cables`]).
    SwapCables {
        /// One port: module index and port.
        a: (usize, u8),
        /// The other port.
        b: (usize, u8),
    },
    /// The relay resets as a real one does on USB: it restarts, its serial device vanishes
    /// (the pseudo-terminal hangs up and the device path is removed) and, `gone` later, a new
    /// pseudo-terminal appears behind the same device path ([`start_sim_relay_at`]). Without
    /// a device path only the restart happens.
    Reenumerate {
        /// How long the device is away.
        gone: Duration,
    },
}

enum Command {
    Inject(Fault),
    Schedule(u64, Fault),
    Faults {
        corruption: f64,
        loss: f64,
    },
    LinkFaults {
        module: usize,
        port: u8,
        corruption: f64,
        loss: f64,
    },
    UsbFaults {
        corruption: f64,
        loss: f64,
    },
    Stop,
}

/// What the shuttle did, returned by [`SimRelay::stop`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimRelayReport {
    /// Bytes from the computer to the relay.
    pub bytes_in: u64,
    /// Bytes from the relay to the computer.
    pub bytes_out: u64,
    /// Bytes toward the computer corrupted by [`SimRelay::set_usb_faults`].
    pub usb_corrupted: u64,
    /// Bytes toward the computer dropped by [`SimRelay::set_usb_faults`].
    pub usb_lost: u64,
    /// Simulated time at stop, microseconds.
    pub sim_us: u64,
    /// Largest amount simulated time fell behind wall time, microseconds.
    pub max_lag_us: u64,
    /// Module restarts carried out.
    pub restarts: u64,
    /// Cable swaps carried out.
    pub cable_swaps: u64,
    /// Modules unplugged.
    pub unplugs: u64,
    /// Faults refused (a module or port that does not exist).
    pub refused: u64,
    /// Times the relay's serial device vanished and came back ([`Fault::Reenumerate`]).
    pub reenumerations: u64,
}

/// A running simulated relay.
pub struct SimRelay {
    path: Option<String>,
    control: Sender<Command>,
    thread: Option<JoinHandle<SimRelayReport>>,
    // Held open so that the pty does not hang up between the bridge's opens.
    _slave: Option<TTYPort>,
}

impl SimRelay {
    /// The path to open: the pseudo-terminal's slave, e.g. `/dev/pts/7`, or the device path of
    /// [`start_sim_relay_at`] (`None` for [`start_sim_on_link`]).
    pub fn path(&self) -> Option<&str> {
        self.path.as_deref()
    }

    /// Corruption and loss probabilities of every UART link of the mesh
    /// ([`MeshSim::set_faults`]).
    pub fn set_faults(&self, corruption: f64, loss: f64) {
        let _ = self.control.send(Command::Faults { corruption, loss });
    }

    /// Corruption and loss of the link leaving module `module` by `port`; loss 1 unplugs it.
    pub fn set_link_faults(&self, module: usize, port: u8, corruption: f64, loss: f64) {
        let _ = self.control.send(Command::LinkFaults {
            module,
            port,
            corruption,
            loss,
        });
    }

    /// Corruption (one bit flipped) and loss probabilities per byte on the relay's USB link
    /// toward the computer (the mesh simulator itself models the USB link as clean).
    pub fn set_usb_faults(&self, corruption: f64, loss: f64) {
        let _ = self.control.send(Command::UsbFaults { corruption, loss });
    }

    /// Applies `fault` at once.
    pub fn inject(&self, fault: Fault) {
        let _ = self.control.send(Command::Inject(fault));
    }

    /// Applies `fault` when the simulated clock is `at` past the simulation's start (the
    /// settling before the first byte, [`SETTLE_US`], not counted).
    pub fn schedule(&self, at: Duration, fault: Fault) {
        let _ = self.control.send(Command::Schedule(micros(at), fault));
    }

    /// Stops the simulation and returns its report.
    pub fn stop(mut self) -> SimRelayReport {
        self.finish()
    }

    fn finish(&mut self) -> SimRelayReport {
        let _ = self.control.send(Command::Stop);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for SimRelay {
    fn drop(&mut self) {
        self.finish();
    }
}

/// Starts `topology` under `config` in a thread behind a new pseudo-terminal pair; open
/// [`SimRelay::path`] with [`serialport::new`] (any baud: a pty ignores it).
pub fn start_sim_relay(topology: Topology, config: SimConfig) -> Result<SimRelay, SimRelayError> {
    topology.validate()?;
    start_sim_relay_with_source(topology, config, None)
}

/// As [`start_sim_relay`], with the band model `make_source` builds.
pub fn start_sim_relay_with_source(
    topology: Topology,
    config: SimConfig,
    make_source: Option<SourceFactory>,
) -> Result<SimRelay, SimRelayError> {
    topology.validate()?;
    let (master, slave) = TTYPort::pair()?;
    let path = serialport::SerialPort::name(&slave);
    let mut r = start_sim_with_source(
        topology,
        config,
        SerialLink::from_port(Box::new(master)),
        make_source,
    )?;
    r.path = path;
    r._slave = Some(slave);
    Ok(r)
}

/// As [`start_sim_relay_with_source`], with the pseudo-terminal behind `device`, a symbolic
/// link the simulation owns (as udev's `/dev/serial/by-id/...` names a USB device whatever
/// `/dev/ttyACMn` it got): open `device`. On [`Fault::Reenumerate`] the pty hangs up, the link
/// goes, and a new pty appears behind it. `device` must not exist, or be a symbolic link
/// (a stale one from an earlier run is replaced); it is removed when the simulation stops.
pub fn start_sim_relay_at(
    topology: Topology,
    config: SimConfig,
    device: &Path,
    make_source: Option<SourceFactory>,
) -> Result<SimRelay, SimRelayError> {
    topology.validate()?;
    let usb = PtyDevice::plug(device.to_path_buf())?;
    let mut r = spawn(topology, config, usb, make_source)?;
    r.path = Some(device.to_string_lossy().into_owned());
    Ok(r)
}

/// A duration in the simulated clock's microseconds; one past its range (some 584 000 years)
/// is the end of time, not its remainder after wrapping (a fault for then happening now).
fn micros(d: Duration) -> u64 {
    u64::try_from(d.as_micros()).unwrap_or(u64::MAX)
}

/// The relay's side of the computer link, as the shuttle sees it: bytes, and for a device
/// that can vanish, unplugging and plugging back.
trait UsbEnd: Link {
    /// The device goes away (false: this end cannot).
    fn unplug(&mut self) -> bool {
        false
    }
    /// The device comes back.
    fn replug(&mut self) -> io::Result<()> {
        Ok(())
    }
    /// The simulation stops.
    fn close(&mut self) {}
}

/// Any link, which cannot vanish.
struct Fixed<L>(L);

impl<L: Link> Link for Fixed<L> {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.0.read_timeout(buf, timeout)
    }
    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.0.write_all_bytes(bytes)
    }
}

impl<L: Link> UsbEnd for Fixed<L> {}

/// A pseudo-terminal behind a device path that the simulation points at it.
struct PtyDevice {
    device: PathBuf,
    master: Option<SerialLink>,
    // Held open so that the pty does not hang up between the bridge's opens.
    slave: Option<TTYPort>,
}

impl PtyDevice {
    fn plug(device: PathBuf) -> Result<Self, SimRelayError> {
        match std::fs::symlink_metadata(&device) {
            Ok(m) if !m.file_type().is_symlink() => {
                return Err(SimRelayError::Device {
                    path: device,
                    error: "exists and is not a symbolic link; not replacing it".into(),
                });
            }
            _ => {}
        }
        let mut d = PtyDevice {
            device,
            master: None,
            slave: None,
        };
        d.replug().map_err(|e| SimRelayError::Device {
            path: d.device.clone(),
            error: e.to_string(),
        })?;
        Ok(d)
    }

    fn remove_link(&self) {
        if std::fs::symlink_metadata(&self.device).is_ok_and(|m| m.file_type().is_symlink()) {
            let _ = std::fs::remove_file(&self.device);
        }
    }
}

impl Link for PtyDevice {
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        match self.master.as_mut() {
            Some(m) => m.read_timeout(buf, timeout),
            None => {
                std::thread::sleep(timeout);
                Ok(0)
            }
        }
    }
    fn write_all_bytes(&mut self, bytes: &[u8]) -> io::Result<()> {
        match self.master.as_mut() {
            Some(m) => m.write_all_bytes(bytes),
            None => Ok(()),
        }
    }
}

impl UsbEnd for PtyDevice {
    fn unplug(&mut self) -> bool {
        self.master = None;
        self.slave = None;
        self.remove_link();
        true
    }

    fn replug(&mut self) -> io::Result<()> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::other)?;
        let target = serialport::SerialPort::name(&slave)
            .ok_or_else(|| io::Error::other("the new pseudo-terminal has no name"))?;
        // Point the device path at it in one step: a link beside it, renamed over it.
        let mut tmp = self.device.clone().into_os_string();
        tmp.push(".new");
        let tmp = PathBuf::from(tmp);
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&target, &tmp)?;
        std::fs::rename(&tmp, &self.device)?;
        self.master = Some(SerialLink::from_port(Box::new(master)));
        self.slave = Some(slave);
        Ok(())
    }

    fn close(&mut self) {
        self.unplug();
    }
}

/// Starts `topology` under `config` in a thread whose relay's USB link is `link` (for
/// example one end of [`crate::link::pipe`]).
pub fn start_sim_on_link(
    topology: Topology,
    config: SimConfig,
    link: impl Link + Send + 'static,
) -> Result<SimRelay, SimRelayError> {
    start_sim_with_source(topology, config, link, None)
}

/// Makes a band model in the simulation's thread (a [`BandSource`] is not `Send`).
pub type SourceFactory = Box<dyn FnOnce() -> BandSource + Send>;

/// As [`start_sim_on_link`], with the band model `make_source` builds (the simulator's
/// default, every band at 50 mm, when `None`).
pub fn start_sim_with_source(
    topology: Topology,
    config: SimConfig,
    link: impl Link + Send + 'static,
    make_source: Option<SourceFactory>,
) -> Result<SimRelay, SimRelayError> {
    topology.validate()?;
    spawn(topology, config, Fixed(link), make_source)
}

fn spawn(
    topology: Topology,
    config: SimConfig,
    usb: impl UsbEnd + Send + 'static,
    make_source: Option<SourceFactory>,
) -> Result<SimRelay, SimRelayError> {
    let (control, commands) = channel();
    let seed = config.seed;
    let thread = std::thread::Builder::new()
        .name("meshtwin-sim-relay".into())
        .spawn(move || {
            // MeshSim holds a boxed band source that is not Send: build it in this thread.
            match MeshSim::new(topology, config) {
                Ok(mut sim) => {
                    if let Some(make) = make_source {
                        sim.set_band_source(make());
                    }
                    shuttle(sim, usb, commands, seed)
                }
                Err(_) => SimRelayReport::default(),
            }
        })
        .map_err(|e| SimRelayError::Pty(e.into()))?;
    Ok(SimRelay {
        path: None,
        control,
        thread: Some(thread),
        _slave: None,
    })
}

fn shuttle(
    sim: MeshSim,
    mut link: impl UsbEnd,
    commands: Receiver<Command>,
    seed: u64,
) -> SimRelayReport {
    let report = run_shuttle(sim, &mut link, commands, seed);
    link.close();
    report
}

fn run_shuttle(
    mut sim: MeshSim,
    link: &mut impl UsbEnd,
    commands: Receiver<Command>,
    seed: u64,
) -> SimRelayReport {
    let mut report = SimRelayReport::default();
    let mut usb = (0.0f64, 0.0f64);
    let mut rng = SmallRng::seed_from_u64(seed ^ 0x5553_4221);
    // The mesh has been powered for a while when the computer connects: let the first hellos
    // cross every cable before any byte from the computer arrives.
    sim.advance(SETTLE_US);
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    let mut plan: Vec<(u64, Fault)> = Vec::new();
    // When an unplugged device comes back (simulated clock, microseconds).
    let mut back_at: Option<u64> = None;
    loop {
        loop {
            match commands.try_recv() {
                Ok(Command::Inject(Fault::Reenumerate { gone })) => {
                    reenumerate(&mut sim, link, gone, &mut report, &mut back_at)
                }
                Ok(Command::Inject(f)) => apply(&mut sim, f, &mut usb, &mut report),
                Ok(Command::Schedule(at, f)) => {
                    plan.push((SETTLE_US.saturating_add(at), f));
                    plan.sort_by_key(|(t, _)| *t);
                }
                Ok(Command::Faults { corruption, loss }) => sim.set_faults(corruption, loss),
                Ok(Command::LinkFaults {
                    module,
                    port,
                    corruption,
                    loss,
                }) => {
                    if module < sim.topology().modules.len() && port < 4 {
                        sim.set_link_faults(module, port, corruption, loss);
                    }
                }
                Ok(Command::UsbFaults { corruption, loss }) => {
                    usb = (corruption.clamp(0.0, 1.0), loss.clamp(0.0, 1.0));
                }
                Ok(Command::Stop) | Err(TryRecvError::Disconnected) => {
                    report.sim_us = sim.now_us();
                    return report;
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        while plan.first().is_some_and(|(t, _)| *t <= sim.now_us()) {
            let (_, f) = plan.remove(0);
            match f {
                Fault::Reenumerate { gone } => {
                    reenumerate(&mut sim, link, gone, &mut report, &mut back_at)
                }
                f => apply(&mut sim, f, &mut usb, &mut report),
            }
        }
        if back_at.is_some_and(|t| t <= sim.now_us()) {
            back_at = None;
            match link.replug() {
                Ok(()) => tracing::info!("simulated mesh: the relay is back on USB"),
                Err(e) => tracing::warn!("simulated mesh: the relay could not come back: {e}"),
            }
        }
        match link.read_timeout(&mut buf, STEP) {
            Ok(n) => {
                report.bytes_in += n as u64;
                sim.write_to_relay(&buf[..n]);
            }
            // EIO while no one has the pty's slave open: wait for the next open.
            Err(_) => std::thread::sleep(STEP),
        }
        let wall_us = SETTLE_US + start.elapsed().as_micros() as u64;
        let now = sim.now_us();
        if wall_us > now {
            report.max_lag_us = report.max_lag_us.max(wall_us - now);
            sim.advance(wall_us - now);
        }
        let mut out = sim.read_from_relay();
        if out.is_empty() {
            continue;
        }
        if usb != (0.0, 0.0) {
            out.retain_mut(|b| {
                if usb.1 > 0.0 && rng.random_bool(usb.1) {
                    report.usb_lost += 1;
                    return false;
                }
                if usb.0 > 0.0 && rng.random_bool(usb.0) {
                    report.usb_corrupted += 1;
                    *b ^= 1 << rng.random_range(0..8);
                }
                true
            });
        }
        report.bytes_out += out.len() as u64;
        if let Err(e) = link.write_all_bytes(&out) {
            tracing::debug!("simulated relay: write toward the computer failed: {e}");
        }
    }
}

/// A relay reset on USB ([`Fault::Reenumerate`]).
fn reenumerate(
    sim: &mut MeshSim,
    link: &mut impl UsbEnd,
    gone: Duration,
    report: &mut SimRelayReport,
    back_at: &mut Option<u64>,
) {
    let relay = sim.topology().relay;
    if sim.restart_module(relay) {
        report.restarts += 1;
    }
    if link.unplug() {
        report.reenumerations += 1;
        *back_at = Some(sim.now_us().saturating_add(micros(gone)));
        tracing::info!("simulated mesh: the relay restarted and left USB");
    } else {
        tracing::info!("simulated mesh: the relay restarted (its link cannot vanish)");
    }
}

fn apply(sim: &mut MeshSim, fault: Fault, usb: &mut (f64, f64), report: &mut SimRelayReport) {
    let n = sim.topology().modules.len();
    let cables = |sim: &MeshSim, module: usize| -> Vec<(usize, u8)> {
        let mut v = Vec::new();
        for (p, l) in sim.topology().modules[module].ports.iter().enumerate() {
            if let Some(l) = l {
                v.push((module, p as u8));
                v.push((l.module, l.port));
            }
        }
        v
    };
    match fault {
        Fault::Faults { corruption, loss } => sim.set_faults(corruption, loss),
        Fault::UsbFaults { corruption, loss } => {
            *usb = (corruption.clamp(0.0, 1.0), loss.clamp(0.0, 1.0));
        }
        Fault::Unplug { module } if module < n => {
            for (i, p) in cables(sim, module) {
                sim.set_link_faults(i, p, 0.0, 1.0);
            }
            report.unplugs += 1;
            tracing::info!("simulated mesh: module {module} unplugged");
        }
        Fault::Replug { module } if module < n => {
            for (i, p) in cables(sim, module) {
                sim.clear_link_faults(i, p);
            }
            tracing::info!("simulated mesh: module {module} plugged back in");
        }
        Fault::Restart { module } if sim.restart_module(module) => {
            report.restarts += 1;
            tracing::info!("simulated mesh: module {module} restarted");
        }
        Fault::SwapCables { a, b } if sim.swap_cables(a, b).is_ok() => {
            report.cable_swaps += 1;
            tracing::info!(
                "simulated mesh: plugs of module {} port {} and module {} port {} swapped",
                a.0,
                a.1,
                b.0,
                b.1
            );
        }
        other => {
            report.refused += 1;
            tracing::warn!("simulated mesh: fault {other:?} names no such module or port");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_time_past_the_simulated_clock_is_its_end_not_a_wrapped_remainder() {
        // 2^64 microseconds and 48 384 more: wrapped, a fault for then would happen 48 ms in.
        let past = Duration::from_secs(18_446_744_073_709) + Duration::from_micros(600_000);
        assert_eq!(micros(past), u64::MAX);
        assert_eq!(micros(Duration::MAX), u64::MAX);
        assert_eq!(micros(Duration::from_millis(2_500)), 2_500_000);
    }
}
