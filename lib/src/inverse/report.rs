//! The inverse solve's report (`meshtwin/inverse-report@1`): how far the prediction is from
//! the target, what limits it met, and how long it took.

use std::io::Write;

use serde::{Deserialize, Serialize};

use super::MIN_BEND_RADIUS;
use super::closest::Bvh;
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::geometry::Geometry;
use crate::scene::Scene;

/// The format tag of an inverse report.
pub const INVERSE_REPORT_FORMAT: &str = "meshtwin/inverse-report@1";

/// How many of the largest deviations the report names.
const WORST: usize = 10;

/// RMS and largest distance from the target, metres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Deviation {
    /// Root mean square over all vertices and member polyline points.
    pub rms: f64,
    /// Largest.
    pub max: f64,
}

/// A member side whose band extensions were clamped to the module's range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LimitHit {
    /// The member (scene edge).
    pub member: usize,
    /// `"a"` (toward the edge's first vertex) or `"b"`.
    pub side: String,
    /// `"min_length"` or `"max_length"` (the side's extension, metres), or `"bend"` (the
    /// band differential the extension leaves room for, as a turning angle in radians).
    pub limit: String,
    /// What the fit asked for (metres of extension, or radians for a bend).
    pub wanted: f64,
    /// What the frame sets.
    pub set: f64,
}

/// A member's deviation: the largest distance of its polyline points from the target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MemberDeviation {
    /// The member (scene edge).
    pub member: usize,
    /// Largest distance of its points, metres.
    pub distance: f64,
}

/// A span bent tighter than the module allows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TightBend {
    /// The member (scene edge).
    pub member: usize,
    /// `"a"` or `"b"`.
    pub side: String,
    /// Turning per arc length of the span, radians per metre.
    pub curvature: f64,
    /// The most the module allows, `1 / MIN_BEND_RADIUS`.
    pub allowed: f64,
}

/// An anchor off the target surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnchorDistance {
    /// The anchored vertex.
    pub vertex: usize,
    /// Its distance from the target, metres.
    pub distance: f64,
}

/// How far a cold reconstruction of the frame (from the scene start) lands from the warm
/// prediction, metres over corresponding points.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RoundTrip {
    /// Root mean square.
    pub rms: f64,
    /// Largest.
    pub max: f64,
    /// Whether they differed (another equilibrium) and the geometry is the cold one.
    pub from_cold: bool,
    /// Whether the cold reconstruction met its certificate (when it did not, `rms` and
    /// `max` are to where its iteration budget left it).
    #[serde(default = "yes")]
    pub converged: bool,
    /// The warm prediction's distance from the target (the report's `deviation` is the
    /// cold one's when `from_cold`).
    pub warm: Deviation,
}

/// The solves of one kind an inverse solve ran: how many, their iterations, their wall time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PhaseTiming {
    /// Calls.
    pub count: usize,
    /// Solver iterations over all calls (0 for phases without a solver).
    pub iterations: usize,
    /// Wall time over all calls, seconds.
    pub seconds: f64,
}

/// Where an inverse solve's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Fit solves (the refinement problem with the surface rows), closest-point queries of
    /// their rows included.
    pub fit: PhaseTiming,
    /// Closest-point queries made while building the fit's rows (part of `fit`); `count` is
    /// the number of queries.
    pub fit_closest: PhaseTiming,
    /// Predictions (`Reconstructor::solve` of a frame, warm).
    pub predict: PhaseTiming,
    /// `measure` of fits and predictions, with the clamps and corrections.
    pub measure: PhaseTiming,
    /// Deviations of predictions from the target (closest-point queries).
    pub deviation: PhaseTiming,
    /// The cold reconstruction of the final frame.
    pub cold: PhaseTiming,
}

fn yes() -> bool {
    true
}

