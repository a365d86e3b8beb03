//! Link framing: a packet body, its CRC-16, COBS-encoded and closed by a 0x00 delimiter.
//!
//! Wire frame = `COBS(body ++ crc16_le(body)) ++ [0x00]`, with CRC-16/IBM-SDLC (the X.25 CRC:
//! poly 0x1021 reflected, init 0xFFFF, xorout 0xFFFF, check value 0x906E over "123456789").

use crate::packet::{MAX_BODY, Packet};
use crate::wire::DecodeError;

/// The CRC used on every frame (CRC-16/IBM-SDLC, also known as CRC-16/X-25).
pub const FRAME_CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_SDLC);

/// Bytes of CRC appended to every body.
pub const CRC_LEN: usize = 2;

/// Largest wire frame: COBS adds one byte per 254 plus one, then the delimiter.
pub const MAX_WIRE: usize = max_frame_len(MAX_BODY);

/// A wire frame: COBS bytes followed by the 0x00 delimiter.
pub type WireFrame = heapless::Vec<u8, MAX_WIRE>;

/// CRC-16 of a body.
pub fn crc16(body: &[u8]) -> u16 {
    FRAME_CRC.checksum(body)
}

/// CRC-16/IBM-SDLC lookup table (reflected polynomial 0x8408), for byte-at-a-time updates.
const CRC_TABLE: [u16; 256] = {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0x8408
            } else {
                c >> 1
            };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
};

/// Start value of a running CRC ([`crc16_update`]); the CRC is `!state` at the end.
pub const CRC_INIT: u16 = 0xFFFF;

/// Folds one byte into a running CRC-16/IBM-SDLC state (start with [`CRC_INIT`], finish with
/// `!state`): the same value as [`crc16`] over the same bytes.
#[inline]
pub fn crc16_update(state: u16, byte: u8) -> u16 {
    (state >> 8) ^ CRC_TABLE[((state ^ byte as u16) & 0xFF) as usize]
}

/// Longest frame (COBS bytes and delimiter) for a body of `body_len` bytes.
pub const fn max_frame_len(body_len: usize) -> usize {
    let n = body_len + CRC_LEN;
    n + n / 254 + 2
}

/// COBS-encodes the concatenation of `parts` followed by its CRC-16 (little-endian) and the
/// 0x00 delimiter into `out` in one pass; returns the frame length, or `None` (`out` partly
/// written) when `out` is shorter than [`max_frame_len`] of the body length, or the body is
/// longer than [`MAX_BODY`].
///
/// After a full (0xFF) block the next block opens only if more bytes follow, as the cobs
/// crate encodes (the wire format's reference). This is how a module queues a frame straight
/// into a port's output ring, without an intermediate body or frame buffer.
pub fn encode_into(parts: &[&[u8]], out: &mut [u8]) -> Option<usize> {
    let body_len: usize = parts.iter().map(|p| p.len()).sum();
    if body_len > MAX_BODY || out.len() < max_frame_len(body_len) {
        return None;
    }
    let mut crc = CRC_INIT;
    for part in parts {
        for &b in *part {
            crc = crc16_update(crc, b);
        }
    }
    let mut enc = CobsWriter {
        code_at: 0,
        w: 1,
        run: 0,
        open: true,
    };
    for part in parts {
        enc.feed(out, part);
    }
    enc.feed(out, &(!crc).to_le_bytes());
    Some(enc.finish(out))
}

/// The state of [`encode_into`]'s COBS pass: runs of non-zero bytes are copied whole.
struct CobsWriter {
    /// Offset of the open block's code byte.
    code_at: usize,
    /// Next free offset.
    w: usize,
    /// Data bytes in the open block (0..=254).
    run: usize,
    /// Whether a block is open (after a full block the next opens only if bytes follow).
    open: bool,
}

