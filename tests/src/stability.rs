//! The stability suite: stiff and extreme cases the solvers must survive.
//!
//! Every case runs a reconstruction and records how it ended. What must hold in every case
//! (checked by `tests/tests/stability.rs`): no NaN or infinity anywhere in the result, an
//! iteration count within the budget, and either convergence or a not-converged result that
//! says so in its warnings; a converged result whose lengths are not met says that too.

use std::f64::consts::PI;

use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Frame, Geometry, ModuleParams, Options, Reading, Scene, Solver, reconstruct};

/// A case: a scene, its frame, and whether its readings are consistent (a shape exists that
/// meets them), in which case it must converge.
pub struct Case {
    /// Short name for the table.
    pub name: String,
    /// The scene.
    pub scene: Scene,
    /// The readings.
    pub frame: Frame,
    /// The shape the readings came from, when there is one.
    pub designed: Option<Geometry>,
    /// Whether the readings are consistent: the solve must converge.
    pub must_converge: bool,
    /// Iteration budget per pass.
    pub budget: usize,
}

/// How a case ended.
pub struct Outcome {
    /// The case's name.
    pub name: String,
    /// The solver.
    pub solver: Solver,
    /// The geometry.
    pub geometry: Geometry,
    /// RMS vertex distance from the designed shape, when there is one, metres.
    pub rms_from_designed: Option<f64>,
}

/// A small deterministic generator (SplitMix64), so the suite needs no RNG crate.
pub struct Noise(u64);

impl Noise {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Noise(seed)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
    }
}

/// The bench-like bulge on a scene whose start geometry spans `w` x `h` in x and y.
fn bulge(scene: &Scene, w: f64, h: f64, amplitude: f64) -> Geometry {
    displaced(scene, |[x, y, _]| {
        amplitude * (PI * x / w).sin() * (PI * (h - y) / (2.0 * h)).sin().powi(2)
    })
    .expect("the scenes of the suite have start lengths longer than the rigid parts")
}

fn with_module(mut scene: Scene, module: ModuleParams) -> Scene {
    scene.module = module;
    scene
}

fn uniform_frame(scene: &Scene, length: impl Fn(usize) -> f64) -> Frame {
    let p = &scene.module;
    let edges = (0..scene.edge_count())
        .map(|e| {
            let s = (length(e) - p.fixed_length()) / 2.0;
            Some(Reading::from_state(p, [s, s], [0.0, 0.0], true))
        })
        .collect();
    Frame::new(0.0, edges)
}

/// Adds Gaussian noise of `sigma` metres to every band extension.
pub fn noisy(frame: &Frame, sigma: f64, seed: u64) -> Frame {
    let mut n = Noise::new(seed);
    let mut f = frame.clone();
    for r in f.edges.iter_mut().flatten() {
        if let Reading::Bands { outer, inner } = r {
            for v in outer.iter_mut() {
                *v += sigma * n.normal();
            }
            if let Some(i) = inner {
                for v in i.iter_mut() {
                    *v += sigma * n.normal();
                }
            }
        }
    }
    f
}

