//! What the bench examples share.

use std::path::PathBuf;

use meshtwin_bench::Scenario;

/// The scenario `examples/scenes/<name>.scenario.json`; panics naming it when it cannot be
/// read (these are measuring scripts, not user-facing commands).
#[allow(dead_code)]
pub fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/scenes")
        .join(format!("{name}.scenario.json"));
    Scenario::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// The scenario names given on the command line, or the wall's alone.
#[allow(dead_code)]
pub fn names_or_wall() -> Vec<String> {
    let names: Vec<String> = std::env::args().skip(1).collect();
    if names.is_empty() {
        vec!["wall".to_string()]
    } else {
        names
    }
}

/// With `RUST_LOG` set, the solvers' tracing on stderr (e.g. `RUST_LOG=meshtwin=trace` for
/// every Levenberg-Marquardt step); without it, nothing. (`peak_heap` installs its own
/// subscriber, so not every example calls it.)
#[allow(dead_code)]
pub fn trace_from_env() {
    if std::env::var("RUST_LOG").is_ok() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
}

/// What a run needs of a scenario's truth.
#[derive(serde::Serialize, serde::Deserialize)]
#[allow(dead_code)]
pub struct Truth {
    /// The readings of the state a warm start comes from.
    pub before: meshtwin::Frame,
    /// The readings of the final state.
    pub frame: meshtwin::Frame,
    /// The reference vertices of the final state.
    pub vertices: Vec<[f64; 3]>,
    /// "rods" (simulated) or "designed" (the displaced target surface).
    pub kind: String,
}

/// The ground truth `solver_speed` and `locality` share: the rod simulation (as `meshtwin
/// bench` makes it, 95 % then 100 % of the shape, 2 mm readings) for scenarios up to
/// `ROD_MAX` modules (2 000), else the readings `measure` gives for the designed shape; kept
/// in `meshtwin-speed-cache/` of the system's temporary directory.
#[allow(dead_code)]
pub fn truth(sc: &Scenario) -> Truth {
    let dir = std::env::temp_dir().join("meshtwin-speed-cache");
    let rod_max: usize = std::env::var("ROD_MAX")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2_000);
    if sc.scene.edge_count() <= rod_max {
        let (gt, source) = meshtwin_bench::truth::ground_truth_cached(
            sc,
            &meshtwin_truth::PhysicsOptions::default(),
            Some(&dir),
        )
        .expect("ground truth");
        eprintln!(
            "{}: ground truth in {:.1} s ({source:?})",
            sc.name, gt.seconds
        );
        return Truth {
            before: gt.before.quantised,
            frame: gt.state.quantised,
            vertices: gt.state.vertices,
            kind: "rods".into(),
        };
    }
    let path = dir.join(format!("{}.designed.json", sc.name));
    if let Ok(t) = std::fs::read_to_string(&path)
        && let Ok(t) = serde_json::from_str(&t)
    {
        return t;
    }
    let shape = |amount: f64| {
        meshtwin::measure::displaced(&sc.scene, |p| sc.displacement(p, amount) * sc.falloff(p))
            .expect("displaced shape")
    };
    let (before, after) = (shape(0.95), shape(1.0));
    let t = Truth {
        before: meshtwin::measure::measure(&sc.scene, &before).expect("readings"),
        frame: meshtwin::measure::measure(&sc.scene, &after).expect("readings"),
        vertices: after.vertices,
        kind: "designed".into(),
    };
    std::fs::create_dir_all(&dir).ok();
    std::fs::write(&path, serde_json::to_string(&t).expect("json")).ok();
    t
}
