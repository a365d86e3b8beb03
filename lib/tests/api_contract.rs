//! The public API held to the library's contract by a developer embedding it
//! (ARCHITECTURE.md: bad input is an `Error`, never a panic; no NaN or infinity leaves a solver
//! or a writer): a scene whose public fields were changed after it was built, times and
//! numbers at the edges of their types, hand-built grids and curves, parameters that pass a
//! type but make no sense. Each case failed before the checks it names were added.
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::{Duration, UNIX_EPOCH};

use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::surface::{BSplineCurve, Grid as NetGrid, GridCell, NaturalSpline, Net, Surface};
use meshtwin::*;

fn no_panic<T>(f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(e) => {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("public API panicked instead of returning an Error: {msg}")
        }
    }
}

/// Asserts that `r` is an error whose message holds `needle`.
fn refused<T: std::fmt::Debug>(r: Result<T>, needle: &str) {
    let e = r.expect_err("refused").to_string();
    assert!(e.contains(needle), "{e:?} lacks {needle:?}");
}

fn wall_frame() -> Frame {
    Frame::new(
        0.0,
        vec![
            Some(Reading::Bands {
                outer: [0.08, 0.08],
                inner: Some([0.06, 0.06])
            });
            54
        ],
    )
}

fn all_finite(g: &Geometry) -> bool {
    g.vertices
        .iter()
        .chain(g.members.iter().flatten())
        .all(|p| p.iter().all(|c| c.is_finite()))
}

fn max_coord(g: &Geometry) -> f64 {
    g.vertices
        .iter()
        .chain(g.members.iter().flatten())
        .flatten()
        .fold(0.0f64, |m, c| m.max(c.abs()))
}

// ---- Snapshot::new panics on a time outside humantime's range -------------------------

#[test]
fn snapshot_before_the_epoch_is_an_error_not_a_panic() {
    let g = Geometry::of_shape(vec![[0.0; 3]], vec![]);
    let r = no_panic(|| export::Snapshot::new("a", UNIX_EPOCH - Duration::from_secs(1), g));
    refused(r, "between 1970 and the end of 9999");
}

#[test]
fn snapshot_after_year_9999_is_an_error_not_a_panic() {
    let g = Geometry::of_shape(vec![[0.0; 3]], vec![]);
    let r = no_panic(|| {
        export::Snapshot::new("a", UNIX_EPOCH + Duration::from_secs(400_000_000_000), g)
    });
    refused(r, "between 1970 and the end of 9999");
}

// ---- Scene's public fields bypass its validation ---------------------------------------

#[test]
fn an_anchor_pushed_onto_scene_anchors_is_refused() {
    // `Scene::anchors` is pub and documented "sorted"; `is_anchor` binary-searches it.
    let mut s = wall();
    assert!(!s.is_anchor(2));
    s.anchors.push(2); // a free vertex of the bottom row, appended: the list is unsorted
    refused(
        reconstruct(&s, &wall_frame(), &Options::default()),
        "not sorted",
    );
}

#[test]
fn reversed_scene_anchors_are_refused() {
    let mut s = wall();
    s.anchors.reverse();
    refused(
        reconstruct(&s, &wall_frame(), &Options::default()),
        "not sorted",
    );
    // The same scene's other uses are refused alike, not answered for another scene.
    refused(buildable::mesh_problems(&s), "not sorted");
    refused(
        Reconstructor::new(s.clone()).restore(&Reconstructor::new(wall()).checkpoint()),
        "not sorted",
    );
}

#[test]
fn a_scene_vertex_popped_after_validation_is_an_error_not_a_panic() {
    let mut s = wall();
    s.vertices.pop();
    let r = no_panic(|| reconstruct(&s, &wall_frame(), &Options::default()));
    refused(r, "41 vertices");
    refused(no_panic(|| buildable::mesh_problems(&s)), "41 vertices");
    let target =
        inverse::target_from_geometry(&wall(), &measure::displaced(&wall(), |_| 0.05).unwrap(), 4)
            .unwrap();
    refused(
        no_panic(|| inverse::inverse(&s, &target, &inverse::InverseOptions::default())),
        "41 vertices",
    );
}

