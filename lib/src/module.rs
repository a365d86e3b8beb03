//! The T-Module: its parameters (the paper's numbers as defaults) and the layout of its
//! centreline polyline p0..p5, refined by `segments`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Parameters of the T-Modules of a mesh. Lengths in metres, stiffnesses in SI units.
///
/// Defaults follow the paper: 22 to 56 cm vertex to vertex, 6 cm vertex cylinders, bands
/// 50 mm apart, FR4 bands of 60 mm x 0.8 mm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModuleParams {
    /// Radius of the rigid vertex cylinders (p0 to p1), metres: 0 (members pinned at the
    /// vertex centres) or at least [`MIN_VERTEX_RADIUS`]. Default 0.03.
    pub vertex_radius: f64,
    /// Length of the rigid guide (p2 to p3), metres: 0 (no guide) or at least
    /// [`MIN_GUIDE_LENGTH`]. Default 0.10.
    pub guide_length: f64,
    /// Spacing of the outer and inner bands, metres, at least [`MIN_BAND_SPACING`]. Default
    /// 0.05.
    pub band_spacing: f64,
    /// Shortest member, vertex centre to vertex centre, metres. Default 0.22.
    pub min_length: f64,
    /// Longest member, vertex centre to vertex centre, metres. Default 0.56.
    pub max_length: f64,
    /// Number of straight pieces each free band span (p1-p2 and p3-p4) is divided into.
    /// 1 gives the paper's six-point polyline. Default 1.
    pub segments: usize,
    /// Bending stiffness EI of a free span in its bending plane, N m^2. Default 0.1 (two FR4
    /// bands, 60 mm x 0.8 mm, E about 20 GPa).
    pub bending_stiffness: f64,
    /// Axial stiffness EA of a free span, N. Default 1.9e6 (two FR4 bands).
    pub axial_stiffness: f64,
    /// Ratio of the lateral (in-surface) bending stiffness to `bending_stiffness`: the bands
    /// are 60 mm wide and 0.8 mm thick, so they bend out of their plane far less. Default 100.
    pub lateral_ratio: f64,
    /// Stiffness of the coplanarity of a vertex cylinder's attachment points, N/m. Default
    /// `axial_stiffness / 0.05` when zero or absent.
    pub coplanar_stiffness: f64,
    /// Transition angle of a free span's turning rows, radians: a span's two bands hold its
    /// turning up to the moment at which the one in compression buckles, and the rows are
    /// that yield smoothed over this angle (quadratic below it, linear above). 0 leaves the
    /// turning to the bend rows alone; otherwise at least [`MIN_TURNING_TRANSITION`]. Default
    /// 0.1.
    pub turning_transition: f64,
}

impl Default for ModuleParams {
    fn default() -> Self {
        ModuleParams {
            vertex_radius: 0.03,
            guide_length: 0.10,
            band_spacing: 0.05,
            min_length: 0.22,
            max_length: 0.56,
            segments: 1,
            bending_stiffness: 0.1,
            axial_stiffness: 1.9e6,
            lateral_ratio: 100.0,
            coplanar_stiffness: 0.0,
            turning_transition: 0.1,
        }
    }
}

/// Smallest `band_spacing` accepted, metres: the ladders' 2 mm resolution
/// ([`crate::sensing::LADDER_RESOLUTION`]). Closer bands make one reading cell a turning of
/// more than a radian, and the solve of a frame's turnings diverges (at 1e-9 m a wall's
/// lengths were left 2.3 m unmet).
pub const MIN_BAND_SPACING: f64 = 0.002;

/// Smallest nonzero `vertex_radius` accepted, metres. A cylinder's radius is the lever
/// through which its attachment points turn its clamps, so a shorter one makes each clamp's
/// angle change on the scale of the radius. On three shapes over two scenes, radii of 0.1 to
/// 3 mm ended unconverged at the 200-iteration budget in 13 of 18 solves, and 1e-12 m left
/// lengths millimetres unmet; 5 mm converged in 27 to 111 iterations, 1 cm in 18 to 54, the
/// paper's 3 cm in 15 to 27 (`docs/stability.md`, "Short rigid parts"). 0 pins the members at
/// the vertex centres instead.
pub const MIN_VERTEX_RADIUS: f64 = 0.005;

