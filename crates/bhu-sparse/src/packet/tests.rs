//! Unit tests of the wire format: known bit patterns, hand-built packets, every mutation of a
//! tiny packet rejected, and the fast paths checked against references.

use super::bits::{BitReader, BitWriter};
use super::crc::CRC_TABLES;
use super::decode::{decode_rice, le_u32};
use super::size::{gap_stats, gaps};
use super::*;
use crate::image::Image;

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

    // The same packet with its index coding forced.
    let forced =
        |bits, kind| encode_with(0x0102, 0x0A0B_0C0D, &img, &idx, 0.25, bits, Some(kind)).unwrap();

    // Varint: gaps 1, 4 → 01 04.
    let mut expected = tiny_header(1, 0, 8, 2);
    expected.extend_from_slice(&[0x01, 0x04, 0xFF, 0x80]);
    expected.extend_from_slice(&[0x11, 0xCE, 0x0B, 0x5F]);
    let bytes = forced(8, IndexCodingKind::DeltaVarint);
    assert_eq!(bytes, expected);
    assert_eq!(decode(&bytes).unwrap().indices, vec![1, 6]);

    // Rice k = 1: gap 1 → 0 1, gap 4 → 110 0, padding 00 → 0x70. M = 12: 0xFFF, 0x800 → FF F8 00.
    let mut expected = tiny_header(2, 1, 12, 1);
    expected.extend_from_slice(&[0x70, 0xFF, 0xF8, 0x00]);
    expected.extend_from_slice(&[0xDA, 0x76, 0x0D, 0x51]);
    let bytes = forced(12, IndexCodingKind::DeltaRice);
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

    let rice = encode_with(1, 2, &img, &idx, 0.25, 8, Some(IndexCodingKind::DeltaRice)).unwrap();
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
        let direct = |kk: u8| -> u64 { gaps(&idx).map(|g| (g as u64 >> kk) + 1 + kk as u64).sum() };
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
