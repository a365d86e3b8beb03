//! Geometry to target lengths: the band extensions that make a mesh take a designed shape.
//!
//! Given a scene (topology, anchors, T-Module parameters) and a target triangle mesh (a CAD
//! export), [`inverse`] finds a frame of band readings whose reconstruction lies on the target,
//! and the geometry that reconstruction predicts. It alternates two solves on the same forward
//! model that [`crate::reconstruct`] uses, from the scene's start layout lifted onto the
//! target along its start normals (the first readings are that layout's):
//!
//! 1. *Fit*: the refinement problem of the current readings, warm-started from the current
//!    shape, with the free spans' length rows relaxed to a weak prior (the previous lengths,
//!    a proximal term), and three kinds of rows added: every particle's distance to its
//!    closest point on the target (`n . (p - q)`, `q` recomputed before each solve from a
//!    bounding-volume hierarchy), each free vertex's tangential offset from its start
//!    projection (the spread term: vertices keep their share of the surface instead of
//!    sliding to one side), and, for spans the module cannot lengthen or shorten further,
//!    their length rows kept at full stiffness at the bound.
//! 2. *Measure and clamp*: [`crate::measure`] gives the fitted shape's band extensions
//!    (unchecked: the fit may ask for more than the modules reach); each side's extension is
//!    clamped to the module's travel (the hard length bound) and its band differential to
//!    what the clamped extension allows.
//! 3. *Predict*: [`crate::Reconstructor::solve`] of that frame, warm-started from the fit,
//!    gives the equilibrium the mesh takes: the prediction. Its deviation from the target is
//!    measured, and the next fit starts from it.
//!
//! The loop keeps the best prediction (smallest RMS deviation) and stops when the deviation no
//! longer drops, or as soon as it is within [`InverseOptions::good_enough`]. The frame and
//! geometry it returns are a reading and its reconstruction: the geometry is
//! `reconstruct(frame)`'s equilibrium, not the fit. The report says how far it is
//! from the target, which members are at their limits, which bends are tighter than the
//! module allows, which anchors are off the surface, and whether a cold reconstruction of the
//! frame lands on the same shape.

mod closest;
mod report;
pub mod target;

use std::sync::{Arc, Mutex};
use std::time::Instant;

pub use closest::{Bvh, Closest};
pub use report::{
    AnchorDistance, Deviation, INVERSE_REPORT_FORMAT, InverseReport, LimitHit, MemberDeviation,
    PhaseTiming, RoundTrip, TightBend, Timing,
};
pub use target::{MeshFormat, TargetMesh};

use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::geometry::Geometry;
use crate::measure::{displaced, measure_unchecked};
use crate::module::{MemberLayout, SegmentKind};
use crate::reconstruct::{Options, Reconstructor, Variant};
use crate::scene::Scene;
use crate::sensing::Reading;
use crate::solve::{Goal, Problem};
use crate::surface::{SceneNet, Surface};
use target::{cross, norm, sub};

/// The guide's smallest bend radius of a band, metres: a span turning faster than
/// `1 / MIN_BEND_RADIUS` radians per metre of arc is flagged.
pub const MIN_BEND_RADIUS: f64 = 0.05;

/// A cold reconstruction of the final frame within this RMS of the warm prediction counts as
/// the same equilibrium, metres.
pub const COLD_AGREEMENT: f64 = 1e-3;

/// Options of an inverse solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InverseOptions {
    /// Weight of each particle's distance-to-target row in the fit, N/m.
    pub surface_weight: f64,
    /// Weight of each free vertex's tangential offset from its start projection, N/m.
    pub spread_weight: f64,
    /// Factor on the free spans' length stiffness in the fit (a weak proximal prior on the
    /// previous lengths; 1 keeps them as stiff as the module).
    pub length_prior: f64,
    /// Fit solves (each re-projecting onto the target) before each prediction.
    pub fit_passes: usize,
    /// Largest number of fit-and-predict rounds.
    pub max_rounds: usize,
    /// Reading corrections per round: the aim (the fit's readings) plus the difference
    /// between the aim and what the prediction reads, predicted again.
    pub corrections: usize,
    /// A round must cut the RMS deviation by this fraction for the loop to go on.
    pub min_improvement: f64,
    /// The loop stops as soon as a prediction's RMS deviation is at most this, metres: the
    /// band ladders are read in 2 mm cells, so a shape met to a quarter of a cell is
    /// already closer than setting the bands can hold (0 runs every round).
    pub good_enough: f64,
    /// Whether the first fit starts from the scene lifted onto the target (each free vertex
    /// and member point moved along its start normal to the target) rather than from the
    /// scene start: the fit then only has to settle the shape, not carry it there.
    pub lift_start: bool,
    /// The target must come this close to at least one anchor, metres (`None`: the module's
    /// `max_length`).
    pub max_anchor_distance: Option<f64>,
    /// Anchors farther than this from the target are reported, metres.
    pub anchor_tolerance: f64,
    /// Whether to reconstruct the final frame cold from the scene start too, and report how
    /// far that lands from the prediction.
    pub check_cold: bool,
    /// Options of the prediction (and the cold check).
    pub reconstruct: Options,
    /// Options of each fit solve.
    pub fit: Options,
}

