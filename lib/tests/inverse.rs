//! The inverse solve on analytic targets (bulge, saddle, wave, a dome out of reach), with the
//! distances measured against the analytic surface, the round trip through `reconstruct`
//! (cold from the scene start and warm), the hard length bound, bad targets, the readers on
//! files the library's own exporters write, and retargeting from another mesh.

use meshtwin::export::{write_glb, write_stl};
use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::inverse::{
    Inverse, InverseOptions, MeshFormat, TargetMesh, inverse, retarget, target_from_geometry,
};
use meshtwin::measure::displaced;
use meshtwin::surface::TriMesh;
use meshtwin::{Geometry, Options, Reading, Reconstructor, Scene, Variant, reconstruct};

type Field<'a> = dyn Fn(f64, f64) -> f64 + 'a;

const PI: f64 = std::f64::consts::PI;

/// A height field z = f(x, y) over [x0, x1] x [y0, y1], step `h`, as the library makes it.
fn height_field(f: &dyn Fn(f64, f64) -> f64, x: [f64; 2], y: [f64; 2], h: f64) -> TargetMesh {
    TargetMesh::height_field(f, x, y, h).unwrap()
}

/// First-order distance of a point from the analytic surface z = f(x, y): the vertical gap
/// times the cosine of the slope.
fn analytic_distance(f: &Field<'_>, p: [f64; 3]) -> f64 {
    let e = 1e-6;
    let fx = (f(p[0] + e, p[1]) - f(p[0] - e, p[1])) / (2.0 * e);
    let fy = (f(p[0], p[1] + e) - f(p[0], p[1] - e)) / (2.0 * e);
    (p[2] - f(p[0], p[1])).abs() / (1.0 + fx * fx + fy * fy).sqrt()
}

/// RMS and largest analytic distance over all vertices and member points.
fn analytic(f: &Field<'_>, g: &Geometry) -> (f64, f64) {
    let (mut sum, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for q in g.vertices.iter().chain(g.members.iter().flatten()) {
        let d = analytic_distance(f, *q);
        sum += d * d;
        n += 1;
        max = max.max(d);
    }
    ((sum / n as f64).sqrt(), max)
}

/// RMS distance between corresponding points of two geometries.
fn rms_between(a: &Geometry, b: &Geometry) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, q) in a
        .vertices
        .iter()
        .chain(a.members.iter().flatten())
        .zip(b.vertices.iter().chain(b.members.iter().flatten()))
    {
        sum += (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>();
        n += 1;
    }
    (sum / n as f64).sqrt()
}

/// Every band extension of the frame inside the module's travel (the hard bound).
fn assert_in_range(scene: &Scene, inv: &Inverse) {
    let travel = scene.module.travel();
    for (e, r) in inv.frame.edges.iter().enumerate() {
        let Some(Reading::Bands { outer, inner }) = r else {
            panic!("edge {e}: no band reading: {r:?}");
        };
        assert_eq!(
            inner.is_some(),
            scene.sensors == meshtwin::Sensors::OuterInner
        );
        for v in outer.iter().chain(inner.iter().flatten()) {
            assert!(
                (-1e-12..=travel + 1e-12).contains(v),
                "edge {e}: extension {v} outside 0..{travel}"
            );
        }
        let len = r
            .as_ref()
            .unwrap()
            .sensed(&scene.module)
            .length(&scene.module);
        assert!(
            len >= scene.module.min_length - 1e-9 && len <= scene.module.max_length + 1e-9,
            "edge {e}: length {len}"
        );
    }
}