/// The report of an inverse solve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InverseReport {
    /// Always [`INVERSE_REPORT_FORMAT`].
    pub format: String,
    /// Whether the prediction reaches the target: no member at a limit and no point farther
    /// than 5 mm from it.
    pub reached: bool,
    /// Whether the prediction's solve converged.
    pub converged: bool,
    /// Fit-and-predict rounds run.
    pub rounds: usize,
    /// Wall time of the whole inverse solve, seconds.
    pub seconds: f64,
    /// The prediction's distance from the target over all its points.
    pub deviation: Deviation,
    /// Per vertex, its distance from the target, metres.
    pub vertices: Vec<f64>,
    /// Per member, the largest distance of its polyline points from the target, metres.
    pub members: Vec<f64>,
    /// The members farthest from the target, worst first (at most ten).
    pub largest: Vec<MemberDeviation>,
    /// Member sides clamped to the module's range.
    pub at_limits: Vec<LimitHit>,
    /// Spans turning faster than the guide's bend radius allows.
    pub tight_bends: Vec<TightBend>,
    /// Anchors off the target surface.
    pub anchors_off_surface: Vec<AnchorDistance>,
    /// A cold reconstruction of the frame against the prediction, when checked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub round_trip: Option<RoundTrip>,
    /// What the solve flagged.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// Where the time went.
    #[serde(default)]
    pub timing: Timing,
}

impl InverseReport {
    /// Writes the report as JSON.
    pub fn write(&self, writer: impl Write) -> Result<()> {
        serde_json::to_writer_pretty(writer, self).map_err(|source| Error::Json {
            what: "inverse report",
            source,
        })
    }
}

/// Reached when every point is within this of the target, metres.
const REACHED: f64 = 5e-3;

#[allow(clippy::too_many_arguments)]
pub(crate) fn build(
    scene: &Scene,
    bvh: &Bvh,
    frame: &Frame,
    geometry: &Geometry,
    at_limits: Vec<LimitHit>,
    anchors_off_surface: Vec<AnchorDistance>,
    round_trip: Option<RoundTrip>,
    rounds: usize,
    warnings: Vec<String>,
    seconds: f64,
    timing: Timing,
) -> InverseReport {
    let clean = |d: f64| if d.is_finite() { d } else { f64::MAX };
    let vertices: Vec<f64> = geometry
        .vertices
        .iter()
        .map(|q| clean(bvh.closest(*q).distance))
        .collect();
    let members: Vec<f64> = geometry
        .members
        .iter()
        .map(|m| {
            m.iter()
                .map(|q| clean(bvh.closest(*q).distance))
                .fold(0.0, f64::max)
        })
        .collect();
    let deviation = super::deviation(bvh, geometry);
    let mut largest: Vec<MemberDeviation> = members
        .iter()
        .enumerate()
        .map(|(member, &distance)| MemberDeviation { member, distance })
        .collect();
    largest.sort_by(|a, b| b.distance.total_cmp(&a.distance));
    largest.truncate(WORST);
    let p = &scene.module;
    let allowed = 1.0 / MIN_BEND_RADIUS;
    let mut tight_bends = Vec::new();
    for (e, r) in frame.edges.iter().enumerate() {
        let Some(r) = r else { continue };
        let s = r.sensed(p);
        let Some(t) = s.turning else { continue };
        for k in 0..2 {
            let curvature = t[k].abs() / s.spans[k].max(1e-9);
            if curvature > allowed {
                tight_bends.push(TightBend {
                    member: e,
                    side: if k == 0 { "a" } else { "b" }.into(),
                    curvature,
                    allowed,
                });
            }
        }
    }
    InverseReport {
        format: INVERSE_REPORT_FORMAT.into(),
        reached: at_limits.is_empty() && deviation.max <= REACHED,
        converged: geometry.converged,
        rounds,
        seconds,
        deviation: Deviation {
            rms: clean(deviation.rms),
            max: clean(deviation.max),
        },
        vertices,
        members,
        largest,
        at_limits,
        tight_bends,
        anchors_off_surface,
        round_trip,
        warnings,
        timing,
    }
}
