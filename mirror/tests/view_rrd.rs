//! The Rerun view writes a recording the 0.36 viewer reads.
#![cfg(feature = "rerun")]

use std::path::PathBuf;
use std::process::Command;

use meshtwin::generate::wall;
use meshtwin::{Options, Reconstructor};
use meshtwin_mirror::studio::{FrameSource, Sculptor, View};
use meshtwin_mirror::view::{EntityView, Sink, Viewer};

/// The `rerun` binary of rerun-sdk 0.36.3, if one is installed: `MESHTWIN_RERUN` names it,
/// else the one `tests/validators/install.sh` installs, else `rerun` on the PATH.
fn rerun_binary() -> Option<PathBuf> {
    let installed = PathBuf::from(
        std::env::var("MESHTWIN_VALIDATORS")
            .unwrap_or_else(|_| "/var/cache/meshtwin/validators".to_string()),
    )
    .join("rerun/bin/rerun");
    let candidate = std::env::var_os("MESHTWIN_RERUN")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            if installed.exists() {
                installed
            } else {
                PathBuf::from("rerun")
            }
        });
    let out = Command::new(&candidate).arg("--version").output().ok()?;
    let version = String::from_utf8_lossy(&out.stdout).to_string();
    (out.status.success() && version.contains("0.36.")).then_some(candidate)
}

#[test]
fn a_small_recording_is_written_and_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wall.rrd");
    let mut source = Sculptor::new(wall(), 3, 10.0, 0.1).unwrap();
    let mut rec = Reconstructor::new(wall());
    {
        let viewer = Viewer::open("test", &Sink::File(path.clone())).unwrap();
        let mut view = EntityView::new(viewer, "studio-b/wall");
        while let Some(f) = source.next_frame().unwrap() {
            let g = rec.solve(&f, &Options::default()).unwrap();
            view.show(source.scene(), f.seq.unwrap(), f.t, &g).unwrap();
        }
        view.flush().unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();
    // Three frames of 54 member polylines, vertices and a surface mesh.
    assert!(bytes.len() > 10_000, "{} bytes", bytes.len());
    assert_eq!(&bytes[..4], b"RRF2", "not an .rrd file");
    match rerun_binary() {
        Some(bin) => {
            let out = Command::new(bin)
                .args(["rrd", "verify"])
                .arg(&path)
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "rerun rrd verify: {}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        None => eprintln!("no rerun 0.36 binary: `rerun rrd verify` skipped"),
    }
}

#[test]
fn an_unwritable_recording_is_a_clear_error() {
    let err = Viewer::open("test", &Sink::File("/nonexistent-dir/x/wall.rrd".into()))
        .err()
        .expect("cannot record there");
    assert!(
        err.to_string().contains("/nonexistent-dir/x/wall.rrd"),
        "{err}"
    );
}
