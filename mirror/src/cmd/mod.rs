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
