//! The reconstructed form of a mesh (`meshtwin/geometry@1`): vertex centres, member
//! polylines, and how the solve that produced them ended.

use std::collections::BTreeMap;
use std::io::{Read, Write};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

impl SoftMode {
    /// Warned when the readings leave more than this much motion of a vertex undetermined,
    /// mm: ten centimetres, fifty ladder cells, against [`SoftMode::quantisation_mm`] (or,
    /// where that is absent, [`SoftMode::undetermined_mm`]). The paper's wall, anchored on
    /// three sides, has as its softest motion a flap of its free lower edge that its bands see
    /// at about 0.02 mm per millimetre (about 11 cm per cell) while its energy holds it at
    /// 0.09 J for 10 mm, so that the readings' quantisation moves it about 2 cm: not warned
    /// of. A cylinder anchored only at its bottom twists, and a sheet anchored along one side
    /// shears, without any reading changing at first order: warned of (`docs/bench.md`,
    /// "Span turning rows" and "Softest motion").
    pub const WARN_MM: f64 = 100.0;

    /// Whether the readings leave the shape undetermined along this motion: no reading
    /// changes along it at first order, or the readings' quantisation moves the answer more
    /// than [`SoftMode::WARN_MM`] along it (where that was not computed: a vertex can move
    /// more than that before a band reading changes by one ladder cell).
    /// [`SoftMode::warning`] says so when true.
    pub fn is_undetermined(&self) -> bool {
        match (self.undetermined_mm, self.quantisation_mm) {
            (None, _) => true,
            (Some(_), Some(q)) => q.is_nan() || q > Self::WARN_MM,
            (Some(mm), None) => mm.is_nan() || mm > Self::WARN_MM,
        }
    }

    /// The warning this mode calls for, if any (when [`SoftMode::is_undetermined`]).
    pub fn warning(&self) -> Option<String> {
        if !self.is_undetermined() {
            return None;
        }
        match self.undetermined_mm {
            Some(mm) => Some(format!(
                "the readings leave the shape undetermined along its softest motion: vertex {} can move {mm:.0} mm along it before any band reading changes by one ladder cell, and the readings' quantisation moves it {} along it; only the model's physics holds it ({:.1e} J at 10 mm), as where a quad net can shear or twist for want of anchors",
                self.largest_vertex,
                self.quantisation_mm
                    .map_or("an unknown distance".to_string(), |q| format!(
                        "{q:.0} mm RMS"
                    )),
                self.energy_at_10mm
            )),
            None => Some(format!(
                "the readings leave the shape undetermined along its softest motion: moving vertex {} along it changes no band reading at first order; only the model's physics holds it ({:.1e} J at 10 mm), as where a quad net can shear or twist for want of anchors",
                self.largest_vertex, self.energy_at_10mm
            )),
        }
    }
}

/// The format tag of a geometry document.
pub const GEOMETRY_FORMAT: &str = "meshtwin/geometry@1";

/// How far, metres, a member polyline's first and last points may lie from the centres of its
/// two vertices in a geometry checked against a scene ([`Geometry::check`]). The model starts
/// and ends every member at its vertex centres: p0 and the last point are the vertex
/// particles themselves (the cylinder rim p1 lies `vertex_radius` further on, inside the
/// rigid cylinder), so a solve's geometry meets them exactly. Half a ladder cell
/// ([`crate::sensing::LADDER_RESOLUTION`]) lets a document rounded to a tenth of a millimetre
/// by another tool pass and refuses vertices moved off their members.
pub const MEMBER_END_TOLERANCE: f64 = 0.5 * crate::sensing::LADDER_RESOLUTION;

/// How well one energy term is satisfied at the end of a solve.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TermResidual {
    /// How many residuals the term has.
    pub count: usize,
    /// Root mean square of the term's residuals, in the term's own unit (metres for lengths,
    /// coplanarity and anchors; radians for bending).
    pub rms: f64,
    /// Largest absolute residual of the term, in the same unit.
    pub max: f64,
    /// The term's share of the total energy at the end of the solve, in joules.
    pub energy: f64,
}

