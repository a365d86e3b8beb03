//! Studio A's frames from a relay over a serial port: [`SerialSource`], the bridge as a
//! [`FrameSource`], with a simulated mesh behind a pseudo-terminal when there is no hardware.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use meshtwin::measure::measure;
use meshtwin::{Frame, Geometry, Reading, Scene, Sensors};
use meshtwin_bridge::{
    Bridge, BridgeConfig, Link, MatchOptions, ReopenPolicy, ReopeningLink, SerialLink, SimRelay,
    Stats, match_topology, mesh_of_scene, start_sim_relay_with_source,
};
use meshtwin_meshsim::SimConfig;

use super::{FrameSource, Sculptor};
use crate::error::{MirrorError, Result};

/// A boxed link, so that sources over different kinds of link are one type.
type BoxedLink = Box<dyn Link + Send>;

/// Each module's four band extensions in the mesh simulator's order (outer a, inner a, outer b,
/// inner b) from a frame of one module per edge: an outer-only reading gives its outer bands for
/// the inner ones too, a module with no band reading `fallback` on every band.
pub(crate) fn module_bands(frame: &Frame, fallback: f64) -> Vec<[f64; 4]> {
    frame
        .edges
        .iter()
        .map(|r| match r {
            Some(Reading::Bands { outer, inner }) => {
                let i = inner.unwrap_or(*outer);
                [outer[0], i[0], outer[1], i[1]]
            }
            _ => [fallback; 4],
        })
        .collect()
}

/// Time the simulated mesh's ladders get to settle on a new shape before it is read.
const SETTLE: Duration = Duration::from_millis(15);

/// The scripted person of a simulated mesh: the designed shapes, one per frame, and which
/// one the mesh's bands are set to now.
struct Script {
    sculptor: Sculptor,
    current: Arc<AtomicUsize>,
    designed: Option<Geometry>,
}

/// Frames read from a relay over a serial port by the bridge, in the scene's edge order, one
/// sweep per call (the caller paces them; `t` is the sweep's time from connecting): the same
/// path a physical mesh takes (port, relay, hop-routed sweeps, ladders read by the firmware).
///
/// [`SerialSource::open`] reads a relay on a port; [`SerialSource::simulated`] starts the
/// mesh simulator (every module running the firmware logic over timed UART links) behind a
/// pseudo-terminal, its bands set by a [`Sculptor`]'s designed shapes, and reads it through
/// that pseudo-terminal.
pub struct SerialSource {
    scene: Scene,
    bridge: Bridge<BoxedLink>,
    order: Vec<Option<u64>>,
    reversed: Vec<bool>,
    sensors: Sensors,
    frames: u64,
    next: u64,
    script: Option<Script>,
    /// Readings dropped because no module can give them ([`Frame::drop_impossible`]).
    impossible_readings: u64,
    // Declared last: the simulation stops after the bridge is gone.
    _sim: Option<SimRelay>,
}

impl SerialSource {
    /// Opens the relay on `port` (opened again if it vanishes: give a `/dev/serial/by-id/`
    /// path), enumerates the mesh and matches it to `scene` by its cabling (`relay_edge`, when
    /// known, breaks the scene's symmetries), for `frames` frames; a match that is not exact
    /// is an error naming the mismatches.
    pub fn open(scene: Scene, port: &str, relay_edge: Option<usize>, frames: u64) -> Result<Self> {
        let path = port.to_string();
        let link = ReopeningLink::new(
            move || SerialLink::open(&path, 1_000_000).map_err(std::io::Error::other),
            ReopenPolicy::default(),
        )
        .map_err(|e| MirrorError::Source(format!("cannot open serial port {port}: {e}")))?;
        Self::connect(scene, Box::new(link), relay_edge, frames)
    }

