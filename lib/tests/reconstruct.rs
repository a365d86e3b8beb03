//! Reconstruction on meshes: flat stays flat, symmetric in gives symmetric out, the band
//! differential chooses the bistable side, both solvers reach the same equilibrium, and a warm
//! frame reaches the one a cold solve of its readings reaches.
//!
//! Shapes with consistent readings are made by sculpting: an outer-sensor scene with a bend
//! prior is reconstructed from chosen lengths, and [`meshtwin::measure::measure`] gives the
//! band readings (outer and inner) that shape produces.

use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::measure::{displaced, measure};
use meshtwin::{
    Frame, Frames, Geometry, Options, Prior, Reading, Reconstructor, Scene, Sensors, Solver,
    Variant, reconstruct,
};

/// A frame giving every member the length `length(edge)`, straight (outer bands only when the
/// scene has no inner sensors).
fn lengths(scene: &Scene, length: impl Fn(usize) -> f64) -> Frame {
    let inner = scene.sensors == Sensors::OuterInner;
    let edges = (0..scene.edge_count())
        .map(|e| {
            let s = (length(e) - scene.module.fixed_length()) / 2.0;
            Some(Reading::from_state(
                &scene.module,
                [s, s],
                [0.0, 0.0],
                inner,
            ))
        })
        .collect();
    Frame::new(0.0, edges)
}

fn tight() -> Options {
    Options {
        tolerance: 1e-8,
        ..Options::default()
    }
}

/// A shape sculpted by lengthening members: reconstructed with outer sensors and a prior.
fn sculpt(grid: &Grid, prior: Prior, length: impl Fn(&Scene, usize) -> f64) -> (Scene, Geometry) {
    let mut g = grid.clone();
    g.sensors = Sensors::Outer;
    let mut scene = g.build().unwrap();
    scene.prior = prior;
    let frame = lengths(&scene, |e| length(&scene, e));
    let geometry = reconstruct(&scene, &frame, &tight()).unwrap();
    assert!(geometry.converged, "sculpting: {:?}", geometry.warnings);
    (scene, geometry)
}

/// A 4 x 4 net framed on all sides, gently sculpted by lengthening members, read with both
/// bands: (scene, sculpted shape, its readings).
fn gentle_net() -> (Scene, Geometry, Frame) {
    let grid = Grid::new(4, 4, 0.3, Sides::ALL);
    let (_, shape) = sculpt(&grid, Prior::Outward, |_, e| 0.31 + 0.01 * (e % 3) as f64);
    let mut inner_grid = grid.clone();
    inner_grid.sensors = Sensors::OuterInner;
    let scene = inner_grid.build().unwrap();
    let frame = measure(&scene, &shape).unwrap();
    (scene, shape, frame)
}

