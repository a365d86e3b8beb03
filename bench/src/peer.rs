//! The general-purpose peer: scipy.optimize.least_squares with a sparse Jacobian, run by
//! `bench/peer/least_squares.py` in its own virtual environment on the very problem the
//! pipeline's refinement pass solves (exported as `meshtwin/problem@1`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use meshtwin::{Options, Reconstructor, Variant};
use serde::Deserialize;

use crate::PeerSetup;
use crate::error::{BenchError, Result};
use crate::run::{Run, vertex_error};
use crate::scenario::Scenario;
use crate::truth::GroundTruth;

/// Where the peer's script and installer live in the source tree.
pub fn default_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("peer")
}

/// The peer's Python, installed into its virtual environment by `install.sh` (idempotent).
pub fn install(dir: &Path) -> Result<PathBuf> {
    let out = Command::new("bash")
        .arg(dir.join("install.sh"))
        .output()
        .map_err(|e| BenchError::Peer(format!("running {}/install.sh: {e}", dir.display())))?;
    if !out.status.success() {
        return Err(BenchError::Peer(format!(
            "{}/install.sh failed: {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let python = stdout
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map(|l| PathBuf::from(l.trim()))
        .ok_or_else(|| BenchError::Peer("install.sh printed no python path".into()))?;
    if !python.exists() {
        return Err(BenchError::Peer(format!(
            "install.sh named {}, which does not exist",
            python.display()
        )));
    }
    Ok(python)
}

#[derive(Debug, Deserialize)]
struct PeerDoc {
    format: String,
    #[serde(default)]
    scipy: String,
    runs: Vec<PeerRun>,
}

#[derive(Debug, Deserialize)]
struct PeerRun {
    budget: Option<usize>,
    #[serde(default)]
    seconds: Option<f64>,
    #[serde(default)]
    nfev: Option<usize>,
    #[serde(default)]
    status: Option<i64>,
    #[serde(default)]
    vertices: Option<Vec<[f64; 3]>>,
    #[serde(default)]
    error: Option<String>,
}

/// The peer's runs on one scenario, cold (its start: the pipeline's coarse pass, whose time is
/// added) and warm (from the previous step's reconstruction), over `budgets` of function
/// evaluations plus one at scipy's default (each cut at the setup's time limit). Returns the
/// runs and scipy's version.
pub fn run(
    setup: &PeerSetup,
    scenario: &Scenario,
    truth: &GroundTruth,
    floor_mm: f64,
) -> Result<(Vec<Run>, String)> {
    let (python, dir, budgets) = (&setup.python, &setup.dir, &setup.budgets);
    let frame = &truth.state.quantised;
    let tmp = tempfile::tempdir().map_err(|e| BenchError::Io(format!("temporary dir: {e}")))?;
    let mut runs = Vec::new();
    let mut version = String::new();
    for warm in [false, true] {
        let mut r = Reconstructor::new(scenario.scene.clone());
        let mut start_seconds = 0.0;
        if warm {
            let before = r
                .solve(&truth.before.quantised, &Options::default())
                .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
            r.warm_start_from(&before, Variant::Full)
                .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
        } else {
            // The coarse pass the peer starts from, timed like the pipeline's own.
            let t = Instant::now();
            Reconstructor::new(scenario.scene.clone())
                .solve(
                    frame,
                    &Options {
                        variant: Variant::Coarse,
                        ..Options::default()
                    },
                )
                .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
            start_seconds = t.elapsed().as_secs_f64();
        }
        let problem = r
            .refinement_problem(frame, &Options::default())
            .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
        let start = if warm { "warm" } else { "cold" };
        let input = tmp
            .path()
            .join(format!("{}-{start}.problem.json", scenario.name));
        let output = tmp
            .path()
            .join(format!("{}-{start}.peer.json", scenario.name));
        let text = serde_json::to_string(&problem)
            .map_err(|e| BenchError::Peer(format!("encoding the problem: {e}")))?;
        std::fs::write(&input, text)
            .map_err(|e| BenchError::Io(format!("{}: {e}", input.display())))?;
        let budget_list: Vec<String> = budgets.iter().map(|b| b.to_string()).collect();
        let out = Command::new(python)
            .arg(dir.join("least_squares.py"))
            .arg(&input)
            .arg(&output)
            .arg("--budgets")
            .arg(budget_list.join(","))
            .arg("--time-limit")
            .arg(setup.time_limit.to_string())
            .output()
            .map_err(|e| BenchError::Peer(format!("running {}: {e}", python.display())))?;
        tracing::debug!(stdout = %String::from_utf8_lossy(&out.stdout), "peer");
        if !out.status.success() {
            return Err(BenchError::Peer(format!(
                "least_squares.py failed on {} ({start}): {}: {}",
                scenario.name,
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            )));
        }
        let text = std::fs::read_to_string(&output)
            .map_err(|e| BenchError::Io(format!("{}: {e}", output.display())))?;
        let doc: PeerDoc = serde_json::from_str(&text)
            .map_err(|e| BenchError::Peer(format!("{}: {e}", output.display())))?;
        if doc.format != "meshtwin/peer-result@1" {
            return Err(BenchError::Peer(format!(
                "{}: format tag {:?} is not \"meshtwin/peer-result@1\"",
                output.display(),
                doc.format
            )));
        }
        version = doc.scipy;
        for pr in doc.runs {
            let (Some(seconds), Some(vertices)) = (pr.seconds, pr.vertices) else {
                tracing::warn!(
                    scenario = %scenario.name, budget = ?pr.budget,
                    error = pr.error.as_deref().unwrap_or("no result"), "peer run failed"
                );
                continue;
            };
            if vertices.len() != scenario.scene.vertices.len() || !seconds.is_finite() {
                return Err(BenchError::Peer(format!(
                    "{}: {} vertices for a scene of {}",
                    output.display(),
                    vertices.len(),
                    scenario.scene.vertices.len()
                )));
            }
            let (rms, max) = vertex_error(scenario, &vertices, &truth.state.vertices);
            runs.push(Run {
                scenario: scenario.name.clone(),
                solver: "scipy".to_string(),
                variant: "full".to_string(),
                start: start.to_string(),
                budget: pr.budget,
                iterations: pr.nfev.unwrap_or(0),
                // scipy's status > 0 is one of its convergence tests met; 0 is the budget.
                converged: pr.status.is_some_and(|s| s > 0),
                seconds: start_seconds + seconds,
                rms_mm: rms * 1e3,
                max_mm: max * 1e3,
                floor_mm,
            });
        }
    }
    Ok((runs, version))
}
