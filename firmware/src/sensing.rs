//! From filtered ADC counts to band readings (with hysteresis) and from four bands to band
//! extensions, module length and bend per side (conventions' formulas, in micrometres).

use crate::calibration::BandCalibration;
use crate::ladder::{cell_centre_um, classify_probe, decode_cell};
use crate::packet::{BANDS, BEND_UNKNOWN, BandStatus, LENGTH_UNKNOWN, Lengths, RawAdc};

/// Vertex cylinder radius r, micrometres.
pub const VERTEX_RADIUS_UM: i32 = 30_000;
/// Rigid guide length g, micrometres.
pub const GUIDE_UM: i32 = 100_000;
/// Distance d between outer and inner band, micrometres.
pub const BAND_SPACING_UM: i32 = 50_000;
/// Shortest free span per side s_min, micrometres.
pub const SPAN_MIN_UM: i32 = 30_000;
/// Travel per side (largest band extension), micrometres.
pub const TRAVEL_UM: i32 = 170_000;

/// Band index of the outer band of side a.
pub const OUTER_A: usize = 0;
/// Band index of the inner band of side a.
pub const INNER_A: usize = 1;
/// Band index of the outer band of side b.
pub const OUTER_B: usize = 2;
/// Band index of the inner band of side b.
pub const INNER_B: usize = 3;

/// One band's settled reading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BandReading {
    /// State of the reading.
    pub status: BandStatus,
    /// Decoded ladder position (cell centre), micrometres; meaningful when `status` is Ok.
    pub position_um: i32,
    /// Time of the scan this reading comes from.
    pub scanned_us: u64,
}

/// Hysteresis on one band: a new cell (or a fault) must be seen in `confirm` successive scans.
#[derive(Debug, Clone, Copy)]
struct BandFilter {
    stable: Option<u8>,
    fault: Option<BandStatus>,
    candidate: Option<Result<u8, BandStatus>>,
    count: u8,
}

impl BandFilter {
    const EMPTY: BandFilter = BandFilter {
        stable: None,
        fault: None,
        candidate: None,
        count: 0,
    };

    fn update(&mut self, seen: Result<u8, BandStatus>, confirm: u8) {
        let current = match (self.fault, self.stable) {
            (Some(f), _) => Some(Err(f)),
            (None, Some(c)) => Some(Ok(c)),
            (None, None) => None,
        };
        if current == Some(seen) {
            self.candidate = None;
            self.count = 0;
            return;
        }
        if self.candidate == Some(seen) {
            self.count = self.count.saturating_add(1);
        } else {
            self.candidate = Some(seen);
            self.count = 1;
        }
        if self.count >= confirm.max(1) {
            match seen {
                Ok(c) => {
                    self.stable = Some(c);
                    self.fault = None;
                }
                Err(f) => self.fault = Some(f),
            }
            self.candidate = None;
            self.count = 0;
        }
    }
}

/// Turns scans into band readings.
#[derive(Debug, Clone)]
pub struct Sensor {
    filters: [BandFilter; BANDS],
    last: Option<(RawAdc, u64)>,
    /// Bit mask of fitted bands; others always read [`BandStatus::NoReading`].
    pub fitted: u8,
}

impl Sensor {
    /// A sensor with no reading yet.
    pub const fn new(fitted: u8) -> Self {
        Self {
            filters: [BandFilter::EMPTY; BANDS],
            last: None,
            fitted,
        }
    }

    /// Takes one completed scan (taken at `now_us`).
    pub fn update(&mut self, scan: &RawAdc, now_us: u64, confirm: u8) {
        for (band, f) in self.filters.iter_mut().enumerate() {
            let c = scan.counts[band];
            let seen = decode_cell(classify_probe(c[0], c[1]), classify_probe(c[2], c[3]));
            f.update(seen, confirm);
        }
        self.last = Some((*scan, now_us));
    }

    /// The last scan's filtered counts.
    pub fn raw(&self) -> RawAdc {
        self.last.map(|(r, _)| r).unwrap_or_default()
    }

    /// Time of the last scan.
    pub fn last_scan_us(&self) -> Option<u64> {
        self.last.map(|(_, t)| t)
    }

