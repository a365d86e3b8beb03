//! Studio C: an actuated mesh that follows another studio's geometry.

use std::time::{Duration, Instant};

use meshtwin::inverse::{InverseOptions, retarget};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Frame, Geometry, Options, Reading, Reconstructor, Scene, Sensors, Solver};
use meshtwin_bridge::{
    Bridge, BridgeConfig, PipeEnd, SimRelay, mesh_of_scene, pipe, start_sim_with_source,
    targets_from_reading,
};
use meshtwin_firmware::control::ControlFault;
use meshtwin_firmware::packet::ModuleKind;
use meshtwin_meshsim::SimConfig;

use super::serial::module_bands;
use crate::error::{MirrorError, Result};

/// An actuated studio: given the geometry another studio's mesh has, it computes the band
/// extensions that make its own mesh take that shape (the inverse solve's retarget), drives
/// its actuators to them, and reports the shape its mesh reached.
pub trait ActuatedStudio: Send {
    /// The scene of this studio's own mesh (published as its topology).
    fn scene(&self) -> &Scene;

    /// The target readings (band extensions, a `meshtwin/frame@1`) for this studio's mesh to
    /// take `geometry`, the shape of a mesh of scene `source` (another topology or size is
    /// fine), published under `meshtwin/<studio>/<mesh>/targets`. A geometry this mesh cannot
    /// take is a [`MirrorError::Mesh`] (the library's error, before anything is driven):
    /// [`crate::demo::run_actuated`] refuses that geometry and goes on; any other error (the
    /// mesh's own link failing) ends the studio.
    fn retarget(&mut self, source: &Scene, geometry: &Geometry) -> Result<Frame>;

    /// The shape the actuated mesh reached after the last targets, reconstructed from its own
    /// sensors; compared with the geometry it was asked to follow.
    fn achieved(&mut self) -> Result<Geometry>;

    /// The shape the last targets should give (the inverse solve's prediction), if known.
    fn predicted(&self) -> Option<&Geometry> {
        None
    }

    /// Bands whose motor its mesh stopped on its own (a stall, a motor turning the wrong
    /// way, a sensor fault, a timeout: the modules' control records), summed over every set
    /// of targets that was not reached; 0 for a mesh that cannot tell.
    fn stopped_bands(&self) -> u64 {
        0
    }
}

/// Settings of a [`SimulatedActuated`] studio.
#[derive(Clone, Debug)]
pub struct ActuatedSimConfig {
    /// The mesh simulation (UART rate, noise, the band motors' speed, backlash, stiction).
    pub sim: SimConfig,
    /// The inverse solve's options.
    pub inverse: InverseOptions,
    /// Options of the reconstruction from the mesh's own sensors.
    pub reconstruct: Options,
    /// Longest time the motors get to reach one set of targets before the shape is read.
    pub settle: Duration,
    /// Every sensed band within this of its target counts as reached, metres (one ladder
    /// cell and a little: the sensors read in 2 mm cells).
    pub reached: f64,
    /// The modules' own safe-stop timeout for one set of targets, milliseconds.
    pub target_timeout_ms: u16,
}

impl Default for ActuatedSimConfig {
    fn default() -> Self {
        ActuatedSimConfig {
            sim: SimConfig::default(),
            inverse: InverseOptions {
                check_cold: false,
                ..InverseOptions::default()
            },
            reconstruct: Options::for_solver(Solver::Fast),
            settle: Duration::from_secs(2),
            reached: 0.0025,
            target_timeout_ms: 10_000,
        }
    }
}

/// What a [`SimulatedActuated`] studio did so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatedCounts {
    /// Sets of targets computed and sent.
    pub retargets: u64,
    /// Target commands acknowledged by modules.
    pub targets_acked: u64,
    /// Target commands refused or unanswered.
    pub targets_failed: u64,
    /// Times the motors did not reach every target within the settle time.
    pub not_settled: u64,
    /// Bands found stopped by a fault (the modules' control sweep, read each time the
    /// targets were not reached), summed; each is logged with its module, band and fault.
    pub stopped_bands: u64,
    /// RMS, over every band of the last achieved shape, of reading minus target, metres.
    pub band_error_rms: f64,
    /// Seconds spent in the inverse solve, in total.
    pub inverse_seconds: f64,
}

