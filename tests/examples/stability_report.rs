//! Runs the stability suite with both solvers and prints `docs/stability.md`'s table.
//!
//! `cargo run --release -p meshtwin-e2e --example stability_report > docs/stability.md`
//!
//! `ONLY=text` runs only the cases whose name contains it; with `RUST_LOG` set (e.g.
//! `RUST_LOG=meshtwin=trace`, every Levenberg-Marquardt step) the solvers' tracing goes to
//! stderr.

use meshtwin::Solver;
use meshtwin_e2e::stability::{all_finite, cases, run};

fn main() {
    if std::env::var("RUST_LOG").is_ok() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
    println!("# Stability suite\n");
    println!(
        "Stiff and extreme cases for the reconstruction solvers, from a real run of\n\
         `cargo run --release -p meshtwin-e2e --example stability_report` (this file is its output).\n\
         The test `tests/tests/stability.rs` asserts, for every case: no NaN or infinity, an\n\
         iteration count within the budget, and either convergence or a not-converged result\n\
         that says so; a result whose lengths are not met says so too.\n"
    );
    println!(
        "| case | solver | finite | converged | iterations | ms | largest length error (mm) | RMS from designed (mm) | warnings |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for case in cases(true) {
        if let Ok(only) = std::env::var("ONLY")
            && !case.name.contains(&only)
        {
            continue;
        }
        let solvers: &[Solver] = if case.scene.edge_count() > 1000 {
            &[Solver::Fast]
        } else {
            &[Solver::Fast, Solver::Dr]
        };
        for &solver in solvers {
            let o = run(&case, solver);
            let g = &o.geometry;
            let warnings: Vec<String> = g
                .warnings
                .iter()
                .map(|w| w.split(':').next().unwrap_or(w).to_string())
                .collect();
            println!(
                "| {} | {:?} | {} | {} | {} | {:.1} | {:.2} | {} | {} |",
                o.name,
                solver,
                if all_finite(g) { "yes" } else { "NO" },
                if g.converged { "yes" } else { "no" },
                g.iterations,
                g.seconds * 1e3,
                g.residuals.max_length_error * 1e3,
                o.rms_from_designed
                    .map_or("-".into(), |r| format!("{:.1}", r * 1e3)),
                if warnings.is_empty() {
                    "-".into()
                } else {
                    warnings.join("; ")
                }
            );
        }
    }
}
