//! The snapshot document (`meshtwin/snapshot@1`): one saved intermediate form, its name and
//! when it was saved.

use std::io::{Read, Write};
use std::time::SystemTime;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::Geometry;

/// The format tag of a snapshot document.
pub const SNAPSHOT_FORMAT: &str = "meshtwin/snapshot@1";

/// The longest snapshot name accepted.
const MAX_NAME: usize = 100;

/// One saved form: `{"format": "meshtwin/snapshot@1", "name": ..., "saved":
/// "2026-12-12T16:08:17.123Z", "geometry": {meshtwin/geometry@1}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Snapshot {
    /// Always [`SNAPSHOT_FORMAT`].
    pub format: String,
    /// The snapshot's name (see [`validate_snapshot_name`]).
    pub name: String,
    /// When it was saved: RFC 3339 in UTC (`Z`), milliseconds.
    pub saved: String,
    /// The saved geometry.
    pub geometry: Geometry,
}

/// Checks a snapshot name: 1 to 100 characters from `A-Z a-z 0-9 . _ -`, not starting with
/// a dot, so that it is a plain file name on every system (no path separators, no `..`).
pub fn validate_snapshot_name(name: &str) -> Result<()> {
    let bad = |message: String| Err(Error::invalid(format!("snapshot name {name:?}"), message));
    if name.is_empty() || name.len() > MAX_NAME {
        return bad(format!("must be 1 to {MAX_NAME} characters long"));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return bad(format!(
            "character {c:?} is not allowed (only letters, digits, '.', '_' and '-')"
        ));
    }
    if name.starts_with('.') {
        return bad("must not start with '.'".into());
    }
    Ok(())
}

impl Snapshot {
    /// A snapshot of `geometry` named `name`, saved at `saved` (from 1970 to the end of
    /// 9999: what an RFC 3339 time in UTC holds).
    pub fn new(name: &str, saved: SystemTime, geometry: Geometry) -> Result<Self> {
        validate_snapshot_name(name)?;
        geometry.validate()?;
        // 10000-01-01T00:00:00Z, the first time RFC 3339's four-digit year cannot write.
        const YEAR_10000: u64 = 253_402_300_800;
        match saved.duration_since(std::time::UNIX_EPOCH) {
            Ok(d) if d.as_secs() < YEAR_10000 => {}
            _ => {
                return Err(Error::invalid(
                    format!("snapshot {name:?} saved time"),
                    format!("{saved:?} is not between 1970 and the end of 9999"),
                ));
            }
        }
        Ok(Snapshot {
            format: SNAPSHOT_FORMAT.to_string(),
            name: name.to_string(),
            saved: humantime::format_rfc3339_millis(saved).to_string(),
            geometry,
        })
    }

    /// The save time parsed from [`Snapshot::saved`].
    pub fn saved_time(&self) -> Result<SystemTime> {
        humantime::parse_rfc3339(&self.saved).map_err(|e| {
            Error::invalid(
                format!("snapshot {:?} saved time {:?}", self.name, self.saved),
                format!("not RFC 3339 in UTC: {e}"),
            )
        })
    }

    /// The file name of a snapshot named `name` in a snapshot directory.
    pub fn file_name(name: &str) -> String {
        format!("{name}.snapshot.json")
    }

    /// Reads a snapshot and checks its tag, name, time and geometry.
    pub fn read(reader: impl Read) -> Result<Self> {
        let snapshot: Snapshot = crate::format::read_tagged(reader, "snapshot", SNAPSHOT_FORMAT)?;
        snapshot.validate()?;
        Ok(snapshot)
    }

    /// Writes the document as JSON, after the same checks as [`Snapshot::read`].
    pub fn write(&self, writer: impl Write) -> Result<()> {
        self.validate()?;
        serde_json::to_writer(writer, self).map_err(|source| Error::Json {
            what: "snapshot",
            source,
        })
    }

    /// Checks the tag, name, save time and geometry.
    pub fn validate(&self) -> Result<()> {
        if self.format != SNAPSHOT_FORMAT {
            return Err(Error::FormatTag {
                what: "snapshot",
                found: self.format.clone(),
                expected: SNAPSHOT_FORMAT,
            });
        }
        validate_snapshot_name(&self.name)?;
        self.saved_time()?;
        self.geometry.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    fn geometry() -> Geometry {
        Geometry {
            format: crate::geometry::GEOMETRY_FORMAT.to_string(),
            vertices: vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.2]],
            members: vec![vec![[0.0, 0.0, 0.0], [0.05, 0.01, 0.1], [0.1, 0.0, 0.2]]],
            ..Geometry::default()
        }
    }

    #[test]
    fn round_trips_with_time() {
        let t = UNIX_EPOCH + Duration::from_millis(1_797_091_697_123);
        let s = Snapshot::new("bench-3.a", t, geometry()).unwrap();
        assert_eq!(s.saved, "2026-12-12T16:08:17.123Z");
        let mut out = Vec::new();
        s.write(&mut out).unwrap();
        let back = Snapshot::read(out.as_slice()).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.saved_time().unwrap(), t);
    }

    #[test]
    fn names_with_separators_are_refused() {
        for bad in ["", "a/b", "..", ".hidden", "a\\b", "x y", "ä"] {
            assert!(validate_snapshot_name(bad).is_err(), "{bad:?} accepted");
        }
        let long = "a".repeat(MAX_NAME + 1);
        assert!(validate_snapshot_name(&long).is_err());
        validate_snapshot_name("form_07-final.v2").unwrap();
    }

    #[test]
    fn bad_documents_are_errors() {
        let s = Snapshot::new("a", UNIX_EPOCH, geometry()).unwrap();
        let mut v = serde_json::to_value(&s).unwrap();
        v["saved"] = "yesterday".into();
        let e = Snapshot::read(v.to_string().as_bytes()).unwrap_err();
        assert!(e.to_string().contains("saved time"), "{e}");
        let mut v = serde_json::to_value(&s).unwrap();
        v["format"] = "meshtwin/snapshot@9".into();
        assert!(Snapshot::read(v.to_string().as_bytes()).is_err());
        let mut v = serde_json::to_value(&s).unwrap();
        v["name"] = "../x".into();
        assert!(Snapshot::read(v.to_string().as_bytes()).is_err());
        assert!(Snapshot::read(&b"{"[..]).is_err());
    }
}
