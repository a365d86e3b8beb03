//! The two-studio mirror, run in one process: studio A streams a mesh's frames over Zenoh,
//! studio B reconstructs each frame locally and publishes its geometry, and A measures how
//! faithfully and how fast its mesh is mirrored.
//!
//! The roles are functions a separate process can run as well: [`run_source`] (studio A, any
//! [`FrameSource`]), [`run_mirror`] (studio B) and [`run_actuated`] (studio C, any
//! [`ActuatedStudio`], such as the simulated actuated mesh [`crate::studio::SimulatedActuated`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use meshtwin::{Frame, Geometry, Options, Reconstructor};
use serde::Serialize;
use zenoh::{Session, Wait};

use crate::error::{MirrorError, Result};
use crate::net::{
    self, Counts, LocalStudio, NetConfig, Presence, PresenceEvent, RemoteStudio, Status, StudioKey,
};
use crate::studio::{
    ActuatedStudio, FrameSource, Percentiles, View, rms_distance, rms_surface_distance,
    rms_vertex_distance,
};

/// How studio A paces its frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pace {
    /// A fixed rate, frames per second (a sensor sweep).
    Rate(f64),
    /// The next frame leaves when the previous frame's geometry has come back: latency with
    /// no queueing, and the throughput of one frame in flight.
    Lockstep,
    /// Every frame at once: the throughput when B is the bottleneck.
    Flood,
}

impl Pace {
    /// The time between two frames of a [`Pace::Rate`] (`None` for the other paces); an
    /// error for a rate that is not a positive number or so small that the clock cannot
    /// count from now to its second frame.
    pub fn period(self) -> Result<Option<Duration>> {
        let Pace::Rate(hz) = self else {
            return Ok(None);
        };
        match Duration::try_from_secs_f64(1.0 / hz) {
            Ok(period) if hz > 0.0 && Instant::now().checked_add(period).is_some() => {
                Ok(Some(period))
            }
            _ => Err(MirrorError::Source(format!(
                "a frame rate of {hz} per second is not a positive rate whose period a clock \
                 can count"
            ))),
        }
    }
}

/// Refuses a studio whose own key is one of the studios it listens to: it would publish
/// under that studio's prefix (two publishers of one studio), answer its late joiners, and
/// hold its presence token, so that studio's leaving would never be seen.
fn distinct<'a>(
    role: &str,
    own: &StudioKey,
    others: impl IntoIterator<Item = &'a StudioKey>,
) -> Result<()> {
    match others.into_iter().find(|k| *k == own) {
        Some(k) => Err(MirrorError::Config(format!(
            "the {role} {} listens to {}, its own key: give the two studios different names",
            own.prefix(),
            k.prefix()
        ))),
        None => Ok(()),
    }
}

/// Studio B's side: whose frames it mirrors and how it reconstructs them.
#[derive(Clone, Debug)]
pub struct MirrorConfig {
    /// The studio and mesh whose frames are mirrored.
    pub source: StudioKey,
    /// This studio's key (its geometry is published under it).
    pub own: StudioKey,
    /// Reconstruction options.
    pub options: Options,
    /// How long to wait for the source's topology.
    pub join_timeout: Duration,
    /// Reconstruct only the newest frame waiting, passing over older ones (counted in
    /// [`MirrorSummary::superseded`]): a mesh whose solve is slower than its frames come then
    /// lags by one solve, not by a growing queue. Off: every frame is reconstructed.
    pub latest_only: bool,
}

/// What studio B did.
#[derive(Clone, Debug, Default)]
pub struct MirrorSummary {
    /// Frames reconstructed.
    pub frames: u64,
    /// How many solves converged.
    pub converged: u64,
    /// Wall time of each solve, seconds.
    pub solve_seconds: Vec<f64>,
    /// Frames received but passed over for a newer one (with `latest_only`).
    pub superseded: u64,
    /// How many answers warned that the readings leave the shape undetermined
    /// (`SoftMode::is_undetermined`: the softest motion changes no reading at first order,
    /// or the readings' quantisation moves the answer beyond `SoftMode::WARN_MM` along it;
    /// counted only with `Options::softest_mode`, which computes that motion for every frame).
    pub undetermined: u64,
    /// What its frame inbox accepted and refused.
    pub counts: Counts,
}

