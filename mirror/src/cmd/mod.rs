//! One module per subcommand of the `meshtwin` command.

pub mod atomic;
pub mod bench;
#[cfg(feature = "zenoh")]
pub mod bench_mirror;
pub mod bridge;
#[cfg(feature = "zenoh")]
pub mod demo;
pub mod export;
pub mod generate;
pub mod inverse;
pub mod io;
pub mod measure;
#[cfg(feature = "zenoh")]
pub mod net_args;
pub mod reconstruct;
pub mod replay;
pub mod simulate;
pub mod snapshot;
#[cfg(feature = "zenoh")]
pub mod studio;

/// The error's chain of causes, each once: a cause whose text the one before it already
/// ends with (a library error that prints its source and also returns it as its source) is
/// left out. How the command prints an error, and a warning that carries one.
pub fn causes(e: &anyhow::Error) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.last().is_some_and(|last| last.ends_with(&text)) {
            continue;
        }
        out.push(text);
    }
    out
}
