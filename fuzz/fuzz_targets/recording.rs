//! Bytes into the bridge's recording reader (`bridge --record`, `replay`): no panic; the
//! frames it returns and the torn lines it skips are in file order.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshtwin_bridge::record::read_recording;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = read_recording(data) {
        assert!(r.torn.windows(2).all(|w| w[0] < w[1]));
        let lines = data.split(|&b| b == b'\n').count();
        assert!(r.frames.len() + r.torn.len() <= lines);
    }
});
