//! The export formats read back by independent readers that users' tools are built on: the
//! Khronos glTF validator, OpenCASCADE (IGES), trimesh (OBJ) and numpy-stl (STL).
//!
//! The readers are installed by `tests/validators/install.sh` into
//! `/var/cache/meshtwin/validators` (or `$MESHTWIN_VALIDATORS`). Without them a test prints a
//! note and passes only outside CI: with `CI=true` a missing reader is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

use meshtwin::export::{IgesOptions, write_glb, write_iges, write_obj, write_stl};
use meshtwin::surface::NetSurface;
use serde_json::{Value, json};

mod export_common;
use export_common::built;

/// Where install.sh puts the readers.
fn validators_dir() -> PathBuf {
    std::env::var_os("MESHTWIN_VALIDATORS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/var/cache/meshtwin/validators"))
}

fn scripts_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("validators")
}

/// The tool at `path`, or `None` (after a note) when it is missing outside CI. In CI a
/// missing tool fails the test.
fn tool(path: PathBuf, what: &str) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    let note = format!(
        "{what} not found at {}: run tests/validators/install.sh",
        path.display()
    );
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{note} (CI=true: a missing validator is a failure)");
    }
    eprintln!("note: skipping, {note}");
    None
}

fn python() -> Option<PathBuf> {
    tool(
        validators_dir().join("venv/bin/python"),
        "the validators' Python venv",
    )
}

