//! Per-band calibration and the flash page that stores it (with the settings) under a CRC-32.

use crate::config::Settings;
use crate::packet::BANDS;

/// Scale of 1.0 in parts per million.
pub const UNIT_SCALE_PPM: u32 = 1_000_000;
/// Scales the calibrate command accepts, parts per million.
pub const SCALE_RANGE_PPM: core::ops::RangeInclusive<u32> = 500_000..=2_000_000;

/// Calibration of one band: `extension = (position - offset) * scale`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct BandCalibration {
    /// Ladder position that reads as zero extension, micrometres.
    pub offset_um: i32,
    /// Scale in parts per million (1 000 000 = 1.0).
    pub scale_ppm: u32,
}

impl Default for BandCalibration {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl BandCalibration {
    /// Offset 0, scale 1.0.
    pub const DEFAULT: BandCalibration = BandCalibration {
        offset_um: 0,
        scale_ppm: UNIT_SCALE_PPM,
    };

    /// Extension in micrometres for a decoded ladder position in micrometres.
    pub fn apply(&self, position_um: i32) -> i32 {
        let d = position_um as i64 - self.offset_um as i64;
        (d * self.scale_ppm as i64 / UNIT_SCALE_PPM as i64).clamp(i32::MIN as i64, i32::MAX as i64)
            as i32
    }

    /// The offset that makes `position_um` read as `extension_um` with this scale.
    pub fn offset_for(&self, position_um: i32, extension_um: i32) -> i32 {
        if self.scale_ppm == 0 {
            return self.offset_um;
        }
        let back = extension_um as i64 * UNIT_SCALE_PPM as i64 / self.scale_ppm as i64;
        (position_um as i64 - back).clamp(i32::MIN as i64, i32::MAX as i64) as i32
    }
}

/// What a flash page holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StoredState {
    /// Calibration of bands 0..=3.
    pub bands: [BandCalibration; BANDS],
    /// Settings changed with the configure command.
    pub settings: Settings,
}

/// Size of one flash page (RP2040 flash program granularity).
pub const PAGE_SIZE: usize = 256;
/// First four bytes of a valid page.
pub const PAGE_MAGIC: [u8; 4] = *b"MTC1";

/// The CRC over a page's stored bytes (CRC-32/ISO-HDLC, the zlib CRC).
const PAGE_CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Why a flash page was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PageError {
    /// The page does not start with [`PAGE_MAGIC`] (erased or foreign).
    #[error("flash page has no calibration magic")]
    NoMagic,
    /// The payload length field is larger than the page.
    #[error("flash page payload length {0} is out of range")]
    BadLength(usize),
    /// The CRC-32 does not match.
    #[error("flash page CRC mismatch")]
    Crc,
    /// The payload does not deserialise.
    #[error("flash page payload does not deserialise")]
    Payload,
    /// A stored value is outside what a configure or calibrate command accepts (a page of
    /// another firmware version, or damage the CRC did not catch); names the field.
    #[error("flash page {0} is out of range")]
    OutOfRange(&'static str),
}

impl Default for StoredState {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl StoredState {
    /// Default calibration and settings.
    pub const DEFAULT: StoredState = StoredState {
        bands: [BandCalibration::DEFAULT; BANDS],
        settings: Settings::DEFAULT,
    };

    /// Serialises into one page: magic, payload length (u16 LE), postcard payload, CRC-32 (LE)
    /// over magic, length and payload; the rest is 0xFF (erased flash).
    pub fn to_page(&self) -> [u8; PAGE_SIZE] {
        let mut page = [0xFFu8; PAGE_SIZE];
        page[..4].copy_from_slice(&PAGE_MAGIC);
        let n = match postcard::to_slice(self, &mut page[6..PAGE_SIZE - 4]) {
            Ok(s) => s.len(),
            // Cannot happen: StoredState is far smaller than a page (a test checks the size).
            Err(_) => 0,
        };
        page[4..6].copy_from_slice(&(n as u16).to_le_bytes());
        let crc = PAGE_CRC.checksum(&page[..6 + n]);
        page[6 + n..10 + n].copy_from_slice(&crc.to_le_bytes());
        page
    }

    /// Reads a page written by [`StoredState::to_page`].
    pub fn from_page(page: &[u8; PAGE_SIZE]) -> Result<Self, PageError> {
        if page[..4] != PAGE_MAGIC {
            return Err(PageError::NoMagic);
        }
        let n = u16::from_le_bytes([page[4], page[5]]) as usize;
        if n > PAGE_SIZE - 10 {
            return Err(PageError::BadLength(n));
        }
        let crc = u32::from_le_bytes([page[6 + n], page[7 + n], page[8 + n], page[9 + n]]);
        if PAGE_CRC.checksum(&page[..6 + n]) != crc {
            return Err(PageError::Crc);
        }
        let state: Self = postcard::from_bytes(&page[6..6 + n]).map_err(|_| PageError::Payload)?;
        if let Some(key) = state.settings.out_of_range() {
            return Err(PageError::OutOfRange(key.name()));
        }
        if state
            .bands
            .iter()
            .any(|b| !SCALE_RANGE_PPM.contains(&b.scale_ppm))
        {
            return Err(PageError::OutOfRange("band scale"));
        }
        Ok(state)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn page_round_trips_and_detects_corruption() {
        let mut s = StoredState::default();
        s.bands[2] = BandCalibration {
            offset_um: -1234,
            scale_ppm: 1_010_000,
        };
        s.settings.oversample = 5;
        let page = s.to_page();
        assert_eq!(StoredState::from_page(&page), Ok(s));
        let used = 10 + u16::from_le_bytes([page[4], page[5]]) as usize;
        assert!(used > 20 && used < PAGE_SIZE, "payload of {used} bytes");
        for i in 0..used {
            let mut bad = page;
            bad[i] ^= 0x10;
            assert!(
                StoredState::from_page(&bad).is_err(),
                "flip at byte {i} accepted"
            );
        }
        assert_eq!(
            StoredState::from_page(&[0xFF; PAGE_SIZE]),
            Err(PageError::NoMagic)
        );
    }

    #[test]
    fn calibration_applies_offset_and_scale() {
        let c = BandCalibration {
            offset_um: 3000,
            scale_ppm: 1_020_000,
        };
        assert_eq!(c.apply(103_000), 102_000);
        let off = c.offset_for(50_000, 10_200);
        assert_eq!(c.apply(50_000), 47_940);
        let c2 = BandCalibration {
            offset_um: off,
            ..c
        };
        assert_eq!(c2.apply(50_000), 10_200);
    }

    #[test]
    fn a_page_with_settings_or_scales_out_of_range_is_refused() {
        let mut s = StoredState::default();
        s.settings.hello_period_ms = 0;
        assert_eq!(
            StoredState::from_page(&s.to_page()),
            Err(PageError::OutOfRange("hello period"))
        );
        let mut s = StoredState::default();
        s.settings.oversample = 17;
        assert_eq!(
            StoredState::from_page(&s.to_page()),
            Err(PageError::OutOfRange("oversample"))
        );
        let mut s = StoredState::default();
        s.bands[3].scale_ppm = 0;
        assert_eq!(
            StoredState::from_page(&s.to_page()),
            Err(PageError::OutOfRange("band scale"))
        );
        // Every value a configure or calibrate command can set is accepted.
        let mut s = StoredState::default();
        s.settings.scan_period_us = 1_000_000;
        s.bands[0].scale_ppm = 500_000;
        s.bands[1].offset_um = i32::MIN;
        assert_eq!(StoredState::from_page(&s.to_page()), Ok(s));
    }
}
