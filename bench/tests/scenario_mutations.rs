//! Scenario files (`meshtwin/scenario@1`, which `meshtwin bench` reads) on mutated copies of
//! the shipped wall scenario: no panic, and a scenario that is read has a scene and a
//! sculpted target that is finite within the scenes' coordinate bound. The mutations are the
//! library's decoder tests' own (`lib/tests/support/mutate.rs`).

#[path = "../../lib/tests/support/mutate.rs"]
mod mutate;

use meshtwin_bench::Scenario;
use mutate::{Kind, fuzz, of, reached};

const WALL: &[u8] = include_bytes!("../../examples/scenes/wall.scenario.json");
const SCENE: &[u8] = include_bytes!("../../examples/scenes/wall.scene.json");

#[test]
fn scenario_files() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("wall.scene.json"), SCENE).unwrap();
    let path = dir.path().join("wall.scenario.json");
    std::fs::write(&path, WALL).unwrap();
    Scenario::read(&path).expect("the seed scenario reads");
    let max = meshtwin::scene::MAX_COORDINATE;
    let n = fuzz(512, of(WALL, Kind::Json), |bytes| {
        std::fs::write(&path, bytes).unwrap();
        let Ok(s) = Scenario::read(&path) else {
            return false;
        };
        assert!(
            s.target(1.0).iter().flatten().all(|c| c.abs() <= max),
            "an accepted scenario's target leaves the room"
        );
        assert!(s.anchor_falloff.is_finite() && s.anchor_falloff >= 0.0);
        true
    });
    reached("scenarios", n, 512, 10);
}
