//! Byte-level helpers: the protocol mixes big-endian integers (headers, u16 counts, Modbus and
//! tool-board values) with little-endian IEEE-754 floats and int32 (parameters, §2.3).

use crate::error::{Result, XarmError};

/// A bounds-checked reader over a parameter or data block. Every read that runs past the end
/// returns [`XarmError::Short`] naming `what`.
#[derive(Clone, Debug)]
pub struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Cursor<'a> {
    /// A reader over `buf`; `what` names the block in errors.
    pub fn new(buf: &'a [u8], what: &'static str) -> Cursor<'a> {
        Cursor { buf, pos: 0, what }
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.remaining() < n {
            return Err(XarmError::short(self.what, self.pos + n, self.buf.len()));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// The rest of the block.
    pub fn rest(&mut self) -> &'a [u8] {
        let s = &self.buf[self.pos..];
        self.pos = self.buf.len();
        s
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    /// One byte if any is left.
    pub fn opt_u8(&mut self) -> Option<u8> {
        self.u8().ok()
    }

    /// A big-endian u16.
    pub fn u16_be(&mut self) -> Result<u16> {
        let b = self.take(2)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }

    /// A big-endian u32.
    pub fn u32_be(&mut self) -> Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A big-endian i32.
    pub fn i32_be(&mut self) -> Result<i32> {
        Ok(self.u32_be()? as i32)
    }

    /// A little-endian i32.
    pub fn i32_le(&mut self) -> Result<i32> {
        let b = self.take(4)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A little-endian f32.
    pub fn f32(&mut self) -> Result<f32> {
        let b = self.take(4)?;
        Ok(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// `N` little-endian f32s.
    pub fn f32s<const N: usize>(&mut self) -> Result<[f32; N]> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f32()?;
        }
        Ok(out)
    }

    /// Errors unless the whole block was read.
    pub fn finish(&self) -> Result<()> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(XarmError::malformed(format!(
                "{}: {} unexpected trailing bytes",
                self.what,
                self.remaining()
            )))
        }
    }
}

/// Appends little-endian f32s.
pub fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Little-endian f32s as bytes.
pub fn f32s_bytes(values: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * 4);
    put_f32s(&mut out, values);
    out
}

/// Writes little-endian f32s into `buf` at `off` (used for fixed-layout report frames).
pub fn write_f32s(buf: &mut [u8], off: usize, values: &[f32]) {
    for (i, v) in values.iter().enumerate() {
        buf[off + 4 * i..off + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
}

/// Reads `N` little-endian f32s from `buf` at `off` (the caller checked the length).
pub fn read_f32s<const N: usize>(buf: &[u8], off: usize) -> [f32; N] {
    std::array::from_fn(|i| {
        let o = off + 4 * i;
        f32::from_le_bytes([buf[o], buf[o + 1], buf[o + 2], buf[o + 3]])
    })
}

/// An ASCII string in a NUL-padded field of `len` bytes (longer strings are cut).
pub fn padded_ascii(s: &str, len: usize) -> Vec<u8> {
    let mut out: Vec<u8> = s.bytes().take(len).collect();
    out.resize(len, 0);
    out
}

/// The text of a NUL-padded ASCII field (up to the first NUL; non-ASCII bytes become U+FFFD).
pub fn unpad_ascii(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}
