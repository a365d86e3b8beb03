//! Ground-truth forward simulator of a sculpted T-Module mesh.
//!
//! Every FR4 band is a discrete elastic (Cosserat) rod clamped between a rigid vertex cylinder
//! and the module's rigid guide; anchors hold cylinders in position and orientation; static
//! equilibrium is found by damped Newton on the exact sparse Hessian. The sensor model turns the
//! band extensions a person sets into resistive-ladder readings (12-bit ADC counts and decoded
//! 2 mm positions) with seedable noise and dropout. The model is independent of, and finer than,
//! the reconstruction model in `meshtwin`; `docs/truth.md` says how they differ.

#![warn(missing_docs)]

pub mod error;
pub(crate) mod jet;
pub mod ladder;
pub mod model;
pub mod params;
pub mod scene;
pub mod solver;

pub use error::TruthError;
pub use ladder::{BandReading, LadderNoise, ModuleReading, ProbeCounts, read_sensors};
pub use model::{Attach, Body, EnergyBreakdown, Model, Rod};
pub use params::{Fr4, Section, TruthModule};
pub use scene::{
    BandExtensions, GridAnchors, PhysicsOptions, TruthScene, TruthSim, TruthSolution, VertexPose,
    grid_scene, settings_for_shape, simulate,
};
pub use solver::{SolveReport, SolverOptions};

/// This crate's version and the revision of the simulator's behaviour within it (a cached
/// ground truth is kept per value: revision 2 continues a final solve that ended unconverged,
/// revision 3 splits a stiffness stage that does not converge, revision 4 gives a stage that
/// could still be split 100 iterations).
pub const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), "+r4");