impl Default for InverseOptions {
    fn default() -> Self {
        InverseOptions {
            surface_weight: 1e5,
            spread_weight: 1e3,
            length_prior: 1e-3,
            fit_passes: 2,
            max_rounds: 8,
            corrections: 12,
            min_improvement: 0.01,
            good_enough: 5e-4,
            lift_start: true,
            max_anchor_distance: None,
            anchor_tolerance: 1e-3,
            check_cold: true,
            reconstruct: Options::default(),
            fit: Options {
                tolerance: 1e-5,
                max_iterations: 60,
                ..Options::default()
            },
        }
    }
}

/// The result of an inverse solve.
#[derive(Clone, Debug)]
pub struct Inverse {
    /// The band extensions to set: one reading per scene edge, inside the module's range.
    pub frame: Frame,
    /// The predicted geometry: the reconstruction of `frame`.
    pub geometry: Geometry,
    /// Deviations, limits, tight bends, anchors off the surface, timing.
    pub report: InverseReport,
}

/// Solves for the band extensions that put `scene`'s mesh on `target`.
///
/// Errors: a scene without faces (the fit needs vertex normals), a target no anchor comes
/// within [`InverseOptions::max_anchor_distance`] of, bad options.
pub fn inverse(scene: &Scene, target: &TargetMesh, options: &InverseOptions) -> Result<Inverse> {
    let started = Instant::now();
    scene.validate()?;
    check_options(options)?;
    if scene.topology().faces().is_empty() {
        return Err(Error::invalid(
            "inverse",
            "the scene has no faces: the fit needs vertex normals to tell the outer band from the inner",
        ));
    }
    let bvh = Arc::new(Bvh::new(target));
    let p = &scene.module;
    let mut anchors_off = Vec::new();
    let mut nearest: Option<(f64, usize)> = None;
    // Each anchor's closest point on the target, in `scene.anchors` order: its distance here,
    // the target's turn at it in `anchor_slope_warning`.
    let anchor_closest: Vec<Closest> = scene
        .anchors
        .iter()
        .map(|&a| bvh.closest(scene.vertices[a]))
        .collect();
    for (&a, c) in scene.anchors.iter().zip(&anchor_closest) {
        let d = c.distance;
        if nearest.is_none_or(|(best, _)| d < best) {
            nearest = Some((d, a));
        }
        if d > options.anchor_tolerance {
            anchors_off.push(AnchorDistance {
                vertex: a,
                distance: d,
            });
        }
    }
    let reach = options.max_anchor_distance.unwrap_or(p.max_length);
    if let Some((d, a)) = nearest
        && d > reach
    {
        return Err(Error::invalid(
            "target",
            format!(
                "is {d:.3} m from the nearest anchor (vertex {a}), more than {reach} m: it is not placed on the mesh's frame (check its units and position)"
            ),
        ));
    }
    let start_projection: Arc<Vec<[f64; 3]>> = Arc::new(
        scene
            .vertices
            .iter()
            .map(|&x| bvh.closest(x).point)
            .collect(),
    );
    let free: Arc<Vec<bool>> = Arc::new(
        (0..scene.vertices.len())
            .map(|v| !scene.is_anchor(v))
            .collect(),
    );
    let mut warnings: Vec<String> = target
        .notes
        .iter()
        .map(|n| format!("target: {n}"))
        .collect();
    warnings.extend(placement_warnings(scene, target, &anchors_off));
    warnings.extend(anchor_slope_warning(
        scene,
        &anchor_closest,
        options.anchor_tolerance,
    ));
    let mut timing = Timing::default();
    let fit_closest = Arc::new(Mutex::new(PhaseTiming::default()));
    let mut current = displaced(scene, |_| 0.0)?;
    if options.lift_start {
        lift(scene, &bvh, &mut current);
    }
    let (mut frame, _, mut hard) = clamp(scene, &measure_unchecked(scene, &current)?);
    let mut fitter = Reconstructor::new(scene.clone());
    let mut predictor = Reconstructor::new(scene.clone());
    let mut best: Option<(f64, Frame, Geometry, Vec<LimitHit>)> = None;
    let mut rounds = 0;
    for _ in 0..options.max_rounds {
        rounds += 1;
        let mut fit = current.clone();
        let mut hits = Vec::new();
        for _ in 0..options.fit_passes {
            fitter.refine_hook = Some(fit_hook(
                bvh.clone(),
                start_projection.clone(),
                free.clone(),
                hard.clone(),
                fit_closest.clone(),
                options,
            ));
            fitter.warm_start_from(&fit, Variant::Full)?;
            fit = timed(&mut timing.fit, || fitter.solve(&frame, &options.fit))?;
            timing.fit.iterations += fit.iterations;
            tracing::debug!(
                iterations = fit.iterations,
                converged = fit.converged,
                seconds = started.elapsed().as_secs_f64(),
                "inverse fit"
            );
            let (f, h, hd) = timed(&mut timing.measure, || {
                measure_unchecked(scene, &fit).map(|m| clamp(scene, &m))
            })?;
            frame = f;
            hits = h;
            hard = hd;
        }
        // The clamped readings of the fit are the aim; the prediction relaxes away from the
        // fit, so the readings are corrected by what the prediction reads against the aim.
        let aim = frame.clone();
        predictor.warm_start_from(&fit, Variant::Full)?;
        let (mut predicted, mut dev) = predict(
            &mut predictor,
            &frame,
            options,
            &bvh,
            &mut timing,
            started,
            "first",
        )?;
        let round_start = best.as_ref().map_or(f64::INFINITY, |b| b.0);
        for c in 0..=options.corrections {
            if best.as_ref().is_none_or(|b| dev.rms < b.0) {
                best = Some((dev.rms, frame.clone(), predicted.clone(), hits.clone()));
            }
            // Close enough, or a round whose first prediction lost to an earlier one (it
            // left the earlier prediction's basin: corrections from it cost a prediction
            // each and have not been seen to win back).
            if c == options.corrections || dev.rms <= options.good_enough || dev.rms >= round_start
            {
                break;
            }
            let (corrected, h, hd) = timed(&mut timing.measure, || {
                measure_unchecked(scene, &predicted)
                    .map(|got| clamp(scene, &correct(&frame, &aim, &got)))
            })?;
            let (next, next_dev) = predict(
                &mut predictor,
                &corrected,
                options,
                &bvh,
                &mut timing,
                started,
                "correction",
            )?;
            let better = next_dev.rms < dev.rms * (1.0 - options.min_improvement);
            frame = corrected;
            hits = h;
            hard = hd;
            predicted = next;
            dev = next_dev;
            if !better {
                if best.as_ref().is_none_or(|b| dev.rms < b.0) {
                    best = Some((dev.rms, frame.clone(), predicted.clone(), hits.clone()));
                }
                break;
            }
        }
        tracing::debug!(
            round = rounds,
            rms = dev.rms,
            max = dev.max,
            "inverse round"
        );
        let round_best = best.as_ref().map_or(f64::INFINITY, |b| b.0);
        if let Some(b) = &best {
            current = b.2.clone();
            frame = b.1.clone();
        }
        if round_best.is_nan()
            || round_best <= options.good_enough
            || round_best >= round_start * (1.0 - options.min_improvement)
        {
            break;
        }
    }
    let Some((_, frame, geometry, at_limits)) = best else {
        return Err(Error::invalid(
            "inverse options",
            "max_rounds must be at least 1",
        ));
    };
    // Said of the geometry returned, once the round trip below has chosen it.
    let warm_converged = geometry.converged;
    let mut geometry = geometry;
    let round_trip = if options.check_cold {
        let cold = timed(&mut timing.cold, || {
            crate::reconstruct(scene, &frame, &options.reconstruct)
        })?;
        timing.cold.iterations += cold.iterations;
        let (rms, max) = point_distance(&cold, &geometry);
        let (cold_converged, cold_iterations) = (cold.converged, cold.iterations);
        let warm = deviation(&bvh, &geometry);
        let mut from_cold = false;
        if rms > COLD_AGREEMENT && cold.converged {
            // Two equilibria for one frame: `reconstruct` from the scene start gives the cold
            // one, so that is the prediction a studio will see.
            warnings.push(format!(
                "the frame has another equilibrium: a cold reconstruction lands {:.1} mm RMS from the warm prediction; the geometry is the cold one",
                rms * 1e3
            ));
            geometry = cold;
            from_cold = true;
        }
        if !cold_converged {
            warnings.push(format!(
                "the cold reconstruction of the frame did not converge in {} iterations: it stopped {:.1} mm RMS from the warm prediction",
                cold_iterations,
                rms * 1e3
            ));
        }
        Some(RoundTrip {
            rms,
            max,
            from_cold,
            converged: cold_converged,
            warm,
        })
    } else {
        None
    };
    if !geometry.converged {
        warnings.push("the prediction did not converge: see the geometry's warnings".into());
    } else if !warm_converged {
        warnings.push(
            "the warm prediction did not converge; the geometry is the cold reconstruction, which did"
                .into(),
        );
    }
    warnings.extend(uncovered_warning(
        scene,
        target,
        &bvh,
        &geometry,
        options.anchor_tolerance,
    ));
    // A prediction that does not meet its own frame's lengths (a compromise between lengths
    // no shape through the anchors meets) is said to be one: its distance from the target is
    // that of a shape the modules do not take.
    warnings.extend(
        geometry
            .warnings
            .iter()
            .filter(|w| w.starts_with("lengths are not all met"))
            .map(|w| format!("the prediction: {w}")),
    );
    // A prediction no built mesh can take (the model has no contact) is said to be one.
    warnings.extend(
        crate::overlap::overlaps_with_members(
            scene.topology(),
            &geometry.vertices,
            &geometry.members,
            p.vertex_radius,
        )
        .warnings()
        .into_iter()
        .map(|w| format!("the prediction: {w}")),
    );
    let report = report::build(
        scene,
        &bvh,
        &frame,
        &geometry,
        at_limits,
        anchors_off,
        round_trip,
        rounds,
        warnings,
        started.elapsed().as_secs_f64(),
        Timing {
            fit_closest: *fit_closest.lock().unwrap_or_else(|e| e.into_inner()),
            ..timing
        },
    );
    Ok(Inverse {
        frame,
        geometry,
        report,
    })
}

