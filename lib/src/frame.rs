//! A frame (`meshtwin/frame@1`): one moment's readings of every module, in scene edge order.

use std::io::{Read, Write};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::scene::{Scene, Sensors};
use crate::sensing::Reading;

/// The format tag of a frame document.
pub const FRAME_FORMAT: &str = "meshtwin/frame@1";

/// One moment's readings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// Always [`FRAME_FORMAT`].
    pub format: String,
    /// Time of the readings, seconds (any epoch the producer chooses, monotonic in a stream).
    #[serde(default)]
    pub t: f64,
    /// Sequence number in a stream, when the producer counts frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// One entry per scene edge in scene order; `null` where a module gave no reading.
    pub edges: Vec<Option<Reading>>,
}

impl Frame {
    /// A frame of the given readings at time `t`.
    pub fn new(t: f64, edges: Vec<Option<Reading>>) -> Self {
        Frame {
            format: FRAME_FORMAT.to_string(),
            t,
            seq: None,
            edges,
        }
    }

    /// Reads a frame document (checks its tag and that its numbers are finite; use
    /// [`Frame::check`] against the scene before solving).
    pub fn read(reader: impl Read) -> Result<Self> {
        let frame: Frame = crate::format::read_tagged(reader, "frame", FRAME_FORMAT)?;
        if !frame.t.is_finite() {
            return Err(Error::invalid("frame", "t is not finite"));
        }
        Ok(frame)
    }

    /// Writes the frame document. Refuses a frame [`Frame::read`] would refuse: another
    /// format tag, or a time or reading that is not finite (JSON has no such numbers; they
    /// would be written as `null`).
    pub fn write(&self, writer: impl Write) -> Result<()> {
        if self.format != FRAME_FORMAT {
            return Err(Error::invalid(
                "frame",
                format!("format tag {:?} is not {FRAME_FORMAT:?}", self.format),
            ));
        }
        if !self.t.is_finite() {
            return Err(Error::invalid("frame", "t is not finite"));
        }
        for (e, r) in self.edges.iter().enumerate() {
            if let Some(v) = r.iter().flat_map(Reading::values).find(|v| !v.is_finite()) {
                return Err(Error::invalid(
                    format!("frame edge {e}"),
                    format!("value {v} is not finite"),
                ));
            }
        }
        serde_json::to_writer(writer, self).map_err(|source| Error::Json {
            what: "frame",
            source,
        })
    }

    /// Checks the frame against a scene: a finite time, one entry per edge, finite values,
    /// band readings of the kind the scene senses, and nothing physically impossible (a member
    /// shorter than its rigid parts, an extension below `-travel` or above twice the travel, a
    /// length over `max_length` plus twice the travel, the longest those extensions allow).
    /// Readings merely outside the module range pass here and are flagged by the solve.
    pub fn check(&self, scene: &Scene) -> Result<()> {
        scene.validate()?;
        if !self.t.is_finite() {
            return Err(Error::invalid(
                "frame",
                format!("t {} is not finite", self.t),
            ));
        }
        let n = scene.edge_count();
        if self.edges.len() != n {
            return Err(Error::invalid(
                "frame",
                format!(
                    "has {} edge entries but the scene has {n} edges",
                    self.edges.len()
                ),
            ));
        }
        for (i, r) in self.edges.iter().enumerate() {
            if let Some(problem) = r.as_ref().and_then(|r| reading_problem(r, scene)) {
                return Err(Error::invalid(format!("frame edge {i}"), problem));
            }
        }
        Ok(())
    }

