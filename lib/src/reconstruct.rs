//! Sensing to geometry: the paper's reconstruction pipeline, and beyond it.
//!
//! 1. A coarse pass on the vertex particles: chord lengths (from the sensed arc length and,
//!    with inner bands, the sensed bend), anchors, and a curvature bias that makes each
//!    member's chord meet its vertex planes at the sensed angle.
//! 2. Member polylines interpolated as circular arcs in each member's bending plane.
//! 3. A refinement of all particles: length along each polyline, coplanarity at each vertex
//!    cylinder, axial bending after Adriaenssens and Barnes (2001) restricted to the member's
//!    bending plane (a stiff lateral term keeps it there), anchors (positions fixed, cylinder
//!    orientation held), the sensed curvature as the bending rest angle, and, with inner
//!    bands, each free span's turning between its clamps held by its bands up to the moment
//!    at which the compressed one buckles ([`ModuleParams::turning_transition`]).
//! 4. Residuals per term, the largest length error, and whether it converged.
//!
//! Terms whose data a scene lacks are not assembled: no inner sensors, no curvature, turning
//! or bias;
//! fewer than three members at a vertex, no coplanarity there; no faces, no vertex normals.

use std::time::Instant;

use nalgebra::Vector3;

use crate::error::Result;
use crate::frame::Frame;
use crate::geometry::{GEOMETRY_FORMAT, Geometry, Residuals, SoftMode, TermResidual};
use crate::module::{MemberLayout, ModuleParams, SegmentKind};
use crate::scene::{Prior, Scene, Sensors};
use crate::sensing::{LADDER_RESOLUTION, Reading, Sensed};
use crate::solve::{
    ExportedProblem, Goal, Limits, NormalEquations, Outcome, Problem, Solver, softest_vertex_motion,
};

type V3 = Vector3<f64>;
type Vertices = Vec<[f64; 3]>;
type Members = Vec<Vec<[f64; 3]>>;

/// Weight factor of a member whose reading is missing: its last known length is kept as a
/// weak prior rather than data.
const MISSING_WEIGHT: f64 = 1e-3;
/// Stiffness factor of the rigid segments (cylinder radius, guide) over the free spans.
const RIGID_FACTOR: f64 = 10.0;
/// Weight of a line's in-surface turn at a vertex in the coarse pass, relative to its bias
/// row, with linked frames (frozen ones keep it free). Zero (free, as an axle lets it be)
/// leaves the coarse pass a near-free mode once its frames follow the vertices: turning the
/// other line about this one tilts the vertex normal and makes the in-plane angle whatever the
/// bias asks (the exact-reading saddle drifted 21 mm in 200 iterations, an out-of-reach dome's
/// cold pass chose another branch). At 0.1 the
/// coarse passes of every bench scenario converge in 2 to 4 iterations, 1 to 5 mm closer to
/// the rods, and the full pipeline lands on the same equilibria (`docs/bench.md`, "Frames").
const LATERAL_BIAS: f64 = 0.1;

/// Weight of the coarse bias rows relative to the chord rows (angles scaled by the chord).
const BIAS_FACTOR: f64 = 1.0;
/// How much stiffer than bending (at the scale of a member's pieces) a length row may be before
/// the solver treats it by the method of multipliers.
const CAP_RATIO: f64 = 1e4;
/// A softest motion whose readings change by less than this per unit of vertex motion
/// changes none at first order (`SoftMode::undetermined_mm` is `None`).
const FIRST_ORDER_READING: f64 = 1e-5;
/// Length error beyond which a solve's lengths are reported as inconsistent, metres.
const INCONSISTENT_LENGTH: f64 = 1e-3;

/// Which passes run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Variant {
    /// The coarse vertex pass and interpolated polylines only.
    Coarse,
    /// Coarse pass, then the refinement of all particles.
    #[default]
    Full,
}

/// How the frames of the bend rows (vertex normals, bending-plane normals) follow the
/// particles during a solve.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Frames {
    /// Computed from the particles at every evaluation, their derivatives in the rows: one
    /// energy, minimised; right where the mesh turns fast (the cylinder). Each iteration
    /// costs 2.4x to 3.5x what a frozen one does (`docs/bench.md`, "Frames inside the rows").
    #[default]
    Linked,
    /// Frozen during each step and refreshed after it (the solver until issue 3): the
    /// cheaper iteration, for scenes that stay near flat (on the wall-based forms it lands
    /// within 0.04 mm of the linked answer); where frames turn fast the objective moves under
    /// the solver (the cylinder ends a metre off, not converged).
    Frozen,
}

/// Smallest [`Options::tolerance`] accepted, metres: a picometre. A step of a mesh metres
/// across cannot be resolved much below it in double precision (1e-16 of its size), so a
/// smaller tolerance is never met and a solve would run its whole budget.
pub const MIN_TOLERANCE: f64 = 1e-12;

/// Largest [`Options::tolerance`] accepted, metres: a tolerance beyond a metre (twice the
/// longest module) takes any step as converged.
pub const MAX_TOLERANCE: f64 = 1.0;

/// Options of a reconstruction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Which solver runs the passes.
    pub solver: Solver,
    /// Convergence tolerance on the Gauss-Newton step, metres.
    pub tolerance: f64,
    /// Iteration budget of each pass.
    pub max_iterations: usize,
    /// Which passes run.
    pub variant: Variant,
    /// How the bend rows' frames follow the particles.
    pub frames: Frames,
    /// Also compute the answer's softest vertex motion and how far the readings leave it
    /// undetermined ([`SoftMode`], in [`Residuals::softest_mode`]; full variant only, warned
    /// beyond [`SoftMode::WARN_MM`]). Off by default: it costs a factorisation and some tens
    /// of solves.
    pub softest_mode: bool,
    /// Gravity on the refinement's particles (`None`, the default: weightless, as the
    /// paper's model). Meant for a mesh whose weight its readings do not show (a sheet held
    /// level from one side sags while every band keeps the extension it was set to), but the
    /// model's stiffness against a load is not yet the rods': on such a sheet the
    /// reconstruction hangs far below the ground truth's (`docs/bench.md`, "Gravity"), and on
    /// a framed wall it changes nothing measurable. The refinement problem cannot be exported
    /// with it ([`Reconstructor::refinement_problem`]).
    pub gravity: Option<Gravity>,
}

/// Gravity in the refinement: the members' weight as constant forces on their particles (a
/// linear potential in the energy), held by the same stiffness the model already has (the
/// members' bending and turning, the lengths, the cylinders' coplanarity).
///
/// Each free span carries its two bands (`band_mass_per_metre` times its length, half on
/// each of its end particles), each guide `guide_mass` (half on each of its ends), each free
/// vertex `cylinder_mass`: the masses the ground-truth simulator gives the same parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gravity {
    /// Gravitational acceleration in the scene's frame, m/s^2.
    pub acceleration: [f64; 3],
    /// Mass of one band per metre, kg/m (FR4, 60 x 0.8 mm, 1 850 kg/m^3: 0.0888).
    pub band_mass_per_metre: f64,
    /// Mass of a vertex cylinder, kg (the paper gives none).
    pub cylinder_mass: f64,
    /// Mass of a guide with its electronics, kg (the paper gives none).
    pub guide_mass: f64,
}

impl Gravity {
    /// FR4 bands of 60 x 0.8 mm at 1 850 kg/m^3, per metre of one band.
    pub const FR4_BAND_MASS_PER_METRE: f64 = 0.06 * 0.0008 * 1850.0;

    /// The bands' own weight under `acceleration` (no cylinder or guide mass).
    pub fn bands_only(acceleration: [f64; 3]) -> Self {
        Gravity {
            acceleration,
            band_mass_per_metre: Self::FR4_BAND_MASS_PER_METRE,
            cylinder_mass: 0.0,
            guide_mass: 0.0,
        }
    }

