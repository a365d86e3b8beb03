//! Scenes nobody tuned the pipeline on: random framed grids (3 to 6 vertex rows and columns,
//! 0.26 to 0.45 m apart, framed on one to four sides) and random designed shapes (a bump or
//! dent plus a wave, fading out toward the frame). For each, both directions hold their
//! promises: reconstruction of the shape's exact readings ends finite, converged or flagged,
//! its length errors flagged, and where it converges with nothing flagged it is near the
//! shape; the inverse solve onto the shape gives readings inside the module's range and a
//! prediction that a cold reconstruction of those readings lands on (or says it did not).
//! The rod ground truth on such scenes is measured by `bench/examples/random_scenes.rs`.
//! `RANDOM_SCENES=N` tries N seeds (24 by default); `RANDOM_SCENES_LOG=1` prints each.

use meshtwin::generate::{Grid, Sides};
use meshtwin::inverse::{InverseOptions, TargetMesh, inverse};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Geometry, Options, Scene, reconstruct};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random framed grid in the `z = 0` plane and a height field over it (zero at the frame,
/// fading in over `fade` metres from the nearest anchor).
struct RandomScene {
    scene: Scene,
    description: String,
    bump: ([f64; 2], f64, f64),
    wave: ([f64; 2], f64, f64),
    fade: f64,
}

impl RandomScene {
    fn new(seed: u64) -> Self {
        let mut d = ChaCha8Rng::seed_from_u64(seed);
        let (rows, cols) = (d.random_range(3..=6), d.random_range(3..=6));
        let spacing = d.random_range(0.26..0.45);
        let frames = ["tlr", "t", "b", "tb", "lr", "tblr", "l", "tl"];
        let framed = frames[d.random_range(0..frames.len())];
        let sides = Sides {
            top: framed.contains('t'),
            bottom: framed.contains('b'),
            left: framed.contains('l'),
            right: framed.contains('r'),
        };
        let scene = Grid::new(rows, cols, spacing, sides).build().unwrap();
        let (w, h) = (spacing * (cols - 1) as f64, spacing * (rows - 1) as f64);
        let size = w.min(h);
        let radius = d.random_range(0.25..0.45) * size;
        let height =
            if d.random::<bool>() { 1.0 } else { -1.0 } * d.random_range(0.1..0.25) * radius;
        let k = std::f64::consts::PI / d.random_range(0.7..1.2) / size;
        let angle = d.random_range(0.0..std::f64::consts::PI);
        let amplitude = d.random_range(0.02..0.06) / k;
        let centre = [d.random_range(0.3..0.7) * w, d.random_range(0.3..0.7) * h];
        let fade = d.random_range(0.3..0.8);
        RandomScene {
            description: format!(
                "seed {seed}: {rows}x{cols} at {:.0} mm framed {framed}, bump {:+.0} mm, wave {:.0} mm",
                spacing * 1e3,
                height * 1e3,
                amplitude * 1e3
            ),
            scene,
            bump: (centre, radius, height),
            wave: (
                [k * angle.cos(), k * angle.sin()],
                amplitude,
                d.random_range(0.0..std::f64::consts::TAU),
            ),
            fade,
        }
    }

    /// The designed height at `(x, y)`.
    fn height(&self, x: f64, y: f64) -> f64 {
        let s = &self.scene;
        let nearest = s
            .anchors
            .iter()
            .map(|&a| ((x - s.vertices[a][0]).powi(2) + (y - s.vertices[a][1]).powi(2)).sqrt())
            .fold(f64::INFINITY, f64::min);
        let t = (nearest / self.fade).clamp(0.0, 1.0);
        let fade = t * t * (3.0 - 2.0 * t);
        let (c, r, h) = self.bump;
        let bump = h * (-((x - c[0]).powi(2) + (y - c[1]).powi(2)) / (2.0 * r * r)).exp();
        let (k, a, phase) = self.wave;
        let wave = a * (k[0] * x + k[1] * y + phase).sin();
        fade * (bump + wave)
    }

    /// The height field as a triangle mesh, one spacing beyond the grid on every side.
    fn target(&self) -> TargetMesh {
        let (lo, hi) = self.scene.vertices.iter().fold(
            ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        );
        let (x0, y0, x1, y1) = (lo[0] - 0.3, lo[1] - 0.3, hi[0] + 0.3, hi[1] + 0.3);
        let n = 40;
        let mut positions = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (x, y) = (
                    x0 + (x1 - x0) * j as f64 / n as f64,
                    y0 + (y1 - y0) * i as f64 / n as f64,
                );
                positions.push([x, y, self.height(x, y)]);
            }
        }
        let mut triangles = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let v = i * (n + 1) + j;
                triangles.push([v, v + 1, v + n + 2]);
                triangles.push([v, v + n + 2, v + n + 1]);
            }
        }
        TargetMesh::new(positions, triangles).unwrap()
    }
}

fn finite(g: &Geometry) -> bool {
    g.vertices
        .iter()
        .chain(g.members.iter().flatten())
        .all(|p| p.iter().all(|c| c.is_finite()))
}

