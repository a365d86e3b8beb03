//! The digital twin of a sculptable T-Module mesh: topology, module model, band sensing,
//! reconstruction solvers, formats.
//!
//! `meshtwin` does no I/O of its own: every format is read from a [`std::io::Read`] and
//! written to a [`std::io::Write`] that the caller supplies.
#![warn(missing_docs)]
// Index loops over 3-vectors and small blocks read closer to the formulas they implement.
#![allow(clippy::needless_range_loop)]

pub mod buildable;
pub mod error;
pub mod export;
mod format;
pub mod frame;
pub mod generate;
pub mod geometry;
pub mod inverse;
pub mod layout;
pub mod measure;
pub mod module;
pub mod overlap;
pub mod reconstruct;
pub mod scene;
pub mod sensing;
pub mod solve;
pub mod surface;
mod text;
pub mod topology;

pub use error::{Error, Result};
pub use frame::Frame;
pub use geometry::Geometry;
pub use module::ModuleParams;
pub use reconstruct::{Checkpoint, Frames, Gravity, Options, Reconstructor, Variant, reconstruct};
pub use scene::{Prior, Scene, Sensors};
pub use sensing::{Reading, Sensed};
pub use solve::Solver;
pub use topology::{Topology, TopologyError};
