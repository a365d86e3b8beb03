//! Scenarios (`meshtwin/scenario@1`): a scene and the shape a person sculpts it into.
//!
//! The shape is a displacement of the scene's starting vertices along their normals, a sum of
//! terms (bumps, flat-topped shelves, waves, saddles) evaluated at each vertex's starting
//! position, scaled by an amplitude so that a person's sculpting can be replayed gradually.

use std::path::{Path, PathBuf};

use meshtwin::Scene;
use serde::{Deserialize, Serialize};

use crate::error::{BenchError, Result};

/// The format tag of a scenario document.
pub const SCENARIO_FORMAT: &str = "meshtwin/scenario@1";

/// One term of a sculpted displacement, in metres, evaluated at a vertex's starting position
/// `p` and applied along the vertex's starting normal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Term {
    /// `height * exp(-|p - centre|^2 / (2 radius^2))`: a pushed or pulled region.
    Bump {
        /// Centre of the bump.
        centre: [f64; 3],
        /// Gaussian radius, metres.
        radius: f64,
        /// Displacement at the centre (negative: pushed in).
        height: f64,
    },
    /// A flat-topped region (a shelf or a seat): `height` within `radius` of `centre`, falling
    /// smoothly to zero over `falloff`, its height scaled along `taper` (a direction; the
    /// height is multiplied by `1 + taper . (p - centre)`, clamped to `[0, 2]`).
    Plateau {
        /// Centre of the flat region.
        centre: [f64; 3],
        /// Radius of the flat top, metres.
        radius: f64,
        /// Width of the transition, metres.
        falloff: f64,
        /// Displacement of the flat top.
        height: f64,
        /// Linear taper of the height (per metre), e.g. a shelf that thins to one side.
        #[serde(default)]
        taper: [f64; 3],
    },
    /// `amplitude * sin(wave . p + phase)` (wave vector in radians per metre).
    Wave {
        /// Amplitude, metres.
        amplitude: f64,
        /// Wave vector, radians per metre.
        wave: [f64; 3],
        /// Phase, radians.
        #[serde(default)]
        phase: f64,
    },
    /// `amplitude * ((u . (p - centre))^2 - (w . (p - centre))^2) / scale^2`: a saddle.
    Saddle {
        /// Centre of the saddle.
        centre: [f64; 3],
        /// The rising direction.
        u: [f64; 3],
        /// The falling direction.
        w: [f64; 3],
        /// Length scale, metres.
        scale: f64,
        /// Displacement at `scale` along `u`.
        amplitude: f64,
    },
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Term {
    /// The displacement at starting position `p`, metres.
    pub fn at(&self, p: [f64; 3]) -> f64 {
        match *self {
            Term::Bump {
                centre,
                radius,
                height,
            } => {
                let d = sub(p, centre);
                height * (-dot(d, d) / (2.0 * radius * radius)).exp()
            }
            Term::Plateau {
                centre,
                radius,
                falloff,
                height,
                taper,
            } => {
                let d = sub(p, centre);
                let r = dot(d, d).sqrt();
                let t = ((r - radius) / falloff.max(1e-9)).clamp(0.0, 1.0);
                let smooth = 1.0 - t * t * (3.0 - 2.0 * t);
                height * smooth * (1.0 + dot(taper, d)).clamp(0.0, 2.0)
            }
            Term::Wave {
                amplitude,
                wave,
                phase,
            } => amplitude * (dot(wave, p) + phase).sin(),
            Term::Saddle {
                centre,
                u,
                w,
                scale,
                amplitude,
            } => {
                let d = sub(p, centre);
                amplitude * (dot(u, d).powi(2) - dot(w, d).powi(2)) / (scale * scale)
            }
        }
    }

    fn check(&self, i: usize) -> Result<()> {
        let bad = |what: &str| {
            Err(BenchError::Scenario(format!(
                "shape term {i}: {what} must be finite{}",
                if what.contains("radius") || what.contains("scale") {
                    " and positive"
                } else {
                    ""
                }
            )))
        };
        let finite3 = |v: [f64; 3]| v.iter().all(|c| c.is_finite());
        match *self {
            Term::Bump {
                centre,
                radius,
                height,
            } => {
                if !finite3(centre) || !height.is_finite() {
                    return bad("centre and height");
                }
                if !(radius.is_finite() && radius > 0.0) {
                    return bad("radius");
                }
            }
            Term::Plateau {
                centre,
                radius,
                falloff,
                height,
                taper,
            } => {
                if !finite3(centre) || !finite3(taper) || !height.is_finite() {
                    return bad("centre, height and taper");
                }
                if !(radius.is_finite() && radius >= 0.0 && falloff.is_finite() && falloff > 0.0) {
                    return bad("radius and falloff");
                }
            }
            Term::Wave {
                amplitude,
                wave,
                phase,
            } => {
                if !amplitude.is_finite() || !finite3(wave) || !phase.is_finite() {
                    return bad("amplitude, wave and phase");
                }
            }
            Term::Saddle {
                centre,
                u,
                w,
                scale,
                amplitude,
            } => {
                if !finite3(centre) || !finite3(u) || !finite3(w) || !amplitude.is_finite() {
                    return bad("centre, u, w and amplitude");
                }
                if !(scale.is_finite() && scale > 0.0) {
                    return bad("scale");
                }
            }
        }
        Ok(())
    }
}

