//! Encoding: validates the header and indices, then writes the packet in one exactly sized
//! allocation.

use super::bits::BitWriter;
use super::crc::crc32;
use super::size::{bitmap_len, gap_stats, gap_stats_increasing, gaps, value_section_len};
use super::{
    max_code, quantize_with, IndexCoding, IndexCodingKind, Packet, PacketHeader, CRC_LEN,
    HEADER_LEN, MAGIC, MAX_PIXELS, MAX_RICE_K, VERSION,
};
use crate::image::Image;
use crate::SparseError;

fn bad(msg: impl Into<String>) -> SparseError {
    SparseError::Packet(msg.into())
}

/// Checks the header fields that both sides require; returns X·Y.
pub(super) fn check_header(h: &PacketHeader) -> Result<u64, String> {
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
#[inline(always)]
fn check_indices(indices: &[u32], pixels: u64) -> Result<(), String> {
    // One branch-free pass (vectorised); the position only when it fails.
    let increasing = indices
        .iter()
        .zip(indices.iter().skip(1))
        .fold(true, |ok, (&a, &b)| ok & (a < b));
    if !increasing {
        let i = indices.windows(2).position(|w| w[0] >= w[1]).unwrap_or(0);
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
/// `SIMD`: with the AVX2 value packing (only where the CPU has it; the bytes are the same).
#[inline(always)]
fn write_packet<const SIMD: bool>(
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
            #[cfg(target_arch = "x86_64")]
            if SIMD {
                // SAFETY: SIMD is set only when the CPU has AVX2 and BMI2.
                unsafe { write_rice_simd(section, indices, k as u32) }
            } else {
                write_rice(section, indices, k as u32)
            }
            #[cfg(not(target_arch = "x86_64"))]
            write_rice(section, indices, k as u32)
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
        1 => pack_values::<1, SIMD>(section, h.bits, indices, values),
        2 => pack_values::<2, SIMD>(section, h.bits, indices, values),
        3 => pack_values::<3, SIMD>(section, h.bits, indices, values),
        _ => pack_values::<4, SIMD>(section, h.bits, indices, values),
    }

    let crc = crc32(&out[..body]);
    out[body..].copy_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Writes the Golomb–Rice stream of the gaps of `indices` (parameter k ≤ 31) into `section`, which
/// holds exactly its bytes; returns the bytes written.
///
/// Codes are added MSB-first to a 64-bit accumulator, and its upper 32 bits go out whenever they
/// are full: a code of ≤ 32 bits (quotient, stop bit and remainder) is one shift and one OR.
#[inline(never)]
fn write_rice(section: &mut [u8], indices: &[u32], k: u32) -> usize {
    write_rice_impl(section, indices, k)
}

/// [`write_rice`] compiled for AVX2 and BMI2 (the same bytes).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2")]
#[inline(never)]
unsafe fn write_rice_simd(section: &mut [u8], indices: &[u32], k: u32) -> usize {
    write_rice_impl(section, indices, k)
}

#[inline(always)]
fn write_rice_impl(section: &mut [u8], indices: &[u32], k: u32) -> usize {
    struct Acc<'a> {
        out: &'a mut [u8],
        pos: usize,
        /// Pending bits, left-aligned; `n < 32` between calls.
        bits: u64,
        n: u32,
    }
    impl Acc<'_> {
        /// Appends the `len` ≤ 32 low bits of `v` (which has no bits above them).
        #[inline(always)]
        fn put(&mut self, v: u64, len: u32) {
            // n + len ≤ 63, so the shift is in 1..=64 − len.
            self.bits |= v << (64 - self.n - len);
            self.n += len;
            if self.n >= 32 {
                let word = ((self.bits >> 32) as u32).to_be_bytes();
                self.out[self.pos..self.pos + 4].copy_from_slice(&word);
                self.pos += 4;
                self.bits <<= 32;
                self.n -= 32;
            }
        }
    }
    let mut acc = Acc {
        out: section,
        pos: 0,
        bits: 0,
        n: 0,
    };
    let low_mask = (1u64 << k) - 1;
    let put_long = |acc: &mut Acc<'_>, g: u64| {
        let mut ones = g >> k;
        while ones > 0 {
            let run = ones.min(31);
            acc.put((1u64 << run) - 1, run as u32);
            ones -= run;
        }
        acc.put(g & low_mask, 1 + k);
    };
    // A chunk at a time: first every gap's code and length (no loop-carried state, so
    // vectorised; a length over 32 marks a long code), then the codes two at a time, joined into
    // one put when they fit 32 bits together (nearly always).
    const CHUNK: usize = 256;
    let (mut gaps, mut codes, mut lens) = ([0u32; CHUNK], [0u32; CHUNK], [0u32; CHUNK]);
    let mut prev = 0u32; // p_{i−1} + 1
    for chunk in indices.chunks(CHUNK) {
        let m = chunk.len();
        gaps[0] = chunk[0].wrapping_sub(prev);
        for ((g, &a), &b) in gaps[1..m].iter_mut().zip(chunk).zip(&chunk[1..]) {
            *g = b.wrapping_sub(a).wrapping_sub(1);
        }
        prev = chunk[m - 1].wrapping_add(1);
        for ((&g, c), l) in gaps[..m].iter().zip(&mut codes[..m]).zip(&mut lens[..m]) {
            let q = g >> k;
            *l = q.min(63) + 1 + k;
            // Exact whenever the length is ≤ 32 (then q ≤ 31 − k).
            *c = (1u32.wrapping_shl(q).wrapping_sub(1)).wrapping_shl(k + 1) | (g & low_mask as u32);
        }
        let put = |acc: &mut Acc<'_>, i: usize| {
            if lens[i] <= 32 {
                acc.put(codes[i] as u64, lens[i]);
            } else {
                put_long(acc, gaps[i] as u64);
            }
        };
        let mut i = 0;
        while i + 1 < m {
            let (l0, l1) = (lens[i], lens[i + 1]);
            if l0 + l1 <= 32 {
                acc.put(((codes[i] as u64) << l1) | codes[i + 1] as u64, l0 + l1);
            } else {
                put(&mut acc, i);
                put(&mut acc, i + 1);
            }
            i += 2;
        }
        if i < m {
            put(&mut acc, i);
        }
    }
    let Acc {
        out,
        mut pos,
        bits,
        n,
    } = acc;
    for b in bits.to_be_bytes().iter().take(n.div_ceil(8) as usize) {
        out[pos] = *b;
        pos += 1;
    }
    pos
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
#[inline(always)]
fn pack_values<const C: usize, const SIMD: bool>(
    section: &mut [u8],
    bits: u8,
    indices: &[u32],
    values: Values<'_>,
) {
    match values {
        Values::Image { image, max } => {
            let planes: [&[f32]; C] = std::array::from_fn(|c| image.plane(c));
            #[cfg(target_arch = "x86_64")]
            if SIMD && bits == 8 {
                // SAFETY: SIMD is set only when the CPU has AVX2; the indices are < X·Y (checked).
                let done = unsafe { simd::pack8::<C>(section, indices, planes, max) };
                let (section, indices) = (&mut section[done * C..], &indices[done..]);
                pack_with::<C>(section, bits, indices, |_, p| {
                    std::array::from_fn(|c| quantize_with(planes[c][p as usize], max))
                });
                return;
            }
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
    let args = EncodeArgs(uav_id, frame_id, image, indices, kappa, bits, coding);
    #[cfg(target_arch = "x86_64")]
    {
        if simd::available() {
            // SAFETY: the CPU has the features `encode_simd` is compiled for (checked above).
            return unsafe { encode_simd(args) };
        }
    }
    encode_impl::<false>(args)
}

/// The arguments of [`encode_with`] in its order (`uav_id`, `frame_id`, `image`, `indices`,
/// `kappa`, `bits`, `coding`), as one value for its portable and AVX2 builds.
#[derive(Clone, Copy)]
struct EncodeArgs<'a>(
    u16,
    u32,
    &'a Image,
    &'a [u32],
    f32,
    u8,
    Option<IndexCodingKind>,
);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
unsafe fn encode_simd(args: EncodeArgs<'_>) -> Result<Vec<u8>, SparseError> {
    encode_impl::<true>(args)
}

/// [`encode_with`]; `SIMD`: compiled for AVX2 (only where the CPU has it; the bytes are the same).
#[inline(always)]
fn encode_impl<const SIMD: bool>(args: EncodeArgs<'_>) -> Result<Vec<u8>, SparseError> {
    let EncodeArgs(uav_id, frame_id, image, indices, kappa, bits, coding) = args;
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

    // Checked above: strictly increasing, below X·Y ≤ 2^28.
    let stats = gap_stats_increasing(indices);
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
    write_packet::<SIMD>(&header, indices, index_len as usize, values)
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
    write_packet::<false>(
        h,
        &packet.indices,
        index_len as usize,
        Values::Quantised(&packet.values),
    )
}

/// The AVX2 value packing of 8-bit values: eight kept pixels at a time, gathered from the planes,
/// quantised in f64 exactly as [`quantize_with`] does, and interleaved pixel-major by byte
/// shuffles.
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    /// Whether the CPU has everything `encode_simd` is compiled for.
    pub(super) fn available() -> bool {
        std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("bmi1")
            && std::is_x86_feature_detected!("bmi2")
            && std::is_x86_feature_detected!("lzcnt")
            && std::is_x86_feature_detected!("popcnt")
    }

    /// Byte shuffles that interleave eight pixels of C ≤ 4 channels: for C, output half h (bytes
    /// 16h..16h + 16 of the 8·C) takes byte j = 8·C' + i (channel C' < 2 of pixel i) from
    /// A = [c0 | c1] and from B = [c2 | c3] (0x80: none).
    const fn shuffles(c: usize) -> [[[u8; 16]; 2]; 2] {
        let mut t = [[[0x80u8; 16]; 2]; 2];
        let mut j = 0;
        while j < 8 * c {
            let (i, ch) = (j / c, j % c);
            let src = if ch < 2 { 0 } else { 1 };
            t[src][j / 16][j % 16] = ((ch % 2) * 8 + i) as u8;
            j += 1;
        }
        t
    }
    static SHUFFLES: [[[[u8; 16]; 2]; 2]; 5] = [
        shuffles(0),
        shuffles(1),
        shuffles(2),
        shuffles(3),
        shuffles(4),
    ];

    /// q = ⌊clamp(v, 0, 1)·max + 0.5⌋ of eight gathered values, as eight bytes (low half).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn quantize8(plane: &[f32], idx: __m256i, max: __m256d) -> __m128i {
        let v = _mm256_i32gather_ps::<4>(plane.as_ptr(), idx);
        // max_ps(NaN, 0) is 0, as the scalar clamp-then-saturating-cast gives for NaN.
        let v = _mm256_min_ps(_mm256_max_ps(v, _mm256_setzero_ps()), _mm256_set1_ps(1.0));
        let half = _mm256_set1_pd(0.5);
        let lo = _mm256_add_pd(
            _mm256_mul_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(v)), max),
            half,
        );
        let hi = _mm256_add_pd(
            _mm256_mul_pd(_mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v)), max),
            half,
        );
        let q = _mm_packus_epi32(_mm256_cvttpd_epi32(lo), _mm256_cvttpd_epi32(hi));
        _mm_packus_epi16(q, q)
    }

    /// Packs the 8-bit values of the leading multiple of 8 of `indices` into `section` (n·C bytes);
    /// returns the pixels done.
    ///
    /// # Safety
    /// The CPU must support AVX2, every index must be < every plane's length, and 2^M − 1 = `max`
    /// must be 255.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn pack8<const C: usize>(
        section: &mut [u8],
        indices: &[u32],
        planes: [&[f32]; C],
        max: f64,
    ) -> usize {
        let done = indices.len() / 8 * 8;
        assert!(section.len() >= done * C && (1..=4).contains(&C));
        let max = _mm256_set1_pd(max);
        let t = &SHUFFLES[C];
        let shuffle = |src: usize, half: usize| _mm_loadu_si128(t[src][half].as_ptr().cast());
        let (a0, a1, b0, b1) = (shuffle(0, 0), shuffle(0, 1), shuffle(1, 0), shuffle(1, 1));
        for (i, (chunk, dst)) in indices[..done]
            .chunks_exact(8)
            .zip(section.chunks_exact_mut(8 * C))
            .enumerate()
        {
            // The pixels four chunks ahead into the cache (the gathers wait on their lines).
            if let Some(&ahead) = indices.get(8 * i + 32) {
                for plane in planes {
                    _mm_prefetch::<_MM_HINT_T0>(plane.as_ptr().add(ahead as usize).cast());
                }
            }
            let idx = _mm256_loadu_si256(chunk.as_ptr().cast());
            let mut q = [_mm_setzero_si128(); 4];
            for (q, plane) in q.iter_mut().zip(planes) {
                *q = quantize8(plane, idx, max);
            }
            let a = _mm_unpacklo_epi64(q[0], q[1]);
            let b = _mm_unpacklo_epi64(q[2], q[3]);
            let lo = _mm_or_si128(_mm_shuffle_epi8(a, a0), _mm_shuffle_epi8(b, b0));
            let hi = _mm_or_si128(_mm_shuffle_epi8(a, a1), _mm_shuffle_epi8(b, b1));
            let mut bytes = [0u8; 32];
            _mm_storeu_si128(bytes.as_mut_ptr().cast(), lo);
            _mm_storeu_si128(bytes.as_mut_ptr().add(16).cast(), hi);
            dst.copy_from_slice(&bytes[..8 * C]);
        }
        done
    }
}