/// The prediction is `reconstruct(frame)`: cold from the scene start and warm from itself.
fn assert_round_trip(scene: &Scene, inv: &Inverse) {
    let patient = Options {
        max_iterations: 1000,
        ..Options::default()
    };
    // Convergence is reconstruct's own certificate (on the saddle it stalls with a 16 um
    // Gauss-Newton step); what is held here is the shape it lands on.
    let cold = reconstruct(scene, &inv.frame, &patient).unwrap();
    let d = rms_between(&cold, &inv.geometry);
    assert!(d < 2e-3, "cold round trip {d} m RMS");
    let mut rec = Reconstructor::new(scene.clone());
    rec.warm_start_from(&inv.geometry, Variant::Full).unwrap();
    let warm = rec.solve(&inv.frame, &patient).unwrap();
    let d = rms_between(&warm, &inv.geometry);
    assert!(d < 2e-3, "warm round trip {d} m RMS");
    let reported = inv.report.round_trip.expect("cold check on by default");
    assert!(reported.rms < 2e-3 || reported.from_cold, "{reported:?}");
}

fn wall_bulge(height: f64) -> impl Fn(f64, f64) -> f64 {
    let (w, h) = (1.5, 1.8);
    // Zero slope along the framed sides: the anchors hold their cylinders' orientation.
    move |x: f64, y: f64| {
        height * (PI * x / w).sin().powi(2) * (PI * (h - y) / (2.0 * h)).sin().powi(2)
    }
}

#[test]
fn the_wall_takes_a_bulge() {
    let scene = wall();
    let f = wall_bulge(0.25);
    let target = height_field(&f, [-0.3, 1.8], [-0.3, 2.1], 0.03);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    let (rms, max) = analytic(&f, &inv.geometry);
    assert!(rms < 1e-3 && max < 4e-3, "analytic rms {rms} max {max}");
    assert!(inv.report.reached, "{:?}", inv.report);
    assert!(inv.report.at_limits.is_empty());
    assert!(inv.report.tight_bends.is_empty());
    assert!(inv.report.anchors_off_surface.is_empty());
    assert_eq!(inv.report.vertices.len(), scene.vertices.len());
    assert_eq!(inv.report.members.len(), scene.edge_count());
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
    // The bulge is not trivial, and vertices keep their places: no sliding to one side.
    let apex = inv
        .geometry
        .vertices
        .iter()
        .map(|p| p[2])
        .fold(0.0, f64::max);
    assert!(apex > 0.2, "apex {apex}");
    for (v, (p, s)) in inv
        .geometry
        .vertices
        .iter()
        .zip(&scene.vertices)
        .enumerate()
    {
        let slide = ((p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2)).sqrt();
        assert!(slide < 0.05, "vertex {v} slid {slide} m");
    }
}

#[test]
fn a_saddle_and_a_wave() {
    // Saddle: a 6 x 5 grid framed on its left and right sides, a hump across the frame and a
    // valley along it (negative Gaussian curvature), flat where it meets the frame.
    let grid = Grid::new(
        5,
        6,
        0.3,
        Sides {
            left: true,
            right: true,
            ..Default::default()
        },
    );
    let scene = grid.build().unwrap();
    let saddle =
        |x: f64, y: f64| (PI * x / 1.5).sin().powi(2) * (0.1 + 0.3 * (y - 0.6) * (y - 0.6));
    let target = height_field(&saddle, [-0.3, 1.8], [-0.3, 1.5], 0.03);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    let (rms, max) = analytic(&saddle, &inv.geometry);
    assert!(
        rms < 2e-3 && max < 6e-3,
        "saddle: analytic rms {rms} max {max}"
    );
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
    // Wave: a 6 x 6 grid framed on all sides, one lobe up and one down.
    let scene = Grid::new(6, 6, 0.3, Sides::ALL).build().unwrap();
    let l = 1.5;
    let wave = move |x: f64, y: f64| {
        0.12 * (2.0 * PI * x / l).sin() * (PI * x / l).sin().powi(2) * (PI * y / l).sin().powi(2)
    };
    let target = height_field(&wave, [-0.3, 1.8], [-0.3, 1.8], 0.03);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    let (rms, max) = analytic(&wave, &inv.geometry);
    assert!(
        rms < 2e-3 && max < 6e-3,
        "wave: analytic rms {rms} max {max}"
    );
    let (lo, hi) = inv
        .geometry
        .vertices
        .iter()
        .fold((0.0f64, 0.0f64), |(lo, hi), p| (lo.min(p[2]), hi.max(p[2])));
    assert!(lo < -0.02 && hi > 0.02, "both lobes: {lo} {hi}");
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
}