/// The scenario document as written on disk.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioDoc {
    format: String,
    name: String,
    #[serde(default)]
    description: String,
    scene: PathBuf,
    shape: Vec<Term>,
    #[serde(default)]
    anchor_falloff: f64,
    #[serde(default)]
    quick: bool,
    #[serde(default)]
    dr: Option<bool>,
    #[serde(default)]
    peer: Option<bool>,
    #[serde(default)]
    load: Option<Load>,
}

/// What weighs on the mesh in the ground truth, beyond the settings of its bands: the
/// reconstruction model knows nothing of it (the paper names gravity among what may make the
/// built form deviate from the reconstructed one), so a scenario with a load measures what
/// leaving it out costs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Load {
    /// Gravitational acceleration in the scene's frame, m/s^2 (the wall stands in the x-y
    /// plane: `[0, -9.81, 0]`); the bands weigh what their FR4 weighs.
    pub gravity: [f64; 3],
    /// Mass of a vertex cylinder, kg (the paper does not give one; 0: bands only).
    #[serde(default)]
    pub cylinder_mass: f64,
    /// Mass of a guide with its electronics, kg (the paper does not give one; 0: bands only).
    #[serde(default)]
    pub guide_mass: f64,
}

impl Load {
    fn check(&self) -> std::result::Result<(), String> {
        if !self.gravity.iter().all(|g| g.is_finite()) {
            return Err("load: gravity must be finite".into());
        }
        for (name, m) in [
            ("cylinder_mass", self.cylinder_mass),
            ("guide_mass", self.guide_mass),
        ] {
            if !(m.is_finite() && m >= 0.0) {
                return Err(format!("load: {name} must be finite and >= 0"));
            }
        }
        Ok(())
    }
}

/// A scenario: a scene and the shape a person sculpts.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// What the scenario stands for.
    pub description: String,
    /// The scene, read from the file the scenario names.
    pub scene: Scene,
    /// The sculpted displacement, the sum of these terms.
    pub shape: Vec<Term>,
    /// Distance from the nearest anchor over which the displacement rises from zero (a
    /// smoothstep), metres; 0: none. Members next to an anchored cylinder cannot follow a
    /// shape that moves their far end much, so a person sculpts away from the frame.
    pub anchor_falloff: f64,
    /// Part of `meshtwin bench --quick`.
    pub quick: bool,
    /// Whether the dynamic-relaxation baseline runs (off for nets where it would take hours).
    pub dr: bool,
    /// Whether the scipy peer runs.
    pub peer: bool,
    /// Gravity and masses in the ground truth (`None`: weightless, the simulator's default).
    pub load: Option<Load>,
}

