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

use crate::image::Image;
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

// ---------------------------------------------------------------------------------------------
// CRC-32 (IEEE), slicing-by-16 with tables built at compile time.

/// Slices per step: 16 bytes per table round, 16 tables of 256 entries (16 KiB).
const CRC_SLICES: usize = 16;

/// `t[0]` is the classic bytewise table; `t[s][i]` is the CRC of byte i followed by s zero bytes.
const fn crc_tables() -> [[u32; 256]; CRC_SLICES] {
    let mut t = [[0u32; 256]; CRC_SLICES];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut j = 0;
        while j < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            j += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut i = 0;
    while i < 256 {
        let mut s = 1;
        while s < CRC_SLICES {
            let prev = t[s - 1][i];
            t[s][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            s += 1;
        }
        i += 1;
    }
    t
}

static CRC_TABLES: [[u32; 256]; CRC_SLICES] = crc_tables();

/// CRC-32 (IEEE 802.3: reflected, polynomial 0xEDB88320, init and xorout 0xFFFFFFFF).
///
/// Table-driven, 16 bytes per step (slicing-by-16), bytewise for the tail.
pub fn crc32(bytes: &[u8]) -> u32 {
    let t = &CRC_TABLES;
    let mut crc = 0xFFFF_FFFFu32;
    let mut chunks = bytes.chunks_exact(CRC_SLICES);
    for c in &mut chunks {
        // Byte j of the chunk goes through table 15 − j; the running CRC enters the first four.
        // The twelve lookups that do not depend on the CRC are combined first, as a tree, so that
        // the loop-carried chain is one lookup and two XORs long.
        let tb = |j: usize| t[CRC_SLICES - 1 - j][c[j] as usize];
        let data = ((tb(4) ^ tb(5)) ^ (tb(6) ^ tb(7)))
            ^ ((tb(8) ^ tb(9)) ^ (tb(10) ^ tb(11)))
            ^ ((tb(12) ^ tb(13)) ^ (tb(14) ^ tb(15)));
        let w = (u32::from_le_bytes([c[0], c[1], c[2], c[3]]) ^ crc).to_le_bytes();
        crc = data
            ^ ((t[15][w[0] as usize] ^ t[14][w[1] as usize])
                ^ (t[13][w[2] as usize] ^ t[12][w[3] as usize]));
    }
    for &b in chunks.remainder() {
        crc = (crc >> 8) ^ t[0][((crc ^ b as u32) & 0xFF) as usize];
    }
    !crc
}

// ---------------------------------------------------------------------------------------------
// Bit I/O, MSB-first, on u64 accumulators.

/// Writes an MSB-first bit stream into a pre-sized byte slice.
///
/// Every `put` stores the whole accumulator as 8 bytes at the write position and advances by the
/// complete bytes (no branch on a fill level); the bytes past them are zero or get rewritten by
/// the next store. The last 8 bytes of the slice go bytewise.
struct BitWriter<'a> {
    out: &'a mut [u8],
    /// Next byte to write.
    pos: usize,
    /// Pending bits, left-aligned, zero below them; `n < 8` between calls.
    acc: u64,
    n: u32,
}

impl<'a> BitWriter<'a> {
    /// Longest code one `put` takes.
    const MAX_PUT: u32 = 56;

    fn new(out: &'a mut [u8]) -> Self {
        Self {
            out,
            pos: 0,
            acc: 0,
            n: 0,
        }
    }

    /// Appends the `len` (≤ 56) low bits of `v`, most significant first.
    ///
    /// Panics if the stream outgrows the slice (the callers size it exactly beforehand).
    #[inline]
    fn put(&mut self, v: u64, len: u32) {
        debug_assert!(len <= Self::MAX_PUT);
        if len == 0 {
            return;
        }
        let v = v & ((1u64 << len) - 1);
        // n + len ≤ 63, so the shift is in 1..=63.
        self.acc |= v << (64 - self.n - len);
        self.n += len;
        if let Some(dst) = self.out.get_mut(self.pos..self.pos + 8) {
            dst.copy_from_slice(&self.acc.to_be_bytes());
            let bytes = self.n >> 3; // ≤ 7
            self.pos += bytes as usize;
            self.acc <<= bytes * 8;
            self.n &= 7;
        } else {
            while self.n >= 8 {
                self.out[self.pos] = (self.acc >> 56) as u8;
                self.pos += 1;
                self.acc <<= 8;
                self.n -= 8;
            }
        }
    }

    /// Appends q one-bits and a zero bit.
    #[inline]
    fn put_unary(&mut self, mut q: u64) {
        while q >= 32 {
            self.put(0xFFFF_FFFF, 32);
            q -= 32;
        }
        self.put(((1u64 << q) - 1) << 1, q as u32 + 1);
    }

    /// Flushes the last partial byte (padded with zero bits); returns the bytes written.
    fn finish(self) -> usize {
        if self.n == 0 {
            return self.pos;
        }
        self.out[self.pos] = (self.acc >> 56) as u8;
        self.pos + 1
    }
}

/// Reads an MSB-first bit stream from a byte slice.
struct BitReader<'a> {
    data: &'a [u8],
    /// Next byte not yet (fully) in `acc`.
    pos: usize,
    /// Valid bits, left-aligned; below them only zeros or the stream's own next bits.
    acc: u64,
    /// Number of valid bits, ≤ 63.
    n: u32,
}

impl<'a> BitReader<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            pos: 0,
            acc: 0,
            n: 0,
        }
    }

    /// Tops `acc` up to ≥ 56 valid bits, or to the end of the data.
    #[inline]
    fn refill(&mut self) {
        if let Some(w) = self.data.get(self.pos..self.pos + 8) {
            let mut b = [0u8; 8];
            b.copy_from_slice(w);
            self.acc |= u64::from_be_bytes(b) >> self.n;
            let take = (63 - self.n) >> 3;
            self.pos += take as usize;
            self.n += take << 3;
        } else {
            while self.n <= 55 && self.pos < self.data.len() {
                self.acc |= (self.data[self.pos] as u64) << (56 - self.n);
                self.pos += 1;
                self.n += 8;
            }
        }
    }

    /// Drops `len` ≤ `n` valid bits.
    #[inline]
    fn consume(&mut self, len: u32) {
        debug_assert!(len <= self.n && len < 64);
        self.acc <<= len;
        self.n -= len;
    }

    /// The next `len` (≤ 32) bits, or None at the end of the data.
    #[inline]
    fn get(&mut self, len: u32) -> Option<u64> {
        if len == 0 {
            return Some(0);
        }
        if self.n < len {
            self.refill();
            if self.n < len {
                return None;
            }
        }
        let v = self.acc >> (64 - len);
        self.consume(len);
        Some(v)
    }

    /// Bits read so far.
    fn bits_consumed(&self) -> u64 {
        self.pos as u64 * 8 - self.n as u64
    }
}

// ---------------------------------------------------------------------------------------------
// Index-section sizes.

/// Σ (g_i >> k) for k below this comes out of the single statistics pass.
const FUSED_K: usize = 4;

/// Gap statistics of an index set, for the section sizes.
struct GapStats<'a> {
    indices: &'a [u32],
    varint_bytes: u64,
    /// Σ (g_i >> k) for k < [`FUSED_K`].
    low_sums: [u64; FUSED_K],
}

/// Gaps g_0 = p_0, g_i = p_i − p_{i−1} − 1 (wrapping, so any input is accepted).
#[inline]
fn gaps(indices: &[u32]) -> impl Iterator<Item = u32> + '_ {
    // g_i = p_i − (p_{i−1} + 1), with p_{−1} + 1 = 0.
    let mut next = 0u32;
    indices.iter().map(move |&p| {
        let g = p.wrapping_sub(next);
        next = p.wrapping_add(1);
        g
    })
}

/// LEB128 length of g: 1 + ⌊(bit length − 1) / 7⌋, branch-free.
#[inline]
fn varint_len(g: u32) -> u64 {
    1 + ((31 - (g | 1).leading_zeros()) / 7) as u64
}

