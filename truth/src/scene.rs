//! Scenes (what a person builds and sets) and their equilibrium shapes.
//!
//! A [`TruthScene`] is the mesh topology in its starting (e.g. flat) configuration plus the
//! T-Module parameters; [`BandExtensions`] are the four band extensions a person sets on each
//! module. [`TruthSim`] turns them into a [`Model`] (one rigid body per vertex cylinder and per
//! guide, four rods per module) and solves it by continuation: the band lengths go from the
//! stress-free starting state to the set lengths in steps of at most `load_step`, each step
//! solved to equilibrium, as a person sculpts gradually.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::TruthError;
use crate::model::{Attach, Body, Model, orthonormalise, v3};
use crate::params::TruthModule;
use crate::solver::{SolveReport, SolverOptions};

/// The mesh a person builds: starting vertex positions, members, faces, anchors, module.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthScene {
    /// Vertex cylinder centres in the starting configuration, m.
    pub vertices: Vec<[f64; 3]>,
    /// T-Modules as `[a, b]` vertex indices.
    pub edges: Vec<[usize; 2]>,
    /// Quad faces `[a, b, c, d]`, counter-clockwise seen from the outer side.
    pub faces: Vec<[usize; 4]>,
    /// Anchored vertices (held in position and orientation).
    pub anchors: Vec<usize>,
    /// T-Module parameters.
    pub module: TruthModule,
    /// Vertex normals overriding the face-derived ones (needed for vertices on no face).
    #[serde(default)]
    pub normals: Option<Vec<[f64; 3]>>,
}

/// The four band extensions of one T-Module, m, each in `[0, travel]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BandExtensions {
    /// Outer band, side a.
    pub outer_a: f64,
    /// Inner band, side a.
    pub inner_a: f64,
    /// Outer band, side b.
    pub outer_b: f64,
    /// Inner band, side b.
    pub inner_b: f64,
}

impl BandExtensions {
    /// All four bands at extension `e`.
    pub fn uniform(e: f64) -> Self {
        Self {
            outer_a: e,
            inner_a: e,
            outer_b: e,
            inner_b: e,
        }
    }

    /// Both sides with outer extension `outer` and inner extension `inner`.
    pub fn symmetric(outer: f64, inner: f64) -> Self {
        Self {
            outer_a: outer,
            inner_a: inner,
            outer_b: outer,
            inner_b: inner,
        }
    }

    /// The extensions in band order outer_a, inner_a, outer_b, inner_b.
    pub fn as_array(&self) -> [f64; 4] {
        [self.outer_a, self.inner_a, self.outer_b, self.inner_b]
    }
}

/// Band names in band order.
pub const BAND_NAMES: [&str; 4] = ["outer_a", "inner_a", "outer_b", "inner_b"];

/// Physics and continuation settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhysicsOptions {
    /// Rod segments per band (at least 16).
    pub segments_per_band: usize,
    /// Gravitational acceleration, m/s^2 (`None`: no gravity). Bands weigh `rho w t` per metre.
    pub gravity: Option<[f64; 3]>,
    /// Mass of a vertex cylinder, kg, under gravity (0: bands only).
    pub cylinder_mass: f64,
    /// Mass of a guide with its electronics, kg, under gravity (0: bands only).
    pub guide_mass: f64,
    /// Force on every free vertex along its starting normal while the bands are set, N, released
    /// for the final solve: breaks the symmetry of bistable states (positive: outward).
    pub bias_force: f64,
    /// Largest change of any band length per continuation step, m.
    pub load_step: f64,
    /// Axial and shear stiffness multiplier while the lengths are set (then raised to 1 by
    /// factors of ten); 1 sets the lengths on the physical bands directly.
    pub soft_start: f64,
    /// Members may turn about the vertex cylinder's axle (the paper's metal bolt), so the angles
    /// between the members at a vertex are free (the quad net can shear); `false` clamps the
    /// bands rigidly to the cylinder.
    pub hinged_vertices: bool,
    /// Stopping rules of each equilibrium solve.
    pub solver: SolverOptions,
}

impl Default for PhysicsOptions {
    fn default() -> Self {
        Self {
            segments_per_band: 16,
            gravity: None,
            cylinder_mass: 0.0,
            guide_mass: 0.0,
            bias_force: 0.0,
            load_step: 0.01,
            soft_start: 1e-4,
            hinged_vertices: true,
            solver: SolverOptions::default(),
        }
    }
}

/// Position and orientation of a rigid body.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct VertexPose {
    /// Centre, m.
    pub centre: [f64; 3],
    /// Body axes in world coordinates: `axes[0]`, `axes[1]`, `axes[2]`; for a vertex cylinder
    /// `axes[2]` is the cylinder axis (the vertex normal); for a guide `axes[0]` runs from a to b
    /// and `axes[2]` is the guide normal (toward the outer band).
    pub axes: [[f64; 3]; 3],
}