/// Studio B: joins `config.source`, reconstructs every frame it receives (warm-started from
/// the previous one), publishes each geometry under `config.own` stamped with the frame's
/// sequence number and departure time, shows it on `view`, and publishes its status. Runs
/// until `stop` is set or the source studio leaves.
pub fn run_mirror(
    session: &Session,
    config: &MirrorConfig,
    mut view: Option<&mut (dyn View + 'static)>,
    stop: &AtomicBool,
) -> Result<MirrorSummary> {
    distinct("mirror", &config.own, [&config.source])?;
    let presence = Presence::watch(session)?;
    let remote = RemoteStudio::join(session, config.source.clone(), config.join_timeout)?;
    let scene = remote.scene().clone();
    let frames = remote.frames()?;
    // Opened after the frame subscription: our presence token says we are ready.
    let own = LocalStudio::open(session, config.own.clone(), &scene)?;
    let mut reconstructor = Reconstructor::new(scene.clone());
    let mut summary = MirrorSummary::default();
    let mut status = Status::new("mirror");
    while !stop.load(Ordering::Relaxed) {
        while let Some(event) = presence.recv_timeout(Duration::ZERO)? {
            if event == PresenceEvent::Left(config.source.clone()) {
                tracing::info!("{} left", config.source.prefix());
                summary.counts = frames.counts();
                return Ok(summary);
            }
        }
        let Some(mut m) = frames.recv_timeout(Duration::from_millis(50))? else {
            continue;
        };
        if config.latest_only {
            while let Some(newer) = frames.try_recv()? {
                m = newer;
                summary.superseded += 1;
            }
        }
        let geometry = reconstructor
            .solve(&m.value, &config.options)
            .map_err(|e| MirrorError::mesh(format!("reconstructing frame {}", m.stamp.seq), e))?;
        own.publish_geometry(&geometry, m.stamp.seq, Some(m.stamp.sent_ns))?;
        if !geometry.converged {
            tracing::warn!(
                seq = m.stamp.seq,
                iterations = geometry.iterations,
                warnings = ?geometry.warnings,
                "frame reconstructed without converging"
            );
        }
        summary.frames += 1;
        summary.converged += u64::from(geometry.converged);
        summary.undetermined += u64::from(
            geometry
                .residuals
                .softest_mode
                .as_ref()
                .is_some_and(|m| m.is_undetermined()),
        );
        summary.solve_seconds.push(geometry.seconds);
        let counts = frames.counts();
        status.frames = summary.frames;
        status.rejected = counts.rejected;
        status.missed = counts.missed;
        status.last_seq = Some(m.stamp.seq);
        status.converged = Some(geometry.converged);
        status.solve_seconds = Some(geometry.seconds);
        own.publish_status(&status)?;
        if let Some(v) = view.as_deref_mut() {
            v.show(&scene, m.stamp.seq, m.value.t, &geometry)?;
        }
    }
    if let Some(v) = view {
        v.flush()?;
    }
    summary.counts = frames.counts();
    Ok(summary)
}

/// Studio C's side: whose geometry it follows.
#[derive(Clone, Debug)]
pub struct ActuatedConfig {
    /// The studio whose geometry is followed (the mirror, B).
    pub follow: StudioKey,
    /// This studio's key (its targets are published under it).
    pub own: StudioKey,
    /// How long to wait for the followed studio's topology.
    pub join_timeout: Duration,
}

/// What studio C did.
#[derive(Clone, Debug, Default)]
pub struct ActuatedSummary {
    /// Geometries followed.
    pub frames: u64,
    /// Geometries passed over because a newer one had come meanwhile (studio C follows the
    /// latest shape, not a queue of old ones).
    pub skipped: u64,
    /// Geometries this studio's mesh cannot take (its retarget refused them with a library
    /// error: a shape off its anchors, collapsed, out of the modules' reach), each logged
    /// with why and passed over; the mesh keeps its last targets.
    pub refused: u64,
    /// RMS distance from every member polyline point of the achieved shapes to the surface of
    /// the geometries followed, metres; `None` when none was comparable.
    pub tracking_rms: Option<f64>,
    /// RMS distance between the achieved shapes and the shapes the targets should give (the
    /// inverse solve's prediction), over every member polyline point, metres: what the motors
    /// and the sensors lose.
    pub prediction_rms: Option<f64>,
    /// RMS distance from the predicted shapes to the surface followed, metres: what the
    /// retarget itself cannot reach.
    pub fit_rms: Option<f64>,
    /// Time from a geometry arriving to the achieved shape, seconds (retarget, drive, read).
    pub follow_seconds: Vec<f64>,
    /// Bands whose motor the mesh stopped on its own ([`ActuatedStudio::stopped_bands`]).
    pub stopped_bands: u64,
}

/// Sums of squares and counts, for RMS figures pooled over frames.
#[derive(Clone, Copy, Default)]
struct Pooled {
    sq: f64,
    n: usize,
}

impl Pooled {
    fn add(&mut self, rms: Option<f64>, weight: usize) {
        if let Some(d) = rms {
            self.sq += d * d * weight as f64;
            self.n += weight;
        }
    }

    fn rms(self) -> Option<f64> {
        (self.n > 0).then(|| (self.sq / self.n as f64).sqrt())
    }
}

/// Studio C: follows `config.follow`'s geometry: for each, asks `studio` for its target
/// band extensions, publishes them under `config.own`'s `targets`, and compares the shape
/// its mesh reached with the geometry it followed. A geometry whose retarget fails with
/// [`MirrorError::Mesh`] is refused and counted ([`ActuatedSummary::refused`]); any other
/// error of `studio` ends the run. Runs until `stop` is set or the followed studio leaves.
pub fn run_actuated(
    session: &Session,
    config: &ActuatedConfig,
    studio: &mut dyn ActuatedStudio,
    stop: &AtomicBool,
) -> Result<ActuatedSummary> {
    distinct("actuated studio", &config.own, [&config.follow])?;
    let presence = Presence::watch(session)?;
    let remote = RemoteStudio::join(session, config.follow.clone(), config.join_timeout)?;
    let geometry = remote.geometry()?;
    let own = LocalStudio::open(session, config.own.clone(), studio.scene())?;
    let mut summary = ActuatedSummary::default();
    let (mut tracking, mut prediction, mut fit) =
        (Pooled::default(), Pooled::default(), Pooled::default());
    let finish = |mut s: ActuatedSummary, t: Pooled, p: Pooled, f: Pooled| {
        s.tracking_rms = t.rms();
        s.prediction_rms = p.rms();
        s.fit_rms = f.rms();
        s
    };
    while !stop.load(Ordering::Relaxed) {
        while let Some(event) = presence.recv_timeout(Duration::ZERO)? {
            if event == PresenceEvent::Left(config.follow.clone()) {
                summary.stopped_bands = studio.stopped_bands();
                return Ok(finish(summary, tracking, prediction, fit));
            }
        }
        let Some(mut m) = geometry.recv_timeout(Duration::from_millis(50))? else {
            continue;
        };
        while let Some(newer) = geometry.try_recv()? {
            m = newer;
            summary.skipped += 1;
        }
        let arrived = Instant::now();
        // A geometry from the network that this mesh cannot take is data, not a failure of
        // the studio: it is refused and the next one followed.
        let targets = match studio.retarget(remote.scene(), &m.value) {
            Ok(t) => t,
            Err(e @ MirrorError::Mesh { .. }) => {
                tracing::warn!(seq = m.stamp.seq, "studio C cannot follow a geometry: {e}");
                summary.refused += 1;
                continue;
            }
            Err(e) => return Err(e),
        };
        own.publish_targets(&targets, m.stamp.seq, m.stamp.frame_sent_ns)?;
        let achieved = studio.achieved()?;
        summary.follow_seconds.push(arrived.elapsed().as_secs_f64());
        let k: usize = achieved.members.iter().map(Vec::len).sum();
        tracking.add(rms_surface_distance(&achieved, remote.scene(), &m.value), k);
        if let Some(p) = studio.predicted() {
            prediction.add(rms_distance(&achieved, p), k);
            let kp: usize = p.members.iter().map(Vec::len).sum();
            fit.add(rms_surface_distance(p, remote.scene(), &m.value), kp);
        }
        summary.frames += 1;
    }
    summary.stopped_bands = studio.stopped_bands();
    Ok(finish(summary, tracking, prediction, fit))
}

/// One frame's journey, as studio A saw it.
#[derive(Clone, Debug)]
pub struct Trip {
    /// The frame A sent.
    pub frame: Frame,
    /// The shape the source knew the mesh had, if it knew.
    pub reference: Option<Geometry>,
    /// Payload and attachment bytes of the frame.
    pub frame_bytes: usize,
    /// The mirror's geometry of it, once back.
    pub geometry: Option<Geometry>,
    /// Payload bytes of that geometry.
    pub geometry_bytes: usize,
    /// From the frame leaving A to its geometry leaving B, seconds.
    pub latency: Option<f64>,
    /// From the frame leaving A to its geometry arriving back at A, seconds.
    pub roundtrip: Option<f64>,
}

/// What studio A saw of a run.
#[derive(Clone, Debug, Default)]
pub struct SourceRun {
    /// One entry per frame sent, in order.
    pub trips: Vec<Trip>,
    /// Wall time from the first frame leaving to the last geometry arriving, seconds.
    pub seconds: f64,
    /// What A's geometry inbox accepted and refused.
    pub counts: Counts,
}

/// Studio A: publishes `source`'s frames under `key` at `pace`. With a `mirror`, it first
/// waits (at most `join_timeout`) until the mirror and every studio in `also` are present,
/// then collects the mirror's geometry of each frame, waiting at most `drain` after the last.
#[allow(clippy::too_many_arguments)]
pub fn run_source(
    session: &Session,
    key: &StudioKey,
    source: &mut dyn FrameSource,
    pace: Pace,
    mirror: Option<&StudioKey>,
    also: &[StudioKey],
    join_timeout: Duration,
    drain: Duration,
) -> Result<SourceRun> {
    let period = pace.period()?;
    distinct("source", key, mirror.into_iter().chain(also))?;
    let presence = Presence::watch(session)?;
    let local = LocalStudio::open(session, key.clone(), source.scene())?;
    for k in mirror.into_iter().chain(also) {
        presence.wait_for(k, join_timeout)?;
    }
    let geometry = match mirror {
        Some(m) => Some(RemoteStudio::join(session, m.clone(), join_timeout)?.geometry()?),
        None => None,
    };
    let mut run = SourceRun::default();
    let mut status = Status::new("source");
    let mut waiting = 0usize;
    let started = Instant::now();
    let mut next_due = started;
    let mut index = std::collections::HashMap::new();
    let receive = |run: &mut SourceRun,
                   index: &std::collections::HashMap<u64, usize>,
                   until: Instant|
     -> Result<usize> {
        let mut got = 0;
        let Some(geometry) = &geometry else {
            std::thread::sleep(until.saturating_duration_since(Instant::now()));
            return Ok(0);
        };
        loop {
            let left = until.saturating_duration_since(Instant::now());
            let Some(m) = geometry.recv_timeout(left)? else {
                return Ok(got);
            };
            let Some(trip) = index.get(&m.stamp.seq).map(|&i| &mut run.trips[i]) else {
                tracing::warn!("geometry for frame {} that was not sent", m.stamp.seq);
                continue;
            };
            if let Some(sent) = m.stamp.frame_sent_ns {
                trip.latency = Some(m.stamp.sent_ns.saturating_sub(sent) as f64 * 1e-9);
                trip.roundtrip = Some(m.received_ns.saturating_sub(sent) as f64 * 1e-9);
            }
            trip.geometry = Some(m.value);
            trip.geometry_bytes = m.bytes;
            got += 1;
            if Instant::now() >= until {
                return Ok(got);
            }
        }
    };
    while let Some(frame) = source.next_frame()? {
        match pace {
            Pace::Rate(_) => {
                let now = Instant::now();
                if next_due > now {
                    let got = receive(&mut run, &index, next_due)?;
                    waiting = waiting.saturating_sub(got);
                }
                next_due = next_due
                    .checked_add(period.unwrap_or_default())
                    .ok_or_else(|| {
                        MirrorError::Source(format!(
                            "frame {}: the clock cannot count to the next frame's time",
                            frame.seq.unwrap_or_default()
                        ))
                    })?;
            }
            Pace::Lockstep | Pace::Flood => {}
        }
        let published = local.publish_frame(&frame)?;
        index.insert(published.stamp.seq, run.trips.len());
        run.trips.push(Trip {
            frame,
            reference: source.reference().cloned(),
            frame_bytes: published.bytes + published.attachment_bytes,
            geometry: None,
            geometry_bytes: 0,
            latency: None,
            roundtrip: None,
        });
        waiting += usize::from(geometry.is_some());
        if pace == Pace::Flood {
            // Take what has come back, so that a full receive queue never stalls the links.
            let got = receive(&mut run, &index, Instant::now())?;
            waiting = waiting.saturating_sub(got);
        }
        if pace == Pace::Lockstep {
            let deadline = Instant::now() + drain;
            while waiting > 0 && Instant::now() < deadline {
                let got = receive(&mut run, &index, Instant::now() + Duration::from_millis(1))?;
                waiting = waiting.saturating_sub(got);
            }
        }
        status.frames += 1;
        status.last_seq = published.stamp.seq.into();
        if status.frames.is_multiple_of(10) {
            local.publish_status(&status)?;
        }
    }
    local.publish_status(&status)?;
    let deadline = Instant::now() + drain;
    while waiting > 0 && Instant::now() < deadline {
        let got = receive(&mut run, &index, Instant::now() + Duration::from_millis(20))?;
        waiting = waiting.saturating_sub(got);
    }
    run.seconds = started.elapsed().as_secs_f64();
    run.counts = geometry.map(|g| g.counts()).unwrap_or_default();
    Ok(run)
}

/// Byte counts per message, averaged over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Bytes {
    /// A frame's payload and stamp.
    pub frame: f64,
    /// A geometry's payload.
    pub geometry: f64,
}