/// Residuals of a solve: one entry per term that ran, plus the largest member length error.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Residuals {
    /// Per energy term, keyed by the term's name.
    pub terms: BTreeMap<String, TermResidual>,
    /// Largest difference between a member's polyline arc length and its sensed length, in
    /// metres (members without a reading are left out).
    pub max_length_error: f64,
    /// How far the readings leave the answer undetermined along its softest motion, when
    /// asked for ([`crate::Options::softest_mode`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub softest_mode: Option<SoftMode>,
}

/// The motion of the free vertices that the reconstruction's energy resists least at the
/// answer (the smallest eigenvalue of its Gauss-Newton Hessian reduced to the free vertices,
/// the member points following at their optimum), and how much of it the readings would see.
///
/// A quad net of hinged vertices can shear where nothing anchors it: a cylinder anchored
/// only at its bottom ring twists (`docs/bench.md`, "Which equilibrium") while its members'
/// lengths and bends change only at second order, so the readings cannot tell the twisted
/// shape from the untwisted one. `undetermined_mm` says how far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SoftMode {
    /// Energy curvature along the motion scaled to unit Euclidean norm over the free
    /// vertices, J/m^2.
    pub stiffness: f64,
    /// The energy the motion adds when its largest vertex displacement is 10 mm, J.
    pub energy_at_10mm: f64,
    /// The vertex that moves most, in scene order.
    pub largest_vertex: usize,
    /// Per vertex (scene order; anchored ones zero): the motion's direction, scaled so that
    /// the largest vertex displacement is 1.
    pub vertex_motion: Vec<[f64; 3]>,
    /// The largest change of any band reading (or length reading) per unit of the largest
    /// vertex displacement along the motion, from the model's own readings of the displaced
    /// geometry ([`crate::measure`], unchecked) at plus and minus 1 mm.
    pub reading_change_ratio: f64,
    /// How far the largest vertex can move along the motion before any reading changes by
    /// one ladder cell ([`crate::sensing::LADDER_RESOLUTION`]), mm; `None` when no reading
    /// changes at first order (`reading_change_ratio` below 1e-5: what the central difference
    /// at 1 mm leaves of a second- or third-order change).
    pub undetermined_mm: Option<f64>,
    /// How far the readings' quantisation moves the answer's largest vertex along the motion,
    /// RMS, mm, at first order: each band reading off by a uniform error within its ladder
    /// cell, the data rows' pull on the motion against the energy's stiffness along it
    /// (`docs/bench.md`, "Softest motion"). `None` when not computed (a document written
    /// before it was).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantisation_mm: Option<f64>,
    /// Inverse-iteration steps run.
    pub iterations: usize,
    /// Whether the inverse iteration converged (otherwise the motion is soft, but perhaps
    /// not the softest).
    pub converged: bool,
}

/// A reconstructed (or predicted) geometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Always [`GEOMETRY_FORMAT`].
    pub format: String,
    /// Vertex centres in scene order, in metres.
    pub vertices: Vec<[f64; 3]>,
    /// `members[i]` is edge i's polyline, from its first vertex to its second, in metres.
    pub members: Vec<Vec<[f64; 3]>>,
    /// Whether the solve met its tolerance.
    pub converged: bool,
    /// Iterations the solve took (all passes summed).
    pub iterations: usize,
    /// Wall time of the solve, in seconds.
    pub seconds: f64,
    /// Residuals per energy term and the largest length error.
    pub residuals: Residuals,
    /// Names of the terms that ran, in the order they were assembled.
    pub terms: Vec<String>,
    /// What the solve flagged: readings outside the module range, lengths no shape meets,
    /// missing readings, no convergence. Empty when there is nothing to say.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