#[test]
fn a_dome_out_of_reach_gives_the_best_reachable_fit() {
    // 1.2 m across, 1.2 m high: the arcs over it need more than four members' maximum length.
    let scene = Grid::new(5, 5, 0.3, Sides::ALL).build().unwrap();
    let l = 1.2;
    let dome = move |x: f64, y: f64| 1.2 * (PI * x / l).sin().powi(2) * (PI * y / l).sin().powi(2);
    let target = height_field(&dome, [-0.3, 1.5], [-0.3, 1.5], 0.03);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    let r = &inv.report;
    assert!(!r.reached);
    assert!(
        r.at_limits.iter().any(|h| h.limit == "max_length"),
        "{:?}",
        r.at_limits
    );
    for h in &r.at_limits {
        assert!(h.member < scene.edge_count());
        if h.limit == "max_length" {
            assert!(h.wanted > h.set, "{h:?}");
        }
    }
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
    // Best reachable: well up the dome, though short of it; the report names the worst.
    let centre = inv.geometry.vertices[12];
    assert!(centre[2] > 0.5, "centre at {centre:?}");
    let (_, max) = analytic(&dome, &inv.geometry);
    assert!(max > 0.05, "max {max}");
    assert!(!r.largest.is_empty());
    assert!((r.largest[0].distance - r.members.iter().cloned().fold(0.0, f64::max)).abs() < 1e-12);
    assert!(r.deviation.max >= r.largest[0].distance - 1e-12);
}

#[test]
fn bad_targets_are_named() {
    let scene = wall();
    let f = wall_bulge(0.1);
    // Far from every anchor: the wall's target shifted 5 m.
    let far = height_field(&|x, y| f(x, y) + 5.0, [-0.3, 1.8], [-0.3, 2.1], 0.1);
    let err = inverse(&scene, &far, &InverseOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("nearest anchor"), "{err}");
    // Options no solve can run with are named before anything runs.
    let near = height_field(&f, [-0.3, 1.8], [-0.3, 2.1], 0.1);
    for (options, named) in [
        (
            InverseOptions {
                max_anchor_distance: Some(f64::NAN),
                ..InverseOptions::default()
            },
            "max_anchor_distance",
        ),
        (
            InverseOptions {
                fit: Options {
                    tolerance: f64::NAN,
                    ..InverseOptions::default().fit
                },
                ..InverseOptions::default()
            },
            "fit: ",
        ),
    ] {
        let err = inverse(&scene, &near, &options).unwrap_err().to_string();
        assert!(err.contains(named), "{err}");
    }
    // A bare edge net has no normals to fit with.
    let net = Scene::new(
        vec![[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0]],
        Some(&[[0, 1], [1, 2]]),
        &[],
        vec![0, 2],
        meshtwin::Sensors::Outer,
        Default::default(),
    )
    .unwrap();
    let near = height_field(&|_, _| 0.0, [-0.3, 0.9], [-0.3, 0.3], 0.1);
    let err = inverse(&net, &near, &InverseOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("no faces"), "{err}");
    // An anchor off a target that still reaches the frame is reported with its distance.
    let lifted = height_field(&|x, y| f(x, y) + 0.02, [-0.3, 1.8], [-0.3, 2.1], 0.05);
    let inv = inverse(&scene, &lifted, &InverseOptions::default()).unwrap();
    assert_eq!(inv.report.anchors_off_surface.len(), scene.anchors.len());
    for a in &inv.report.anchors_off_surface {
        assert!((a.distance - 0.02).abs() < 1e-3, "{a:?}");
    }
}

