//! What the bench examples share.

use std::path::PathBuf;

use meshtwin_bench::Scenario;

/// The scenario `examples/scenes/<name>.scenario.json`; panics naming it when it cannot be
/// read (these are measuring scripts, not user-facing commands).
#[allow(dead_code)]
pub fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/scenes")
        .join(format!("{name}.scenario.json"));
    Scenario::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The scenario names given on the command line, or the wall's alone.
#[allow(dead_code)]
pub fn names_or_wall() -> Vec<String> {
    let names: Vec<String> = std::env::args().skip(1).collect();
    if names.is_empty() {
        vec!["wall".to_string()]
    } else {
        names
    }
}

/// With `RUST_LOG` set, the solvers' tracing on stderr (e.g. `RUST_LOG=meshtwin=trace` for
/// every Levenberg-Marquardt step); without it, nothing. (`peak_heap` installs its own
/// subscriber, so not every example calls it.)
#[allow(dead_code)]
pub fn trace_from_env() {
    if std::env::var("RUST_LOG").is_ok() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
}