impl CobsWriter {
    fn feed(&mut self, out: &mut [u8], mut data: &[u8]) {
        while !data.is_empty() {
            if !self.open {
                self.code_at = self.w;
                self.w += 1;
                self.run = 0;
                self.open = true;
            }
            let take = data.len().min(254 - self.run);
            let chunk = &data[..take];
            let zero = chunk.iter().position(|&b| b == 0);
            let n = zero.unwrap_or(take);
            out[self.w..self.w + n].copy_from_slice(&chunk[..n]);
            self.w += n;
            self.run += n;
            if zero.is_some() {
                out[self.code_at] = self.run as u8 + 1;
                self.code_at = self.w;
                self.w += 1;
                self.run = 0;
                data = &data[n + 1..];
            } else {
                if self.run == 254 {
                    out[self.code_at] = 0xFF;
                    self.open = false;
                }
                data = &data[n..];
            }
        }
    }

    fn finish(self, out: &mut [u8]) -> usize {
        if self.open {
            out[self.code_at] = self.run as u8 + 1;
        }
        out[self.w] = 0;
        self.w + 1
    }
}

/// Frames an encoded body: appends the CRC, COBS-encodes and appends the delimiter.
pub fn frame_body(body: &[u8]) -> WireFrame {
    debug_assert!(body.len() <= MAX_BODY, "body over MAX_BODY");
    let n = body.len().min(MAX_BODY);
    let mut out = [0u8; MAX_WIRE];
    // Cannot fail: MAX_WIRE is max_frame_len(MAX_BODY).
    let len = encode_into(&[&body[..n]], &mut out).unwrap_or(0);
    let mut v = WireFrame::new();
    let _ = v.extend_from_slice(&out[..len]);
    v
}

/// Encodes a packet into a complete wire frame.
pub fn encode_frame(packet: &Packet) -> WireFrame {
    let mut body = [0u8; MAX_BODY];
    let n = packet.encode(&mut body).unwrap_or(0);
    frame_body(&body[..n])
}

/// Decodes one wire frame's COBS bytes (without the delimiter) into a body, checking the CRC
/// and that the COBS layer is canonical. Returns the body length written to `out`.
pub fn unframe(
    cobs_bytes: &[u8],
    out: &mut [u8; MAX_BODY + CRC_LEN],
) -> Result<usize, DecodeError> {
    if cobs_bytes.len() > MAX_WIRE - 1 {
        return Err(DecodeError::Oversized { max: MAX_WIRE });
    }
    if cobs_bytes.contains(&0) {
        return Err(DecodeError::Cobs);
    }
    let report = cobs::decode(cobs_bytes, out).map_err(|_| DecodeError::Cobs)?;
    let len = report.frame_size();
    if report.parsed_size() != cobs_bytes.len() {
        return Err(DecodeError::Cobs);
    }
    // One encoding per body: re-encode and compare so that accepted frames are canonical.
    let mut again = [0u8; MAX_WIRE];
    match cobs::try_encode(&out[..len], &mut again) {
        Ok(n) if again[..n] == *cobs_bytes => {}
        _ => return Err(DecodeError::NonCanonicalCobs),
    }
    if len < 2 + CRC_LEN {
        return Err(DecodeError::Short { len });
    }
    let body_len = len - CRC_LEN;
    let found = u16::from_le_bytes([out[body_len], out[body_len + 1]]);
    let computed = crc16(&out[..body_len]);
    if found != computed {
        return Err(DecodeError::Crc { found, computed });
    }
    Ok(body_len)
}

/// Decodes a complete wire frame (COBS bytes, optionally followed by the delimiter).
pub fn decode_frame(wire: &[u8]) -> Result<Packet, DecodeError> {
    let bytes = wire.strip_suffix(&[0]).unwrap_or(wire);
    let mut buf = [0u8; MAX_BODY + CRC_LEN];
    let n = unframe(bytes, &mut buf)?;
    Packet::decode(&buf[..n])
}