/// A simulated actuated mesh: the scene's T-Modules, every one actuated, run by the firmware
/// logic in the mesh simulator (band motors with a speed limit, backlash and stiction, each
/// driven closed-loop by the module's own controller on its own ladder readings), reached
/// over the bridge's protocol on an in-memory link. Targets come from retargeting the
/// followed geometry onto this scene; the shape reached is reconstructed from the mesh's own
/// sensor readings.
pub struct SimulatedActuated {
    scene: Scene,
    config: ActuatedSimConfig,
    // Dropped after the bridge (fields drop in order): the simulation stops last.
    bridge: Bridge<PipeEnd>,
    _sim: SimRelay,
    order: Vec<u64>,
    sensors: Sensors,
    reconstructor: Reconstructor,
    targets: Option<Frame>,
    predicted: Option<Geometry>,
    counts: ActuatedCounts,
    faults: Vec<(Option<usize>, usize, ControlFault)>,
}

impl SimulatedActuated {
    /// Starts the simulated mesh of `scene` (relay on edge 0), its bands at rest (the
    /// readings of the scene's own start geometry), and enumerates it.
    pub fn new(scene: Scene, config: ActuatedSimConfig) -> Result<Self> {
        let rest = displaced(&scene, |_| 0.0)
            .and_then(|g| measure(&scene, &g))
            .map_err(|e| MirrorError::mesh("studio C's rest readings", e))?;
        let bands = module_bands(&rest, 0.05);
        let mut mesh = mesh_of_scene(scene.topology(), 0);
        for m in &mut mesh.modules {
            m.kind = ModuleKind::Actuated;
        }
        let order: Vec<u64> = mesh.modules.iter().map(|m| m.id).collect();
        let (host, relay) = pipe();
        let sim = start_sim_with_source(
            mesh,
            config.sim.clone(),
            relay,
            Some(Box::new(move || {
                Box::new(move |i: usize, _id: u64, _t: f64| {
                    bands.get(i).copied().unwrap_or([0.05; 4])
                })
            })),
        )
        .map_err(|e| MirrorError::Source(format!("studio C's simulated mesh: {e}")))?;
        let bridge = Bridge::connect(
            host,
            BridgeConfig {
                check_interval_us: None,
                baud: config.sim.baud,
                ..BridgeConfig::default()
            },
        )
        .map_err(|e| MirrorError::Source(format!("studio C's mesh did not answer: {e}")))?;
        if bridge.map().modules.len() != order.len() {
            return Err(MirrorError::Source(format!(
                "studio C enumerated {} of its {} modules",
                bridge.map().modules.len(),
                order.len()
            )));
        }
        let sensors = scene.sensors;
        Ok(SimulatedActuated {
            reconstructor: Reconstructor::new(scene.clone()),
            scene,
            config,
            bridge,
            _sim: sim,
            order,
            sensors,
            targets: None,
            predicted: None,
            counts: ActuatedCounts::default(),
            faults: Vec::new(),
        })
    }

    /// What it did so far.
    pub fn counts(&self) -> ActuatedCounts {
        self.counts
    }

    /// The bands found stopped by a fault the last time the targets were not reached: (scene
    /// edge, band, fault), the edge `None` for a module not in the scene.
    pub fn last_faults(&self) -> &[(Option<usize>, usize, ControlFault)] {
        &self.faults
    }