/// Smallest nonzero `guide_length` accepted, metres. Guides of 10 um to 0.1 mm ended
/// unconverged in 8 of 12 solves, and 1e-12 m left lengths 2 mm unmet; from 0.3 mm up every
/// solve converged, at 1 mm in 14 to 65 iterations (`docs/stability.md`). 0 leaves the guide
/// out.
pub const MIN_GUIDE_LENGTH: f64 = 0.001;

/// Smallest nonzero `turning_transition` accepted, radians: the bands' own transition, about
/// a milliradian. A sharper one leaves the turning rows' energy a kink (at 1e-12 rad a solve
/// did not converge in 200 iterations; at 1e-300 its matrix stopped factoring).
pub const MIN_TURNING_TRANSITION: f64 = 1e-3;

/// `v` as a message shows it: plainly where that is short, in scientific notation where the
/// plain form would run to hundreds of digits (1e-300, 1e300).
pub(crate) fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Largest `segments` accepted: beyond it a mesh of any size would not fit a solve.
pub const MAX_SEGMENTS: usize = 256;

impl ModuleParams {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<()> {
        let what = "scene module";
        let fields = [
            ("vertex_radius", self.vertex_radius),
            ("guide_length", self.guide_length),
            ("band_spacing", self.band_spacing),
            ("min_length", self.min_length),
            ("max_length", self.max_length),
            ("bending_stiffness", self.bending_stiffness),
            ("axial_stiffness", self.axial_stiffness),
            ("lateral_ratio", self.lateral_ratio),
            ("coplanar_stiffness", self.coplanar_stiffness),
            ("turning_transition", self.turning_transition),
        ];
        for (name, v) in fields {
            if !v.is_finite() || v < 0.0 {
                return Err(Error::invalid(
                    what,
                    format!("{name} = {} must be a finite number >= 0", num(v)),
                ));
            }
        }
        for (name, v) in [
            ("band_spacing", self.band_spacing),
            ("max_length", self.max_length),
            ("bending_stiffness", self.bending_stiffness),
            ("axial_stiffness", self.axial_stiffness),
        ] {
            if v <= 0.0 {
                return Err(Error::invalid(what, format!("{name} must be > 0")));
            }
        }
        if self.band_spacing < MIN_BAND_SPACING {
            return Err(Error::invalid(
                what,
                format!(
                    "band_spacing = {} m is below {MIN_BAND_SPACING} m, the ladders' resolution: \
                     one reading cell would be a turning of more than a radian",
                    num(self.band_spacing)
                ),
            ));
        }
        for (name, v, floor, zero) in [
            (
                "vertex_radius",
                self.vertex_radius,
                MIN_VERTEX_RADIUS,
                "members pinned at the vertex centres",
            ),
            (
                "guide_length",
                self.guide_length,
                MIN_GUIDE_LENGTH,
                "no guide",
            ),
        ] {
            if v > 0.0 && v < floor {
                return Err(Error::invalid(
                    what,
                    format!(
                        "{name} = {} m must be 0 ({zero}) or at least {floor} m: a shorter rigid \
                         part makes the solve too stiff to follow",
                        num(v)
                    ),
                ));
            }
        }
        if self.turning_transition > 0.0 && self.turning_transition < MIN_TURNING_TRANSITION {
            return Err(Error::invalid(
                what,
                format!(
                    "turning_transition = {} rad must be 0 (no turning rows) or at least \
                     {MIN_TURNING_TRANSITION} rad, the bands' own: a sharper yield leaves the \
                     rows no curvature a solver can follow",
                    num(self.turning_transition)
                ),
            ));
        }
        if self.segments == 0 || self.segments > MAX_SEGMENTS {
            return Err(Error::invalid(
                what,
                format!("segments = {} must be 1 to {MAX_SEGMENTS}", self.segments),
            ));
        }
        if self.min_length >= self.max_length {
            return Err(Error::invalid(
                what,
                format!(
                    "min_length {} is not below max_length {}: the bands would have no travel, \
                     and no reading could be held",
                    num(self.min_length),
                    num(self.max_length)
                ),
            ));
        }
        if self.max_length > crate::scene::MAX_COORDINATE {
            return Err(Error::invalid(
                what,
                format!(
                    "max_length {} m is beyond {} m, the farthest a scene's coordinates reach",
                    num(self.max_length),
                    crate::scene::MAX_COORDINATE
                ),
            ));
        }
        if self.min_length < self.fixed_length() {
            return Err(Error::invalid(
                what,
                format!(
                    "min_length {} is shorter than the rigid parts (2 vertex_radius + guide_length = {})",
                    num(self.min_length),
                    num(self.fixed_length())
                ),
            ));
        }
        Ok(())
    }

