//! Geometries of the wall for the tests.

#![allow(dead_code)]

use std::f64::consts::PI;

use meshtwin::measure::{displaced, measure};
use meshtwin::{Geometry, Options, Reconstructor, Scene};

/// The wall's designed surface with a bulge of `amplitude` metres, low on the wall (as the
/// mirror's scripted sculptor makes it).
pub fn designed(scene: &Scene, amplitude: f64) -> Geometry {
    let (mut w, mut h) = (1e-3f64, 1e-3f64);
    for v in &scene.vertices {
        w = w.max(v[0]);
        h = h.max(v[1]);
    }
    displaced(scene, |[x, y, _]| {
        amplitude * (PI * x / w).sin() * (PI * (h - y) / (2.0 * h)).sin().powi(2)
    })
    .expect("the wall displaces")
}

/// Reconstructions of the designed bulges `amplitudes`, in order, warm-started.
pub fn reconstructed(scene: &Scene, amplitudes: &[f64]) -> Vec<Geometry> {
    let mut rec = Reconstructor::new(scene.clone());
    amplitudes
        .iter()
        .map(|&a| {
            let frame = measure(scene, &designed(scene, a)).expect("the wall measures");
            let g = rec
                .solve(&frame, &Options::default())
                .expect("the wall reconstructs");
            assert!(g.converged, "the reconstruction of a {a} m bulge converged");
            g
        })
        .collect()
}
