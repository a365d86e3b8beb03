//! The `meshtwin` command line: one subcommand per capability.

mod cmd;

/// Counts heap bytes so that `meshtwin bench` can report the peak a reconstruction uses.
#[global_allocator]
static ALLOC: meshtwin_bench::alloc::CountingAlloc = meshtwin_bench::alloc::CountingAlloc;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// The meshtwin command: the digital twin of a sculptable T-Module mesh.
#[derive(Parser, Debug)]
#[command(name = "meshtwin", version, about)]
struct Cli {
    /// The capability to run.
    #[command(subcommand)]
    command: Command,
}

/// The subcommands, each in its own module under `cmd/`.
#[derive(Subcommand, Debug)]
enum Command {
    /// Reconstruct a geometry from a frame of band readings.
    Reconstruct(cmd::reconstruct::ReconstructArgs),
    /// Write a scene: the paper's wall, a grid, a cylinder, or an OBJ quad mesh.
    Generate(cmd::generate::GenerateArgs),
    /// Write the frame of band readings a geometry gives.
    Measure(cmd::measure::MeasureArgs),
    /// Run a simulated mesh whose relay is a pseudo-terminal (its path is the first line out).
    Simulate(cmd::simulate::SimulateArgs),
    /// Read frames from a relay over a serial port; show status, record losslessly.
    Bridge(cmd::bridge::BridgeArgs),
    /// Write the scene a mesh's cabling gives (its topology, anchors, a start geometry laid
    /// out from one sweep's lengths) and its module IDs, read from the relay.
    Discover(cmd::discover::DiscoverArgs),
    /// Play a recording back.
    Replay(cmd::replay::ReplayArgs),
    /// Solve for the band extensions that put the mesh on a target shape (OBJ, STL, PLY, GLB).
    Inverse(cmd::inverse::InverseArgs),
    /// Export the final form (member splines, Coons patches) as OBJ, STL, glTF binary or IGES.
    Export(cmd::export::ExportArgs),
    /// Save, list and load snapshots of intermediate forms.
    Snapshot(cmd::snapshot::SnapshotArgs),
    /// Reconstruction error against run time on the scenario files, against the rod ground
    /// truth, beside the dynamic-relaxation baseline and scipy.
    Bench(cmd::bench::BenchArgs),
    /// Mirror a simulated wall from studio A to studio B over Zenoh, in one process.
    #[cfg(feature = "zenoh")]
    Demo(cmd::demo::DemoArgs),
    /// Measure the mirror's latency and throughput beside Zenoh's own loopback round trip.
    #[cfg(feature = "zenoh")]
    BenchMirror(cmd::bench_mirror::BenchMirrorArgs),
    /// Run one studio of a mirror over the network: a source (studio A) or a mirror (B).
    #[cfg(feature = "zenoh")]
    Studio(cmd::studio::StudioArgs),
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if cmd::is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {}", cmd::causes(&e).join("\n  because: "));
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match &cli.command {
        Command::Reconstruct(args) => cmd::reconstruct::run(args),
        Command::Generate(args) => cmd::generate::run(args),
        Command::Measure(args) => cmd::measure::run(args),
        Command::Simulate(args) => cmd::simulate::run(args),
        Command::Bridge(args) => cmd::bridge::run(args),
        Command::Discover(args) => cmd::discover::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::Inverse(args) => cmd::inverse::run(args),
        Command::Export(args) => cmd::export::run(args),
        Command::Snapshot(args) => cmd::snapshot::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        #[cfg(feature = "zenoh")]
        Command::Demo(args) => cmd::demo::run(args),
        #[cfg(feature = "zenoh")]
        Command::BenchMirror(args) => cmd::bench_mirror::run(args),
        #[cfg(feature = "zenoh")]
        Command::Studio(args) => cmd::studio::run(args),
    }
}

#[cfg(test)]
mod tests {
    use super::cmd::causes;
    use super::{Cli, Parser};

    #[test]
    fn a_baud_rate_of_zero_is_refused_by_name() {
        for sub in [
            &["simulate", "--scene", "s.json"][..],
            &["bridge", "--port", "/dev/null"][..],
            &[
                "discover",
                "--port",
                "/dev/null",
                "--scene",
                "s",
                "--ids",
                "i",
            ][..],
        ] {
            let mut argv = vec!["meshtwin"];
            argv.extend_from_slice(sub);
            argv.extend_from_slice(&["--baud", "0"]);
            let err = Cli::try_parse_from(&argv).unwrap_err().to_string();
            assert!(err.contains("--baud"), "{sub:?}: {err}");
            argv.pop();
            argv.push("9600");
            assert!(Cli::try_parse_from(&argv).is_ok(), "{sub:?}");
        }
    }

    #[test]
    fn a_cause_already_printed_is_left_out() {
        let json = serde_json::from_str::<[f64; 3]>("[1, 2, 3, 4]").unwrap_err();
        let lib = meshtwin::Error::Json {
            what: "scene",
            source: json,
        };
        let e = anyhow::Error::new(lib).context("reading wall.scene.json");
        let c = causes(&e);
        assert_eq!(c.len(), 2, "{c:?}");
        assert_eq!(c[0], "reading wall.scene.json");
        assert!(c[1].starts_with("scene: "), "{c:?}");
    }
}