fn max_distance(a: &Geometry, b: &Geometry) -> f64 {
    a.vertices
        .iter()
        .zip(&b.vertices)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_flat_net_given_its_rest_lengths_stays_flat() {
    let scene = wall();
    let frame = lengths(&scene, |_| 0.30);
    let g = reconstruct(&scene, &frame, &tight()).unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    for (v, (a, b)) in g.vertices.iter().zip(&scene.vertices).enumerate() {
        for c in 0..3 {
            assert!(
                (a[c] - b[c]).abs() < 1e-7,
                "vertex {v} moved: {a:?} from {b:?}"
            );
        }
    }
    for (e, m) in g.members.iter().enumerate() {
        assert!(
            m.iter().all(|p| p[2].abs() < 1e-7),
            "member {e} left the plane"
        );
    }
    assert!(g.residuals.max_length_error < 1e-7);
    for term in ["length", "curvature", "coplanarity", "anchor"] {
        assert!(
            g.terms.iter().any(|t| t == term),
            "{term} missing from {:?}",
            g.terms
        );
    }
}

#[test]
fn terms_without_data_are_not_assembled() {
    let mut grid = Grid::new(3, 3, 0.3, Sides::ALL);
    grid.sensors = Sensors::Outer;
    let scene = grid.build().unwrap();
    let g = reconstruct(&scene, &lengths(&scene, |_| 0.31), &Options::default()).unwrap();
    assert!(g.terms.iter().any(|t| t == "bending"));
    assert!(
        !g.terms.iter().any(|t| t == "curvature" || t == "bias"),
        "{:?}",
        g.terms
    );
}

#[test]
fn mirror_symmetric_input_gives_mirror_symmetric_output() {
    let grid = Grid::new(5, 6, 0.3, Sides::ALL);
    let scene = grid.build().unwrap();
    let (width, height) = (5.0 * 0.3, 4.0 * 0.3);
    let pi = std::f64::consts::PI;
    // Symmetric about x = width / 2, not about y = height / 2.
    let shape = displaced(&scene, |[x, y, _]| {
        0.15 * (pi * x / width).sin() * (pi * y / height).sin() * (0.6 + 0.4 * y / height)
    })
    .unwrap();
    let frame = measure(&scene, &shape).unwrap();
    let g = reconstruct(&scene, &frame, &tight()).unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    let mirror = |v: usize| {
        let (i, j) = (v / grid.cols, v % grid.cols);
        grid.vertex(i, grid.cols - 1 - j)
    };
    let mut bulge = 0.0f64;
    for v in 0..g.vertices.len() {
        let (p, q) = (g.vertices[v], g.vertices[mirror(v)]);
        assert!(
            (p[0] + q[0] - width).abs() < 1e-6,
            "vertex {v}: {p:?} vs {q:?}"
        );
        assert!((p[1] - q[1]).abs() < 1e-6, "vertex {v}: {p:?} vs {q:?}");
        assert!((p[2] - q[2]).abs() < 1e-6, "vertex {v}: {p:?} vs {q:?}");
        bulge = bulge.max(p[2]);
    }
    // The input is not trivial: the mesh bulged out of its plane, toward the sensed side.
    assert!(bulge > 0.05, "largest out-of-plane offset {bulge}");
}

#[test]
fn the_band_differential_chooses_the_bistable_side() {
    let grid = Grid::new(5, 5, 0.3, Sides::ALL);
    let centre = grid.vertex(2, 2);
    let (_, up) = sculpt(&grid, Prior::Outward, |_, _| 0.32);
    assert!(
        up.vertices[centre][2] > 0.05,
        "sculpted dome: {:?}",
        up.vertices[centre]
    );
    let mut down = up.clone();
    for p in down
        .vertices
        .iter_mut()
        .chain(down.members.iter_mut().flatten())
    {
        p[2] = -p[2];
    }
    let mut inner_grid = grid.clone();
    inner_grid.sensors = Sensors::OuterInner;
    let scene = inner_grid.build().unwrap();
    for (side, shape) in [(1.0, &up), (-1.0, &down)] {
        let frame = measure(&scene, shape).unwrap();
        for solver in [Solver::Fast, Solver::Dr] {
            // From the flat start, where lengths alone cannot tell up from down.
            let g = reconstruct(&scene, &frame, &Options::for_solver(solver)).unwrap();
            let z = g.vertices[centre][2];
            assert!(
                z * side > 0.05,
                "{solver:?}, side {side}: centre at z = {z} ({:?})",
                g.warnings
            );
            let d = max_distance(&g, shape);
            assert!(
                d < 2e-3,
                "{solver:?}, side {side}: {d} m from the sensed shape"
            );
        }
    }
}

#[test]
fn both_solvers_reach_the_same_equilibrium() {
    let (scene, shape, frame) = gentle_net();
    // The same start for both: the coarse pass's geometry; then each solver refines it.
    let start = reconstruct(
        &scene,
        &frame,
        &Options {
            variant: Variant::Coarse,
            ..tight()
        },
    )
    .unwrap();
    let refine = |solver: Solver| {
        let mut r = Reconstructor::new(scene.clone());
        r.warm_start_from(&start, Variant::Full).unwrap();
        r.solve(
            &frame,
            &Options {
                tolerance: 1e-8,
                ..Options::for_solver(solver)
            },
        )
        .unwrap()
    };
    let fast = refine(Solver::Fast);
    let dr = refine(Solver::Dr);
    assert!(
        fast.converged && dr.converged,
        "{:?} {:?}",
        fast.warnings,
        dr.warnings
    );
    let mut worst = 0.0f64;
    for (m1, m2) in fast.members.iter().zip(&dr.members) {
        for (p, q) in m1.iter().zip(m2) {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
            worst = worst.max(d);
        }
    }
    assert!(
        worst < 1e-5,
        "solvers differ by {worst} m (fast {} m, dr {} m from the sensed shape; start {} m)",
        max_distance(&fast, &shape),
        max_distance(&dr, &shape),
        max_distance(&start, &shape)
    );
    assert!(dr.iterations > fast.iterations);
}

#[test]
fn frozen_frames_land_near_the_linked_equilibrium_on_a_gentle_net() {
    // A gently sculpted net, read with both bands: the frozen frames' fixed point is close to
    // the linked frames' minimum there, and the linked answer has the lower energy (it is the
    // minimum of the energy both evaluate at their own end).
    let (scene, _, frame) = gentle_net();
    let solve =
        |frames: Frames| reconstruct(&scene, &frame, &Options { frames, ..tight() }).unwrap();
    let linked = solve(Frames::Linked);
    let frozen = solve(Frames::Frozen);
    assert!(
        linked.converged && frozen.converged,
        "{:?} {:?}",
        linked.warnings,
        frozen.warnings
    );
    let d = max_distance(&linked, &frozen);
    assert!(d < 1e-3, "frozen and linked frames differ by {d} m");
    let energy = |g: &Geometry| g.residuals.terms.values().map(|t| t.energy).sum::<f64>();
    assert!(
        energy(&linked) <= energy(&frozen) * (1.0 + 1e-9),
        "linked {} J, frozen {} J",
        energy(&linked),
        energy(&frozen)
    );
}

#[test]
fn the_exported_refinement_problem_is_the_one_solved() {
    let scene = wall();
    let shape = displaced(&scene, |[x, y, _]| {
        0.1 * (std::f64::consts::PI * x / 1.5).sin() * (1.0 - y / 1.8)
    })
    .unwrap();
    let frame = measure(&scene, &shape).unwrap();
    let mut r = Reconstructor::new(scene.clone());
    let problem = r.refinement_problem(&frame, &Options::default()).unwrap();
    assert_eq!(problem.format, meshtwin::solve::PROBLEM_FORMAT);
    assert_eq!(problem.vertex_count, scene.vertices.len());
    for &a in &scene.anchors {
        assert!(problem.fixed[a], "anchor {a} is fixed");
    }
    // Exporting leaves the reconstructor as it was: its next solve is the cold one.
    let g = r.solve(&frame, &Options::default()).unwrap();
    let cold = reconstruct(&scene, &frame, &Options::default()).unwrap();
    assert!(max_distance(&g, &cold) < 1e-12);
    assert!(g.converged);
    // The solution's particles (vertices, then each member's interior points in edge order)
    // lower the exported energy to what the solver reports.
    let mut x = g.vertices.clone();
    for m in &g.members {
        x.extend_from_slice(&m[1..m.len() - 1]);
    }
    assert_eq!(x.len(), problem.particles.len());
    let start = problem.energy_at(&problem.particles).unwrap();
    let end = problem.energy_at(&x).unwrap();
    let reported: f64 = g.residuals.terms.values().map(|t| t.energy).sum();
    // The displaced shape is no equilibrium of the model: what its readings ask of the bend
    // and turning rows is not all met (about 4 J of 3 260 remain).
    assert!(end < 1e-2 * start, "energy {start} -> {end}");
    assert!(
        (end - reported).abs() <= 1e-6 * start + 1e-3 * reported,
        "exported energy {end} vs reported {reported}"
    );
    // A wrong particle count is refused, not evaluated.
    assert!(problem.energy_at(&x[1..]).is_none());
}

/// The wall bulged by `amount` times 8 cm in its lower middle, as readings.
fn bulged_wall(scene: &Scene, amount: f64) -> Frame {
    let shape = displaced(scene, |p| {
        let d2 = (p[0] - 0.75).powi(2) + p[1].powi(2);
        amount * 0.08 * (-d2 / 0.3).exp()
    })
    .unwrap();
    measure(scene, &shape).unwrap()
}

/// The wall, the readings of its bulge at 90 % and 100 %, and a reconstructor that has solved
/// the 90 % frame (converged), with that answer: the start of a stream.
fn wall_after_its_first_frame() -> (Scene, Frame, Frame, Reconstructor, Geometry) {
    let scene = wall();
    let (before, after) = (bulged_wall(&scene, 0.9), bulged_wall(&scene, 1.0));
    let mut r = Reconstructor::new(scene.clone());
    let first = r.solve(&before, &Options::default()).unwrap();
    assert!(first.converged, "{:?}", first.warnings);
    (scene, before, after, r, first)
}

#[test]
fn a_warm_frame_lands_where_a_cold_solve_of_its_readings_lands() {
    // A warm frame starts from the last answer and its multipliers, runs its one multiplier
    // round only to a millimetre and leaves the rest to the physical problem: on a scene its
    // readings determine (the wall, framed on three sides), it must end where a new
    // reconstructor ends from the same readings, and sooner.
    let (scene, _, after, mut r, _) = wall_after_its_first_frame();
    let warm = r.solve(&after, &Options::default()).unwrap();
    let cold = Reconstructor::new(scene)
        .solve(&after, &Options::default())
        .unwrap();
    assert!(warm.converged, "{:?}", warm.warnings);
    assert!(cold.converged, "{:?}", cold.warnings);
    let apart = max_distance(&warm, &cold);
    assert!(apart < 1e-6, "warm and cold answers {apart} m apart");
    assert!(
        warm.iterations < cold.iterations,
        "warm {} iterations, cold {}",
        warm.iterations,
        cold.iterations
    );
}

#[test]
fn a_restored_checkpoint_solves_the_next_frame_as_the_stream_would() {
    let (_, _, after, mut r, _) = wall_after_its_first_frame();
    // The next frame misses a reading: the module's last sensed state is part of the state.
    let mut after_missing = after.clone();
    after_missing.edges[7] = None;
    let checkpoint = r.checkpoint();
    let streamed = r.solve(&after_missing, &Options::default()).unwrap();
    assert!(streamed.converged, "{:?}", streamed.warnings);
    // Other frames move the state on; the checkpoint puts it back.
    r.solve(&after, &Options::default()).unwrap();
    r.reset();
    r.restore(&checkpoint).unwrap();
    let again = r.solve(&after_missing, &Options::default()).unwrap();
    assert_eq!(again.iterations, streamed.iterations);
    assert_eq!(again.vertices, streamed.vertices);
    assert_eq!(again.members, streamed.members);
    // A checkpoint of another scene is refused, and the reconstructor still solves its own
    // scene as a new one does.
    let grid = Grid::new(3, 3, 0.3, Sides::ALL).build().unwrap();
    let flat = lengths(&grid, |_| 0.30);
    let mut other = Reconstructor::new(grid.clone());
    let err = other.restore(&checkpoint).unwrap_err().to_string();
    assert!(
        err.contains("checkpoint") && err.contains("another scene"),
        "{err}"
    );
    let after_refusal = other.solve(&flat, &Options::default()).unwrap();
    let fresh = Reconstructor::new(grid)
        .solve(&flat, &Options::default())
        .unwrap();
    assert_eq!(after_refusal.vertices, fresh.vertices);
    assert_eq!(after_refusal.iterations, fresh.iterations);
}

#[test]
fn a_repeated_frame_returns_the_last_converged_answer_and_a_changed_one_is_solved() {
    let (scene, before, after, mut r, first) = wall_after_its_first_frame();
    assert!(first.iterations > 0);
    // The same readings at a later time: the answer is kept, not solved again.
    let mut later = before.clone();
    later.t += 1.0 / 60.0;
    let repeated = r.solve(&later, &Options::default()).unwrap();
    assert_eq!(repeated.iterations, 0);
    assert_eq!(repeated.vertices, first.vertices);
    assert_eq!(repeated.members, first.members);
    assert_eq!(repeated.residuals, first.residuals);
    // Other options, a reading gone missing (its last state kept, at a weak weight) or a
    // changed reading are solved.
    // (Each solve converged, so that the next one could have been answered from it.)
    let other = r.solve(&later, &tight()).unwrap();
    assert!(other.converged && other.iterations > 0);
    let mut missing = before.clone();
    missing.edges[7] = None;
    let gone = r.solve(&missing, &tight()).unwrap();
    assert!(
        gone.warnings.iter().any(|w| w.contains("gave no reading")),
        "{:?}",
        gone.warnings
    );
    assert!(gone.converged && gone.iterations > 0);
    let moved = r.solve(&after, &tight()).unwrap();
    assert!(moved.converged && moved.iterations > 0);
    assert!(max_distance(&moved, &first) > 1e-3);
    // A warm start from a geometry given from outside, or a reset, forgets the last answer.
    r.warm_start_from(&moved, Variant::Full).unwrap();
    assert!(r.solve(&after, &tight()).unwrap().iterations > 0);
    r.reset();
    assert!(r.solve(&after, &tight()).unwrap().iterations > 0);
    // Exporting the refinement problem solves nothing it could keep, and keeps what it had.
    r.refinement_problem(&after, &tight()).unwrap();
    assert_eq!(r.solve(&after, &tight()).unwrap().iterations, 0);
    // A restored checkpoint brings back what was last solved with it.
    let checkpoint = r.checkpoint();
    r.solve(&before, &tight()).unwrap();
    r.restore(&checkpoint).unwrap();
    let kept = r.solve(&after, &tight()).unwrap();
    assert_eq!(kept.iterations, 0);
    assert_eq!(kept.vertices, r.solve(&after, &tight()).unwrap().vertices);
    // Another reconstructor, of a scene with the same counts moved by half a metre, takes the
    // checkpoint as a warm start only: it solves its own scene.
    let mut shifted = scene.clone();
    for v in &mut shifted.vertices {
        v[2] += 0.5;
    }
    let mut elsewhere = Reconstructor::new(shifted.clone());
    elsewhere.restore(&checkpoint).unwrap();
    let own = elsewhere.solve(&after, &tight()).unwrap();
    assert!(own.converged && own.iterations > 0);
    let fresh = Reconstructor::new(shifted).solve(&after, &tight()).unwrap();
    assert!(
        max_distance(&own, &fresh) < 1e-4,
        "{}",
        max_distance(&own, &fresh)
    );
    // An answer that did not converge is carried on by the next, identical, frame.
    let mut r = Reconstructor::new(scene);
    let short = Options {
        max_iterations: 2,
        ..Options::default()
    };
    let cut = r.solve(&after, &short).unwrap();
    assert!(!cut.converged);
    let carried = r.solve(&after, &short).unwrap();
    assert!(carried.iterations > 0);
    assert!(max_distance(&carried, &cut) > 0.0);
}

#[test]
fn options_no_solve_can_run_with_are_refused() {
    let scene = Grid::new(3, 3, 0.3, Sides::default()).build().unwrap();
    let frame = lengths(&scene, |_| 0.3);
    for (tolerance, budget) in [
        (0.0, 200),
        (-1e-6, 200),
        (f64::NAN, 200),
        (f64::INFINITY, 200),
        (1e-6, 0),
    ] {
        let options = Options {
            tolerance,
            max_iterations: budget,
            ..Options::default()
        };
        let err = reconstruct(&scene, &frame, &options).unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("tolerance") || text.contains("iteration budget"),
            "{tolerance} / {budget}: {text}"
        );
    }
    assert!(reconstruct(&scene, &frame, &Options::default()).is_ok());
}