/// The demo's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoReport {
    /// Frames studio A published.
    pub frames: u64,
    /// RMS distance, over every member polyline point of every frame, between B's geometry
    /// (as received back at A) and A's own reconstruction of the same frame, millimetres.
    pub mirror_rms_mm: Option<f64>,
    /// From a frame leaving A to B's geometry of it leaving B, milliseconds.
    pub latency_ms: Option<Percentiles>,
    /// RMS distance from the shape actuated studio C reached (reconstructed from its own
    /// sensors) to the surface of B's geometry it followed, over every member polyline point
    /// of every shape it followed, millimetres; null without a studio C.
    pub actuated_tracking_rms_mm: Option<f64>,
    /// Studio C's achieved shapes against the shapes its targets should give (the inverse
    /// solve's prediction), millimetres: what its motors and sensors lose.
    pub actuated_prediction_rms_mm: Option<f64>,
    /// Studio C's predicted shapes against the surface followed, millimetres: what the
    /// retarget onto its mesh cannot reach.
    pub actuated_fit_rms_mm: Option<f64>,
    /// Geometries studio C followed (it follows the latest, passing over older ones).
    pub actuated_frames: u64,
    /// Studio C's time from a geometry arriving to its mesh's shape read back, milliseconds.
    pub actuated_follow_ms: Option<Percentiles>,
    /// Bands whose motor studio C's mesh stopped on its own (stall, wrong way, sensor,
    /// timeout), as its modules' control records said; 0 without a studio C.
    pub actuated_stopped_bands: u64,
    /// What `mirror_rms_mm` compares against.
    pub mirror_reference: String,
    /// RMS distance between B's vertex centres and the designed surface the source sculpted,
    /// over every vertex of every frame, millimetres: how closely the reconstruction model
    /// follows a shape that is not one of its equilibria, from 2 mm-quantised readings.
    pub designed_rms_mm: Option<f64>,
    /// From a frame leaving A to B's geometry of it arriving back at A, milliseconds.
    pub roundtrip_ms: Option<Percentiles>,
    /// B's solve time per frame, milliseconds.
    pub solve_ms: Option<Percentiles>,
    /// Geometries that came back.
    pub reconstructed: u64,
    /// Of those, how many solves converged.
    pub converged: u64,
    /// Of B's solves, how many warned that the readings leave the shape undetermined
    /// ([`MirrorSummary::undetermined`]; 0 unless B's options ask for the softest mode).
    pub undetermined: u64,
    /// Geometries back per second of the run.
    pub throughput_fps: f64,
    /// Bytes per message.
    pub bytes: Bytes,
    /// Messages B and A refused.
    pub rejected: u64,
    /// Frames B missed in the sequence.
    pub missed: u64,
    /// Frames B received but passed over for a newer one (latest-only mirroring).
    pub superseded: u64,
}

