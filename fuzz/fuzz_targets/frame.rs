//! Bytes into the frame reader, its check against the seed grid and a reconstruction:
//! `checks::frame`.
#![no_main]

#[path = "../../lib/tests/support/decoders.rs"]
#[allow(dead_code)]
mod checks;

use libfuzzer_sys::fuzz_target;
use std::sync::LazyLock;

static SCENE: LazyLock<meshtwin::Scene> = LazyLock::new(checks::seed_scene);

fuzz_target!(|data: &[u8]| {
    checks::frame(data, &SCENE);
});