#[test]
fn stl_and_glb_exports_read_back() {
    let f = wall_bulge(0.2);
    let t = height_field(&f, [0.0, 1.5], [0.0, 1.8], 0.1);
    let mesh = TriMesh {
        positions: t.positions.clone(),
        normals: vec![[0.0, 0.0, 1.0]; t.positions.len()],
        triangles: t.triangles.iter().map(|tr| tr.map(|v| v as u32)).collect(),
    };
    let mut stl = Vec::new();
    write_stl(&mut stl, &mesh).unwrap();
    let mut glb = Vec::new();
    write_glb(&mut glb, &[], Some(&mesh)).unwrap();
    for (bytes, format) in [(stl, MeshFormat::Stl), (glb, MeshFormat::Glb)] {
        let back = TargetMesh::read(bytes.as_slice(), format, 1.0).unwrap();
        assert_eq!(back.triangles.len(), t.triangles.len(), "{format:?}");
        assert!(
            (back.area() - t.area()).abs() < 1e-5 * t.area(),
            "{format:?}"
        );
        for p in &back.positions {
            assert!(analytic_distance(&f, *p) < 1e-6, "{format:?}: {p:?}");
        }
    }
    assert_eq!(
        MeshFormat::from_extension("Dome.GLB"),
        Some(MeshFormat::Glb)
    );
    assert_eq!(MeshFormat::from_extension("dome.3dm"), None);
}

#[test]
fn retargets_a_geometry_from_another_mesh() {
    // The source: a coarser 5 x 5 grid 45 cm apart over the wall's area, laid on the bulge.
    let f = wall_bulge(0.2);
    let mut source_grid = Grid::new(5, 5, 0.45, Sides::WALL);
    source_grid.module.max_length = 0.7;
    let source_scene = source_grid.build().unwrap();
    let source_geometry = displaced(&source_scene, |p| f(p[0], p[1])).unwrap();
    let scene = wall();
    let inv = retarget(
        &scene,
        &source_scene,
        &source_geometry,
        &InverseOptions::default(),
    )
    .unwrap();
    // Close to the source's surface, and to the shape it was laid on.
    let surface = target_from_geometry(&source_scene, &source_geometry, 6).unwrap();
    assert!(surface.area() > 1.5 * 1.8);
    assert!(
        inv.report.deviation.rms < 2e-3,
        "{:?}",
        inv.report.deviation
    );
    let (rms, _) = analytic(&f, &inv.geometry);
    assert!(rms < 1e-2, "analytic rms {rms}");
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
}

#[test]
fn outer_only_scenes_get_outer_readings() {
    let mut grid = Grid::new(5, 5, 0.3, Sides::ALL);
    grid.sensors = meshtwin::Sensors::Outer;
    let mut scene = grid.build().unwrap();
    scene.prior = meshtwin::Prior::Outward;
    let l = 1.2;
    let dome = move |x: f64, y: f64| 0.3 * (PI * x / l).sin().powi(2) * (PI * y / l).sin().powi(2);
    let target = height_field(&dome, [-0.3, 1.5], [-0.3, 1.5], 0.03);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    assert_in_range(&scene, &inv);
    assert_round_trip(&scene, &inv);
    let rt = inv.report.round_trip.unwrap();
    // The warm prediction lies on the dome; lengths alone also admit the nearly flat state a
    // cold reconstruction settles in, and then the report says the geometry is that one.
    // (From the flat start the warm prediction is 2.3 mm off and the cold one flat, 60 mm
    // off; from the lifted start the cold one is the warm one, 3.2 mm off.)
    assert!(rt.warm.rms < 3.5e-3, "{rt:?}");
    if rt.from_cold {
        assert!(
            inv.report
                .warnings
                .iter()
                .any(|w| w.contains("another equilibrium"))
        );
        let (rms, _) = analytic(&dome, &inv.geometry);
        // The reported deviation is against the triangle mesh, this against the analytic
        // dome (first order in the slope): they agree to a tenth.
        assert!(
            (rms - inv.report.deviation.rms).abs() < 0.1 * rms + 1e-3,
            "{rms} vs {:?}",
            inv.report.deviation
        );
    } else {
        let (rms, _) = analytic(&dome, &inv.geometry);
        assert!(rms < 3.5e-3, "analytic rms {rms}");
    }
}