/// Everything the in-process demo needs.
pub struct Demo {
    /// Studio A's key.
    pub a: StudioKey,
    /// Studio B's key.
    pub b: StudioKey,
    /// Studio C's key (used when an actuated studio is given).
    pub c: StudioKey,
    /// How A paces its frames.
    pub pace: Pace,
    /// B's reconstruction options.
    pub options: Options,
    /// How long A waits for the last geometry after its last frame.
    pub drain: Duration,
    /// B reconstructs only the newest frame waiting ([`MirrorConfig::latest_only`]).
    pub latest_only: bool,
}

impl Demo {
    /// Studios `a` and `b` of mesh `mesh`, at `pace`, default options.
    pub fn new(mesh: &str, pace: Pace) -> Result<Self> {
        Ok(Demo {
            a: StudioKey::new("studio-a", mesh)?,
            b: StudioKey::new("studio-b", mesh)?,
            c: StudioKey::new("studio-c", mesh)?,
            pace,
            options: Options::default(),
            drain: Duration::from_secs(20),
            latest_only: false,
        })
    }

    /// Runs the demo: A's session listens on a free loopback port, B's connects to it (peer
    /// mode, multicast scouting off, nothing else running); B reconstructs in its own thread
    /// and shows its geometry on `view`; studio C, when given, follows B's geometry in a
    /// third session and thread.
    pub fn run(
        &self,
        source: &mut dyn FrameSource,
        view: Option<Box<dyn View>>,
        actuated: Option<Box<dyn ActuatedStudio>>,
    ) -> Result<DemoReport> {
        let port = net::free_loopback_port()?;
        let session_a = net::open(&NetConfig::loopback(Some(port), &[]))?;
        let session_b = net::open(&NetConfig::loopback(None, &[port]))?;
        let stop = Arc::new(AtomicBool::new(false));
        let c = match actuated {
            Some(mut studio) => {
                let session_c = net::open(&NetConfig::loopback(None, &[port]))?;
                let config = ActuatedConfig {
                    follow: self.b.clone(),
                    own: self.c.clone(),
                    join_timeout: Duration::from_secs(30),
                };
                let c_stop = Arc::clone(&stop);
                let handle = std::thread::Builder::new()
                    .name("studio-c".into())
                    .spawn(move || {
                        let r = run_actuated(&session_c, &config, studio.as_mut(), &c_stop);
                        let _ = session_c.close().wait();
                        r
                    })
                    .map_err(|e| MirrorError::Config(format!("cannot start studio C: {e}")))?;
                Some(handle)
            }
            None => None,
        };
        let mirror_config = MirrorConfig {
            source: self.a.clone(),
            own: self.b.clone(),
            options: self.options,
            join_timeout: Duration::from_secs(30),
            latest_only: self.latest_only,
        };
        let b_stop = Arc::clone(&stop);
        let b_session = session_b.clone();
        let b = std::thread::Builder::new()
            .name("studio-b".into())
            .spawn(move || {
                let mut view = view;
                run_mirror(&b_session, &mirror_config, view.as_deref_mut(), &b_stop)
            })
            .map_err(|e| MirrorError::Config(format!("cannot start studio B: {e}")))?;
        let also: Vec<StudioKey> = c.iter().map(|_| self.c.clone()).collect();
        let run = run_source(
            &session_a,
            &self.a,
            source,
            self.pace,
            Some(&self.b),
            &also,
            Duration::from_secs(30),
            self.drain,
        );
        stop.store(true, Ordering::Relaxed);
        let mirror = b
            .join()
            .map_err(|_| MirrorError::Source("studio B panicked".into()))?;
        let actuated = match c {
            Some(h) => Some(
                h.join()
                    .map_err(|_| MirrorError::Source("studio C panicked".into()))??,
            ),
            None => None,
        };
        let _ = session_a.close().wait();
        let _ = session_b.close().wait();
        let (run, mirror) = (run?, mirror?);
        let mut report = report(source, &run, &mirror, &self.options)?;
        if let Some(c) = actuated {
            let mm = |x: Option<f64>| x.map(|m| m * 1e3);
            report.actuated_tracking_rms_mm = mm(c.tracking_rms);
            report.actuated_prediction_rms_mm = mm(c.prediction_rms);
            report.actuated_fit_rms_mm = mm(c.fit_rms);
            report.actuated_frames = c.frames;
            report.actuated_follow_ms = Percentiles::of(&c.follow_seconds).map(|p| p.scaled(1e3));
            report.actuated_stopped_bands = c.stopped_bands;
        }
        Ok(report)
    }
}

