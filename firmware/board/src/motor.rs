//! Band motor drive of an actuated T-Module: one PWM output (speed) and one direction output
//! per band, for an H-bridge in PWM/DIR mode.
//!
//! Band 0..=3: PWM on GPIO14, GPIO15 (slice 7 A/B), GPIO16, GPIO17 (slice 0 A/B); direction on
//! GPIO18..=21 (high = extend). 20 kHz, `TOP` + 1 steps per period. Duty is the module's per
//! mille value: `|duty| * (TOP + 1) / 1000` counts high per period.

use embedded_hal::digital::OutputPin;
use embedded_hal::pwm::SetDutyCycle;
use meshtwin_firmware::control::MAX_DUTY;
use rp2040_hal::gpio::{DynPinId, FunctionSioOutput, Pin, PullDown};
use rp2040_hal::pwm::{FreeRunning, Pwm0, Pwm7, Slice};

/// PWM counter top: 125 MHz / (TOP + 1) = 20 kHz.
pub const TOP: u16 = 6_249;

/// A direction output.
pub type DirPin = Pin<DynPinId, FunctionSioOutput, PullDown>;

/// The four motor drives.
pub struct Motors {
    s7: Slice<Pwm7, FreeRunning>,
    s0: Slice<Pwm0, FreeRunning>,
    dir: [DirPin; 4],
}

/// Compare level for a per-mille duty (magnitude only).
pub fn level(duty: i16) -> u16 {
    let d = duty.unsigned_abs().min(MAX_DUTY as u16) as u32;
    (d * (TOP as u32 + 1) / MAX_DUTY as u32) as u16
}

impl Motors {
    /// Configures both slices (motors off) and takes the direction pins (low).
    pub fn new(
        mut s7: Slice<Pwm7, FreeRunning>,
        mut s0: Slice<Pwm0, FreeRunning>,
        mut dir: [DirPin; 4],
    ) -> Self {
        for d in &mut dir {
            let _ = d.set_low();
        }
        s7.set_div_int(1);
        s7.set_top(TOP);
        s0.set_div_int(1);
        s0.set_top(TOP);
        let _ = s7.channel_a.set_duty_cycle(0);
        let _ = s7.channel_b.set_duty_cycle(0);
        let _ = s0.channel_a.set_duty_cycle(0);
        let _ = s0.channel_b.set_duty_cycle(0);
        s7.enable();
        s0.enable();
        Self { s7, s0, dir }
    }

    /// Sets band `band`'s drive, per mille (positive = extend); other bands are ignored.
    pub fn set(&mut self, band: u8, duty: i16) {
        if band as usize >= self.dir.len() {
            return;
        }
        // Drive off, then direction, then the new level: a reversal never drives backwards
        // at the old level.
        self.level(band, 0);
        let dir = &mut self.dir[band as usize];
        if duty > 0 {
            let _ = dir.set_high();
        } else if duty < 0 {
            let _ = dir.set_low();
        }
        self.level(band, level(duty));
    }

    fn level(&mut self, band: u8, l: u16) {
        let _ = match band {
            0 => self.s7.channel_a.set_duty_cycle(l),
            1 => self.s7.channel_b.set_duty_cycle(l),
            2 => self.s0.channel_a.set_duty_cycle(l),
            _ => self.s0.channel_b.set_duty_cycle(l),
        };
    }
}