/// The equilibrium shape and how well it was found.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthSolution {
    /// Vertex cylinders.
    pub vertices: Vec<VertexPose>,
    /// Guides, one per module.
    pub guides: Vec<VertexPose>,
    /// Band polylines per module (outer_a, inner_a, outer_b, inner_b), each from its cylinder
    /// clamp to its guide end.
    pub bands: Vec<[Vec<[f64; 3]>; 4]>,
    /// Member centrelines from vertex centre a to vertex centre b (midline of outer and inner
    /// bands, the guide axis, the cylinder radii).
    pub centrelines: Vec<Vec<[f64; 3]>>,
    /// Arc length of each centreline, m.
    pub member_lengths: Vec<f64>,
    /// Final potential energy, J.
    pub energy: f64,
    /// The final solve met its tolerances.
    pub converged: bool,
    /// Largest remaining force, N.
    pub residual_force: f64,
    /// Largest remaining torque, N m.
    pub residual_torque: f64,
    /// Newton iterations over all continuation steps.
    pub iterations: usize,
    /// Continuation steps taken.
    pub load_steps: usize,
}

/// Which sides of a grid are anchored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GridAnchors {
    /// Row 0 (largest y).
    pub top: bool,
    /// Last row.
    pub bottom: bool,
    /// Column 0.
    pub left: bool,
    /// Last column.
    pub right: bool,
}

/// A flat `rows x cols` quad grid in the xy plane (x along columns, y up, row 0 on top), outer
/// side +z, vertex spacing `spacing` (m). With `skip_anchored_edges`, members whose both vertices
/// are anchored are left out (they are part of the rigid frame).
pub fn grid_scene(
    rows: usize,
    cols: usize,
    spacing: f64,
    anchors: GridAnchors,
    skip_anchored_edges: bool,
    module: TruthModule,
) -> TruthScene {
    let id = |r: usize, c: usize| r * cols + c;
    let mut vertices = Vec::new();
    let mut anchored = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            vertices.push([c as f64 * spacing, (rows - 1 - r) as f64 * spacing, 0.0]);
            let a = (anchors.top && r == 0)
                || (anchors.bottom && r + 1 == rows)
                || (anchors.left && c == 0)
                || (anchors.right && c + 1 == cols);
            anchored.push(a);
        }
    }
    let mut edges = Vec::new();
    let mut push = |a: usize, b: usize, anchored: &[bool]| {
        if !(skip_anchored_edges && anchored[a] && anchored[b]) {
            edges.push([a, b]);
        }
    };
    for r in 0..rows {
        for c in 0..cols {
            if c + 1 < cols {
                push(id(r, c), id(r, c + 1), &anchored);
            }
            if r + 1 < rows {
                push(id(r, c), id(r + 1, c), &anchored);
            }
        }
    }
    let mut faces = Vec::new();
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols.saturating_sub(1) {
            faces.push([id(r + 1, c), id(r + 1, c + 1), id(r, c + 1), id(r, c)]);
        }
    }
    TruthScene {
        vertices,
        edges,
        faces,
        anchors: (0..rows * cols).filter(|&i| anchored[i]).collect(),
        module,
        normals: None,
    }
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Any unit vector perpendicular to `n`.
fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let t = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    (t - n * n.dot(&t)).normalize()
}

/// Unit vertex normals: the right-hand rule on each face loop (cross product of its diagonals),
/// summed over the faces at the vertex; `overrides` replaces them all when given.
fn vertex_normals(
    vertices: &[[f64; 3]],
    faces: &[[usize; 4]],
    overrides: Option<&[[f64; 3]]>,
) -> Result<Vec<Vector3<f64>>, TruthError> {
    let nv = vertices.len();
    let p = |i: usize| v3(vertices[i]);
    let mut acc = vec![Vector3::zeros(); nv];
    for face in faces {
        let n = (p(face[2]) - p(face[0])).cross(&(p(face[3]) - p(face[1])));
        if let Some(n) = n.try_normalize(1e-15) {
            for &v in face {
                acc[v] += n;
            }
        }
    }
    if let Some(over) = overrides {
        if over.len() != nv {
            return Err(TruthError::Scene(format!(
                "normals has {} entries for {nv} vertices",
                over.len()
            )));
        }
        for (i, n) in over.iter().enumerate() {
            if !finite3(n) {
                return Err(TruthError::Scene(format!("normal {i} is not finite")));
            }
            acc[i] = v3(*n);
        }
    }
    acc.iter()
        .enumerate()
        .map(|(i, n)| {
            n.try_normalize(1e-12).ok_or_else(|| {
                TruthError::Scene(format!(
                    "vertex {i} has no normal (it is on no face and no normal is given)"
                ))
            })
        })
        .collect()
}

