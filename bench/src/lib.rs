//! Error against run time of the reconstruction, measured against the rod ground truth,
//! beside the dynamic-relaxation baseline and a general-purpose peer (scipy).
//!
//! For each scenario (a scene and the shape a person sculpts it into, [`scenario`]), the
//! ground-truth simulator (`meshtwin-truth`: FR4 bands as discrete elastic rods, independent
//! of and finer than the reconstruction model) gives the equilibrium and the ladders' 2 mm
//! readings ([`truth`]); every solver, pipeline variant and start reconstructs them over a
//! sweep of iteration budgets ([`run`]), and the peer solves the same refinement problem
//! ([`peer`]). The [`report`] holds every run, the quantisation floor (what the 2 mm
//! readings alone cost under a converged solver), the model error (exact readings, converged)
//! and the speed-ups at equal error; [`plot`] draws it.
#![warn(missing_docs)]

pub mod alloc;
pub mod error;
pub mod peer;
pub mod plot;
pub mod report;
pub mod run;
pub mod scenario;
pub mod truth;

use std::path::PathBuf;

pub use error::{BenchError, Result};
pub use report::{Machine, Report, ScenarioSummary};
pub use run::{Run, SweepOptions};
pub use scenario::Scenario;

use meshtwin_truth::PhysicsOptions;

/// The peer to run beside the solvers.
#[derive(Clone, Debug, PartialEq)]
pub struct PeerSetup {
    /// The virtual environment's Python.
    pub python: PathBuf,
    /// The directory of `least_squares.py`.
    pub dir: PathBuf,
    /// Budgets of function evaluations (one more run at scipy's default follows).
    pub budgets: Vec<usize>,
    /// Wall time after which a peer run stops at the end of its iteration (reported as not
    /// converged), seconds.
    pub time_limit: f64,
}

/// What a benchmark runs.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// The quick sweep.
    pub quick: bool,
    /// Budgets and repeats.
    pub sweep: SweepOptions,
    /// The peer, when it runs.
    pub peer: Option<PeerSetup>,
    /// The ground-truth simulator's settings.
    pub physics: PhysicsOptions,
    /// Where ground truths are kept between runs ([`truth::ground_truth_cached`]); `None`:
    /// simulated every run.
    pub truth_cache: Option<PathBuf>,
}

impl BenchOptions {
    /// The full or the quick benchmark, without the peer.
    pub fn new(quick: bool) -> Self {
        BenchOptions {
            quick,
            sweep: if quick {
                SweepOptions::quick()
            } else {
                SweepOptions::full()
            },
            peer: None,
            physics: PhysicsOptions::default(),
            truth_cache: None,
        }
    }
}

/// Runs the benchmark over `scenarios` (in quick mode only those marked quick), calling
/// `progress` with a line as each part finishes.
pub fn bench(
    scenarios: &[Scenario],
    opts: &BenchOptions,
    mut progress: impl FnMut(&str),
) -> Result<Report> {
    let mut report = Report {
        machine: Machine::this(),
        quick: opts.quick,
        scipy: None,
        scenarios: Vec::new(),
        runs: Vec::new(),
    };
    for sc in scenarios.iter().filter(|s| !opts.quick || s.quick) {
        let (gt, source) =
            truth::ground_truth_cached(sc, &opts.physics, opts.truth_cache.as_deref())?;
        let how = match &source {
            truth::TruthSource::Simulated => String::new(),
            truth::TruthSource::Cached => " (cached)".to_string(),
            truth::TruthSource::NotCached(why) => format!(" (not cached: {why})"),
        };
        progress(&format!(
            "{}: ground truth of {} modules in {:.1} s{how} (converged {})",
            sc.name,
            sc.scene.edge_count(),
            gt.seconds,
            gt.before.converged && gt.state.converged
        ));
        let baselines = run::baselines(sc, &gt)?;
        let mut runs = run::sweep(sc, &gt, baselines.floor_mm, &opts.sweep)?;
        progress(&format!(
            "{}: {} solver runs, floor {:.2} mm, model error {:.1} mm",
            sc.name,
            runs.len(),
            baselines.floor_mm,
            baselines.model_rms_mm
        ));
        if let (Some(peer), true) = (&opts.peer, sc.peer) {
            let (peer_runs, version) = peer::run(peer, sc, &gt, baselines.floor_mm)?;
            progress(&format!("{}: {} scipy runs", sc.name, peer_runs.len()));
            runs.extend(peer_runs);
            report.scipy = Some(version);
        }
        report.scenarios.push(ScenarioSummary {
            scenario: sc.name.clone(),
            modules: sc.scene.edge_count(),
            vertices: sc.scene.vertices.len(),
            truth_seconds: gt.seconds,
            truth_converged: gt.before.converged && gt.state.converged,
            fast_vs_dr: report::equal_error(&runs, &sc.name, "dr"),
            fast_vs_scipy: report::equal_error(&runs, &sc.name, "scipy"),
            baselines,
        });
        report.runs.extend(runs);
    }
    if report.scenarios.is_empty() {
        return Err(BenchError::Scenario(
            "no scenario to run (with --quick, none is marked quick)".into(),
        ));
    }
    Ok(report)
}
