//! `meshtwin bench`: reconstruction error against run time on the scenario files, against the
//! rod ground truth, beside the baseline and the scipy peer.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use meshtwin_bench::{BenchOptions, PeerSetup, Scenario, bench, peer, plot};

use super::atomic::{Output, check_outputs, write_all_atomic};
use crate::cmd::out;

/// Arguments of `meshtwin bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The quick sweep (the scenarios marked quick, fewer budgets): under a minute.
    #[arg(long)]
    quick: bool,
    /// Where to write the report (JSON).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Where to write the plot of error against time (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// The directory of `*.scenario.json` files.
    #[arg(long, default_value_os_t = default_scenes())]
    scenes: PathBuf,
    /// Only these scenarios (by name, comma separated).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Leave out the scipy peer (otherwise `bench/peer/install.sh` sets up its virtual
    /// environment on the first run).
    #[arg(long)]
    no_peer: bool,
    /// The peer's Python, instead of installing its virtual environment.
    #[arg(long)]
    python: Option<PathBuf>,
    /// Seconds after which a peer run stops (4 s with --quick).
    #[arg(long, default_value_t = 300.0)]
    peer_time_limit: f64,
    /// Keep each scenario's ground truth in this directory and reuse it while its inputs are
    /// unchanged (the 10 224-module net's took an hour on a 2-core machine).
    #[arg(long)]
    truth_cache: Option<PathBuf>,
}

fn default_scenes() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes")
}

/// Runs the subcommand.
pub fn run(args: &BenchArgs) -> Result<()> {
    if cfg!(debug_assertions) {
        eprintln!(
            "note: this is a debug build; timings are for `cargo run --release -p meshtwin-mirror -- bench`"
        );
    }
    // The outputs are written after the whole bench (up to an hour): what would refuse them
    // then is refused now.
    let outputs: Vec<&std::path::Path> = [&args.json, &args.plot]
        .into_iter()
        .flatten()
        .map(PathBuf::as_path)
        .collect();
    check_outputs(&outputs)?;
    // The peer (`least_squares.py --time-limit`) takes a finite number, 0 or more; told so
    // only at the first scenario's peer run, after its ground truth and solves.
    let limit = args.peer_time_limit;
    if !args.no_peer && (!limit.is_finite() || limit < 0.0) {
        bail!(
            "--peer-time-limit {} is not a number of seconds (0 or more)",
            args.peer_time_limit
        );
    }
    let mut scenarios = Scenario::read_dir(&args.scenes)?;
    if !args.only.is_empty() {
        for name in &args.only {
            if !scenarios.iter().any(|s| &s.name == name) {
                bail!(
                    "--only: no scenario named {name:?} in {}",
                    args.scenes.display()
                );
            }
        }
        scenarios.retain(|s| args.only.contains(&s.name));
    }
    let mut opts = BenchOptions::new(args.quick);
    opts.truth_cache = args.truth_cache.clone();
    if !args.no_peer {
        let dir = peer::default_dir();
        let python = match &args.python {
            Some(p) => p.clone(),
            None => peer::install(&dir).context("installing the scipy peer (or pass --no-peer)")?,
        };
        let budgets = if args.quick {
            vec![5]
        } else {
            vec![2, 5, 10, 20, 50, 100]
        };
        opts.peer = Some(PeerSetup {
            python,
            dir,
            budgets,
            time_limit: if args.quick {
                4.0
            } else {
                args.peer_time_limit
            },
        });
    }
    let report = bench(&scenarios, &opts, |line| eprintln!("{line}"))?;
    out!("{}", report.table().trim_end_matches('\n'))?;
    // The report and the plot both or neither (two files of one run); a plot that cannot be
    // drawn does not cost the report.
    let svg = args.plot.as_ref().map(|_| plot::svg(&report));
    let mut writes: Vec<Output<'_>> = Vec::new();
    if let Some(path) = &args.json {
        let report = &report;
        writes.push((
            path.as_path(),
            Box::new(move |w: &mut dyn std::io::Write| {
                serde_json::to_writer_pretty(&mut *w, report)?;
                writeln!(w)?;
                Ok(())
            }),
        ));
    }
    if let (Some(path), Some(Ok(svg))) = (&args.plot, &svg) {
        writes.push((
            path.as_path(),
            Box::new(move |w: &mut dyn std::io::Write| {
                w.write_all(svg.as_bytes())?;
                Ok(())
            }),
        ));
    }
    write_all_atomic(writes)?;
    if let Some(Err(e)) = svg {
        return Err(anyhow::Error::from(e).context(match &args.json {
            Some(j) => format!("plot not written (the report {} was)", j.display()),
            None => "plot not written".to_string(),
        }));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(scenes: PathBuf) -> BenchArgs {
        BenchArgs {
            quick: true,
            json: None,
            plot: None,
            scenes,
            only: Vec::new(),
            no_peer: true,
            python: None,
            peer_time_limit: 300.0,
            truth_cache: None,
        }
    }

    /// The error of a run whose scenario directory does not exist: the outputs must be
    /// refused before it is read, as a bench runs for minutes to an hour before it writes.
    fn early_error(json: Option<PathBuf>, plot: Option<PathBuf>) -> String {
        let dir = tempfile::tempdir().unwrap();
        let a = BenchArgs {
            json,
            plot,
            ..args(dir.path().join("no-scenes"))
        };
        format!("{:#}", run(&a).unwrap_err())
    }

    #[test]
    fn outputs_that_cannot_be_written_are_refused_before_the_bench_runs() {
        let dir = tempfile::tempdir().unwrap();
        // One file for the report and the plot: the plot would replace the report.
        let same = dir.path().join("out");
        let err = early_error(Some(same.clone()), Some(same));
        assert!(err.contains("same file"), "{err}");
        // A report in a directory that does not exist.
        let missing = dir.path().join("missing").join("report.json");
        let err = early_error(Some(missing), None);
        assert!(
            err.contains("report.json") && err.contains("missing"),
            "{err}"
        );
        // A plot path that is a directory.
        let err = early_error(None, Some(dir.path().to_path_buf()));
        assert!(err.contains("is a directory"), "{err}");
    }

    #[test]
    fn a_peer_time_limit_that_is_not_a_number_of_seconds_is_refused_before_the_bench_runs() {
        let dir = tempfile::tempdir().unwrap();
        for t in [f64::NAN, -1.0, f64::INFINITY] {
            let a = BenchArgs {
                no_peer: false,
                python: Some(PathBuf::from("/nonexistent/python3")),
                peer_time_limit: t,
                ..args(dir.path().join("no-scenes"))
            };
            let err = format!("{:#}", run(&a).unwrap_err());
            assert!(err.contains("--peer-time-limit"), "{t}: {err}");
        }
    }
}
