//! The two-studio demo in one process: the figures it reports are real measurements of the
//! run, and the command writes them (and, with Rerun, a recording).
#![cfg(feature = "zenoh")]

use std::process::Command;

use meshtwin::generate::{Grid, Sides, wall};
use meshtwin_mirror::demo::{Demo, Pace};
use meshtwin_mirror::studio::{ActuatedSimConfig, ActuatedStudio, Sculptor, SimulatedActuated};

#[test]
fn studio_b_mirrors_every_frame_of_studio_a() {
    let mut source = Sculptor::new(wall(), 6, 20.0, 0.12).unwrap();
    let demo = Demo::new("wall", Pace::Rate(20.0)).unwrap();
    let r = demo.run(&mut source, None, None).unwrap();
    assert_eq!(r.frames, 6);
    assert_eq!(r.reconstructed, 6);
    assert_eq!(r.converged, 6);
    assert_eq!((r.rejected, r.missed), (0, 0));
    // B reconstructs exactly what A would: same frames, same warm-start chain.
    let mirror = r.mirror_rms_mm.unwrap();
    assert!(mirror < 1e-6, "mirror RMS {mirror} mm");
    // The designed bulge is not an equilibrium of the model and the ladder reads 2 mm cells:
    // B is off it, by less than the 12 cm bulge itself.
    let designed = r.designed_rms_mm.unwrap();
    assert!(
        designed > 0.0 && designed < 120.0,
        "designed RMS {designed} mm"
    );
    let lat = r.latency_ms.unwrap();
    let solve = r.solve_ms.unwrap();
    assert!(lat.p50 > 0.0 && lat.p50 <= lat.p99 && lat.p99 <= lat.max);
    // The latency includes B's solve.
    assert!(lat.max >= solve.p50, "{lat:?} {solve:?}");
    assert!(r.roundtrip_ms.unwrap().p50 >= lat.p50);
    assert!(r.bytes.frame > 1000.0 && r.bytes.geometry > r.bytes.frame);
    assert_eq!(r.actuated_tracking_rms_mm, None);
    assert_eq!(r.actuated_frames, 0);
}

#[test]
fn an_actuated_studio_of_another_topology_follows_by_retargeting() {
    // Studio C: a 6 x 5 grid 36 cm apart (49 T-Modules, every one actuated, in the mesh
    // simulator: the firmware's own controllers on motors with backlash and stiction, read
    // back through the ladders), following B's reconstruction of A's 54-module wall.
    let mut g = Grid::new(6, 5, 0.36, Sides::WALL);
    g.frame_edges_are_rigid = true;
    let c = SimulatedActuated::new(g.build().unwrap(), ActuatedSimConfig::default()).unwrap();
    let mut source = Sculptor::new(wall(), 3, 2.0, 0.08).unwrap();
    let demo = Demo::new("wall", Pace::Lockstep).unwrap();
    let r = demo.run(&mut source, None, Some(Box::new(c))).unwrap();
    assert_eq!(r.reconstructed, 3);
    assert!(r.actuated_frames >= 1, "{r:?}");
    let tracking = r.actuated_tracking_rms_mm.expect("studio C reported");
    let prediction = r.actuated_prediction_rms_mm.unwrap();
    let fit = r.actuated_fit_rms_mm.unwrap();
    // The bulge is 8 cm: a mesh that did not follow would be centimetres off B's surface.
    assert!(tracking.is_finite() && tracking < 15.0, "{r:?}");
    // The motors stop within a ladder cell of their targets; the shape read back from C's
    // 2 mm cells lands about as near the inverse's prediction as B's reconstruction (from A's
    // 2 mm cells) lands near A's designed surface: the same ladder effect.
    let designed = r.designed_rms_mm.unwrap();
    assert!(prediction < 2.0 * designed + 5.0, "{r:?}");
    assert!(fit <= tracking + 10.0, "{r:?}");
    assert!(r.actuated_follow_ms.unwrap().p50 > 0.0);
    assert_eq!(r.actuated_stopped_bands, 0, "healthy motors: {r:?}");
}

