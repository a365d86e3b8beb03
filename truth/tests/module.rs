//! One T-Module: the band differential sets the turning angle; solves are repeatable.

use meshtwin_truth::{
    BandExtensions, PhysicsOptions, TruthModule, TruthScene, TruthSim, TruthSolution, simulate,
};

fn one_module(length: f64) -> TruthScene {
    TruthScene {
        vertices: vec![[0.0, 0.0, 0.0], [length, 0.0, 0.0]],
        edges: vec![[0, 1]],
        faces: vec![],
        anchors: vec![0],
        module: TruthModule::default(),
        normals: Some(vec![[0.0, 0.0, 1.0]; 2]),
    }
}

/// Signed rotation of a body about +y (x toward -z is positive: the member bulging toward +z).
/// Both bodies start with their z axis along world z, so the angle of the z axis in the xz plane
/// is the body's rotation about y.
fn turn_about_y(axes: &[[f64; 3]; 3]) -> f64 {
    let z = axes[2];
    z[0].atan2(z[2])
}

fn solve(set: BandExtensions, opts: &PhysicsOptions) -> TruthSolution {
    let m = TruthModule::default();
    let s = one_module(2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + 0.04));
    let sol = simulate(&s, &[set], opts).unwrap();
    assert!(sol.converged, "{sol:?}");
    sol
}

#[test]
fn band_differential_sets_the_turning_angle() {
    let d = TruthModule::default().band_spacing;
    let opts = PhysicsOptions::default();
    for (outer, inner) in [(0.045, 0.035), (0.03, 0.05)] {
        let sol = solve(BandExtensions::symmetric(outer, inner), &opts);
        let theta = (outer - inner) / d;
        let guide = turn_about_y(&sol.guides[0].axes);
        let tip = turn_about_y(&sol.vertices[1].axes);
        let (eg, et) = ((guide - theta) / theta, (tip - 2.0 * theta) / (2.0 * theta));
        println!(
            "iterations {} steps {}: e_o {outer} e_i {inner}: theta {theta:.4}, guide {guide:.4} ({eg:+.3e}), cylinder b {tip:.4} vs 2 theta ({et:+.3e})",
            sol.iterations, sol.load_steps
        );
        // The bands are not exact offset curves of each other: the bending moments of the two
        // bands are balanced by an axial force couple (outer in compression, inner in tension or
        // the reverse), which bows one band and straightens the other. That shifts the turning
        // angle by a few per cent of theta.
        assert!(eg.abs() < 0.05, "guide turning error {eg}");
        assert!(et.abs() < 0.05, "tip turning error {et}");
        // The member bulges toward the outer band when the outer band is longer.
        // Midpoint of the centreline against the chord from a to b, in the xz plane.
        let line = &sol.centrelines[0];
        let (a, b, mid) = (line[0], line[line.len() - 1], line[line.len() / 2]);
        let (cx, cz) = (b[0] - a[0], b[2] - a[2]);
        let sag = (mid[2] - (a[2] + b[2]) / 2.0) * cx - (mid[0] - (a[0] + b[0]) / 2.0) * cz;
        assert_eq!(sag > 0.0, outer > inner, "sag {sag}");
        // Centreline: enough points, and its length is 2r + g + s_a + s_b to within the
        // band strain and the midline's offset-curve error.
        let m = TruthModule::default();
        assert!(sol.centrelines[0].len() >= 40);
        let want =
            2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + (outer + inner) / 2.0);
        let got = sol.member_lengths[0];
        assert!((got - want).abs() < 2e-4, "member length {got} vs {want}");
    }
}

#[test]
fn equal_bands_keep_the_member_straight_at_the_set_length() {
    let m = TruthModule::default();
    let sol = solve(BandExtensions::uniform(0.1), &PhysicsOptions::default());
    let want = 2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + 0.1);
    let b = sol.vertices[1].centre;
    assert!((b[0] - want).abs() < 1e-6, "b at {b:?}, want x = {want}");
    assert!(b[1].abs() < 1e-9 && b[2].abs() < 1e-9);
    assert!((sol.member_lengths[0] - want).abs() < 1e-6);
}

#[test]
fn energy_descends_and_two_paths_reach_the_same_state() {
    let m = TruthModule::default();
    let s = one_module(2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + 0.04));
    let set = [BandExtensions {
        outer_a: 0.07,
        inner_a: 0.05,
        outer_b: 0.03,
        inner_b: 0.04,
    }];
    let fine = PhysicsOptions {
        load_step: 0.01,
        ..Default::default()
    };
    let coarse = PhysicsOptions {
        load_step: 0.05,
        ..Default::default()
    };
    let a = simulate(&s, &set, &fine).unwrap();
    let b = simulate(&s, &set, &coarse).unwrap();
    assert!(a.converged && b.converged);
    assert!(a.load_steps > b.load_steps);
    for k in 0..3 {
        assert!((a.vertices[1].centre[k] - b.vertices[1].centre[k]).abs() < 1e-7);
    }
    // Within one solve every accepted step lowers the energy.
    let mut sim = TruthSim::new(&s, &coarse).unwrap();
    sim.set_extensions(&[BandExtensions::uniform(0.04)])
        .unwrap();
    for rod in &mut sim.model_mut().rods {
        rod.rest_length += 0.01;
    }
    let rep = sim.model_mut().solve(&Default::default()).unwrap();
    assert!(rep.converged);
    assert!(rep.energy_history.len() > 2);
    for w in rep.energy_history.windows(2) {
        assert!(w[1] <= w[0] + 1e-12 * w[0].abs(), "energy rose: {w:?}");
    }
}

#[test]
fn the_axle_lets_a_member_swing_and_rigid_clamps_do_not() {
    let m = TruthModule::default();
    let len = 2.0 * m.vertex_radius + m.guide_length + 2.0 * (m.s_min() + 0.04);
    let s = one_module(len);
    let set = [BandExtensions::uniform(0.04)];
    // Gravity in the cylinder plane, across the member (with 0.2 kg on the guide and on the
    // free cylinder so the swing is clear).
    let with = |hinged: bool| PhysicsOptions {
        gravity: Some([0.0, -9.81, 0.0]),
        guide_mass: 0.2,
        cylinder_mass: 0.2,
        hinged_vertices: hinged,
        ..Default::default()
    };
    let rigid = simulate(&s, &set, &with(false)).unwrap();
    assert!(rigid.converged);
    let b = rigid.vertices[1].centre;
    // Bending about the thin axis (EI = 346 N m^2) holds it: sub-millimetre sag.
    assert!(b[1] < 0.0 && b[1] > -1e-3, "rigid sag {}", b[1]);
    let hinged = simulate(&s, &set, &with(true)).unwrap();
    assert!(hinged.converged);
    let b = hinged.vertices[1].centre;
    println!(
        "rigid sag {:.2e} m; hinged member hangs to {b:?}",
        rigid.vertices[1].centre[1]
    );
    // Free to turn about the anchored cylinder's axle, the member hangs straight down.
    assert!(
        b[0].abs() < 0.01 * len && (b[1] + len).abs() < 0.01 * len,
        "hinged end {b:?}"
    );
}
