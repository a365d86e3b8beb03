//! The discrete-event mesh simulator.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use meshtwin_firmware::calibration::StoredState;
use meshtwin_firmware::config::Settings;
use meshtwin_firmware::ladder::Pull;
use meshtwin_firmware::packet::ModuleKind;
use meshtwin_firmware::packet::{BANDS, PORT_COUNT, UART_PORTS, USB_PORT};
use meshtwin_firmware::testsupport::{Actuator, probe_pair_counts};
use meshtwin_firmware::{Action, Module, ModuleConfig};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

use crate::topology::{PortLink, Topology, TopologyError};

/// Band extensions (metres, bands 0..=3) of module `index` with ID `id` at time `t_s` seconds;
/// a non-finite value lifts that band's head off the ladder (both probes floating).
pub type BandSource = Box<dyn FnMut(usize, u64, f64) -> [f64; BANDS]>;

/// Simulation parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// UART baud rate of every link (10 bits on the wire per byte).
    pub baud: u32,
    /// Payload rate of the relay's USB link, bytes per second.
    pub usb_bytes_per_s: u64,
    /// Time from a module receiving input to its output starting, nanoseconds. The default,
    /// 51 us, is what the board binary measures in rp2040js: the mean delay from a frame's last
    /// byte to the first byte of its forwarding over 5 traced far reads and sweeps of the
    /// 8-module chain (`cargo run --release -p meshtwin-fwemu --example emubench`, "all
    /// forwarding", firmware/README.md; 22 to 141 us depending on where in its main loop the
    /// module is). A target's answer (computing its record) takes about 100 us there; the
    /// simulator charges every frame the same.
    pub processing_ns: u64,
    /// Probability that a byte on a UART link arrives with one bit flipped.
    pub corruption: f64,
    /// Probability that a byte on a UART link is lost.
    pub loss: f64,
    /// ADC noise, counts (standard deviation).
    pub noise_counts: f64,
    /// Settings every module starts with (as if read from its flash page).
    pub settings: Settings,
    /// Seed of the noise and fault generator.
    pub seed: u64,
    /// Band motors of actuated T-Modules: speed at full duty (um/s), backlash (um), stiction
    /// duty (per mille). Their bands start where the band source puts them at time 0 and then
    /// follow the motors.
    pub actuator: (f64, f64, f64),
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            baud: 1_000_000,
            usb_bytes_per_s: 1_000_000,
            processing_ns: 51_000,
            corruption: 0.0,
            loss: 0.0,
            noise_counts: 2.0,
            settings: Settings::default(),
            seed: 1,
            actuator: (60_000.0, 300.0, 100.0),
        }
    }
}

/// Traffic counters of one directed link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Bytes sent.
    pub bytes: u64,
    /// Bytes corrupted on the way.
    pub corrupted: u64,
    /// Bytes lost on the way.
    pub lost: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Ev {
    Wake(usize),
    Deliver {
        module: usize,
        port: u8,
        bytes: Vec<u8>,
    },
    LinkFree {
        module: usize,
        port: u8,
    },
    ToHost(Vec<u8>),
    HostFree,
}

struct Node {
    module: Module,
    switch: (u8, Pull),
    bands_m: [f64; BANDS],
    wake_at_ns: Option<u64>,
    busy: [bool; PORT_COUNT],
    motors: Option<Motors>,
}

/// The band motors of an actuated module, integrated with piecewise-constant duty.
struct Motors {
    actuators: [Actuator; BANDS],
    duty: [i16; BANDS],
    t_ns: u64,
}

impl Motors {
    fn advance(&mut self, now_ns: u64) {
        let dt = now_ns.saturating_sub(self.t_ns) as f64 * 1e-9;
        if dt > 0.0 {
            for (a, d) in self.actuators.iter_mut().zip(self.duty) {
                a.step(d, dt);
            }
        }
        self.t_ns = now_ns;
    }
}

/// A mesh of T-Modules in one process on a simulated clock.
pub struct MeshSim {
    topology: Topology,
    config: SimConfig,
    now_ns: u64,
    seq: u64,
    queue: BinaryHeap<Reverse<(u64, u64, Ev)>>,
    nodes: Vec<Node>,
    stats: Vec<[LinkStats; PORT_COUNT]>,
    host_in: VecDeque<u8>,
    host_busy: bool,
    host_out: Vec<u8>,
    source: BandSource,
    rng: SmallRng,
    events: u64,
    faults: std::collections::HashMap<(usize, u8), (f64, f64)>,
    restarts: u64,
    cable_swaps: u64,
}

/// The simple band model: every band of every module at 50 mm extension.
fn default_source() -> BandSource {
    Box::new(|_, _, _| [0.05; BANDS])
}

