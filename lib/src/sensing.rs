//! Band sensing: from a module's band extensions to its length, bend direction and bend
//! magnitude.
//!
//! Each side of a T-Module (a and b) has an outer and an inner band; each band's resistive
//! ladder reads its extension `e` in `[0, travel]`. A side's free centreline span is
//! `span_min + (e_outer + e_inner) / 2`, and the band differential over the band spacing `d`
//! gives the span's turning angle `(e_outer - e_inner) / d`: positive when the outer band is
//! longer, i.e. the member bulges toward the outer side. The paper used only the sign of this
//! differential; its size gives the bend angle too, and meshtwin uses both.

use serde::{Deserialize, Serialize};

use crate::module::ModuleParams;

/// The band sensors' resolution: one cell of the resistive ladder (the paper's 2 mm over its
/// 200 mm of travel), metres.
pub const LADDER_RESOLUTION: f64 = 0.002;

/// One module's reading, as a frame carries it: `{"length": L}` or `{"outer": [a, b]}` with an
/// optional `"inner": [a, b]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged, try_from = "RawReading")]
pub enum Reading {
    /// The member's centreline arc length, vertex centre to vertex centre, metres, with no
    /// information on its bend.
    Length {
        /// The arc length.
        length: f64,
    },
    /// Band extensions in metres: `outer[0]` on side a, `outer[1]` on side b; `inner` likewise
    /// where the scene has inner sensors.
    Bands {
        /// Outer band extensions of side a and side b.
        outer: [f64; 2],
        /// Inner band extensions of side a and side b, when sensed.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        inner: Option<[f64; 2]>,
    },
}

/// A reading as it is written, before it is known which kind it is. Deserialising through it
/// rather than serde's untagged enum reads a frame in one pass (untagged buffers every value
/// and tries each variant) and names what is wrong with a bad reading.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReading {
    length: Option<f64>,
    outer: Option<[f64; 2]>,
    inner: Option<[f64; 2]>,
}

impl TryFrom<RawReading> for Reading {
    type Error = String;

    fn try_from(r: RawReading) -> std::result::Result<Self, String> {
        match (r.length, r.outer, r.inner) {
            (Some(length), None, None) => Ok(Reading::Length { length }),
            (None, Some(outer), inner) => Ok(Reading::Bands { outer, inner }),
            (Some(_), _, _) => Err("a reading has either `length` or band extensions \
                 (`outer`, `inner`), not both"
                .into()),
            (None, None, Some(_)) => Err("a reading with `inner` needs `outer`".into()),
            (None, None, None) => {
                Err("a reading needs `length` or `outer` (and optionally `inner`)".into())
            }
        }
    }
}

/// What a reading says of a member's shape.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sensed {
    /// Free span of side a and side b (centreline arc length), metres.
    pub spans: [f64; 2],
    /// Turning angle of each span in its bending plane, radians, positive bulging toward the
    /// outer side; `None` when the reading has no inner band.
    pub turning: Option<[f64; 2]>,
}

impl Sensed {
    /// The member's arc length, vertex centre to vertex centre.
    pub fn length(&self, p: &ModuleParams) -> f64 {
        p.fixed_length() + self.spans[0] + self.spans[1]
    }

    /// Total turning angle of the member, when sensed.
    pub fn total_turning(&self) -> Option<f64> {
        self.turning.map(|t| t[0] + t[1])
    }
}

