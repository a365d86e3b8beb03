//! The benchmark on a small scene against the ground truth, and scenario files refused with a
//! clear error.

use std::path::Path;

use meshtwin::generate::{Grid, Sides};
use meshtwin_bench::{BenchOptions, Scenario, SweepOptions, bench, plot};

fn write_scene(dir: &Path) {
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
    let mut f = std::fs::File::create(dir.join("small.scene.json")).unwrap();
    scene.write(&mut f).unwrap();
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const SMALL: &str = r#"{"format":"meshtwin/scenario@1","name":"small","scene":"small.scene.json",
 "anchor_falloff":0.3,"quick":true,
 "shape":[{"kind":"bump","centre":[0.45,0.0,0.0],"radius":0.4,"height":0.06}]}"#;

#[test]
fn a_small_sweep_reports_every_solver_variant_and_start() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path());
    let path = write(dir.path(), "small.scenario.json", SMALL);
    let scenario = Scenario::read(&path).unwrap();
    // The shape moves free vertices, and the falloff keeps the anchors' neighbours closer.
    let target = scenario.target(1.0);
    let moved = |v: usize| {
        let (p, q) = (scenario.scene.vertices[v], target[v]);
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    };
    assert!(moved(1) > 0.02, "a free vertex moves {}", moved(1));
    for &a in &scenario.scene.anchors {
        assert_eq!(moved(a), 0.0, "anchor {a} stays");
    }
    let mut opts = BenchOptions::new(true);
    opts.sweep = SweepOptions {
        fast_budgets: vec![1, 200],
        dr_budgets: vec![100, 200_000],
        repeat_seconds: 0.0,
        max_repeats: 1,
    };
    let mut lines = Vec::new();
    let report = bench(&[scenario], &opts, |l| lines.push(l.to_string())).unwrap();
    assert!(lines.iter().any(|l| l.contains("ground truth")));
    let s = &report.scenarios[0];
    assert!(s.truth_converged);
    assert!(s.baselines.floor_mm.is_finite() && s.baselines.floor_mm >= 0.0);
    // Two solvers x two variants x two starts x two budgets.
    assert_eq!(report.runs.len(), 16);
    for r in &report.runs {
        assert!(r.seconds.is_finite() && r.seconds > 0.0, "{r:?}");
        assert!(r.rms_mm.is_finite() && r.max_mm >= r.rms_mm, "{r:?}");
        assert_eq!(r.floor_mm, s.baselines.floor_mm);
    }
    let get = |solver: &str, variant: &str, start: &str, budget: usize| {
        report
            .runs
            .iter()
            .find(|r| {
                r.solver == solver
                    && r.variant == variant
                    && r.start == start
                    && r.budget == Some(budget)
            })
            .unwrap()
    };
    // Converged, both solvers reach the same equilibrium, so the same error.
    let (fast, dr) = (
        get("fast", "full", "cold", 200),
        get("dr", "full", "cold", 200_000),
    );
    assert!(fast.converged);
    assert!((fast.rms_mm - dr.rms_mm).abs() < 0.5, "{fast:?} {dr:?}");
    // The reference errors are measured (what they say of the model is the report's to
    // show: docs/bench.md), and small budgets are reported as not converged.
    for v in [s.baselines.model_rms_mm, s.baselines.start_rms_mm] {
        assert!(v.is_finite() && v > 0.0, "{:?}", s.baselines);
    }
    // The references start from the truth's own shape and converge there.
    assert!(s.baselines.references_from_truth, "{:?}", s.baselines);
    assert!(s.baselines.references_converged, "{:?}", s.baselines);
    assert!(!get("dr", "full", "cold", 100).converged);
    assert!(!get("fast", "full", "cold", 1).converged);
    // Both solvers reach the common error, so the speed-up is defined.
    let eq = s.fast_vs_dr.expect("an equal-error level both reach");
    assert!(eq.ratio.is_finite() && eq.ratio > 0.0);
    let svg = plot::svg(&report).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("small"));
    let table = report.table();
    assert!(table.contains("| small | fast | full | cold |"));
    let json = serde_json::to_value(&report).unwrap();
    for key in [
        "scenario", "solver", "variant", "start", "budget", "seconds", "rms_mm", "max_mm",
        "floor_mm",
    ] {
        assert!(json["runs"][0].get(key).is_some(), "run field {key}");
    }
    assert!(json["machine"]["cpu"].is_string());
}

