//! The stability suite (see `meshtwin_e2e::stability`): in every stiff or extreme case, no NaN
//! or infinity, a bounded iteration count, and either convergence or a not-converged result
//! that says so, never a silent wrong answer.

use meshtwin::Solver;
use meshtwin_e2e::stability::{all_finite, cases, run};

#[test]
fn every_case_ends_finite_bounded_and_honest() {
    // The 10 000-module case runs in the report (`--example stability_report`) and under
    // `cargo test --release -- --ignored`; a debug test run keeps to the wall-sized cases.
    for case in cases(false) {
        let o = run(&case, Solver::Fast);
        let g = &o.geometry;
        assert!(all_finite(g), "{}: a non-finite number", o.name);
        assert!(
            g.iterations <= 2 * case.budget + 2,
            "{}: {} iterations",
            o.name,
            g.iterations
        );
        if case.must_converge {
            assert!(
                g.converged,
                "{}: consistent readings did not converge: {:?}",
                o.name, g.warnings
            );
        }
        if !g.converged {
            assert!(
                g.warnings.iter().any(|w| w.contains("not converged")),
                "{}: not converged but not flagged",
                o.name
            );
        }
        if g.residuals.max_length_error > 1e-3 {
            assert!(
                g.warnings
                    .iter()
                    .any(|w| w.contains("lengths are not all met")),
                "{}: length error {} m not flagged",
                o.name,
                g.residuals.max_length_error
            );
        }
        // Where a designed shape exists and the readings are exact, the result is close to it.
        if case.must_converge
            && let Some(rms) = o.rms_from_designed
        {
            assert!(
                rms < 0.03,
                "{}: {rms} m RMS from the designed shape",
                o.name
            );
        }
    }
}

#[test]
fn contradictory_lengths_are_flagged_not_hidden() {
    let all = cases(false);
    // (Every member at 56 cm can be met: the free bottom edge lets the wall bulge out.)
    for name in ["every member at 22 cm", "contradictory lengths"] {
        let case = all.iter().find(|c| c.name.starts_with(name)).unwrap();
        let g = run(case, Solver::Fast).geometry;
        assert!(g.residuals.max_length_error > 1e-3, "{name}: lengths met?");
        assert!(!g.warnings.is_empty(), "{name}: no warning");
    }
}

#[test]
#[ignore = "10 000 modules: run with --release -- --ignored"]
fn ten_thousand_modules_end_finite_and_bounded() {
    let all = cases(true);
    let case = all.last().unwrap();
    let o = run(case, Solver::Fast);
    assert!(all_finite(&o.geometry));
    assert!(o.geometry.iterations <= 2 * case.budget + 2);
    assert!(o.geometry.converged || !o.geometry.warnings.is_empty());
}

#[test]
fn mechanisms_are_flagged_not_hidden() {
    // A net of hinged vertices anchored along one side only can shear in its plane without
    // any member changing length or bend (the paper: quad meshes are susceptible to shearing
    // unless their boundaries are anchored). Its readings cannot fix that motion, and the
    // result says so when asked; the same net anchored on three sides is pinned down.
    use meshtwin::generate::{Grid, Sides};
    use meshtwin::measure::{displaced, measure};
    use meshtwin::{Options, reconstruct};
    let options = Options {
        softest_mode: true,
        ..Options::default()
    };
    for (sides, free) in [
        (
            Sides {
                left: true,
                ..Sides::default()
            },
            true,
        ),
        (Sides::WALL, false),
    ] {
        let scene = Grid::new(7, 7, 0.3, sides).build().unwrap();
        let shape = displaced(&scene, |[x, y, _]| {
            0.08 * (std::f64::consts::PI * x / 1.8).sin() * (std::f64::consts::PI * y / 1.8).sin()
        })
        .unwrap();
        let g = reconstruct(&scene, &measure(&scene, &shape).unwrap(), &options).unwrap();
        // The shear is nearly free for the solver too: the one-side net need not converge,
        // but must say so.
        assert!(all_finite(&g), "{sides:?}");
        assert!(
            g.converged || g.warnings.iter().any(|w| w.contains("not converged")),
            "{sides:?}: {:?}",
            g.warnings
        );
        assert!(free || g.converged, "{sides:?}: {:?}", g.warnings);
        let mode = g.residuals.softest_mode.as_ref().expect("asked for");
        let flagged = g.warnings.iter().any(|w| w.contains("undetermined"));
        assert_eq!(flagged, free, "{sides:?}: {mode:?}");
    }
}
