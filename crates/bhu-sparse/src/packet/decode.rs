//! Decoding: validates everything the module docs list and never panics, whatever the bytes.

use super::bits::BitReader;
use super::crc::crc32;
use super::encode::check_header;
use super::{
    DecodeLimits, IndexCoding, Packet, PacketHeader, CRC_LEN, HEADER_LEN, MAGIC, MAX_RICE_K,
    VERSION,
};
use crate::SparseError;

fn le_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

pub(super) fn le_u32(b: &[u8], at: usize) -> u32 {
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

pub(super) fn decode_rice(section: &[u8], pixels: u64, n: u64, k: u32) -> Result<Vec<u32>, String> {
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
