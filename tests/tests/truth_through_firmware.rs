//! The whole sensing chain on a physical stand-in. The ground-truth simulator (`truth/`: each
//! FR4 band a discrete elastic rod, rigid cylinders and guides, anchors; independent of and
//! finer than the reconstruction model) sculpts a shape from the band extensions a person
//! sets; the mesh simulator runs the firmware on every module and reads those extensions
//! through the firmware's own ladder model (probes, pads, ADC noise, hysteresis); the bridge
//! sweeps them over the protocol into a frame; the library reconstructs it. The frame is
//! checked against what the truth's own ladder model reads, and the shape against the rods.

use std::path::Path;
use std::time::{Duration, Instant};

use meshtwin::generate::{Grid, Sides};
use meshtwin::{Options, Reading, Reconstructor, Sensors};
use meshtwin_bench::Scenario;
use meshtwin_bench::truth::ground_truth;
use meshtwin_bridge::{Bridge, BridgeConfig, mesh_of_scene, pipe, start_sim_with_source};
use meshtwin_meshsim::SimConfig;
use meshtwin_truth::PhysicsOptions;

const SCENARIO: &str = r#"{"format":"meshtwin/scenario@1","name":"framed 4x4","scene":"small.scene.json",
 "anchor_falloff":0.3,"quick":true,
 "shape":[{"kind":"bump","centre":[0.45,0.0,0.0],"radius":0.4,"height":0.06}]}"#;

fn scenario(dir: &Path) -> Scenario {
    let mut grid = Grid::new(
        4,
        4,
        0.3,
        Sides {
            top: true,
            bottom: false,
            left: true,
            right: true,
        },
    );
    grid.frame_edges_are_rigid = true;
    let scene = grid.build().unwrap();
    scene
        .write(std::fs::File::create(dir.join("small.scene.json")).unwrap())
        .unwrap();
    let path = dir.join("small.scenario.json");
    std::fs::write(&path, SCENARIO).unwrap();
    Scenario::read(&path).unwrap()
}

fn bands(r: &Option<Reading>) -> Option<Vec<f64>> {
    match r {
        Some(Reading::Bands {
            outer,
            inner: Some(inner),
        }) => Some(vec![outer[0], inner[0], outer[1], inner[1]]),
        _ => None,
    }
}

fn rms_mm(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    let sq: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>())
        .sum();
    (sq / a.len() as f64).sqrt() * 1e3
}

#[test]
fn rods_read_by_the_firmware_and_swept_by_the_bridge_reconstruct_like_the_truths_own_readings() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = scenario(dir.path());
    let scene = scenario.scene.clone();
    let truth = ground_truth(&scenario, &PhysicsOptions::default()).unwrap();
    let state = &truth.state;
    assert!(state.converged, "the rods did not settle");
    assert_eq!(state.settings.len(), scene.edge_count());

    // The mesh simulator's bands are the extensions the person set on the rods.
    let set: Vec<[f64; 4]> = state
        .settings
        .iter()
        .map(|s| [s.outer_a, s.inner_a, s.outer_b, s.inner_b])
        .collect();
    let mesh = mesh_of_scene(scene.topology(), 0);
    let order: Vec<u64> = mesh.modules.iter().map(|m| m.id).collect();
    let (host, relay) = pipe();
    let sim = start_sim_with_source(
        mesh,
        SimConfig::default(),
        relay,
        Some(Box::new(move || {
            Box::new(move |i: usize, _: u64, _: f64| set[i])
        })),
    )
    .unwrap();
    let mut bridge = Bridge::connect(
        host,
        BridgeConfig {
            check_interval_us: None,
            ..BridgeConfig::default()
        },
    )
    .unwrap();
    // The ladders confirm a cell over a few scans: take a complete frame after they settled.
    std::thread::sleep(Duration::from_millis(30));
    let until = Instant::now() + Duration::from_secs(10);
    let frame = loop {
        let f = bridge.next_frame(&order, Sensors::OuterInner).unwrap();
        if f.missing == 0 {
            break f.frame;
        }
        assert!(
            Instant::now() < until,
            "no complete frame: {:?}",
            bridge.stats()
        );
    };
    drop(bridge);
    sim.stop();

    // Band by band, the firmware's reading against the truth's ladder and the set extension.
    let (mut worst_ladder, mut worst_set) = (0.0f64, 0.0f64);
    for (k, r) in frame.edges.iter().enumerate() {
        let got = bands(r).unwrap_or_else(|| panic!("edge {k}: no band reading: {r:?}"));
        let ladder = bands(&state.quantised.edges[k]).expect("the truth reads every band");
        let s = &state.settings[k];
        for (b, set) in [s.outer_a, s.inner_a, s.outer_b, s.inner_b]
            .into_iter()
            .enumerate()
        {
            worst_ladder = worst_ladder.max((got[b] - ladder[b]).abs());
            worst_set = worst_set.max((got[b] - set).abs());
        }
    }
    // Both ladders read 2 mm cells of the same 6 mm pads: the firmware's reading is within
    // a cell of the truth's and of the set extension.
    assert!(
        worst_set <= 0.00201,
        "a firmware reading {:.2} mm from the set extension",
        worst_set * 1e3
    );
    assert!(
        worst_ladder <= 0.00201,
        "a firmware reading {:.2} mm from the truth's ladder",
        worst_ladder * 1e3
    );

    // The shapes: reconstructed from the firmware's frame and from the truth's own ladder
    // readings, each against the rods.
    let solve = |f| {
        Reconstructor::new(scene.clone())
            .solve(f, &Options::default())
            .unwrap()
    };
    let through_firmware = solve(&frame);
    let through_truth = solve(&state.quantised);
    assert!(
        through_firmware
            .vertices
            .iter()
            .flatten()
            .all(|x| x.is_finite())
    );
    let e_fw = rms_mm(&through_firmware.vertices, &state.vertices);
    let e_truth = rms_mm(&through_truth.vertices, &state.vertices);
    let between = rms_mm(&through_firmware.vertices, &through_truth.vertices);
    eprintln!(
        "framed 4x4, 6 cm bump: firmware readings within {:.2} mm of the set extensions and {:.2} mm \
         of the truth's ladder; reconstruction {e_fw:.1} mm RMS from the rods through the firmware, \
         {e_truth:.1} mm from the truth's own readings, {between:.1} mm apart",
        worst_set * 1e3,
        worst_ladder * 1e3
    );
    // One ladder cell of difference moves the shape by millimetres, not centimetres.
    assert!(
        between < 10.0,
        "{between:.1} mm between the two reconstructions"
    );
    assert!(e_fw <= e_truth + 10.0, "{e_fw:.1} vs {e_truth:.1} mm");
}
