//! CRC-32 (IEEE), slicing-by-16 with tables built at compile time: the packet trailer, verified
//! before any section is decoded.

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

pub(super) static CRC_TABLES: [[u32; 256]; CRC_SLICES] = crc_tables();

/// CRC-32 (IEEE 802.3: reflected, polynomial 0xEDB88320, init and xorout 0xFFFFFFFF).
///
/// Carry-less multiplication folding (PCLMULQDQ) over the leading multiple of 16 bytes where the
/// CPU has it, then table-driven, 16 bytes per step (slicing-by-16), bytewise for the tail.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    let mut rest = bytes;
    #[cfg(target_arch = "x86_64")]
    {
        if bytes.len() >= 64
            && std::is_x86_feature_detected!("pclmulqdq")
            && std::is_x86_feature_detected!("sse4.1")
        {
            let folded = bytes.len() & !15;
            // SAFETY: the CPU supports PCLMULQDQ and SSE4.1 (checked above); ≥ 64 bytes, a
            // multiple of 16.
            crc = unsafe { clmul::fold(&bytes[..folded], crc) };
            rest = &bytes[folded..];
        }
    }
    !table_update(crc, rest)
}

/// The running (pre-inversion) CRC after `bytes`, from the tables.
fn table_update(mut crc: u32, bytes: &[u8]) -> u32 {
    let t = &CRC_TABLES;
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
    crc
}

/// Folding with carry-less multiplication (Gopal et al., "Fast CRC computation for generic
/// polynomials using PCLMULQDQ instruction", Intel 2009), in the bit-reflected domain of the
/// IEEE polynomial: four 128-bit lanes fold 64 bytes at a time, then into one lane, 16 bytes at a
/// time, and a Barrett reduction gives the 32-bit remainder.
#[cfg(target_arch = "x86_64")]
mod clmul {
    use std::arch::x86_64::*;

    /// The running CRC after `bytes` (≥ 64 bytes, a multiple of 16), from the running CRC `crc`.
    ///
    /// # Safety
    /// The CPU must support PCLMULQDQ and SSE4.1.
    #[target_feature(enable = "pclmulqdq,sse4.1")]
    pub(super) unsafe fn fold(bytes: &[u8], crc: u32) -> u32 {
        assert!(bytes.len() >= 64 && bytes.len() & 15 == 0);
        let k1k2 = _mm_set_epi64x(0x01_c6e4_1596, 0x01_5444_2bd4);
        let k3k4 = _mm_set_epi64x(0x00_ccaa_009e, 0x01_7519_97d0);
        let k5 = _mm_set_epi64x(0, 0x01_63cd_6124);
        let poly = _mm_set_epi64x(0x01_f701_1641, 0x01_db71_0641);
        let load = |i: usize| _mm_loadu_si128(bytes.as_ptr().add(i).cast());
        let fold16 = |x: __m128i, k: __m128i, next: __m128i| {
            let lo = _mm_clmulepi64_si128::<0x00>(x, k);
            let hi = _mm_clmulepi64_si128::<0x11>(x, k);
            _mm_xor_si128(_mm_xor_si128(hi, lo), next)
        };
        let mut x1 = _mm_xor_si128(load(0), _mm_cvtsi32_si128(crc as i32));
        let (mut x2, mut x3, mut x4) = (load(16), load(32), load(48));
        let mut at = 64;
        while bytes.len() - at >= 64 {
            x1 = fold16(x1, k1k2, load(at));
            x2 = fold16(x2, k1k2, load(at + 16));
            x3 = fold16(x3, k1k2, load(at + 32));
            x4 = fold16(x4, k1k2, load(at + 48));
            at += 64;
        }
        x1 = fold16(x1, k3k4, x2);
        x1 = fold16(x1, k3k4, x3);
        x1 = fold16(x1, k3k4, x4);
        while at < bytes.len() {
            x1 = fold16(x1, k3k4, load(at));
            at += 16;
        }
        // 128 → 64 bits.
        let low32 = _mm_setr_epi32(!0, 0, !0, 0);
        let x2 = _mm_clmulepi64_si128::<0x10>(x1, k3k4);
        let x1 = _mm_xor_si128(_mm_srli_si128::<8>(x1), x2);
        let x2 = _mm_srli_si128::<4>(x1);
        let x1 = _mm_and_si128(x1, low32);
        let x1 = _mm_xor_si128(_mm_clmulepi64_si128::<0x00>(x1, k5), x2);
        // Barrett reduction to 32 bits.
        let x2 = _mm_and_si128(x1, low32);
        let x2 = _mm_clmulepi64_si128::<0x10>(x2, poly);
        let x2 = _mm_and_si128(x2, low32);
        let x2 = _mm_clmulepi64_si128::<0x00>(x2, poly);
        let x1 = _mm_xor_si128(x1, x2);
        _mm_extract_epi32::<1>(x1) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folding_agrees_with_the_tables_at_every_length() {
        let data: Vec<u8> = (0..3001u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect();
        for len in (0..300).chain([1023, 1024, 1025, 2047, 3000]) {
            let want = !table_update(0xFFFF_FFFF, &data[..len]);
            assert_eq!(crc32(&data[..len]), want, "length {len}");
            assert_eq!(
                crc32(&data[1..=len]),
                !table_update(!0, &data[1..=len]),
                "offset {len}"
            );
        }
    }
}
