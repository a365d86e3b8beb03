//! From a module's lengths record to the frame's [`Reading`].

use meshtwin::{Reading, Sensors};
use meshtwin_firmware::packet::Lengths;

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
}
