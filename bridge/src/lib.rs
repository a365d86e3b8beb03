//! The computer's side of the T-Module protocol over a serial port: enumeration, sweeps and
//! frames.
//!
//! Like quinn beside quinn-proto, the protocol state machine lives elsewhere (the firmware
//! crate's sans-I/O [`meshtwin_firmware::host::Requester`], [`meshtwin_firmware::host::Enumerator`]
//! and [`meshtwin_firmware::host::MeshMap`]); this crate is the thin driver that moves bytes
//! over a [`Link`] on the wall clock and turns sweeps into [`meshtwin::Frame`]s.
#![warn(missing_docs)]

pub mod discover;
pub mod driver;
pub mod link;
pub mod matching;
pub mod reading;
pub mod record;
pub mod scene_mesh;
pub mod simulate;

pub use discover::{DiscoverError, DiscoverNote, DiscoverOptions, Discovered, End, discover};
pub use driver::{
    Bridge, BridgeConfig, BridgeError, CHECK_SOON_US, Cable, ControlSweep, Notice, Stats,
    SweepFrame,
};
pub use link::{Link, LinkEvent, PipeEnd, ReopenPolicy, ReopeningLink, SerialLink, pipe};
pub use matching::{
    Assignment, MatchOptions, Mismatch, TopologyMatch, check_cabling, check_cabling_with_ids,
    check_id_map, match_topology,
};
/// The enumerated mesh (the firmware crate's host-side map), re-exported for callers.
pub use meshtwin_firmware::host::MeshMap;
pub use reading::{reading_from_lengths, reversed_reading, targets_from_reading};
pub use record::{RecordError, Recorder, Recording, read_recording};
pub use scene_mesh::{map_of_mesh, mesh_of_scene};
pub use simulate::{
    Fault, SimRelay, SimRelayError, SimRelayReport, SourceFactory, start_sim_on_link,
    start_sim_relay, start_sim_relay_at, start_sim_relay_with_source, start_sim_with_source,
};