#[test]
fn a_nan_scene_vertex_set_after_validation_does_not_leave_the_solver() {
    let mut s = wall();
    s.vertices[3] = [f64::NAN; 3];
    refused(
        reconstruct(&s, &wall_frame(), &Options::default()),
        "scene vertex 3: coordinate NaN is not a finite number",
    );
}

#[test]
fn a_zero_band_spacing_set_after_validation_does_not_leave_nan() {
    let mut s = wall();
    s.module.band_spacing = 0.0;
    refused(
        reconstruct(&s, &wall_frame(), &Options::default()),
        "band_spacing",
    );
}

// ---- Reconstructor::warm_start_from takes any numbers -------------------------------------

#[test]
fn warm_start_from_an_absurd_geometry_does_not_return_coordinates_of_1e300() {
    let mut r = Reconstructor::new(wall());
    let mut g = r.solve(&wall_frame(), &Options::default()).unwrap();
    let good = g.clone();
    g.vertices[2] = [1e300; 3];
    let e = r
        .warm_start_from(&g, Variant::Full)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("geometry vertex 2") && e.contains("1e300"),
        "{e}"
    );
    // Refused, the reconstructor is as it was: the repeated frame gets its answer back.
    let again = r.solve(&wall_frame(), &Options::default()).unwrap();
    assert_eq!(again.iterations, 0);
    assert_eq!(again.vertices, good.vertices);
    // Another layout is refused, not silently ignored.
    let e = r
        .warm_start_from(&Geometry::default(), Variant::Full)
        .unwrap_err()
        .to_string();
    assert!(e.contains("54 edges"), "{e}");
    assert!(max_coord(&again) <= scene::MAX_COORDINATE);
}

#[test]
fn a_checkpoint_of_other_member_point_counts_is_refused() {
    let mut fine = wall();
    fine.module.segments = 2;
    let mut other = Reconstructor::new(fine.clone());
    let frame = wall_frame();
    other.solve(&frame, &Options::default()).unwrap();
    let checkpoint = other.checkpoint();
    let mut r = Reconstructor::new(wall());
    let e = r.restore(&checkpoint).unwrap_err().to_string();
    assert!(e.contains("another scene"), "{e}");
}

#[test]
fn tolerances_no_solve_can_use_are_refused() {
    for tolerance in [1e-300, 1e300, 0.0, -1.0, f64::NAN] {
        let options = Options {
            tolerance,
            ..Options::default()
        };
        let e = reconstruct(&wall(), &wall_frame(), &options)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tolerance"), "{tolerance}: {e}");
        assert!(e.len() < 300, "{e}");
    }
    // The bounds themselves are tolerances a solve can use.
    for tolerance in [reconstruct::MIN_TOLERANCE, reconstruct::MAX_TOLERANCE] {
        let options = Options {
            tolerance,
            ..Options::default()
        };
        reconstruct(&wall(), &wall_frame(), &options).unwrap();
    }
}

// ---- Writers that write non-finite numbers as JSON null ----------------------------------

#[test]
fn frame_write_refuses_nan() {
    let f = Frame::new(0.0, vec![Some(Reading::Length { length: f64::NAN })]);
    let mut out = Vec::new();
    refused(f.write(&mut out), "frame edge 0: value NaN is not finite");
    assert!(out.is_empty(), "wrote {}", String::from_utf8_lossy(&out));
}

#[test]
fn frame_write_refuses_an_infinite_time() {
    let f = Frame::new(f64::INFINITY, vec![None]);
    let mut out = Vec::new();
    let w = f.write(&mut out);
    assert!(w.is_err(), "wrote {}", String::from_utf8_lossy(&out));
}

