//! `meshtwin simulate`, `bridge` and `replay` end to end: the real bridge reads the simulated
//! wall through its pseudo-terminal, records frames, and the recording plays back and
//! reconstructs.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

fn meshtwin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_meshtwin"))
}

/// The frames `meshtwin replay --fast` prints from a recording, one JSON line each.
fn replay_lines(record: &Path) -> Vec<String> {
    let replay = meshtwin()
        .arg("replay")
        .arg("--fast")
        .arg(record)
        .output()
        .unwrap();
    assert!(replay.status.success());
    String::from_utf8(replay.stdout)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// `meshtwin simulate` of a scene for two minutes, and the pseudo-terminal it prints first.
fn simulate(scene: &Path) -> (std::process::Child, String) {
    let mut sim = meshtwin()
        .args(["simulate", "--seconds", "120", "--scene"])
        .arg(scene)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let port = first.trim().to_string();
    assert!(
        port.starts_with("/dev/"),
        "first line is not a device path: {first:?}"
    );
    (sim, port)
}

#[test]
fn bridge_reads_the_simulated_wall_through_its_pseudo_terminal() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/wall.scene.json");
    let (mut sim, port) = simulate(&scene);

    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("wall.frames");
    let out = meshtwin()
        .args(["bridge", "--port", &port, "--frames", "10", "--scene"])
        .arg(&scene)
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let status = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{status}");
    assert!(status.contains("54 modules enumerated"), "{status}");
    assert!(!status.contains("mismatch"), "{status}");

    let lines = replay_lines(&record);
    assert_eq!(lines.len(), 10);
    let last = meshtwin::Frame::read(lines[9].as_bytes()).unwrap();
    assert_eq!(last.seq, Some(9));
    assert!(
        last.edges.iter().all(|e| e.is_some()),
        "a reading is missing: {last:?}"
    );

    // A recorded frame reconstructs.
    let frame = dir.path().join("last.frame.json");
    std::fs::write(&frame, &lines[9]).unwrap();
    let geometry = dir.path().join("last.geometry.json");
    let r = meshtwin()
        .arg("reconstruct")
        .arg("--scene")
        .arg(&scene)
        .arg("--frame")
        .arg(&frame)
        .arg("--out")
        .arg(&geometry)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// The count after `label` in the bridge's last line (`done: frames 10, missing 0, ...`).
fn count(status: &str, label: &str) -> u64 {
    let done = status
        .lines()
        .rev()
        .find(|l| l.starts_with("done: "))
        .unwrap_or_else(|| panic!("no final line in {status}"));
    let at = done
        .find(&format!("{label} "))
        .unwrap_or_else(|| panic!("no {label:?} in {done:?}"));
    done[at + label.len() + 1..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count after {label:?} in {done:?}"))
}

#[test]
fn bridge_detects_and_rides_out_faults_injected_by_simulate() {
    let scene_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/wall.scene.json");
    let scene = meshtwin::Scene::read(std::fs::File::open(&scene_path).unwrap()).unwrap();
    // Two plugged ports of one module that is not the relay, and another module to unplug.
    let mesh = meshtwin_bridge::mesh_of_scene(scene.topology(), 0);
    let victim = (1..mesh.modules.len())
        .find(|&i| mesh.degree(i) >= 2)
        .unwrap();
    let ports: Vec<usize> = (0..4)
        .filter(|&p| mesh.modules[victim].ports[p].is_some())
        .collect();
    let unplugged = (victim + 10) % mesh.modules.len();
    let swap = format!("{victim}:{},{victim}:{}@3.5", ports[0], ports[1]);
    let unplug = format!("{unplugged}@1..1.6");
    // The relay resets as a real one does: it leaves USB and comes back as a new pty behind
    // the device path 0.3 s later.
    let dir = tempfile::tempdir().unwrap();
    let device = dir.path().join("usb-meshtwin-relay");
    let mut sim = meshtwin()
        .args(["simulate", "--seconds", "120", "--scene"])
        .arg(&scene_path)
        .args([
            "--crc-error-rate",
            "0.00001",
            "--usb-crc-error-rate",
            "0.00005",
        ])
        .args([
            "--unplug",
            &unplug,
            "--relay-reenumerate-at",
            "2.2:0.3",
            "--swap-cable",
            &swap,
            "--device",
        ])
        .arg(&device)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let port = first.trim().to_string();
    assert_eq!(Path::new(&port), device, "{first:?}");

    let record = dir.path().join("faults.frames");
    let frames = 480;
    let out = meshtwin()
        .args([
            "bridge",
            "--port",
            &port,
            "--check-interval",
            "0.4",
            "--scene",
        ])
        .arg(&scene_path)
        .args(["--frames", &frames.to_string(), "--record"])
        .arg(&record)
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let status = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{status}");
    // Matched by cabling at the start, exactly.
    assert!(status.contains("matched by cabling: "), "{status}");
    let before_faults = status.split("warning:").next().unwrap();
    assert!(!before_faults.contains("mismatch"), "{status}");
    // Every frame came, the USB corruption was counted, the reset seen once.
    assert_eq!(count(&status, "frames"), frames, "{status}");
    assert!(count(&status, "CRC/format errors") > 0, "{status}");
    assert_eq!(count(&status, "relay resets"), 1, "{status}");
    assert!(status.contains("restarted (uptime"), "{status}");
    // Its device vanished and was opened again by the same bridge.
    assert_eq!(count(&status, "port losses"), 1, "{status}");
    assert_eq!(count(&status, "reopens"), 1, "{status}");
    assert!(status.contains("port open again after"), "{status}");
    // The unplug, its return and the swap: cabling changes taken into the map, and the
    // swapped plugs named.
    assert!(count(&status, "topology changes") >= 1, "{status}");
    assert!(status.contains("wrong cabling at module"), "{status}");
    assert!(count(&status, "missing") > 0, "{status}");
    // The recording holds every frame, and frames are complete again at the end.
    let lines = replay_lines(&record);
    assert_eq!(lines.len() as u64, frames);
    let complete = lines[lines.len() - 20..]
        .iter()
        .filter(|l| {
            meshtwin::Frame::read(l.as_bytes())
                .unwrap()
                .edges
                .iter()
                .all(|e| e.is_some())
        })
        .count();
    assert!(complete > 0, "no complete frame among the last 20");
}

#[test]
fn discover_writes_the_simulated_walls_scene_and_the_bridge_reads_frames_for_it() {
    let scene_path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/wall.scene.json");
    let scene = meshtwin::Scene::read(std::fs::File::open(&scene_path).unwrap()).unwrap();
    let (mut sim, port) = simulate(&scene_path);
    // The anchors as a person names them: a module's ID and the end at the anchor (the
    // simulated module of edge e has ID module_id(e), installed along its edge).
    let edges = scene.topology().edges();
    let mut anchor_args = Vec::new();
    for &v in &scene.anchors {
        if let Some(&e) = scene.topology().vertex_edges(v).first() {
            let end = if edges[e].vertices[0] == v { "a" } else { "b" };
            anchor_args.push("--anchor".to_string());
            anchor_args.push(format!(
                "{:#x}:{end}",
                meshtwin_meshsim::topology::module_id(e)
            ));
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let found = dir.path().join("found.scene.json");
    let ids = dir.path().join("found.ids.json");
    let out = meshtwin()
        .args(["discover", "--port", &port])
        .args(&anchor_args)
        .arg("--scene")
        .arg(&found)
        .arg("--ids")
        .arg(&ids)
        .output()
        .unwrap();
    let status = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{status}");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("discovered 54 modules, 42 vertices, 30 faces, 18 anchors"),
        "{said}\n{status}"
    );
    // The bridge reads frames for the discovered scene by its IDs, with no mismatch.
    let record = dir.path().join("found.frames");
    let out = meshtwin()
        .args(["bridge", "--port", &port, "--frames", "3", "--scene"])
        .arg(&found)
        .arg("--ids")
        .arg(&ids)
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    let _ = sim.kill();
    let _ = sim.wait();
    let status = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{status}");
    assert!(!status.contains("mismatch"), "{status}");
    // The simulated modules all read one length, so the discovered layout is the flat form
    // those readings give: a frame reconstructs on it, converged, and stays there.
    let lines = replay_lines(&record);
    let frame = meshtwin::Frame::read(lines[2].as_bytes()).unwrap();
    assert!(frame.edges.iter().all(|e| e.is_some()), "{frame:?}");
    let found_scene = meshtwin::Scene::read(std::fs::File::open(&found).unwrap()).unwrap();
    let found_ids: Vec<u64> = serde_json::from_slice(&std::fs::read(&ids).unwrap()).unwrap();
    assert_eq!(found_ids.len(), 54);
    let g = meshtwin::reconstruct(&found_scene, &frame, &meshtwin::Options::default()).unwrap();
    assert!(g.converged);
    let moved = g
        .vertices
        .iter()
        .zip(&found_scene.vertices)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    assert!(
        moved < 0.01,
        "the reconstruction left the layout by {moved} m"
    );
}
