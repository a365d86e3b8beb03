//! `meshtwin snapshot`: a directory store of saved intermediate forms (one
//! `meshtwin/snapshot@1` file per snapshot, `<name>.snapshot.json`).

use std::fs::{self, File};
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use meshtwin::Geometry;
use meshtwin::export::{Snapshot, validate_snapshot_name};

use crate::cmd::atomic::{check_not_inputs, write_atomic};
use crate::cmd::out;

/// The store used when no --dir is given.
const DEFAULT_DIR: &str = "snapshots";

/// Arguments of `meshtwin snapshot`.
#[derive(Args, Debug, Clone)]
pub struct SnapshotArgs {
    /// What to do with the store.
    #[command(subcommand)]
    pub action: SnapshotAction,
}

/// The snapshot actions.
#[derive(Subcommand, Debug, Clone)]
pub enum SnapshotAction {
    /// Save a geometry as a named snapshot.
    Save {
        /// The geometry to save (`meshtwin/geometry@1`).
        #[arg(long, value_name = "G")]
        geometry: PathBuf,
        /// The snapshot's name: letters, digits, '.', '_', '-'.
        #[arg(long)]
        name: String,
        /// The snapshot directory.
        #[arg(long, value_name = "D", default_value = DEFAULT_DIR)]
        dir: PathBuf,
        /// Replace a snapshot of the same name instead of refusing.
        #[arg(long)]
        replace: bool,
    },
    /// List the snapshots, oldest first.
    List {
        /// The snapshot directory.
        #[arg(long, value_name = "D", default_value = DEFAULT_DIR)]
        dir: PathBuf,
    },
    /// Write a snapshot's geometry to a file.
    Load {
        /// The snapshot's name.
        #[arg(long)]
        name: String,
        /// Where to write the geometry (`meshtwin/geometry@1`), atomically.
        #[arg(long, value_name = "G")]
        out: PathBuf,
        /// The snapshot directory.
        #[arg(long, value_name = "D", default_value = DEFAULT_DIR)]
        dir: PathBuf,
    },
}

/// One listed snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Its name.
    pub name: String,
    /// When it was saved (RFC 3339, UTC).
    pub saved: String,
    /// The parsed save time.
    pub time: SystemTime,
    /// Vertex count of its geometry.
    pub vertices: usize,
    /// Member count of its geometry.
    pub members: usize,
}

fn path_of(dir: &Path, name: &str) -> Result<PathBuf> {
    validate_snapshot_name(name)?;
    Ok(dir.join(Snapshot::file_name(name)))
}

fn read_snapshot(path: &Path) -> Result<Snapshot> {
    let file =
        File::open(path).with_context(|| format!("cannot open snapshot {}", path.display()))?;
    Snapshot::read(BufReader::new(file))
        .with_context(|| format!("cannot read snapshot {}", path.display()))
}

/// Saves `geometry` as snapshot `name` in `dir` at time `now`; returns the file written.
pub fn save(
    dir: &Path,
    name: &str,
    geometry: &Path,
    replace: bool,
    now: SystemTime,
) -> Result<PathBuf> {
    let path = path_of(dir, name)?;
    let file = File::open(geometry)
        .with_context(|| format!("cannot open geometry {}", geometry.display()))?;
    let geometry = Geometry::read(BufReader::new(file))
        .with_context(|| format!("cannot read geometry {}", geometry.display()))?;
    let snapshot = Snapshot::new(name, now, geometry)?;
    if path.exists() && !replace {
        bail!(
            "snapshot {name:?} already exists in {} (pass --replace to overwrite it)",
            dir.display()
        );
    }
    fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    write_atomic(&path, |w| Ok(snapshot.write(w)?))?;
    Ok(path)
}