#[test]
fn an_actuated_mesh_whose_motors_cannot_move_says_which_bands_stalled() {
    // Studio C's motors crawl at 10 um/s (a jammed drive train): no band moves the 2 mm
    // cell in the modules' 1 s stall window, so each driven band stops with a stall, and
    // studio C reads why from the modules' control records.
    let mut g = Grid::new(3, 3, 0.36, Sides::WALL);
    g.frame_edges_are_rigid = true;
    let scene = g.build().unwrap();
    let mut config = ActuatedSimConfig::default();
    config.sim.actuator.0 = 10.0;
    let mut c = SimulatedActuated::new(scene.clone(), config).unwrap();
    // Asked to bulge its middle out by 6 cm.
    let n = scene.vertices.len() as f64;
    let mid: Vec<f64> = (0..3)
        .map(|i| scene.vertices.iter().map(|v| v[i]).sum::<f64>() / n)
        .collect();
    let bulge = meshtwin::measure::displaced(&scene, |p| {
        let d: f64 = (0..3).map(|i| (p[i] - mid[i]).powi(2)).sum();
        0.06 * (-d / 0.05).exp()
    })
    .unwrap();
    c.retarget(&scene, &bulge).unwrap();
    c.achieved().unwrap();
    let counts = c.counts();
    assert_eq!(counts.not_settled, 1, "{counts:?}");
    assert!(counts.stopped_bands > 0, "{counts:?}");
    assert_eq!(c.stopped_bands(), counts.stopped_bands);
    let faults = c.last_faults();
    assert_eq!(faults.len() as u64, counts.stopped_bands);
    assert!(
        faults.iter().all(|&(edge, band, fault)| edge.is_some()
            && band < 4
            && fault == meshtwin_firmware::control::ControlFault::Stall),
        "{faults:?}"
    );
}

#[test]
fn the_demo_command_prints_and_writes_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("demo.json");
    let rrd = dir.path().join("demo.rrd");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_meshtwin"));
    cmd.args([
        "demo",
        "--frames",
        "4",
        "--rate",
        "20",
        "--vr",
        "127.0.0.1:0",
        "--json",
    ])
    .arg(&json);
    if cfg!(feature = "rerun") {
        cmd.arg("--rrd").arg(&rrd);
    }
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = String::from_utf8_lossy(&out.stderr);
    assert!(status.contains("WebXR page: http://127.0.0.1:"), "{status}");
    let text = std::fs::read_to_string(&json).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["frames"], 4);
    assert!(v["mirror_rms_mm"].as_f64().unwrap() < 1e-6);
    assert!(v["latency_ms"]["p50"].as_f64().unwrap() > 0.0);
    assert!(v["latency_ms"]["p99"].as_f64().unwrap() > 0.0);
    // Studio C (by default a grid of another topology) followed and reported.
    assert!(v["actuated_tracking_rms_mm"].as_f64().unwrap() > 0.0);
    assert!(v["actuated_frames"].as_u64().unwrap() >= 1);
    // The same figures on stdout.
    let printed: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(printed, v);
    if cfg!(feature = "rerun") {
        let bytes = std::fs::read(&rrd).unwrap();
        assert!(bytes.len() > 10_000, "{} bytes", bytes.len());
        assert_eq!(&bytes[..4], b"RRF2");
    }
}

/// With the softest mode asked for, B says which frames its readings leave undetermined: a
/// net anchored along one side only, at its first frame (it can shear in its plane without
/// any reading changing), and none of the same net framed on three sides. Once the free net
/// is sculpted (the second frame), its softest motion is held by the span turning rows
/// (`docs/bench.md`, "Softest motion"), and whether it is warned of is that frame's verdict.
#[test]
fn the_mirror_counts_frames_whose_readings_leave_the_shape_undetermined() {
    for (sides, free) in [
        (
            Sides {
                left: true,
                ..Sides::default()
            },
            true,
        ),
        (Sides::WALL, false),
    ] {
        let scene = Grid::new(5, 5, 0.3, sides).build().unwrap();
        let mut source = Sculptor::new(scene, 2, 20.0, 0.06).unwrap();
        let mut demo = Demo::new("net", Pace::Rate(20.0)).unwrap();
        demo.options.softest_mode = true;
        demo.drain = std::time::Duration::from_secs(120);
        let r = demo.run(&mut source, None, None).unwrap();
        assert_eq!(r.reconstructed, 2, "{sides:?}");
        if free {
            assert!(r.undetermined >= 1, "{sides:?}: {r:?}");
        } else {
            assert_eq!(r.undetermined, 0, "{sides:?}: {r:?}");
        }
    }
}
