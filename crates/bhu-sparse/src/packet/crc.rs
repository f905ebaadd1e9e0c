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