/// Maps a geometry mirrored from another mesh (another topology or size, e.g. a remote
/// studio's) onto `scene`: the source's member splines and Coons patches are tessellated into
/// a target mesh and [`inverse`] runs on it. The source geometry must be in `scene`'s frame of
/// reference (place it first).
pub fn retarget(
    scene: &Scene,
    source_scene: &Scene,
    source_geometry: &Geometry,
    options: &InverseOptions,
) -> Result<Inverse> {
    inverse(
        scene,
        &target_from_geometry(source_scene, source_geometry, 6)?,
        options,
    )
}

/// A target mesh from a scene's geometry: its Coons surface tessellated with `density`
/// samples per face side.
pub fn target_from_geometry(
    scene: &Scene,
    geometry: &Geometry,
    density: usize,
) -> Result<TargetMesh> {
    if scene.topology().faces().is_empty() {
        return Err(Error::invalid(
            "source scene",
            "has no faces: there is no surface to retarget from",
        ));
    }
    let net = SceneNet::new(scene, geometry)?;
    let surface = Surface::build(&net.net())?;
    let mesh = surface.tessellate(density)?;
    TargetMesh::new(
        mesh.positions,
        mesh.triangles
            .iter()
            .map(|t| t.map(|v| v as usize))
            .collect(),
    )
}

