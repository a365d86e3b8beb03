//! Byte cursors for the fixed little-endian wire layout, and the decode error type.
//!
//! The message layout is written by hand rather than derived with serde/postcard because the
//! protocol is specified byte for byte in `docs/protocol.md`: fixed-width fields give exactly one
//! encoding per message (so every decoder can be checked by re-encoding what it accepted), and
//! fixed offsets let a relay bump the hop counter without re-serialising the packet.

/// What is wrong with a byte string handed to a decoder, and where.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The bytes end before the named field.
    #[error("truncated: `{field}` needs {needed} byte(s) at offset {offset}")]
    Truncated {
        /// Field being read.
        field: &'static str,
        /// Byte offset of the field in the packet body.
        offset: usize,
        /// Bytes the field needs.
        needed: usize,
    },
    /// A field holds a value the protocol does not define.
    #[error("invalid `{field}` value {value:#04x} at offset {offset}")]
    Invalid {
        /// Field being read.
        field: &'static str,
        /// Byte offset of the field in the packet body.
        offset: usize,
        /// Offending value (low byte for wider fields).
        value: u8,
    },
    /// A length field exceeds its maximum.
    #[error("`{field}` length {len} at offset {offset} exceeds the maximum {max}")]
    TooLong {
        /// Field being read.
        field: &'static str,
        /// Byte offset of the length field.
        offset: usize,
        /// Length found.
        len: usize,
        /// Largest allowed length.
        max: usize,
    },
    /// Bytes remain after the last field of the message.
    #[error("{count} trailing byte(s) after the message at offset {offset}")]
    Trailing {
        /// Offset of the first trailing byte.
        offset: usize,
        /// Number of trailing bytes.
        count: usize,
    },
    /// The protocol version byte is not the one this firmware speaks.
    #[error("protocol version {found} (this firmware speaks {expected})")]
    Version {
        /// Version byte found at offset 0.
        found: u8,
        /// Version this code implements.
        expected: u8,
    },
    /// The CRC-16 at the end of the frame does not match its contents.
    #[error("CRC mismatch: frame carries {found:#06x}, contents give {computed:#06x}")]
    Crc {
        /// CRC carried by the frame.
        found: u16,
        /// CRC computed over the body.
        computed: u16,
    },
    /// The COBS layer is malformed (a code byte points past the frame end).
    #[error("malformed COBS encoding")]
    Cobs,
    /// The COBS layer decodes but is not the canonical encoding of its contents.
    #[error("non-canonical COBS encoding")]
    NonCanonicalCobs,
    /// A frame was longer than the largest frame the protocol allows; it was discarded.
    #[error("frame longer than {max} bytes discarded")]
    Oversized {
        /// Largest wire frame accepted.
        max: usize,
    },
    /// The frame is too short to hold a version, a type and a CRC.
    #[error("frame of {len} byte(s) is too short")]
    Short {
        /// Decoded length.
        len: usize,
    },
}

/// An encoder ran out of room in its output buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("output buffer too small: needed more than {capacity} bytes")]
pub struct BufferFull {
    /// Capacity of the buffer that was too small.
    pub capacity: usize,
}

/// Reads fixed-width little-endian fields, naming each one in errors.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    /// The bytes read since offset `start`.
    pub(crate) fn since(&self, start: usize) -> &'a [u8] {
        &self.buf[start.min(self.pos)..self.pos]
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    pub(crate) fn bytes(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], DecodeError> {
        if self.remaining() < n {
            return Err(DecodeError::Truncated {
                field,
                offset: self.pos,
                needed: n,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], DecodeError> {
        let s = self.bytes(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.array::<1>(field)?[0])
    }
    pub(crate) fn u16(&mut self, field: &'static str) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.array(field)?))
    }
    pub(crate) fn i16(&mut self, field: &'static str) -> Result<i16, DecodeError> {
        Ok(i16::from_le_bytes(self.array(field)?))
    }
    pub(crate) fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }
    pub(crate) fn i32(&mut self, field: &'static str) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.array(field)?))
    }
    pub(crate) fn u64(&mut self, field: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    /// An error for the field just read (offset of its first byte, `width` bytes wide).
    pub(crate) fn invalid(&self, field: &'static str, width: usize, value: u8) -> DecodeError {
        DecodeError::Invalid {
            field,
            offset: self.pos - width,
            value,
        }
    }

    pub(crate) fn finish(self) -> Result<(), DecodeError> {
        if self.remaining() != 0 {
            return Err(DecodeError::Trailing {
                offset: self.pos,
                count: self.remaining(),
            });
        }
        Ok(())
    }
}

/// Writes fixed-width little-endian fields into a caller's buffer.
pub(crate) struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    pub(crate) fn len(&self) -> usize {
        self.pos
    }

    pub(crate) fn bytes(&mut self, s: &[u8]) -> Result<(), BufferFull> {
        let end = self.pos + s.len();
        if end > self.buf.len() {
            return Err(BufferFull {
                capacity: self.buf.len(),
            });
        }
        self.buf[self.pos..end].copy_from_slice(s);
        self.pos = end;
        Ok(())
    }

    pub(crate) fn u8(&mut self, v: u8) -> Result<(), BufferFull> {
        self.bytes(&[v])
    }
    pub(crate) fn u16(&mut self, v: u16) -> Result<(), BufferFull> {
        self.bytes(&v.to_le_bytes())
    }
    pub(crate) fn i16(&mut self, v: i16) -> Result<(), BufferFull> {
        self.bytes(&v.to_le_bytes())
    }
    pub(crate) fn u32(&mut self, v: u32) -> Result<(), BufferFull> {
        self.bytes(&v.to_le_bytes())
    }
    pub(crate) fn i32(&mut self, v: i32) -> Result<(), BufferFull> {
        self.bytes(&v.to_le_bytes())
    }
    pub(crate) fn u64(&mut self, v: u64) -> Result<(), BufferFull> {
        self.bytes(&v.to_le_bytes())
    }
}