    /// The reading of one band; `NoReading` if the last scan is older than `stale_us`.
    pub fn reading(&self, band: usize, now_us: u64, stale_us: u64) -> BandReading {
        let scanned_us = self.last_scan_us().unwrap_or(0);
        let mut r = BandReading {
            status: BandStatus::NoReading,
            position_um: 0,
            scanned_us,
        };
        let fresh = self
            .last_scan_us()
            .is_some_and(|t| now_us.saturating_sub(t) <= stale_us);
        if band >= BANDS || self.fitted & (1 << band) == 0 || !fresh {
            return r;
        }
        let f = &self.filters[band];
        match (f.fault, f.stable) {
            (Some(fault), _) => r.status = fault,
            (None, Some(cell)) => {
                r.status = BandStatus::Ok;
                r.position_um = cell_centre_um(cell);
            }
            (None, None) => {}
        }
        r
    }

    /// Band extensions in micrometres (None where the band has no valid reading).
    pub fn extensions(
        &self,
        cal: &[BandCalibration; BANDS],
        now_us: u64,
        stale_us: u64,
    ) -> [Option<i32>; BANDS] {
        core::array::from_fn(|b| {
            let r = self.reading(b, now_us, stale_us);
            (r.status == BandStatus::Ok).then(|| cal[b].apply(r.position_um))
        })
    }

    /// The lengths record.
    pub fn lengths(&self, cal: &[BandCalibration; BANDS], now_us: u64, stale_us: u64) -> Lengths {
        let ext = self.extensions(cal, now_us, stale_us);
        let status = core::array::from_fn(|b| self.reading(b, now_us, stale_us).status);
        lengths_record(status, ext)
    }
}

/// Member geometry derived from band extensions (micrometres, microradians).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Derived {
    /// Member length vertex centre to vertex centre.
    pub length_um: Option<i32>,
    /// Turning angle of side a's and side b's span, microradians.
    pub bend_urad: [Option<i32>; 2],
}

/// The conventions' formulas: L = 2r + g + s_a + s_b with s = s_min + (e_outer + e_inner)/2
/// when all four bands read, L = 2r + g + 2 s_min + e_outer_a + e_outer_b with outer bands only;
/// theta = (e_outer - e_inner) / d per side.
pub fn derive(ext: [Option<i32>; BANDS]) -> Derived {
    // In i64, saturated to i32: extensions span all of i32 under an extreme calibration.
    let sat = |v: i64| v.clamp(i32::MIN as i64, i32::MAX as i64) as i32;
    let base = (2 * VERTEX_RADIUS_UM + GUIDE_UM + 2 * SPAN_MIN_UM) as i64;
    let length_um = match ext.map(|e| e.map(i64::from)) {
        [Some(oa), Some(ia), Some(ob), Some(ib)] => Some(sat(base + (oa + ia) / 2 + (ob + ib) / 2)),
        [Some(oa), _, Some(ob), _] => Some(sat(base + oa + ob)),
        _ => None,
    };
    let bend = |o: Option<i32>, i: Option<i32>| -> Option<i32> {
        Some(sat(
            (o? as i64 - i? as i64) * 1_000_000 / BAND_SPACING_UM as i64
        ))
    };
    Derived {
        length_um,
        bend_urad: [
            bend(ext[OUTER_A], ext[INNER_A]),
            bend(ext[OUTER_B], ext[INNER_B]),
        ],
    }
}