/// A T-Module between two anchored cylinders 0.30 m apart whose bands both read straight and
/// 1 cm longer than the anchors leave room for. Lying straight, as the refinement starts it,
/// its rigid parts are compressed and nothing pulls it to either side: a saddle, which the
/// solver used to certify with the lengths unmet. It bows out instead and meets them.
#[test]
fn a_member_read_longer_than_its_anchors_allow_bows_out_and_meets_its_lengths() {
    let scene = Scene::new(
        vec![[0.0, 0.0, 0.0], [0.30, 0.0, 0.0]],
        Some(&[[0, 1]]),
        &[],
        vec![0, 1],
        Sensors::OuterInner,
        meshtwin::ModuleParams::default(),
    )
    .unwrap();
    let frame = lengths(&scene, |_| 0.31);
    let g = reconstruct(&scene, &frame, &tight()).unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    assert!(
        g.residuals.max_length_error < 1e-4,
        "length error {} m: {:?}",
        g.residuals.max_length_error,
        g.warnings
    );
    assert!(g.warnings.is_empty(), "{:?}", g.warnings);
    // Off its chord (the x axis) by centimetres: a 31 cm arc over a 30 cm chord rises about
    // 3.4 cm as a circular arc would.
    let rise = g.members[0]
        .iter()
        .map(|p| (p[1] * p[1] + p[2] * p[2]).sqrt())
        .fold(0.0, f64::max);
    assert!(rise > 0.01, "rise {rise} m");
}