    /// Length of the rigid parts of a member: two cylinder radii and the guide.
    pub fn fixed_length(&self) -> f64 {
        2.0 * self.vertex_radius + self.guide_length
    }

    /// Shortest free span of one side, at zero band extension.
    pub fn span_min(&self) -> f64 {
        (self.min_length - self.fixed_length()) / 2.0
    }

    /// Travel of one side's band extension: `(max_length - min_length) / 2`.
    pub fn travel(&self) -> f64 {
        (self.max_length - self.min_length) / 2.0
    }

    /// The coplanarity stiffness in force, with its default resolved.
    pub fn coplanar_stiffness(&self) -> f64 {
        if self.coplanar_stiffness > 0.0 {
            self.coplanar_stiffness
        } else {
            self.axial_stiffness / 0.05
        }
    }

    /// The layout of a member's centreline polyline for free spans `s_a` and `s_b`.
    pub fn layout(&self, s_a: f64, s_b: f64) -> MemberLayout {
        MemberLayout::new(self, s_a, s_b)
    }
}

/// What a segment of a member polyline is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SegmentKind {
    /// Inside a vertex cylinder (p0-p1 or p4-p5): rigid.
    Cylinder,
    /// A piece of the free band span of side a (p1-p2).
    SpanA,
    /// The rigid guide (p2-p3).
    Guide,
    /// A piece of the free band span of side b (p3-p4).
    SpanB,
}

/// The segments of one member's centreline polyline, first vertex to second.
///
/// Segments of zero rest length (a zero `vertex_radius` or `guide_length`) are left out, so
/// the polyline has no coincident points.
#[derive(Clone, Debug, PartialEq)]
pub struct MemberLayout {
    /// Each segment's kind and rest length.
    pub segments: Vec<(SegmentKind, f64)>,
}

impl MemberLayout {
    fn new(p: &ModuleParams, s_a: f64, s_b: f64) -> Self {
        let n = p.segments.max(1);
        let mut segments = Vec::with_capacity(2 * n + 3);
        if p.vertex_radius > 0.0 {
            segments.push((SegmentKind::Cylinder, p.vertex_radius));
        }
        for _ in 0..n {
            segments.push((SegmentKind::SpanA, s_a / n as f64));
        }
        if p.guide_length > 0.0 {
            segments.push((SegmentKind::Guide, p.guide_length));
        }
        for _ in 0..n {
            segments.push((SegmentKind::SpanB, s_b / n as f64));
        }
        if p.vertex_radius > 0.0 {
            segments.push((SegmentKind::Cylinder, p.vertex_radius));
        }
        MemberLayout { segments }
    }

    /// Number of polyline points (segments + 1).
    pub fn point_count(&self) -> usize {
        self.segments.len() + 1
    }

    /// Total rest arc length.
    pub fn length(&self) -> f64 {
        self.segments.iter().map(|s| s.1).sum()
    }

    /// The rest turning angle at each interior joint (point 1 to point count - 2) for the
    /// given turning angles of the two spans: each span's angle is spread evenly over its
    /// pieces as a circular arc, half a piece's share at the span's two ends.
    pub fn joint_angles(&self, theta_a: f64, theta_b: f64) -> Vec<f64> {
        let share = |kind: SegmentKind| -> f64 {
            let count = self.segments.iter().filter(|s| s.0 == kind).count().max(1) as f64;
            match kind {
                SegmentKind::SpanA => theta_a / count,
                SegmentKind::SpanB => theta_b / count,
                _ => 0.0,
            }
        };
        (1..self.segments.len())
            .map(|j| 0.5 * (share(self.segments[j - 1].0) + share(self.segments[j].0)))
            .collect()
    }

