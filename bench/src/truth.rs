//! Ground truth for a scenario: the rod simulator (`meshtwin-truth`), independent of and finer
//! than the reconstruction model, sculpted as a person would and read through the
//! resistive-ladder model.

use std::path::Path;
use std::time::Instant;

use meshtwin::{Frame, Reading, Scene};
use meshtwin_truth::{
    BandExtensions, LadderNoise, ModuleReading, PhysicsOptions, TruthModule, TruthScene, TruthSim,
    read_sensors, settings_for_shape,
};
use serde::{Deserialize, Serialize};

use crate::error::{BenchError, Result};
use crate::scenario::Scenario;

/// The ground-truth simulator's scene for a reconstruction scene: the same vertices, modules
/// (in the scene's edge order), faces and anchors, and the module's dimensions; the rods' own
/// material and section come from the simulator's defaults (FR4, 60 mm x 0.8 mm).
pub fn truth_scene(scene: &Scene) -> TruthScene {
    let p = &scene.module;
    let topo = scene.topology();
    // The simulator derives normals from the faces of whatever shape it is given (the start,
    // or a target for `settings_for_shape`); an override is needed, and given, only when some
    // vertex lies on no face.
    let normals = if (0..scene.vertices.len()).all(|v| !topo.vertex_faces(v).is_empty()) {
        None
    } else {
        Some(
            (0..scene.vertices.len())
                .map(|v| {
                    topo.vertex_normal(v, &scene.vertices)
                        .unwrap_or([0.0, 0.0, 1.0])
                })
                .collect(),
        )
    };
    TruthScene {
        vertices: scene.vertices.clone(),
        edges: topo.edge_vertices(),
        faces: topo.faces().to_vec(),
        anchors: scene.anchors.clone(),
        module: TruthModule {
            vertex_radius: p.vertex_radius,
            guide_length: p.guide_length,
            band_spacing: p.band_spacing,
            min_length: p.min_length,
            max_length: p.max_length,
            ..TruthModule::default()
        },
        normals,
    }
}

/// One sculpted state: its simulated equilibrium and its readings.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TruthState {
    /// The simulated vertex centres.
    pub vertices: Vec<[f64; 3]>,
    /// The band extensions that were set.
    pub settings: Vec<BandExtensions>,
    /// Readings with the exact band extensions (no ladder).
    pub exact: Frame,
    /// Readings through the ladder model: 2 mm cells, no noise.
    pub quantised: Frame,
    /// Whether the simulator met its tolerances.
    pub converged: bool,
    /// The simulator's largest remaining force, N.
    pub residual_force: f64,
    /// Each member's simulated centreline at the reconstruction model's six joints (vertex
    /// centre, cylinder clamp, the guide's two ends, cylinder clamp, vertex centre; see
    /// [`model_joints`]): a starting point on the truth's own branch. Empty in caches written
    /// before it was kept.
    #[serde(default)]
    pub polylines: Vec<[[f64; 3]; 6]>,
}

/// A simulated member centreline (`meshtwin_truth::TruthSolution::centrelines`: vertex centre,
/// the `n + 1` nodes of side a's band midline from its clamp to the guide, five points inside
/// the guide, side b's `n + 1` nodes from the guide to its clamp, vertex centre) at the
/// reconstruction model's six joints. `None` for a centreline of another shape.
pub fn model_joints(centreline: &[[f64; 3]]) -> Option<[[f64; 3]; 6]> {
    let len = centreline.len();
    if len < 11 || !(len - 9).is_multiple_of(2) {
        return None;
    }
    let n = (len - 9) / 2;
    Some([0, 1, 1 + n, n + 7, len - 2, len - 1].map(|i| centreline[i]))
}

/// A scenario's ground truth: the full shape and, for warm starts, the state just before it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GroundTruth {
    /// The sculpting step before the final state (progress [`WARM_PROGRESS`]).
    pub before: TruthState,
    /// The final sculpted state.
    pub state: TruthState,
    /// Seconds the simulator took for both states.
    pub seconds: f64,
}