/// What says a target is not where the mesh is, though some part of it lies within reach of
/// an anchor: a size far from the scene's (a file in millimetres or inches read as metres,
/// or the other way), or no anchor on it (moved, turned, or in another up axis).
fn placement_warnings(
    scene: &Scene,
    target: &TargetMesh,
    anchors_off: &[AnchorDistance],
) -> Vec<String> {
    let mut out = Vec::new();
    let size = |points: &[[f64; 3]]| {
        let (lo, hi) = target::bounds_of(points);
        (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt()
    };
    let (scene_size, target_size) = (size(&scene.vertices), size(&target.positions));
    if scene_size > 0.0 && target_size > 0.0 {
        let ratio = target_size / scene_size;
        if !(1.0 / SIZE_RATIO..=SIZE_RATIO).contains(&ratio) {
            let times = if ratio >= 1.0 {
                format!("{ratio:.0} times")
            } else {
                format!("1/{:.0} of", 1.0 / ratio)
            };
            out.push(format!(
                "the target is {times} the scene's size ({target_size:.3} m across against \
                 {scene_size:.3} m): is it in other units? (a scale of 0.001 reads \
                 millimetres, 0.0254 inches)"
            ));
        }
    }
    // Most anchors off the target (a target turned, or in another up axis, may still pass
    // through a few of them).
    if !scene.anchors.is_empty() && 4 * anchors_off.len() > 3 * scene.anchors.len() {
        out.push(format!(
            "{} of the {} anchors do not lie on the target (the nearest of them is {:.0} mm \
             off): check its position, units and up axis (glTF is read as y up, the other \
             formats as z up)",
            anchors_off.len(),
            scene.anchors.len(),
            anchors_off
                .iter()
                .map(|a| a.distance)
                .fold(f64::INFINITY, f64::min)
                * 1e3
        ));
    }
    out
}

/// The free vertices of `geometry` whose closest point on the target lies on its open
/// boundary (its outer edge or a hole's rim) more than `tolerance` away: where the target
/// does not cover the mesh, the fit draws them to the rim, and the warning says so.
fn uncovered_warning(
    scene: &Scene,
    target: &TargetMesh,
    bvh: &Bvh,
    geometry: &Geometry,
    tolerance: f64,
) -> Option<String> {
    let mut uses: std::collections::HashMap<(usize, usize), usize> = Default::default();
    for t in &target.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    use crate::overlap::{segment_distance, v3};
    let on_rim = |c: &Closest| {
        let t = target.triangles[c.triangle];
        let p = v3(c.point);
        (0..3).any(|k| {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            uses.get(&(a.min(b), a.max(b))) == Some(&1)
                && segment_distance(p, p, v3(target.positions[a]), v3(target.positions[b])) < 1e-9
        })
    };
    let (mut count, mut farthest) = (0usize, (0.0f64, 0usize));
    for (v, &x) in geometry.vertices.iter().enumerate() {
        if scene.is_anchor(v) {
            continue;
        }
        let c = bvh.closest(x);
        if c.distance > tolerance && on_rim(&c) {
            count += 1;
            if c.distance > farthest.0 {
                farthest = (c.distance, v);
            }
        }
    }
    (count > 0).then(|| {
        format!(
            "{count} free vertices lie beyond the target's edge or over a hole in it (the \
             farthest, vertex {}, {:.0} mm from its rim): the target does not cover the mesh \
             there, and the fit draws them towards the rim",
            farthest.1,
            farthest.0 * 1e3
        )
    })
}

/// Anchors on the target (their closest points `anchor_closest`, in `scene.anchors` order)
/// whose surface there turns from the anchored cylinder's plane by more than
/// [`ANCHOR_SLOPE`]: the frame holds each anchored cylinder as the scene has it, so the mesh
/// leaves the frame in the scene's plane and cannot follow a target that meets the frame at a
/// slope; the fit departs from the target near such anchors, and the warning says why.
fn anchor_slope_warning(
    scene: &Scene,
    anchor_closest: &[Closest],
    tolerance: f64,
) -> Option<String> {
    let topo = scene.topology();
    let mut count = 0usize;
    let mut worst = (0.0f64, 0usize);
    for (&a, c) in scene.anchors.iter().zip(anchor_closest) {
        let Some(n) = topo.vertex_normal(a, &scene.vertices) else {
            continue;
        };
        if c.distance > tolerance {
            continue;
        }
        let angle = target::dot(n, c.normal).abs().min(1.0).acos();
        if angle > ANCHOR_SLOPE {
            count += 1;
            if angle > worst.0 {
                worst = (angle, a);
            }
        }
    }
    (count > 0).then(|| {
        format!(
            "at {count} of the {} anchors the target turns more than {:.0} deg from the anchored \
             cylinder's plane (vertex {}: {:.0} deg): the frame holds the cylinders as the scene \
             has them, so near them the mesh cannot follow the target (give it the frame's \
             slope there, or turn the scene's anchors)",
            scene.anchors.len(),
            ANCHOR_SLOPE.to_degrees(),
            worst.1,
            worst.0.to_degrees()
        )
    })
}

/// How far a target may turn from an anchored cylinder's plane before [`anchor_slope_warning`]
/// says so, radians (5 degrees).
const ANCHOR_SLOPE: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Beyond this ratio of sizes (either way), a target is taken to be in other units than its
/// scene (a millimetre file is 1000 times, an inch file 39 times).
const SIZE_RATIO: f64 = 20.0;

fn check_options(o: &InverseOptions) -> Result<()> {
    for (name, v) in [
        ("surface_weight", o.surface_weight),
        ("spread_weight", o.spread_weight),
        ("length_prior", o.length_prior),
        ("anchor_tolerance", o.anchor_tolerance),
        ("min_improvement", o.min_improvement),
        ("good_enough", o.good_enough),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::invalid(
                "inverse options",
                format!("{name} = {v} must be a finite number >= 0"),
            ));
        }
    }
    if o.surface_weight <= 0.0 {
        return Err(Error::invalid(
            "inverse options",
            "surface_weight must be > 0",
        ));
    }
    if o.max_rounds == 0 || o.fit_passes == 0 {
        return Err(Error::invalid(
            "inverse options",
            "max_rounds and fit_passes must be at least 1",
        ));
    }
    if let Some(d) = o.max_anchor_distance
        && !(d.is_finite() && d >= 0.0)
    {
        return Err(Error::invalid(
            "inverse options",
            format!("max_anchor_distance = {d} must be a finite number of metres >= 0"),
        ));
    }
    for (name, options) in [("reconstruct", &o.reconstruct), ("fit", &o.fit)] {
        options
            .check()
            .map_err(|e| Error::invalid("inverse options", format!("{name}: {e}")))?;
    }
    Ok(())
}

