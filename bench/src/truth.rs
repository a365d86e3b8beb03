//! Ground truth for a scenario: the rod simulator (`meshtwin-truth`), independent of and finer
//! than the reconstruction model, sculpted as a person would and read through the
//! resistive-ladder model.

use std::time::Instant;

use meshtwin::{Frame, Reading, Scene};
use meshtwin_truth::{
    BandExtensions, LadderNoise, ModuleReading, PhysicsOptions, TruthModule, TruthScene, TruthSim,
    read_sensors, settings_for_shape,
};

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
#[derive(Clone, Debug)]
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
}

/// A scenario's ground truth: the full shape and, for warm starts, the state just before it.
#[derive(Clone, Debug)]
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

/// Simulates a scenario: the band settings for its shape at [`WARM_PROGRESS`] then at 1, each
/// solved to equilibrium from the last (as a person sculpts), and read.
pub fn ground_truth(scenario: &Scenario, physics: &PhysicsOptions) -> Result<GroundTruth> {
    let ts = truth_scene(&scenario.scene);
    let started = Instant::now();
    let mut sim = TruthSim::new(&ts, physics).map_err(|e| BenchError::truth(&scenario.name, e))?;
    let mut states = Vec::new();
    for (k, amount) in [WARM_PROGRESS, 1.0].into_iter().enumerate() {
        let settings = settings_for_shape(&ts, &scenario.target(amount))
            .map_err(|e| BenchError::truth(&scenario.name, e))?;
        let solution = sim
            .set_extensions(&settings)
            .map_err(|e| BenchError::truth(&scenario.name, e))?;
        let readings = read_sensors(&settings, &LadderNoise::default(), 7)
            .map_err(|e| BenchError::truth(&scenario.name, e))?;
        states.push(TruthState {
            vertices: solution.vertices.iter().map(|v| v.centre).collect(),
            exact: frame_of(&readings, true, k as f64),
            quantised: frame_of(&readings, false, k as f64),
            settings,
            converged: solution.converged,
            residual_force: solution.residual_force,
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
