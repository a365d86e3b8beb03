//! Gravity in the refinement (`Options::gravity`): a framed level net sags under its weight,
//! mirrored when the load is reversed, converged and finite; nothing changes without it; bad
//! settings and the export are refused naming the option.

use meshtwin::generate::{Grid, Sides};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Gravity, Options, Reconstructor};

fn framed_net() -> (meshtwin::Scene, meshtwin::Frame) {
    let scene = Grid::new(4, 4, 0.3, Sides::ALL).build().unwrap();
    let flat = displaced(&scene, |_| 0.0).unwrap();
    let frame = measure(&scene, &flat).unwrap();
    (scene, frame)
}

fn solve(scene: &meshtwin::Scene, frame: &meshtwin::Frame, gravity: Option<Gravity>) -> Vec<f64> {
    let options = Options {
        gravity,
        ..Options::default()
    };
    let g = Reconstructor::new(scene.clone())
        .solve(frame, &options)
        .unwrap();
    assert!(g.converged, "{:?}", g.warnings);
    assert!(g.vertices.iter().flatten().all(|c| c.is_finite()));
    // Heights of the free vertices.
    g.vertices
        .iter()
        .enumerate()
        .filter(|(v, _)| !scene.is_anchor(*v))
        .map(|(_, p)| p[2])
        .collect()
}

#[test]
fn a_framed_level_net_sags_under_its_weight_and_rises_under_the_reverse() {
    let (scene, frame) = framed_net();
    let weightless = solve(&scene, &frame, None);
    assert!(weightless.iter().all(|z| z.abs() < 1e-6), "{weightless:?}");
    let mut heavy = Gravity::bands_only([0.0, 0.0, -9.81]);
    heavy.guide_mass = 0.5;
    heavy.cylinder_mass = 0.5;
    let down = solve(&scene, &frame, Some(heavy));
    let up = solve(
        &scene,
        &frame,
        Some(Gravity {
            acceleration: [0.0, 0.0, 9.81],
            ..heavy
        }),
    );
    // Every free vertex goes down, measurably, and the reversed load mirrors it.
    assert!(down.iter().all(|z| *z < -1e-4), "{down:?}");
    for (d, u) in down.iter().zip(&up) {
        assert!((d + u).abs() < 1e-3 * d.abs() + 1e-6, "down {d}, up {u}");
    }
    // Heavier sags further.
    heavy.guide_mass = 1.0;
    let further = solve(&scene, &frame, Some(heavy));
    let lowest = |zs: &[f64]| zs.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(lowest(&further) < lowest(&down));
}

#[test]
fn bad_gravity_and_its_export_are_refused_naming_the_option() {
    let (scene, frame) = framed_net();
    let mut r = Reconstructor::new(scene);
    for bad in [
        Gravity::bands_only([0.0, f64::NAN, 0.0]),
        Gravity {
            guide_mass: -1.0,
            ..Gravity::bands_only([0.0, 0.0, -9.81])
        },
        Gravity {
            band_mass_per_metre: f64::INFINITY,
            ..Gravity::bands_only([0.0, 0.0, -9.81])
        },
    ] {
        let options = Options {
            gravity: Some(bad),
            ..Options::default()
        };
        let err = r.solve(&frame, &options).unwrap_err().to_string();
        assert!(err.contains("options gravity"), "{err}");
    }
    let options = Options {
        gravity: Some(Gravity::bands_only([0.0, 0.0, -9.81])),
        ..Options::default()
    };
    let err = r
        .refinement_problem(&frame, &options)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("options gravity") && err.contains("linear potential"),
        "{err}"
    );
}
