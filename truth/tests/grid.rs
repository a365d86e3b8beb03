//! Bent states of small anchored nets from a flat start: a bulge (both ways), a saddle, and a
//! random framed grid whose stiffening must be split to converge.

use meshtwin_truth::{
    BandExtensions, GridAnchors, PhysicsOptions, TruthModule, TruthScene, grid_scene, simulate,
};

const ALL: GridAnchors = GridAnchors {
    top: true,
    bottom: true,
    left: true,
    right: true,
};

/// 3 x 3 vertices, anchored all round: the centre vertex and its four members are free.
fn net() -> (TruthScene, f64) {
    let m = TruthModule::default();
    let e0 = 0.04;
    let spacing = 2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + e0);
    (grid_scene(3, 3, spacing, ALL, true, m), e0)
}

/// An S-shaped member: the span at the anchored end curves toward the inner side, the span at
/// the free end toward the outer side (`k > 0`), so the member rises from a level anchor to a
/// level free vertex; `k < 0` mirrors it.
fn s_shape(e0: f64, k: f64, anchor_is_a: bool) -> BandExtensions {
    let (concave_o, concave_i) = (e0 + 0.02 - k, e0 + 0.02 + k);
    let (convex_o, convex_i) = (e0 + 0.02 + k, e0 + 0.02 - k);
    if anchor_is_a {
        BandExtensions {
            outer_a: concave_o,
            inner_a: concave_i,
            outer_b: convex_o,
            inner_b: convex_i,
        }
    } else {
        BandExtensions {
            outer_a: convex_o,
            inner_a: convex_i,
            outer_b: concave_o,
            inner_b: concave_i,
        }
    }
}

#[test]
fn band_differential_decides_the_side_of_a_bulge() {
    let (scene, e0) = net();
    assert_eq!(scene.edges.len(), 4);
    let centre = 4;
    let opts = PhysicsOptions::default();
    let set = |k: f64| -> Vec<BandExtensions> {
        scene
            .edges
            .iter()
            .map(|&[a, _]| s_shape(e0, k, scene.anchors.contains(&a)))
            .collect()
    };
    let a = simulate(&scene, &set(0.01), &opts).unwrap();
    let b = simulate(&scene, &set(-0.01), &opts).unwrap();
    assert!(a.converged && b.converged);
    let (za, zb) = (a.vertices[centre].centre[2], b.vertices[centre].centre[2]);
    println!("centre z: {za:.5} m (S up), {zb:.5} m (S down)");
    assert!(za > 0.02, "bulge {za}");
    // Mirror images: the same height to the other side.
    assert!((za + zb).abs() < 1e-6, "{za} vs {zb}");
    // The free cylinder stays level by symmetry.
    let axis = a.vertices[centre].axes[2];
    assert!(axis[2] > 1.0 - 1e-9, "axis {axis:?}");
}

#[test]
fn a_bias_force_picks_the_branch_of_a_symmetric_buckle() {
    let (scene, e0) = net();
    // Equal bands, 40 mm too long for the anchored frame: the members buckle out of the plane,
    // up or down with the same energy.
    let set = vec![BandExtensions::uniform(e0 + 0.02); 4];
    let push = |f: f64| PhysicsOptions {
        bias_force: f,
        ..Default::default()
    };
    let up = simulate(&scene, &set, &push(0.5)).unwrap();
    let down = simulate(&scene, &set, &push(-0.5)).unwrap();
    assert!(up.converged && down.converged);
    let (zu, zd) = (up.vertices[4].centre[2], down.vertices[4].centre[2]);
    println!(
        "buckled centre: {zu:.5} m / {zd:.5} m, energies {} / {} J",
        up.energy, down.energy
    );
    assert!(zu > 0.01 && zd < -0.01);
    // The bias is released for the final solve: the two branches are mirror images.
    assert!((zu + zd).abs() < 1e-6);
    assert!((up.energy - down.energy).abs() < 1e-9 * up.energy.abs());
}

