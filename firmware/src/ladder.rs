//! The resistive ladder of a band: decoding two staggered probes into a 2 mm cell, and the
//! forward model (position to probe nodes to ADC counts) used by tests and the simulator.
//!
//! Layout (conventions): 25 resistors of 100 ohm from ground (node 0) to Vref (node 25); node k
//! at Vref*k/25. Track A pad k covers [8k, 8k+6) mm, track B pad k covers [8k+4, 8k+10) mm,
//! k = 0..=24, both connected to node k (node 25 has no pad). Over each 8 mm pitch the probe
//! pair reads four 2 mm cells:
//!
//! | cell      | position        | probe A | probe B  |
//! |-----------|-----------------|---------|----------|
//! | 4k        | [8k, 8k+2)      | k       | k-1      |
//! | 4k+1      | [8k+2, 8k+4)    | k       | floating |
//! | 4k+2      | [8k+4, 8k+6)    | k       | k        |
//! | 4k+3      | [8k+6, 8k+8)    | floating| k        |
//!
//! Cell 0 ([0, 2) mm) has no B pad below it, so it reads like cell 1 and decodes as cell 1
//! (3 mm): the first 2 mm of the ladder are read 2 mm long. The decoded position is the cell
//! centre, `2 * cell + 1` mm.

use crate::packet::BandStatus;

/// Full-scale ADC count (12 bits).
pub const ADC_MAX: u16 = 4095;
/// Resistors in the ladder (nodes 0..=LADDER_RESISTORS).
pub const LADDER_RESISTORS: u32 = 25;
/// Pads per track (nodes 0..PADS carry pads).
pub const PADS: u32 = 25;
/// Pad pitch, micrometres.
pub const PITCH_UM: i32 = 8_000;
/// Pad length, micrometres.
pub const PAD_UM: i32 = 6_000;
/// Offset of track B relative to track A, micrometres.
pub const B_OFFSET_UM: i32 = 4_000;
/// Cell width (the resolution), micrometres.
pub const CELL_UM: i32 = 2_000;
/// Cells over the active length.
pub const CELLS: u32 = 100;
/// Active length of the ladder, micrometres.
pub const ACTIVE_UM: i32 = 200_000;

/// A pulled probe whose two readings differ by more than this is floating.
pub const FLOAT_THRESHOLD: u16 = 1_024;
/// Largest distance (counts) from a node voltage for a reading to count as that node.
pub const NODE_TOLERANCE: u16 = 60;

/// ADC count of ladder node `k` (ideal, noise-free).
pub fn node_count(k: u32) -> u16 {
    ((ADC_MAX as u32 * k + LADDER_RESISTORS / 2) / LADDER_RESISTORS) as u16
}

/// What one probe touches, from its pulled-down and pulled-up readings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbeState {
    /// On a pad of ladder node `k`.
    Node(u8),
    /// Touching no pad (the readings follow the pull).
    Floating,
    /// Not floating, but not near any node with a pad.
    Unclear,
}

/// Classifies one probe from its two readings (pad pull-down, then pull-up).
pub fn classify_probe(pull_down: u16, pull_up: u16) -> ProbeState {
    if pull_up.saturating_sub(pull_down) > FLOAT_THRESHOLD {
        return ProbeState::Floating;
    }
    if pull_down.saturating_sub(pull_up) > FLOAT_THRESHOLD {
        // Higher pulled down than up: neither a pad (both at its node) nor floating (following
        // the pulls), so no node either, whatever the mean.
        return ProbeState::Unclear;
    }
    let mean = (pull_down as u32 + pull_up as u32) / 2;
    let k = (mean * LADDER_RESISTORS + ADC_MAX as u32 / 2) / ADC_MAX as u32;
    if k >= PADS {
        return ProbeState::Unclear;
    }
    let d = (mean as i32 - node_count(k) as i32).unsigned_abs();
    if d > NODE_TOLERANCE as u32 {
        return ProbeState::Unclear;
    }
    ProbeState::Node(k as u8)
}

