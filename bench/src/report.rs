//! The report: the machine, every run, per-scenario figures, and the table printed from them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::run::{Baselines, Run, ratio_at_equal_error};

/// The machine a report was measured on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    /// CPU model, from /proc/cpuinfo where there is one.
    pub cpu: String,
    /// Cores the process may use (the solvers use one).
    pub cores: usize,
    /// Operating system and architecture.
    pub os: String,
    /// Build profile of the measuring binary ("release" or "debug").
    pub profile: String,
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|s| s.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        Machine {
            cpu,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            os: format!("{} {}", std::env::consts::OS, std::env::consts::ARCH),
            profile: if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            }
            .to_string(),
        }
    }
}

/// Per-scenario figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioSummary {
    /// The scenario.
    pub scenario: String,
    /// T-Modules (members).
    pub modules: usize,
    /// Vertices.
    pub vertices: usize,
    /// Seconds the ground-truth simulator took (both sculpting steps).
    pub truth_seconds: f64,
    /// Whether the simulator converged on both steps.
    pub truth_converged: bool,
    /// Floor, model error, memory.
    #[serde(flatten)]
    pub baselines: Baselines,
    /// Error level and speed-up of the fast solver over the baseline at it (full, cold).
    pub fast_vs_dr: Option<EqualError>,
    /// Error level and speed-up of the fast solver over scipy at it (full, cold).
    pub fast_vs_scipy: Option<EqualError>,
}

/// A speed-up at equal error.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EqualError {
    /// The error both reach, RMS mm.
    pub rms_mm: f64,
    /// How many times faster the fast solver reaches it.
    pub ratio: f64,
}

/// A benchmark report (`meshtwin bench --json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The machine it ran on.
    pub machine: Machine,
    /// Whether it was the quick sweep.
    pub quick: bool,
    /// scipy's version, when the peer ran.
    pub scipy: Option<String>,
    /// Per-scenario figures.
    pub scenarios: Vec<ScenarioSummary>,
    /// Every run.
    pub runs: Vec<Run>,
}

/// The speed-up of the fast solver over `other` at equal error on one scenario (full variant,
/// cold start).
pub fn equal_error(runs: &[Run], scenario: &str, other: &str) -> Option<EqualError> {
    let pick = |solver: &str| -> Vec<&Run> {
        runs.iter()
            .filter(|r| {
                r.scenario == scenario
                    && r.solver == solver
                    && r.variant == "full"
                    && r.start == "cold"
            })
            .collect()
    };
    let (fast, o) = (pick("fast"), pick(other));
    if fast.is_empty() || o.is_empty() {
        return None;
    }
    ratio_at_equal_error(&fast, &o).map(|(rms_mm, ratio)| EqualError { rms_mm, ratio })
}

fn ms(s: f64) -> String {
    let ms = s * 1e3;
    if ms < 10.0 {
        format!("{ms:.2}")
    } else if ms < 1000.0 {
        format!("{ms:.1}")
    } else {
        format!("{ms:.0}")
    }
}

impl Report {
    /// The summary table (Markdown): per scenario, solver, variant and start, the converged
    /// (largest-budget) run and the quickest run within 1.2x the floor.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Machine: {} ({} cores, {}, {} build)",
            self.machine.cpu, self.machine.cores, self.machine.os, self.machine.profile
        );
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "| scenario | modules | start mm | floor mm | model mm | truth s | peak MiB | fast vs dr | fast vs scipy |"
        );
        let _ = writeln!(
            out,
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"
        );
        for s in &self.scenarios {
            let eq = |e: &Option<EqualError>| match e {
                Some(e) => format!("{:.1}x at {:.1} mm", e.ratio, e.rms_mm),
                None => "-".to_string(),
            };
            // The floor and the model error are flagged when a reference did not converge
            // (`nc`) or was solved from the scene's start instead of the truth's shape (`s`).
            let flag = format!(
                "{}{}",
                if s.baselines.references_converged {
                    ""
                } else {
                    " nc"
                },
                if s.baselines.references_from_truth {
                    ""
                } else {
                    " s"
                }
            );
            let _ = writeln!(
                out,
                "| {} | {} | {:.1} | {:.2}{flag} | {:.1}{flag} | {:.1} | {} | {} | {} |",
                s.scenario,
                s.modules,
                s.baselines.start_rms_mm,
                s.baselines.floor_mm,
                s.baselines.model_rms_mm,
                s.truth_seconds,
                s.baselines
                    .peak_bytes
                    .map_or("-".to_string(), |b| format!("{:.1}", b as f64 / 1048576.0)),
                eq(&s.fast_vs_dr),
                eq(&s.fast_vs_scipy),
            );
        }
        if self
            .scenarios
            .iter()
            .any(|s| !s.baselines.references_converged || !s.baselines.references_from_truth)
        {
            let _ = writeln!(out);
            let _ = writeln!(
                out,
                "Floor and model error are measured on reconstructions of the exact and the 2 mm readings refined from the truth's shape; nc: one of them did not converge (not certified); s: the truth was cached without its shape, so they were solved from the scene's start."
            );
        }
        let _ = writeln!(out);
        let _ = writeln!(
            out,
            "| scenario | solver | variant | start | budget | iterations | converged | ms | RMS mm | max mm | ms to 1.2x floor |"
        );
        let _ = writeln!(
            out,
            "| --- | --- | --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |"
        );
        let mut keys: Vec<(&str, &str, &str, &str)> = Vec::new();
        for r in &self.runs {
            let k = (
                r.scenario.as_str(),
                r.solver.as_str(),
                r.variant.as_str(),
                r.start.as_str(),
            );
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for (sc, so, va, st) in keys {
            let group: Vec<&Run> = self
                .runs
                .iter()
                .filter(|r| r.scenario == sc && r.solver == so && r.variant == va && r.start == st)
                .collect();
            // The converged run: scipy's default budget, else the largest budget.
            let last = group
                .iter()
                .find(|r| r.budget.is_none())
                .or_else(|| group.iter().max_by_key(|r| r.budget))
                .expect("non-empty group");
            let within = group
                .iter()
                .filter(|r| r.rms_mm <= 1.2 * r.floor_mm)
                .map(|r| r.seconds)
                .fold(f64::INFINITY, f64::min);
            let _ = writeln!(
                out,
                "| {sc} | {so} | {va} | {st} | {} | {} | {} | {} | {:.2} | {:.2} | {} |",
                last.budget.map_or("default".to_string(), |b| b.to_string()),
                last.iterations,
                if last.converged { "yes" } else { "no" },
                ms(last.seconds),
                last.rms_mm,
                last.max_mm,
                if within.is_finite() {
                    ms(within)
                } else {
                    "-".to_string()
                }
            );
        }
        out
    }
}