#[test]
fn malformed_scenarios_are_refused_naming_the_file_and_fault() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path());
    let cases = [
        (SMALL.replace("scenario@1", "scenario@9"), "format tag"),
        (
            SMALL.replace("\"radius\":0.4", "\"radius\":-1"),
            "shape term 0",
        ),
        (
            SMALL.replace("small.scene.json", "missing.scene.json"),
            "missing.scene.json",
        ),
        (
            SMALL.replace("\"quick\":true", "\"quick\":true,\"extra\":1"),
            "extra",
        ),
        (
            SMALL.replace("\"anchor_falloff\":0.3", "\"anchor_falloff\":-2"),
            "anchor_falloff",
        ),
        (SMALL.replace("bump", "blob"), "blob"),
        (
            SMALL.replace(
                "\"quick\":true",
                "\"quick\":true,\"load\":{\"gravity\":[0,-9.81,0],\"cylinder_mass\":-1}",
            ),
            "cylinder_mass",
        ),
        (
            SMALL.replace(
                "\"quick\":true",
                "\"quick\":true,\"load\":{\"gravity\":[0,-9.81,0],\"mass\":1}",
            ),
            "mass",
        ),
        (
            SMALL.replace(
                "\"quick\":true",
                "\"quick\":true,\"load\":{\"gravity\":[0,-9.81]}",
            ),
            "expected an array of length 3",
        ),
        ("{\"format\":\"meshtwin/scenario@1\"".to_string(), "EOF"),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let path = write(dir.path(), &format!("bad{i}.scenario.json"), text);
        let err = Scenario::read(&path).unwrap_err().to_string();
        assert!(err.contains(needle), "case {i}: {err}");
        assert!(
            err.contains(&format!("bad{i}.scenario.json")) || err.contains("missing.scene.json"),
            "case {i} names the file: {err}"
        );
    }
    let empty = tempfile::tempdir().unwrap();
    assert!(Scenario::read_dir(empty.path()).is_err());
}