/// Runs a command and parses the JSON report it prints on stdout.
fn run_json(cmd: &mut Command) -> Value {
    let out = cmd.output().expect("validator starts");
    assert!(
        out.status.success(),
        "validator failed: {:?}\nstdout: {}\nstderr: {}",
        cmd,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "validator printed no JSON report ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

#[test]
fn export_glb_passes_the_khronos_validator() {
    let Some(module) = tool(
        validators_dir().join("npm/node_modules/gltf-validator"),
        "npm gltf-validator",
    ) else {
        return;
    };
    let (s, _, mesh) = built();
    let dir = tempfile::tempdir().unwrap();
    for (name, with_mesh) in [("net.glb", true), ("members.glb", false)] {
        let path = dir.path().join(name);
        let mut out = Vec::new();
        write_glb(&mut out, &s.members, with_mesh.then_some(&mesh)).unwrap();
        std::fs::write(&path, &out).unwrap();
        let report = run_json(
            Command::new("node")
                .arg(scripts_dir().join("gltf_validate.cjs"))
                .arg(&module)
                .arg(&path),
        );
        let issues = &report["issues"];
        println!("{name}: {}", report["summary"]);
        assert_eq!(issues["numErrors"], 0, "{name}: {report:#}");
        assert_eq!(issues["numWarnings"], 0, "{name}: {report:#}");
        let info = &report["info"];
        let expected_triangles = if with_mesh { mesh.triangles.len() } else { 0 };
        assert_eq!(info["totalTriangleCount"], expected_triangles, "{report:#}");
        let member_points: usize = s.members.iter().map(Vec::len).sum();
        let expected_vertices = member_points + if with_mesh { mesh.positions.len() } else { 0 };
        assert_eq!(info["totalVertexCount"], expected_vertices, "{report:#}");
        assert_eq!(
            info["drawCallCount"],
            1 + usize::from(with_mesh),
            "{report:#}"
        );
    }
}

#[test]
fn export_iges_reread_by_opencascade_matches_our_surface() {
    let Some(python) = python() else { return };
    let (s, surface, _) = built();
    let curves = surface.member_bsplines();
    let patches = surface.patch_bsplines().unwrap();
    // The export's own choice: the sample net's exact surface is within the size budget.
    let NetSurface::Built { grid, surface: net } = surface.net_bspline().unwrap() else {
        panic!("the sample net's whole-net surface is left out");
    };
    let dir = tempfile::tempdir().unwrap();
    let iges = dir.path().join("net.igs");
    let mut out = Vec::new();
    write_iges(
        &mut out,
        &curves,
        &patches,
        Some(&net),
        &IgesOptions::default(),
    )
    .unwrap();
    std::fs::write(&iges, &out).unwrap();

    // Our Coons patches and member splines sampled on a grid, in metres.
    let n = 7;
    let uv: Vec<[f64; 2]> = (0..n * n)
        .map(|k| {
            [
                (k % n) as f64 / (n - 1) as f64,
                (k / n) as f64 / (n - 1) as f64,
            ]
        })
        .collect();
    let mut surfaces: Vec<Value> = surface
        .patches
        .iter()
        .map(|p| {
            let xyz: Vec<[f64; 3]> = uv.iter().map(|uv| p.eval(uv[0], uv[1])).collect();
            json!({"uv": uv, "xyz": xyz})
        })
        .collect();
    // The whole-net surface, sampled more densely, against the patch of the cell hit.
    let m = 31;
    let net_uv: Vec<[f64; 2]> = (0..m * m)
        .map(|k| {
            [
                (k % m) as f64 / (m - 1) as f64,
                (k / m) as f64 / (m - 1) as f64,
            ]
        })
        .collect();
    let net_xyz: Vec<[f64; 3]> = net_uv
        .iter()
        .map(|uv| {
            let (f, u, v) = grid
                .face_at(uv[0] * grid.width as f64, uv[1] * grid.height as f64)
                .expect("a filled grid");
            surface.patches[f].eval(u, v)
        })
        .collect();
    surfaces.push(json!({"uv": net_uv, "xyz": net_xyz}));
    let ts: Vec<f64> = (0..=20).map(|k| k as f64 / 20.0).collect();
    let members: Vec<Value> = surface
        .curves
        .iter()
        .map(|c| {
            let xyz: Vec<[f64; 3]> = ts.iter().map(|&t| c.eval(t)).collect();
            json!({"t": ts, "xyz": xyz})
        })
        .collect();
    let samples = dir.path().join("samples.json");
    std::fs::write(
        &samples,
        json!({"surfaces": surfaces, "curves": members}).to_string(),
    )
    .unwrap();
    let report = run_json(
        Command::new(python)
            .arg(scripts_dir().join("occt_iges.py"))
            .arg(&iges)
            .arg(&samples),
    );
    println!("OpenCASCADE re-read: {report}");
    // One face per patch, one for the whole net.
    assert_eq!(report["faces"], s.faces.len() + 1, "{report:#}");
    assert_eq!(report["edges"], s.members.len(), "{report:#}");
    assert_eq!(report["bspline_surfaces"], s.faces.len() + 1, "{report:#}");
    // OpenCASCADE works in millimetres: coordinates 1000 times ours mean it read the unit
    // flag as metres.
    assert_eq!(report["unit_scale_to_mm"], 1000.0, "{report:#}");
    let surface_error = report["max_surface_error_mm"].as_f64().unwrap();
    let curve_error = report["max_curve_error_mm"].as_f64().unwrap();
    assert!(
        surface_error < 0.1,
        "surface resampled {surface_error} mm off"
    );
    assert!(curve_error < 0.1, "member resampled {curve_error} mm off");
}

#[test]
fn export_obj_and_stl_reread_by_trimesh_and_numpy_stl() {
    let Some(python) = python() else { return };
    let (s, _, mesh) = built();
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("net.obj");
    let stl = dir.path().join("net.stl");
    let mut out = Vec::new();
    write_obj(&mut out, &s.members, Some(&mesh)).unwrap();
    std::fs::write(&obj, &out).unwrap();
    let mut out = Vec::new();
    write_stl(&mut out, &mesh).unwrap();
    std::fs::write(&stl, &out).unwrap();
    let expected = dir.path().join("expected.json");
    std::fs::write(
        &expected,
        json!({
            "positions": mesh.positions,
            "normals": mesh.normals,
            "triangles": mesh.triangles,
            "member_points": s.members.iter().map(Vec::len).sum::<usize>(),
        })
        .to_string(),
    )
    .unwrap();
    let report = run_json(
        Command::new(python)
            .arg(scripts_dir().join("mesh_read.py"))
            .arg(&obj)
            .arg(&stl)
            .arg(&expected),
    );
    println!("trimesh / numpy-stl re-read: {report}");
    assert_eq!(report["obj_faces"], mesh.triangles.len(), "{report:#}");
    assert_eq!(report["stl_faces"], mesh.triangles.len(), "{report:#}");
    // OBJ carries f64 text: exact; STL f32: half an ulp at about 1 m.
    assert!(report["obj_max_position_error"].as_f64().unwrap() < 1e-12);
    assert!(report["obj_max_normal_error"].as_f64().unwrap() < 1e-12);
    assert!(report["stl_max_position_error"].as_f64().unwrap() < 1e-7);
    // Facet normals agree with the vertex order (a right-handed triangle).
    assert!(report["stl_min_normal_agreement"].as_f64().unwrap() > 0.999);
    assert_eq!(report["obj_lines"], s.members.len(), "{report:#}");
}