#[test]
fn geometry_write_refuses_a_nan_softest_mode() {
    let mut g = Geometry::of_shape(vec![[0.0; 3]], vec![]);
    g.residuals.softest_mode = Some(geometry::SoftMode {
        stiffness: f64::NAN,
        energy_at_10mm: 0.0,
        largest_vertex: 0,
        vertex_motion: vec![[0.0; 3]],
        reading_change_ratio: 0.0,
        undetermined_mm: None,
        quantisation_mm: None,
        iterations: 0,
        converged: true,
    });
    let mut out = Vec::new();
    refused(g.write(&mut out), "geometry softest mode");
    assert!(out.is_empty(), "wrote {}", String::from_utf8_lossy(&out));
}

// ---- measure::displaced returns non-finite geometry --------------------------------------

#[test]
fn displaced_refuses_a_nan_offset() {
    let s = Grid::new(3, 3, 0.3, Sides::WALL).build().unwrap();
    refused(
        measure::displaced(&s, |_| f64::NAN),
        "coordinate NaN is not a finite number",
    );
    refused(measure::displaced(&s, |_| 1e300), "coordinate 1e300");
    assert!(all_finite(&measure::displaced(&s, |_| 0.1).unwrap()));
}

// ---- Panics in plain-data public functions ---------------------------------------------

#[test]
fn overlaps_with_too_few_vertices_is_not_a_panic() {
    let s = wall();
    let _ = no_panic(|| overlap::overlaps(s.topology(), &[[0.0; 3]], 0.03));
}

#[test]
fn grid_bspline_with_a_bad_grid_is_an_error_not_a_panic() {
    let s = Scene::new(
        vec![
            [0.0, 0.0, 0.0],
            [0.3, 0.0, 0.0],
            [0.3, 0.3, 0.0],
            [0.0, 0.3, 0.0],
        ],
        None,
        &[[0, 1, 2, 3]],
        vec![0, 1],
        Sensors::Outer,
        ModuleParams::default(),
    )
    .unwrap();
    let g = measure::displaced(&s, |_| 0.0).unwrap();
    let edges = s.topology().edge_vertices();
    let surf = Surface::build(&Net {
        edges: &edges,
        faces: s.topology().faces(),
        members: &g.members,
    })
    .unwrap();
    let grid = NetGrid {
        width: 2,
        height: 1,
        cells: vec![
            GridCell {
                face: 0,
                rotation: 0,
            },
            GridCell {
                face: 5,
                rotation: 9,
            },
        ],
    };
    let r = no_panic(|| surf.grid_bspline(&grid).map(|_| ()));
    assert!(r.is_err());
}

#[test]
fn grid_face_at_on_an_empty_grid_is_not_a_panic() {
    let grid = NetGrid {
        width: 0,
        height: 0,
        cells: vec![],
    };
    assert_eq!(no_panic(|| grid.face_at(0.5, 0.5)), None);
}

#[test]
fn bspline_reversed_on_an_empty_curve_is_not_a_panic() {
    let _ = no_panic(|| {
        BSplineCurve {
            degree: 3,
            knots: vec![],
            control: vec![],
        }
        .reversed()
    });
}

// ---- Silent corruption ------------------------------------------------------------------

#[test]
fn refine_to_a_knot_outside_the_range_does_not_return_ok_with_an_invalid_curve() {
    let mut c = NaturalSpline::fit(&[[0.0; 3], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]], "m")
        .unwrap()
        .to_bspline();
    let mut target = c.knots.clone();
    target.push(7.0);
    let r = c.refine_to(&target);
    assert!(
        r.is_err() || c.validate("curve").is_ok(),
        "refine_to returned Ok and left the curve invalid"
    );
}

#[test]
fn natural_spline_eval_at_nan_is_clamped_as_documented() {
    let s = NaturalSpline::fit(&[[0.0; 3], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]], "m").unwrap();
    assert_eq!(s.eval(f64::NAN), s.eval(0.0));
    assert_eq!(s.derivative(f64::NAN), s.derivative(0.0));
}