#[test]
fn readings_beyond_the_modules_travel_are_solved_and_flagged_in_a_few_lines() {
    let scene = wall();
    let p = scene.module.clone();
    let mut frame = bulged_wall(&scene, 1.0);
    let plain = reconstruct(&scene, &frame, &Options::default()).unwrap();
    assert!(
        !plain.warnings.iter().any(|w| w.contains("travel")),
        "{:?}",
        plain.warnings
    );
    // Five members' outer band on side a read 3 cm past the travel, one 8 cm, as no ladder
    // can; the frame holds them (twice the travel is the bound).
    for e in 0..6 {
        if let Some(Reading::Bands { outer, .. }) = frame.edges[e].as_mut() {
            outer[0] = p.travel() + if e == 4 { 0.08 } else { 0.03 };
        }
    }
    let g = reconstruct(&scene, &frame, &Options::default()).unwrap();
    let travel: Vec<&String> = g.warnings.iter().filter(|w| w.contains("travel")).collect();
    assert_eq!(travel.len(), 1, "{:?}", g.warnings);
    let w = travel[0];
    assert!(
        w.starts_with("6 band extensions of 6 modules lie outside the module's travel"),
        "{w}"
    );
    assert!(w.contains("edge 0 outer side a 0.2000 m"), "{w}");
    assert!(w.contains("and 3 more"), "{w}");
    assert!(
        w.contains("the farthest edge 4's outer band on side a, 0.2500 m"),
        "{w}"
    );
    // A length reading outside the module range (but held) is flagged the same way, once.
    let mut long = bulged_wall(&scene, 1.0);
    for e in 0..10 {
        long.edges[e] = Some(Reading::Length { length: 0.6 });
    }
    let g = reconstruct(&scene, &long, &Options::default()).unwrap();
    let lengths: Vec<&String> = g
        .warnings
        .iter()
        .filter(|w| w.contains("outside the module range"))
        .collect();
    assert_eq!(lengths.len(), 1, "{:?}", g.warnings);
    assert!(
        lengths[0].starts_with("10 of 54 modules read a length outside the module range")
            && lengths[0].contains("edge 0 0.6000 m")
            && lengths[0].contains("and 7 more"),
        "{}",
        lengths[0]
    );
}