impl MeshSim {
    /// Starts every module of `topology` at time 0.
    pub fn new(topology: Topology, config: SimConfig) -> Result<Self, TopologyError> {
        topology.validate()?;
        let page = StoredState {
            settings: config.settings,
            ..StoredState::default()
        }
        .to_page();
        let nodes = topology
            .modules
            .iter()
            .map(|m| Node {
                module: Module::new(
                    ModuleConfig {
                        id: m.id,
                        kind: m.kind,
                        bands: 0x0F,
                    },
                    Some(&page),
                    0,
                ),
                switch: (0, Pull::Down),
                bands_m: [0.05; BANDS],
                wake_at_ns: None,
                busy: [false; PORT_COUNT],
                motors: None,
            })
            .collect();
        let n = topology.modules.len();
        let mut sim = Self {
            rng: SmallRng::seed_from_u64(config.seed),
            topology,
            config,
            now_ns: 0,
            seq: 0,
            queue: BinaryHeap::new(),
            nodes,
            stats: vec![[LinkStats::default(); PORT_COUNT]; n],
            host_in: VecDeque::new(),
            host_busy: false,
            host_out: Vec::new(),
            source: default_source(),
            events: 0,
            faults: Default::default(),
            restarts: 0,
            cable_swaps: 0,
        };
        sim.start_motors();
        for i in 0..n {
            sim.service(i);
        }
        Ok(sim)
    }

    /// Replaces the band model (the bands of actuated modules restart from it).
    pub fn set_band_source(&mut self, source: BandSource) {
        self.source = source;
        self.start_motors();
    }

    fn start_motors(&mut self) {
        let (speed, backlash, stiction) = self.config.actuator;
        let t = self.now_ns;
        for (i, node) in self.nodes.iter_mut().enumerate() {
            if self.topology.modules[i].kind != ModuleKind::Actuated {
                continue;
            }
            let start = (self.source)(i, node.module.id(), t as f64 * 1e-9);
            node.motors = Some(Motors {
                actuators: start.map(|e| Actuator::new(e * 1e6, speed, backlash, stiction)),
                duty: [0; BANDS],
                t_ns: t,
            });
        }
    }

    /// Band extensions of module `i` now, metres (motor positions for actuated modules).
    pub fn band_extensions(&mut self, i: usize) -> [f64; BANDS] {
        let now = self.now_ns;
        match &mut self.nodes[i].motors {
            Some(m) => {
                m.advance(now);
                m.actuators.each_ref().map(|a| a.position_um * 1e-6)
            }
            None => self.nodes[i].bands_m,
        }
    }

    /// Overrides corruption and loss on the link leaving module `i` by `port`.
    pub fn set_link_faults(&mut self, i: usize, port: u8, corruption: f64, loss: f64) {
        self.faults.insert((i, port), (corruption, loss));
    }

    /// Restarts module `i` in place at the current time, as a reset or a brown-out would: its
    /// firmware starts again from its flash page, so its neighbour table, sweep state, output
    /// queues, readings and counters are new, and its uptime (in the identity record) starts
    /// from 0. Bytes already on a wire still arrive. Returns false when `i` is out of range.
    pub fn restart_module(&mut self, i: usize) -> bool {
        let Some(spec) = self.topology.modules.get(i) else {
            return false;
        };
        let page = StoredState {
            settings: self.config.settings,
            ..StoredState::default()
        }
        .to_page();
        let config = ModuleConfig {
            id: spec.id,
            kind: spec.kind,
            bands: 0x0F,
        };
        let now_us = self.now_us();
        let node = &mut self.nodes[i];
        node.module.start(config, Some(&page), now_us);
        node.switch = (0, Pull::Down);
        self.restarts += 1;
        self.service(i);
        true
    }

    /// Exchanges the far ends of two ports' cables at the current time, as a person swapping
    /// two plugs would: the cable on `(i, p)` now reaches what `(j, q)` reached and the other
    /// way round (an unplugged port stays unplugged on its new side). Per-link fault settings
    /// stay with the ports. Bytes already on a wire still arrive where they were going.
    /// Both ports on the same cable is no change.
    pub fn swap_cables(&mut self, a: (usize, u8), b: (usize, u8)) -> Result<(), TopologyError> {
        let n = self.topology.modules.len();
        for (m, p) in [a, b] {
            if m >= n || p as usize >= UART_PORTS {
                return Err(TopologyError::Dangling {
                    module: m,
                    port: p,
                    far_module: m,
                    far_port: p,
                });
            }
        }
        let link = |t: &Topology, (m, p): (usize, u8)| t.modules[m].ports[p as usize];
        let (fa, fb) = (link(&self.topology, a), link(&self.topology, b));
        let here = |(m, p): (usize, u8)| PortLink { module: m, port: p };
        if a == b || fa == Some(here(b)) {
            return Ok(());
        }
        let mut t = self.topology.clone();
        t.modules[a.0].ports[a.1 as usize] = fb;
        t.modules[b.0].ports[b.1 as usize] = fa;
        if let Some(f) = fb {
            t.modules[f.module].ports[f.port as usize] = Some(here(a));
        }
        if let Some(f) = fa {
            t.modules[f.module].ports[f.port as usize] = Some(here(b));
        }
        t.validate()?;
        self.topology = t;
        self.cable_swaps += 1;
        Ok(())
    }

