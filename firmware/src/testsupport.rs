//! Host-side models for closing the loop in tests and the simulator: a band actuator (speed
//! limit, backlash, friction), the ladder's ADC readings with noise, and a [`Rig`] that runs one
//! [`Module`] against them.

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};

use crate::calibration::PAGE_SIZE;
use crate::ladder::{ADC_MAX, Pull, probe_count, probes_at};
use crate::module::{Action, Module, ModuleConfig};
use crate::packet::BANDS;
use crate::sensing::TRAVEL_UM;

/// A band motor with a lead screw: speed proportional to duty above a stiction threshold,
/// gear backlash between motor and band, hard stops at 0 and the travel.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    /// Band position (extension), micrometres.
    pub position_um: f64,
    /// Motor-side position, micrometres.
    pub motor_um: f64,
    /// Speed at full duty, micrometres per second.
    pub max_speed_um_s: f64,
    /// Total play between motor and band, micrometres.
    pub backlash_um: f64,
    /// Duty (per mille) below which static friction holds the band.
    pub stiction_duty: f64,
}

impl Actuator {
    /// An actuator at `position_um` with the given limits.
    pub fn new(
        position_um: f64,
        max_speed_um_s: f64,
        backlash_um: f64,
        stiction_duty: f64,
    ) -> Self {
        Self {
            position_um,
            motor_um: position_um,
            max_speed_um_s,
            backlash_um,
            stiction_duty,
        }
    }

    /// Advances by `dt_s` seconds at `duty` per mille.
    pub fn step(&mut self, duty: i16, dt_s: f64) {
        let d = (duty as f64).clamp(-1000.0, 1000.0);
        if d.abs() > self.stiction_duty {
            let eff = (d.abs() - self.stiction_duty) / (1000.0 - self.stiction_duty);
            self.motor_um += d.signum() * eff * self.max_speed_um_s * dt_s;
        }
        self.motor_um = self
            .motor_um
            .clamp(-self.backlash_um, TRAVEL_UM as f64 + self.backlash_um);
        let half = self.backlash_um / 2.0;
        if self.motor_um - self.position_um > half {
            self.position_um = self.motor_um - half;
        } else if self.position_um - self.motor_um > half {
            self.position_um = self.motor_um + half;
        }
        self.position_um = self.position_um.clamp(0.0, TRAVEL_UM as f64);
    }
}

/// ADC counts of a band's probe pair at ladder position `x_um` under `pull`, with Gaussian
/// noise of `noise_counts` standard deviation; `detached` lifts the head off the ladder.
pub fn probe_pair_counts(
    x_um: f64,
    pull: Pull,
    noise_counts: f64,
    detached: bool,
    rng: &mut SmallRng,
) -> (u16, u16) {
    let (a, b) = if detached {
        (None, None)
    } else {
        probes_at(x_um.round() as i32)
    };
    let normal = Normal::new(0.0, noise_counts.max(0.0)).ok();
    let mut noisy = |node| {
        let c = probe_count(node, pull) as f64;
        let n = normal.map_or(0.0, |d| d.sample(rng));
        (c + n).round().clamp(0.0, ADC_MAX as f64) as u16
    };
    (noisy(a), noisy(b))
}

/// One module on a bench: bands at given positions (or driven by actuators), the analog switch,
/// the ADC with noise, and the flash page.
pub struct Rig {
    /// The module under test.
    pub module: Module,
    /// Current time, microseconds.
    pub now_us: u64,
    /// Ladder position of each band when no actuator drives it, micrometres.
    pub positions_um: [f64; BANDS],
    /// Actuators driving the bands (actuated modules).
    pub actuators: Option<[Actuator; BANDS]>,
    /// Heads lifted off the ladder.
    pub detached: [bool; BANDS],
    /// ADC noise, counts (standard deviation).
    pub noise_counts: f64,
    /// Last duty commanded per band.
    pub motor: [i16; BANDS],
    /// Motors wired the wrong way round: positive duty retracts.
    pub reversed: [bool; BANDS],
    /// Last page written to flash.
    pub flash: Option<[u8; PAGE_SIZE]>,
    /// Largest jump of the switch select lines while sampling (sanity of the sequence).
    pub samples: u64,
    switch: (u8, Pull),
    rng: SmallRng,
}

impl Rig {
    /// A rig at time 0 with all bands at `position_um`.
    pub fn new(config: ModuleConfig, position_um: f64, seed: u64) -> Self {
        Self {
            module: Module::new(config, None, 0),
            now_us: 0,
            positions_um: [position_um; BANDS],
            actuators: None,
            detached: [false; BANDS],
            noise_counts: 0.0,
            motor: [0; BANDS],
            reversed: [false; BANDS],
            flash: None,
            samples: 0,
            switch: (0, Pull::Down),
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// Position of band `b` now.
    pub fn position(&self, b: usize) -> f64 {
        match &self.actuators {
            Some(a) => a[b].position_um,
            None => self.positions_um[b],
        }
    }

    /// Runs every pending action at the current time.
    pub fn service(&mut self) {
        while let Some(a) = self.module.poll(self.now_us) {
            match a {
                Action::SetSwitch { select, pull } => self.switch = (select, pull),
                Action::SampleAdc => {
                    let b = self.switch.0 as usize % BANDS;
                    let x = self.position(b);
                    let (ca, cb) = probe_pair_counts(
                        x,
                        self.switch.1,
                        self.noise_counts,
                        self.detached[b],
                        &mut self.rng,
                    );
                    self.samples += 1;
                    self.module.adc_sample(ca, cb);
                }
                Action::Motor { band, duty } => self.motor[band as usize % BANDS] = duty,
                Action::WriteFlash(p) => self.flash = Some(p),
            }
        }
    }

    /// Advances time to `t_end_us`, stepping actuators at most `1 ms` at a time.
    pub fn run_until(&mut self, t_end_us: u64) {
        self.service();
        while self.now_us < t_end_us {
            let next = self
                .module
                .next_deadline_us()
                .max(self.now_us + 1)
                .min(self.now_us + 1_000)
                .min(t_end_us);
            let dt = (next - self.now_us) as f64 * 1e-6;
            if let Some(acts) = &mut self.actuators {
                for (b, a) in acts.iter_mut().enumerate() {
                    let d = self.motor[b];
                    a.step(if self.reversed[b] { -d } else { d }, dt);
                }
            }
            self.now_us = next;
            self.service();
        }
    }

    /// A random float in [lo, hi) from the rig's generator.
    pub fn random(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.random_range(lo..hi)
    }
}