/// Builds the wire record (0.01 mm, milliradians) from statuses and extensions.
pub fn lengths_record(status: [BandStatus; BANDS], ext: [Option<i32>; BANDS]) -> Lengths {
    let d = derive(ext);
    let centi = |um: i32| ((um as i64 + 5).div_euclid(10)).clamp(0, 0xFFFE) as u16;
    let mrad = |urad: i32| (urad as i64 + if urad >= 0 { 500 } else { -500 }) / 1000;
    Lengths {
        status,
        extension: core::array::from_fn(|b| ext[b].map(centi).unwrap_or(0)),
        length: d.length_um.map(centi).unwrap_or(LENGTH_UNKNOWN),
        bend: d.bend_urad.map(|b| {
            b.map(|u| mrad(u).clamp(-32767, 32767) as i16)
                .unwrap_or(BEND_UNKNOWN)
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ladder::{Pull, probe_count, probes_at};

    fn scan_at(pos: [i32; BANDS]) -> RawAdc {
        let mut r = RawAdc::default();
        for (b, x) in pos.iter().enumerate() {
            let (a, bb) = probes_at(*x);
            r.counts[b] = [
                probe_count(a, Pull::Down),
                probe_count(a, Pull::Up),
                probe_count(bb, Pull::Down),
                probe_count(bb, Pull::Up),
            ];
        }
        r
    }

    #[test]
    fn formulas_match_conventions() {
        // Straight member, all bands at 50 mm: L = 0.06 + 0.1 + 2 * (0.03 + 0.05) = 0.32 m.
        let d = derive([Some(50_000); 4]);
        assert_eq!(d.length_um, Some(320_000));
        assert_eq!(d.bend_urad, [Some(0), Some(0)]);
        // Side a bent: outer 60 mm, inner 40 mm -> theta = 0.02 / 0.05 = 0.4 rad.
        let d = derive([Some(60_000), Some(40_000), Some(10_000), Some(30_000)]);
        assert_eq!(d.length_um, Some(220_000 + 50_000 + 20_000));
        assert_eq!(d.bend_urad, [Some(400_000), Some(-400_000)]);
        // Outer bands only.
        let d = derive([Some(60_000), None, Some(10_000), None]);
        assert_eq!(d.length_um, Some(220_000 + 70_000));
        assert_eq!(d.bend_urad, [None, None]);
        let rec = lengths_record(
            [BandStatus::Ok; 4],
            [Some(60_000), Some(40_000), Some(10_000), Some(30_000)],
        );
        assert_eq!(rec.length, 29_000);
        assert_eq!(rec.bend, [400, -400]);
        assert_eq!(rec.extension, [6000, 4000, 1000, 3000]);
        assert_eq!(rec.length_m(), Some(0.29));
        assert_eq!(rec.bend_rad(), [Some(0.4), Some(-0.4)]);
        assert_eq!(rec.extensions_m()[0], Some(0.06));
        let partial = lengths_record(
            [
                BandStatus::Ok,
                BandStatus::Floating,
                BandStatus::Ok,
                BandStatus::NoReading,
            ],
            [Some(60_000), None, Some(10_000), None],
        );
        assert_eq!(partial.extensions_m()[1], None);
        assert_eq!(partial.bend_rad(), [None, None]);
        assert_eq!(partial.length_m(), Some(0.29));
    }

    #[test]
    fn hysteresis_holds_a_cell_until_confirmed() {
        let mut s = Sensor::new(0x0F);
        let cal = [BandCalibration::default(); BANDS];
        s.update(&scan_at([41_000; 4]), 0, 2);
        assert_eq!(s.reading(0, 0, 10).status, BandStatus::NoReading);
        s.update(&scan_at([41_000; 4]), 1, 2);
        assert_eq!(s.reading(0, 1, 10).position_um, 41_000);
        // Flicker to the next cell and back: the reading holds.
        s.update(&scan_at([43_000; 4]), 2, 2);
        assert_eq!(s.reading(0, 2, 10).position_um, 41_000);
        s.update(&scan_at([41_000; 4]), 3, 2);
        s.update(&scan_at([43_000; 4]), 4, 2);
        assert_eq!(s.reading(0, 4, 10).position_um, 41_000);
        s.update(&scan_at([43_000; 4]), 5, 2);
        assert_eq!(s.reading(0, 5, 10).position_um, 43_000);
        assert_eq!(s.extensions(&cal, 5, 10), [Some(43_000); 4]);
        // Stale after 10 us without a scan.
        assert_eq!(s.reading(0, 16, 10).status, BandStatus::NoReading);
        // A persistent floating head becomes a fault.
        let mut off = scan_at([43_000; 4]);
        off.counts[1] = [0, 4095, 0, 4095];
        s.update(&off, 6, 2);
        assert_eq!(s.reading(1, 6, 10).status, BandStatus::Ok);
        s.update(&off, 7, 2);
        assert_eq!(s.reading(1, 7, 10).status, BandStatus::Floating);
        assert_eq!(s.lengths(&cal, 7, 10).bend[0], BEND_UNKNOWN);
    }
}