    /// Module restarts ([`MeshSim::restart_module`]) and cable swaps
    /// ([`MeshSim::swap_cables`]) so far.
    pub fn disturbances(&self) -> (u64, u64) {
        (self.restarts, self.cable_swaps)
    }

    /// Removes the override of [`MeshSim::set_link_faults`] on the link leaving module `i`
    /// by `port`: it follows [`MeshSim::set_faults`] again.
    pub fn clear_link_faults(&mut self, i: usize, port: u8) {
        self.faults.remove(&(i, port));
    }

    /// The topology being simulated.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }

    /// The firmware state of module `i`.
    pub fn module(&self, i: usize) -> &Module {
        &self.nodes[i].module
    }

    /// Simulated time, microseconds.
    pub fn now_us(&self) -> u64 {
        self.now_ns / 1000
    }

    /// Simulated time, nanoseconds.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    /// Events processed so far (a measure of simulation cost).
    pub fn events(&self) -> u64 {
        self.events
    }

    /// Traffic on the link leaving module `i` by `port` (4 = USB on the relay).
    pub fn link_stats(&self, i: usize, port: u8) -> LinkStats {
        self.stats[i][port as usize]
    }

    /// Changes the corruption and loss probabilities of every UART link.
    pub fn set_faults(&mut self, corruption: f64, loss: f64) {
        self.config.corruption = corruption;
        self.config.loss = loss;
    }

    /// Bytes from the computer to the relay's USB port (delivered at the USB rate).
    pub fn write_to_relay(&mut self, bytes: &[u8]) {
        self.host_in.extend(bytes);
        self.kick_host();
    }

