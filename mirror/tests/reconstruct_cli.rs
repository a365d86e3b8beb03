//! `meshtwin reconstruct` end to end: a worked example, and every kind of bad input refused
//! with a message naming the file and element, and no output file left behind.

use std::path::{Path, PathBuf};
use std::process::Command;

fn meshtwin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshtwin"))
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes")
}

/// `meshtwin reconstruct` of the shipped wall example with extra arguments; must succeed.
fn reconstruct_wall(extra: &[&str]) -> meshtwin::Geometry {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("wall.geometry.json");
    let o = meshtwin()
        .arg("reconstruct")
        .args(extra)
        .arg("--scene")
        .arg(scenes().join("wall.scene.json"))
        .arg("--frame")
        .arg(scenes().join("wall-bulge.frame.json"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    meshtwin::Geometry::read(std::fs::File::open(&out).unwrap()).unwrap()
}

#[test]
fn reconstructs_the_shipped_wall_example() {
    let g = reconstruct_wall(&[]);
    assert!(g.converged);
    assert_eq!(g.members.len(), 54);
    assert!(g.residuals.max_length_error < 1e-5);
    // The bulge came out of the wall, toward the outer side.
    let reach = g.vertices.iter().map(|v| v[2]).fold(f64::MIN, f64::max);
    assert!(reach > 0.05, "largest offset {reach}");
}

#[test]
fn the_softest_mode_is_written_only_when_asked_for() {
    let plain = reconstruct_wall(&[]);
    assert!(plain.residuals.softest_mode.is_none());
    let asked = reconstruct_wall(&["--softest-mode"]);
    let mode = asked.residuals.softest_mode.expect("asked for");
    // The wall is anchored on three sides: its readings see its softest motion at first
    // order, their quantisation moves the answer along it by less than 10 cm, so it is not
    // warned of; and the answer is the same as without the report.
    let mm = mode.undetermined_mm.expect("a reading changes");
    assert!(mm > 0.0 && mm.is_finite(), "{mm}");
    let q = mode.quantisation_mm.expect("computed");
    assert!(
        q > 0.0 && q < meshtwin::geometry::SoftMode::WARN_MM,
        "{mode:?}"
    );
    assert!(!mode.is_undetermined());
    assert!(!asked.warnings.iter().any(|w| w.contains("undetermined")));
    assert_eq!(mode.vertex_motion.len(), asked.vertices.len());
    assert_eq!(asked.vertices, plain.vertices);
}

#[test]
fn frozen_frames_reconstruct_the_wall_example_to_the_same_shape() {
    let linked = reconstruct_wall(&["--frames", "linked"]);
    let frozen = reconstruct_wall(&["--frames", "frozen"]);
    assert!(linked.converged && frozen.converged);
    let apart = linked
        .vertices
        .iter()
        .zip(&frozen.vertices)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(apart < 1e-3, "linked and frozen {apart} m apart");
    // A value the option does not have is refused, naming it.
    let o = meshtwin()
        .args([
            "reconstruct",
            "--frames",
            "loose",
            "--scene",
            "s",
            "--frame",
            "f",
        ])
        .args(["--out", "g"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--frames"));
}

/// Runs reconstruct with the given scene and frame texts; returns (success, stderr, whether an
/// output file exists).
fn run(scene: &str, frame: &str) -> (bool, String, bool) {
    let dir = tempfile::tempdir().unwrap();
    let (s, f, out) = (
        dir.path().join("s.json"),
        dir.path().join("f.json"),
        dir.path().join("g.json"),
    );
    std::fs::write(&s, scene).unwrap();
    std::fs::write(&f, frame).unwrap();
    let o = meshtwin()
        .args(["reconstruct", "--scene"])
        .arg(&s)
        .arg("--frame")
        .arg(&f)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let leftovers = std::fs::read_dir(dir.path()).unwrap().count() > 2;
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        out.exists() || leftovers,
    )
}

const SCENE: &str = r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[0.3,0,0],[0.3,0.3,0],[0,0.3,0]],"faces":[[0,1,2,3]],"anchors":[0,1]}"#;
const FRAME: &str = r#"{"format":"meshtwin/frame@1","edges":[{"length":0.3},{"length":0.3},{"length":0.3},{"length":0.3}]}"#;

#[test]
fn good_input_works() {
    let (ok, err, out) = run(SCENE, FRAME);
    assert!(ok && out, "{err}");
}

#[test]
fn bad_input_is_refused_clearly_and_leaves_nothing() {
    let cases: Vec<(&str, String, String, &str)> = vec![
        ("empty scene", String::new(), FRAME.into(), "scene file"),
        ("truncated scene", SCENE[..40].into(), FRAME.into(), "EOF"),
        (
            "wrong tag",
            SCENE.replace("scene@1", "scene@9"),
            FRAME.into(),
            "meshtwin/scene@9",
        ),
        (
            "index out of range",
            SCENE.replace("[0,1,2,3]", "[0,1,2,7]"),
            FRAME.into(),
            "face 0: vertex index 7",
        ),
        (
            "NaN coordinate",
            SCENE.replace("[0.3,0,0]", "[NaN,0,0]"),
            FRAME.into(),
            "scene file",
        ),
        (
            "non-manifold",
            SCENE.replace("\"faces\":[[0,1,2,3]]", "\"faces\":[[0,1,2,3],[0,1,2,3]]"),
            FRAME.into(),
            "non-manifold",
        ),
        ("empty frame", SCENE.into(), String::new(), "frame file"),
        (
            "frame tag",
            SCENE.into(),
            FRAME.replace("frame@1", "frame@2"),
            "meshtwin/frame@2",
        ),
        (
            "count mismatch",
            SCENE.into(),
            FRAME.replace(",{\"length\":0.3}]", "]"),
            "has 3 edge entries",
        ),
        (
            "negative length",
            SCENE.into(),
            FRAME.replacen("0.3", "-0.3", 1),
            "frame edge 0",
        ),
        (
            "absurd length",
            SCENE.into(),
            FRAME.replacen("0.3", "30", 1),
            "frame edge 0",
        ),
        (
            "NaN length",
            SCENE.into(),
            FRAME.replacen("0.3", "NaN", 1),
            "frame file",
        ),
    ];
    for (name, scene, frame, needle) in cases {
        let (ok, err, out) = run(&scene, &frame);
        assert!(!ok, "{name}: accepted");
        assert!(err.contains(needle), "{name}: {err}");
        assert!(!out, "{name}: left an output file");
    }
}

/// A 2 x 2 quad grid, 300 units apart: millimetres when read as metres are not.
const OBJ_MM: &str = "v 0 0 0\nv 300 0 0\nv 600 0 0\nv 0 0 300\nv 300 0 300\nv 600 0 300\n\
v 0 0 600\nv 300 0 600\nv 600 0 600\nf 1 2 5 4\nf 2 3 6 5\nf 4 5 8 7\nf 5 6 9 8\n";

/// Runs `meshtwin generate obj` on `obj` with extra arguments: (success, stderr, the scene).
fn generate_obj(obj: &str, extra: &[&str]) -> (bool, String, Option<meshtwin::Scene>) {
    let dir = tempfile::tempdir().unwrap();
    let (file, out) = (dir.path().join("m.obj"), dir.path().join("s.json"));
    std::fs::write(&file, obj).unwrap();
    let o = meshtwin()
        .args(["generate", "obj"])
        .arg(&file)
        .args(extra)
        .arg("--out")
        .arg(&out)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let scene = std::fs::File::open(&out)
        .ok()
        .map(|f| meshtwin::Scene::read(f).unwrap());
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        scene,
    )
}