fn rms_between(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>())
        .sum();
    (s / a.len() as f64).sqrt()
}

/// Holds one scene to both directions' promises; panics naming it otherwise.
fn check(rs: &RandomScene) {
    let scene = &rs.scene;
    let what = &rs.description;
    // Sensing to geometry, from the designed shape's exact readings.
    let shape = displaced(scene, |p| rs.height(p[0], p[1])).unwrap();
    let frame = measure(scene, &shape).unwrap();
    let options = Options {
        softest_mode: true,
        ..Options::default()
    };
    let g = reconstruct(scene, &frame, &options).unwrap();
    assert!(finite(&g), "{what}: a non-finite position");
    assert!(
        g.converged || g.warnings.iter().any(|w| w.contains("not converged")),
        "{what}: not converged, not flagged"
    );
    if g.residuals.max_length_error > 1e-3 {
        assert!(
            g.warnings
                .iter()
                .any(|w| w.contains("lengths are not all met")),
            "{what}: length error {} m not flagged",
            g.residuals.max_length_error
        );
    }
    let start = rms_between(&scene.vertices, &shape.vertices);
    let off = rms_between(&g.vertices, &shape.vertices);
    if std::env::var("RANDOM_SCENES_LOG").is_ok() {
        eprintln!(
            "{what}: {} iterations, converged {}, {:.1} mm from the shape ({:.1} from the start), warnings {:?}",
            g.iterations,
            g.converged,
            off * 1e3,
            start * 1e3,
            g.warnings
        );
    }
    if g.converged && g.warnings.is_empty() {
        // Not an equilibrium of the model, but what the readings were made of: a solve
        // that claims nothing wrong must have come most of the way from the flat start,
        // to within what the model's own equilibrium differs by (a centimetre).
        assert!(
            off < 0.5 * start + 0.01,
            "{what}: {off} m RMS from the designed shape ({start} m from the start), nothing flagged"
        );
    }
    // Geometry to target lengths, onto the same shape.
    let inv = inverse(scene, &rs.target(), &InverseOptions::default()).unwrap();
    assert!(finite(&inv.geometry), "{what}: a non-finite prediction");
    let p = &scene.module;
    for (e, r) in inv.frame.edges.iter().enumerate() {
        let len = r.as_ref().expect("every module set").sensed(p).length(p);
        assert!(
            len >= p.min_length - 1e-9 && len <= p.max_length + 1e-9,
            "{what}: edge {e} set to {len} m"
        );
    }
    let trip = inv
        .report
        .round_trip
        .expect("the cold check runs by default");
    assert!(
        trip.rms.is_finite() && (trip.rms < 2e-3 || trip.from_cold || !trip.converged),
        "{what}: cold round trip {trip:?}"
    );
    if trip.from_cold || !trip.converged {
        assert!(
            !inv.report.warnings.is_empty(),
            "{what}: the cold reconstruction left the prediction, nothing said"
        );
    }
    // A prediction that passes through itself is said to be one, in the report.
    let folds =
        meshtwin::overlap::overlaps(scene.topology(), &inv.geometry.vertices, p.vertex_radius);
    if std::env::var("RANDOM_SCENES_LOG").is_ok() {
        eprintln!("{what}: inverse report warnings {:?}", inv.report.warnings);
    }
    if !folds.is_empty() {
        assert!(
            inv.report
                .warnings
                .iter()
                .any(|w| w.starts_with("the prediction: the form")),
            "{what}: the prediction passes through itself, the report does not say so: {:?}",
            inv.report.warnings
        );
    }
    assert!(
        inv.report.deviation.rms.is_finite(),
        "{what}: deviation {:?}",
        inv.report.deviation
    );
}

/// The first fold found: a 3 x 3 net framed on its left side, a 62 mm bump. Its solve converged
/// with every term met while its free columns had swung about the anchors' axles onto the
/// frame (cylinders within a millimetre of each other), and said nothing.
fn folded_on_its_frame() -> RandomScene {
    let spacing = 0.379_197_655_628_376_3;
    let sides = Sides {
        left: true,
        ..Sides::default()
    };
    RandomScene {
        scene: Grid::new(3, 3, spacing, sides).build().unwrap(),
        description: "3x3 framed l, bump +62 mm (the first fold found)".into(),
        bump: (
            [0.459_739_825_470_93, 0.445_379_167_325_869_3],
            0.331_694_334_084_414,
            0.062_453_376_487_161_7,
        ),
        wave: (
            [-4.929_555_066_698_692, 0.020_096_181_084_551_284],
            0.004_702_502_562_019_285,
            5.528_619_597_546_906,
        ),
        fade: 0.478_765_806_209_574_15,
    }
}

#[test]
fn random_scenes_keep_both_directions_honest() {
    check(&folded_on_its_frame());
    // `RANDOM_SCENES=N` tries N seeds instead of 24.
    let seeds = std::env::var("RANDOM_SCENES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(24u64);
    for seed in 0..seeds {
        check(&RandomScene::new(seed));
    }
}
