//! The softest-mode report (`Options::softest_mode`): a cylinder anchored only at its bottom
//! ring twists without its readings seeing it; the paper's wall, anchored on three sides, is
//! held, and the readings' quantisation moves it along its softest motion as far as the report
//! says.
//!
//! Readings come from `measure` of a `displaced` designed surface (not an equilibrium of the
//! model): the report is about the answer the model gives for them, whatever it is.

use meshtwin::generate::{cylinder, wall};
use meshtwin::geometry::SoftMode;
use meshtwin::measure::{displaced, measure};
use meshtwin::{Geometry, Options, Reading, Reconstructor, Scene, Variant, reconstruct};

fn solve(scene: &Scene, offset: impl Fn([f64; 3]) -> f64, softest_mode: bool) -> Geometry {
    let target = displaced(scene, offset).unwrap();
    let frame = measure(scene, &target).unwrap();
    reconstruct(
        scene,
        &frame,
        &Options {
            softest_mode,
            ..Options::default()
        },
    )
    .unwrap()
}

/// The scene's cylinder as a smooth one: ring members along the circle, the others straight,
/// every member's points where its layout puts them along its arc.
fn smooth_cylinder(scene: &Scene, radius: f64) -> Geometry {
    let p = &scene.module;
    let members = scene
        .topology()
        .edges()
        .iter()
        .map(|e| {
            let [a, b] = e.vertices;
            let (pa, pb) = (scene.vertices[a], scene.vertices[b]);
            let ring = (pa[2] - pb[2]).abs() < 1e-9;
            let ta = pa[1].atan2(pa[0]);
            let mut turn = pb[1].atan2(pb[0]) - ta;
            if turn > std::f64::consts::PI {
                turn -= std::f64::consts::TAU;
            }
            if turn < -std::f64::consts::PI {
                turn += std::f64::consts::TAU;
            }
            let arc = if ring {
                radius * turn.abs()
            } else {
                (0..3).map(|k| (pb[k] - pa[k]).powi(2)).sum::<f64>().sqrt()
            };
            let point = |f: f64| {
                if ring {
                    let t = ta + f * turn;
                    [radius * t.cos(), radius * t.sin(), pa[2]]
                } else {
                    [0, 1, 2].map(|k| pa[k] + f * (pb[k] - pa[k]))
                }
            };
            let span = (arc - p.fixed_length()) / 2.0;
            let mut along = 0.0;
            let mut points = vec![point(0.0)];
            for (_, len) in p.layout(span, span).segments {
                along += len;
                points.push(point(along / arc));
            }
            points
        })
        .collect();
    Geometry::of_shape(scene.vertices.clone(), members)
}

#[test]
fn a_cylinder_free_at_its_top_twists_unseen_by_its_readings() {
    let scene = cylinder(4, 12, 0.6, 0.3).unwrap();
    let frame = measure(&scene, &smooth_cylinder(&scene, 0.6)).unwrap();
    let g = reconstruct(
        &scene,
        &frame,
        &Options {
            softest_mode: true,
            ..Options::default()
        },
    )
    .unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    let mode = g.residuals.softest_mode.as_ref().expect("asked for");
    assert!(mode.converged, "{mode:?}");
    assert!(mode.stiffness.is_finite() && mode.stiffness > 0.0);
    // The anchored ring stays; the motion is a twist: the upper rings turn about the axis.
    for m in &mode.vertex_motion[..12] {
        assert_eq!(*m, [0.0; 3]);
    }
    let (mut around, mut other) = (0.0, 0.0);
    for v in 12..48 {
        let (p, m) = (g.vertices[v], mode.vertex_motion[v]);
        let r = p[0].hypot(p[1]);
        let t = [-p[1] / r, p[0] / r, 0.0];
        let along = m[0] * t[0] + m[1] * t[1];
        around += along * along;
        other += m.iter().map(|c| c * c).sum::<f64>() - along * along;
    }
    assert!(around > 4.0 * other, "around {around}, other {other}");
    // The readings hardly see it, and the result says so.
    assert!(mode.reading_change_ratio < 1e-3, "{mode:?}");
    assert!(
        mode.undetermined_mm.is_none_or(|mm| mm > SoftMode::WARN_MM),
        "{mode:?}"
    );
    assert!(
        mode.is_undetermined() && mode.warning().is_some(),
        "{mode:?}"
    );
    assert!(
        g.warnings.iter().any(|w| w.contains("undetermined")),
        "{:?}",
        g.warnings
    );
}