#[test]
fn a_framed_source_surface_closes_its_frame_sides() {
    // The wall's top and side frame sides are the rigid frame, not modules: its surface takes
    // them straight between their anchors, so the whole wall is covered.
    let source = wall();
    let flat = displaced(&source, |_| 0.0).unwrap();
    let surface = target_from_geometry(&source, &flat, 4).unwrap();
    let (w, h) = (1.8, 1.5);
    assert!(
        (surface.area() - w * h).abs() < 1e-6,
        "area {} of a {w} x {h} wall",
        surface.area()
    );
    // A geometry of another scene is refused with what is wrong, not a panic.
    let mut wrong = flat.clone();
    wrong.vertices.pop();
    let err = target_from_geometry(&source, &wrong, 4)
        .unwrap_err()
        .to_string();
    assert!(err.contains("vertices"), "{err}");
}

#[test]
fn stops_once_close_enough_and_says_where_the_time_went() {
    let scene = wall();
    let f = wall_bulge(0.25);
    let target = height_field(&f, [-0.3, 1.8], [-0.3, 2.1], 0.03);
    let options = InverseOptions::default();
    let inv = inverse(&scene, &target, &options).unwrap();
    let r = &inv.report;
    // The first prediction is within `good_enough`: one fit-and-predict round, no correction.
    assert!(r.deviation.rms <= options.good_enough, "{:?}", r.deviation);
    assert_eq!(r.rounds, 1);
    let t = &r.timing;
    assert_eq!(t.fit.count, options.fit_passes);
    assert_eq!(t.predict.count, 1);
    assert_eq!(t.cold.count, 1);
    assert!(t.fit.iterations > 0 && t.predict.iterations > 0 && t.cold.iterations > 0);
    // Every particle of every fit gets a surface row: more queries than points.
    let points = inv.geometry.members.iter().map(Vec::len).sum::<usize>();
    assert!(t.fit_closest.count > points, "{t:?}");
    let phases = t.fit.seconds + t.predict.seconds + t.measure.seconds + t.deviation.seconds;
    assert!(
        phases + t.cold.seconds <= r.seconds,
        "{t:?} in {} s",
        r.seconds
    );
    assert!(t.fit_closest.seconds <= t.fit.seconds);
    let rt = r.round_trip.unwrap();
    assert!(rt.converged && !rt.from_cold, "{rt:?}");
    // Without the early stop the loop runs on, and what it keeps is no worse.
    let patient = inverse(
        &scene,
        &target,
        &InverseOptions {
            good_enough: 0.0,
            ..options
        },
    )
    .unwrap();
    assert!(patient.report.timing.predict.count > 1);
    assert!(patient.report.deviation.rms <= r.deviation.rms + 1e-12);
    // From the flat start instead of the lifted one, the bulge is still met.
    let flat = inverse(
        &scene,
        &target,
        &InverseOptions {
            lift_start: false,
            ..options
        },
    )
    .unwrap();
    let (rms, max) = analytic(&f, &flat.geometry);
    assert!(
        rms < 1e-3 && max < 4e-3,
        "flat start: analytic rms {rms} max {max}"
    );
    assert_round_trip(&scene, &flat);
}

#[test]
fn the_warnings_speak_of_the_geometry_returned() {
    // A saddle over the wall: its warm prediction does not converge, a cold reconstruction of
    // its frame lands elsewhere and converges, and that is the geometry returned. The warnings
    // once said "the prediction did not converge" of it while the report said converged.
    let scene = wall();
    let saddle = |x: f64, y: f64| 0.4 * ((x - 0.75).powi(2) - (y - 0.9).powi(2));
    let target = height_field(&saddle, [-0.2, 1.7], [-0.2, 2.0], 0.04783);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    let warnings = &inv.report.warnings;
    let says = |text: &str| warnings.iter().any(|w| w.starts_with(text));
    assert_eq!(inv.report.converged, inv.geometry.converged, "{warnings:?}");
    assert_eq!(
        says("the prediction did not converge"),
        !inv.geometry.converged,
        "{warnings:?}"
    );
    // This target is the case (if a solver change moves it elsewhere, find another): the
    // cold geometry returned, converged, after a warm prediction that did not.
    let rt = inv.report.round_trip.as_ref().unwrap();
    assert!(
        rt.from_cold && inv.geometry.converged,
        "{rt:?} {warnings:?}"
    );
    assert!(
        says("the warm prediction did not converge; the geometry is the cold reconstruction"),
        "{warnings:?}"
    );
}