/// The fit's edits of the refinement problem: relaxed span lengths, surface and spread rows.
fn fit_hook(
    bvh: Arc<Bvh>,
    start_projection: Arc<Vec<[f64; 3]>>,
    free: Arc<Vec<bool>>,
    hard: Vec<[bool; 2]>,
    closest_timing: Arc<Mutex<PhaseTiming>>,
    options: &InverseOptions,
) -> crate::reconstruct::RefineHook {
    let (ws, wt, prior) = (
        options.surface_weight,
        options.spread_weight,
        options.length_prior,
    );
    Box::new(move |prob: &mut Problem, layouts: &[MemberLayout]| {
        let started = Instant::now();
        let mut queries = 0;
        // Which member side each span row belongs to.
        let mut side_of = std::collections::HashMap::new();
        for (m, (member, layout)) in prob.members.iter().zip(layouts).enumerate() {
            for (k, seg) in layout.segments.iter().enumerate() {
                let side = match seg.0 {
                    SegmentKind::SpanA => 0,
                    SegmentKind::SpanB => 1,
                    _ => continue,
                };
                side_of.insert((member.particles[k], member.particles[k + 1]), (m, side));
            }
        }
        let rows: Vec<usize> = prob
            .goals
            .iter()
            .filter_map(|g| match g {
                Goal::Distance { row, .. } => Some(*row),
                _ => None,
            })
            .collect();
        for row in rows {
            let ps = prob.particles_of(row);
            if let Some(&(m, side)) = side_of.get(&(ps[0], ps[1]))
                && !hard[m][side]
            {
                prob.row_weight[row] *= prior;
                prob.row_true_weight[row] *= prior;
            }
        }
        let count = prob.x.len();
        let surface = prob.term("surface");
        for i in 0..count {
            if prob.unknown[i].is_none() {
                continue;
            }
            let x = prob.x[i];
            let c = bvh.closest(x);
            queries += 1;
            let d = sub(x, c.point);
            let l = norm(d);
            let n = if l > 1e-9 {
                [d[0] / l, d[1] / l, d[2] / l]
            } else {
                c.normal
            };
            let q = prob.add_particle(c.point, true);
            let row = prob.add_row(surface, ws, &[q, i]);
            prob.goals.push(Goal::AnchorPlane { row, normal: n });
        }
        if wt > 0.0 {
            let spread = prob.term("spread");
            for v in 0..prob.vertex_count.min(free.len()) {
                if !free[v] || prob.unknown[v].is_none() {
                    continue;
                }
                let n = bvh.closest(prob.x[v]).normal;
                queries += 1;
                let helper = if n[0].abs() < 0.9 {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.0, 1.0, 0.0]
                };
                let t1 = unit(cross(n, helper));
                let t2 = unit(cross(n, t1));
                let q = prob.add_particle(start_projection[v], true);
                for t in [t1, t2] {
                    let row = prob.add_row(spread, wt, &[q, v]);
                    prob.goals.push(Goal::AnchorPlane { row, normal: t });
                }
            }
        }
        let mut t = closest_timing.lock().unwrap_or_else(|e| e.into_inner());
        t.count += queries;
        t.seconds += started.elapsed().as_secs_f64();
    })
}