// ---- Unbounded work --------------------------------------------------------------------

#[test]
fn mesh_problems_of_a_collapsed_grid_is_not_quadratic() {
    // 80 x 80 vertices within 1 mm: mesh_problems collects every pair (20 million, ~0.5 GB),
    // though its warning names only a few. At 300 x 300 (allowed by Grid) it is 4e9 pairs.
    let s = Grid::new(80, 80, 1e-9, Sides::WALL).build().unwrap();
    let p = buildable::mesh_problems(&s).unwrap();
    assert_eq!(p.coincident_vertices.len(), overlap::MAX_CLOSE_PAIRS);
    assert!(p.coincident_vertices_capped);
    assert!(
        p.warnings()
            .iter()
            .any(|w| w.starts_with("at least 10000 vertex pairs")),
        "{:?}",
        p.warnings()
    );
}

// ---- Parameters that validate but make no sense -------------------------------------------

#[test]
fn module_max_length_of_1e300_is_refused() {
    let m = ModuleParams {
        max_length: 1e300,
        ..Default::default()
    };
    let e = m.validate().unwrap_err().to_string();
    assert!(e.contains("1e300"), "{e}");
}

#[test]
fn a_module_with_no_travel_is_refused() {
    let d = ModuleParams::default();
    let m = ModuleParams {
        min_length: d.max_length,
        ..d
    };
    let e = m.validate().unwrap_err().to_string();
    assert!(e.contains("no travel"), "{e}");
}

#[test]
fn a_changed_scene_is_refused_where_it_is_used_and_written() {
    let mut s = wall();
    s.anchors.push(2);
    let e = reconstruct(&s, &wall_frame(), &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not sorted"), "{e}");
    assert!(s.write(Vec::new()).is_err());
    let mut s = wall();
    s.vertices.pop();
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("41 vertices"), "{e}");
    let g = measure::displaced(&wall(), |_| 0.0).unwrap();
    assert!(measure::measure(&s, &g).is_err());
    // A frame side of the wall (between two anchors) whose end is no longer an anchor.
    let mut s = wall();
    let frame_side = (0..s.topology().faces().len())
        .find_map(|f| {
            let face = s.topology().faces()[f];
            (0..4)
                .find(|&k| s.topology().face_edges(f)[k].is_none())
                .map(|k| face[k])
        })
        .expect("the wall has frame sides");
    s.anchors.retain(|&a| a != frame_side);
    let e = s.validate().unwrap_err().to_string();
    assert!(e.contains("rigid frame"), "{e}");
    // Moving vertices is what the fields are for: a moved, finite scene stays valid.
    let mut s = wall();
    s.vertices[20][2] += 0.05;
    s.validate().unwrap();
}

#[test]
fn knot_insertion_keeps_a_clamped_curve() {
    let mut c = NaturalSpline::fit(&[[0.0; 3], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]], "m")
        .unwrap()
        .to_bspline();
    let before = c.clone();
    // At an end the knot is already degree + 1 times: no more.
    let end = *c.knots.last().unwrap();
    refused(c.insert_knot(end), "repeated");
    // Inside, up to the degree.
    let inner = 0.5 * (c.knots[0] + end);
    let times = c.knots.iter().filter(|&&k| k == inner).count();
    for _ in times..c.degree {
        c.insert_knot(inner).unwrap();
    }
    refused(c.insert_knot(inner), "repeated");
    refused(c.insert_knot(f64::NAN), "not a number within");
    c.validate("curve").unwrap();
    for t in [0.0, 0.3, 0.5, 0.8, 1.0] {
        let u = c.knots[0] + t * (end - c.knots[0]);
        let (a, b) = (c.eval(u), before.eval(u));
        assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-12), "{a:?} {b:?}");
    }
}