/// The snapshots in `dir`, oldest first (ties by name), and the files that could not be
/// read, each with its error.
pub fn list(dir: &Path) -> Result<(Vec<Entry>, Vec<String>)> {
    let mut entries = Vec::new();
    let mut problems = Vec::new();
    let read_dir = match fs::read_dir(dir) {
        Ok(r) => r,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((entries, problems)),
        Err(e) => return Err(e).with_context(|| format!("cannot list {}", dir.display())),
    };
    for item in read_dir {
        let item = item.with_context(|| format!("cannot list {}", dir.display()))?;
        let path = item.path();
        let Some(file_name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let Some(stem) = file_name.strip_suffix(".snapshot.json") else {
            continue;
        };
        let checked = read_snapshot(&path).and_then(|s| {
            if s.name != stem {
                bail!(
                    "snapshot {}: holds name {:?}, not {stem:?}",
                    path.display(),
                    s.name
                );
            }
            Ok(Entry {
                time: s.saved_time()?,
                name: s.name,
                saved: s.saved,
                vertices: s.geometry.vertices.len(),
                members: s.geometry.members.len(),
            })
        });
        match checked {
            Ok(e) => entries.push(e),
            Err(e) => problems.push(super::causes(&e).join(": ")),
        }
    }
    entries.sort_by(|a, b| a.time.cmp(&b.time).then_with(|| a.name.cmp(&b.name)));
    problems.sort();
    Ok((entries, problems))
}

/// Writes snapshot `name`'s geometry from `dir` to `out`.
pub fn load(dir: &Path, name: &str, out: &Path) -> Result<Snapshot> {
    let path = path_of(dir, name)?;
    if !path.exists() {
        bail!("no snapshot {name:?} in {}", dir.display());
    }
    check_not_inputs(&[out], &[&path])?;
    let snapshot = read_snapshot(&path)?;
    if snapshot.name != name {
        bail!(
            "snapshot {}: holds name {:?}, not {name:?}",
            path.display(),
            snapshot.name
        );
    }
    write_atomic(out, |w| Ok(snapshot.geometry.write(w)?))?;
    Ok(snapshot)
}

/// Runs `meshtwin snapshot`.
pub fn run(args: &SnapshotArgs) -> Result<()> {
    match &args.action {
        SnapshotAction::Save {
            geometry,
            name,
            dir,
            replace,
        } => {
            let path = save(dir, name, geometry, *replace, SystemTime::now())?;
            out!("saved {name} to {}", path.display())?;
        }
        SnapshotAction::List { dir } => {
            let (entries, problems) = list(dir)?;
            for p in &problems {
                eprintln!("warning: {p}");
            }
            if entries.is_empty() {
                eprintln!("no snapshots in {}", dir.display());
            }
            for e in entries {
                out!(
                    "{}  {}  {} vertices, {} members",
                    e.saved,
                    e.name,
                    e.vertices,
                    e.members
                )?;
            }
        }
        SnapshotAction::Load { name, out, dir } => {
            let s = load(dir, name, out)?;
            out!("loaded {name} (saved {}) to {}", s.saved, out.display())?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    fn geometry_file(dir: &Path, z: f64) -> PathBuf {
        let g = Geometry {
            format: meshtwin::geometry::GEOMETRY_FORMAT.into(),
            vertices: vec![[0.0, 0.0, 0.0], [0.3, 0.0, z]],
            members: vec![vec![[0.0, 0.0, 0.0], [0.3, 0.0, z]]],
            ..Geometry::default()
        };
        let path = dir.join(format!("g{z}.json"));
        g.write(File::create(&path).unwrap()).unwrap();
        path
    }

    fn at(s: u64) -> SystemTime {
        UNIX_EPOCH + Duration::from_secs(1_797_000_000 + s)
    }

    #[test]
    fn save_list_load_round_trip_sorted_by_time() {
        let tmp = tempfile::tempdir().unwrap();
        let store = tmp.path().join("store");
        let (g1, g2) = (
            geometry_file(tmp.path(), 0.1),
            geometry_file(tmp.path(), 0.2),
        );
        save(&store, "later", &g2, false, at(60)).unwrap();
        save(&store, "earlier", &g1, false, at(0)).unwrap();
        save(&store, "also-later", &g1, false, at(60)).unwrap();
        let (entries, problems) = list(&store).unwrap();
        assert!(problems.is_empty(), "{problems:?}");
        let names: Vec<&str> = entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["earlier", "also-later", "later"]);
        assert_eq!(entries[0].saved, "2026-12-11T14:40:00.000Z");
        let out = tmp.path().join("loaded.json");
        load(&store, "later", &out).unwrap();
        let back = Geometry::read(File::open(&out).unwrap()).unwrap();
        assert_eq!(back.vertices[1][2], 0.2);
    }

    #[test]
    fn refuses_to_overwrite_unless_asked() {
        let tmp = tempfile::tempdir().unwrap();
        let g = geometry_file(tmp.path(), 0.1);
        save(tmp.path(), "a", &g, false, at(0)).unwrap();
        let e = save(tmp.path(), "a", &g, false, at(1)).unwrap_err();
        assert!(e.to_string().contains("already exists"), "{e}");
        save(tmp.path(), "a", &g, true, at(2)).unwrap();
        let (entries, _) = list(tmp.path()).unwrap();
        assert_eq!(entries.len(), 1);
        assert_eq!(entries[0].time, at(2));
    }

    #[test]
    fn bad_names_and_files_are_reported() {
        let tmp = tempfile::tempdir().unwrap();
        let g = geometry_file(tmp.path(), 0.1);
        for bad in ["../escape", "a/b", ""] {
            assert!(save(tmp.path(), bad, &g, false, at(0)).is_err(), "{bad:?}");
        }
        assert!(
            !tmp.path()
                .parent()
                .unwrap()
                .join("escape.snapshot.json")
                .exists()
        );
        let e = load(tmp.path(), "missing", &tmp.path().join("o.json")).unwrap_err();
        assert!(e.to_string().contains("no snapshot \"missing\""), "{e}");
        // A corrupt file is listed as a problem, the good ones still listed.
        save(tmp.path(), "good", &g, false, at(0)).unwrap();
        fs::write(tmp.path().join("broken.snapshot.json"), b"{\"format\":").unwrap();
        let (entries, problems) = list(tmp.path()).unwrap();
        assert_eq!(entries.len(), 1);
        assert_eq!(problems.len(), 1);
        assert!(problems[0].contains("broken.snapshot.json"), "{problems:?}");
        // Its cause once, not the library error's text and then its source's again.
        let cause = "EOF while parsing";
        assert_eq!(problems[0].matches(cause).count(), 1, "{problems:?}");
        // A renamed file does not pass for another snapshot.
        fs::copy(
            tmp.path().join("good.snapshot.json"),
            tmp.path().join("other.snapshot.json"),
        )
        .unwrap();
        let e = load(tmp.path(), "other", &tmp.path().join("o.json")).unwrap_err();
        assert!(e.to_string().contains("holds name \"good\""), "{e}");
        // An empty or absent store lists nothing.
        assert!(list(&tmp.path().join("none")).unwrap().0.is_empty());
    }
}
