//! Bytes into the inverse's target-mesh readers (the first byte picks OBJ, STL, PLY or glTF
//! binary): `checks::target_mesh`.
#![no_main]

#[path = "../../lib/tests/support/decoders.rs"]
#[allow(dead_code)]
mod checks;

use libfuzzer_sys::fuzz_target;
fuzz_target!(|data: &[u8]| {
    if let Some((&pick, bytes)) = data.split_first() {
        checks::target_mesh(bytes, checks::mesh_format(pick));
    }
});