    /// Points of the member laid out in its bending plane (x along the chord direction of
    /// the first segment, y toward the outer side), with the given joint angles. Used for
    /// chord estimates and initial guesses.
    pub fn planar_points(&self, joint_angles: &[f64]) -> Vec<[f64; 2]> {
        let mut pts = Vec::with_capacity(self.point_count());
        let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
        pts.push([x, y]);
        for (j, &(_, len)) in self.segments.iter().enumerate() {
            if j > 0 {
                // A positive angle bulges toward +y: the polyline turns clockwise.
                heading -= joint_angles.get(j - 1).copied().unwrap_or(0.0);
            }
            x += len * heading.cos();
            y += len * heading.sin();
            pts.push([x, y]);
        }
        pts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_the_paper() {
        let p = ModuleParams::default();
        p.validate().unwrap();
        assert!((p.span_min() - 0.03).abs() < 1e-12);
        assert!((p.travel() - 0.17).abs() < 1e-12);
        let l = p.layout(p.span_min(), p.span_min());
        assert_eq!(l.point_count(), 6);
        assert!((l.length() - 0.22).abs() < 1e-12);
        let l = p.layout(p.span_min() + p.travel(), p.span_min() + p.travel());
        assert!((l.length() - 0.56).abs() < 1e-12);
    }

    #[test]
    fn refined_layout_spreads_the_turn_as_an_arc() {
        let p = ModuleParams {
            segments: 4,
            ..Default::default()
        };
        let l = p.layout(0.1, 0.2);
        assert_eq!(l.point_count(), 6 + 2 * 3);
        let a = l.joint_angles(0.4, -0.8);
        assert_eq!(a.len(), l.segments.len() - 1);
        // Side a turns 0.4 in total, side b -0.8: the sums over each span's joints.
        let sum_a: f64 = a[..5].iter().sum();
        let sum_b: f64 = a[5..].iter().sum();
        assert!((sum_a - 0.4).abs() < 1e-12, "{a:?}");
        assert!((sum_b + 0.8).abs() < 1e-12, "{a:?}");
        // A positive turn bulges toward +y.
        let pts = l.planar_points(&l.joint_angles(0.5, 0.5));
        let mid = pts[pts.len() / 2];
        let end = pts[pts.len() - 1];
        let chord_y = end[1] * (mid[0] / end[0]);
        assert!(mid[1] > chord_y);
    }

    #[test]
    fn zero_rigid_parts_leave_no_coincident_points() {
        let p = ModuleParams {
            vertex_radius: 0.0,
            guide_length: 0.0,
            segments: 32,
            min_length: 0.0,
            ..Default::default()
        };
        p.validate().unwrap();
        let l = p.layout(0.25, 0.25);
        assert_eq!(l.point_count(), 65);
        assert!(l.segments.iter().all(|s| s.1 > 0.0));
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = ModuleParams {
            band_spacing: f64::NAN,
            ..Default::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("band_spacing"), "{e}");
        let p = ModuleParams {
            min_length: 0.1,
            ..Default::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("rigid parts"), "{e}");
        let p = ModuleParams {
            segments: 0,
            ..Default::default()
        };
        assert!(p.validate().is_err());
        // Tiny positive values a solve cannot follow are refused, naming the parameter; the
        // floors themselves and 0 for no turning rows pass.
        for (tt, bs, ok) in [
            (1e-300, 0.05, false),
            (1e-12, 0.05, false),
            (MIN_TURNING_TRANSITION, 0.05, true),
            (0.0, 0.05, true),
            (0.1, 1e-9, false),
            (0.1, MIN_BAND_SPACING, true),
        ] {
            let p = ModuleParams {
                turning_transition: tt,
                band_spacing: bs,
                ..Default::default()
            };
            match p.validate() {
                Ok(()) => assert!(ok, "{tt} {bs} passed"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(!ok, "{tt} {bs}: {e}");
                    let name = if bs < MIN_BAND_SPACING {
                        "band_spacing"
                    } else {
                        "turning_transition"
                    };
                    assert!(e.contains(name), "{e}");
                    // The value in a few characters, not three hundred digits.
                    assert!(e.len() < 300 && !e.contains("0000000000"), "{e}");
                }
            }
        }
    }

    #[test]
    fn short_rigid_parts_are_zero_or_at_their_floors() {
        for (radius, guide, refused) in [
            (0.0, 0.0, None),
            (MIN_VERTEX_RADIUS, MIN_GUIDE_LENGTH, None),
            (1e-12, 0.1, Some("vertex_radius")),
            (0.004, 0.1, Some("vertex_radius")),
            (0.03, 1e-12, Some("guide_length")),
            (0.03, 0.0009, Some("guide_length")),
        ] {
            let p = ModuleParams {
                vertex_radius: radius,
                guide_length: guide,
                ..Default::default()
            };
            match (p.validate(), refused) {
                (Ok(()), None) => {}
                (Err(e), Some(name)) => {
                    let e = e.to_string();
                    assert!(e.contains(name) && e.contains("must be 0"), "{e}");
                }
                (r, _) => panic!("{radius} {guide}: {r:?}"),
            }
        }
    }
}