#[test]
fn readings_at_the_travel_as_the_ladder_decodes_them_are_not_flagged() {
    // A band at its hard stop, extended the whole travel, lies in the 2 mm ladder cell that
    // starts there and reads as that cell's centre, half a cell past the travel (the
    // firmware's `cell_centre_um`, the rod truth's ladder): an honest reading, not one "no
    // T-Module reads". Two such spans make a length a whole cell past `max_length`.
    let scene = wall();
    let p = scene.module.clone();
    let half_cell = 0.5 * meshtwin::sensing::LADDER_RESOLUTION;
    let mut frame = bulged_wall(&scene, 1.0);
    for e in 0..3 {
        frame.edges[e] = Some(Reading::Bands {
            outer: [p.travel() + half_cell; 2],
            inner: Some([p.travel() + half_cell; 2]),
        });
    }
    // And at the other end, as far below zero.
    frame.edges[3] = Some(Reading::Bands {
        outer: [-half_cell; 2],
        inner: Some([-half_cell; 2]),
    });
    let g = reconstruct(&scene, &frame, &Options::default()).unwrap();
    assert!(
        !g.warnings
            .iter()
            .any(|w| w.contains("travel") || w.contains("outside the module range")),
        "{:?}",
        g.warnings
    );
    // A cell farther, no ladder reads it: still flagged, both the bands and the length.
    for e in 0..3 {
        frame.edges[e] = Some(Reading::Bands {
            outer: [p.travel() + 3.0 * half_cell; 2],
            inner: Some([p.travel() + 3.0 * half_cell; 2]),
        });
    }
    let g = reconstruct(&scene, &frame, &Options::default()).unwrap();
    assert!(
        g.warnings
            .iter()
            .any(|w| w
                .starts_with("12 band extensions of 3 modules lie outside the module's travel")),
        "{:?}",
        g.warnings
    );
    assert!(
        g.warnings
            .iter()
            .any(|w| w.starts_with("3 of 54 modules read a length outside the module range")),
        "{:?}",
        g.warnings
    );
}