/// The LEB128 length and Σ (g >> k) for k < [`FUSED_K`] of one gap, added into `acc`.
#[inline]
fn add_gap(acc: &mut (u64, [u64; FUSED_K]), g: u32) {
    acc.0 += varint_len(g);
    for (k, s) in acc.1.iter_mut().enumerate() {
        *s += (g >> k) as u64;
    }
}

/// One branch-free pass: the varint length and the low-k Rice sums.
fn gap_stats(indices: &[u32]) -> GapStats<'_> {
    let mut acc = (0u64, [0u64; FUSED_K]);
    if let Some(&first) = indices.first() {
        add_gap(&mut acc, first);
        for w in indices.windows(2) {
            add_gap(&mut acc, w[1].wrapping_sub(w[0]).wrapping_sub(1));
        }
    }
    GapStats {
        indices,
        varint_bytes: acc.0,
        low_sums: acc.1,
    }
}

impl GapStats<'_> {
    /// Σ (g_i >> k): from the statistics pass for small k, else one branch-free pass.
    fn shifted_sum(&self, k: u8) -> u64 {
        if let Some(&s) = self.low_sums.get(k as usize) {
            return s;
        }
        let k = k as u32;
        match self.indices.first() {
            None => 0,
            Some(&first) => {
                (first >> k) as u64
                    + self
                        .indices
                        .windows(2)
                        .map(|w| (w[1].wrapping_sub(w[0]).wrapping_sub(1) >> k) as u64)
                        .sum::<u64>()
            }
        }
    }

    /// Rice stream length in bits for parameter k: n·(1 + k) + Σ (g_i >> k).
    fn rice_bits(&self, k: u8) -> u64 {
        self.indices.len() as u64 * (1 + k as u64) + self.shifted_sum(k)
    }

    /// The k minimising the Rice bit count (smallest on ties) and the section length in bytes.
    ///
    /// The bit count f(k) is convex in k: f(k+1) − f(k) = n − Σ ⌈⌊g/2^k⌋ / 2⌉, and each term of
    /// the sum is non-increasing in k. So the first k with f(k+1) ≥ f(k) is the smallest
    /// minimiser, and only k* + 2 sums are needed instead of 32 (those for k < 4 come from the
    /// statistics pass).
    fn best_rice(&self) -> (u8, u64) {
        let mut k = 0u8;
        let mut bits = self.rice_bits(0);
        while k < MAX_RICE_K {
            let next = self.rice_bits(k + 1);
            if next >= bits {
                break;
            }
            k += 1;
            bits = next;
        }
        (k, bits.div_ceil(8))
    }
}

fn bitmap_len(pixels: usize) -> usize {
    pixels.div_ceil(8)
}

/// Index-section sizes in bytes of `indices` (strictly increasing, each < `pixels`) for a frame of
/// `pixels` pixels: (bitmap, delta varint, delta Rice with the best k, that best k).
///
/// For other input the sizes are those of the wrapping gaps; nothing panics.
pub fn index_section_sizes(indices: &[u32], pixels: usize) -> (usize, usize, usize, u8) {
    let stats = gap_stats(indices);
    let (k, rice) = stats.best_rice();
    (
        bitmap_len(pixels),
        stats.varint_bytes as usize,
        rice as usize,
        k,
    )
}

/// L_v = ceil(n·C·M / 8).
pub fn value_section_len(count: usize, channels: u8, bits: u8) -> usize {
    (count as u64 * channels as u64 * bits as u64).div_ceil(8) as usize
}

/// Total length of the packet [`encode`] writes for these indices (smallest index coding).
pub fn packet_len(indices: &[u32], pixels: usize, channels: u8, bits: u8) -> usize {
    let (b, v, r, _) = index_section_sizes(indices, pixels);
    HEADER_LEN + b.min(v).min(r) + value_section_len(indices.len(), channels, bits) + CRC_LEN
}

// ---------------------------------------------------------------------------------------------
// Encoding.

fn bad(msg: impl Into<String>) -> SparseError {
    SparseError::Packet(msg.into())
}

/// Checks the header fields that both sides require; returns X·Y.
fn check_header(h: &PacketHeader) -> Result<u64, String> {
    if h.width == 0 || h.height == 0 {
        return Err(format!("empty frame {}×{}", h.width, h.height));
    }
    let pixels = h.width as u64 * h.height as u64;
    if pixels > MAX_PIXELS {
        return Err(format!(
            "frame {}×{} has {pixels} pixels, more than 2^28",
            h.width, h.height
        ));
    }
    if !(1..=4).contains(&h.channels) {
        return Err(format!("channels {} not in 1..=4", h.channels));
    }
    if !(1..=16).contains(&h.bits) {
        return Err(format!("bits per value {} not in 1..=16", h.bits));
    }
    if !(h.kappa.is_finite() && h.kappa > 0.0 && h.kappa <= 1.0) {
        return Err(format!("κ = {} not in (0, 1]", h.kappa));
    }
    if h.count == 0 || h.count as u64 > pixels {
        return Err(format!("count {} not in 1..={pixels}", h.count));
    }
    if let IndexCoding::DeltaRice { k } = h.coding {
        if k > MAX_RICE_K {
            return Err(format!("Rice parameter {k} > {MAX_RICE_K}"));
        }
    }
    Ok(pixels)
}

/// Checks that `indices` is strictly increasing with every index < `pixels`.
fn check_indices(indices: &[u32], pixels: u64) -> Result<(), String> {
    if let Some(i) = indices.windows(2).position(|w| w[0] >= w[1]) {
        return Err(format!(
            "indices not strictly increasing at position {}: {} then {}",
            i + 1,
            indices[i],
            indices[i + 1]
        ));
    }
    match indices.last() {
        Some(&p) if p as u64 >= pixels => Err(format!("index {p} outside {pixels} pixels")),
        _ => Ok(()),
    }
}

