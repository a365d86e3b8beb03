//! `meshtwin measure` end to end: a shape of the scene measured to a frame the reader accepts,
//! and geometries the scene's modules cannot take (or that are not of the scene) refused with
//! a message naming the file, the member or vertex and the numbers, and no frame written; and
//! `meshtwin inverse` refusing a binary STL whose size is not its header's.

use std::path::{Path, PathBuf};
use std::process::Command;

use meshtwin::generate::{Grid, Sides};
use meshtwin::measure::displaced;
use meshtwin::{Frame, Geometry, Scene};

fn meshtwin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshtwin"))
}

fn wall_scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/wall.scene.json")
}

fn wall() -> Scene {
    Scene::read(std::fs::File::open(wall_scene_path()).unwrap()).unwrap()
}

/// Runs `meshtwin measure` on `scene` and `geometry`: success, stderr, and the frame written.
fn measure(scene: &Path, geometry: &Geometry) -> (bool, String, Option<Frame>) {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("shape.geometry.json");
    geometry.write(std::fs::File::create(&g).unwrap()).unwrap();
    let out = dir.path().join("shape.frame.json");
    let o = meshtwin()
        .arg("measure")
        .arg("--scene")
        .arg(scene)
        .arg("--geometry")
        .arg(&g)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let frame = out
        .exists()
        .then(|| Frame::read(std::fs::File::open(&out).unwrap()).unwrap());
    let leftovers = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(
        leftovers,
        1 + usize::from(frame.is_some()),
        "a temporary file was left"
    );
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        frame,
    )
}

fn refused(scene: &Path, geometry: &Geometry, needles: &[&str]) {
    let (ok, err, frame) = measure(scene, geometry);
    assert!(!ok && frame.is_none(), "measured: {err}");
    assert!(err.contains("shape.geometry.json"), "{err}");
    for n in needles {
        assert!(err.contains(n), "{n:?} not in: {err}");
    }
}

fn scaled(g: &Geometry, k: f64) -> Geometry {
    let mut g = g.clone();
    let f = |q: &mut [f64; 3]| *q = q.map(|c| k * c);
    g.vertices.iter_mut().for_each(f);
    g.members.iter_mut().flatten().for_each(f);
    g
}

#[test]
fn a_shape_of_the_scene_measures_to_a_frame_reconstruct_reads() {
    let scene = wall();
    let shape = displaced(&scene, |[x, _, _]| 0.05 * (x * 2.0).sin()).unwrap();
    let (ok, err, frame) = measure(&wall_scene_path(), &shape);
    assert!(ok, "{err}");
    frame.expect("written").check(&scene).unwrap();
}

#[test]
fn shapes_the_modules_cannot_take_are_refused() {
    let scene = wall();
    let flat = displaced(&scene, |_| 0.0).unwrap();
    let path = wall_scene_path();
    // Members eight times as long as the wall's: beyond what any frame may hold.
    refused(
        &path,
        &scaled(&flat, 8.0),
        &[
            "geometry member 0: it measures to readings no frame may hold: outer band extension",
            "is impossible (travel is 0 to 0.17 m; a frame may hold -0.17 to 0.34 m, each side's free span staying longer than zero)",
            "its free spans are",
        ],
    );
    // Every point at the origin: zero spans.
    refused(
        &path,
        &scaled(&flat, 0.0),
        &["geometry member 0: its side-a free span is 0 m long"],
    );
}

#[test]
fn geometries_not_of_the_scene_are_refused() {
    let scene = wall();
    let flat = displaced(&scene, |_| 0.0).unwrap();
    let path = wall_scene_path();
    let v = scene.topology().edges()[0].vertices[0];
    let mut far = flat.clone();
    far.vertices[v] = [1e200, 0.0, 0.0];
    refused(
        &path,
        &far,
        &[&format!(
            "geometry vertex {v}: coordinate 1e200 is not a finite number within 10000 m"
        )],
    );
    let mut moved = flat.clone();
    moved.vertices[v][2] += 0.02;
    refused(
        &path,
        &moved,
        &[
            "geometry member 0: its first point",
            &format!("is 0.0200 m from the centre of vertex {v}"),
        ],
    );
    // Another scene with the same counts: a 2 x 3 grid's against a 3 x 2 grid.
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("other.scene.json");
    let (a, b) = (
        Grid::new(2, 3, 0.3, Sides::WALL).build().unwrap(),
        Grid::new(3, 2, 0.3, Sides::WALL).build().unwrap(),
    );
    assert_eq!(
        (a.vertices.len(), a.edge_count()),
        (b.vertices.len(), b.edge_count())
    );
    a.write(std::fs::File::create(&other).unwrap()).unwrap();
    refused(
        &other,
        &displaced(&b, |_| 0.0).unwrap(),
        &["from the centre of vertex", "a geometry of another scene"],
    );
}

/// A binary STL of three triangles whose header counts `count`.
fn binary_stl(count: u32) -> Vec<u8> {
    let mut b = b"solid (a binary header may start so)".to_vec();
    b.resize(80, b' ');
    b.extend_from_slice(&count.to_le_bytes());
    for t in [
        [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
        [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
    ] {
        b.extend_from_slice(&[0u8; 12]);
        for c in t.iter().flatten() {
            b.extend_from_slice(&c.to_le_bytes());
        }
        b.extend_from_slice(&[0u8; 2]);
    }
    b
}

#[test]
fn inverse_refuses_a_binary_stl_whose_size_is_not_its_count() {
    for (count, needle) in [
        (
            1000,
            "binary STL: the header counts 1000 triangles (50 084 bytes) but the file has 234 bytes",
        ),
        (
            2,
            "binary STL: the header counts 2 triangles (184 bytes) but the file has 234 bytes (the size of 3 triangles)",
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("target.stl");
        std::fs::write(&target, binary_stl(count)).unwrap();
        let (out, geometry) = (dir.path().join("f.json"), dir.path().join("g.json"));
        let o = meshtwin()
            .arg("inverse")
            .arg("--scene")
            .arg(wall_scene_path())
            .arg("--target")
            .arg(&target)
            .arg("--out")
            .arg(&out)
            .arg("--geometry")
            .arg(&geometry)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{count}: {err}");
        assert!(err.contains("target.stl") && err.contains(needle), "{err}");
        assert!(!out.exists() && !geometry.exists());
    }
}
