//! Wire bytes into the streaming frame decoder: no panic; it agrees with the two-pass
//! reference (`unframe`) on every frame; accepted frames re-encode exactly.
#![no_main]

use libfuzzer_sys::fuzz_target;
use meshtwin_firmware::frame::{CRC_LEN, FrameDecoder, decode_frame, encode_frame, unframe};
use meshtwin_firmware::packet::MAX_BODY;

fuzz_target!(|data: &[u8]| {
    let mut d = FrameDecoder::new();
    let mut start = 0;
    for (i, &b) in data.iter().enumerate() {
        if let Some(r) = d.push_body(b) {
            let frame = &data[start..=i];
            // Leading idle delimiters are skipped by the decoder.
            let frame = &frame[frame.iter().position(|&x| x != 0).unwrap_or(0)..];
            let mut buf = [0u8; MAX_BODY + CRC_LEN];
            let reference = unframe(&frame[..frame.len() - 1], &mut buf);
            assert_eq!(r, reference);
            if let Ok(n) = r {
                assert_eq!(d.body()[..n], buf[..n]);
                if let Ok(p) = meshtwin_firmware::Packet::decode(&d.body()[..n]) {
                    assert_eq!(encode_frame(&p).as_slice(), frame);
                }
            }
            start = i + 1;
        } else if b == 0 {
            start = i + 1;
        }
    }
    if let Ok(p) = decode_frame(data) {
        let _ = encode_frame(&p);
    }
});