/// The cases. `large` adds the 10 000-module net.
pub fn cases(large: bool) -> Vec<Case> {
    let mut out = Vec::new();
    let w = wall();
    let (ww, wh) = (1.5, 1.8);
    let designed = bulge(&w, ww, wh, 0.12);
    let bulge_frame = measure(&w, &designed).expect("the bulge has the wall's layout");
    // Bending to axial stiffness, dimensionless as EI / (EA L^2) with L = 0.3 m; the default
    // module is at about 6e-7.
    for exp in [-8i32, -6, -4, -2, 0, 2, 4, 6, 8] {
        let ratio = 10f64.powi(exp);
        let m = ModuleParams {
            bending_stiffness: ratio * 1.9e6 * 0.09,
            ..ModuleParams::default()
        };
        out.push(Case {
            name: format!("EI/(EA L^2) = 1e{exp}"),
            scene: with_module(w.clone(), m),
            frame: bulge_frame.clone(),
            designed: Some(designed.clone()),
            must_converge: false,
            budget: 200,
        });
    }
    out.push(Case {
        name: "every member at 22 cm (frame 30 cm apart)".into(),
        scene: w.clone(),
        frame: uniform_frame(&w, |_| 0.22),
        designed: None,
        must_converge: false,
        budget: 200,
    });
    out.push(Case {
        name: "every member at 56 cm (frame 30 cm apart)".into(),
        scene: w.clone(),
        frame: uniform_frame(&w, |_| 0.56),
        designed: None,
        must_converge: false,
        budget: 200,
    });
    let flat = bulge(&w, ww, wh, 0.0);
    out.push(Case {
        name: "flat sheet at rest lengths".into(),
        scene: w.clone(),
        frame: measure(&w, &flat).expect("layout"),
        designed: Some(flat),
        must_converge: true,
        budget: 200,
    });
    let near_flat = bulge(&w, ww, wh, 0.001);
    out.push(Case {
        name: "near-flat sheet (1 mm bulge)".into(),
        scene: w.clone(),
        frame: measure(&w, &near_flat).expect("layout"),
        designed: Some(near_flat),
        must_converge: true,
        budget: 200,
    });
    out.push(Case {
        name: "bulge, exact readings".into(),
        scene: w.clone(),
        frame: bulge_frame.clone(),
        designed: Some(designed.clone()),
        must_converge: true,
        budget: 200,
    });
    // The rigid parts at their floors and left out: a short cylinder turns its clamps on the
    // scale of its radius (`meshtwin::module::MIN_VERTEX_RADIUS`).
    for (name, radius, guide) in [
        (
            "vertex cylinders at their 5 mm floor",
            meshtwin::module::MIN_VERTEX_RADIUS,
            0.10,
        ),
        (
            "guides at their 1 mm floor",
            0.03,
            meshtwin::module::MIN_GUIDE_LENGTH,
        ),
        ("no vertex cylinders or guides", 0.0, 0.0),
    ] {
        let scene = with_module(
            w.clone(),
            ModuleParams {
                vertex_radius: radius,
                guide_length: guide,
                ..ModuleParams::default()
            },
        );
        let shape = bulge(&scene, ww, wh, 0.12);
        out.push(Case {
            name: format!("bulge, {name}, exact readings"),
            frame: measure(&scene, &shape).expect("layout"),
            scene,
            designed: Some(shape),
            must_converge: true,
            budget: 200,
        });
    }
    // Near-collinear members: a strip framed at both ends, rows almost straight.
    let strip = Grid::new(
        3,
        9,
        0.3,
        Sides {
            left: true,
            right: true,
            ..Sides::default()
        },
    )
    .build()
    .expect("strip");
    let strip_shape = displaced(&strip, |[x, _, _]| 0.002 * (PI * x / 2.4).sin()).expect("strip");
    out.push(Case {
        name: "near-collinear members (2 mm sag over 2.4 m)".into(),
        scene: strip.clone(),
        frame: measure(&strip, &strip_shape).expect("layout"),
        designed: Some(strip_shape),
        // Consistent readings. It stalled for a while at 1e-8 m steps along its nearly free
        // sag mode inside a multiplier round, whose certificate kept failing; the rounds no
        // longer certify (the physical problem does), and it converges in about 20.
        must_converge: true,
        budget: 200,
    });
    for (mm, seed) in [(1.0, 1u64), (2.0, 2), (5.0, 3)] {
        out.push(Case {
            name: format!("bulge, {mm} mm sensor noise"),
            scene: w.clone(),
            frame: noisy(&bulge_frame, mm * 1e-3, seed),
            designed: Some(designed.clone()),
            must_converge: false,
            budget: 200,
        });
    }
    for percent in [10usize, 50] {
        let mut f = bulge_frame.clone();
        let mut n = Noise::new(percent as u64);
        for r in f.edges.iter_mut() {
            if n.uniform() < percent as f64 / 100.0 {
                *r = None;
            }
        }
        out.push(Case {
            name: format!("bulge, {percent} % of readings missing"),
            scene: w.clone(),
            frame: f,
            designed: Some(designed.clone()),
            must_converge: false,
            budget: 200,
        });
    }
    let mut n = Noise::new(99);
    let lengths: Vec<f64> = (0..w.edge_count())
        .map(|_| 0.22 + 0.34 * n.uniform())
        .collect();
    out.push(Case {
        name: "contradictory lengths (uniform 22 to 56 cm)".into(),
        scene: w.clone(),
        frame: uniform_frame(&w, |e| lengths[e]),
        designed: None,
        must_converge: false,
        budget: 200,
    });
    if large {
        let mut grid = Grid::new(71, 71, 0.3, Sides::WALL);
        grid.frame_edges_are_rigid = true;
        let big = grid.build().expect("large grid");
        let side = 70.0 * 0.3;
        let shape = bulge(&big, side, side, 1.0);
        out.push(Case {
            name: format!("{} modules, bulge", big.edge_count()),
            frame: measure(&big, &shape).expect("layout"),
            scene: big,
            designed: Some(shape),
            must_converge: false,
            budget: 40,
        });
    }
    out
}

/// Runs one case with one solver.
pub fn run(case: &Case, solver: Solver) -> Outcome {
    let options = Options {
        max_iterations: match solver {
            Solver::Fast => case.budget,
            Solver::Dr => case.budget * 50,
        },
        ..Options::for_solver(solver)
    };
    let geometry = reconstruct(&case.scene, &case.frame, &options)
        .expect("the suite's inputs are well-formed");
    let rms_from_designed = case.designed.as_ref().map(|d| {
        let sum: f64 = geometry
            .vertices
            .iter()
            .zip(&d.vertices)
            .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>())
            .sum();
        (sum / d.vertices.len() as f64).sqrt()
    });
    Outcome {
        name: case.name.clone(),
        solver,
        geometry,
        rms_from_designed,
    }
}

/// Every number in a geometry is finite.
pub fn all_finite(g: &Geometry) -> bool {
    g.vertices
        .iter()
        .chain(g.members.iter().flatten())
        .all(|p| p.iter().all(|c| c.is_finite()))
        && g.seconds.is_finite()
        && g.residuals.max_length_error.is_finite()
        && g.residuals
            .terms
            .values()
            .all(|t| t.rms.is_finite() && t.max.is_finite() && t.energy.is_finite())
}