    /// Replaces every reading `scene`'s modules cannot give (the range [`Frame::check`]
    /// refuses) by a missing one, and says which: `(edge, what is wrong)`, in edge order. For
    /// a frame that comes from a relay, where one module reporting an impossible value (a
    /// damaged ladder, a misread probe) would otherwise make [`Frame::check`] refuse the whole
    /// frame and lose every other module's reading with it. A frame with another edge count
    /// than the scene's is left as it is ([`Frame::check`] names that).
    pub fn drop_impossible(&mut self, scene: &Scene) -> Vec<(usize, String)> {
        if self.edges.len() != scene.edge_count() {
            return Vec::new();
        }
        let mut dropped = Vec::new();
        for (e, r) in self.edges.iter_mut().enumerate() {
            if let Some(problem) = r.as_ref().and_then(|r| reading_problem(r, scene)) {
                *r = None;
                dropped.push((e, problem));
            }
        }
        dropped
    }
}

/// What makes `reading` impossible for `scene`'s modules, or `None` when a frame may hold it:
/// a non-finite value, a length not longer than the rigid parts or above `max_length` plus
/// twice the travel (the longest the band bound allows),
/// inner bands in an outer-only scene, a band extension below `-travel` or above twice the
/// travel, a free span of zero or less. The one range check of readings: [`Frame::check`]
/// applies it to every reading it reads and [`crate::measure::measure`] to every reading it
/// writes, so that measure never writes a frame the reader refuses.
pub(crate) fn reading_problem(reading: &Reading, scene: &Scene) -> Option<String> {
    let p = &scene.module;
    if let Some(v) = reading.values().into_iter().find(|v| !v.is_finite()) {
        return Some(format!("value {v} is not finite"));
    }
    match reading {
        Reading::Length { length } => {
            // The bands' bound below, as a length: each side's span extended by twice the
            // travel, so that a geometry reconstructed from any length a frame holds measures
            // to bands a frame holds too.
            let longest = p.max_length + 2.0 * p.travel();
            if *length <= p.fixed_length() || *length > longest {
                return Some(format!(
                    "length {} m is impossible for this module (rigid parts {} m, max_length {} m; a frame may hold more than {} up to {} m)",
                    nm(*length),
                    nm(p.fixed_length()),
                    nm(p.max_length),
                    nm(p.fixed_length()),
                    nm(longest)
                ));
            }
        }
        Reading::Bands { inner, .. } => {
            if inner.is_some() && scene.sensors == Sensors::Outer {
                return Some(
                    "has inner band readings but the scene senses outer bands only".to_string(),
                );
            }
            if let Some((band, side, e)) = reading
                .band_extensions()
                .find(|&(_, _, e)| e < -p.travel() || e > 2.0 * p.travel())
            {
                return Some(format!(
                    "{band} band extension {} m on side {side} is impossible (travel is 0 to {} m; a frame may hold {} to {} m, each side's free span staying longer than zero)",
                    nm(e),
                    nm(p.travel()),
                    nm(-p.travel()),
                    nm(2.0 * p.travel())
                ));
            }
            let spans = reading.sensed(p).spans;
            for (side, s) in ["a", "b"].iter().zip(spans) {
                if s <= 0.0 {
                    return Some(format!(
                        "band extensions give side {side} a free span of {} m: zero or less",
                        nm(s)
                    ));
                }
            }
        }
    }
    None
}

