//! # Packet wire format (version 1)
//!
//! A sparsified image travels as one self-describing packet: a fixed 40-byte header, the index set
//! of the kept pixels (bitmap, delta varint or delta Golomb–Rice, whichever is smallest), the M-bit
//! quantised values and a CRC-32.
//!
//! All integers little-endian.
//!
//! ```text
//! offset size field
//! 0      4    magic "BHUS"
//! 4      1    version = 1
//! 5      1    index coding: 0 = bitmap, 1 = delta varint (LEB128), 2 = delta Golomb–Rice
//! 6      2    UAV id (u16)
//! 8      4    frame id (u32)
//! 12     4    width X (u32, ≥ 1)
//! 16     4    height Y (u32, ≥ 1)
//! 20     1    channels C (1..=4)
//! 21     1    bits per value M (1..=16)
//! 22     2    reserved = 0
//! 24     4    κ (f32, finite, 0 < κ ≤ 1) — informational
//! 28     4    count n (u32, 1 ≤ n ≤ X·Y)
//! 32     1    Golomb–Rice parameter k (0..=31; 0 for other codings)
//! 33     3    reserved = 0
//! 36     4    index section length L_i in bytes (u32)
//! 40     L_i  index section
//! ..     L_v  value section, L_v = ceil(n·C·M / 8)
//! ..     4    CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320, init/xorout 0xFFFFFFFF) of every byte before it
//! ```
//!
//! - Pixel index p = y·X + x (raster). The index set is strictly increasing.
//! - bitmap: ceil(X·Y/8) bytes, bit p of byte p/8 at position p%8 (LSB first); padding bits zero.
//! - delta: gaps g_0 = p_0, g_i = p_i − p_{i−1} − 1 ≥ 0.
//!   - varint: each gap LEB128 (7 bits per byte, low group first, high bit = continuation); must be
//!     minimal (no redundant 0x80 0x00 tails → reject as malformed).
//!   - Golomb–Rice(k): per gap, quotient q = g >> k in unary as q one-bits then a zero bit, then the
//!     k low bits of g MSB-first; bit stream MSB-first within bytes; padding bits zero. The encoder
//!     chooses the k minimising the total bit count (smallest k on ties); it picks among
//!     bitmap/varint/Rice whichever gives the smallest index section (ties: bitmap < varint < Rice).
//! - values: for each kept pixel in index order, for each channel c = 0..C, the M-bit quantised
//!   value q = floor(v·(2^M−1) + 0.5) with v clamped to \[0,1\]; dequantised v̂ = q / (2^M − 1).
//!   Bit-packed MSB-first, continuous across values, padding zero.
//!
//! Decoding validates everything — magic, version, coding, reserved bytes, X·Y ≤ 2^28 and ≤ the
//! receiver's [`DecodeLimits::max_pixels`] (2^21 by default: the reconstruction allocates X·Y·C
//! values, so a 57-byte packet must not be able to declare a 16384×16384 frame), C, M, κ, n, k, L_i against the coding, bitmap popcount and padding, every index < X·Y,
//! minimal varints, exact consumption of the delta streams, value padding, CRC and the exact total
//! length — and reports any violation as [`SparseError::Packet`]. It never panics, and it allocates
//! nothing proportional to a size read from the packet before that size has been checked against
//! the buffer length (the total length is checked, and the CRC verified, before any section is
//! decoded).

mod bits;
mod crc;
mod decode;
mod encode;
mod size;

pub use crc::crc32;
pub use decode::{decode, decode_with};
pub use encode::{encode, encode_packet, encode_with};
pub use size::{index_section_sizes, packet_len, value_section_len};

use crate::SparseError;

/// Magic bytes at offset 0.
pub const MAGIC: [u8; 4] = *b"BHUS";
/// The only version this module reads and writes.
pub const VERSION: u8 = 1;
/// Fixed header length in bytes (offset of the index section).
pub const HEADER_LEN: usize = 40;
/// Length of the trailing CRC-32.
pub const CRC_LEN: usize = 4;
/// Largest X·Y the format can carry (encoder and decoder): 2^28 pixels.
pub const MAX_PIXELS: u64 = 1 << 28;
/// The receiver's default bound on a packet's declared X·Y: 2^21 = 2,097,152 pixels, just above
/// the largest real image (1920×1080 = 2,073,600; nuScenes' 1600×900 = 1,440,000). The
/// reconstruction allocates X·Y·C values, so a packet from the air may not declare more.
pub const DEFAULT_MAX_DECODE_PIXELS: u64 = 1 << 21;