    /// A simulated studio A: `sculptor`'s scene as a simulated mesh (relay on edge 0) behind a
    /// pseudo-terminal, its bands set to the designed shape of each frame in turn (exact band
    /// extensions: the firmware's ladders quantise them and add their ADC noise), read back
    /// through the pty by the bridge. `reference` is the designed shape of the last frame.
    pub fn simulated(sculptor: Sculptor, frames: u64, sim: SimConfig) -> Result<Self> {
        let scene = sculptor.scene().clone();
        let mut bands: Vec<Vec<[f64; 4]>> = Vec::new();
        for k in 0..frames.max(1) {
            let f = measure(&scene, &sculptor.designed_at(k)?)
                .map_err(|e| MirrorError::mesh(format!("measuring frame {k}"), e))?;
            bands.push(module_bands(&f, 0.0));
        }
        let current = Arc::new(AtomicUsize::new(0));
        let now = Arc::clone(&current);
        let relay = start_sim_relay_with_source(
            mesh_of_scene(scene.topology(), 0),
            sim,
            Some(Box::new(move || {
                Box::new(move |i: usize, _id: u64, _t: f64| {
                    let k = now.load(Ordering::Relaxed).min(bands.len() - 1);
                    bands[k].get(i).copied().unwrap_or([0.0; 4])
                })
            })),
        )
        .map_err(|e| MirrorError::Source(format!("studio A's simulated mesh: {e}")))?;
        let port = relay
            .path()
            .ok_or_else(|| MirrorError::Source("the simulated relay has no pty".into()))?
            .to_string();
        let path = port.clone();
        let link = ReopeningLink::new(
            move || SerialLink::open(&path, 1_000_000).map_err(std::io::Error::other),
            ReopenPolicy::default(),
        )
        .map_err(|e| MirrorError::Source(format!("cannot open {port}: {e}")))?;
        let mut s = Self::connect(scene, Box::new(link), Some(0), frames)?;
        s.script = Some(Script {
            sculptor,
            current,
            designed: None,
        });
        s._sim = Some(relay);
        tracing::info!("studio A reads its simulated mesh through {port}");
        Ok(s)
    }

    fn connect(
        scene: Scene,
        link: BoxedLink,
        relay_edge: Option<usize>,
        frames: u64,
    ) -> Result<Self> {
        let bridge = Bridge::connect(link, BridgeConfig::default())
            .map_err(|e| MirrorError::Source(format!("no relay answered: {e}")))?;
        let m = match_topology(
            bridge.map(),
            &scene,
            MatchOptions {
                relay_edge,
                ..MatchOptions::default()
            },
        );
        if !m.is_exact() {
            let listed: Vec<String> = m.mismatches.iter().take(6).map(|x| x.to_string()).collect();
            return Err(MirrorError::Source(format!(
                "the mesh on the port does not match the scene ({} mismatches): {}",
                m.mismatches.len(),
                listed.join("; ")
            )));
        }
        let sensors = scene.sensors;
        Ok(SerialSource {
            order: m.assignment.order(),
            reversed: m.assignment.reversed.clone(),
            scene,
            bridge,
            sensors,
            frames,
            next: 0,
            script: None,
            impossible_readings: 0,
            _sim: None,
        })
    }

    /// The bridge's counters (CRC errors, timeouts, missing readings, ...).
    pub fn stats(&self) -> Stats {
        self.bridge.stats()
    }

    /// How many readings were dropped because no module of the scene can give them (each
    /// also logged, naming its frame, edge and value): the rest of their frames went on.
    pub fn impossible_readings(&self) -> u64 {
        self.impossible_readings
    }
}

impl FrameSource for SerialSource {
    fn scene(&self) -> &Scene {
        &self.scene
    }

    fn next_frame(&mut self) -> Result<Option<Frame>> {
        if self.next >= self.frames {
            return Ok(None);
        }
        let k = self.next;
        if let Some(s) = &self.script {
            // The person moves the bands to frame k's shape; the ladders settle on them
            // (the firmware confirms a new cell over two 2 ms scans) before the sweep.
            s.current.store(k as usize, Ordering::Relaxed);
            std::thread::sleep(SETTLE);
        }
        let f = self
            .bridge
            .next_frame_oriented(&self.order, &self.reversed, self.sensors)
            .map_err(|e| MirrorError::Source(format!("reading frame {k} from the relay: {e}")))?;
        for n in self.bridge.take_notices() {
            tracing::warn!("studio A's bridge: {n}");
        }
        let mut frame = f.frame;
        frame.seq = Some(k);
        // One module reporting what no module can (a damaged ladder, a misread probe) costs
        // its own reading, not the frame: the studios would refuse the frame whole.
        for (e, problem) in frame.drop_impossible(&self.scene) {
            self.impossible_readings += 1;
            tracing::warn!("studio A: frame {k}: edge {e}'s reading dropped: {problem}");
        }
        if let Some(s) = &mut self.script {
            s.designed = Some(s.sculptor.designed_at(k)?);
        }
        self.next += 1;
        Ok(Some(frame))
    }

    fn reference(&self) -> Option<&Geometry> {
        self.script.as_ref().and_then(|s| s.designed.as_ref())
    }
}
