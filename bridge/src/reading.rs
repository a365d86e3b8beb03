//! From a module's lengths record to the frame's [`Reading`].

use meshtwin::{Reading, Sensors};
use meshtwin_firmware::packet::{Lengths, Targets};

/// The reading a lengths record gives for a scene that senses `sensors`: band extensions when
/// the sensed bands all read (outer bands 0 and 2, inner bands 1 and 3), else the member
/// length when the module knows it, else `None`.
pub fn reading_from_lengths(l: &Lengths, sensors: Sensors) -> Option<Reading> {
    let e = l.extensions_m();
    let outer = e[0].zip(e[2]).map(|(a, b)| [a, b]);
    let inner = e[1].zip(e[3]).map(|(a, b)| [a, b]);
    match (sensors, outer, inner) {
        (Sensors::OuterInner, Some(outer), Some(inner)) => Some(Reading::Bands {
            outer,
            inner: Some(inner),
        }),
        (Sensors::Outer, Some(outer), _) => Some(Reading::Bands { outer, inner: None }),
        _ => l.length_m().map(|length| Reading::Length { length }),
    }
}

/// The reading of a module installed the other way round along its edge: its side a is the
/// edge's side b, so the sides of each band pair are exchanged (outer stays outer).
pub fn reversed_reading(r: Reading) -> Reading {
    match r {
        Reading::Bands { outer, inner } => Reading::Bands {
            outer: [outer[1], outer[0]],
            inner: inner.map(|i| [i[1], i[0]]),
        },
        length => length,
    }
}

/// The targets command that drives a module's bands to the extensions of `reading` (the
/// inverse of [`reading_from_lengths`]: outer bands 0 and 2, inner bands 1 and 3, in 0.01 mm),
/// giving up after `timeout_ms`. `None` for a reading that gives no band extensions, or one
/// outside what the command can carry (negative, or more than 655.35 mm).
pub fn targets_from_reading(reading: &Reading, timeout_ms: u16) -> Option<Targets> {
    let Reading::Bands { outer, inner } = reading else {
        return None;
    };
    let units = |m: f64| -> Option<u16> {
        let u = (m * 1e5).round();
        (m.is_finite() && (0.0..=u16::MAX as f64).contains(&u)).then_some(u as u16)
    };
    let mut t = Targets {
        mask: 0b0101,
        extension: [units(outer[0])?, 0, units(outer[1])?, 0],
        timeout_ms,
    };
    if let Some(i) = inner {
        t.mask = 0b1111;
        t.extension[1] = units(i[0])?;
        t.extension[3] = units(i[1])?;
    }
    Some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshtwin_firmware::packet::{BEND_UNKNOWN, BandStatus, LENGTH_UNKNOWN};

    fn lengths(status: [BandStatus; 4], length: u16) -> Lengths {
        Lengths {
            status,
            extension: [5_000, 4_000, 6_000, 7_000],
            length,
            bend: [BEND_UNKNOWN; 2],
        }
    }

    #[test]
    fn bands_then_length_then_nothing() {
        use BandStatus::*;
        let all = lengths([Ok; 4], 30_000);
        assert_eq!(
            reading_from_lengths(&all, Sensors::OuterInner),
            Some(Reading::Bands {
                outer: [0.05, 0.06],
                inner: Some([0.04, 0.07])
            })
        );
        assert_eq!(
            reading_from_lengths(&all, Sensors::Outer),
            Some(Reading::Bands {
                outer: [0.05, 0.06],
                inner: None
            })
        );
        let no_inner = lengths([Ok, Floating, Ok, Ok], 30_000);
        assert_eq!(
            reading_from_lengths(&no_inner, Sensors::OuterInner),
            Some(Reading::Length { length: 0.3 })
        );
        assert_eq!(
            reversed_reading(reading_from_lengths(&all, Sensors::OuterInner).unwrap()),
            Reading::Bands {
                outer: [0.06, 0.05],
                inner: Some([0.07, 0.04])
            }
        );
        let none = lengths([Ok, Ok, NoReading, Ok], LENGTH_UNKNOWN);
        assert_eq!(reading_from_lengths(&none, Sensors::Outer), None);
    }

    #[test]
    fn targets_carry_the_bands_in_the_record_order() {
        let r = Reading::Bands {
            outer: [0.05, 0.06],
            inner: Some([0.04, 0.07]),
        };
        let t = targets_from_reading(&r, 3_000).unwrap();
        assert_eq!(t.mask, 0b1111);
        assert_eq!(t.extension, [5_000, 4_000, 6_000, 7_000]);
        assert_eq!(t.timeout_ms, 3_000);
        // Read back through the lengths record, the same reading.
        let l = Lengths {
            status: [meshtwin_firmware::packet::BandStatus::Ok; 4],
            extension: t.extension,
            length: meshtwin_firmware::packet::LENGTH_UNKNOWN,
            bend: [meshtwin_firmware::packet::BEND_UNKNOWN; 2],
        };
        assert_eq!(reading_from_lengths(&l, Sensors::OuterInner), Some(r));
        let outer_only = Reading::Bands {
            outer: [0.05, 0.06],
            inner: None,
        };
        assert_eq!(targets_from_reading(&outer_only, 1).unwrap().mask, 0b0101);
        assert_eq!(
            targets_from_reading(&Reading::Length { length: 0.3 }, 1),
            None
        );
        let bad = Reading::Bands {
            outer: [-0.01, f64::NAN],
            inner: None,
        };
        assert_eq!(targets_from_reading(&bad, 1), None);
    }
}