/// Sculpting progress of the state a warm start comes from: the person's previous frame, 5 %
/// of the shape earlier (about 7 mm of travel on a 15 cm bulge).
pub const WARM_PROGRESS: f64 = 0.95;

/// A frame of sensor readings at time `t`: the set extensions themselves when `exact`, else
/// what the ladders decoded (a module with a band that decoded nothing gives no reading).
pub fn frame_of(readings: &[ModuleReading], exact: bool, t: f64) -> Frame {
    let edges = readings
        .iter()
        .map(|m| {
            let v: Option<Vec<f64>> = m
                .bands
                .iter()
                .map(|b| if exact { Some(b.extension) } else { b.decoded })
                .collect();
            v.map(|v| Reading::Bands {
                outer: [v[0], v[2]],
                inner: Some([v[1], v[3]]),
            })
        })
        .collect();
    Frame::new(t, edges)
}

/// The band settings for a scenario's shape at [`WARM_PROGRESS`] and at 1.
fn settings_pair(scenario: &Scenario, ts: &TruthScene) -> Result<[Vec<BandExtensions>; 2]> {
    let at = |amount: f64| {
        settings_for_shape(ts, &scenario.target(amount))
            .map_err(|e| BenchError::truth(&scenario.name, e))
    };
    Ok([at(WARM_PROGRESS)?, at(1.0)?])
}

/// Simulates a scenario: the band settings for its shape at [`WARM_PROGRESS`] then at 1, each
/// solved to equilibrium from the last (as a person sculpts), and read; `physics` with the
/// scenario's load applied ([`Scenario::physics`]).
pub fn ground_truth(scenario: &Scenario, physics: &PhysicsOptions) -> Result<GroundTruth> {
    let physics = &scenario.physics(physics);
    let ts = truth_scene(&scenario.scene);
    let settings = settings_pair(scenario, &ts)?;
    simulate_settings(&scenario.name, &ts, settings, physics)
}

