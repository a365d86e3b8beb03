//! `meshtwin bridge`: read frames from a mesh's relay over a serial port.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use meshtwin::{Scene, Sensors};
use meshtwin_bridge::{
    Assignment, Bridge, BridgeConfig, Link, MatchOptions, MeshMap, Mismatch, Notice, Recorder,
    ReopenPolicy, ReopeningLink, SerialLink, check_cabling, check_cabling_with_ids, check_id_map,
    match_topology,
};

use super::io::read_scene;

/// Arguments of `meshtwin bridge`.
#[derive(Args, Debug)]
pub struct BridgeArgs {
    /// The relay's serial port (e.g. /dev/ttyACM0, or the path `meshtwin simulate` prints).
    /// A relay that resets leaves USB and comes back as a new device: give a path that names
    /// the device (`/dev/serial/by-id/usb-...`) and the bridge opens it again.
    #[arg(long)]
    pub port: String,
    /// Seconds to keep trying to open the port again after it vanished, before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub reopen_timeout: f64,
    /// Baud rate of the port.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(1..))]
    pub baud: u32,
    /// The scene the mesh should match: frames list its edges in order. Without it, frames
    /// list the modules in enumeration order.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Module IDs per scene edge, a JSON array. Without it, or when none of the modules found
    /// is in it, the modules are matched to the scene by the structure of their cabling.
    #[arg(long)]
    pub ids: Option<PathBuf>,
    /// The scene edge of the relay module, when known: it breaks the symmetries of a
    /// symmetric scene in matching by cabling.
    #[arg(long)]
    pub relay_edge: Option<usize>,
    /// Seconds between health checks (relay reset, cabling changes); 0 turns them off.
    #[arg(long, default_value_t = 1.0)]
    pub check_interval: f64,
    /// Append every frame to this file (JSON lines, flushed per frame).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Stop after this many frames (default: run until killed).
    #[arg(long)]
    pub frames: Option<u64>,
}

/// How modules are placed on scene edges.
enum Placement {
    /// No scene: modules in enumeration order.
    Enumerated(Vec<u64>),
    /// A scene, with an ID map or matched by cabling.
    Scene {
        scene: Box<Scene>,
        assignment: Assignment,
        by_cabling: bool,
        options: MatchOptions,
    },
}

fn report(mismatches: &[Mismatch]) {
    for m in mismatches {
        eprintln!("mismatch: {m}");
    }
}

fn match_by_cabling(map: &MeshMap, scene: &Scene, options: MatchOptions) -> Assignment {
    let m = match_topology(map, scene, options);
    eprintln!(
        "matched by cabling: {} of {} cable ends where the scene puts them",
        m.agreeing, m.cable_ends
    );
    report(&m.mismatches);
    m.assignment
}

impl Placement {
    fn order(&self) -> (Vec<Option<u64>>, Vec<bool>) {
        match self {
            Placement::Enumerated(ids) => (ids.iter().copied().map(Some).collect(), Vec::new()),
            Placement::Scene { assignment, .. } => {
                (assignment.order(), assignment.reversed.clone())
            }
        }
    }

    /// After a cabling change: the same modules keep their edges (cables moved, modules did
    /// not) and every port that now disagrees is named; new modules mean a new match.
    fn rematch(&mut self, map: &MeshMap) {
        match self {
            Placement::Enumerated(ids) => {
                let known: BTreeSet<u64> = ids.iter().copied().collect();
                ids.extend(map.modules.keys().filter(|id| !known.contains(id)));
            }
            Placement::Scene {
                scene,
                assignment,
                by_cabling,
                options,
            } => {
                let placed: BTreeSet<u64> = assignment.ids.iter().flatten().copied().collect();
                let new = map.modules.keys().any(|id| !placed.contains(id));
                if *by_cabling && new {
                    eprintln!("new modules in the mesh: matching by cabling again");
                    *assignment = match_by_cabling(map, scene, *options);
                } else {
                    let m = check_cabling(assignment, map, scene);
                    if m.is_empty() {
                        eprintln!("the cabling agrees with the scene again");
                    }
                    report(&m);
                }
            }
        }
    }
}

fn place<L: Link>(args: &BridgeArgs, bridge: &Bridge<L>) -> Result<(Placement, Sensors)> {
    let Some(path) = &args.scene else {
        return Ok((
            Placement::Enumerated(bridge.module_ids()),
            Sensors::OuterInner,
        ));
    };
    let scene = read_scene(path)?;
    let options = MatchOptions {
        relay_edge: args.relay_edge,
        ..MatchOptions::default()
    };
    if let Some(e) = args.relay_edge
        && e >= scene.edge_count()
    {
        anyhow::bail!(
            "--relay-edge {e} is not an edge of the scene ({} edges)",
            scene.edge_count()
        );
    }
    let map = bridge.map();
    let ids: Option<Vec<u64>> = match &args.ids {
        Some(f) => Some(
            serde_json::from_reader(
                std::fs::File::open(f).with_context(|| format!("ID map {}", f.display()))?,
            )
            .with_context(|| format!("ID map {}", f.display()))?,
        ),
        None => None,
    };
    let known = ids
        .as_ref()
        .filter(|ids| ids.iter().any(|id| map.modules.contains_key(id)));
    let (assignment, by_cabling) = match known {
        Some(ids) => {
            let mut m = check_id_map(ids, map, &scene);
            let (a, ports) = check_cabling_with_ids(ids, map, &scene);
            m.extend(ports.into_iter().filter(|p| {
                matches!(
                    p,
                    Mismatch::WrongCable { .. } | Mismatch::MissingCable { .. }
                )
            }));
            report(&m);
            (a, false)
        }
        None => {
            if ids.is_some() {
                eprintln!(
                    "none of the {} modules found is in the ID map: matching by cabling",
                    map.modules.len()
                );
            }
            (match_by_cabling(map, &scene, options), true)
        }
    };
    let sensors = scene.sensors;
    Ok((
        Placement::Scene {
            scene: Box::new(scene),
            assignment,
            by_cabling,
            options,
        },
        sensors,
    ))
}