/// Writes a packet whose header and indices have been validated; `index_len` is the exact index
/// section length for `h.coding`, and `values` the n·C quantised values, pixel-major, each < 2^M.
fn write_packet(
    h: &PacketHeader,
    indices: &[u32],
    index_len: usize,
    values: Values<'_>,
) -> Result<Vec<u8>, SparseError> {
    let pixels = h.pixels();
    let index_len_u32 = u32::try_from(index_len)
        .map_err(|_| bad(format!("index section of {index_len} bytes exceeds u32")))?;
    let value_len = value_section_len(indices.len(), h.channels, h.bits);
    let index_end = HEADER_LEN + index_len;
    let body = index_end + value_len;
    // One zeroed allocation of the exact size; every section is written in place.
    let mut out = vec![0u8; body + CRC_LEN];

    // Header.
    let hd = &mut out[..HEADER_LEN];
    hd[0..4].copy_from_slice(&MAGIC);
    hd[4] = VERSION;
    hd[5] = h.coding.code();
    hd[6..8].copy_from_slice(&h.uav_id.to_le_bytes());
    hd[8..12].copy_from_slice(&h.frame_id.to_le_bytes());
    hd[12..16].copy_from_slice(&h.width.to_le_bytes());
    hd[16..20].copy_from_slice(&h.height.to_le_bytes());
    hd[20] = h.channels;
    hd[21] = h.bits;
    hd[24..28].copy_from_slice(&h.kappa.to_le_bytes());
    hd[28..32].copy_from_slice(&h.count.to_le_bytes());
    hd[32] = h.coding.rice_k();
    hd[36..40].copy_from_slice(&index_len_u32.to_le_bytes());

    // Index section.
    let section = &mut out[HEADER_LEN..index_end];
    let written = match h.coding {
        IndexCoding::Bitmap => {
            let len = bitmap_len(pixels);
            if len == section.len() {
                for &p in indices {
                    section[p as usize >> 3] |= 1 << (p & 7);
                }
            }
            len
        }
        IndexCoding::DeltaVarint => {
            let mut pos = 0;
            for mut g in gaps(indices) {
                while g >= 0x80 {
                    section[pos] = g as u8 | 0x80;
                    pos += 1;
                    g >>= 7;
                }
                section[pos] = g as u8;
                pos += 1;
            }
            pos
        }
        IndexCoding::DeltaRice { k } => {
            let k = k as u32;
            let low_mask = (1u64 << k) - 1;
            let mut w = BitWriter::new(section);
            for g in gaps(indices) {
                let g = g as u64;
                let q = g >> k;
                if q + 1 + k as u64 <= BitWriter::MAX_PUT as u64 {
                    // Unary quotient, stop bit and remainder in one go.
                    let code = ((((1u64 << q) - 1) << 1) << k) | (g & low_mask);
                    w.put(code, q as u32 + 1 + k);
                } else {
                    w.put_unary(q);
                    w.put(g & low_mask, k);
                }
            }
            w.finish()
        }
    };
    if written != index_len {
        return Err(bad(format!(
            "internal: index section has {written} bytes, expected {index_len}"
        )));
    }

    // Value section.
    let section = &mut out[index_end..body];
    match h.channels {
        1 => pack_values::<1>(section, h.bits, indices, values),
        2 => pack_values::<2>(section, h.bits, indices, values),
        3 => pack_values::<3>(section, h.bits, indices, values),
        _ => pack_values::<4>(section, h.bits, indices, values),
    }

    let crc = crc32(&out[..body]);
    out[body..].copy_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Where the values of a packet come from.
#[derive(Clone, Copy)]
enum Values<'a> {
    /// Quantised on the fly from the image's planes, with 2^M − 1 = `max`.
    Image { image: &'a Image, max: f64 },
    /// Already quantised, n·C, pixel-major, each < 2^M.
    Quantised(&'a [u16]),
}

/// Writes the value section (exactly sized) with the channel count fixed at compile time.
fn pack_values<const C: usize>(section: &mut [u8], bits: u8, indices: &[u32], values: Values<'_>) {
    match values {
        Values::Image { image, max } => {
            let planes: [&[f32]; C] = std::array::from_fn(|c| image.plane(c));
            pack_with::<C>(section, bits, indices, |_, p| {
                std::array::from_fn(|c| quantize_with(planes[c][p as usize], max))
            });
        }
        Values::Quantised(v) => pack_with::<C>(section, bits, indices, |i, _| {
            std::array::from_fn(|c| v[i * C + c])
        }),
    }
}

/// Packs `value(i, p)` (the C values of the i-th kept pixel p) MSB-first at `bits` bits each.
#[inline(always)]
fn pack_with<const C: usize>(
    section: &mut [u8],
    bits: u8,
    indices: &[u32],
    value: impl Fn(usize, u32) -> [u16; C],
) {
    match bits {
        8 => {
            for ((i, &p), dst) in indices.iter().enumerate().zip(section.chunks_exact_mut(C)) {
                for (d, q) in dst.iter_mut().zip(value(i, p)) {
                    *d = q as u8;
                }
            }
        }
        16 => {
            for ((i, &p), dst) in indices
                .iter()
                .enumerate()
                .zip(section.chunks_exact_mut(2 * C))
            {
                for (d, q) in dst.chunks_exact_mut(2).zip(value(i, p)) {
                    d.copy_from_slice(&q.to_be_bytes());
                }
            }
        }
        m => {
            let m = m as u32;
            let mut w = BitWriter::new(section);
            for (i, &p) in indices.iter().enumerate() {
                for q in value(i, p) {
                    w.put(q as u64, m);
                }
            }
            w.finish();
        }
    }
}

/// Encodes the pixels `indices` (strictly increasing, each < X·Y) of `image` with `bits`-bit
/// values, choosing the smallest index coding (ties: bitmap < varint < Rice).
pub fn encode(
    uav_id: u16,
    frame_id: u32,
    image: &Image,
    indices: &[u32],
    kappa: f32,
    bits: u8,
) -> Result<Vec<u8>, SparseError> {
    encode_with(uav_id, frame_id, image, indices, kappa, bits, None)
}

/// Like [`encode`], with the index coding forced when `coding` is `Some` (Rice with its best k).
pub fn encode_with(
    uav_id: u16,
    frame_id: u32,
    image: &Image,
    indices: &[u32],
    kappa: f32,
    bits: u8,
    coding: Option<IndexCodingKind>,
) -> Result<Vec<u8>, SparseError> {
    let pixels = image.pixels();
    if image.data.len() != image.channels * pixels {
        return Err(SparseError::Shape(format!(
            "image {}×{}×{} holds {} values",
            image.channels,
            image.height,
            image.width,
            image.data.len()
        )));
    }
    let (width, height) = match (u32::try_from(image.width), u32::try_from(image.height)) {
        (Ok(w), Ok(h)) => (w, h),
        _ => {
            return Err(SparseError::Shape(format!(
                "image {}×{} too large for a packet",
                image.width, image.height
            )))
        }
    };
    let channels = u8::try_from(image.channels).unwrap_or(u8::MAX);
    let count = u32::try_from(indices.len()).unwrap_or(u32::MAX);
    let mut header = PacketHeader {
        uav_id,
        frame_id,
        width,
        height,
        channels,
        bits,
        kappa,
        count,
        coding: IndexCoding::Bitmap,
    };
    check_header(&header).map_err(SparseError::InvalidParameter)?;
    check_indices(indices, pixels as u64).map_err(SparseError::InvalidParameter)?;

    let stats = gap_stats(indices);
    let bitmap = bitmap_len(pixels) as u64;
    let varint = stats.varint_bytes;
    let (k, rice) = stats.best_rice();
    let (coding, index_len) = match coding {
        Some(IndexCodingKind::Bitmap) => (IndexCoding::Bitmap, bitmap),
        Some(IndexCodingKind::DeltaVarint) => (IndexCoding::DeltaVarint, varint),
        Some(IndexCodingKind::DeltaRice) => (IndexCoding::DeltaRice { k }, rice),
        None if bitmap <= varint && bitmap <= rice => (IndexCoding::Bitmap, bitmap),
        None if varint <= rice => (IndexCoding::DeltaVarint, varint),
        None => (IndexCoding::DeltaRice { k }, rice),
    };
    header.coding = coding;
    let values = Values::Image {
        image,
        max: max_code(bits) as f64,
    };
    write_packet(&header, indices, index_len as usize, values)
}

/// Encodes a packet as it is: its header (Rice with its own k), indices and quantised values.
///
/// `decode(&encode_packet(&p)?)? == p`, and for every packet `decode` accepts,
/// `encode_packet(&decode(bytes)?)? == bytes` (the format is canonical).
pub fn encode_packet(packet: &Packet) -> Result<Vec<u8>, SparseError> {
    let h = &packet.header;
    let pixels = check_header(h).map_err(SparseError::InvalidParameter)?;
    if packet.indices.len() != h.count as usize {
        return Err(SparseError::InvalidParameter(format!(
            "{} indices for a count of {}",
            packet.indices.len(),
            h.count
        )));
    }
    check_indices(&packet.indices, pixels).map_err(SparseError::InvalidParameter)?;
    let channels = h.channels as usize;
    if packet.values.len() != packet.indices.len() * channels {
        return Err(SparseError::InvalidParameter(format!(
            "{} values for {} pixels × {channels} channels",
            packet.values.len(),
            packet.indices.len()
        )));
    }
    let max = max_code(h.bits);
    if let Some(q) = packet.values.iter().find(|&&q| q as u32 > max) {
        return Err(SparseError::InvalidParameter(format!(
            "value {q} does not fit {} bits",
            h.bits
        )));
    }
    let index_len = match h.coding {
        IndexCoding::Bitmap => bitmap_len(pixels as usize) as u64,
        IndexCoding::DeltaVarint => gap_stats(&packet.indices).varint_bytes,
        IndexCoding::DeltaRice { k } => gap_stats(&packet.indices).rice_bits(k).div_ceil(8),
    };
    write_packet(
        h,
        &packet.indices,
        index_len as usize,
        Values::Quantised(&packet.values),
    )
}

// ---------------------------------------------------------------------------------------------
// Decoding.

fn le_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Decodes and validates a packet under the default [`DecodeLimits`]; see the module docs for
/// what is checked.
pub fn decode(bytes: &[u8]) -> Result<Packet, SparseError> {
    decode_with(bytes, &DecodeLimits::default())
}

/// [`decode`] under explicit receiver limits.
pub fn decode_with(bytes: &[u8], limits: &DecodeLimits) -> Result<Packet, SparseError> {
    decode_inner(bytes, limits).map_err(SparseError::Packet)
}

fn decode_inner(b: &[u8], limits: &DecodeLimits) -> Result<Packet, String> {
    if b.len() < HEADER_LEN + CRC_LEN {
        return Err(format!(
            "{} bytes, shorter than header and CRC ({} bytes)",
            b.len(),
            HEADER_LEN + CRC_LEN
        ));
    }
    if b[0..4] != MAGIC {
        return Err(format!("bad magic {:02x?}", &b[0..4]));
    }
    if b[4] != VERSION {
        return Err(format!("unsupported version {}", b[4]));
    }
    if b[22..24] != [0, 0] || b[33..36] != [0, 0, 0] {
        return Err("reserved bytes not zero".into());
    }
    let k = b[32];
    let coding = match (b[5], k) {
        (0, 0) => IndexCoding::Bitmap,
        (1, 0) => IndexCoding::DeltaVarint,
        (2, k) if k <= MAX_RICE_K => IndexCoding::DeltaRice { k },
        (0 | 1, k) => return Err(format!("Rice parameter {k} set for a non-Rice coding")),
        (2, k) => return Err(format!("Rice parameter {k} > {MAX_RICE_K}")),
        (c, _) => return Err(format!("unknown index coding {c}")),
    };
    let header = PacketHeader {
        uav_id: le_u16(b, 6),
        frame_id: le_u32(b, 8),
        width: le_u32(b, 12),
        height: le_u32(b, 16),
        channels: b[20],
        bits: b[21],
        kappa: f32::from_le_bytes([b[24], b[25], b[26], b[27]]),
        count: le_u32(b, 28),
        coding,
    };
    let pixels = check_header(&header)?;
    if pixels > limits.max_pixels {
        return Err(format!(
            "frame {}×{} has {pixels} pixels, above the receiver's limit of {} (DecodeLimits::max_pixels)",
            header.width, header.height, limits.max_pixels
        ));
    }
    let n = header.count as u64;
    let index_len = le_u32(b, 36) as u64;

    // L_i against the coding, before anything is read from the section.
    match coding {
        IndexCoding::Bitmap => {
            let expected = pixels.div_ceil(8);
            if index_len != expected {
                return Err(format!(
                    "bitmap section of {index_len} bytes, {expected} expected"
                ));
            }
        }
        IndexCoding::DeltaVarint => {
            if index_len < n || index_len > 5 * n {
                return Err(format!(
                    "varint section of {index_len} bytes cannot hold {n} gaps"
                ));
            }
        }
        IndexCoding::DeltaRice { k } => {
            if index_len * 8 < n * (1 + k as u64) {
                return Err(format!(
                    "Rice section of {index_len} bytes cannot hold {n} gaps with k = {k}"
                ));
            }
        }
    }

    // Exact total length (bounds every later allocation by the buffer length).
    let value_len = (n * header.channels as u64 * header.bits as u64).div_ceil(8);
    let expected = HEADER_LEN as u64 + index_len + value_len + CRC_LEN as u64;
    if b.len() as u64 != expected {
        return Err(format!("{} bytes, the header implies {expected}", b.len()));
    }
    let body = b.len() - CRC_LEN;
    let stored = le_u32(b, body);
    let computed = crc32(&b[..body]);
    if stored != computed {
        return Err(format!(
            "CRC mismatch: stored {stored:#010x}, computed {computed:#010x}"
        ));
    }

    let index_end = HEADER_LEN + index_len as usize;
    let section = &b[HEADER_LEN..index_end];
    let indices = match coding {
        IndexCoding::Bitmap => decode_bitmap(section, pixels, n)?,
        IndexCoding::DeltaVarint => decode_varint(section, pixels, n)?,
        IndexCoding::DeltaRice { k } => decode_rice(section, pixels, n, k as u32)?,
    };
    let values = decode_values(&b[index_end..body], &header)?;
    Ok(Packet {
        header,
        indices,
        values,
    })
}

fn decode_bitmap(section: &[u8], pixels: u64, n: u64) -> Result<Vec<u32>, String> {
    let tail_bits = (pixels % 8) as u32;
    if tail_bits != 0 {
        let last = section[section.len() - 1];
        if last >> tail_bits != 0 {
            return Err("bitmap padding bits not zero".into());
        }
    }
    // One pass; the set bits are counted as they are extracted, never beyond n.
    let n = n as usize;
    let mut indices = Vec::with_capacity(n);
    for (w, chunk) in section.chunks(8).enumerate() {
        let mut word_bytes = [0u8; 8];
        word_bytes[..chunk.len()].copy_from_slice(chunk);
        let mut word = u64::from_le_bytes(word_bytes);
        let base = w as u32 * 64;
        while word != 0 {
            if indices.len() == n {
                return Err(format!("bitmap has more than {n} pixels set, count is {n}"));
            }
            indices.push(base + word.trailing_zeros());
            word &= word - 1;
        }
    }
    if indices.len() != n {
        return Err(format!(
            "bitmap has {} pixels set, count is {n}",
            indices.len()
        ));
    }
    Ok(indices)
}

/// Places a gap: p = next + g, where `next` is p_{i−1} + 1 (0 before the first index); checks p
/// against `pixels` and advances `next`.
#[inline]
fn place(next: &mut u64, g: u64, pixels: u64) -> Result<u32, String> {
    let p = *next + g;
    if p >= pixels {
        return Err(outside(p, pixels));
    }
    *next = p + 1;
    Ok(p as u32)
}

#[cold]
fn outside(p: u64, pixels: u64) -> String {
    format!("index {p} outside {pixels} pixels")
}

fn decode_varint(section: &[u8], pixels: u64, n: u64) -> Result<Vec<u32>, String> {
    let mut indices = Vec::with_capacity(n as usize);
    let mut pos = 0usize;
    let mut next = 0u64;
    for i in 0..n {
        let mut g = 0u64;
        let mut shift = 0u32;
        loop {
            let Some(&byte) = section.get(pos) else {
                return Err(format!("varint section ends inside gap {i}"));
            };
            pos += 1;
            g |= ((byte & 0x7F) as u64) << shift;
            if byte & 0x80 == 0 {
                if byte == 0 && shift > 0 {
                    return Err(format!("gap {i} is not a minimal varint"));
                }
                break;
            }
            shift += 7;
            if shift > 28 {
                return Err(format!("gap {i} varint longer than 5 bytes"));
            }
        }
        indices.push(place(&mut next, g, pixels)?);
    }
    if pos != section.len() {
        return Err(format!(
            "varint section has {} bytes after {n} gaps",
            section.len() - pos
        ));
    }
    Ok(indices)
}

/// Width of the window the multi-code Rice table looks at.
const LUT_BITS: u32 = 10;
/// Largest k with a table (beyond it a 10-bit window rarely holds two codes).
const LUT_MAX_K: u32 = 4;
/// Most codes one table entry decodes.
const LUT_CODES: usize = 4;

/// The table for parameter k: for every 10-bit window, the complete codes at its start (up to 4).
///
/// Entry bytes (little-endian u64): 0 = bits used, 1 = codes, 2 = Σ (g_j + 1) over them, 3 + j =
/// Σ_{i ≤ j} (g_i + 1), so that code j's index is `next + byte(3 + j) − 1`. The sums fit a byte:
/// g + 1 ≤ (q + 1)·2^k and Σ (q_j + 1) ≤ 10 − k, so they are ≤ (10 − k)·2^k ≤ 96 for k ≤ 4.
fn rice_lut(k: u32) -> &'static [u64; 1 << LUT_BITS] {
    use std::sync::OnceLock;
    static LUTS: [OnceLock<Box<[u64; 1 << LUT_BITS]>>; LUT_MAX_K as usize + 1] =
        [const { OnceLock::new() }; LUT_MAX_K as usize + 1];
    LUTS[k as usize].get_or_init(|| {
        let mut lut = Box::new([0u64; 1 << LUT_BITS]);
        for (w, entry) in lut.iter_mut().enumerate() {
            let bit = |i: u32| (w >> (LUT_BITS - 1 - i)) & 1 == 1;
            let (mut pos, mut codes, mut offset) = (0u32, 0usize, 0u64);
            let mut bytes = [0u8; 8];
            while codes < LUT_CODES {
                let mut q = 0;
                while pos + q < LUT_BITS && bit(pos + q) {
                    q += 1;
                }
                if pos + q + 1 + k > LUT_BITS {
                    break;
                }
                let mut g = (q as u64) << k;
                for i in 0..k {
                    g |= (bit(pos + q + 1 + i) as u64) << (k - 1 - i);
                }
                offset += g + 1;
                bytes[3 + codes] = offset as u8;
                codes += 1;
                pos += q + 1 + k;
            }
            bytes[0] = pos as u8;
            bytes[1] = codes as u8;
            bytes[2] = offset as u8;
            *entry = u64::from_le_bytes(bytes);
        }
        lut
    })
}

fn decode_rice(section: &[u8], pixels: u64, n: u64, k: u32) -> Result<Vec<u32>, String> {
    // Written in place (no `push`), and the reader stays a local so that its state lives in
    // registers: the slow path takes it by value and hands it back.
    let n = n as usize;
    let mut indices = vec![0u32; n];
    let mut r = BitReader::new(section);
    // Every gap is < pixels, so its quotient is ≤ (pixels − 1) >> k.
    let q_max = (pixels - 1) >> k;
    let mut next = 0u64;
    let mut i = 0usize;
    let lut = (k <= LUT_MAX_K).then(|| rice_lut(k));
    while i < n {
        if r.n < 32 {
            r.refill();
        }
        // Several short codes at once: one table lookup, four slots written unconditionally (those
        // past the codes found are rewritten by the next step), one check of the last index.
        if let (Some(lut), Some(slots)) = (lut, indices.get_mut(i..i + LUT_CODES)) {
            let e = lut[(r.acc >> (64 - LUT_BITS)) as usize];
            let codes = ((e >> 8) & 0xFF) as usize;
            if codes > 0 && r.n >= LUT_BITS {
                let base = next.wrapping_sub(1);
                for (j, slot) in slots.iter_mut().enumerate() {
                    *slot = base.wrapping_add((e >> (24 + 8 * j)) & 0xFF) as u32;
                }
                next += (e >> 16) & 0xFF;
                if next > pixels {
                    return Err(outside(next - 1, pixels));
                }
                r.consume((e & 0xFF) as u32);
                i += codes;
                continue;
            }
        }
        // One code: fast when the whole code (quotient, stop bit, k low bits) is in the
        // accumulator.
        let ones = (!r.acc).leading_zeros();
        let (q, low) = if ones + 1 + k <= r.n {
            // `(x >> 1) >> (63 − k)` is the top k bits of x, and 0 for k = 0.
            let low = ((r.acc << (ones + 1)) >> 1) >> (63 - k);
            r.consume(ones + 1 + k);
            (ones as u64, low)
        } else {
            let (back, q, low) = rice_code_slow(r, k, q_max, i)?;
            r = back;
            (q, low)
        };
        if q > q_max {
            return Err(format!("gap {i}: Rice quotient {q} too large"));
        }
        indices[i] = place(&mut next, (q << k) | low, pixels)?;
        i += 1;
    }
    let used = r.bits_consumed();
    if used.div_ceil(8) != section.len() as u64 {
        return Err(format!(
            "Rice section of {} bytes, {n} gaps use {used} bits",
            section.len()
        ));
    }
    let tail = (used % 8) as u32;
    if tail != 0 && section[section.len() - 1] & (0xFF >> tail) != 0 {
        return Err("Rice padding bits not zero".into());
    }
    Ok(indices)
}

/// One Rice code bit by bit: long unary runs (checked against `q_max` as they grow) and codes at
/// the end of the data. Returns (quotient, low bits).
#[cold]
fn rice_code_slow(
    mut r: BitReader<'_>,
    k: u32,
    q_max: u64,
    i: usize,
) -> Result<(BitReader<'_>, u64, u64), String> {
    let mut q = 0u64;
    loop {
        if r.n < 32 {
            r.refill();
            if r.n == 0 {
                return Err(format!("Rice section ends inside gap {i}"));
            }
        }
        let ones = (!r.acc).leading_zeros().min(r.n);
        q += ones as u64;
        if q > q_max {
            return Err(format!("gap {i}: Rice quotient {q} too large"));
        }
        if ones < r.n {
            r.consume(ones + 1);
            break;
        }
        r.consume(ones);
    }
    match r.get(k) {
        Some(low) => Ok((r, q, low)),
        None => Err(format!("Rice section ends inside gap {i}")),
    }
}

fn decode_values(section: &[u8], h: &PacketHeader) -> Result<Vec<u16>, String> {
    let total = h.count as usize * h.channels as usize;
    let values: Vec<u16> = match h.bits {
        8 => section.iter().map(|&x| x as u16).collect(),
        16 => section
            .chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect(),
        m => {
            let m = m as u32;
            let mut r = BitReader::new(section);
            let mut values = Vec::with_capacity(total);
            for _ in 0..total {
                let Some(v) = r.get(m) else {
                    return Err("value section too short".into());
                };
                values.push(v as u16);
            }
            values
        }
    };
    if values.len() != total {
        return Err(format!("{} values, {total} expected", values.len()));
    }
    let tail = ((total as u64 * h.bits as u64) % 8) as u32;
    if tail != 0 {
        if let Some(&last) = section.last() {
            if last & (0xFF >> tail) != 0 {
                return Err("value padding bits not zero".into());
            }
        }
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits_of(bytes: &[u8], nbits: usize) -> String {
        (0..nbits)
            .map(|i| {
                if bytes[i / 8] >> (7 - i % 8) & 1 == 1 {
                    '1'
                } else {
                    '0'
                }
            })
            .collect()
    }

    #[test]
    fn crc32_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
        // Slicing-by-8 agrees with the bytewise loop on every length up to 40.
        let data: Vec<u8> = (0..40u32).map(|i| (i * 37 + 11) as u8).collect();
        for len in 0..=data.len() {
            let mut crc = 0xFFFF_FFFFu32;
            for &b in &data[..len] {
                crc = (crc >> 8) ^ CRC_TABLES[0][((crc ^ b as u32) & 0xFF) as usize];
            }
            assert_eq!(crc32(&data[..len]), !crc, "length {len}");
        }
    }

    #[test]
    fn leb128_of_known_gaps() {
        let enc = |idx: &[u32]| {
            let img = Image::zeros(1, 1, 70_000);
            let bytes =
                encode_with(0, 0, &img, idx, 1.0, 1, Some(IndexCodingKind::DeltaVarint)).unwrap();
            let li = le_u32(&bytes, 36) as usize;
            bytes[HEADER_LEN..HEADER_LEN + li].to_vec()
        };
        // Gaps 0, 127, 128, 300: 0x00 | 0x7F | 0x80 0x01 | 0xAC 0x02.
        let idx = [0u32, 128, 257, 558];
        assert_eq!(enc(&idx), vec![0x00, 0x7F, 0x80, 0x01, 0xAC, 0x02]);
        // Gap 65_535 (3 bytes): 0xFF 0xFF 0x03.
        assert_eq!(enc(&[65_535]), vec![0xFF, 0xFF, 0x03]);
    }

    #[test]
    fn rice_of_known_gaps() {
        let mut out = vec![0u8; 1];
        let mut w = BitWriter::new(&mut out);
        // k = 2, gap 9: q = 2 → "110", low bits "01".
        w.put_unary(9 >> 2);
        w.put(9 & 3, 2);
        assert_eq!(w.finish(), 1);
        assert_eq!(bits_of(&out, 8), "11001000");

        // Through the encoder: gaps 9, 0, 5 with k = 2 → 110 01 | 0 00 | 10 01 → 11001000 10010000.
        let h = PacketHeader {
            uav_id: 0,
            frame_id: 0,
            width: 32,
            height: 1,
            channels: 1,
            bits: 1,
            kappa: 1.0,
            count: 3,
            coding: IndexCoding::DeltaRice { k: 2 },
        };
        let p = Packet {
            header: h,
            indices: vec![9, 10, 16],
            values: vec![0, 1, 0],
        };
        let bytes = encode_packet(&p).unwrap();
        assert_eq!(le_u32(&bytes, 36), 2);
        assert_eq!(bits_of(&bytes[HEADER_LEN..], 16), "1100100010010000");
        assert_eq!(decode(&bytes).unwrap(), p);

        // A long unary run (k = 0, gap 100) survives the 32-bit chunking.
        let p = Packet {
            header: PacketHeader {
                width: 200,
                count: 1,
                coding: IndexCoding::DeltaRice { k: 0 },
                ..h
            },
            indices: vec![100],
            values: vec![1],
        };
        let bytes = encode_packet(&p).unwrap();
        assert_eq!(le_u32(&bytes, 36), 13); // 101 bits
        assert!(bytes[HEADER_LEN..HEADER_LEN + 12]
            .iter()
            .all(|&b| b == 0xFF));
        assert_eq!(bytes[HEADER_LEN + 12], 0b1111_0000);
        assert_eq!(decode(&bytes).unwrap(), p);
    }

    #[test]
    fn bit_writer_reader_round_trip() {
        let items: Vec<(u64, u32)> = (0..500u64)
            .map(|i| {
                let len = (i * 7 % 32) as u32 + 1;
                ((i * 0x9E37_79B9) & ((1u64 << len) - 1), len)
            })
            .collect();
        let total: u64 = items.iter().map(|&(_, l)| l as u64).sum();
        let mut out = vec![0u8; total.div_ceil(8) as usize];
        let mut w = BitWriter::new(&mut out);
        for &(v, len) in &items {
            w.put(v, len);
        }
        assert_eq!(w.finish(), out.len());
        let mut r = BitReader::new(&out);
        for &(v, len) in &items {
            assert_eq!(r.get(len), Some(v));
        }
        assert_eq!(r.bits_consumed(), total);
    }

    /// 4×2 frame, C = 1, κ = 0.25, pixels 1 (v = 1.0) and 6 (v = 0.5).
    fn tiny() -> (Image, [u32; 2]) {
        let mut data = vec![0.0f32; 8];
        data[1] = 1.0;
        data[6] = 0.5;
        (Image::new(1, 2, 4, data).unwrap(), [1, 6])
    }

    fn tiny_header(coding: u8, k: u8, bits: u8, index_len: u8) -> Vec<u8> {
        vec![
            b'B', b'H', b'U', b'S', // magic
            1,    // version
            coding, 0x02, 0x01, // index coding, UAV id 0x0102
            0x0D, 0x0C, 0x0B, 0x0A, // frame id 0x0A0B0C0D
            4, 0, 0, 0, // width
            2, 0, 0, 0, // height
            1, bits, 0, 0, // C, M, reserved
            0x00, 0x00, 0x80, 0x3E, // κ = 0.25
            2, 0, 0, 0, // n
            k, 0, 0, 0, // k, reserved
            index_len, 0, 0, 0, // L_i
        ]
    }

    #[test]
    fn hand_built_tiny_packets() {
        let (img, idx) = tiny();
        // Sizes: bitmap 1 byte; gaps 1, 4 → varint 2 bytes; Rice k = 1: 0 1 | 10 0 = 6 bits → 1 byte.
        assert_eq!(index_section_sizes(&idx, 8), (1, 2, 1, 1));

        // Automatic: bitmap wins the tie with Rice. Bits 1 and 6 → 0x42; values 255, 128.
        let mut expected = tiny_header(0, 0, 8, 1);
        expected.extend_from_slice(&[0x42, 0xFF, 0x80]);
        expected.extend_from_slice(&[0xA2, 0xE9, 0x62, 0xF8]);
        let bytes = encode(0x0102, 0x0A0B_0C0D, &img, &idx, 0.25, 8).unwrap();
        assert_eq!(bytes, expected);
        assert_eq!(crc32(&bytes[..bytes.len() - 4]), 0xF862_E9A2);

        let p = decode(&bytes).unwrap();
        assert_eq!(p.header.uav_id, 0x0102);
        assert_eq!(p.header.frame_id, 0x0A0B_0C0D);
        assert_eq!((p.header.width, p.header.height), (4, 2));
        assert_eq!(
            (p.header.channels, p.header.bits, p.header.count),
            (1, 8, 2)
        );
        assert_eq!(p.header.kappa, 0.25);
        assert_eq!(p.header.coding, IndexCoding::Bitmap);
        assert_eq!(p.indices, vec![1, 6]);
        assert_eq!(p.values, vec![255, 128]);
        assert_eq!(p.mask(), vec![0, 1, 0, 0, 0, 0, 1, 0]);
        assert_eq!(p.dequantized_values(), vec![1.0, 128.0 / 255.0]);
        assert_eq!(p.to_bytes().unwrap(), bytes);

        // Varint: gaps 1, 4 → 01 04.
        let mut expected = tiny_header(1, 0, 8, 2);
        expected.extend_from_slice(&[0x01, 0x04, 0xFF, 0x80]);
        expected.extend_from_slice(&[0x11, 0xCE, 0x0B, 0x5F]);
        let bytes = encode_with(
            0x0102,
            0x0A0B_0C0D,
            &img,
            &idx,
            0.25,
            8,
            Some(IndexCodingKind::DeltaVarint),
        )
        .unwrap();
        assert_eq!(bytes, expected);
        assert_eq!(decode(&bytes).unwrap().indices, vec![1, 6]);

        // Rice k = 1: gap 1 → 0 1, gap 4 → 110 0, padding 00 → 0x70. M = 12: 0xFFF, 0x800 → FF F8 00.
        let mut expected = tiny_header(2, 1, 12, 1);
        expected.extend_from_slice(&[0x70, 0xFF, 0xF8, 0x00]);
        expected.extend_from_slice(&[0xDA, 0x76, 0x0D, 0x51]);
        let bytes = encode_with(
            0x0102,
            0x0A0B_0C0D,
            &img,
            &idx,
            0.25,
            12,
            Some(IndexCodingKind::DeltaRice),
        )
        .unwrap();
        assert_eq!(bytes, expected);
        let p = decode(&bytes).unwrap();
        assert_eq!(p.header.coding, IndexCoding::DeltaRice { k: 1 });
        assert_eq!(p.indices, vec![1, 6]);
        assert_eq!(p.values, vec![0xFFF, 0x800]);
    }

    #[test]
    fn every_truncation_and_byte_mutation_of_a_tiny_packet_fails() {
        let (img, idx) = tiny();
        for kind in [
            IndexCodingKind::Bitmap,
            IndexCodingKind::DeltaVarint,
            IndexCodingKind::DeltaRice,
        ] {
            let bytes = encode_with(7, 9, &img, &idx, 0.25, 5, Some(kind)).unwrap();
            assert!(decode(&bytes).is_ok());
            for len in 0..bytes.len() {
                assert!(
                    decode(&bytes[..len]).is_err(),
                    "{kind:?} truncated to {len}"
                );
            }
            let mut longer = bytes.clone();
            longer.push(0);
            assert!(decode(&longer).is_err());
            for i in 0..bytes.len() {
                for x in 1..=255u8 {
                    let mut m = bytes.clone();
                    m[i] ^= x;
                    assert!(decode(&m).is_err(), "{kind:?} byte {i} ^ {x:#04x}");
                }
            }
        }
    }

    /// Rewrites the CRC after a deliberate change.
    fn fix_crc(b: &mut [u8]) {
        let body = b.len() - 4;
        let crc = crc32(&b[..body]);
        b[body..].copy_from_slice(&crc.to_le_bytes());
    }

    fn expect_err(b: &[u8], what: &str) {
        match decode(b) {
            Err(SparseError::Packet(msg)) => assert!(msg.contains(what), "{msg:?} lacks {what:?}"),
            other => panic!("expected a packet error with {what:?}, got {other:?}"),
        }
    }

    #[test]
    fn semantic_violations_with_a_valid_crc_are_rejected() {
        let (img, idx) = tiny();
        let bitmap = encode(1, 2, &img, &idx, 0.25, 8).unwrap();
        let edit = |base: &[u8], f: &dyn Fn(&mut Vec<u8>)| {
            let mut b = base.to_vec();
            f(&mut b);
            fix_crc(&mut b);
            b
        };
        expect_err(&edit(&bitmap, &|b| b[4] = 2), "version");
        expect_err(&edit(&bitmap, &|b| b[5] = 3), "coding");
        expect_err(&edit(&bitmap, &|b| b[22] = 1), "reserved");
        expect_err(&edit(&bitmap, &|b| b[35] = 1), "reserved");
        expect_err(&edit(&bitmap, &|b| b[32] = 1), "non-Rice");
        expect_err(&edit(&bitmap, &|b| b[12] = 0), "empty");
        expect_err(&edit(&bitmap, &|b| b[20] = 5), "channels");
        expect_err(&edit(&bitmap, &|b| b[21] = 17), "bits");
        expect_err(
            &edit(&bitmap, &|b| {
                b[24..28].copy_from_slice(&1.5f32.to_le_bytes())
            }),
            "κ",
        );
        expect_err(
            &edit(&bitmap, &|b| {
                b[24..28].copy_from_slice(&f32::NAN.to_le_bytes())
            }),
            "κ",
        );
        expect_err(
            &edit(&bitmap, &|b| b[24..28].copy_from_slice(&0f32.to_le_bytes())),
            "κ",
        );
        expect_err(&edit(&bitmap, &|b| b[28] = 9), "count");
        expect_err(&edit(&bitmap, &|b| b[28] = 0), "count");
        expect_err(&edit(&bitmap, &|b| b[40] = 0x43), "more than 2");
        expect_err(&edit(&bitmap, &|b| b[40] = 0x40), "bitmap has 1 pixels set");
        expect_err(&edit(&bitmap, &|b| b[36] = 2), "bitmap section");
        // 3×3 frame: bitmap of 2 bytes with 7 padding bits.
        let img9 = Image::zeros(1, 3, 3);
        let b9 = encode_with(0, 0, &img9, &[0, 8], 1.0, 8, Some(IndexCodingKind::Bitmap)).unwrap();
        expect_err(&edit(&b9, &|b| b[41] = 0b11), "padding");
        expect_err(&edit(&b9, &|b| b[40] = 0b11), "more than 2");

        let varint = encode_with(
            1,
            2,
            &img,
            &idx,
            0.25,
            8,
            Some(IndexCodingKind::DeltaVarint),
        )
        .unwrap();
        // Gap 4 → 0x84 0x00 (non-minimal), with L_i and the length grown by one.
        let mut nm = varint[..HEADER_LEN].to_vec();
        nm[36] = 3;
        nm.extend_from_slice(&[0x01, 0x84, 0x00, 0xFF, 0x80, 0, 0, 0, 0]);
        fix_crc(&mut nm);
        expect_err(&nm, "minimal");
        // Gap 6 → index 8 outside the 8 pixels.
        expect_err(&edit(&varint, &|b| b[41] = 6), "outside");
        // Continuation at the end of the section.
        expect_err(&edit(&varint, &|b| b[41] = 0x84), "ends inside");

        let rice =
            encode_with(1, 2, &img, &idx, 0.25, 8, Some(IndexCodingKind::DeltaRice)).unwrap();
        // 0x70 = 01 1100 00; set a padding bit.
        expect_err(&edit(&rice, &|b| b[40] = 0x71), "padding");
        // 0x7C = 01 11110 0: second gap gets quotient 4 → gap 8, index 10.
        expect_err(&edit(&rice, &|b| b[40] = 0x7C), "too large");
        // Quotient run past q_max = (8 − 1) >> 1.
        expect_err(&edit(&rice, &|b| b[40] = 0x7F), "too large");
        // Count 4 (values grown to 4 bytes): 01 | 1100 | 00 | end of section inside gap 3.
        let mut short = rice[..HEADER_LEN].to_vec();
        short[28] = 4;
        short.extend_from_slice(&[0x70, 0xFF, 0x80, 0, 0, 0, 0, 0, 0]);
        fix_crc(&mut short);
        expect_err(&short, "ends inside gap 3");
        // Count 3 decodes: the third gap is the padding "00" → gap 0 → index 7.
        short[28] = 3;
        short.remove(HEADER_LEN + 3);
        fix_crc(&mut short);
        assert_eq!(decode(&short).unwrap().indices, vec![1, 6, 7]);
        // k beyond 31.
        expect_err(&edit(&rice, &|b| b[32] = 32), "Rice parameter");

        // Value padding (M = 5, one channel, two values → 10 bits, 6 padding bits).
        let v5 = encode(1, 2, &img, &idx, 0.25, 5).unwrap();
        let last = v5.len() - 5;
        expect_err(&edit(&v5, &|b| b[last] |= 1), "value padding");
        // CRC itself.
        let mut c = bitmap.clone();
        let end = c.len() - 1;
        c[end] ^= 1;
        expect_err(&c, "CRC");
        // Trailing byte.
        let mut t = bitmap.clone();
        t.push(0);
        expect_err(&t, "implies");
    }

    #[test]
    fn the_receiver_refuses_frames_above_its_limit() {
        // A valid 49-byte packet declaring 16384×16384×4 (one kept pixel): the format allows it,
        // the default receiver does not, before anything X·Y-sized exists.
        let packet = |width: u32, height: u32| Packet {
            header: PacketHeader {
                uav_id: 0,
                frame_id: 0,
                width,
                height,
                channels: 4,
                bits: 8,
                kappa: 1e-6,
                count: 1,
                coding: IndexCoding::DeltaVarint,
            },
            indices: vec![0],
            values: vec![1, 2, 3, 4],
        };
        let bomb = encode_packet(&packet(16384, 16384)).unwrap();
        assert_eq!(bomb.len(), 49);
        expect_err(&bomb, "receiver's limit of 2097152");
        let open = DecodeLimits {
            max_pixels: MAX_PIXELS,
        };
        assert_eq!(decode_with(&bomb, &open).unwrap(), packet(16384, 16384));
        // The largest real frames pass by default; one pixel more than the limit does not.
        let hd = encode_packet(&packet(1920, 1080)).unwrap();
        assert_eq!(decode(&hd).unwrap(), packet(1920, 1080));
        let over = encode_packet(&packet(2049, 1024)).unwrap();
        expect_err(&over, "2098176 pixels");
        let tight = DecodeLimits { max_pixels: 1000 };
        assert!(decode_with(&hd, &tight).is_err());
    }

    #[test]
    fn huge_claims_fail_fast() {
        // n = 4e9 in a 100-byte buffer, a 2^28-pixel frame, delta codings.
        for coding in [1u8, 2] {
            let mut b = vec![0u8; 100];
            b[..4].copy_from_slice(&MAGIC);
            b[4] = 1;
            b[5] = coding;
            b[12..16].copy_from_slice(&16384u32.to_le_bytes());
            b[16..20].copy_from_slice(&16384u32.to_le_bytes());
            b[20] = 4;
            b[21] = 16;
            b[24..28].copy_from_slice(&1.0f32.to_le_bytes());
            b[28..32].copy_from_slice(&4_000_000_000u32.to_le_bytes());
            b[36..40].copy_from_slice(&56u32.to_le_bytes());
            expect_err(&b, "count");
            b[28..32].copy_from_slice(&(1u32 << 28).to_le_bytes());
            assert!(decode(&b).is_err());
            b[36..40].copy_from_slice(&u32::MAX.to_le_bytes());
            assert!(decode(&b).is_err());
        }
        // More than 2^28 pixels.
        let mut b = vec![0u8; 100];
        b[..4].copy_from_slice(&MAGIC);
        b[4] = 1;
        b[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        b[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
        expect_err(&b, "2^28");
    }

    #[test]
    fn encode_rejects_bad_input() {
        let img = Image::zeros(3, 2, 4);
        let ok = |idx: &[u32], kappa: f32, bits: u8| encode(0, 0, &img, idx, kappa, bits).is_ok();
        assert!(ok(&[0, 7], 0.25, 8));
        assert!(!ok(&[], 0.25, 8));
        assert!(!ok(&[3, 3], 0.25, 8));
        assert!(!ok(&[4, 3], 0.25, 8));
        assert!(!ok(&[8], 0.25, 8));
        assert!(!ok(&[1], 0.0, 8));
        assert!(!ok(&[1], f32::NAN, 8));
        assert!(!ok(&[1], 0.5, 0));
        assert!(!ok(&[1], 0.5, 17));
        assert!(encode(0, 0, &Image::zeros(5, 1, 1), &[0], 1.0, 8).is_err());
        let p = Packet {
            header: PacketHeader {
                uav_id: 0,
                frame_id: 0,
                width: 2,
                height: 1,
                channels: 1,
                bits: 4,
                kappa: 1.0,
                count: 1,
                coding: IndexCoding::Bitmap,
            },
            indices: vec![1],
            values: vec![16],
        };
        assert!(encode_packet(&p).is_err());
        assert!(encode_packet(&Packet {
            values: vec![15],
            ..p.clone()
        })
        .is_ok());
        assert!(encode_packet(&Packet {
            values: vec![1, 2],
            ..p.clone()
        })
        .is_err());
    }

    #[test]
    fn quantize_is_exact_and_inverse() {
        for bits in 1..=16u8 {
            let max = (1u32 << bits) - 1;
            for q in 0..=max {
                let q = q as u16;
                assert_eq!(
                    quantize(dequantize(q, bits), bits),
                    q,
                    "M = {bits}, q = {q}"
                );
            }
        }
        for k in 0..=255u16 {
            assert_eq!(quantize(k as f32 / 255.0, 8), k);
        }
        assert_eq!(quantize(-1.0, 8), 0);
        assert_eq!(quantize(2.0, 8), 255);
        assert_eq!(quantize(f32::NAN, 8), 0);
        assert_eq!(quantize(0.5, 1), 1);
        assert_eq!(quantize(0.499, 1), 0);
    }

    /// Bit-by-bit reference decoder of a Rice section.
    fn rice_reference(section: &[u8], pixels: u64, n: usize, k: u32) -> Option<Vec<u32>> {
        let bit = |i: usize| section.get(i / 8).map(|b| b >> (7 - i % 8) & 1);
        let mut pos = 0usize;
        let mut next = 0u64;
        let mut out = Vec::new();
        for _ in 0..n {
            let mut q = 0u64;
            while bit(pos)? == 1 {
                q += 1;
                pos += 1;
            }
            pos += 1;
            let mut low = 0u64;
            for _ in 0..k {
                low = low << 1 | bit(pos)? as u64;
                pos += 1;
            }
            let p = next + (q << k | low);
            if p >= pixels {
                return None;
            }
            out.push(p as u32);
            next = p + 1;
        }
        let padding_zero = (pos..section.len() * 8).all(|i| bit(i) == Some(0));
        (pos.div_ceil(8) == section.len() && padding_zero).then_some(out)
    }

    #[test]
    fn rice_decoder_matches_a_bitwise_reference() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut accepted = 0;
        for case in 0..20_000 {
            let k = rng.gen_range(0..=6u32);
            let pixels = rng.gen_range(1..3000u64);
            let n = rng.gen_range(1..60usize);
            let section: Vec<u8> = if case % 2 == 0 {
                // A valid stream of random gaps, sometimes with one bit flipped or cut short.
                let mut idx = Vec::new();
                let mut p = rng.gen_range(0..8u64);
                while idx.len() < n && p < pixels {
                    idx.push(p as u32);
                    p += 1 + rng.gen_range(0..(4u64 << k));
                }
                if idx.is_empty() {
                    continue;
                }
                let stats = gap_stats(&idx);
                let mut sec = vec![0u8; stats.rice_bits(k as u8).div_ceil(8) as usize];
                let mut w = BitWriter::new(&mut sec);
                for g in gaps(&idx) {
                    w.put_unary(g as u64 >> k);
                    w.put(g as u64, k);
                }
                w.finish();
                match rng.gen_range(0..4) {
                    0 => {
                        let i = rng.gen_range(0..sec.len() * 8);
                        sec[i / 8] ^= 0x80 >> (i % 8);
                    }
                    1 if sec.len() > 1 => {
                        sec.pop();
                    }
                    _ => {}
                }
                let n = if rng.gen_bool(0.8) {
                    idx.len()
                } else {
                    rng.gen_range(1..60)
                };
                let got = decode_rice(&sec, pixels, n as u64, k).ok();
                let want = rice_reference(&sec, pixels, n, k);
                assert_eq!(
                    got, want,
                    "case {case}: k {k}, pixels {pixels}, n {n}, {sec:02x?}"
                );
                accepted += usize::from(got.is_some());
                continue;
            } else {
                // Noise with few one-bits, so that short codes abound.
                (0..rng.gen_range(1..24))
                    .map(|_| (0..8).fold(0u8, |b, _| b << 1 | u8::from(rng.gen_bool(0.3))))
                    .collect()
            };
            let got = decode_rice(&section, pixels, n as u64, k).ok();
            let want = rice_reference(&section, pixels, n, k);
            assert_eq!(
                got, want,
                "case {case}: k {k}, pixels {pixels}, n {n}, {section:02x?}"
            );
            accepted += usize::from(got.is_some());
        }
        assert!(accepted > 2_000, "only {accepted} streams accepted");
    }

    #[test]
    fn rice_k_choice_minimises_bits() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for case in 0..200 {
            // Gap scales from dense to a handful of pixels in 2^28.
            let scale = 1u32 << (case % 29);
            let n = rng.gen_range(1..300);
            let mut idx = Vec::with_capacity(n);
            let mut p = 0u64;
            for _ in 0..n {
                p += rng.gen_range(0..scale) as u64 + u64::from(!idx.is_empty());
                if p >= MAX_PIXELS {
                    break;
                }
                idx.push(p as u32);
            }
            let stats = gap_stats(&idx);
            let direct =
                |kk: u8| -> u64 { gaps(&idx).map(|g| (g as u64 >> kk) + 1 + kk as u64).sum() };
            let (k, bytes) = stats.best_rice();
            let brute = (0..=31u8).min_by_key(|&kk| (direct(kk), kk)).unwrap();
            assert_eq!(k, brute, "case {case}");
            for kk in 0..=31u8 {
                assert_eq!(stats.rice_bits(kk), direct(kk));
            }
            assert_eq!(bytes, direct(k).div_ceil(8));
            let varint: u64 = gaps(&idx)
                .map(|mut g| {
                    let mut len = 1;
                    while g >= 0x80 {
                        g >>= 7;
                        len += 1;
                    }
                    len
                })
                .sum();
            assert_eq!(stats.varint_bytes, varint);
        }
    }
}
