//! Closed-loop control of one band motor of an actuated T-Module, from the module's own band
//! readings: a rate-limited setpoint, proportional drive with saturation and a stiction floor,
//! a timeout, and a safe stop on any sensor fault.

use crate::packet::BandStatus;
use crate::sensing::BandReading;

/// Full-scale motor duty (per mille).
pub const MAX_DUTY: i16 = 1000;

/// Controller parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlParams {
    /// Duty per mille per millimetre of error.
    pub gain_per_mille: u32,
    /// Setpoint rate limit, micrometres per second.
    pub max_speed_um_s: u32,
    /// Saturation of the drive, per mille.
    pub max_duty: i16,
    /// Smallest non-zero drive (overcomes static friction), per mille.
    pub min_duty: i16,
    /// Target reached when the reading is within this of it, micrometres.
    pub deadband_um: i32,
    /// A reading older than this is stale, microseconds.
    pub stale_us: u64,
    /// Readings may move at most `jump_speed_factor` times the rate limit plus
    /// `jump_margin_um` between two scans; more is an implausible jump.
    pub jump_speed_factor: u32,
    /// See `jump_speed_factor`, micrometres.
    pub jump_margin_um: i32,
    /// A driven band whose reading has not moved by [`STALL_PROGRESS_UM`] for this long (or
    /// for three times the time that takes at the rate limit, if longer) is stalled,
    /// microseconds.
    pub stall_us: u64,
}

/// Movement of the reading that counts as progress against a stall: one ladder cell.
pub const STALL_PROGRESS_UM: i32 = crate::ladder::CELL_UM;

impl Default for ControlParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl ControlParams {
    /// The defaults, usable in `const` context.
    pub const DEFAULT: ControlParams = ControlParams {
        gain_per_mille: 100,
        max_speed_um_s: 50_000,
        max_duty: MAX_DUTY,
        min_duty: 150,
        deadband_um: 1_000,
        stale_us: 20_000,
        jump_speed_factor: 4,
        jump_margin_um: 4_000,
        stall_us: 1_000_000,
    };

    /// Time without progress after which a driven band is stalled, microseconds.
    pub fn stall_window_us(&self) -> u64 {
        let cell_time =
            3 * STALL_PROGRESS_UM as u64 * 1_000_000 / self.max_speed_um_s.max(1) as u64;
        self.stall_us.max(cell_time)
    }
}

/// Why a controller stopped its motor on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ControlFault {
    /// The band reading is floating or inconsistent.
    Sensor,
    /// The reading moved further between two scans than the band can.
    ImplausibleJump,
    /// No fresh reading.
    Stale,
    /// The target was not reached in time.
    Timeout,
    /// Driven, the reading did not move (a jammed band or a dead motor).
    Stall,
    /// Driven, the reading moved away from the target (a motor wired the wrong way round).
    WrongWay,
}

/// State of a band controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlState {
    /// No target: motor off.
    Idle,
    /// Driving toward the target.
    Driving,
    /// Within the deadband of the target: motor off, holding.
    Holding,
    /// Stopped by a fault: motor off until a new target.
    Stopped(ControlFault),
}

/// Controller of one band motor (sans-I/O: readings in, duty out).
#[derive(Debug, Clone)]
pub struct BandController {
    /// Parameters.
    pub params: ControlParams,
    state: ControlState,
    target_um: i32,
    setpoint_um: i32,
    deadline_us: u64,
    last: Option<(i32, u64)>,
    last_update_us: Option<u64>,
    /// Reading and time of the last progress while driving (stall detection).
    progress: Option<(i32, u64)>,
    duty: i16,
}

impl BandController {
    /// An idle controller.
    pub const fn new(params: ControlParams) -> Self {
        Self {
            params,
            state: ControlState::Idle,
            target_um: 0,
            setpoint_um: 0,
            deadline_us: 0,
            last: None,
            last_update_us: None,
            progress: None,
            duty: 0,
        }
    }

    /// Current state.
    pub fn state(&self) -> ControlState {
        self.state
    }

    /// Current motor duty, per mille.
    pub fn duty(&self) -> i16 {
        self.duty
    }

    /// Target, micrometres of extension.
    pub fn target_um(&self) -> i32 {
        self.target_um
    }

    /// Starts driving to `target_um` from the current reading; gives up after `timeout_us`.
    pub fn set_target(&mut self, target_um: i32, current_um: i32, now_us: u64, timeout_us: u64) {
        self.target_um = target_um;
        self.setpoint_um = current_um;
        self.deadline_us = now_us + timeout_us;
        self.last = None;
        self.last_update_us = Some(now_us);
        self.progress = None;
        self.state = ControlState::Driving;
    }

    /// Stops the motor (no fault).
    pub fn stop(&mut self) {
        self.state = ControlState::Idle;
        self.duty = 0;
    }

