//! `meshtwin simulate`: a simulated mesh whose relay is a pseudo-terminal any program can open
//! as a serial port, with faults injected on a schedule.

use std::io::Write;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use meshtwin_bridge::{Fault, mesh_of_scene, start_sim_relay, start_sim_relay_at};
use meshtwin_meshsim::SimConfig;

use super::io::read_scene;

/// Arguments of `meshtwin simulate`.
///
/// Times are seconds of simulated time from the start of the simulation (which runs at wall
/// speed), written `2.5` or `2.5s`. Modules are named by their scene edge (module `e` is edge
/// `e`), ports 0..=3 as in `docs/bridge.md`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// The scene whose mesh to simulate (modules cabled as their winged edges).
    #[arg(long)]
    pub scene: PathBuf,
    /// The scene edge whose module is the relay on USB.
    #[arg(long, default_value_t = 0)]
    pub relay: usize,
    /// UART baud rate between modules.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(1..))]
    pub baud: u32,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long, value_name = "T")]
    pub seconds: Option<Seconds>,
    /// Probability that a byte on a UART link arrives with one bit flipped (its frame then
    /// fails the CRC at the next module), from the start.
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    pub crc_error_rate: f64,
    /// Probability that a byte on a UART link is lost, from the start.
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    pub drop_rate: f64,
    /// Probability that a byte from the relay to the computer arrives with one bit flipped
    /// (the bridge counts the frame as a CRC/format error).
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    pub usb_crc_error_rate: f64,
    /// Probability that a byte from the relay to the computer is lost.
    #[arg(long, default_value_t = 0.0, value_parser = probability)]
    pub usb_drop_rate: f64,
    /// Pull every cable of a module at a time, and plug them back at an optional later time:
    /// `EDGE@START` or `EDGE@START..END` (e.g. `12@2..3.5`). Repeatable.
    #[arg(long, value_name = "EDGE@START[..END]")]
    pub unplug: Vec<Unplug>,
    /// Restart the relay at this time: its neighbour table, sweep state, counters and uptime
    /// start again. Repeatable.
    #[arg(long, value_name = "T")]
    pub relay_reset_at: Vec<Seconds>,
    /// Exchange the plugs of two ports at a time: `EDGE:PORT,EDGE:PORT@T` (e.g. `7:0,7:1@4`).
    /// Repeatable.
    #[arg(long, value_name = "EDGE:PORT,EDGE:PORT@T")]
    pub swap_cable: Vec<Swap>,
    /// Put the relay behind this device path, a symbolic link to its pseudo-terminal that the
    /// simulation owns (as udev's `/dev/serial/by-id/...`); printed instead of the pty. It must
    /// not exist or be a symbolic link; it is removed at the end.
    #[arg(long)]
    pub device: Option<PathBuf>,
    /// Reset the relay as a real one resets on USB, at a time: it restarts, its device
    /// vanishes (the pty hangs up) and comes back as a new pty behind `--device` after GONE
    /// seconds (default 0.5): `T` or `T:GONE`. Needs `--device`. Repeatable.
    #[arg(long, value_name = "T[:GONE]")]
    pub relay_reenumerate_at: Vec<Reenumerate>,
}

/// `--relay-reenumerate-at T[:GONE]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reenumerate {
    /// When the relay resets.
    pub at: Seconds,
    /// How long its device is away.
    pub gone: Seconds,
}

impl FromStr for Reenumerate {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (at, gone) = match s.split_once(':') {
            Some((a, g)) => (a.parse::<Seconds>()?, g.parse::<Seconds>()?),
            None => (s.parse::<Seconds>()?, Seconds(0.5)),
        };
        Ok(Reenumerate { at, gone })
    }
}

fn probability(s: &str) -> Result<f64, String> {
    let p: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(format!("{p} is not a probability (0 to 1)"))
    }
}

/// A time in seconds from the start of the simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seconds(pub f64);