/// Runs `f`, adding one call and its wall time to `phase`.
/// One prediction: `predictor`'s equilibrium of `frame` (warm from its last solve) and its
/// deviation from the target, each timed into `timing` and logged as `kind` (the round's first
/// prediction or a correction).
#[allow(clippy::too_many_arguments)]
fn predict(
    predictor: &mut Reconstructor,
    frame: &Frame,
    options: &InverseOptions,
    bvh: &Bvh,
    timing: &mut Timing,
    started: Instant,
    kind: &'static str,
) -> Result<(Geometry, Deviation)> {
    let predicted = timed(&mut timing.predict, || {
        predictor.solve(frame, &options.reconstruct)
    })?;
    timing.predict.iterations += predicted.iterations;
    let dev = timed(&mut timing.deviation, || deviation(bvh, &predicted));
    tracing::debug!(
        kind,
        iterations = predicted.iterations,
        converged = predicted.converged,
        rms = dev.rms,
        max = dev.max,
        seconds = started.elapsed().as_secs_f64(),
        "inverse prediction"
    );
    Ok((predicted, dev))
}

fn timed<T>(phase: &mut PhaseTiming, f: impl FnOnce() -> T) -> T {
    let started = Instant::now();
    let out = f();
    phase.count += 1;
    phase.seconds += started.elapsed().as_secs_f64();
    out
}