impl Default for Geometry {
    /// An empty geometry with its format tag ([`GEOMETRY_FORMAT`]), not converged.
    fn default() -> Self {
        Geometry {
            format: GEOMETRY_FORMAT.to_string(),
            vertices: Vec::new(),
            members: Vec::new(),
            converged: false,
            iterations: 0,
            seconds: 0.0,
            residuals: Residuals::default(),
            terms: Vec::new(),
            warnings: Vec::new(),
        }
    }
}

impl Geometry {
    /// A shape no solve produced (designed, measured, or a solve's answer moved): these
    /// vertices and member polylines, marked converged, with no iterations and no residuals.
    pub fn of_shape(vertices: Vec<[f64; 3]>, members: Vec<Vec<[f64; 3]>>) -> Self {
        Geometry {
            vertices,
            members,
            converged: true,
            ..Default::default()
        }
    }

    /// Reads a geometry document and checks its tag and that every number is finite.
    pub fn read(reader: impl Read) -> Result<Self> {
        let geometry: Geometry = crate::format::read_tagged(reader, "geometry", GEOMETRY_FORMAT)?;
        geometry.validate()?;
        Ok(geometry)
    }

    /// Writes the document as JSON. Refuses to write a non-finite number or another format
    /// tag than [`GEOMETRY_FORMAT`] ([`Geometry::read`] would refuse either).
    pub fn write(&self, writer: impl Write) -> Result<()> {
        if self.format != GEOMETRY_FORMAT {
            return Err(Error::invalid(
                "geometry",
                format!("format tag {:?} is not {GEOMETRY_FORMAT:?}", self.format),
            ));
        }
        self.validate()?;
        serde_json::to_writer(writer, self).map_err(|source| Error::Json {
            what: "geometry",
            source,
        })
    }

    /// Checks the geometry against the scene it claims to be a shape of: as many vertices and
    /// members as the scene has vertices and edges, every coordinate (vertices and member
    /// points) finite and within [`crate::scene::MAX_COORDINATE`] of the origin as the scene's
    /// own, every member with the point count of the scene's T-Module layout, and every
    /// member's first and last points within [`MEMBER_END_TOLERANCE`] of the centres of its
    /// edge's first and second vertices. It does not check the anchors (a designed surface
    /// may lift them; a reconstruction holds them) nor what the bands would read
    /// ([`crate::measure::measure`] does).
    pub fn check(&self, scene: &crate::Scene) -> Result<()> {
        self.check_layout(scene)?;
        self.check_coordinates()?;
        self.check_member_ends(scene)
    }

    /// As many vertices and members as the scene has vertices and edges.
    fn check_counts(&self, scene: &crate::Scene) -> Result<()> {
        if self.vertices.len() != scene.vertices.len() || self.members.len() != scene.edge_count() {
            return Err(Error::invalid(
                "geometry",
                format!(
                    "has {} vertices and {} members; the scene has {} vertices and {} edges",
                    self.vertices.len(),
                    self.members.len(),
                    scene.vertices.len(),
                    scene.edge_count()
                ),
            ));
        }
        Ok(())
    }