/// Band extensions that sculpt `scene` toward the vertex positions `target` (same topology):
/// each member is taken as a circular arc through its spans, its chord from the target
/// positions and its turning angle from the target vertex normals (split equally between the
/// two spans, `e_outer - e_inner = d theta_side`). Extensions are clamped to `[0, travel]`. A
/// person's approximation of the shape, not an inverse solve: the equilibrium differs from
/// `target` where the shape is not reachable with clamped, anchored cylinders.
pub fn settings_for_shape(
    scene: &TruthScene,
    target: &[[f64; 3]],
) -> Result<Vec<BandExtensions>, TruthError> {
    if target.len() != scene.vertices.len() {
        return Err(TruthError::Scene(format!(
            "{} target positions for {} vertices",
            target.len(),
            scene.vertices.len()
        )));
    }
    if let Some(i) = target.iter().position(|v| !finite3(v)) {
        return Err(TruthError::Scene(format!(
            "target vertex {i} is not finite"
        )));
    }
    let normals = vertex_normals(target, &scene.faces, scene.normals.as_deref())?;
    let m = &scene.module;
    let (r, g, d) = (m.vertex_radius, m.guide_length, m.band_spacing);
    let travel = m.travel();
    let mut out = Vec::with_capacity(scene.edges.len());
    for (e, &[a, b]) in scene.edges.iter().enumerate() {
        if a >= target.len() || b >= target.len() {
            return Err(TruthError::Scene(format!(
                "edge {e} names a missing vertex"
            )));
        }
        let chord = v3(target[b]) - v3(target[a]);
        let len = chord.norm();
        if len <= 0.0 {
            return Err(TruthError::Scene(format!(
                "edge {e}: target vertices coincide"
            )));
        }
        let t = chord / len;
        let theta = ((normals[b] - normals[a]).dot(&t)).clamp(-1.0, 1.0).asin();
        let arc = if theta.abs() > 1e-9 {
            len * (theta / 2.0) / (theta / 2.0).sin()
        } else {
            len
        };
        let e_mean = (arc - 2.0 * r - g) / 2.0 - m.s_min();
        let half = d * (theta / 2.0) / 2.0;
        let clamp = |v: f64| v.clamp(0.0, travel);
        out.push(BandExtensions::symmetric(
            clamp(e_mean + half),
            clamp(e_mean - half),
        ));
    }
    Ok(out)
}

/// A simulator holding the model, so a scene can be re-set and re-solved from its last state.
#[derive(Clone, Debug)]
pub struct TruthSim {
    scene: TruthScene,
    opts: PhysicsOptions,
    model: Model,
    normals: Vec<Vector3<f64>>,
    guide_body0: usize,
}