impl Reading {
    /// Each band extension the reading holds, as `(band, side, metres)`: `("outer", "a", _)`,
    /// `("outer", "b", _)`, then the inner band's two when it was read; none for a length
    /// reading. The one walk over a reading's bands that its range checks share.
    pub fn band_extensions(&self) -> impl Iterator<Item = (&'static str, &'static str, f64)> + '_ {
        let (outer, inner) = match self {
            Reading::Bands { outer, inner } => (Some(outer), inner.as_ref()),
            Reading::Length { .. } => (None, None),
        };
        [("outer", outer), ("inner", inner)]
            .into_iter()
            .flat_map(|(band, values)| {
                values.into_iter().flat_map(move |v| {
                    ["a", "b"]
                        .into_iter()
                        .zip(v.iter().copied())
                        .map(move |(side, x)| (band, side, x))
                })
            })
    }

    /// Interprets the reading with the module parameters. A length reading is split evenly
    /// between the two sides.
    pub fn sensed(&self, p: &ModuleParams) -> Sensed {
        match *self {
            Reading::Length { length } => {
                let s = (length - p.fixed_length()) / 2.0;
                Sensed {
                    spans: [s, s],
                    turning: None,
                }
            }
            Reading::Bands { outer, inner } => match inner {
                Some(inner) => Sensed {
                    spans: [
                        p.span_min() + 0.5 * (outer[0] + inner[0]),
                        p.span_min() + 0.5 * (outer[1] + inner[1]),
                    ],
                    turning: Some([
                        (outer[0] - inner[0]) / p.band_spacing,
                        (outer[1] - inner[1]) / p.band_spacing,
                    ]),
                },
                None => Sensed {
                    spans: [p.span_min() + outer[0], p.span_min() + outer[1]],
                    turning: None,
                },
            },
        }
    }

    /// The numbers in the reading, for validation.
    pub(crate) fn values(&self) -> Vec<f64> {
        match self {
            Reading::Length { length } => vec![*length],
            Reading::Bands { outer, inner } => {
                let mut v = outer.to_vec();
                if let Some(i) = inner {
                    v.extend_from_slice(i);
                }
                v
            }
        }
    }

    /// The band readings that produce a given state: the inverse of [`Reading::sensed`].
    /// With `inner = false` only the outer bands are given, set to the span extensions.
    pub fn from_state(p: &ModuleParams, spans: [f64; 2], turning: [f64; 2], inner: bool) -> Self {
        let ext = |k: usize| spans[k] - p.span_min();
        let half = |k: usize| 0.5 * turning[k] * p.band_spacing;
        if inner {
            Reading::Bands {
                outer: [ext(0) + half(0), ext(1) + half(1)],
                inner: Some([ext(0) - half(0), ext(1) - half(1)]),
            }
        } else {
            Reading::Bands {
                outer: [ext(0), ext(1)],
                inner: None,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_give_length_and_signed_bend() {
        let p = ModuleParams::default();
        let r = Reading::Bands {
            outer: [0.10, 0.06],
            inner: Some([0.09, 0.07]),
        };
        let s = r.sensed(&p);
        assert!((s.spans[0] - (0.03 + 0.095)).abs() < 1e-12);
        assert!((s.spans[1] - (0.03 + 0.065)).abs() < 1e-12);
        let t = s.turning.unwrap();
        assert!((t[0] - 0.2).abs() < 1e-12, "outer longer: bulges outward");
        assert!((t[1] + 0.2).abs() < 1e-12, "inner longer: bulges inward");
        assert!((s.length(&p) - (0.16 + 0.095 + 0.065 + 0.06)).abs() < 1e-12);
    }

    #[test]
    fn from_state_inverts_sensed() {
        let p = ModuleParams::default();
        for inner in [true, false] {
            let r = Reading::from_state(&p, [0.08, 0.15], [0.3, -0.1], inner);
            let s = r.sensed(&p);
            assert!((s.spans[0] - 0.08).abs() < 1e-12);
            assert!((s.spans[1] - 0.15).abs() < 1e-12);
            if inner {
                let t = s.turning.unwrap();
                assert!((t[0] - 0.3).abs() < 1e-12 && (t[1] + 0.1).abs() < 1e-12);
            } else {
                assert!(s.turning.is_none());
            }
        }
    }

    #[test]
    fn readings_parse_in_both_forms() {
        let r: Reading = serde_json::from_str(r#"{"length":0.3}"#).unwrap();
        assert_eq!(r, Reading::Length { length: 0.3 });
        let r: Reading = serde_json::from_str(r#"{"outer":[0.1,0.2],"inner":[0.1,0.15]}"#).unwrap();
        assert!(matches!(r, Reading::Bands { inner: Some(_), .. }));
        let r: Reading = serde_json::from_str(r#"{"outer":[0.1,0.2]}"#).unwrap();
        assert!(matches!(r, Reading::Bands { inner: None, .. }));
        // Written back, each reads as it was.
        for r in [
            Reading::Length { length: 0.3 },
            Reading::Bands {
                outer: [0.1, 0.2],
                inner: None,
            },
            Reading::Bands {
                outer: [0.1, 0.2],
                inner: Some([0.1, 0.15]),
            },
        ] {
            let text = serde_json::to_string(&r).unwrap();
            assert_eq!(serde_json::from_str::<Reading>(&text).unwrap(), r, "{text}");
        }
    }

    #[test]
    fn bad_readings_are_refused_with_what_is_wrong() {
        for (text, says) in [
            (r#"{"length":0.3,"outer":[0.1,0.2]}"#, "not both"),
            (r#"{"inner":[0.1,0.2]}"#, "needs `outer`"),
            (r#"{}"#, "needs `length` or `outer`"),
            (r#"{"outer":[0.1]}"#, "array of length 2"),
            (r#"{"lenght":0.3}"#, "unknown field `lenght`"),
            (r#"{"length":"0.3"}"#, "invalid type"),
        ] {
            let e = serde_json::from_str::<Reading>(text)
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