/// A scenario's load reaches the ground truth (and its cache key): gravity in the wall's plane
/// moves the rods' equilibrium, the readings (the band settings) stay the same.
#[test]
fn a_scenario_load_weighs_on_the_ground_truth_only() {
    use meshtwin_bench::truth::{ground_truth, ground_truth_cached};
    use meshtwin_truth::PhysicsOptions;
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path());
    let plain = Scenario::read(&write(dir.path(), "small.scenario.json", SMALL)).unwrap();
    let loaded_text = SMALL.replace(
        "\"quick\":true",
        "\"quick\":true,\"load\":{\"gravity\":[0,-9.81,0],\"guide_mass\":0.05}",
    );
    let loaded = Scenario::read(&write(dir.path(), "loaded.scenario.json", &loaded_text)).unwrap();
    let base = PhysicsOptions::default();
    assert_eq!(plain.physics(&base), base);
    let p = loaded.physics(&base);
    assert_eq!(p.gravity, Some([0.0, -9.81, 0.0]));
    assert_eq!((p.cylinder_mass, p.guide_mass), (0.0, 0.05));
    let a = ground_truth(&plain, &base).unwrap();
    let b = ground_truth(&loaded, &base).unwrap();
    assert!(a.state.converged && b.state.converged);
    assert_eq!(a.state.quantised, b.state.quantised);
    let moved = a
        .state
        .vertices
        .iter()
        .zip(&b.state.vertices)
        .map(|(p, q)| (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(moved > 1e-5, "gravity moved the truth by {moved} m");
    // The cache keeps the two apart: the loaded one is not served the weightless truth.
    let cache = tempfile::tempdir().unwrap();
    let mut renamed = loaded.clone();
    renamed.name = plain.name.clone();
    ground_truth_cached(&plain, &base, Some(cache.path())).unwrap();
    let (c, source) = ground_truth_cached(&renamed, &base, Some(cache.path())).unwrap();
    assert!(matches!(
        source,
        meshtwin_bench::truth::TruthSource::Simulated
    ));
    assert_eq!(c.state.vertices, b.state.vertices);
}

/// The peer's Python: `MESHTWIN_PEER_PYTHON`, else the virtual environment `install.sh` makes.
fn peer_python() -> Option<std::path::PathBuf> {
    let p = std::env::var_os("MESHTWIN_PEER_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| "/var/cache/meshtwin/peer-venv/bin/python".into());
    p.exists().then_some(p)
}

#[test]
fn the_peer_evaluates_the_exported_problem_as_the_library_does() {
    let Some(python) = peer_python() else {
        eprintln!("no peer virtual environment (bench/peer/install.sh): skipped");
        return;
    };
    use meshtwin::measure::{displaced, measure};
    use meshtwin::{Options, Reconstructor};
    let scene = meshtwin::generate::wall();
    let shape = displaced(&scene, |[x, y, _]| {
        0.1 * (std::f64::consts::PI * x / 1.5).sin() * (1.0 - y / 1.8)
    })
    .unwrap();
    // Quantised-like readings: the measured shape, bands rounded to 2 mm, so that the
    // start is not already the minimum.
    let mut frame = measure(&scene, &shape).unwrap();
    for r in frame.edges.iter_mut().flatten() {
        if let meshtwin::Reading::Bands { outer, inner } = r {
            for v in outer.iter_mut().chain(inner.iter_mut().flatten()) {
                *v = (*v / 0.002).round() * 0.002;
            }
        }
    }
    let problem = Reconstructor::new(scene.clone())
        .refinement_problem(&frame, &Options::default())
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("p.json");
    let output = dir.path().join("r.json");
    std::fs::write(&input, serde_json::to_string(&problem).unwrap()).unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("peer/least_squares.py");
    let status = std::process::Command::new(python)
        .arg(script)
        .arg(&input)
        .arg(&output)
        .args(["--budgets", "3", "--time-limit", "20"])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&output).unwrap()).unwrap();
    assert_eq!(doc["format"], "meshtwin/peer-result@1");
    let peer_start = doc["problem"]["start_cost"].as_f64().unwrap();
    let ours = problem.energy_at(&problem.particles).unwrap();
    assert!(ours > 0.0);
    assert!(
        (peer_start - ours).abs() <= 1e-9 * ours,
        "the peer's start cost {peer_start} is not the library's energy {ours}"
    );
    // Its budgeted run lowers the energy.
    let run = doc["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["budget"] == 3)
        .unwrap();
    assert!(run["cost"].as_f64().unwrap() < ours, "{run}");
}

#[test]
fn a_cached_ground_truth_is_reused_only_for_the_same_inputs() {
    use meshtwin_bench::truth::{TruthSource, ground_truth_cached};
    use meshtwin_truth::PhysicsOptions;
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path());
    let scenario = Scenario::read(&write(dir.path(), "small.scenario.json", SMALL)).unwrap();
    let cache = dir.path().join("cache");
    let physics = PhysicsOptions::default();
    let (first, source) = ground_truth_cached(&scenario, &physics, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Simulated);
    let file = cache.join("small.truth.json");
    assert!(file.is_file());
    // Only the cache file is left in the directory (no temporary file).
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), 1);
    let (again, source) = ground_truth_cached(&scenario, &physics, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Cached);
    assert_eq!(again.state.vertices, first.state.vertices);
    assert_eq!(again.before.quantised, first.before.quantised);
    assert_eq!(again.seconds, first.seconds);
    // Another shape under the same name is simulated again, and replaces the file.
    let taller = SMALL.replace("\"height\":0.06", "\"height\":0.08");
    let other = Scenario::read(&write(dir.path(), "small.scenario.json", &taller)).unwrap();
    let (moved, source) = ground_truth_cached(&other, &physics, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Simulated);
    assert_ne!(moved.state.vertices, first.state.vertices);
    let (_, source) = ground_truth_cached(&other, &physics, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Cached);
    // Other physics options are other inputs.
    let heavier = PhysicsOptions {
        gravity: Some([0.0, 0.0, -9.81]),
        ..physics
    };
    let (_, source) = ground_truth_cached(&other, &heavier, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Simulated);
    // A damaged file is simulated over.
    let text = std::fs::read(&file).unwrap();
    std::fs::write(&file, &text[..text.len() / 2]).unwrap();
    let (repaired, source) = ground_truth_cached(&other, &heavier, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Simulated);
    let (cached, source) = ground_truth_cached(&other, &heavier, Some(&cache)).unwrap();
    assert_eq!(source, TruthSource::Cached);
    assert_eq!(cached.state.vertices, repaired.state.vertices);
    // A cache that cannot be written still gives the truth, and says why it was not kept.
    let blocked = dir.path().join("a-file");
    std::fs::write(&blocked, "not a directory").unwrap();
    let (kept, source) = ground_truth_cached(&other, &heavier, Some(&blocked)).unwrap();
    assert_eq!(kept.state.vertices, repaired.state.vertices);
    match source {
        TruthSource::NotCached(why) => assert!(why.contains("a-file"), "{why}"),
        s => panic!("expected NotCached, got {s:?}"),
    }
    // A name that would leave the cache directory is not used as a file name.
    let escaping = SMALL.replace("\"name\":\"small\"", "\"name\":\"../small\"");
    let sc = Scenario::read(&write(dir.path(), "small.scenario.json", &escaping)).unwrap();
    let (_, source) = ground_truth_cached(&sc, &physics, Some(&cache)).unwrap();
    match source {
        TruthSource::NotCached(why) => assert!(why.contains("../small"), "{why}"),
        s => panic!("expected NotCached, got {s:?}"),
    }
    assert!(!dir.path().join("small.truth.json").exists());
}

#[test]
fn a_scenario_saved_with_a_byte_order_mark_reads_as_without() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path());
    let plain = Scenario::read(&write(dir.path(), "plain.scenario.json", SMALL)).unwrap();
    let marked = Scenario::read(&write(
        dir.path(),
        "marked.scenario.json",
        &format!("\u{feff}{SMALL}"),
    ))
    .unwrap();
    assert_eq!(plain.scene.vertices, marked.scene.vertices);
    assert_eq!(plain.name, marked.name);
}