/// Decodes the probe pair of a band into a cell index (0..100), or the fault it shows.
pub fn decode_cell(a: ProbeState, b: ProbeState) -> Result<u8, BandStatus> {
    use ProbeState::*;
    match (a, b) {
        (Node(k), Node(j)) if j == k => Ok(4 * k + 2),
        (Node(k), Node(j)) if j + 1 == k => Ok(4 * k),
        (Node(k), Floating) => Ok(4 * k + 1),
        (Floating, Node(k)) => Ok(4 * k + 3),
        (Floating, Floating) => Err(BandStatus::Floating),
        _ => Err(BandStatus::Inconsistent),
    }
}

/// Centre of a cell, micrometres from the band's zero.
pub fn cell_centre_um(cell: u8) -> i32 {
    cell as i32 * CELL_UM + CELL_UM / 2
}

/// Forward model: the nodes probe A and probe B touch at position `x_um` (None = floating).
pub fn probes_at(x_um: i32) -> (Option<u8>, Option<u8>) {
    fn on_track(x: i32) -> Option<u8> {
        if x < 0 {
            return None;
        }
        let k = x / PITCH_UM;
        (k < PADS as i32 && x - k * PITCH_UM < PAD_UM).then_some(k as u8)
    }
    (on_track(x_um), on_track(x_um - B_OFFSET_UM))
}

/// Pull applied to the ADC pads while sampling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Pull {
    /// Pad pull-down enabled.
    Down,
    /// Pad pull-up enabled.
    Up,
}

/// Forward model: the ideal ADC count of a probe touching `node` (None = floating) under `pull`.
pub fn probe_count(node: Option<u8>, pull: Pull) -> u16 {
    match (node, pull) {
        (Some(k), _) => node_count(k as u32),
        (None, Pull::Down) => 0,
        (None, Pull::Up) => ADC_MAX,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_position_decodes_to_its_cell_centre() {
        for x in 0..ACTIVE_UM {
            let (a, b) = probes_at(x);
            let pa = classify_probe(probe_count(a, Pull::Down), probe_count(a, Pull::Up));
            let pb = classify_probe(probe_count(b, Pull::Down), probe_count(b, Pull::Up));
            let cell = decode_cell(pa, pb).unwrap_or_else(|e| panic!("x={x}: {e:?}"));
            let expect = if x < CELL_UM { 1 } else { x / CELL_UM };
            assert_eq!(cell as i32, expect, "x = {x} um");
            if x >= CELL_UM {
                assert!((cell_centre_um(cell) - x).abs() <= CELL_UM / 2);
            }
        }
    }

    #[test]
    fn floating_and_unclear_probes_are_detected() {
        assert_eq!(classify_probe(3, 4090), ProbeState::Floating);
        assert_eq!(classify_probe(0, 0), ProbeState::Node(0));
        assert_eq!(classify_probe(1638, 1640), ProbeState::Node(10));
        // Half-way between nodes 10 and 11.
        assert_eq!(classify_probe(1720, 1720), ProbeState::Unclear);
        // Node 25 (Vref) has no pad.
        assert_eq!(classify_probe(4095, 4095), ProbeState::Unclear);
        assert_eq!(
            decode_cell(ProbeState::Node(3), ProbeState::Node(7)),
            Err(BandStatus::Inconsistent)
        );
        assert_eq!(
            decode_cell(ProbeState::Floating, ProbeState::Floating),
            Err(BandStatus::Floating)
        );
    }

    #[test]
    fn a_probe_reading_higher_pulled_down_than_pulled_up_is_no_node() {
        // Mean 2128 = node 13, but a pad holds both readings at its node and a floating probe
        // follows the pulls: this order is a fault (a stuck input, crossed pulls).
        assert_eq!(classify_probe(4095, 161), ProbeState::Unclear);
        assert_eq!(
            decode_cell(classify_probe(4095, 161), classify_probe(2129, 2129)),
            Err(BandStatus::Inconsistent)
        );
        // Noise in either direction within the threshold still reads the node.
        assert_eq!(classify_probe(2140, 2120), ProbeState::Node(13));
    }
}