/// Meshes T-Modules cannot build are generated, with a warning naming what is wrong; a clean
/// mesh gets none.
#[test]
fn an_obj_that_t_modules_cannot_build_is_warned_of() {
    let scaled = ["--anchors", "0,1,2", "--scale", "0.001"];
    let (ok, err, _) = generate_obj(OBJ_MM, &scaled);
    assert!(ok && !err.contains("WARN"), "{err}");
    // A bowtie face, and no anchors.
    let bowtie = "v 0 0 0\nv 0.3 0 0\nv 0 0.3 0\nv 0.3 0.3 0\nf 1 2 3 4\n";
    let (ok, err, scene) = generate_obj(bowtie, &[]);
    assert!(ok && scene.is_some(), "{err}");
    assert!(
        err.contains("1 face crosses itself in its own plane (face 0)")
            && err.contains("the scene has no anchors"),
        "{err}"
    );
    // Two quads sharing an edge by position only.
    let two = "v 0 0 0\nv 0.3 0 0\nv 0.3 0.3 0\nv 0 0.3 0\nv 0.3 0 0\nv 0.6 0 0\nv 0.6 0.3 0\nv 0.3 0.3 0\n\
               f 1 2 3 4\nf 5 6 7 8\n";
    let (ok, err, _) = generate_obj(two, &["--anchors", "0,3"]);
    assert!(ok, "{err}");
    assert!(
        err.contains("2 vertex pairs are closer than 1 mm")
            && err.contains("(the part of vertex 4: 4 vertices)"),
        "{err}"
    );
}