    fn fault(&mut self, f: ControlFault) -> i16 {
        self.state = ControlState::Stopped(f);
        self.duty = 0;
        0
    }

    /// Checks timers without a new reading (call when no scan arrived); returns the duty.
    pub fn tick(&mut self, now_us: u64) -> i16 {
        if matches!(self.state, ControlState::Driving | ControlState::Holding) {
            let seen = self
                .last
                .map(|(_, t)| t)
                .or(self.last_update_us)
                .unwrap_or(now_us);
            if now_us.saturating_sub(seen) > self.params.stale_us {
                return self.fault(ControlFault::Stale);
            }
            if self.state == ControlState::Driving && now_us > self.deadline_us {
                return self.fault(ControlFault::Timeout);
            }
        }
        self.duty
    }

    /// Takes the band's reading (`extension_um` = calibrated extension) and returns the duty.
    pub fn update(&mut self, reading: &BandReading, extension_um: i32, now_us: u64) -> i16 {
        if !matches!(self.state, ControlState::Driving | ControlState::Holding) {
            self.duty = 0;
            return 0;
        }
        if reading.status != BandStatus::Ok {
            return self.fault(if reading.status == BandStatus::NoReading {
                ControlFault::Stale
            } else {
                ControlFault::Sensor
            });
        }
        if now_us.saturating_sub(reading.scanned_us) > self.params.stale_us {
            return self.fault(ControlFault::Stale);
        }
        let dt_us = match self.last {
            Some((_, t)) if reading.scanned_us <= t => return self.tick(now_us),
            Some((prev, t)) => {
                let dt = reading.scanned_us - t;
                let allowed =
                    (self.params.max_speed_um_s as u64 * self.params.jump_speed_factor as u64 * dt
                        / 1_000_000) as i64
                        + self.params.jump_margin_um as i64;
                if (extension_um as i64 - prev as i64).abs() > allowed {
                    return self.fault(ControlFault::ImplausibleJump);
                }
                dt
            }
            None => self
                .last_update_us
                .map(|t| reading.scanned_us.saturating_sub(t))
                .unwrap_or(0),
        };
        self.last = Some((extension_um, reading.scanned_us));
        self.last_update_us = Some(now_us);

        // Differences in i64: a calibrated extension may be anywhere in i32 (an extreme
        // calibration offset), and so may the setpoint, which starts from it.
        // Rate limit: the setpoint ramps toward the target at the allowed speed.
        let step =
            (self.params.max_speed_um_s as u64 * dt_us / 1_000_000).min(i32::MAX as u64) as i64;
        let to_go = self.target_um as i64 - self.setpoint_um as i64;
        // Between the setpoint and the target, so within i32.
        self.setpoint_um = (self.setpoint_um as i64 + to_go.clamp(-step, step)) as i32;

        let deadband = self.params.deadband_um as i64;
        let err_target = self.target_um as i64 - extension_um as i64;
        if err_target.abs() <= deadband {
            self.progress = None;
            self.state = ControlState::Holding;
            self.setpoint_um = self.target_um;
            self.duty = 0;
            return 0;
        }
        if self.state == ControlState::Holding && err_target.abs() <= 2 * deadband {
            // Hysteresis around the target: do not hunt within one cell.
            self.duty = 0;
            return 0;
        }
        if self.state == ControlState::Holding {
            self.state = ControlState::Driving;
            self.setpoint_um = extension_um;
        }
        if now_us > self.deadline_us {
            return self.fault(ControlFault::Timeout);
        }
        // Progress: movement toward the target since the last mark, one cell at a time.
        match self.progress {
            Some((mark, since)) => {
                let toward = (self.target_um as i64 - mark as i64).signum();
                let moved = (extension_um as i64 - mark as i64) * toward;
                if moved >= STALL_PROGRESS_UM as i64 {
                    self.progress = Some((extension_um, reading.scanned_us));
                } else if moved <= -2 * STALL_PROGRESS_UM as i64 {
                    return self.fault(ControlFault::WrongWay);
                } else if self.duty != 0
                    && reading.scanned_us.saturating_sub(since) > self.params.stall_window_us()
                {
                    return self.fault(ControlFault::Stall);
                }
            }
            None => self.progress = Some((extension_um, reading.scanned_us)),
        }
        let err = self.setpoint_um as i64 - extension_um as i64;
        let raw = err * self.params.gain_per_mille as i64 / 1000;
        let max = self.params.max_duty.clamp(0, MAX_DUTY) as i64;
        let mut duty = raw.clamp(-max, max) as i16;
        let min = self.params.min_duty.min(self.params.max_duty);
        if duty.abs() < min {
            duty = if err_target > 0 { min } else { -min };
        }
        self.duty = duty;
        duty
    }
}