impl FromStr for Seconds {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let t: f64 = s
            .trim()
            .trim_end_matches('s')
            .parse()
            .map_err(|_| format!("{s:?} is not a time in seconds"))?;
        // Finite, not negative, and within what a clock's duration holds.
        if Duration::try_from_secs_f64(t).is_ok() {
            Ok(Seconds(t))
        } else {
            Err(format!(
                "{s:?} is not a time from the start (0 to {:.1e} seconds)",
                Duration::MAX.as_secs_f64()
            ))
        }
    }
}

impl Seconds {
    fn duration(self) -> Duration {
        Duration::from_secs_f64(self.0)
    }
}

/// `--unplug EDGE@START[..END]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unplug {
    /// The module (scene edge).
    pub edge: usize,
    /// When its cables are pulled.
    pub start: Seconds,
    /// When they are plugged back, if ever.
    pub end: Option<Seconds>,
}

impl FromStr for Unplug {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (edge, times) = s
            .split_once('@')
            .ok_or_else(|| format!("{s:?}: expected EDGE@START or EDGE@START..END"))?;
        let edge = edge
            .trim()
            .parse()
            .map_err(|_| format!("{s:?}: {edge:?} is not an edge number"))?;
        let (start, end) = match times.split_once("..") {
            Some((a, b)) => (a.parse::<Seconds>()?, Some(b.parse::<Seconds>()?)),
            None => (times.parse::<Seconds>()?, None),
        };
        if end.is_some_and(|e| e.0 <= start.0) {
            return Err(format!("{s:?}: the end is not after the start"));
        }
        Ok(Unplug { edge, start, end })
    }
}

/// `--swap-cable EDGE:PORT,EDGE:PORT@T`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Swap {
    /// One port: module (scene edge) and port.
    pub a: (usize, u8),
    /// The other port.
    pub b: (usize, u8),
    /// When.
    pub at: Seconds,
}

impl FromStr for Swap {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?}: expected EDGE:PORT,EDGE:PORT@T (e.g. 7:0,7:1@4)");
        let (ports, at) = s.split_once('@').ok_or_else(bad)?;
        let (a, b) = ports.split_once(',').ok_or_else(bad)?;
        let port = |x: &str| -> Result<(usize, u8), String> {
            let (e, p) = x.split_once(':').ok_or_else(bad)?;
            let e = e.trim().parse().map_err(|_| bad())?;
            let p: u8 = p.trim().parse().map_err(|_| bad())?;
            if p > 3 {
                return Err(format!("{s:?}: port {p} is not 0..=3"));
            }
            Ok((e, p))
        };
        Ok(Swap {
            a: port(a)?,
            b: port(b)?,
            at: at.parse()?,
        })
    }
}