#[test]
fn an_obj_in_millimetres_is_warned_of_and_scaled_on_request() {
    let (ok, err, scene) = generate_obj(OBJ_MM, &["--anchors", "0,1,2"]);
    assert!(ok, "{err}");
    assert!(
        err.contains("12 of 12 modules are 300.000 m") && err.contains("--scale"),
        "{err}"
    );
    assert_eq!(scene.unwrap().vertices[8], [600.0, 0.0, 600.0]);
    let (ok, err, scene) = generate_obj(OBJ_MM, &["--anchors", "0,1,2", "--scale", "0.001"]);
    assert!(ok, "{err}");
    assert!(!err.contains("outside"), "{err}");
    let scene = scene.unwrap();
    assert!(scene.edges_outside_module_range().is_empty());
    assert!((scene.vertices[8][0] - 0.6).abs() < 1e-12);
    assert_eq!(scene.anchors, vec![0, 1, 2]);
    // Spaces around the indices, as a shell user types them, are allowed; a non-index is
    // named.
    let spaced = generate_obj(OBJ_MM, &["--anchors= 0, 1 ,2", "--scale", "0.001"]);
    assert_eq!(
        spaced.2.map(|s| s.anchors),
        Some(vec![0, 1, 2]),
        "{}",
        spaced.1
    );
    let (ok, err, _) = generate_obj(OBJ_MM, &["--anchors=0,x"]);
    assert!(!ok && err.contains("\"x\" is not a vertex index"), "{err}");
    for bad in ["0", "-0.001", "nan"] {
        let (ok, err, scene) = generate_obj(OBJ_MM, &[&format!("--scale={bad}")]);
        assert!(
            !ok && err.contains("--scale") && scene.is_none(),
            "{bad}: {err}"
        );
    }
}

#[test]
fn an_output_that_names_an_input_is_refused_and_the_input_kept() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("wall.scene.json");
    std::fs::copy(scenes().join("wall.scene.json"), &scene).unwrap();
    let before = std::fs::read(&scene).unwrap();
    // The scene named as the output by another spelling.
    let o = meshtwin()
        .arg("reconstruct")
        .arg("--scene")
        .arg(&scene)
        .arg("--frame")
        .arg(scenes().join("wall-bulge.frame.json"))
        .arg("--out")
        .arg(dir.path().join(".").join("wall.scene.json"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read(&scene).unwrap(), before);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn a_reader_that_closes_the_pipe_ends_the_command_quietly() {
    use std::process::Stdio;
    // `generate` writes a scene of some 100 kB to standard output; the reader closes its end
    // before reading anything, as `| head -c 0` would.
    let mut child = meshtwin()
        .args(["generate", "grid", "--rows", "40", "--cols", "40"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("Error"), "{stderr}");
    // A full disk is still an error, named.
    let full = meshtwin()
        .args(["generate", "grid", "--rows", "40", "--cols", "40"])
        .stdout(std::fs::File::create("/dev/full").unwrap())
        .output()
        .unwrap();
    assert!(!full.status.success());
    assert!(
        String::from_utf8_lossy(&full.stderr).contains("No space left"),
        "{}",
        String::from_utf8_lossy(&full.stderr)
    );
}
