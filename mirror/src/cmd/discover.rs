//! `meshtwin discover`: a scene from a mesh's cabling, read from its relay over a serial port.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use meshtwin::{ModuleParams, Sensors};
use meshtwin_bridge::{Bridge, BridgeConfig, DiscoverOptions, End, SerialLink, discover};

use super::atomic::{Output, check_distinct, write_all_atomic};
use crate::cmd::out;

/// Arguments of `meshtwin discover`.
#[derive(Args, Debug)]
pub struct DiscoverArgs {
    /// The relay's serial port (e.g. /dev/ttyACM0, or the path `meshtwin simulate` prints).
    #[arg(long)]
    pub port: String,
    /// Baud rate of the port.
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u32).range(1..))]
    pub baud: u32,
    /// A module end an anchor holds, as ID:END: the module's ID (decimal, or hexadecimal
    /// after 0x) and its end, a (ports 0 and 3) or b (ports 1 and 2). Repeat for each.
    #[arg(long = "anchor", value_parser = parse_anchor)]
    pub anchors: Vec<(u64, End)>,
    /// Lay the mesh out with every member this long (metres) instead of the lengths one
    /// sweep reads.
    #[arg(long)]
    pub length: Option<f64>,
    /// Only outer bands carry sensors.
    #[arg(long)]
    pub outer_only: bool,
    /// A name for the scene.
    #[arg(long)]
    pub name: Option<String>,
    /// Where to write the scene (`meshtwin/scene@1`).
    #[arg(long)]
    pub scene: PathBuf,
    /// Where to write the module ID of each scene edge, a JSON array (`meshtwin bridge
    /// --ids`).
    #[arg(long)]
    pub ids: PathBuf,
}

/// Parses `ID:END`.
fn parse_anchor(s: &str) -> std::result::Result<(u64, End), String> {
    let (id, end) = s
        .rsplit_once(':')
        .ok_or_else(|| format!("{s:?}: expected ID:END, e.g. 0x1f2e:a"))?;
    let id = match id.strip_prefix("0x").or_else(|| id.strip_prefix("0X")) {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => id.parse(),
    }
    .map_err(|e| format!("{s:?}: module ID {id:?}: {e}"))?;
    let end = match end {
        "a" | "A" => End::A,
        "b" | "B" => End::B,
        _ => return Err(format!("{s:?}: end {end:?} is neither a nor b")),
    };
    Ok((id, end))
}

/// Runs the subcommand.
pub fn run(args: &DiscoverArgs) -> Result<()> {
    if let Some(l) = args.length
        && !(l.is_finite() && l > 0.0)
    {
        anyhow::bail!("--length {l} is not a positive number of metres");
    }
    check_distinct(&[args.scene.as_path(), args.ids.as_path()])?;
    let link = SerialLink::open(&args.port, args.baud)
        .with_context(|| format!("cannot open serial port {}", args.port))?;
    let config = BridgeConfig {
        check_interval_us: None,
        ..BridgeConfig::default()
    };
    let mut bridge = Bridge::connect(link, config)
        .with_context(|| format!("no relay answered on {}", args.port))?;
    let map = bridge.map().clone();
    eprintln!("relay found; {} modules enumerated", map.modules.len());
    let module = ModuleParams::default();
    let sensors = if args.outer_only {
        Sensors::Outer
    } else {
        Sensors::OuterInner
    };
    // The members' lengths from one sweep, each module read as installed.
    let mut lengths = BTreeMap::new();
    if args.length.is_none() {
        let order: Vec<u64> = map.modules.keys().copied().collect();
        let sweep = bridge
            .next_frame(&order, sensors)
            .with_context(|| format!("reading a sweep from {}", args.port))?;
        for (id, r) in order.iter().zip(&sweep.frame.edges) {
            if let Some(r) = r {
                let l = r.sensed(&module).length(&module);
                if l.is_finite() && l > 0.0 {
                    lengths.insert(*id, l);
                }
            }
        }
        if lengths.len() < order.len() {
            eprintln!(
                "warning: {} of {} modules gave no length; laid out at the middle of the module range",
                order.len() - lengths.len(),
                order.len()
            );
        }
    }
    let options = DiscoverOptions {
        anchors: args.anchors.clone(),
        lengths,
        default_length: args.length,
        sensors,
        module,
        ..DiscoverOptions::default()
    };
    let found = discover(&map, &options).context("discovering the scene")?;
    for n in &found.notes {
        eprintln!("note: {n}");
    }
    let mut scene = found.scene;
    scene.name = args.name.clone();
    let topology = scene.topology();
    let l = &found.layout;
    if !l.converged {
        eprintln!(
            "warning: the layout stopped after {} steps short of its tolerance",
            l.steps
        );
    }
    if !l.flat {
        eprintln!(
            "note: the mesh is laid out curved: which way its faces' normals point is not known \
             from lengths alone"
        );
    }
    let ids = found.ids;
    let outputs: Vec<Output<'_>> = vec![
        (&args.scene, Box::new(|w| Ok(scene.write(w)?))),
        (
            &args.ids,
            Box::new(|w| {
                serde_json::to_writer(&mut *w, &ids)?;
                Ok(writeln!(w)?)
            }),
        ),
    ];
    write_all_atomic(outputs)?;
    out!(
        "discovered {} modules, {} vertices, {} faces, {} anchors; laid out {} with member lengths off by {:.2} % RMS, {:.2} % at most (module {:#x})",
        topology.edges().len(),
        topology.vertex_count(),
        topology.faces().len(),
        scene.anchors.len(),
        if l.flat { "flat" } else { "curved" },
        l.length_rms * 100.0,
        l.length_max.0 * 100.0,
        ids[l.length_max.1]
    )?;
    eprintln!(
        "the anchors' positions are the layout's: measure them in the room and edit {} before \
         reconstructing",
        args.scene.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_are_parsed_and_bad_ones_named() {
        assert_eq!(parse_anchor("0x1F:a").unwrap(), (0x1f, End::A));
        assert_eq!(parse_anchor("31:B").unwrap(), (31, End::B));
        for (bad, says) in [
            ("31", "expected ID:END"),
            ("0xZZ:a", "module ID"),
            ("31:c", "neither a nor b"),
            (":a", "module ID"),
        ] {
            let e = parse_anchor(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }
}
