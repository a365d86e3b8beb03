//! Bytes into the geometry reader, its layout check against the seed grid, and every export:
//! `checks::geometry_export`.
#![no_main]

#[path = "../../lib/tests/support/decoders.rs"]
#[allow(dead_code)]
mod checks;

use libfuzzer_sys::fuzz_target;
use std::sync::LazyLock;

static SCENE: LazyLock<meshtwin::Scene> = LazyLock::new(checks::seed_scene);

fuzz_target!(|data: &[u8]| {
    checks::geometry_export(data, &SCENE);
});