    fn check(&self) -> Result<()> {
        let bad = |m: &str| Err(crate::Error::invalid("options gravity", m));
        if !self.acceleration.iter().all(|a| a.is_finite()) {
            return bad("the acceleration must be finite");
        }
        for (name, m) in [
            ("band_mass_per_metre", self.band_mass_per_metre),
            ("cylinder_mass", self.cylinder_mass),
            ("guide_mass", self.guide_mass),
        ] {
            if !(m.is_finite() && m >= 0.0) {
                return bad(&format!("{name} must be finite and >= 0, not {m}"));
            }
        }
        Ok(())
    }
}

impl Default for Options {
    fn default() -> Self {
        Options {
            solver: Solver::Fast,
            tolerance: 1e-6,
            max_iterations: 200,
            variant: Variant::Full,
            frames: Frames::Linked,
            softest_mode: false,
            gravity: None,
        }
    }
}

impl Options {
    /// Default options for a solver; the baseline gets a budget that suits its linear
    /// convergence.
    pub fn for_solver(solver: Solver) -> Self {
        Options {
            solver,
            max_iterations: match solver {
                Solver::Fast => 200,
                Solver::Dr => 200_000,
            },
            ..Default::default()
        }
    }

    /// Refuses options no solve can run with: a tolerance outside [`MIN_TOLERANCE`] to
    /// [`MAX_TOLERANCE`] (or not a number), a budget of no iterations, a gravity that is not
    /// finite or has a negative mass. [`Reconstructor::solve`] checks its options with it
    /// before anything else.
    pub fn check(&self) -> Result<()> {
        if !(MIN_TOLERANCE..=MAX_TOLERANCE).contains(&self.tolerance) {
            return Err(crate::Error::invalid(
                "options",
                format!(
                    "the tolerance must be {:e} to {MAX_TOLERANCE} m, not {}: below, no step of a \
                     room-sized mesh in double precision is that small; above, any step passes",
                    MIN_TOLERANCE,
                    crate::module::num(self.tolerance)
                ),
            ));
        }
        if self.max_iterations == 0 {
            return Err(crate::Error::invalid(
                "options",
                "the iteration budget must be at least one iteration",
            ));
        }
        if let Some(g) = &self.gravity {
            g.check()?;
        }
        Ok(())
    }
}

/// A reconstruction state for one scene: reuses the symbolic factorisations between frames
/// and warm-starts each frame from the previous result.
pub struct Reconstructor {
    scene: Scene,
    coarse_normal: NormalEquations,
    refine_normal: NormalEquations,
    previous: Option<(Variant, Vertices, Members)>,
    /// The stiff rows' multipliers (as residual shifts) at the end of the last refinement this
    /// reconstructor ran, for the next warm start; `None` after a reset or a warm start from
    /// a geometry given from outside.
    refine_shift: Option<Vec<f64>>,
    last_sensed: Vec<Option<Sensed>>,
    start_normals: Vec<Option<[f64; 3]>>,
    /// Called on the refinement problem after its rows are built and before it is solved:
    /// the inverse solve adds its surface rows and relaxes the data rows here. `None` for
    /// plain reconstruction.
    pub(crate) refine_hook: Option<RefineHook>,
    /// When set, the refinement pass writes its problem here instead of solving it.
    capture: Option<Option<ExportedProblem>>,
    /// The inputs and answer of the last solve that converged, returned again for a frame
    /// with the same inputs ([`Reconstructor::solve`]).
    last: Option<LastSolve>,
    /// This reconstructor's own number, unique in the process: a [`Checkpoint`] gives its
    /// last answer back only to the reconstructor that took it (another one of a scene with
    /// the same counts but other vertices or anchors must not return it).
    id: u64,
}

/// The next [`Reconstructor::id`].
static NEXT_RECONSTRUCTOR: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// What a converged solve was given and what it returned: a frame that gives the same
/// sensed states, the same weights (the same readings missing) and the same options has the
/// same answer, and a stream's frames mostly repeat (a person turns one module at a time;
/// the relay sweeps at some 60 frames a second, the 2 mm cells change far less often).
#[derive(Clone, Debug)]
struct LastSolve {
    sensed: Vec<Sensed>,
    weight: Vec<f64>,
    options: Options,
    geometry: Geometry,
}

/// What a [`Reconstructor`] carries from one frame to the next: the previous result it
/// warm-starts from, the stiff rows' multipliers of its last refinement, each module's last
/// sensed state (kept for a module whose reading goes missing), and the inputs and answer of
/// its last converged solve. Taken by [`Reconstructor::checkpoint`] and put back by
/// [`Reconstructor::restore`], so that a frame can be solved from the same state (with other
/// options, or for timing) as the next frame of the stream would be. The frame the
/// checkpoint was taken after, under the same options, is then not solved again but answered
/// from that last solve ([`Reconstructor::solve`]): time another frame, or other options.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// The [`Reconstructor`] that took it: only that one takes its last answer back.
    owner: u64,
    previous: Option<(Variant, Vertices, Members)>,
    refine_shift: Option<Vec<f64>>,
    last_sensed: Vec<Option<Sensed>>,
    last: Option<LastSolve>,
}

/// Edits a refinement problem before it is solved (see [`Reconstructor::refine_hook`]).
pub(crate) type RefineHook = Box<dyn FnMut(&mut Problem, &[MemberLayout]) + Send>;