#[test]
fn the_anchored_walls_softest_motion_is_seen_at_first_order_and_held() {
    let scene = wall();
    let g = solve(
        &scene,
        |[x, y, _]| 0.1 * (-((x - 0.75).powi(2) + (y - 0.75).powi(2)) / 0.2).exp(),
        true,
    );
    assert!(g.converged, "{:?}", g.warnings);
    let mode = g.residuals.softest_mode.as_ref().expect("asked for");
    assert!(mode.converged, "{mode:?}");
    // Unlike the free cylinder's twist, the readings see the wall's softest motion at first
    // order (a flap of its free lower edge, about 0.02 mm of band per mm of motion with the
    // span turning rows: `docs/bench.md`, "Softest motion"), and the energy holds it with
    // tens of thousands of times the twist's stiffness (0.008 J/m^2 there).
    let mm = mode
        .undetermined_mm
        .expect("the readings see it at first order");
    assert!(mm.is_finite() && mm > 0.0, "{mode:?}");
    assert!(mode.reading_change_ratio > 1e-3, "{mode:?}");
    assert!(mode.stiffness > 100.0, "{mode:?}");
    let free_edge = [1, 2, 3, 4];
    assert!(free_edge.contains(&mode.largest_vertex), "{mode:?}");
    // The warning is the mode's own verdict, no more and no less.
    assert_eq!(
        g.warnings.iter().any(|w| w.contains("undetermined")),
        mode.is_undetermined(),
        "{:?}",
        g.warnings
    );
    assert_eq!(mode.warning().is_some(), mode.is_undetermined());
    // The direction is scaled to 1 at its largest vertex.
    let largest = mode.vertex_motion[mode.largest_vertex];
    let n = largest.iter().map(|c| c * c).sum::<f64>().sqrt();
    assert!((n - 1.0).abs() < 1e-12, "{n}");
}

/// The report's first-order estimate of how far the readings' quantisation moves the answer
/// along its softest motion, against the answers themselves: readings put off by independent
/// uniform errors within a ladder cell, each reconstructed from the answer, their moves
/// projected on the motion. On this wall the estimate is 21.6 mm RMS and twelve perturbed
/// solves move 7.0 mm RMS: the linear estimate errs on the side of warning (the energy is
/// not quadratic over a ladder cell's worth of the motion), within a small factor.
#[test]
fn the_quantisation_estimate_bounds_perturbed_solves() {
    let scene = wall();
    let target = displaced(&scene, |[x, y, _]| {
        0.1 * (-((x - 0.75).powi(2) + (y - 0.75).powi(2)) / 0.2).exp()
    })
    .unwrap();
    let frame = measure(&scene, &target).unwrap();
    let options = Options {
        softest_mode: true,
        ..Options::default()
    };
    let g = reconstruct(&scene, &frame, &options).unwrap();
    let mode = g.residuals.softest_mode.clone().expect("asked for");
    let estimate = mode.quantisation_mm.expect("computed");
    let v = &mode.vertex_motion;
    let vv: f64 = v.iter().flatten().map(|c| c * c).sum();
    // A fixed linear congruential sequence: uniform in [-1/2, 1/2) cell.
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * meshtwin::sensing::LADDER_RESOLUTION
    };
    let samples = 12;
    let mut sum = 0.0;
    for _ in 0..samples {
        let mut noisy = frame.clone();
        for r in noisy.edges.iter_mut().flatten() {
            if let Reading::Bands { outer, inner } = r {
                for x in outer.iter_mut().chain(inner.iter_mut().flatten()) {
                    *x += next();
                }
            }
        }
        let mut rec = Reconstructor::new(scene.clone());
        rec.warm_start_from(&g, Variant::Full).unwrap();
        let h = rec.solve(&noisy, &Options::default()).unwrap();
        assert!(h.converged, "{:?}", h.warnings);
        // Amplitude along the motion, in the motion's scale (1 at its largest vertex).
        let along: f64 = h
            .vertices
            .iter()
            .zip(&g.vertices)
            .zip(v)
            .map(|((a, b), m)| (0..3).map(|k| (a[k] - b[k]) * m[k]).sum::<f64>())
            .sum::<f64>()
            / vv;
        sum += along * along;
    }
    let measured = (sum / samples as f64).sqrt() * 1e3;
    assert!(
        measured > 0.0 && estimate > 0.8 * measured && estimate < 5.0 * measured,
        "measured {measured:.2} mm RMS against the estimate {estimate:.2} mm"
    );
}

#[test]
fn the_mode_is_left_out_unless_asked_for() {
    let scene = wall();
    let g = solve(&scene, |_| 0.0, false);
    assert!(g.residuals.softest_mode.is_none());
    // And the geometry document then carries no such field.
    let mut out = Vec::new();
    g.write(&mut out).unwrap();
    assert!(!String::from_utf8(out).unwrap().contains("softest_mode"));
}