/// Runs the subcommand: status on stderr, one line a second, and a last line with every
/// count when it stops.
pub fn run(args: &BridgeArgs) -> Result<()> {
    if !(args.check_interval.is_finite() && args.check_interval >= 0.0) {
        anyhow::bail!(
            "--check-interval {} is not a number of seconds",
            args.check_interval
        );
    }
    // Finite, not negative, and within what a clock's duration holds (about 5.8e11 years).
    let Ok(give_up_after) = Duration::try_from_secs_f64(args.reopen_timeout) else {
        anyhow::bail!(
            "--reopen-timeout {} is not a number of seconds (0 to {:.1e})",
            args.reopen_timeout,
            Duration::MAX.as_secs_f64()
        );
    };
    let (path, baud) = (args.port.clone(), args.baud);
    let link = ReopeningLink::new(
        move || SerialLink::open(&path, baud).map_err(std::io::Error::other),
        ReopenPolicy {
            retry: Duration::from_millis(100),
            give_up_after: Some(give_up_after),
        },
    )
    .with_context(|| format!("cannot open serial port {}", args.port))?;
    let config = BridgeConfig {
        check_interval_us: (args.check_interval > 0.0)
            .then_some((args.check_interval * 1e6) as u64),
        ..BridgeConfig::default()
    };
    let mut bridge = Bridge::connect(link, config)
        .with_context(|| format!("no relay answered on {}", args.port))?;
    eprintln!(
        "relay found; {} modules enumerated",
        bridge.map().modules.len()
    );
    let (mut placement, sensors) = place(args, &bridge)?;
    let (mut order, mut reversed) = placement.order();
    let mut recorder = match &args.record {
        Some(p) => Some(Recorder::append(p).with_context(|| format!("recording {}", p.display()))?),
        None => None,
    };
    let started = Instant::now();
    let mut last_status = Instant::now();
    let mut count = 0u64;
    while args.frames.is_none_or(|n| count < n) {
        let f = bridge
            .next_frame_oriented(&order, &reversed, sensors)
            .with_context(|| format!("reading frames from {}", args.port))?;
        count += 1;
        if let (Some(r), Some(p)) = (recorder.as_mut(), &args.record) {
            r.write(&f.frame)
                .with_context(|| format!("recording {}", p.display()))?;
        }
        for n in bridge.take_notices() {
            eprintln!("warning: {n}");
            if let Notice::TopologyChanged { .. } = n {
                placement.rematch(bridge.map());
                (order, reversed) = placement.order();
            }
        }
        if last_status.elapsed().as_secs_f64() >= 1.0 || args.frames == Some(count) {
            let s = bridge.stats();
            eprintln!(
                "frames {count} ({:.1}/s), modules {} of {}, missing {}, incomplete sweeps {}, CRC/format errors {}, timeouts {}, relay resets {}, topology changes {}, port losses {}",
                count as f64 / started.elapsed().as_secs_f64(),
                order.len() - f.missing,
                order.len(),
                s.missing_readings,
                s.incomplete_sweeps,
                s.rejected_frames,
                s.command_timeouts,
                s.relay_resets,
                s.topology_changes,
                s.port_losses
            );
            last_status = Instant::now();
        }
    }
    eprintln!("done: {}", bridge.stats());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(port: &str) -> BridgeArgs {
        BridgeArgs {
            port: port.to_string(),
            reopen_timeout: 30.0,
            baud: 1_000_000,
            scene: None,
            ids: None,
            relay_edge: None,
            check_interval: 1.0,
            record: None,
            frames: Some(1),
        }
    }

    #[test]
    fn a_reopen_timeout_no_clock_can_count_is_refused_before_the_port_is_opened() {
        for t in [1e30, f64::MAX, f64::INFINITY, -1.0, f64::NAN] {
            let a = BridgeArgs {
                reopen_timeout: t,
                ..args("/nonexistent/meshtwin-relay")
            };
            let err = format!("{:#}", run(&a).unwrap_err());
            assert!(err.contains("--reopen-timeout"), "{t}: {err}");
        }
        // A large one a clock can count is taken; the port is then what is wrong.
        let a = BridgeArgs {
            reopen_timeout: 1e12,
            ..args("/nonexistent/meshtwin-relay")
        };
        let err = format!("{:#}", run(&a).unwrap_err());
        assert!(err.contains("cannot open serial port"), "{err}");
    }
}