impl Reconstructor {
    /// A reconstructor for `scene`.
    pub fn new(scene: Scene) -> Self {
        let start_normals = (0..scene.vertices.len())
            .map(|v| scene.topology().vertex_normal(v, &scene.vertices))
            .collect();
        Reconstructor {
            last_sensed: vec![None; scene.edge_count()],
            coarse_normal: NormalEquations::default(),
            refine_normal: NormalEquations::default(),
            previous: None,
            refine_shift: None,
            scene,
            start_normals,
            refine_hook: None,
            capture: None,
            last: None,
            id: NEXT_RECONSTRUCTOR.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        }
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Forgets the previous result: the next frame starts cold.
    pub fn reset(&mut self) {
        self.previous = None;
        self.refine_shift = None;
        self.last = None;
    }

    /// The state the next frame starts from (see [`Checkpoint`]).
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            owner: self.id,
            previous: self.previous.clone(),
            refine_shift: self.refine_shift.clone(),
            last_sensed: self.last_sensed.clone(),
            last: self.last.clone(),
        }
    }

    /// Puts back a state taken by [`Reconstructor::checkpoint`]: the next frame starts as it
    /// would have after the solve the checkpoint was taken after. Refused, and nothing
    /// changed, when the checkpoint belongs to a scene with other vertex, module or member
    /// point counts. A
    /// checkpoint taken by another reconstructor is a warm start only: its last answer is not
    /// returned for a repeated frame here.
    pub fn restore(&mut self, checkpoint: &Checkpoint) -> Result<()> {
        self.scene.validate()?;
        let (nv, ne) = (self.scene.vertices.len(), self.scene.edge_count());
        let p = &self.scene.module;
        let points = p.layout(p.span_min(), p.span_min()).point_count();
        let fits = checkpoint.last_sensed.len() == ne
            && checkpoint.previous.as_ref().is_none_or(|(_, v, m)| {
                v.len() == nv && m.len() == ne && m.iter().all(|pts| pts.len() == points)
            });
        if !fits {
            return Err(crate::Error::invalid(
                "checkpoint",
                format!(
                    "it belongs to another scene (this one has {nv} vertices and {ne} modules \
                     of {points} points)"
                ),
            ));
        }
        self.previous = checkpoint.previous.clone();
        self.refine_shift = checkpoint.refine_shift.clone();
        self.last_sensed = checkpoint.last_sensed.clone();
        self.last = if checkpoint.owner == self.id {
            checkpoint.last.clone()
        } else {
            None
        };
        Ok(())
    }

    /// Starts the next frame from a given geometry (e.g. one received from elsewhere) instead
    /// of the previous result. Refuses, leaving the reconstructor as it was, a geometry
    /// without this scene's layout (one vertex a scene vertex, one member an edge, each with
    /// the T-Module's point count: [`Geometry::check_layout`]) or with a coordinate that is
    /// not finite or beyond [`crate::scene::MAX_COORDINATE`]. Its anchors need not be at the
    /// scene's: a solve holds them there whatever it starts from.
    pub fn warm_start_from(&mut self, geometry: &Geometry, variant: Variant) -> Result<()> {
        geometry.check_layout(&self.scene)?;
        geometry.check_coordinates()?;
        self.previous = Some((variant, geometry.vertices.clone(), geometry.members.clone()));
        // The multipliers belong to this reconstructor's own last result, not to this one.
        self.refine_shift = None;
        self.last = None;
        Ok(())
    }

    /// The refinement problem that [`Reconstructor::solve`] with the full variant would solve
    /// for `frame`, at its start (after the coarse pass, or at the previous result when warm),
    /// written out for another solver. The reconstructor's state is left as it was.
    pub fn refinement_problem(
        &mut self,
        frame: &Frame,
        options: &Options,
    ) -> Result<ExportedProblem> {
        if options.gravity.is_some() {
            return Err(crate::Error::invalid(
                "options gravity",
                "the exported problem is a sum of squares (scipy's least_squares): it cannot \
                 hold gravity's linear potential",
            ));
        }
        let state = self.checkpoint();
        self.capture = Some(None);
        let solved = self.solve(
            frame,
            &Options {
                variant: Variant::Full,
                ..*options
            },
        );
        let captured = self.capture.take().flatten();
        self.restore(&state)?;
        solved?;
        captured.ok_or_else(|| crate::Error::Invalid {
            what: "frame".to_string(),
            message: "the scene has no refinement problem to export".to_string(),
        })
    }

    /// Reconstructs the geometry of one frame. Warm-starts from the previous frame's result
    /// when there is one for the same variant.
    ///
    /// A frame whose readings say what the last frame's said (the same sensed spans and
    /// turnings, the same modules without a reading) under the same options, after a solve
    /// that converged, is not solved again: that solve's geometry is returned, with
    /// `iterations` 0 and this call's `seconds`. A solve that did not converge is carried on
    /// by the next frame instead, so that a stream of repeated frames goes on converging.
    pub fn solve(&mut self, frame: &Frame, options: &Options) -> Result<Geometry> {
        let started = Instant::now();
        frame.check(&self.scene)?;
        options.check()?;
        let p = self.scene.module.clone();
        let mut warnings = Vec::new();
        // Per member: its sensed state (or a fallback) and its data weight.
        let mut sensed = Vec::with_capacity(self.scene.edge_count());
        let mut weight = Vec::with_capacity(self.scene.edge_count());
        let mut missing = 0;
        let mut out_of_range = OutOfRange::default();
        for (e, reading) in frame.edges.iter().enumerate() {
            match reading {
                Some(r) => {
                    let s = r.sensed(&p);
                    out_of_range.check(e, r, &s, &p);
                    self.last_sensed[e] = Some(s);
                    sensed.push(s);
                    weight.push(1.0);
                }
                None => {
                    missing += 1;
                    let s = self.last_sensed[e].unwrap_or_else(|| {
                        let [a, b] = self.scene.topology().edges()[e].vertices;
                        let chord = (v3(self.scene.vertices[b]) - v3(self.scene.vertices[a]))
                            .norm()
                            .clamp(p.min_length, p.max_length);
                        let span = (chord - p.fixed_length()) / 2.0;
                        Sensed {
                            spans: [span, span],
                            turning: None,
                        }
                    });
                    sensed.push(s);
                    weight.push(MISSING_WEIGHT);
                }
            }
        }
        out_of_range.warn(&mut warnings, frame.edges.len(), &p);
        if missing > 0 {
            warnings.push(format!(
                "{missing} of {} modules gave no reading: their last known length is kept as a weak prior",
                frame.edges.len()
            ));
        }
        // Plain reconstruction only: the inverse solve's hook and the exporter's capture change
        // what a solve does, so they neither reuse an answer nor leave one.
        let reusable = self.refine_hook.is_none() && self.capture.is_none();
        if reusable
            && let Some(last) = &self.last
            && last.options == *options
            && last.sensed == sensed
            && last.weight == weight
        {
            let mut geometry = last.geometry.clone();
            geometry.iterations = 0;
            geometry.seconds = started.elapsed().as_secs_f64();
            tracing::trace!("readings unchanged since the last converged solve: its answer kept");
            return Ok(geometry);
        }
        self.last = None;
        let layouts: Vec<MemberLayout> = sensed
            .iter()
            .map(|s| p.layout(s.spans[0], s.spans[1]))
            .collect();
        let limits = Limits {
            tolerance: options.tolerance,
            max_iterations: options.max_iterations,
        };
        let mut terms: Vec<String> = Vec::new();
        let mut iterations = 0;
        let warm = match &self.previous {
            Some((v, verts, members))
                if *v == options.variant
                    && verts.len() == self.scene.vertices.len()
                    && members.len() == layouts.len()
                    && members
                        .iter()
                        .zip(&layouts)
                        .all(|(m, l)| m.len() == l.point_count()) =>
            {
                Some((verts.clone(), members.clone()))
            }
            _ => None,
        };
        let (vertices, members, outcome, mut problem) = match (warm, options.variant) {
            (Some((verts, members)), Variant::Full) => {
                // Warm: the stiff rows' multipliers start from the last frame's (fast solver).
                let shift = match options.solver {
                    Solver::Fast => self.refine_shift.take().unwrap_or_default(),
                    Solver::Dr => Vec::new(),
                };
                let (prob, outcome) = self.refine(
                    &verts, &members, &sensed, &weight, &layouts, options, limits, shift,
                );
                iterations += outcome.iterations;
                let (v, m) = split(&prob, &layouts, self.scene.vertices.len());
                (v, m, outcome, prob)
            }
            (warm, variant) => {
                let start = match &warm {
                    Some((verts, _)) => verts.clone(),
                    None => self.start_positions(),
                };
                let (coarse, coarse_outcome) =
                    self.coarse(&start, &sensed, &weight, &layouts, options, limits);
                iterations += coarse_outcome.iterations;
                let verts: Vec<[f64; 3]> = coarse.x[..self.scene.vertices.len()].to_vec();
                let members = self.interpolate(&verts, &sensed, &layouts);
                if variant == Variant::Coarse {
                    terms.extend(coarse.term_names.iter().map(|s| s.to_string()));
                    (verts, members, coarse_outcome, coarse)
                } else {
                    // Its rows and frames are not needed beside the refinement's.
                    drop(coarse);
                    self.coarse_normal = NormalEquations::default();
                    let (prob, outcome) = self.refine(
                        &verts,
                        &members,
                        &sensed,
                        &weight,
                        &layouts,
                        options,
                        limits,
                        Vec::new(),
                    );
                    iterations += outcome.iterations;
                    let (v, m) = split(&prob, &layouts, self.scene.vertices.len());
                    (v, m, outcome, prob)
                }
            }
        };
        if terms.is_empty() {
            terms.extend(problem.term_names.iter().map(|s| s.to_string()));
        }
        let mut residuals = Residuals::default();
        for (name, (count, rms, max, energy)) in
            problem.term_names.iter().zip(problem.term_residuals())
        {
            residuals.terms.insert(
                name.to_string(),
                TermResidual {
                    count,
                    rms: finite(rms),
                    max: finite(max),
                    energy: finite(energy),
                },
            );
        }
        let mut worst = (0.0f64, 0usize);
        for (e, m) in members.iter().enumerate() {
            if weight[e] < 1.0 {
                continue;
            }
            let arc: f64 = m.windows(2).map(|w| (v3(w[1]) - v3(w[0])).norm()).sum();
            let err = (arc - sensed[e].length(&p)).abs();
            if err > worst.0 {
                worst = (err, e);
            }
        }
        residuals.max_length_error = finite(worst.0);
        if worst.0 > INCONSISTENT_LENGTH {
            warnings.push(format!(
                "lengths are not all met: the largest length error is {:.2} mm at edge {}",
                worst.0 * 1e3,
                worst.1
            ));
        }
        if !outcome.converged {
            warnings.push(if outcome.step.is_finite() {
                format!(
                    "not converged after {iterations} iterations: the last Gauss-Newton step was {:.3e} m",
                    outcome.step
                )
            } else {
                format!(
                    "not converged after {iterations} iterations: the normal equations did not \
                     factor at the last point, so there is no Gauss-Newton step to say how far off it is"
                )
            });
        }
        let all_finite = vertices
            .iter()
            .chain(members.iter().flatten())
            .all(|q| q.iter().all(|c| c.is_finite()));
        let (vertices, members) = if all_finite {
            (vertices, members)
        } else {
            // Never let a non-finite number out: fall back to the starting geometry.
            warnings.push(
                "the solve produced a non-finite position; the start geometry is returned".into(),
            );
            self.refine_shift = None;
            let v = self.start_positions();
            let m = self.interpolate(&v, &sensed, &layouts);
            (v, m)
        };
        if all_finite {
            // The model has no contact: a form that passes through itself is said to be one.
            let found = crate::overlap::overlaps_with_members(
                self.scene.topology(),
                &vertices,
                &members,
                self.scene.module.vertex_radius,
            );
            warnings.extend(found.warnings());
        }
        if options.softest_mode && all_finite {
            if options.variant == Variant::Full {
                residuals.softest_mode = self.softest_mode(&mut problem, &layouts, &sensed, frame);
                match &residuals.softest_mode {
                    Some(mode) => {
                        if let Some(w) = mode.warning() {
                            warnings.push(w);
                        }
                    }
                    None => warnings.push(
                        "the softest mode could not be computed (no free vertex, or the Hessian does not factor)"
                            .into(),
                    ),
                }
            } else {
                warnings.push("the softest mode is computed for the full variant only".into());
            }
        }
        self.previous = Some((options.variant, vertices.clone(), members.clone()));
        let geometry = Geometry {
            format: GEOMETRY_FORMAT.to_string(),
            vertices,
            members,
            converged: outcome.converged && all_finite,
            iterations,
            seconds: started.elapsed().as_secs_f64(),
            residuals,
            terms,
            warnings,
        };
        if geometry.converged && reusable {
            self.last = Some(LastSolve {
                sensed,
                weight,
                options: *options,
                geometry: geometry.clone(),
            });
        }
        Ok(geometry)
    }

    /// The softest vertex motion of a solved refinement problem and how much the readings
    /// see of it ([`SoftMode`]); the problem is left at its point.
    fn softest_mode(
        &mut self,
        problem: &mut Problem,
        layouts: &[MemberLayout],
        sensed: &[Sensed],
        frame: &Frame,
    ) -> Option<SoftMode> {
        let nv = self.scene.vertices.len();
        let soft = softest_vertex_motion(problem, &mut self.refine_normal)?;
        // The problem is evaluated (with Jacobian) at the answer.
        let shift = quantisation_shift(
            problem,
            layouts,
            sensed,
            frame,
            &self.scene.module,
            &soft.motion,
            soft.stiffness,
        );
        let norm = |m: &[f64; 3]| (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
        let (largest_vertex, largest) = soft.motion[..nv.min(soft.motion.len())]
            .iter()
            .enumerate()
            .map(|(v, m)| (v, norm(m)))
            .fold((0, 0.0f64), |a, b| if b.1 > a.1 { b } else { a });
        if !(largest > 0.0 && largest.is_finite() && soft.stiffness.is_finite()) {
            return None;
        }
        // The model's own readings of the answer moved by plus and minus 1 mm at the vertex
        // that moves most.
        let scale = 1e-3 / largest;
        let x0 = problem.x.clone();
        let mut read = |sign: f64| {
            for ((x, x0), m) in problem.x.iter_mut().zip(&x0).zip(&soft.motion) {
                for k in 0..3 {
                    x[k] = x0[k] + sign * scale * m[k];
                }
            }
            let (vertices, members) = split(problem, layouts, nv);
            crate::measure::measure_unchecked(&self.scene, &Geometry::of_shape(vertices, members))
                .ok()
        };
        let (plus, minus) = (read(1.0), read(-1.0));
        problem.x = x0;
        let (plus, minus) = (plus?, minus?);
        let mut change = 0.0f64;
        for (a, b) in plus.edges.iter().zip(&minus.edges) {
            let values = |r: &Option<Reading>| -> Vec<f64> {
                match r {
                    Some(Reading::Length { length }) => vec![*length],
                    Some(Reading::Bands { outer, inner }) => outer
                        .iter()
                        .chain(inner.iter().flatten())
                        .copied()
                        .collect(),
                    None => Vec::new(),
                }
            };
            for (x, y) in values(a).iter().zip(&values(b)) {
                change = change.max((x - y).abs());
            }
        }
        // Over 2 mm of motion at the largest vertex.
        let ratio = change / 2e-3;
        let undetermined_mm = (ratio > FIRST_ORDER_READING && ratio.is_finite())
            .then(|| LADDER_RESOLUTION / ratio * 1e3);
        Some(SoftMode {
            stiffness: soft.stiffness,
            energy_at_10mm: 0.5 * soft.stiffness * (1e-2 / largest).powi(2),
            largest_vertex,
            vertex_motion: soft.motion[..nv]
                .iter()
                .map(|m| m.map(|c| c / largest))
                .collect(),
            reading_change_ratio: if ratio.is_finite() { ratio } else { 0.0 },
            undetermined_mm,
            quantisation_mm: shift.map(|a| a * largest * 1e3).filter(|mm| mm.is_finite()),
            iterations: soft.iterations,
            converged: soft.converged,
        })
    }

    /// The scene's vertices, with free ones nudged along their normals when the scene has a
    /// bend prior (the paper's "bias the simulation" for meshes against a wall).
    fn start_positions(&self) -> Vec<[f64; 3]> {
        let sign = match self.scene.prior {
            Prior::None => return self.scene.vertices.clone(),
            Prior::Outward => 1.0,
            Prior::Inward => -1.0,
        };
        let nudge = 0.01 * self.scene.module.min_length;
        self.scene
            .vertices
            .iter()
            .enumerate()
            .map(
                |(v, x)| match (self.scene.is_anchor(v), self.start_normals[v]) {
                    (false, Some(n)) => [
                        x[0] + sign * nudge * n[0],
                        x[1] + sign * nudge * n[1],
                        x[2] + sign * nudge * n[2],
                    ],
                    _ => *x,
                },
            )
            .collect()
    }

    fn base_problem(&self, vertices: &[[f64; 3]]) -> Problem {
        let topo = self.scene.topology();
        let mut prob = Problem {
            vertex_count: vertices.len(),
            faces: topo.faces().to_vec(),
            vertex_faces: (0..vertices.len())
                .map(|v| topo.vertex_faces(v).to_vec())
                .collect(),
            ..Default::default()
        };
        for (v, x) in vertices.iter().enumerate() {
            // An anchor stays where the scene puts it, whatever geometry the solve starts
            // from (a warm start from elsewhere, a checkpoint of a moved scene).
            if self.scene.is_anchor(v) {
                prob.add_particle(self.scene.vertices[v], true);
            } else {
                prob.add_particle(*x, false);
            }
        }
        // Vertices without faces have no normal; seed the others from the start geometry so
        // the first refresh can keep them where a face degenerates.
        prob.vertex_normal = self
            .start_normals
            .iter()
            .map(|n| n.unwrap_or([0.0; 3]))
            .collect();
        prob
    }

    fn coarse(
        &mut self,
        start: &[[f64; 3]],
        sensed: &[Sensed],
        weight: &[f64],
        layouts: &[MemberLayout],
        options: &Options,
        limits: Limits,
    ) -> (Problem, Outcome) {
        let p = &self.scene.module;
        let mut prob = self.base_problem(start);
        // The frames are functions of the particles inside the rows (`solve/frames.rs`),
        // unless frozen frames were asked for.
        let linked = options.frames == Frames::Linked;
        prob.differentiate_frames = linked;
        let length = prob.term("length");
        let has_normals = self.start_normals.iter().any(|n| n.is_some());
        // Per member: (turn at start, turn at end, chord, chord weight, bend sensed).
        let mut ends: Vec<(f64, f64, f64, f64, bool)> = Vec::with_capacity(layouts.len());
        for (e, edge) in self.scene.topology().edges().iter().enumerate() {
            let [a, b] = edge.vertices;
            let s = &sensed[e];
            let layout = &layouts[e];
            let angles = layout.joint_angles(
                s.turning.map_or(0.0, |t| t[0]),
                s.turning.map_or(0.0, |t| t[1]),
            );
            let pts = layout.planar_points(&angles);
            let c = sub2(pts[pts.len() - 1], pts[0]);
            let chord = (c[0] * c[0] + c[1] * c[1]).sqrt();
            let w = weight[e] * p.axial_stiffness / layout.length().max(1e-9);
            let row = prob.add_row(length, w, &[a, b]);
            prob.goals.push(Goal::Distance { row, rest: chord });
            // The turn from the start tangent to the chord, and from the chord to the end
            // tangent, in the member's planar layout (positive: bulging toward the normal).
            let gamma = c[1].atan2(c[0]);
            ends.push((-gamma, gamma - heading(&pts), chord, w, s.turning.is_some()));
        }
        // Curvature bias: along each line of members through a vertex (two of its edges that
        // share no face), the chord polyline turns, about the vertex normal's axis, by the sum
        // of the two members' end turns. Unlike a row per member end against its vertex plane,
        // a turn at the vertex moves the vertex itself, so it acts from a flat start.
        if has_normals && ends.iter().any(|e| e.4) {
            let bias = prob.term("bias");
            let topo = self.scene.topology();
            for v in 0..topo.vertex_count() {
                if self.start_normals[v].is_none() || self.scene.is_anchor(v) {
                    continue;
                }
                let incident = topo.vertex_edges(v);
                for (i, &e1) in incident.iter().enumerate() {
                    for &e2 in &incident[i + 1..] {
                        let (f1, f2) = (topo.edges()[e1].faces, topo.edges()[e2].faces);
                        let share = f1.iter().flatten().any(|f| f2.contains(&Some(*f)));
                        let faced =
                            f1.iter().any(Option::is_some) && f2.iter().any(Option::is_some);
                        if share || !faced || !(ends[e1].4 && ends[e2].4) {
                            continue;
                        }
                        let a = topo.other_vertex(e1, v);
                        let b = topo.other_vertex(e2, v);
                        // e1 traversed toward v ends there; e2 traversed from v starts there.
                        let end1 = if topo.edges()[e1].vertices[1] == v {
                            ends[e1].1
                        } else {
                            ends[e1].0
                        };
                        let start2 = if topo.edges()[e2].vertices[0] == v {
                            ends[e2].0
                        } else {
                            ends[e2].1
                        };
                        let mean_chord = 0.5 * (ends[e1].2 + ends[e2].2);
                        let w =
                            BIAS_FACTOR * 0.5 * (ends[e1].3 + ends[e2].3) * mean_chord * mean_chord;
                        let member = prob.members.len();
                        prob.members.push(crate::solve::MemberFrame {
                            particles: vec![a, v, b],
                            vertices: [v, v],
                        });
                        // The line's in-surface turn at the vertex, held weakly: the cylinder is
                        // an axle, but with frames that follow the vertices a free in-surface
                        // turn lets the surface tilt a normal instead of bending the line.
                        let lateral = if linked { LATERAL_BIAS * w } else { 0.0 };
                        prob.add_bend(bias, [w, lateral], &[a, v, b], end1 + start2, member);
                    }
                }
            }
        }
        if !self.scene.anchors.is_empty() {
            prob.term("anchor");
        }
        let outcome = run(options.solver, &mut prob, &mut self.coarse_normal, limits);
        (prob, outcome)
    }

    /// Member polylines as planar arcs between the given vertex positions: with sensed bends,
    /// the sensed shape; without, a circular arc of the sensed length over the current chord,
    /// bulging the way the surface curves there (or the prior's way, or outward).
    fn interpolate(
        &self,
        vertices: &[[f64; 3]],
        sensed: &[Sensed],
        layouts: &[MemberLayout],
    ) -> Vec<Vec<[f64; 3]>> {
        let topo = self.scene.topology();
        let normals: Vec<Option<[f64; 3]>> = (0..vertices.len())
            .map(|v| topo.vertex_normal(v, vertices).or(self.start_normals[v]))
            .collect();
        topo.edges()
            .iter()
            .enumerate()
            .map(|(e, edge)| {
                let [a, b] = edge.vertices;
                let (xa, xb) = (v3(vertices[a]), v3(vertices[b]));
                let d = xb - xa;
                let chord = d.norm();
                let ex = if chord > 1e-12 { d / chord } else { V3::x() };
                let n =
                    normals[a].map(v3).unwrap_or_default() + normals[b].map(v3).unwrap_or_default();
                let mut ey = n - ex * n.dot(&ex);
                if ey.norm() < 1e-9 {
                    let helper = if ex.z.abs() < 0.9 { V3::z() } else { V3::x() };
                    ey = helper - ex * helper.dot(&ex);
                }
                let ey = ey.normalize();
                let layout = &layouts[e];
                let angles = match sensed[e].turning {
                    Some(t) => layout.joint_angles(t[0], t[1]),
                    None => {
                        let total = arc_turning(chord, layout.length());
                        let sign = self.bulge_sign(a, b, &normals, vertices);
                        layout.joint_angles(sign * total / 2.0, sign * total / 2.0)
                    }
                };
                let pts = layout.planar_points(&angles);
                let c = sub2(pts[pts.len() - 1], pts[0]);
                let clen = (c[0] * c[0] + c[1] * c[1]).sqrt().max(1e-12);
                let (cos, sin) = (c[0] / clen, c[1] / clen);
                let scale = if chord > 1e-12 { chord / clen } else { 1.0 };
                pts.iter()
                    .enumerate()
                    .map(|(k, q)| {
                        if k == 0 {
                            return vertices[a];
                        }
                        if k == pts.len() - 1 {
                            return vertices[b];
                        }
                        // Rotate the planar chord onto the x axis, then into 3D.
                        let x = (q[0] * cos + q[1] * sin) * scale;
                        let y = (-q[0] * sin + q[1] * cos) * scale;
                        let r = xa + ex * x + ey * y;
                        [r.x, r.y, r.z]
                    })
                    .collect()
            })
            .collect()
    }

    /// Which way a member without a sensed bend bulges: +1 toward the outer side, -1 inward.
    fn bulge_sign(&self, a: usize, b: usize, normals: &[Option<[f64; 3]>], x: &[[f64; 3]]) -> f64 {
        let d = v3(x[b]) - v3(x[a]);
        // A chord dipping below both vertex planes means the surface bulges outward there.
        let dip =
            normals[a].map_or(0.0, |n| v3(n).dot(&d)) - normals[b].map_or(0.0, |n| v3(n).dot(&d));
        if dip.abs() > 1e-6 * d.norm() {
            return if dip < 0.0 { 1.0 } else { -1.0 };
        }
        match self.scene.prior {
            Prior::Inward => -1.0,
            _ => 1.0,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn refine(
        &mut self,
        vertices: &[[f64; 3]],
        members: &[Vec<[f64; 3]>],
        sensed: &[Sensed],
        weight: &[f64],
        layouts: &[MemberLayout],
        options: &Options,
        limits: Limits,
        warm_shift: Vec<f64>,
    ) -> (Problem, Outcome) {
        let p = self.scene.module.clone();
        let topo = self.scene.topology().clone();
        let mut prob = self.base_problem(vertices);
        prob.differentiate_frames = options.frames == Frames::Linked;
        // A member read longer than its chord may start straight, at a saddle: it bows out.
        prob.leave_saddles = true;
        let length = prob.term("length");
        let mut attach: Vec<Vec<usize>> = vec![Vec::new(); vertices.len()];
        let mut members_particles: Vec<Vec<usize>> = Vec::with_capacity(topo.edges().len());
        for (e, edge) in topo.edges().iter().enumerate() {
            let [a, b] = edge.vertices;
            let layout = &layouts[e];
            let poly = &members[e];
            let mut parts = Vec::with_capacity(layout.point_count());
            parts.push(a);
            for q in &poly[1..poly.len() - 1] {
                parts.push(prob.add_particle(*q, false));
            }
            parts.push(b);
            attach[a].push(parts[1]);
            attach[b].push(parts[parts.len() - 2]);
            members_particles.push(parts.clone());
            // Lengths stiffer than CAP_RATIO times the member's bending stiffness at the scale
            // of its pieces go through the augmented-Lagrangian loop.
            let piece = layout
                .segments
                .iter()
                .filter(|s| matches!(s.0, SegmentKind::SpanA | SegmentKind::SpanB))
                .map(|s| s.1)
                .fold(f64::INFINITY, f64::min)
                .clamp(1e-4, 1.0);
            let cap = CAP_RATIO * p.bending_stiffness / piece.powi(3);
            for (k, &(kind, rest)) in layout.segments.iter().enumerate() {
                let rigid = matches!(kind, SegmentKind::Cylinder | SegmentKind::Guide);
                let w = if rigid {
                    RIGID_FACTOR * p.axial_stiffness / rest
                } else {
                    weight[e] * p.axial_stiffness / rest.max(1e-9)
                };
                let row = prob.add_row(length, w, &[parts[k], parts[k + 1]]);
                prob.row_cap[row] = cap;
                prob.goals.push(Goal::Distance { row, rest });
            }
            let member = prob.members.len();
            prob.members.push(crate::solve::MemberFrame {
                particles: parts.clone(),
                vertices: [a, b],
            });
            let (term, angles) = match sensed[e].turning {
                Some(t) => (prob.term("curvature"), layout.joint_angles(t[0], t[1])),
                None => (prob.term("bending"), vec![0.0; layout.segments.len() - 1]),
            };
            for j in 1..layout.segments.len() {
                let flexible = |s: &(SegmentKind, f64)| match s.0 {
                    SegmentKind::SpanA | SegmentKind::SpanB => s.1,
                    _ => 0.0,
                };
                let voronoi =
                    0.5 * (flexible(&layout.segments[j - 1]) + flexible(&layout.segments[j]));
                if voronoi <= 0.0 {
                    continue;
                }
                let w = p.bending_stiffness / voronoi;
                let tri = [parts[j - 1], parts[j], parts[j + 1]];
                prob.add_bend(term, [w, w * p.lateral_ratio], &tri, angles[j - 1], member);
            }
            // With inner sensors every member keeps its turning rows, so that the pattern
            // does not change between frames: a member with no turning known (a missing
            // reading and no earlier one) holds a straight span at the missing weight.
            if self.scene.sensors == Sensors::OuterInner {
                let turning = prob.term("turning");
                for span in [SegmentKind::SpanA, SegmentKind::SpanB] {
                    if let Some(t) = span_turning(&p, layout, &angles, span) {
                        let q = t.particles.map(|k| parts[k]);
                        let row = prob.add_row(turning, weight[e] * t.weight, &q);
                        prob.goals.push(Goal::Turning {
                            row,
                            rest: t.rest,
                            member,
                            delta: p.turning_transition,
                        });
                    }
                }
            }
        }
        if let Some(g) = &options.gravity {
            prob.loads =
                gravity_loads(g, layouts, &members_particles, vertices.len(), prob.x.len());
        }
        prob.max_step = 0.5
            * layouts
                .iter()
                .flat_map(|l| l.segments.iter().map(|s| s.1))
                .fold(f64::INFINITY, f64::min)
                .max(1e-4);
        let kc = p.coplanar_stiffness();
        // The cylinders' rigidity is a constraint too: the same cap as the lengths, at the
        // scale of the scene's shortest free piece.
        let cylinder_cap = layouts
            .iter()
            .flat_map(|l| l.segments.iter())
            .filter(|s| matches!(s.0, SegmentKind::SpanA | SegmentKind::SpanB))
            .map(|s| s.1)
            .fold(f64::INFINITY, f64::min)
            .clamp(1e-4, 1.0);
        let cylinder_cap = CAP_RATIO * p.bending_stiffness / cylinder_cap.powi(3);
        for (v, points) in attach.iter().enumerate() {
            if self.scene.is_anchor(v) {
                if let Some(n) = self.start_normals[v] {
                    let anchor = prob.term("anchor");
                    for &q in points {
                        let row = prob.add_row(anchor, kc, &[v, q]);
                        prob.row_cap[row] = cylinder_cap;
                        prob.goals.push(Goal::AnchorPlane { row, normal: n });
                    }
                }
                continue;
            }
            if points.len() < 3 {
                continue;
            }
            let coplanar = prob.term("coplanarity");
            let mut list = vec![v];
            list.extend_from_slice(points);
            let row = prob.add_row(coplanar, kc, &list);
            prob.row_cap[row] = cylinder_cap;
            for _ in 1..list.len() {
                let r = prob.add_row(coplanar, kc, &list);
                prob.row_cap[r] = cylinder_cap;
            }
            prob.goals.push(Goal::Coplanar {
                row,
                count: list.len(),
                vertex: v,
            });
        }
        if !self.scene.anchors.is_empty() {
            prob.term("anchor");
        }
        if let Some(hook) = self.refine_hook.as_mut() {
            hook(&mut prob, layouts);
        }
        if let Some(slot) = self.capture.as_mut() {
            *slot = Some(ExportedProblem::of(&prob));
            prob.refresh();
            prob.evaluate(false);
            let outcome = Outcome {
                converged: false,
                iterations: 0,
                step: f64::INFINITY,
                energy: 0.0,
            };
            return (prob, outcome);
        }
        prob.warm_shift = warm_shift;
        let outcome = run(options.solver, &mut prob, &mut self.refine_normal, limits);
        self.refine_shift = (options.solver == Solver::Fast
            && prob.final_shift.len() == prob.rows())
        .then(|| prob.final_shift.clone());
        (prob, outcome)
    }
}

/// The RMS amplitude, in units of `motion` (the softest motion, unit norm over the free
/// vertices), by which the readings' quantisation moves the answer along that motion, at first
/// order: with `H v = k v`, the answer's shift along `v` under a change `ds` of the readings is
/// `-(v . dg/ds) ds / k`, `g` the energy's gradient. Each data row `i` (a span piece's length,
/// a sensed bend's in-plane angle, a span's turning) contributes `w_i (J_i v) r_i'` times its
/// rest's derivative to `v . dg/ds` (Gauss-Newton: the Jacobian's own change with the rest left
/// out); the readings' errors are independent and uniform within a ladder cell, standard
/// deviation `LADDER_RESOLUTION / sqrt 12`. Members without a reading in the frame contribute
/// nothing. `None` when the stiffness is not positive or the sum is not finite.
fn quantisation_shift(
    problem: &Problem,
    layouts: &[MemberLayout],
    sensed: &[Sensed],
    frame: &Frame,
    p: &ModuleParams,
    motion: &[[f64; 3]],
    stiffness: f64,
) -> Option<f64> {
    if stiffness.is_nan() || stiffness <= 0.0 || stiffness.is_infinite() {
        return None;
    }
    let jv = |row: usize| -> f64 {
        let o = problem.row_offset[row];
        problem
            .particles_of(row)
            .iter()
            .enumerate()
            .map(|(a, &q)| {
                let (g, m) = (problem.jac[o + a], motion[q]);
                g[0] * m[0] + g[1] * m[1] + g[2] * m[2]
            })
            .sum()
    };
    // Each member's interior points: (member, position in its polyline).
    let mut owner = vec![None; problem.x.len()];
    for (e, m) in problem.members.iter().enumerate().take(layouts.len()) {
        let n = m.particles.len();
        for (pos, &q) in m
            .particles
            .iter()
            .enumerate()
            .take(n.saturating_sub(1))
            .skip(1)
        {
            owner[q] = Some((e, pos));
        }
    }
    // Per member: the pull on the motion per unit of its sensed spans and turnings.
    let mut pull = vec![[0.0f64; 4]; layouts.len()];
    let has_reading = |e: usize| frame.edges.get(e).is_some_and(Option::is_some);
    for g in &problem.goals {
        match *g {
            Goal::Distance { row, .. } => {
                let ps = problem.particles_of(row);
                let (e, k) = match (owner[ps[1]], owner[ps[0]]) {
                    (Some((e, pos)), _) => (e, pos - 1),
                    (None, Some((e, pos))) => (e, pos),
                    _ => continue,
                };
                if !has_reading(e) {
                    continue;
                }
                let segs = &layouts[e].segments;
                let side = match segs.get(k).map(|s| s.0) {
                    Some(SegmentKind::SpanA) => 0,
                    Some(SegmentKind::SpanB) => 1,
                    _ => continue,
                };
                let kind = segs[k].0;
                let pieces = segs.iter().filter(|s| s.0 == kind).count().max(1) as f64;
                pull[e][side] += problem.row_weight[row] * jv(row) / pieces;
            }
            Goal::Bend { row, member, .. } => {
                if member >= layouts.len() || !has_reading(member) {
                    continue;
                }
                if sensed[member].turning.is_none() {
                    continue;
                }
                let Some((_, j)) = owner[problem.particles_of(row)[1]] else {
                    continue;
                };
                let layout = &layouts[member];
                let (da, db) = (
                    layout.joint_angles(1.0, 0.0)[j - 1],
                    layout.joint_angles(0.0, 1.0)[j - 1],
                );
                let f = problem.row_weight[row] * jv(row);
                pull[member][2] += f * da;
                pull[member][3] += f * db;
            }
            Goal::Turning {
                row, member, delta, ..
            } => {
                if member >= layouts.len() || !has_reading(member) {
                    continue;
                }
                let Some((_, first)) = owner[problem.particles_of(row)[1]] else {
                    continue;
                };
                let side = match layouts[member].segments.get(first).map(|s| s.0) {
                    Some(SegmentKind::SpanA) => 2,
                    Some(SegmentKind::SpanB) => 3,
                    _ => continue,
                };
                // r = t sqrt(2 / (s + 1)) with r^2 = 2 delta^2 (s - 1): dr/dt from r.
                let r = problem.r[row];
                let s = 1.0 + r * r / (2.0 * delta * delta);
                let slope = 1.0 / (s * (2.0 / (s + 1.0)).sqrt());
                // The energy's curvature in t, as the assembled stiffness has it.
                pull[member][side] +=
                    problem.row_weight[row] * problem.row_curvature[row] * jv(row) * slope;
            }
            Goal::Coplanar { .. } | Goal::AnchorPlane { .. } => {}
        }
    }
    let sum: f64 = reading_pulls(&pull, frame, p)
        .iter()
        .flatten()
        .map(|c| c * c)
        .sum();
    let shift = sum.sqrt() * (LADDER_RESOLUTION / 12f64.sqrt()) / stiffness;
    shift.is_finite().then_some(shift)
}

/// Each reading value's pull on the motion (in the order of [`Reading::values`]), from its
/// member's pull per unit of sensed span and turning and how the sensed state follows the
/// reading ([`Reading::sensed`]).
fn reading_pulls(pull: &[[f64; 4]], frame: &Frame, p: &ModuleParams) -> Vec<Vec<f64>> {
    frame
        .edges
        .iter()
        .zip(pull)
        .map(|(reading, c)| match reading {
            Some(Reading::Length { .. }) => vec![0.5 * (c[0] + c[1])],
            Some(Reading::Bands { inner: None, .. }) => vec![c[0], c[1]],
            Some(Reading::Bands { inner: Some(_), .. }) => {
                let (sa, ta) = (0.5 * c[0], c[2] / p.band_spacing);
                let (sb, tb) = (0.5 * c[1], c[3] / p.band_spacing);
                // values(): outer a, outer b, inner a, inner b.
                vec![sa + ta, sb + tb, sa - ta, sb - tb]
            }
            None => Vec::new(),
        })
        .collect()
}

/// A span's turning row, as positions in its member's polyline (see [`span_turning`]).
struct SpanTurning {
    /// The rigid segment before the span (its two points), then the one after it.
    particles: [usize; 4],
    /// Rest turning: the sum of the joints' rest angles from the one segment to the other.
    rest: f64,
    /// Row weight: the buckling moment over the transition angle.
    weight: f64,
}

/// The constant forces gravity puts on the refinement's `particle_count` particles (the
/// first `vertex_count` the vertices): per member, each free span's two bands and each
/// guide's mass, half on each end of its piece; per vertex, its cylinder's mass ([`Gravity`]).
/// One entry per loaded particle.
fn gravity_loads(
    g: &Gravity,
    layouts: &[MemberLayout],
    members: &[Vec<usize>],
    vertex_count: usize,
    particle_count: usize,
) -> Vec<(usize, [f64; 3])> {
    let mut mass = vec![0.0; particle_count];
    for m in &mut mass[..vertex_count] {
        *m += g.cylinder_mass;
    }
    for (layout, parts) in layouts.iter().zip(members) {
        for (k, &(kind, length)) in layout.segments.iter().enumerate() {
            let m = match kind {
                SegmentKind::SpanA | SegmentKind::SpanB => 2.0 * g.band_mass_per_metre * length,
                SegmentKind::Guide => g.guide_mass,
                SegmentKind::Cylinder => 0.0,
            };
            mass[parts[k]] += 0.5 * m;
            mass[parts[k + 1]] += 0.5 * m;
        }
    }
    mass.into_iter()
        .enumerate()
        .filter(|&(_, m)| m > 0.0)
        .map(|(i, m)| (i, g.acceleration.map(|a| m * a)))
        .collect()
}

/// The turning row of one free span (`span`: [`SegmentKind::SpanA`] or `SpanB`) of a member
/// laid out as `layout` with joint rest angles `angles`: the span's two bands hold its turning
/// by their axial stiffness until the one in compression buckles, at the clamped Euler load
/// `4 pi^2 EI_band / L^2` (`EI_band` half the pair's bending stiffness, `L` the span's length),
/// a moment of that load times the band spacing; beyond it the turning changes at about that
/// moment. The row is that yield smoothed over [`ModuleParams::turning_transition`] (a
/// pseudo-Huber energy, `docs/bench.md`, "Span turning rows"). `None` when the
/// span has no rigid segment on either side, or the transition is zero (no turning rows).
fn span_turning(
    p: &ModuleParams,
    layout: &MemberLayout,
    angles: &[f64],
    span: SegmentKind,
) -> Option<SpanTurning> {
    let delta = p.turning_transition;
    if delta.is_nan() || delta <= 0.0 || delta.is_infinite() {
        return None;
    }
    let segs = &layout.segments;
    let first = segs.iter().position(|s| s.0 == span)?;
    let last = segs.iter().rposition(|s| s.0 == span)?;
    if first == 0 || last + 1 >= segs.len() {
        return None;
    }
    let rigid = |k: usize| matches!(segs[k].0, SegmentKind::Cylinder | SegmentKind::Guide);
    if !rigid(first - 1) || !rigid(last + 1) {
        return None;
    }
    let length: f64 = segs[first..=last].iter().map(|s| s.1).sum();
    // Joint j sits at point j, between segments j - 1 and j: from the rigid segment before
    // the span to the one after it, joints `first..=last + 1`.
    let rest: f64 = angles.get(first - 1..=last)?.iter().sum();
    let l = length.max(MIN_TURNING_SPAN);
    let moment =
        4.0 * std::f64::consts::PI.powi(2) * (0.5 * p.bending_stiffness) / (l * l) * p.band_spacing;
    Some(SpanTurning {
        particles: [first - 1, first, last + 1, last + 2],
        rest,
        weight: moment / delta,
    })
}

/// Shortest span length the turning row's buckling moment is computed at, metres: below it
/// (a span shorter than the module allows, from a bad reading) the moment is held there.
const MIN_TURNING_SPAN: f64 = 0.01;

/// Runs a solver, handling a problem with nothing free.
fn run(
    solver: Solver,
    prob: &mut Problem,
    normal: &mut NormalEquations,
    limits: Limits,
) -> Outcome {
    if prob.unknowns == 0 {
        prob.refresh();
        prob.evaluate(false);
        return Outcome {
            converged: true,
            iterations: 0,
            step: 0.0,
            energy: prob.energy(),
        };
    }
    solver.run(prob, normal, limits)
}

/// Splits a refined problem's particles back into vertices and member polylines.
fn split(
    prob: &Problem,
    layouts: &[MemberLayout],
    vertex_count: usize,
) -> (Vec<[f64; 3]>, Vec<Vec<[f64; 3]>>) {
    let vertices = prob.x[..vertex_count].to_vec();
    let members = prob
        .members
        .iter()
        .zip(layouts)
        .map(|(m, _)| m.particles.iter().map(|&i| prob.x[i]).collect())
        .collect();
    (vertices, members)
}

/// Reconstructs one frame cold: a convenience over [`Reconstructor`].
pub fn reconstruct(scene: &Scene, frame: &Frame, options: &Options) -> Result<Geometry> {
    scene.validate()?;
    Reconstructor::new(scene.clone()).solve(frame, options)
}

/// Total turning angle of a circular arc of length `arc` over a chord `chord`
/// (`chord / arc = sin(t/2) / (t/2)`), 0 when the chord is not shorter than the arc.
fn arc_turning(chord: f64, arc: f64) -> f64 {
    if !(chord > 0.0 && arc > 0.0) || chord >= arc {
        return 0.0;
    }
    let ratio = chord / arc;
    // sin(h)/h is decreasing on (0, pi): bisect for h = t/2.
    let (mut lo, mut hi) = (0.0f64, std::f64::consts::PI);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if mid.sin() / mid > ratio {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo + hi
}

fn heading(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    let d = sub2(pts[n - 1], pts[n - 2]);
    d[1].atan2(d[0])
}

fn sub2(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

fn finite(x: f64) -> f64 {
    if x.is_finite() { x } else { f64::MAX }
}

/// Readings a T-Module cannot give but a frame may hold (`Frame::check` refuses only the
/// physically impossible): a length outside the module's range, or a band extension outside
/// its travel. They are solved as read and flagged, summarised so that a frame read beyond
/// range everywhere gives a few lines, not one a module.
#[derive(Default)]
struct OutOfRange {
    /// `(edge, sensed length)` of the members whose length is outside the module's range.
    lengths: Vec<(usize, f64)>,
    /// `(edge, band, side, extension)` of the band extensions outside `0..travel`.
    bands: Vec<(usize, &'static str, &'static str, f64)>,
}

/// How far a band extension may lie outside the module's travel before it is flagged, metres:
/// half a ladder cell. The ladder reads the centre of the 2 mm cell a band is in, so a band at
/// its hard stop, extended the whole travel, is in the cell that starts there and reads half a
/// cell past it (the firmware's `cell_centre_um`; the rod truth's ladder reads 0.171 m for
/// 0.170 m): an honest reading, not one no T-Module gives. Anything farther is no cell centre
/// of a band within its travel.
const BAND_SLACK: f64 = 0.5 * LADDER_RESOLUTION + 1e-9;

/// How far a length may lie outside the module's range before it is flagged, metres: a
/// member's length is its rigid parts and its two spans, each the mean of two band readings,
/// so each span may read [`BAND_SLACK`] past its bound.
const LENGTH_SLACK: f64 = 2.0 * BAND_SLACK;

/// How many members a range warning names before it counts the rest.
const NAMED_MEMBERS: usize = 3;

impl OutOfRange {
    /// Notes what of edge `e`'s reading `r` (sensed as `s`) lies outside the module's range.
    fn check(&mut self, e: usize, r: &Reading, s: &Sensed, p: &ModuleParams) {
        let len = s.length(p);
        if len < p.min_length - LENGTH_SLACK || len > p.max_length + LENGTH_SLACK {
            self.lengths.push((e, len));
        }
        for (band, side, x) in r.band_extensions() {
            if x < -BAND_SLACK || x > p.travel() + BAND_SLACK {
                self.bands.push((e, band, side, x));
            }
        }
    }

    /// The warnings, one a kind: the first members named, the farthest named, the rest
    /// counted.
    fn warn(&self, warnings: &mut Vec<String>, modules: usize, p: &ModuleParams) {
        let rest = |n: usize| {
            if n > NAMED_MEMBERS {
                format!(" and {} more", n - NAMED_MEMBERS)
            } else {
                String::new()
            }
        };
        if !self.lengths.is_empty() {
            let named: Vec<String> = self
                .lengths
                .iter()
                .take(NAMED_MEMBERS)
                .map(|(e, len)| format!("edge {e} {len:.4} m"))
                .collect();
            warnings.push(format!(
                "{} of {modules} modules read a length outside the module range {}..{} m: {}{}",
                self.lengths.len(),
                p.min_length,
                p.max_length,
                named.join(", "),
                rest(self.lengths.len())
            ));
        }
        if !self.bands.is_empty() {
            let mut members: Vec<usize> = self.bands.iter().map(|b| b.0).collect();
            members.dedup();
            let named: Vec<String> = self
                .bands
                .iter()
                .take(NAMED_MEMBERS)
                .map(|(e, band, side, x)| format!("edge {e} {band} side {side} {x:.4} m"))
                .collect();
            let beyond = |x: f64| if x < 0.0 { -x } else { x - p.travel() };
            let farthest = self
                .bands
                .iter()
                .max_by(|a, b| beyond(a.3).total_cmp(&beyond(b.3)))
                .map(|(e, band, side, x)| {
                    format!("; the farthest edge {e}'s {band} band on side {side}, {x:.4} m")
                })
                .unwrap_or_default();
            warnings.push(format!(
                "{} band extensions of {} modules lie outside the module's travel 0..{:.4} m, \
                 which no T-Module reads (solved as read): {}{}{farthest}",
                self.bands.len(),
                members.len(),
                p.travel(),
                named.join(", "),
                rest(self.bands.len())
            ));
        }
    }
}