/// Moves every free vertex and member point of `g` (the scene's start layout) along its start
/// normal onto the target: the normal line's crossing found by a few closest-point steps,
/// member points taking the normal interpolated between their member's ends. Anchors and
/// points of faceless vertices stay; a point whose steps do not settle stays too.
fn lift(scene: &Scene, bvh: &Bvh, g: &mut Geometry) {
    let topo = scene.topology();
    let normals: Vec<Option<[f64; 3]>> = (0..scene.vertices.len())
        .map(|v| topo.vertex_normal(v, &scene.vertices))
        .collect();
    let onto = |x: [f64; 3], n: [f64; 3]| -> [f64; 3] {
        let mut s = 0.0;
        let mut settled = false;
        for _ in 0..12 {
            let y = [x[0] + s * n[0], x[1] + s * n[1], x[2] + s * n[2]];
            let q = bvh.closest(y).point;
            let step = target::dot(n, sub(q, y));
            s += step;
            if step.abs() < 1e-6 {
                settled = true;
                break;
            }
        }
        if settled && s.is_finite() {
            [x[0] + s * n[0], x[1] + s * n[1], x[2] + s * n[2]]
        } else {
            x
        }
    };
    for (v, x) in g.vertices.iter_mut().enumerate() {
        if let (false, Some(n)) = (scene.is_anchor(v), normals[v]) {
            *x = onto(*x, n);
        }
    }
    for (e, edge) in topo.edges().iter().enumerate() {
        let [a, b] = edge.vertices;
        let (xa, xb) = (scene.vertices[a], scene.vertices[b]);
        let points = &mut g.members[e];
        let last = points.len() - 1;
        points[0] = g.vertices[a];
        points[last] = g.vertices[b];
        let (Some(na), Some(nb)) = (normals[a], normals[b]) else {
            continue;
        };
        let d = sub(xb, xa);
        let dd = target::dot(d, d).max(1e-18);
        for x in &mut points[1..last] {
            let t = (target::dot(sub(*x, xa), d) / dd).clamp(0.0, 1.0);
            let n = unit([0, 1, 2].map(|c| na[c] * (1.0 - t) + nb[c] * t));
            *x = onto(*x, n);
        }
    }
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let l = norm(a);
    if l > 0.0 {
        [a[0] / l, a[1] / l, a[2] / l]
    } else {
        a
    }
}