impl Scenario {
    /// Reads a scenario file; its scene path is relative to the file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| BenchError::Io(format!("{}: {e}", path.display())))?;
        // A byte-order mark before the document (Notepad writes one) is skipped, as the
        // library's documents skip it.
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let tag: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| BenchError::Scenario(format!("{}: {e}", path.display())))?;
        let found = tag.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if found != SCENARIO_FORMAT {
            return Err(BenchError::Scenario(format!(
                "{}: format tag {found:?} is not {SCENARIO_FORMAT:?}",
                path.display()
            )));
        }
        let doc: ScenarioDoc = serde_json::from_str(text)
            .map_err(|e| BenchError::Scenario(format!("{}: {e}", path.display())))?;
        if !(doc.anchor_falloff.is_finite() && doc.anchor_falloff >= 0.0) {
            return Err(BenchError::Scenario(format!(
                "{}: anchor_falloff must be finite and >= 0",
                path.display()
            )));
        }
        for (i, t) in doc.shape.iter().enumerate() {
            t.check(i)
                .map_err(|e| BenchError::Scenario(format!("{}: {e}", path.display())))?;
        }
        if let Some(load) = &doc.load {
            load.check()
                .map_err(|e| BenchError::Scenario(format!("{}: {e}", path.display())))?;
        }
        let scene_path = path.parent().unwrap_or(Path::new(".")).join(&doc.scene);
        let file = std::fs::File::open(&scene_path)
            .map_err(|e| BenchError::Io(format!("{}: {e}", scene_path.display())))?;
        let scene = Scene::read(std::io::BufReader::new(file))
            .map_err(|e| BenchError::Scenario(format!("{}: {e}", scene_path.display())))?;
        let large = scene.edge_count() > 2000;
        let scenario = Scenario {
            name: doc.name,
            description: doc.description,
            scene,
            shape: doc.shape,
            anchor_falloff: doc.anchor_falloff,
            quick: doc.quick,
            dr: doc.dr.unwrap_or(!large),
            peer: doc.peer.unwrap_or(!large),
            load: doc.load,
        };
        // The shape's terms are each finite, but their sum may still throw a vertex beyond
        // any room; the sculpted target is refused then, naming the vertex.
        let max = meshtwin::scene::MAX_COORDINATE;
        if let Some((v, p)) = scenario
            .target(1.0)
            .into_iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|c| !c.is_finite() || c.abs() > max))
        {
            return Err(BenchError::Scenario(format!(
                "{}: the shape moves vertex {v} to {p:?}, not a finite point within {max} m",
                path.display()
            )));
        }
        Ok(scenario)
    }

    /// The scenario's load as the reconstruction model's gravity ([`meshtwin::Gravity`]: the
    /// FR4 bands' weight and the load's masses), for a reconstruction told how the mesh
    /// stands; `None` without a load.
    pub fn model_gravity(&self) -> Option<meshtwin::Gravity> {
        self.load.map(|l| meshtwin::Gravity {
            cylinder_mass: l.cylinder_mass,
            guide_mass: l.guide_mass,
            ..meshtwin::Gravity::bands_only(l.gravity)
        })
    }

    /// The ground truth's physics for this scenario: `base` with the scenario's load (gravity
    /// and masses) when it has one.
    pub fn physics(&self, base: &meshtwin_truth::PhysicsOptions) -> meshtwin_truth::PhysicsOptions {
        let mut p = *base;
        if let Some(load) = &self.load {
            p.gravity = Some(load.gravity);
            p.cylinder_mass = load.cylinder_mass;
            p.guide_mass = load.guide_mass;
        }
        p
    }

    /// All `*.scenario.json` files of a directory, sorted by file name.
    pub fn read_dir(dir: &Path) -> Result<Vec<Self>> {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| BenchError::Io(format!("{}: {e}", dir.display())))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.ends_with(".scenario.json"))
            })
            .collect();
        paths.sort();
        if paths.is_empty() {
            return Err(BenchError::Scenario(format!(
                "{}: no *.scenario.json files",
                dir.display()
            )));
        }
        paths.iter().map(|p| Self::read(p)).collect()
    }

    /// The displacement of starting position `p` at sculpting progress `amount` (1: the full
    /// shape), before the falloff near anchors.
    pub fn displacement(&self, p: [f64; 3], amount: f64) -> f64 {
        amount * self.shape.iter().map(|t| t.at(p)).sum::<f64>()
    }

    /// The falloff factor near anchors at starting position `p`, 0 at an anchor to 1 beyond
    /// [`Scenario::anchor_falloff`].
    pub fn falloff(&self, p: [f64; 3]) -> f64 {
        if self.anchor_falloff <= 0.0 {
            return 1.0;
        }
        let s = &self.scene;
        let nearest = s
            .anchors
            .iter()
            .map(|&a| {
                let q = s.vertices[a];
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        let t = (nearest / self.anchor_falloff).clamp(0.0, 1.0);
        t * t * (3.0 - 2.0 * t)
    }

    /// The sculpted target positions at progress `amount`: each vertex moved along its
    /// starting normal (anchors stay).
    pub fn target(&self, amount: f64) -> Vec<[f64; 3]> {
        let s = &self.scene;
        s.vertices
            .iter()
            .enumerate()
            .map(|(v, &p)| {
                if s.is_anchor(v) {
                    return p;
                }
                match s.topology().vertex_normal(v, &s.vertices) {
                    Some(n) => {
                        let d = self.displacement(p, amount) * self.falloff(p);
                        [p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2]]
                    }
                    None => p,
                }
            })
            .collect()
    }
}
