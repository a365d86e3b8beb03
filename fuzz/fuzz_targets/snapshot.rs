//! Bytes into the snapshot reader: `checks::snapshot`.
#![no_main]

#[path = "../../lib/tests/support/decoders.rs"]
#[allow(dead_code)]
mod checks;

use libfuzzer_sys::fuzz_target;
fuzz_target!(|data: &[u8]| {
    checks::snapshot(data);
});
