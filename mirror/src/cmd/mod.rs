//! One module per subcommand of the `meshtwin` command.

pub mod atomic;
pub mod bench;
#[cfg(feature = "zenoh")]
pub mod bench_mirror;
pub mod bridge;
#[cfg(feature = "zenoh")]
pub mod demo;
pub mod discover;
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

/// Writes a line to standard output, as `println!` does, but returns a failure (a closed
/// pipe, a full disk) as an error instead of panicking.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
            .map_err(|e| anyhow::Error::new(e).context("writing to standard output"))
    }};
}
pub(crate) use out;

/// Whether the error comes from a reader that closed its end of the pipe (`| head`): it has
/// what it wanted, and the command stops quietly, as a filter does.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    let broken = Some(std::io::ErrorKind::BrokenPipe);
    e.chain().any(|c| {
        // serde_json keeps the I/O error inside, not as its source.
        c.downcast_ref::<std::io::Error>().map(|io| io.kind()) == broken
            || c.downcast_ref::<serde_json::Error>()
                .and_then(serde_json::Error::io_error_kind)
                == broken
    })
}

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
