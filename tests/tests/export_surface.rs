//! The joined surface of a sample net: C0 seams, and the exact B-spline forms (members and
//! patches) against the natural splines and Coons patches they come from. Prints the figures.

use meshtwin::surface::{Net, Surface};

mod export_common;
use export_common::{built, sample};

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// A deterministic uniform generator on [0, 1) (PCG-style LCG), so runs are repeatable.
fn uniform(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    (*seed >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn export_surface_seams_are_closed() {
    let (s, surface, _) = built();
    let gap = surface.seam_gap(201);
    println!(
        "seam gap: {:.3e} m over {} seams ({} faces)",
        gap.max_gap,
        gap.seams,
        s.faces.len()
    );
    // 4 x 3 grid: 3 x 3 interior vertical edges + 4 x 2 interior horizontal ones.
    assert_eq!(gap.seams, 17);
    assert!(gap.max_gap < 1e-12, "seam gap {} m", gap.max_gap);
}

#[test]
fn export_surface_bsplines_match_coons_and_splines() {
    let (_, surface, _) = built();
    let patches = surface.patch_bsplines().unwrap();
    let mut seed = 7u64;
    let mut worst_patch: f64 = 0.0;
    for (b, p) in patches.iter().zip(&surface.patches) {
        assert_eq!((b.degree_u, b.degree_v), (3, 3));
        for _ in 0..500 {
            let (u, v) = (uniform(&mut seed), uniform(&mut seed));
            worst_patch = worst_patch.max(dist(b.eval(u, v), p.eval(u, v)));
        }
    }
    let mut worst_curve: f64 = 0.0;
    for (b, c) in surface.member_bsplines().iter().zip(&surface.curves) {
        for _ in 0..200 {
            let t = uniform(&mut seed);
            worst_curve = worst_curve.max(dist(b.eval(t), c.eval(t)));
        }
    }
    println!(
        "B-spline vs Coons: {worst_patch:.3e} m over {} patches x 500 random (u, v); \
         B-spline vs natural spline: {worst_curve:.3e} m",
        patches.len()
    );
    assert!(worst_patch < 1e-9, "{worst_patch}");
    assert!(worst_curve < 1e-9, "{worst_curve}");
}

#[test]
fn export_surface_tessellation_is_welded() {
    let (s, _, mesh) = built();
    // 9 samples per side on a 4 x 3 grid: (4 * 8 + 1) x (3 * 8 + 1) welded vertices.
    assert_eq!(mesh.positions.len(), 33 * 25);
    assert_eq!(mesh.triangles.len(), 2 * 64 * s.faces.len());
}

#[test]
fn export_surface_reports_a_face_without_edges() {
    let mut s = sample();
    // Drop the last edge (and its member): the face it bounded must be named.
    s.edges.pop();
    s.members.pop();
    let e = Surface::build(&Net {
        edges: &s.edges,
        faces: &s.faces,
        members: &s.members,
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("face 11") && e.contains("no edge joins"), "{e}");
}

#[test]
fn export_surface_grid_net_is_one_bspline_equal_to_the_patches() {
    let (_, surface, _) = built();
    let grid = surface.grid().expect("the sample net is a grid");
    assert_eq!((grid.width, grid.height), (4, 3));
    let net = surface.grid_bspline(&grid).unwrap();
    let size = surface.grid_bspline_size(&grid).unwrap();
    assert_eq!(size.count_u * size.count_v, net.count_u * net.count_v);
    assert!(size.fits(), "{size:?}");
    println!(
        "whole-net control points {} = {:.2} times the patches' {}",
        size.control_points(),
        size.control_points() as f64 / size.patch_control_points as f64,
        size.patch_control_points
    );
    let mut seed = 11u64;
    let mut worst: f64 = 0.0;
    for _ in 0..5000 {
        let (u, v) = (
            uniform(&mut seed) * grid.width as f64,
            uniform(&mut seed) * grid.height as f64,
        );
        let (f, a, b) = grid.face_at(u, v).expect("a filled grid");
        worst = worst.max(dist(net.eval(u, v), surface.patches[f].eval(a, b)));
    }
    println!(
        "whole-net B-spline ({} x {} control points) vs Coons patches: {worst:.3e} m",
        net.count_u, net.count_v
    );
    assert!(worst < 1e-9, "{worst}");
}