    /// Checks that every member's first and last points lie within [`MEMBER_END_TOLERANCE`]
    /// of the centres of its edge's first and second vertices: the part of
    /// [`Geometry::check`] that tells a geometry of another scene with the same counts. The
    /// counts must match the scene's (an error otherwise); the members may have any number of
    /// points from two.
    pub fn check_member_ends(&self, scene: &crate::Scene) -> Result<()> {
        self.check_counts(scene)?;
        let distance = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        for (e, (m, edge)) in self
            .members
            .iter()
            .zip(scene.topology().edges())
            .enumerate()
        {
            let what = || format!("geometry member {e}");
            let [a, b] = edge.vertices;
            let (Some(&first), Some(&last)) = (m.first(), m.last()) else {
                return Err(Error::invalid(what(), "has no points"));
            };
            let ends = [("first", first, a, "first"), ("last", last, b, "second")];
            for (end, point, v, which) in ends {
                let d = distance(point, self.vertices[v]);
                if d > MEMBER_END_TOLERANCE {
                    return Err(Error::invalid(
                        what(),
                        format!(
                            "its {end} point {point:?} is {d:.4} m from the centre of vertex {v} {:?}, the edge's {which} vertex, where a member ends (at most {MEMBER_END_TOLERANCE} m off): a geometry of another scene, or its vertices moved?",
                            self.vertices[v],
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks that every coordinate (vertices and member points) is finite and within
    /// [`crate::scene::MAX_COORDINATE`] of the origin, as a scene's are.
    pub fn check_coordinates(&self) -> Result<()> {
        use crate::scene::{far_coordinate, far_coordinate_error};
        for (i, v) in self.vertices.iter().enumerate() {
            if let Some(c) = far_coordinate(v) {
                return Err(far_coordinate_error(format!("geometry vertex {i}"), c));
            }
        }
        for (e, m) in self.members.iter().enumerate() {
            if let Some((k, c)) = m
                .iter()
                .enumerate()
                .find_map(|(k, q)| far_coordinate(q).map(|c| (k, c)))
            {
                return Err(far_coordinate_error(
                    format!("geometry member {e} point {k}"),
                    c,
                ));
            }
        }
        Ok(())
    }

    /// The part of [`Geometry::check`] every reading of a geometry needs: as many vertices and
    /// members as the scene has vertices and edges, and every member with the point count of
    /// the scene's T-Module layout. (A geometry from a network peer is checked with this:
    /// its coordinates are already finite from [`Geometry::read`].)
    pub fn check_layout(&self, scene: &crate::Scene) -> Result<()> {
        scene.validate()?;
        self.check_counts(scene)?;
        let p = &scene.module;
        let points = p.layout(p.span_min(), p.span_min()).point_count();
        if let Some((e, m)) = self
            .members
            .iter()
            .enumerate()
            .find(|(_, m)| m.len() != points)
        {
            return Err(Error::invalid(
                format!("geometry member {e}"),
                format!(
                    "has {} points; the scene's T-Module layout has {points}",
                    m.len()
                ),
            ));
        }
        Ok(())
    }

    /// Checks that every coordinate is finite and every member has at least two points, and
    /// that the timing and residuals (the softest mode's too) are finite.
    pub fn validate(&self) -> Result<()> {
        for (i, v) in self.vertices.iter().enumerate() {
            if !v.iter().all(|c| c.is_finite()) {
                return Err(Error::invalid(
                    format!("geometry vertex {i}"),
                    "coordinate is not finite",
                ));
            }
        }
        for (i, m) in self.members.iter().enumerate() {
            if m.len() < 2 {
                return Err(Error::invalid(
                    format!("geometry member {i}"),
                    format!("polyline has {} points, at least 2 needed", m.len()),
                ));
            }
            if let Some(k) = m.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
                return Err(Error::invalid(
                    format!("geometry member {i} point {k}"),
                    "coordinate is not finite",
                ));
            }
        }
        if !self.seconds.is_finite() || !self.residuals.max_length_error.is_finite() {
            return Err(Error::invalid(
                "geometry",
                "timing or residual is not finite",
            ));
        }
        for (name, t) in &self.residuals.terms {
            if !(t.rms.is_finite() && t.max.is_finite() && t.energy.is_finite()) {
                return Err(Error::invalid(
                    format!("geometry residual {name:?}"),
                    "value is not finite",
                ));
            }
        }
        if let Some(m) = &self.residuals.softest_mode {
            let numbers = [m.stiffness, m.energy_at_10mm, m.reading_change_ratio]
                .into_iter()
                .chain(m.undetermined_mm)
                .chain(m.quantisation_mm)
                .chain(m.vertex_motion.iter().flatten().copied());
            if numbers.into_iter().any(|x| !x.is_finite()) {
                return Err(Error::invalid(
                    "geometry softest mode",
                    "value is not finite",
                ));
            }
        }
        Ok(())
    }
}
