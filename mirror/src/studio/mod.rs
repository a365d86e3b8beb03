//! The studio roles of a mirror, independent of the network: where studio A's frames come
//! from ([`FrameSource`]), what an actuated studio C does ([`ActuatedStudio`]), and the figures
//! that compare two studios' geometries.
//!
//! Studio A senses a mesh ([`Sculptor`], readings computed directly, or [`SerialSource`], a
//! relay read over a serial port by the bridge, simulated behind a pseudo-terminal when there
//! is no hardware) and publishes its frames; studio B reconstructs every frame locally and publishes its
//! geometry; studio C retargets the geometry to its own actuated mesh
//! ([`SimulatedActuated`]: another topology or size is fine), drives it there and reads back
//! the shape it reached.

mod actuated;
mod compare;
mod serial;
mod source;
mod view;

pub use actuated::{ActuatedCounts, ActuatedSimConfig, ActuatedStudio, SimulatedActuated};
pub use compare::{Percentiles, rms_distance, rms_surface_distance, rms_vertex_distance};
pub use serial::SerialSource;
pub use source::{FrameSource, Sculptor, quantise};
pub use view::{View, Views, VrView};