#[test]
fn a_prediction_that_misses_its_own_lengths_says_so_in_the_report() {
    // A 5 x 5 grid framed on all sides whose vertices are 18 cm apart: every module would have
    // to be shorter than its 22 cm, so the frame sets them at the bound and the prediction is
    // the model's compromise, its lengths centimetres unmet (at 20 cm the rod truth of such a
    // frame stays within 2 mm of the flat target while the prediction moves centimetres:
    // `bench/examples/new_targets.rs`, "squeezed-flat"). The report speaks of the prediction:
    // it says so, as the geometry does, rather than only how far that compromise lies from the
    // target.
    let g = Grid::new(5, 5, 0.3, Sides::ALL).build().unwrap();
    let vertices = g.vertices.iter().map(|p| [p[0] * 0.6, p[1] * 0.6, 0.0]);
    let scene = Scene::new(
        vertices.collect(),
        Some(&g.topology().edge_vertices()),
        g.topology().faces(),
        g.anchors.clone(),
        g.sensors,
        g.module.clone(),
    )
    .unwrap();
    let flat = |_: f64, _: f64| 0.0;
    let target = height_field(&flat, [-0.2, 0.8], [-0.2, 0.8], 0.02);
    let inv = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    assert_in_range(&scene, &inv);
    assert!(!inv.report.reached);
    assert!(
        inv.report.at_limits.iter().any(|h| h.limit == "min_length"),
        "{:?}",
        inv.report.at_limits
    );
    let unmet = |w: &String| w.starts_with("lengths are not all met");
    assert!(
        inv.geometry.warnings.iter().any(unmet),
        "the case needs a prediction that misses its lengths: {:?}",
        inv.geometry.warnings
    );
    assert!(
        inv.report.warnings.iter().any(|w| w
            .strip_prefix("the prediction: ")
            .is_some_and(|w| unmet(&w.to_string()))),
        "{:?}",
        inv.report.warnings
    );
}

#[test]
fn a_target_in_other_units_or_off_the_frame_is_warned_of() {
    let scene = wall();
    let f = wall_bulge(0.1);
    let target = height_field(&f, [-0.3, 1.8], [-0.3, 2.1], 0.1);
    let good = inverse(&scene, &target, &InverseOptions::default()).unwrap();
    assert!(
        !good.report.warnings.iter().any(|w| w.contains("units")),
        "{:?}",
        good.report.warnings
    );
    // The same surface in millimetres read as metres: its corner at the origin still passes
    // by the frame's corner anchor.
    let mm = TargetMesh::new(
        target
            .positions
            .iter()
            .map(|p| p.map(|c| c * 1000.0))
            .collect(),
        target.triangles.clone(),
    )
    .unwrap();
    let inv = inverse(&scene, &mm, &InverseOptions::default()).unwrap();
    assert!(
        inv.report
            .warnings
            .iter()
            .any(|w| w.contains("times the scene's size") && w.contains("other units")),
        "{:?}",
        inv.report.warnings
    );
    // Lifted 30 cm off the frame: every anchor is off it.
    let lifted = TargetMesh::new(
        target
            .positions
            .iter()
            .map(|p| [p[0], p[1], p[2] + 0.3])
            .collect(),
        target.triangles.clone(),
    )
    .unwrap();
    let inv = inverse(&scene, &lifted, &InverseOptions::default()).unwrap();
    let n = scene.anchors.len();
    assert!(
        inv.report
            .warnings
            .iter()
            .any(|w| w.starts_with(&format!("{n} of the {n} anchors do not lie on the target"))),
        "{:?}",
        inv.report.warnings
    );
}