impl TruthSim {
    /// Build the model of `scene` in its starting configuration (bands straight and stress-free).
    pub fn new(scene: &TruthScene, opts: &PhysicsOptions) -> Result<Self, TruthError> {
        let err = |m: String| Err(TruthError::Scene(m));
        let m = &scene.module;
        let nv = scene.vertices.len();
        for (name, v) in [
            ("vertex_radius", m.vertex_radius),
            ("guide_length", m.guide_length),
            ("band_spacing", m.band_spacing),
            ("band_width", m.band_width),
            ("band_thickness", m.band_thickness),
            ("youngs_modulus", m.material.youngs_modulus),
            ("shear_modulus", m.material.shear_modulus),
            (
                "transverse_shear_modulus",
                m.material.transverse_shear_modulus,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return err(format!("module.{name} = {v} must be finite and > 0"));
            }
        }
        if !(m.material.density.is_finite() && m.material.density >= 0.0) {
            return err("module.material.density must be finite and >= 0".into());
        }
        if !(m.s_min() > 0.0 && m.travel() > 0.0) {
            return err(format!(
                "module lengths: s_min = {} m and travel = {} m must be > 0",
                m.s_min(),
                m.travel()
            ));
        }
        if opts.segments_per_band < 16 {
            return err(format!(
                "segments_per_band = {} must be at least 16",
                opts.segments_per_band
            ));
        }
        if !(opts.load_step.is_finite() && opts.load_step > 0.0) {
            return err(format!("load_step = {} must be > 0", opts.load_step));
        }
        for (name, v) in [
            ("cylinder_mass", opts.cylinder_mass),
            ("guide_mass", opts.guide_mass),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return err(format!("{name} = {v} must be finite and >= 0"));
            }
        }
        if !opts.bias_force.is_finite() || !opts.gravity.is_none_or(|g| finite3(&g)) {
            return err("bias_force and gravity must be finite".into());
        }
        for (i, v) in scene.vertices.iter().enumerate() {
            if !finite3(v) {
                return err(format!("vertex {i} has a non-finite coordinate"));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for (e, &[a, b]) in scene.edges.iter().enumerate() {
            if a >= nv || b >= nv {
                return err(format!("edge {e} [{a}, {b}] names a vertex out of 0..{nv}"));
            }
            if a == b {
                return err(format!("edge {e} joins vertex {a} to itself"));
            }
            if !seen.insert((a.min(b), a.max(b))) {
                return err(format!("edge {e} [{a}, {b}] is a duplicate"));
            }
        }
        for (f, face) in scene.faces.iter().enumerate() {
            if let Some(&v) = face.iter().find(|&&v| v >= nv) {
                return err(format!("face {f} names vertex {v} out of 0..{nv}"));
            }
        }
        for &a in &scene.anchors {
            if a >= nv {
                return err(format!("anchor {a} is out of 0..{nv}"));
            }
        }
        let normals = vertex_normals(&scene.vertices, &scene.faces, scene.normals.as_deref())?;
        let p = |i: usize| v3(scene.vertices[i]);
        let mut model = Model::new();
        let mut anchored = vec![false; nv];
        for &a in &scene.anchors {
            anchored[a] = true;
        }
        for i in 0..nv {
            let n = normals[i];
            let x = perpendicular(&n);
            let rot = Matrix3::from_columns(&[x, n.cross(&x), n]);
            let mut b = Body::new(p(i), rot);
            b.fixed = anchored[i];
            b.mass = opts.cylinder_mass;
            model.add_body(b);
        }
        let guide_body0 = nv;
        let (r, g, d) = (m.vertex_radius, m.guide_length, m.band_spacing);
        let section = m.section();
        let nseg = opts.segments_per_band;
        for (e, &[a, b]) in scene.edges.iter().enumerate() {
            let dir = p(b) - p(a);
            let len = dir.norm();
            if len <= 2.0 * r + g + 1e-4 {
                return err(format!(
                    "edge {e} [{a}, {b}] is {len} m long, not longer than 2r + g = {} m",
                    2.0 * r + g
                ));
            }
            let ex = dir / len;
            let nz = normals[a] + normals[b];
            let nz = match (nz - ex * nz.dot(&ex)).try_normalize(1e-9) {
                Some(v) => v,
                None => {
                    return err(format!("edge {e} [{a}, {b}] runs along its vertex normals"));
                }
            };
            let grot = Matrix3::from_columns(&[ex, nz.cross(&ex), nz]);
            let mut gb = Body::new((p(a) + p(b)) * 0.5, grot);
            gb.mass = opts.guide_mass;
            let gi = model.add_body(gb);
            for (side, (v, toward)) in [(a, ex), (b, -ex)].into_iter().enumerate() {
                let n = normals[v];
                let u = match (toward - n * n.dot(&toward)).try_normalize(1e-9) {
                    Some(u) => u,
                    None => {
                        return err(format!(
                            "edge {e} [{a}, {b}] is parallel to the normal of vertex {v}"
                        ));
                    }
                };
                let vrot = model.bodies[v].rotation;
                for sign in [1.0, -1.0] {
                    let start = Attach {
                        body: v,
                        offset: vrot.transpose() * (u * r + n * (sign * d / 2.0)),
                        frame: vrot.transpose() * Matrix3::from_columns(&[n.cross(&u), n, u]),
                        hinge: opts.hinged_vertices,
                    };
                    let sx = if side == 0 { 1.0 } else { -1.0 };
                    let end = Attach {
                        body: gi,
                        offset: Vector3::new(-sx * g / 2.0, 0.0, sign * d / 2.0),
                        frame: Matrix3::from_columns(&[
                            Vector3::new(0.0, sx, 0.0),
                            Vector3::z(),
                            Vector3::new(sx, 0.0, 0.0),
                        ]),
                        hinge: false,
                    };
                    let l0 = (model.attach_point(&end) - model.attach_point(&start)).norm();
                    model.add_rod(start, Some(end), l0, section, nseg)?;
                }
            }
        }
        if let Some(gv) = opts.gravity {
            model.gravity = v3(gv);
        }
        Ok(Self {
            scene: scene.clone(),
            opts: *opts,
            model,
            normals,
            guide_body0,
        })
    }

    /// The underlying model (bodies: vertex cylinders, then guides; rods: four per module in
    /// band order).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Mutable access to the model, e.g. to move bodies or set an initial guess.
    pub fn model_mut(&mut self) -> &mut Model {
        &mut self.model
    }

    /// Starting vertex normals (the cylinder axes before any load).
    pub fn normals(&self) -> Vec<[f64; 3]> {
        self.normals.iter().map(|n| [n.x, n.y, n.z]).collect()
    }

    /// Set the band extensions and solve to equilibrium from the current state by continuation.
    pub fn set_extensions(
        &mut self,
        settings: &[BandExtensions],
    ) -> Result<TruthSolution, TruthError> {
        let m = self.scene.module;
        if settings.len() != self.scene.edges.len() {
            return Err(TruthError::Scene(format!(
                "{} band settings for {} modules",
                settings.len(),
                self.scene.edges.len()
            )));
        }
        let travel = m.travel();
        let mut target = Vec::with_capacity(4 * settings.len());
        for (module, s) in settings.iter().enumerate() {
            for (k, e) in s.as_array().into_iter().enumerate() {
                if !(e.is_finite() && (-1e-12..=travel + 1e-12).contains(&e)) {
                    return Err(TruthError::Extension {
                        module,
                        band: BAND_NAMES[k],
                        value: e,
                        travel,
                    });
                }
                target.push(m.s_min() + e);
            }
        }
        let start: Vec<f64> = self.model.rods.iter().map(|r| r.rest_length).collect();
        let max_change = start
            .iter()
            .zip(&target)
            .fold(0.0_f64, |a, (s, t)| a.max((t - s).abs()));
        let nv = self.scene.vertices.len();
        let set_bias = |model: &mut Model, on: bool, normals: &[Vector3<f64>], f: f64| {
            for (i, n) in normals.iter().enumerate().take(nv) {
                model.bodies[i].force = if on { n * f } else { Vector3::zeros() };
            }
        };
        let bias = self.opts.bias_force != 0.0;
        set_bias(&mut self.model, bias, &self.normals, self.opts.bias_force);
        // Phase 1: set the lengths with soft axial and shear stiffness; phase 2: stiffen the
        // bands to their physical EA and GA by factors of ten, each solved to equilibrium.
        let soft = self.opts.soft_start.clamp(1e-9, 1.0);
        self.model.stiffness_scale = soft;
        let mut t = 0.0_f64;
        let mut dt = (self.opts.load_step / max_change.max(1e-300)).min(1.0);
        let min_dt = dt / 64.0;
        let mut iterations = 0;
        let mut load_steps = 0;
        let mut last: Option<SolveReport> = None;
        while t < 1.0 {
            let t_next = (t + dt).min(1.0);
            let saved = self.model.clone();
            let rest: Vec<f64> = (0..start.len())
                .map(|k| start[k] + t_next * (target[k] - start[k]))
                .collect();
            self.model.predict_rest_lengths(&rest)?;
            let rep = self.model.solve(&self.opts.solver)?;
            iterations += rep.iterations;
            if rep.converged || dt <= min_dt {
                if !rep.converged {
                    tracing::warn!(t = t_next, "continuation step did not converge");
                }
                t = t_next;
                load_steps += 1;
                last = Some(rep);
            } else {
                self.model = saved;
                dt /= 2.0;
            }
        }
        let solver = self.opts.solver;
        let stages = stiffen(&mut self.model, soft, |model, scale, budget| {
            model.predict_stiffness_scale(scale)?;
            let mut opts = solver;
            if let Some(b) = budget {
                opts.max_iterations = opts.max_iterations.min(b);
            }
            model.solve(&opts)
        })?;
        iterations += stages.iterations;
        load_steps += stages.stages;
        if stages.last.is_some() {
            last = stages.last;
        }
        if bias || last.is_none() {
            set_bias(&mut self.model, false, &self.normals, 0.0);
            let rep = self.model.solve(&self.opts.solver)?;
            iterations += rep.iterations;
            last = Some(rep);
        }
        let rep = last.expect("at least one solve");
        let tol = self.opts.solver;
        let model = &mut self.model;
        let rep = continue_final(rep, &tol, &mut iterations, || model.solve(&tol))?;
        Ok(self.solution(&rep, iterations, load_steps))
    }

    fn solution(&self, rep: &SolveReport, iterations: usize, load_steps: usize) -> TruthSolution {
        let arr = |v: &Vector3<f64>| [v.x, v.y, v.z];
        let pose = |b: &Body| {
            let r = orthonormalise(&b.rotation);
            VertexPose {
                centre: arr(&b.position),
                axes: [
                    arr(&r.column(0).into_owned()),
                    arr(&r.column(1).into_owned()),
                    arr(&r.column(2).into_owned()),
                ],
            }
        };
        let md = &self.model;
        let nv = self.scene.vertices.len();
        let g = self.scene.module.guide_length;
        let mut bands = Vec::new();
        let mut centrelines = Vec::new();
        let mut member_lengths = Vec::new();
        for (e, &[a, b]) in self.scene.edges.iter().enumerate() {
            let rods = &md.rods[4 * e..4 * e + 4];
            bands.push([0, 1, 2, 3].map(|k| rods[k].nodes.iter().map(arr).collect::<Vec<_>>()));
            let mid = |o: &crate::model::Rod, i: &crate::model::Rod, k: usize| {
                (o.nodes[k] + i.nodes[k]) * 0.5
            };
            let n = rods[0].segments();
            let guide = &md.bodies[self.guide_body0 + e];
            let axis = guide.rotation.column(0).into_owned();
            let mut line = vec![md.bodies[a].position];
            line.extend((0..=n).map(|k| mid(&rods[0], &rods[1], k)));
            line.extend((1..=5).map(|k| guide.position + axis * (g * (k as f64 / 6.0 - 0.5))));
            line.extend((0..=n).rev().map(|k| mid(&rods[2], &rods[3], k)));
            line.push(md.bodies[b].position);
            member_lengths.push(line.windows(2).map(|w| (w[1] - w[0]).norm()).sum());
            centrelines.push(line.iter().map(arr).collect());
        }
        TruthSolution {
            vertices: md.bodies[..nv].iter().map(pose).collect(),
            guides: md.bodies[nv..].iter().map(pose).collect(),
            bands,
            centrelines,
            member_lengths,
            energy: rep.energy,
            converged: rep.converged,
            residual_force: rep.residual_force,
            residual_torque: rep.residual_torque,
            iterations,
            load_steps,
        }
    }
}

/// Continuations of a final equilibrium solve that ends at its iteration budget.
const FINAL_CONTINUATIONS: usize = 3;
/// A final solve is continued only when its residuals are within this factor of the
/// tolerances.
const CONTINUE_WITHIN: f64 = 100.0;

/// What the stiffness stages did: iterations over every attempt (split ones included), stages
/// kept, and the last kept stage's report (`None` when the start was already stiff).
struct Stiffened {
    iterations: usize,
    stages: usize,
    last: Option<SolveReport>,
}

/// Raise the axial and shear stiffness multiplier from `soft` to 1 by stages of at most a factor
/// of ten, each solved to equilibrium by `stage(model, scale)`. A stage that does not converge
/// is taken back (`model` restored to its state before it) and split at its geometric middle,
/// down to `MIN_STIFFNESS_FACTOR`, as a failed load step is halved; a stage at that factor is
/// kept converged or not. After a stage converges the factor is squared, back toward ten.
/// `stage` gets an iteration budget for a stage that could still be split
/// (`SPLITTABLE_STAGE_BUDGET`; `None`: the solver's own), which bounds what a failed attempt
/// costs.
///
/// A factor of ten at once can leave Newton crawling: the random framed grids of `docs/bench.md`
/// ("Random scenes") released 8 J of the soft state's stretch in their last stage, the residual
/// force still 0.5 N after 200 iterations; split, both halves converge.
fn stiffen<M: Clone>(
    model: &mut M,
    soft: f64,
    mut stage: impl FnMut(&mut M, f64, Option<usize>) -> Result<SolveReport, TruthError>,
) -> Result<Stiffened, TruthError> {
    let mut out = Stiffened {
        iterations: 0,
        stages: 0,
        last: None,
    };
    let mut k = soft;
    let mut factor = 10.0_f64;
    while k < 1.0 {
        let next = (k * factor).min(1.0);
        // What is tried: the last stage may be cut short at 1.
        let tried = next / k;
        let splittable = tried > MIN_STIFFNESS_FACTOR;
        let saved = model.clone();
        let rep = stage(model, next, splittable.then_some(SPLITTABLE_STAGE_BUDGET))?;
        out.iterations += rep.iterations;
        tracing::debug!(
            from = k,
            to = next,
            iterations = rep.iterations,
            converged = rep.converged,
            "stiffness stage"
        );
        if rep.converged || !splittable {
            if rep.converged {
                factor = (tried * tried).min(10.0);
            } else {
                tracing::warn!(scale = next, "stiffness stage did not converge");
                factor = tried;
            }
            k = next;
            out.stages += 1;
            out.last = Some(rep);
        } else {
            *model = saved;
            factor = tried.sqrt();
            tracing::debug!(from = k, to = next, factor, "stiffness stage split");
        }
    }
    Ok(out)
}

/// The smallest stiffness factor a failed stiffness stage is split down to (`10^(1/8)`: three
/// splits of a factor of ten).
const MIN_STIFFNESS_FACTOR: f64 = 1.34;

/// Most iterations a stiffness stage that could still be split is given (a stage at
/// [`MIN_STIFFNESS_FACTOR`] gets the solver's whole budget). On the bench's scenes a stage
/// that converges takes at most 99 iterations (the shelves), a split half up to 124 (the
/// cylinder's, now split further); the 10 224-module net's last stage ran the whole 200
/// (27 min) before it was split. That net's stages near full stiffness need about a hundred
/// iterations even over the smallest factor, so on it the smaller budget only trades one
/// failed attempt for several (`docs/truth.md`, "Measured").
const SPLITTABLE_STAGE_BUDGET: usize = 100;

/// Continues a final solve `rep` that ran out of iterations close to its tolerances, from
/// where it stopped, [`FINAL_CONTINUATIONS`] times at most and while each continuation still
/// lowers the energy; `solve` runs one more equilibrium solve from the current state, and its
/// iterations are added to `iterations`. The last stiffness stage can creep along a soft mode
/// (the cylinder's twist: 200 iterations to 2e-5 N against 1e-5, the residual shrinking 3 %
/// an iteration). A solve far from its tolerances (the saddle's 95 % state at 0.01 N, its
/// residual rising as the energy falls by 1e-11 J an iteration) is returned as it is.
fn continue_final(
    mut rep: SolveReport,
    tol: &SolverOptions,
    iterations: &mut usize,
    mut solve: impl FnMut() -> Result<SolveReport, TruthError>,
) -> Result<SolveReport, TruthError> {
    for _ in 0..FINAL_CONTINUATIONS {
        let near = rep.residual_force <= CONTINUE_WITHIN * tol.force_tolerance
            && rep.residual_torque <= CONTINUE_WITHIN * tol.torque_tolerance;
        if rep.converged || !near || rep.iterations < tol.max_iterations {
            break;
        }
        let before = rep.energy;
        let next = solve()?;
        *iterations += next.iterations;
        let lowered = next.energy < before;
        rep = next;
        if !lowered {
            break;
        }
    }
    Ok(rep)
}

/// Build `scene`, set `settings` (one per edge) and return the equilibrium shape.
pub fn simulate(
    scene: &TruthScene,
    settings: &[BandExtensions],
    opts: &PhysicsOptions,
) -> Result<TruthSolution, TruthError> {
    TruthSim::new(scene, opts)?.set_extensions(settings)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(converged: bool, iterations: usize, force: f64, energy: f64) -> SolveReport {
        SolveReport {
            converged,
            iterations,
            energy,
            residual_force: force,
            residual_torque: 0.0,
            energy_history: vec![energy],
        }
    }

    /// Every attempted stage of a mock model whose state is its stiffness scale: the scale it
    /// started from, the scale it was asked for, and whether it converged (`limit`: the largest
    /// factor a stage converges over).
    fn attempts(soft: f64, limit: f64) -> (f64, Stiffened, Vec<(f64, f64, bool)>) {
        let mut log = Vec::new();
        let mut scale = soft;
        let out = stiffen(&mut scale, soft, |at, to, _| {
            let converged = to / *at <= limit * (1.0 + 1e-12);
            log.push((*at, to, converged));
            *at = to;
            Ok(report(
                converged,
                if converged { 10 } else { 200 },
                0.0,
                0.0,
            ))
        })
        .expect("mock stages do not fail");
        (scale, out, log)
    }

    /// Stages that converge over a factor of ten are taken whole: soft to 1 in four.
    #[test]
    fn stiffness_rises_by_factors_of_ten_when_each_stage_converges() {
        let (scale, out, log) = attempts(1e-4, 10.0);
        assert_eq!(scale, 1.0);
        assert_eq!(log.len(), 4);
        assert!(
            log.iter()
                .all(|&(from, to, ok)| ok && (to / from - 10.0).abs() < 1e-9)
        );
        assert_eq!((out.stages, out.iterations), (4, 40));
    }

    /// A stage that does not converge is taken back and split: the model is restored before
    /// the next attempt, every kept stage converged over at most the limit, and the factor grows
    /// back after each success; the failed attempts' iterations are counted.
    #[test]
    fn a_stage_that_does_not_converge_is_taken_back_and_split() {
        let (scale, out, log) = attempts(1e-4, 3.2);
        assert_eq!(scale, 1.0);
        let mut kept = 1e-4;
        let mut failed = 0;
        for &(from, to, ok) in &log {
            assert!(
                (from - kept).abs() < 1e-15,
                "attempt from {from}, state {kept}"
            );
            if ok {
                kept = to;
            } else {
                failed += 1;
            }
        }
        assert!(failed > 0);
        assert_eq!(out.stages, log.len() - failed);
        assert_eq!(out.iterations, 10 * out.stages + 200 * failed);
        assert!(out.last.expect("stages ran").converged);
        // Split once from ten, every kept stage is a factor of sqrt(10) (the last may be cut).
        assert!(log.iter().filter(|a| a.2).all(|a| a.1 / a.0 <= 3.2));
    }

    /// A stage that converges over no factor is split three times, then kept unconverged at
    /// the smallest factor, and the stages go on to 1: bounded, and the last report says so.
    #[test]
    fn a_stage_that_never_converges_is_split_down_to_the_smallest_factor() {
        let (scale, out, log) = attempts(1e-4, 1.0);
        assert_eq!(scale, 1.0);
        assert!(!out.last.expect("stages ran").converged);
        // Three splits of the first stage, then every stage at the smallest factor.
        assert_eq!(log.iter().take(4).filter(|a| !a.2).count(), 4);
        let kept_factor = log[3].1 / log[3].0;
        assert!((kept_factor - 10f64.powf(0.125)).abs() < 1e-9);
        assert!(out.stages <= 32 && log.len() <= out.stages + 3);
    }

    /// Stages of a mock model that needs `needed(factor)` iterations to converge over a
    /// factor: the factor and the budget of every attempt, and what [`stiffen`] reports.
    fn budgeted(needed: impl Fn(f64) -> usize) -> (Stiffened, Vec<(f64, Option<usize>, bool)>) {
        let mut log = Vec::new();
        let mut scale = 1e-4;
        let out = stiffen(&mut scale, 1e-4, |at, to, budget| {
            let factor = to / *at;
            let (need, allowed) = (needed(factor), budget.unwrap_or(200));
            let converged = need <= allowed;
            log.push((factor, budget, converged));
            *at = to;
            Ok(report(converged, need.min(allowed), 0.0, 0.0))
        })
        .expect("mock stages do not fail");
        assert_eq!(scale, 1.0);
        (out, log)
    }

    /// A stage that could still be split is given `SPLITTABLE_STAGE_BUDGET` iterations, and
    /// one at the smallest factor the solver's whole budget: a stage that would crawl to
    /// convergence is split instead, and the last resort is not cut short.
    #[test]
    fn a_stage_that_could_be_split_gets_a_smaller_budget() {
        let min = MIN_STIFFNESS_FACTOR * (1.0 + 1e-12);
        // Factors of ten crawl (150 iterations), halves converge in 20: every factor of ten
        // is cut at the budget and split once.
        let (out, log) = budgeted(|f| if f > 4.0 { 150 } else { 20 });
        assert!(
            log.iter()
                .all(|&(f, budget, _)| f <= min || budget == Some(SPLITTABLE_STAGE_BUDGET))
        );
        assert!(log.iter().all(|&(f, _, ok)| ok == (f <= 4.0)));
        let failed = log.iter().filter(|a| !a.2).count();
        assert!(failed >= 4);
        assert_eq!(
            out.iterations,
            20 * out.stages + SPLITTABLE_STAGE_BUDGET * failed
        );
        // Every stage needs more than the smaller budget: split down to the smallest factor,
        // which gets the whole budget and converges there.
        let (out, log) = budgeted(|_| 150);
        assert!(out.last.expect("stages ran").converged);
        for &(f, budget, ok) in &log {
            assert_eq!(f <= min, budget.is_none(), "factor {f}, budget {budget:?}");
            assert_eq!(ok, budget.is_none());
        }
    }

    /// A solve that ran out of iterations near its tolerances is continued until it
    /// converges; its iterations are counted.
    #[test]
    fn a_creeping_final_solve_is_continued_to_convergence() {
        let tol = SolverOptions::default();
        let mut queue = vec![
            report(true, 28, 9e-6, 0.9),
            report(false, 200, 1.5e-5, 0.95),
        ];
        let mut iterations = 200;
        let rep = continue_final(
            report(false, 200, 2.1e-5, 1.0),
            &tol,
            &mut iterations,
            || Ok(queue.pop().expect("at most two continuations")),
        )
        .expect("solves");
        assert!(rep.converged);
        assert_eq!(iterations, 428);
        assert!(queue.is_empty());
    }

    /// Far from the tolerances, converged, stopped short of the budget, or no longer lowering
    /// the energy: no (further) continuation; at most `FINAL_CONTINUATIONS` in all.
    #[test]
    fn other_final_solves_are_returned_as_they_are() {
        let tol = SolverOptions::default();
        for start in [
            report(false, 200, 0.0135, 1.0),
            report(true, 200, 1e-6, 1.0),
            report(false, 57, 2e-5, 1.0),
        ] {
            let mut iterations = 0;
            let rep = continue_final(start.clone(), &tol, &mut iterations, || {
                panic!("not continued: {start:?}")
            })
            .expect("solves");
            assert_eq!(rep, start);
        }
        let mut calls = 0;
        let mut iterations = 0;
        let rep = continue_final(report(false, 200, 2e-5, 1.0), &tol, &mut iterations, || {
            calls += 1;
            Ok(report(false, 200, 2e-5, 1.0))
        })
        .expect("solves");
        assert_eq!(calls, 1, "the energy did not fall: stop");
        assert!(!rep.converged);
        let mut energy = 1.0;
        let mut calls = 0;
        continue_final(report(false, 200, 2e-5, 1.0), &tol, &mut iterations, || {
            calls += 1;
            energy *= 0.5;
            Ok(report(false, 200, 2e-5, energy))
        })
        .expect("solves");
        assert_eq!(calls, FINAL_CONTINUATIONS);
    }
}