/// `x` rounded to the nanometre, so that a message says 0.17 where the arithmetic left
/// 0.17000000000000004.
fn nm(x: f64) -> f64 {
    let r = (x * 1e9).round() / 1e9;
    if r.is_finite() { r } else { x }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::module::ModuleParams;

    fn scene() -> Scene {
        Scene::new(
            vec![[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.6, 0.0, 0.0]],
            Some(&[[0, 1], [1, 2]]),
            &[],
            vec![0, 2],
            Sensors::Outer,
            ModuleParams::default(),
        )
        .unwrap()
    }

    #[test]
    fn reads_and_checks_a_frame() {
        let f = Frame::read(
            r#"{"format":"meshtwin/frame@1","t":1.5,"edges":[{"length":0.3},null]}"#.as_bytes(),
        )
        .unwrap();
        f.check(&scene()).unwrap();
        assert_eq!(f.edges[1], None);
        let mut out = Vec::new();
        f.write(&mut out).unwrap();
        assert_eq!(Frame::read(out.as_slice()).unwrap(), f);
    }

    #[test]
    fn a_length_is_held_as_far_as_the_band_bound_reaches() {
        // The default module: max_length 0.56 m, travel 0.17 m, so 0.90 m is each side's
        // span extended by twice the travel, the longest a band reading may say.
        let s = scene();
        let p = &s.module;
        let longest = p.max_length + 2.0 * p.travel();
        assert!((longest - 0.90).abs() < 1e-12, "{longest}");
        let check =
            |length: f64| Frame::new(0.0, vec![Some(Reading::Length { length }), None]).check(&s);
        check(longest).unwrap();
        let err = check(longest + 1e-6).unwrap_err().to_string();
        assert!(
            err.contains("frame edge 0") && err.contains("up to 0.9 m"),
            "{err}"
        );
        // Twice max_length, held before, is refused: no band reading could say it.
        assert!(check(2.0 * p.max_length).is_err());
        // The band bound in the same terms: a side extended by twice the travel is held.
        let ext = 2.0 * p.travel();
        let bands = Reading::Bands {
            outer: [ext, ext],
            inner: None,
        };
        Frame::new(0.0, vec![Some(bands.clone()), None])
            .check(&s)
            .unwrap();
        assert!((bands.sensed(p).length(p) - longest).abs() < 1e-12);
    }

    #[test]
    fn impossible_readings_are_dropped_one_by_one_and_named() {
        let s = scene();
        let good = Reading::Bands {
            outer: [0.05, 0.06],
            inner: None,
        };
        // 0.655 m, the most the wire carries, is beyond twice the travel.
        let bad = Reading::Bands {
            outer: [0.655, 0.06],
            inner: None,
        };
        let mut f = Frame::new(0.0, vec![Some(bad), Some(good.clone())]);
        assert!(f.check(&s).is_err());
        let dropped = f.drop_impossible(&s);
        assert_eq!(dropped.len(), 1);
        assert_eq!(dropped[0].0, 0);
        assert!(dropped[0].1.contains("impossible"), "{}", dropped[0].1);
        assert_eq!(f.edges, vec![None, Some(good)]);
        f.check(&s).unwrap();
        // Nothing more to drop; a frame of another edge count is left to check.
        assert!(f.drop_impossible(&s).is_empty());
        let mut short = Frame::new(0.0, vec![Some(Reading::Length { length: 50.0 })]);
        assert!(short.drop_impossible(&s).is_empty());
        assert!(short.edges[0].is_some());
    }

    #[test]
    fn bad_frames_name_the_edge() {
        let s = scene();
        let cases: &[(&str, &str)] = &[
            (
                r#"{"format":"meshtwin/frame@1","edges":[{"length":0.3}]}"#,
                "has 1 edge entries",
            ),
            (
                r#"{"format":"meshtwin/frame@1","edges":[{"length":-0.3},null]}"#,
                "frame edge 0",
            ),
            (
                r#"{"format":"meshtwin/frame@1","edges":[null,{"length":50}]}"#,
                "frame edge 1",
            ),
            (
                r#"{"format":"meshtwin/frame@1","edges":[null,{"outer":[0.1,0.1],"inner":[0.1,0.1]}]}"#,
                "outer bands only",
            ),
            (
                r#"{"format":"meshtwin/frame@1","edges":[null,{"outer":[0.1,9]}]}"#,
                "impossible",
            ),
        ];
        for (text, needle) in cases {
            let err = Frame::read(text.as_bytes())
                .and_then(|f| f.check(&s))
                .unwrap_err()
                .to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        for text in [
            "",
            r#"{"format":"meshtwin/frame@1","edges":[{"length":0.3},{"len":1}]}"#,
            r#"{"format":"meshtwin/frame@0","edges":[]}"#,
            r#"{"format":"meshtwin/frame@1","edges":[{"length":0.3},null"#,
        ] {
            assert!(Frame::read(text.as_bytes()).is_err(), "{text}");
        }
    }
}