/// Clamps every side's band extensions to the module's travel: the mean of outer and inner
/// (the span) to `[0, travel]`, then the differential (the bend) to what that extension
/// leaves both bands. Returns the clamped frame, the limits hit, and which spans hit a length
/// bound.
fn clamp(scene: &Scene, frame: &Frame) -> (Frame, Vec<LimitHit>, Vec<[bool; 2]>) {
    let p = &scene.module;
    let travel = p.travel();
    let mut hits = Vec::new();
    let mut hard = vec![[false; 2]; frame.edges.len()];
    let edges = frame
        .edges
        .iter()
        .enumerate()
        .map(|(e, r)| {
            let Some(Reading::Bands { outer, inner }) = r else {
                return r.clone();
            };
            let mut outer = *outer;
            let mut inner = *inner;
            for k in 0..2 {
                let (mean, half) = match inner {
                    Some(i) => (0.5 * (outer[k] + i[k]), 0.5 * (outer[k] - i[k])),
                    None => (outer[k], 0.0),
                };
                let ext = mean.clamp(0.0, travel);
                if ext != mean {
                    hard[e][k] = true;
                    hits.push(LimitHit {
                        member: e,
                        side: if k == 0 { "a" } else { "b" }.into(),
                        limit: if mean < 0.0 {
                            "min_length"
                        } else {
                            "max_length"
                        }
                        .into(),
                        wanted: mean,
                        set: ext,
                    });
                }
                let room = ext.min(travel - ext);
                let h = half.clamp(-room, room);
                if inner.is_some() && (h - half).abs() > 1e-9 {
                    hits.push(LimitHit {
                        member: e,
                        side: if k == 0 { "a" } else { "b" }.into(),
                        limit: "bend".into(),
                        wanted: 2.0 * half / p.band_spacing,
                        set: 2.0 * h / p.band_spacing,
                    });
                }
                outer[k] = ext + h;
                if let Some(i) = inner.as_mut() {
                    i[k] = ext - h;
                }
            }
            Some(Reading::Bands { outer, inner })
        })
        .collect();
    (Frame::new(0.0, edges), hits, hard)
}

/// `frame + aim - got`, reading by reading (band extensions add; other readings stay).
fn correct(frame: &Frame, aim: &Frame, got: &Frame) -> Frame {
    let edges = frame
        .edges
        .iter()
        .zip(&aim.edges)
        .zip(&got.edges)
        .map(|((f, a), g)| match (f, a, g) {
            (
                Some(Reading::Bands { outer, inner }),
                Some(Reading::Bands {
                    outer: ao,
                    inner: ai,
                }),
                Some(Reading::Bands {
                    outer: go,
                    inner: gi,
                }),
            ) => {
                let add = |x: [f64; 2], a: [f64; 2], g: [f64; 2]| {
                    [x[0] + a[0] - g[0], x[1] + a[1] - g[1]]
                };
                let inner = match (inner, ai, gi) {
                    (Some(i), Some(a), Some(g)) => Some(add(*i, *a, *g)),
                    _ => *inner,
                };
                Some(Reading::Bands {
                    outer: add(*outer, *ao, *go),
                    inner,
                })
            }
            _ => f.clone(),
        })
        .collect();
    Frame::new(0.0, edges)
}

/// Distances of a geometry's vertices and member points from the target.
fn deviation(bvh: &Bvh, g: &Geometry) -> Deviation {
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut max = 0.0f64;
    for q in g.vertices.iter().chain(g.members.iter().flatten()) {
        let d = bvh.closest(*q).distance;
        sum += d * d;
        n += 1;
        max = max.max(d);
    }
    Deviation {
        rms: if n > 0 { (sum / n as f64).sqrt() } else { 0.0 },
        max,
    }
}

/// RMS and largest distance between corresponding points of two geometries of one scene.
fn point_distance(a: &Geometry, b: &Geometry) -> (f64, f64) {
    let mut sum = 0.0;
    let mut n = 0usize;
    let mut max = 0.0f64;
    for (p, q) in a
        .vertices
        .iter()
        .chain(a.members.iter().flatten())
        .zip(b.vertices.iter().chain(b.members.iter().flatten()))
    {
        let d = norm(sub(*p, *q));
        sum += d * d;
        n += 1;
        max = max.max(d);
    }
    (if n > 0 { (sum / n as f64).sqrt() } else { 0.0 }, max)
}