#[test]
fn crossed_curvatures_make_a_saddle() {
    // 3 x 3 anchored left and right; the middle column is free.
    let m = TruthModule::default();
    let e0 = 0.04;
    let spacing = 2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + e0);
    let sides = GridAnchors {
        left: true,
        right: true,
        ..Default::default()
    };
    let scene = grid_scene(3, 3, spacing, sides, true, m);
    let settings: Vec<BandExtensions> = scene
        .edges
        .iter()
        .map(|&[a, b]| {
            let along_x = (scene.vertices[a][1] - scene.vertices[b][1]).abs() < 1e-9;
            if along_x {
                // Rising from the anchored columns toward the middle column.
                s_shape(e0, 0.01, scene.anchors.contains(&a))
            } else {
                // The middle column bends toward its inner side.
                BandExtensions::symmetric(e0, e0 + 0.02)
            }
        })
        .collect();
    let sol = simulate(&scene, &settings, &PhysicsOptions::default()).unwrap();
    assert!(sol.converged);
    let z = |v: usize| sol.vertices[v].centre[2];
    println!(
        "middle column z: {:.5} {:.5} {:.5}, converged {} after {} iterations",
        z(1),
        z(4),
        z(7),
        sol.converged,
        sol.iterations
    );
    // Along x the middle column is a crest; along y the members bow toward their inner side
    // (their midpoints below their chords): opposite curvatures, a saddle.
    assert!(z(4) > 0.01, "crest {}", z(4));
    for (line, &[a, b]) in sol.centrelines.iter().zip(&scene.edges) {
        let along_x = (scene.vertices[a][1] - scene.vertices[b][1]).abs() < 1e-9;
        let (p, q, mid) = (line[0], line[line.len() - 1], line[line.len() / 2]);
        let sag = mid[2] - (p[2] + q[2]) / 2.0;
        if !along_x {
            assert!(sag < -1e-3, "member {a}-{b} sag {sag}");
        }
    }
}

/// A random framed grid (`bench/examples/random_scenes.rs`, seed 3; `tests/data/`) whose last
/// stiffness stage, taken as one factor of ten, left Newton crawling at 0.5 N after its 200
/// iterations (revision 2 reported it unconverged): split, it converges to the tolerances.
#[test]
fn a_stiffness_stage_that_crawls_is_split_until_it_converges() {
    #[derive(serde::Deserialize)]
    struct Fixture {
        scene: TruthScene,
        settings: Vec<BandExtensions>,
    }
    let text = include_str!("data/random-grid-3.json");
    let f: Fixture = serde_json::from_str(text).expect("the fixture parses");
    let opts = PhysicsOptions::default();
    let sol = simulate(&f.scene, &f.settings, &opts).expect("simulates");
    assert!(
        sol.converged,
        "residual {} N, {} N m after {} iterations",
        sol.residual_force, sol.residual_torque, sol.iterations
    );
    assert!(sol.residual_force <= opts.solver.force_tolerance);
    assert!(sol.residual_torque <= opts.solver.torque_tolerance);
    // More stages than the four factors of ten from the soft start, and a bounded count.
    assert!(
        sol.load_steps > 5 && sol.load_steps < 40,
        "{} stages",
        sol.load_steps
    );
    assert!(
        sol.vertices
            .iter()
            .all(|v| v.centre.iter().all(|c| c.is_finite()))
    );
}

#[test]
fn bad_input_is_named() {
    let (mut scene, e0) = net();
    let ok = vec![BandExtensions::uniform(e0); scene.edges.len()];
    let mut too_long = ok.clone();
    too_long[2].inner_b = 0.2;
    let err = simulate(&scene, &too_long, &PhysicsOptions::default()).unwrap_err();
    assert!(err.to_string().contains("module 2: band inner_b"), "{err}");
    assert!(simulate(&scene, &ok[..2], &PhysicsOptions::default()).is_err());
    scene.edges.push([0, 99]);
    let err = simulate(&scene, &ok, &PhysicsOptions::default()).unwrap_err();
    assert!(err.to_string().contains("edge 4 [0, 99]"), "{err}");
    let (mut scene, _) = net();
    scene.vertices[3][0] = f64::NAN;
    assert!(simulate(&scene, &ok, &PhysicsOptions::default()).is_err());
    let (scene, _) = net();
    let few = PhysicsOptions {
        segments_per_band: 8,
        ..Default::default()
    };
    assert!(simulate(&scene, &ok, &few).is_err());
}

#[test]
fn scenes_round_trip_through_json() {
    let (scene, _) = net();
    let text = serde_json::to_string(&scene).unwrap();
    let back: meshtwin_truth::TruthScene = serde_json::from_str(&text).unwrap();
    assert_eq!(back, scene);
    // `normals` may be left out.
    let stripped = text.replace(",\"normals\":null", "");
    assert_ne!(stripped, text);
    let back: meshtwin_truth::TruthScene = serde_json::from_str(&stripped).unwrap();
    assert_eq!(back, scene);
    assert!(serde_json::from_str::<meshtwin_truth::TruthScene>("{\"vertices\": 3}").is_err());
}
