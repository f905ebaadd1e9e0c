//! Encoding: validates the header and indices, then writes the packet in one exactly sized
//! allocation.

use super::bits::BitWriter;
use super::crc::crc32;
use super::size::{bitmap_len, gap_stats, gaps, value_section_len};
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