#[cfg(test)]
mod simd_tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn portable_and_simd_encoders_write_the_same_bytes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        for case in 0..200 {
            let (c, h, w) = (
                rng.gen_range(1..=4),
                rng.gen_range(1..30),
                rng.gen_range(1..60),
            );
            let data = (0..c * h * w)
                .map(|i| match i % 11 {
                    0 => -0.25,
                    1 => 1.5,
                    2 => -0.0,
                    _ => rng.gen::<f32>(),
                })
                .collect();
            let image = Image::new(c, h, w, data).unwrap();
            let density = [0.01, 0.2, 0.7, 1.0][case % 4];
            let mut indices: Vec<u32> = (0..(h * w) as u32)
                .filter(|_| rng.gen_bool(density))
                .collect();
            if indices.is_empty() {
                indices.push(0);
            }
            let bits = if case % 2 == 0 {
                8
            } else {
                rng.gen_range(1..=16)
            };
            for coding in [
                None,
                Some(IndexCodingKind::Bitmap),
                Some(IndexCodingKind::DeltaVarint),
                Some(IndexCodingKind::DeltaRice),
            ] {
                let simd = encode_with(1, 2, &image, &indices, 0.5, bits, coding).unwrap();
                let portable =
                    encode_impl::<false>(EncodeArgs(1, 2, &image, &indices, 0.5, bits, coding))
                        .unwrap();
                assert_eq!(simd, portable, "case {case}, {coding:?}");
            }
        }
    }
}
