//! Settings a T-Module runs with, changed by the configure command and kept in flash.

use crate::packet::ConfigKey;

/// Tunable settings (defaults suit 1 Mbaud links and the conventions' ladder).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Settings {
    /// ADC samples per probe and pull state; the median of them is used.
    pub oversample: u8,
    /// Analog switch and pull settle time before sampling, microseconds.
    pub settle_us: u32,
    /// Successive scans a new cell must be seen in before the reading changes.
    pub confirm_scans: u8,
    /// Time between the starts of two scans, microseconds.
    pub scan_period_us: u32,
    /// Period of hello frames on each port, milliseconds.
    pub hello_period_ms: u32,
    /// Actuator rate limit, micrometres per second.
    pub max_speed_um_s: u32,
    /// Controller gain: duty per mille per millimetre of error.
    pub gain_per_mille: u32,
}

impl Default for Settings {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl Settings {
    /// The defaults, usable in `const` context.
    pub const DEFAULT: Settings = Settings {
        oversample: 5,
        settle_us: 20,
        confirm_scans: 2,
        scan_period_us: 2_000,
        hello_period_ms: 500,
        max_speed_um_s: 50_000,
        gain_per_mille: 100,
    };

    /// Every key, in key order.
    pub const KEYS: [ConfigKey; 7] = [
        ConfigKey::Oversample,
        ConfigKey::SettleUs,
        ConfigKey::ConfirmScans,
        ConfigKey::ScanPeriodUs,
        ConfigKey::HelloPeriodMs,
        ConfigKey::MaxSpeedUmPerS,
        ConfigKey::GainPerMille,
    ];

    /// The values the configure command accepts for `key`.
    pub const fn range(key: ConfigKey) -> core::ops::RangeInclusive<u32> {
        match key {
            ConfigKey::Oversample => 1..=16,
            ConfigKey::SettleUs => 1..=10_000,
            ConfigKey::ConfirmScans => 1..=16,
            ConfigKey::ScanPeriodUs => 100..=1_000_000,
            ConfigKey::HelloPeriodMs => 10..=60_000,
            ConfigKey::MaxSpeedUmPerS => 1..=1_000_000,
            ConfigKey::GainPerMille => 1..=1000,
        }
    }

    /// The current value of `key`.
    pub fn get(&self, key: ConfigKey) -> u32 {
        match key {
            ConfigKey::Oversample => self.oversample as u32,
            ConfigKey::SettleUs => self.settle_us,
            ConfigKey::ConfirmScans => self.confirm_scans as u32,
            ConfigKey::ScanPeriodUs => self.scan_period_us,
            ConfigKey::HelloPeriodMs => self.hello_period_ms,
            ConfigKey::MaxSpeedUmPerS => self.max_speed_um_s,
            ConfigKey::GainPerMille => self.gain_per_mille,
        }
    }

    /// The first setting outside what the configure command accepts, if any (settings read
    /// from a flash page are checked with this: a zero hello period would send hellos at every
    /// poll and forget every neighbour at once).
    pub fn out_of_range(&self) -> Option<ConfigKey> {
        Self::KEYS
            .into_iter()
            .find(|&k| !Self::range(k).contains(&self.get(k)))
    }

    /// Applies one configure command; `false` (and no change) when the value is out of range.
    pub fn set(&mut self, key: ConfigKey, value: u32) -> bool {
        if !Self::range(key).contains(&value) {
            return false;
        }
        match key {
            ConfigKey::Oversample => self.oversample = value as u8,
            ConfigKey::SettleUs => self.settle_us = value,
            ConfigKey::ConfirmScans => self.confirm_scans = value as u8,
            ConfigKey::ScanPeriodUs => self.scan_period_us = value,
            ConfigKey::HelloPeriodMs => self.hello_period_ms = value,
            ConfigKey::MaxSpeedUmPerS => self.max_speed_um_s = value,
            ConfigKey::GainPerMille => self.gain_per_mille = value,
        }
        true
    }
}