/// What a receiver accepts from an untrusted uplink, checked on the header before anything is
/// allocated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecodeLimits {
    /// Largest declared X·Y. Default [`DEFAULT_MAX_DECODE_PIXELS`]; at most [`MAX_PIXELS`].
    pub max_pixels: u64,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        Self {
            max_pixels: DEFAULT_MAX_DECODE_PIXELS,
        }
    }
}
/// Largest Golomb–Rice parameter.
pub const MAX_RICE_K: u8 = 31;

/// How the index set is coded, with its parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum IndexCoding {
    /// One bit per pixel, LSB first.
    Bitmap,
    /// LEB128 gaps.
    DeltaVarint,
    /// Golomb–Rice gaps with parameter k ≤ 31.
    DeltaRice { k: u8 },
}

/// An index coding without its parameter, to force a coding in [`encode_with`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum IndexCodingKind {
    Bitmap,
    DeltaVarint,
    /// Golomb–Rice with the k minimising the section size.
    DeltaRice,
}

impl IndexCoding {
    /// The coding without its parameter.
    pub fn kind(self) -> IndexCodingKind {
        match self {
            IndexCoding::Bitmap => IndexCodingKind::Bitmap,
            IndexCoding::DeltaVarint => IndexCodingKind::DeltaVarint,
            IndexCoding::DeltaRice { .. } => IndexCodingKind::DeltaRice,
        }
    }

    /// The wire code (byte 5).
    pub fn code(self) -> u8 {
        match self {
            IndexCoding::Bitmap => 0,
            IndexCoding::DeltaVarint => 1,
            IndexCoding::DeltaRice { .. } => 2,
        }
    }

    /// The Golomb–Rice parameter (byte 32): k for Rice, 0 otherwise.
    pub fn rice_k(self) -> u8 {
        match self {
            IndexCoding::DeltaRice { k } => k,
            _ => 0,
        }
    }
}

/// The header fields of a packet (the lengths are derived, not stored).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PacketHeader {
    pub uav_id: u16,
    pub frame_id: u32,
    pub width: u32,
    pub height: u32,
    pub channels: u8,
    pub bits: u8,
    pub kappa: f32,
    pub count: u32,
    pub coding: IndexCoding,
}

impl PacketHeader {
    /// Number of pixels X·Y.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// A decoded packet.
#[derive(Clone, Debug, PartialEq)]
pub struct Packet {
    pub header: PacketHeader,
    /// Kept pixel indices p = y·X + x, strictly increasing, `count` of them.
    pub indices: Vec<u32>,
    /// Quantised values, n·C, pixel-major (`values[i·C + c]` is channel c of pixel `indices[i]`).
    pub values: Vec<u16>,
}

impl Packet {
    /// The values dequantised to [0, 1], n·C, pixel-major like [`Packet::values`].
    pub fn dequantized_values(&self) -> Vec<f32> {
        let max = max_code(self.header.bits) as f32;
        self.values.iter().map(|&q| q as f32 / max).collect()
    }

    /// X·Y bytes, 1 where the pixel was received, 0 elsewhere.
    pub fn mask(&self) -> Vec<u8> {
        let mut mask = vec![0u8; self.header.pixels()];
        for &p in &self.indices {
            if let Some(m) = mask.get_mut(p as usize) {
                *m = 1;
            }
        }
        mask
    }

    /// The packet's bytes, with its own coding (Rice with its own k); see [`encode_packet`].
    pub fn to_bytes(&self) -> Result<Vec<u8>, SparseError> {
        encode_packet(self)
    }
}

/// 2^M − 1 for M clamped to 1..=16.
fn max_code(bits: u8) -> u32 {
    (1u32 << bits.clamp(1, 16)) - 1
}

/// q = floor(v·(2^M−1) + 0.5) with v clamped to [0, 1] (NaN → 0); `bits` is clamped to 1..=16.
///
/// Computed in f64, where v·(2^M−1) is exact, so the rounding is exact. The argument of the floor
/// is ≥ 0.5, so truncation (`as`) is the floor, without a call to libm's `floor` (which baseline
/// x86-64, lacking SSE4.1, makes for every value).
#[inline]
pub fn quantize(v: f32, bits: u8) -> u16 {
    quantize_with(v, max_code(bits) as f64)
}

#[inline]
fn quantize_with(v: f32, max: f64) -> u16 {
    // NaN stays NaN through the clamp, and the saturating cast maps it to 0.
    let v = v.clamp(0.0, 1.0) as f64;
    (v * max + 0.5) as u16
}

/// v̂ = q / (2^M − 1); `bits` is clamped to 1..=16.
pub fn dequantize(q: u16, bits: u8) -> f32 {
    q as f32 / max_code(bits) as f32
}

#[cfg(test)]
mod tests;