/// Runs the subcommand: prints the pseudo-terminal's path as the first line of its output.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let scene = read_scene(&args.scene)?;
    let edges = scene.edge_count();
    if args.relay >= edges {
        anyhow::bail!(
            "--relay {} is not an edge of the scene ({edges} edges)",
            args.relay
        );
    }
    for u in &args.unplug {
        if u.edge >= edges {
            anyhow::bail!("--unplug {}: no such edge ({edges} edges)", u.edge);
        }
    }
    for s in &args.swap_cable {
        for (e, _) in [s.a, s.b] {
            if e >= edges {
                anyhow::bail!("--swap-cable: edge {e} is not in the scene ({edges} edges)");
            }
        }
    }
    let mesh = mesh_of_scene(scene.topology(), args.relay);
    let config = SimConfig {
        baud: args.baud,
        corruption: args.crc_error_rate,
        loss: args.drop_rate,
        ..SimConfig::default()
    };
    if !args.relay_reenumerate_at.is_empty() && args.device.is_none() {
        anyhow::bail!("--relay-reenumerate-at needs --device (the path that survives it)");
    }
    let sim = match &args.device {
        Some(d) => start_sim_relay_at(mesh, config, d, None),
        None => start_sim_relay(mesh, config),
    }
    .context("cannot start the simulated mesh")?;
    if args.usb_crc_error_rate > 0.0 || args.usb_drop_rate > 0.0 {
        sim.inject(Fault::UsbFaults {
            corruption: args.usb_crc_error_rate,
            loss: args.usb_drop_rate,
        });
    }
    for u in &args.unplug {
        sim.schedule(u.start.duration(), Fault::Unplug { module: u.edge });
        if let Some(end) = u.end {
            sim.schedule(end.duration(), Fault::Replug { module: u.edge });
        }
    }
    for t in &args.relay_reset_at {
        sim.schedule(t.duration(), Fault::Restart { module: args.relay });
    }
    for s in &args.swap_cable {
        sim.schedule(s.at.duration(), Fault::SwapCables { a: s.a, b: s.b });
    }
    for r in &args.relay_reenumerate_at {
        sim.schedule(
            r.at.duration(),
            Fault::Reenumerate {
                gone: r.gone.duration(),
            },
        );
    }
    let path = sim
        .path()
        .context("the simulated relay has no path")?
        .to_string();
    let mut out = std::io::stdout().lock();
    writeln!(out, "{path}")?;
    out.flush()?;
    drop(out);
    eprintln!(
        "simulating {edges} T-Modules at {} baud; relay (edge {}) on {path}",
        args.baud, args.relay
    );
    let started = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(100));
        if args
            .seconds
            .is_some_and(|s| started.elapsed().as_secs_f64() >= s.0)
        {
            break;
        }
    }
    let report = sim.stop();
    eprintln!("stopped: {report:?}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_no_clock_can_count_are_refused_when_parsed() {
        for s in ["1e300", "1e20s", "inf", "NaN", "-0.5"] {
            let err = s.parse::<Seconds>().unwrap_err();
            assert!(err.contains("not a time from the start"), "{s}: {err}");
        }
        assert!("3@1e300".parse::<Unplug>().is_err());
        assert!("3@1..1e300".parse::<Unplug>().is_err());
        assert!("7:0,7:1@1e300".parse::<Swap>().is_err());
        assert!("1:1e300".parse::<Reenumerate>().is_err());
        // The largest time taken is one a duration holds.
        let t: Seconds = "1e12".parse().unwrap();
        assert_eq!(t.duration(), Duration::from_secs(1_000_000_000_000));
    }

    #[test]
    fn fault_arguments_parse_and_refuse_nonsense() {
        assert_eq!(
            "12@2..3.5s".parse::<Unplug>(),
            Ok(Unplug {
                edge: 12,
                start: Seconds(2.0),
                end: Some(Seconds(3.5))
            })
        );
        assert_eq!("3@1".parse::<Unplug>().unwrap().end, None);
        assert!(
            "3@2..1"
                .parse::<Unplug>()
                .unwrap_err()
                .contains("not after")
        );
        assert!("x@1".parse::<Unplug>().is_err());
        assert_eq!(
            "7:0,7:1@4".parse::<Swap>(),
            Ok(Swap {
                a: (7, 0),
                b: (7, 1),
                at: Seconds(4.0)
            })
        );
        assert!("7:0,7:4@4".parse::<Swap>().unwrap_err().contains("port 4"));
        assert!("7:0@4".parse::<Swap>().is_err());
        assert!("-1".parse::<Seconds>().is_err());
        assert!(probability("1.5").is_err());
        assert_eq!(
            "2:0.3".parse::<Reenumerate>(),
            Ok(Reenumerate {
                at: Seconds(2.0),
                gone: Seconds(0.3)
            })
        );
        assert_eq!("2".parse::<Reenumerate>().unwrap().gone, Seconds(0.5));
        assert!("2:x".parse::<Reenumerate>().is_err());
        assert_eq!(probability("0.01"), Ok(0.01));
    }
}
