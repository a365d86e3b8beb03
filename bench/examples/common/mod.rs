//! What the bench examples share.

/// With `RUST_LOG` set, the solvers' tracing on stderr (e.g. `RUST_LOG=meshtwin=trace` for
/// every Levenberg-Marquardt step); without it, nothing.
pub fn trace_from_env() {
    if std::env::var("RUST_LOG").is_ok() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
}