    /// Bytes the relay has sent to the computer since the last call.
    pub fn read_from_relay(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.host_out)
    }

    /// Whether bytes from the relay are waiting to be read.
    pub fn relay_output_pending(&self) -> bool {
        !self.host_out.is_empty()
    }

    /// Runs the clock forward by `duration_us`.
    pub fn advance(&mut self, duration_us: u64) {
        let end = self.now_ns + duration_us * 1000;
        self.run(end, false);
    }

    /// Runs until the relay has output for the computer or `limit_us` has passed; returns
    /// whether output arrived.
    pub fn advance_until_output(&mut self, limit_us: u64) -> bool {
        let end = self.now_ns + limit_us * 1000;
        self.run(end, true)
    }

    fn run(&mut self, end_ns: u64, stop_on_output: bool) -> bool {
        while let Some(Reverse((t, _, _))) = self.queue.peek() {
            if *t > end_ns {
                break;
            }
            let Some(Reverse((t, _, ev))) = self.queue.pop() else {
                break;
            };
            self.now_ns = t;
            self.events += 1;
            self.dispatch(ev);
            if stop_on_output && !self.host_out.is_empty() {
                return true;
            }
        }
        self.now_ns = end_ns.max(self.now_ns);
        !self.host_out.is_empty()
    }

    fn push(&mut self, t_ns: u64, ev: Ev) {
        self.seq += 1;
        self.queue.push(Reverse((t_ns, self.seq, ev)));
    }

    fn byte_ns(&self) -> u64 {
        10_000_000_000 / self.config.baud.max(1) as u64
    }

    fn dispatch(&mut self, ev: Ev) {
        match ev {
            Ev::Wake(i) => {
                if self.nodes[i].wake_at_ns == Some(self.now_ns) {
                    self.nodes[i].wake_at_ns = None;
                    self.service(i);
                }
            }
            Ev::Deliver {
                module,
                port,
                bytes,
            } => {
                let now = self.now_us();
                self.nodes[module].module.receive(port, &bytes, now);
                self.service(module);
            }
            Ev::LinkFree { module, port } => {
                self.nodes[module].busy[port as usize] = false;
                self.start_tx(module, port);
            }
            Ev::ToHost(bytes) => self.host_out.extend(bytes),
            Ev::HostFree => {
                self.host_busy = false;
                self.kick_host();
            }
        }
    }

    fn kick_host(&mut self) {
        if self.host_busy || self.host_in.is_empty() {
            return;
        }
        let mut chunk = Vec::new();
        while let Some(b) = self.host_in.pop_front() {
            chunk.push(b);
            if b == 0 {
                break;
            }
        }
        let dur = chunk.len() as u64 * 1_000_000_000 / self.config.usb_bytes_per_s.max(1);
        let t = self.now_ns + dur;
        self.host_busy = true;
        let relay = self.topology.relay;
        self.push(
            t,
            Ev::Deliver {
                module: relay,
                port: USB_PORT,
                bytes: chunk,
            },
        );
        self.push(t, Ev::HostFree);
    }

    /// Runs module `i`'s actions at the current time, starts transmissions, schedules its wake.
    fn service(&mut self, i: usize) {
        let now_us = self.now_us();
        while let Some(a) = self.nodes[i].module.poll(now_us) {
            match a {
                Action::SetSwitch { select, pull } => {
                    if select == 0 && pull == Pull::Down {
                        let id = self.nodes[i].module.id();
                        let now_ns = self.now_ns;
                        self.nodes[i].bands_m = match &mut self.nodes[i].motors {
                            Some(m) => {
                                m.advance(now_ns);
                                m.actuators.each_ref().map(|a| a.position_um * 1e-6)
                            }
                            None => (self.source)(i, id, now_us as f64 * 1e-6),
                        };
                    }
                    self.nodes[i].switch = (select, pull);
                }
                Action::SampleAdc => {
                    let node = &self.nodes[i];
                    let b = node.switch.0 as usize % BANDS;
                    let x_um = node.bands_m[b] * 1e6;
                    let (ca, cb) = probe_pair_counts(
                        x_um,
                        node.switch.1,
                        self.config.noise_counts,
                        !x_um.is_finite(),
                        &mut self.rng,
                    );
                    self.nodes[i].module.adc_sample(ca, cb);
                }
                Action::Motor { band, duty } => {
                    let now_ns = self.now_ns;
                    if let Some(m) = &mut self.nodes[i].motors {
                        m.advance(now_ns);
                        m.duty[band as usize % BANDS] = duty;
                    }
                }
                Action::WriteFlash(_) => {}
            }
        }
        for p in 0..PORT_COUNT as u8 {
            self.start_tx(i, p);
        }
        let wake_ns = (self.nodes[i].module.next_deadline_us() * 1000).max(self.now_ns + 1000);
        if self.nodes[i].wake_at_ns.is_none_or(|w| wake_ns < w) {
            self.nodes[i].wake_at_ns = Some(wake_ns);
            self.push(wake_ns, Ev::Wake(i));
        }
    }

    fn start_tx(&mut self, i: usize, port: u8) {
        if self.nodes[i].busy[port as usize] || self.nodes[i].module.tx_len(port) == 0 {
            return;
        }
        let mut buf = vec![0u8; 1024];
        let n = self.nodes[i].module.pop_tx_frame(port, &mut buf);
        buf.truncate(n);
        let is_relay = i == self.topology.relay;
        if port == USB_PORT {
            if !is_relay {
                return;
            }
            let dur = n as u64 * 1_000_000_000 / self.config.usb_bytes_per_s.max(1);
            let t = self.now_ns + self.config.processing_ns + dur;
            self.stats[i][port as usize].bytes += n as u64;
            self.nodes[i].busy[port as usize] = true;
            self.push(t, Ev::ToHost(buf));
            self.push(t, Ev::LinkFree { module: i, port });
            return;
        }
        let link = self.topology.modules[i].ports[port as usize % UART_PORTS];
        let t = self.now_ns + self.config.processing_ns + n as u64 * self.byte_ns();
        self.nodes[i].busy[port as usize] = true;
        self.push(t, Ev::LinkFree { module: i, port });
        let st = &mut self.stats[i][port as usize];
        st.bytes += n as u64;
        let Some(link) = link else { return };
        let (corruption, loss) = self
            .faults
            .get(&(i, port))
            .copied()
            .unwrap_or((self.config.corruption, self.config.loss));
        let mut out = Vec::with_capacity(n);
        for b in buf {
            if loss > 0.0 && self.rng.random_bool(loss.clamp(0.0, 1.0)) {
                st.lost += 1;
                continue;
            }
            if corruption > 0.0 && self.rng.random_bool(corruption.clamp(0.0, 1.0)) {
                st.corrupted += 1;
                out.push(b ^ (1 << self.rng.random_range(0..8)));
            } else {
                out.push(b);
            }
        }
        self.push(
            t,
            Ev::Deliver {
                module: link.module,
                port: link.port,
                bytes: out,
            },
        );
    }
}