#[test]
fn a_target_that_does_not_cover_the_mesh_is_warned_of() {
    let scene = wall();
    let f = wall_bulge(0.1);
    let full = height_field(&f, [-0.3, 1.8], [-0.3, 2.1], 0.05);
    let warned = |t: &TargetMesh| {
        inverse(&scene, t, &InverseOptions::default())
            .unwrap()
            .report
            .warnings
            .into_iter()
            .find(|w| w.contains("beyond the target's edge"))
    };
    assert_eq!(warned(&full), None);
    // A hole of 70 cm across in the middle, where the wall's free vertices are: more than the
    // fit can draw them to its rim.
    let centre = [0.75, 0.9];
    let hole = TargetMesh::new(
        full.positions.clone(),
        full.triangles
            .iter()
            .copied()
            .filter(|t| {
                t.iter().any(|&v| {
                    let p = full.positions[v];
                    (p[0] - centre[0]).abs() > 0.35 || (p[1] - centre[1]).abs() > 0.35
                })
            })
            .collect(),
    )
    .unwrap();
    let w = warned(&hole).expect("the hole is warned of");
    assert!(w.contains("free vertices"), "{w}");
}

#[test]
fn a_target_meeting_the_frame_at_a_slope_is_warned_of() {
    let scene = wall();
    let slope = |t: &TargetMesh| {
        inverse(&scene, t, &InverseOptions::default())
            .unwrap()
            .report
            .warnings
            .into_iter()
            .find(|w| w.contains("anchored cylinder's plane"))
    };
    // Flat where it meets the frame: nothing to say.
    let flat_at_frame = height_field(&wall_bulge(0.15), [-0.3, 1.8], [-0.3, 2.1], 0.05);
    assert_eq!(slope(&flat_at_frame), None);
    // Rising from the side frames at up to 26 degrees (0.3 pi / 1.5 = 0.63).
    let (w, h) = (1.5, 1.8);
    let sloped =
        move |x: f64, y: f64| 0.3 * (PI * x / w).sin() * (PI * (h - y) / (2.0 * h)).sin().powi(2);
    let w = slope(&height_field(&sloped, [-0.3, 1.8], [-0.3, 2.1], 0.05)).expect("warned");
    assert!(
        w.starts_with("at ") && w.contains("of the 18 anchors"),
        "{w}"
    );
}

#[test]
fn a_height_field_is_sampled_at_its_step_and_bad_ranges_are_refused() {
    let t = TargetMesh::height_field(&|x, y| x * y, [0.0, 1.0], [0.0, 0.5], 0.25).unwrap();
    // 5 x 3 samples, two triangles a cell.
    assert_eq!(t.positions.len(), 15);
    assert_eq!(t.triangles.len(), 16);
    assert!(
        t.positions
            .iter()
            .all(|p| (p[2] - p[0] * p[1]).abs() < 1e-12)
    );
    for (x, y, h, says) in [
        ([1.0, 0.0], [0.0, 1.0], 0.1, "x range"),
        ([0.0, 1.0], [0.0, f64::NAN], 0.1, "y range"),
        ([0.0, 1.0], [0.0, 1.0], 0.0, "step"),
        ([0.0, 1.0], [0.0, 1.0], f64::INFINITY, "step"),
        ([0.0, 1e4], [0.0, 1e4], 1e-3, "more than"),
    ] {
        let e = TargetMesh::height_field(&|_, _| 0.0, x, y, h)
            .unwrap_err()
            .to_string();
        assert!(e.contains(says), "{x:?} {y:?} {h}: {e}");
    }
    let e = TargetMesh::height_field(&|x, _| 1.0 / (x - 0.5), [0.0, 1.0], [0.0, 1.0], 0.5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("not finite"), "{e}");
}