/// The figures of a run: A reconstructs each frame it sent itself (warm-started in the same
/// order as B) to compare with B's geometry.
fn report(
    source: &dyn FrameSource,
    run: &SourceRun,
    mirror: &MirrorSummary,
    options: &Options,
) -> Result<DemoReport> {
    let mut own = Reconstructor::new(source.scene().clone());
    let (mut mirror_sq, mut mirror_n) = (0.0, 0usize);
    let (mut designed_sq, mut designed_n) = (0.0, 0usize);
    for trip in &run.trips {
        let a = own
            .solve(&trip.frame, options)
            .map_err(|e| MirrorError::mesh("studio A's own reconstruction", e))?;
        let Some(b) = &trip.geometry else { continue };
        let n: usize = b.members.iter().map(Vec::len).sum();
        if let Some(d) = rms_distance(b, &a) {
            mirror_sq += d * d * n as f64;
            mirror_n += n;
        }
        if let Some(d) = trip
            .reference
            .as_ref()
            .and_then(|r| rms_vertex_distance(b, r))
        {
            let k = b.vertices.len();
            designed_sq += d * d * k as f64;
            designed_n += k;
        }
    }
    let rms = |sq: f64, n: usize| (n > 0).then(|| (sq / n as f64).sqrt() * 1e3);
    let back: Vec<&Trip> = run.trips.iter().filter(|t| t.geometry.is_some()).collect();
    let latencies: Vec<f64> = back.iter().filter_map(|t| t.latency).collect();
    let roundtrips: Vec<f64> = back.iter().filter_map(|t| t.roundtrip).collect();
    let mean = |v: &mut dyn Iterator<Item = usize>| {
        let (s, n) = v.fold((0usize, 0usize), |(s, n), x| (s + x, n + 1));
        if n == 0 { 0.0 } else { s as f64 / n as f64 }
    };
    Ok(DemoReport {
        frames: run.trips.len() as u64,
        mirror_rms_mm: rms(mirror_sq, mirror_n),
        latency_ms: Percentiles::of(&latencies).map(|p| p.scaled(1e3)),
        actuated_tracking_rms_mm: None,
        actuated_prediction_rms_mm: None,
        actuated_fit_rms_mm: None,
        actuated_frames: 0,
        actuated_follow_ms: None,
        actuated_stopped_bands: 0,
        mirror_reference: "studio A's own reconstruction of the same frame".into(),
        designed_rms_mm: rms(designed_sq, designed_n),
        roundtrip_ms: Percentiles::of(&roundtrips).map(|p| p.scaled(1e3)),
        solve_ms: Percentiles::of(&mirror.solve_seconds).map(|p| p.scaled(1e3)),
        reconstructed: back.len() as u64,
        converged: mirror.converged,
        undetermined: mirror.undetermined,
        throughput_fps: if run.seconds > 0.0 {
            back.len() as f64 / run.seconds
        } else {
            0.0
        },
        bytes: Bytes {
            frame: mean(&mut run.trips.iter().map(|t| t.frame_bytes)),
            geometry: mean(&mut back.iter().map(|t| t.geometry_bytes)),
        },
        rejected: mirror.counts.rejected + run.counts.rejected,
        missed: mirror.counts.missed,
        superseded: mirror.superseded,
    })
}