#[test]
fn a_geometry_reconstructed_from_a_long_length_reading_can_be_measured() {
    // A length a frame holds reconstructs to a member whose readings a frame holds: before,
    // a frame held lengths up to twice max_length, whose geometry measure then refused.
    let grid = Grid::new(3, 3, 0.3, Sides::ALL);
    let mut g = grid.clone();
    g.sensors = Sensors::Outer;
    let scene = g.build().unwrap();
    let longest = scene.module.max_length + 2.0 * scene.module.travel();
    let mut frame = lengths(&scene, |_| 0.3);
    frame.edges[3] = Some(Reading::Length {
        length: longest - 0.01,
    });
    let geometry = reconstruct(&scene, &frame, &Options::default()).unwrap();
    let measured = measure(&scene, &geometry).unwrap();
    let back = measured.edges[3].as_ref().unwrap().sensed(&scene.module);
    assert!(
        (back.length(&scene.module) - (longest - 0.01)).abs() < 1e-3,
        "{:?}",
        back
    );
    let mut too_long = frame.clone();
    too_long.edges[3] = Some(Reading::Length {
        length: longest + 0.01,
    });
    let err = reconstruct(&scene, &too_long, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("frame edge 3"), "{err}");
}

/// The tester's twisted face (`f 1 2 3 4` over (0, 0), (0.3, 0), (0, 0.3), (0.3, 0.3), every
/// band at 5 cm) converges with its vertices 80 mm or more apart and its corners near 14 deg,
/// members 1 and 3 crossing a fraction of a millimetre apart: it used to be returned without
/// a word; the geometry now says that it passes through itself, naming the members.
#[test]
fn a_face_twisted_through_itself_is_flagged_naming_its_crossing_members() {
    let scene = meshtwin::generate::obj_scene(
        "v 0 0 0\nv 0.3 0 0\nv 0 0.3 0\nv 0.3 0.3 0\nf 1 2 3 4\n".as_bytes(),
        1.0,
        vec![0, 1],
        Sensors::OuterInner,
        meshtwin::ModuleParams::default(),
    )
    .unwrap();
    let band = r#"{"outer": [0.05, 0.05], "inner": [0.05, 0.05]}"#;
    let frame = Frame::read(
        format!(r#"{{"format": "meshtwin/frame@1", "edges": [{band}, {band}, {band}, {band}]}}"#)
            .as_bytes(),
    )
    .unwrap();
    let g = reconstruct(&scene, &frame, &Options::default()).unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    let crossing: Vec<&String> = g
        .warnings
        .iter()
        .filter(|w| w.contains("opposite members come closer than two cylinder radii"))
        .collect();
    assert_eq!(crossing.len(), 1, "{:?}", g.warnings);
    assert!(
        crossing[0].starts_with("the form passes through itself: 1 face(s)")
            && crossing[0].contains("face 0, members 1 and 3: "),
        "{crossing:?}"
    );
}

/// Two frames of the demo's stream (`meshtwin demo --frames 30`): the wall sculpted by the
/// demo's person, read through the simulated serial mesh (`SerialSource::simulated`), saved
/// as the bridge gave them. The second, solved warm from the first's answer, sits where
/// compressed members leave the full matrix indefinite: its tension-only steps were 0.02 to
/// 0.04 mm long and the energy fell two to four times what they predicted, and it ran out of
/// its 200 iterations (256 to converge) until such steps were extended along their direction
/// (`docs/bench.md`, "Steps the matrix gets wrong").
#[test]
fn a_warm_frame_on_tension_only_steps_converges_within_the_default_budget() {
    let read = |name: &str| {
        let path = format!("{}/tests/data/frames/{name}", env!("CARGO_MANIFEST_DIR"));
        Frame::read(std::fs::read(&path).unwrap().as_slice()).unwrap()
    };
    let options = Options::default();
    let mut r = Reconstructor::new(wall());
    let first = r
        .solve(&read("demo-wall-30-frame0.json"), &options)
        .unwrap();
    assert!(first.converged, "{:?}", first.warnings);
    let second = r
        .solve(&read("demo-wall-30-frame1.json"), &options)
        .unwrap();
    assert!(
        second.converged && second.iterations <= options.max_iterations,
        "{} iterations: {:?}",
        second.iterations,
        second.warnings
    );
    // The warm answer is the cold one.
    let cold = Reconstructor::new(wall())
        .solve(&read("demo-wall-30-frame1.json"), &options)
        .unwrap();
    assert!(cold.converged);
    assert!(
        max_distance(&second, &cold) < 1e-5,
        "{} m apart",
        max_distance(&second, &cold)
    );
}