/// Accumulates bytes from one port and yields a packet (or an error) at each delimiter.
///
/// COBS is undone and the CRC computed as the bytes arrive, so a frame's delimiter costs only
/// the final checks: the body is then available in place ([`FrameDecoder::push_body`],
/// [`FrameDecoder::body`]) without a copy. Accepts exactly what [`unframe`] accepts, with the
/// same errors. Idle delimiters (empty frames) are skipped; a frame that overflows the buffer
/// is dropped and reported once, at its delimiter.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    /// Decoded bytes: body then CRC.
    out: [u8; MAX_BODY + CRC_LEN],
    /// Decoded bytes held.
    len: usize,
    /// COBS bytes of the open frame.
    raw: usize,
    /// Data bytes still to come in the open COBS block (0: the next byte is a code byte).
    left: u8,
    /// Code byte of the last block opened (0 before the first).
    code: u8,
    /// Code byte of the block before it (0 if none).
    prev_code: u8,
    /// Running CRC over the decoded bytes except the last two (which may be the CRC).
    crc: u16,
    /// The decoded frame outgrew the body and CRC (a COBS error at the delimiter).
    too_long: bool,
    /// The COBS bytes outgrew [`MAX_WIRE`] (reported as oversized at the delimiter).
    overflow: bool,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    /// An empty decoder.
    pub const fn new() -> Self {
        Self {
            out: [0; MAX_BODY + CRC_LEN],
            len: 0,
            raw: 0,
            left: 0,
            code: 0,
            prev_code: 0,
            crc: CRC_INIT,
            too_long: false,
            overflow: false,
        }
    }

    /// Forgets any frame in progress.
    pub fn clear(&mut self) {
        self.len = 0;
        self.raw = 0;
        self.left = 0;
        self.code = 0;
        self.prev_code = 0;
        self.crc = CRC_INIT;
        self.too_long = false;
        self.overflow = false;
    }

    #[inline]
    fn emit(&mut self, b: u8) {
        if self.len >= self.out.len() {
            self.too_long = true;
            return;
        }
        if self.len >= CRC_LEN {
            self.crc = crc16_update(self.crc, self.out[self.len - CRC_LEN]);
        }
        self.out[self.len] = b;
        self.len += 1;
    }

    /// Feeds one byte; at a delimiter closing a non-empty frame returns the body length
    /// ([`FrameDecoder::body`] holds the body until the next byte is pushed) or the error.
    #[inline]
    pub fn push_body(&mut self, byte: u8) -> Option<Result<usize, DecodeError>> {
        if byte != 0 {
            if self.raw == 0 {
                // A new frame: forget what the previous one left.
                self.len = 0;
                self.crc = CRC_INIT;
            }
            self.raw = self.raw.saturating_add(1);
            if self.raw > MAX_WIRE - 1 {
                self.overflow = true;
                return None;
            }
            if self.left == 0 {
                // A code byte: the block before it ends with an implied zero unless it was a
                // full (0xFF) block.
                if self.code != 0 && self.code != 0xFF {
                    self.emit(0);
                }
                self.prev_code = self.code;
                self.code = byte;
                self.left = byte - 1;
            } else {
                self.emit(byte);
                self.left -= 1;
            }
            return None;
        }
        if self.raw == 0 {
            return None;
        }
        let r = self.finish();
        let len = self.len;
        self.clear();
        // Keep the body readable until the next frame starts.
        self.len = len;
        Some(r)
    }

    fn finish(&self) -> Result<usize, DecodeError> {
        if self.overflow {
            return Err(DecodeError::Oversized { max: MAX_WIRE });
        }
        if self.left != 0 || self.too_long {
            return Err(DecodeError::Cobs);
        }
        // The encoder ends a frame on a full block without an empty block after it.
        if self.code == 1 && self.prev_code == 0xFF {
            return Err(DecodeError::NonCanonicalCobs);
        }
        if self.len < 2 + CRC_LEN {
            return Err(DecodeError::Short { len: self.len });
        }
        let body_len = self.len - CRC_LEN;
        let found = u16::from_le_bytes([self.out[body_len], self.out[body_len + 1]]);
        let computed = !self.crc;
        if found != computed {
            return Err(DecodeError::Crc { found, computed });
        }
        Ok(body_len)
    }

    /// The body of the frame [`FrameDecoder::push_body`] last returned `Ok(len)` for is
    /// `body()[..len]`.
    pub fn body(&self) -> &[u8] {
        &self.out[..self.len.saturating_sub(CRC_LEN)]
    }

    /// Feeds one byte; returns a result when the byte closes a non-empty frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Packet, DecodeError>> {
        match self.push_body(byte)? {
            Ok(n) => Some(Packet::decode(&self.out[..n])),
            Err(e) => Some(Err(e)),
        }
    }

    /// Bytes held of a frame not yet closed.
    pub fn pending(&self) -> usize {
        self.raw.min(MAX_WIRE)
    }
}