/// Simulates two band settings of a truth scene, the second from the first (as a person
/// sculpts), and reads each through the ladders: what [`ground_truth`] does once it has the
/// settings, for a probe that makes its own (`name` names it in errors).
pub fn simulate_settings(
    name: &str,
    ts: &TruthScene,
    settings: [Vec<BandExtensions>; 2],
    physics: &PhysicsOptions,
) -> Result<GroundTruth> {
    let started = Instant::now();
    let mut sim = TruthSim::new(ts, physics).map_err(|e| BenchError::truth(name, e))?;
    let mut states = Vec::new();
    for (k, settings) in settings.into_iter().enumerate() {
        let solution = sim
            .set_extensions(&settings)
            .map_err(|e| BenchError::truth(name, e))?;
        let readings = read_sensors(&settings, &LadderNoise::default(), 7)
            .map_err(|e| BenchError::truth(name, e))?;
        states.push(TruthState {
            vertices: solution.vertices.iter().map(|v| v.centre).collect(),
            exact: frame_of(&readings, true, k as f64),
            quantised: frame_of(&readings, false, k as f64),
            settings,
            converged: solution.converged,
            residual_force: solution.residual_force,
            polylines: solution
                .centrelines
                .iter()
                .map(|c| model_joints(c))
                .collect::<Option<Vec<_>>>()
                .unwrap_or_default(),
        });
    }
    let state = states.pop().expect("two states");
    let before = states.pop().expect("two states");
    Ok(GroundTruth {
        before,
        state,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Format tag of a cached ground truth.
pub const TRUTH_CACHE_FORMAT: &str = "meshtwin-truth-cache/1";

/// Everything a ground truth is computed from: a cached one is used only when all of it is
/// equal (the simulator's version included; after changing the simulator itself within a
/// version, clear the cache).
#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct CacheKey {
    simulator: String,
    scene: TruthScene,
    settings: [Vec<BandExtensions>; 2],
    physics: PhysicsOptions,
}

/// A cache file: its key and the truth.
#[derive(Serialize, Deserialize)]
struct CacheFile {
    format: String,
    key: CacheKey,
    truth: GroundTruth,
}

/// Where a ground truth came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TruthSource {
    /// Simulated in this call (and, with a cache directory, kept there).
    Simulated,
    /// Read from the cache (its `seconds` are those of the run that simulated it).
    Cached,
    /// Simulated in this call, but the cache could not take it: why.
    NotCached(String),
}

/// [`ground_truth`], kept in `dir` (when given) as `<scenario>.truth.json`: a file whose
/// inputs (the simulator's scene, the band settings, the physics options and the simulator's
/// version) all equal this call's is read instead of simulating; otherwise the truth is
/// simulated and the file replaced. A cache file that cannot be read or parsed is reported
/// (`tracing::warn!`) and simulated over. The file is written whole or not at all (a
/// temporary file, synced, renamed over it); when that fails the truth is still returned,
/// with [`TruthSource::NotCached`] saying why.
pub fn ground_truth_cached(
    scenario: &Scenario,
    physics: &PhysicsOptions,
    dir: Option<&Path>,
) -> Result<(GroundTruth, TruthSource)> {
    let physics = &scenario.physics(physics);
    let Some(dir) = dir else {
        return Ok((ground_truth(scenario, physics)?, TruthSource::Simulated));
    };
    // The scenario's name becomes a file name: one that could leave `dir` is not cached.
    let plain = !scenario.name.is_empty()
        && !scenario.name.starts_with('.')
        && scenario
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !plain {
        let why = format!(
            "scenario name {:?} is not a plain file name (letters, digits, '-', '_', '.')",
            scenario.name
        );
        return Ok((
            ground_truth(scenario, physics)?,
            TruthSource::NotCached(why),
        ));
    }
    let ts = truth_scene(&scenario.scene);
    let settings = settings_pair(scenario, &ts)?;
    let key = CacheKey {
        simulator: meshtwin_truth::VERSION.to_string(),
        scene: ts,
        settings,
        physics: *physics,
    };
    let path = dir.join(format!("{}.truth.json", scenario.name));
    match std::fs::read(&path) {
        Ok(bytes) => match serde_json::from_slice::<CacheFile>(&bytes) {
            Ok(file) if file.format == TRUTH_CACHE_FORMAT && file.key == key => {
                return Ok((file.truth, TruthSource::Cached));
            }
            Ok(_) => tracing::info!(
                path = %path.display(),
                "cached ground truth is for other inputs: simulating"
            ),
            Err(e) => tracing::warn!(
                path = %path.display(),
                error = %e,
                "cached ground truth unreadable: simulating"
            ),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!(
            path = %path.display(),
            error = %e,
            "cached ground truth unreadable: simulating"
        ),
    }
    let truth = simulate_settings(&scenario.name, &key.scene, key.settings.clone(), physics)?;
    let file = CacheFile {
        format: TRUTH_CACHE_FORMAT.to_string(),
        key,
        truth,
    };
    let source = match write_cache(dir, &path, &file) {
        Ok(()) => TruthSource::Simulated,
        Err(e) => TruthSource::NotCached(e.to_string()),
    };
    Ok((file.truth, source))
}

/// Writes a cache file whole: a temporary file in `dir`, flushed, synced, then renamed over
/// `path` (dropped, and so removed, on any error).
fn write_cache(dir: &Path, path: &Path, file: &CacheFile) -> Result<()> {
    let io = |what: &str, e: &dyn std::fmt::Display| {
        BenchError::Io(format!("truth cache {}: {what}: {e}", path.display()))
    };
    std::fs::create_dir_all(dir).map_err(|e| io("creating its directory", &e))?;
    let tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| io("temporary file", &e))?;
    let mut out = std::io::BufWriter::new(tmp);
    serde_json::to_writer(&mut out, file).map_err(|e| io("writing", &e))?;
    // The buffer's last flush is checked here: dropping it would discard a failed write and
    // rename a truncated file into place.
    let tmp = out
        .into_inner()
        .map_err(|e| io("writing", &e.into_error()))?;
    tmp.as_file().sync_all().map_err(|e| io("syncing", &e))?;
    tmp.persist(path).map_err(|e| io("renaming", &e.error))?;
    Ok(())
}