    /// Reads the modules' band controllers and counts, and logs, every band a fault stopped:
    /// why a set of targets was not reached, when a motor is to blame.
    fn read_faults(&mut self) -> Result<()> {
        let sweep = self
            .bridge
            .control_sweep()
            .map_err(|e| MirrorError::Source(format!("studio C's mesh: {e}")))?;
        if !sweep.complete {
            tracing::warn!(
                "studio C: the control sweep came back incomplete ({} of {} modules)",
                sweep.status.len(),
                self.order.len()
            );
        }
        self.faults.clear();
        for (id, band, fault) in sweep.faults() {
            let edge = self.order.iter().position(|&o| o == id);
            self.faults.push((edge, band, fault));
            tracing::warn!(
                "studio C: module {id:#018x} (edge {edge:?}) band {band}: motor stopped: {fault:?}"
            );
            self.counts.stopped_bands += 1;
        }
        Ok(())
    }

    /// Largest and RMS difference between the sensed bands of `frame` and the targets,
    /// metres, over the bands both have.
    fn band_error(&self, frame: &Frame) -> Option<(f64, f64)> {
        let targets = self.targets.as_ref()?;
        let (mut max, mut sq, mut n) = (0.0f64, 0.0, 0usize);
        for (got, want) in frame.edges.iter().zip(&targets.edges) {
            let (
                Some(Reading::Bands { outer, inner }),
                Some(Reading::Bands {
                    outer: to,
                    inner: ti,
                }),
            ) = (got, want)
            else {
                continue;
            };
            let mut pairs: Vec<(f64, f64)> =
                outer.iter().copied().zip(to.iter().copied()).collect();
            if let (Some(i), Some(t)) = (inner, ti) {
                pairs.extend(i.iter().copied().zip(t.iter().copied()));
            }
            for (a, b) in pairs {
                max = max.max((a - b).abs());
                sq += (a - b) * (a - b);
                n += 1;
            }
        }
        (n > 0).then(|| (max, (sq / n as f64).sqrt()))
    }
}

impl ActuatedStudio for SimulatedActuated {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn retarget(&mut self, source: &Scene, geometry: &Geometry) -> Result<Frame> {
        let started = Instant::now();
        let inv = retarget(&self.scene, source, geometry, &self.config.inverse)
            .map_err(|e| MirrorError::mesh("studio C's retarget", e))?;
        self.counts.inverse_seconds += started.elapsed().as_secs_f64();
        self.counts.retargets += 1;
        for (k, reading) in inv.frame.edges.iter().enumerate() {
            let Some(t) = reading
                .as_ref()
                .and_then(|r| targets_from_reading(r, self.config.target_timeout_ms))
            else {
                continue;
            };
            match self
                .bridge
                .set_targets(self.order[k], t)
                .map_err(|e| MirrorError::Source(format!("studio C's mesh: {e}")))?
            {
                Ok(()) => self.counts.targets_acked += 1,
                Err(why) => {
                    tracing::warn!("studio C: edge {k}: {why}");
                    self.counts.targets_failed += 1;
                }
            }
        }
        self.targets = Some(inv.frame.clone());
        self.predicted = Some(inv.geometry);
        Ok(inv.frame)
    }

    fn achieved(&mut self) -> Result<Geometry> {
        let deadline = Instant::now() + self.config.settle;
        let frame = loop {
            let f = self
                .bridge
                .next_frame(&self.order, self.sensors)
                .map_err(|e| MirrorError::Source(format!("studio C's mesh: {e}")))?;
            let error = self.band_error(&f.frame);
            let reached =
                f.missing == 0 && error.is_some_and(|(max, _)| max <= self.config.reached);
            if reached || Instant::now() >= deadline {
                if !reached {
                    self.counts.not_settled += 1;
                    self.read_faults()?;
                }
                if let Some((_, rms)) = error {
                    self.counts.band_error_rms = rms;
                }
                break f.frame;
            }
        };
        self.reconstructor
            .solve(&frame, &self.config.reconstruct)
            .map_err(|e| MirrorError::mesh("studio C's reconstruction", e))
    }

    fn predicted(&self) -> Option<&Geometry> {
        self.predicted.as_ref()
    }

    fn stopped_bands(&self) -> u64 {
        self.counts.stopped_bands
    }
}
