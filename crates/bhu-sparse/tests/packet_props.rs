//! Property tests of the packet wire format (`bhu_sparse::packet`).

use bhu_sparse::image::Image;
use bhu_sparse::packet::{
    crc32, decode, dequantize, encode, encode_packet, encode_with, index_section_sizes, packet_len,
    quantize, value_section_len, IndexCoding, IndexCodingKind, CRC_LEN, HEADER_LEN,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Debug)]
struct Case {
    image: Image,
    indices: Vec<u32>,
    bits: u8,
    kappa: f32,
    uav_id: u16,
    frame_id: u32,
}

/// Index sets: all pixels, a single pixel, Bernoulli(d), very sparse Bernoulli(d³), or runs.
fn build(w: usize, h: usize, c: usize, bits: u8, mode: u8, d: f64, seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let pixels = w * h;
    let mut indices: Vec<u32> = match mode {
        0 => (0..pixels as u32).collect(),
        1 => vec![rng.gen_range(0..pixels as u32)],
        2 => (0..pixels as u32).filter(|_| rng.gen_bool(d)).collect(),
        3 => (0..pixels as u32)
            .filter(|_| rng.gen_bool(d * d * d))
            .collect(),
        _ => {
            let mut v = Vec::new();
            let mut p = rng.gen_range(0..pixels);
            while p < pixels {
                let run = rng.gen_range(1..=16).min(pixels - p);
                v.extend(p as u32..(p + run) as u32);
                p += run + rng.gen_range(1..=200);
            }
            v
        }
    };
    if indices.is_empty() {
        indices.push(rng.gen_range(0..pixels as u32));
    }
    let data = (0..c * pixels)
        .map(|_| match rng.gen_range(0..20) {
            0 => 0.0,
            1 => 1.0,
            2 => rng.gen_range(-1.0f32..0.0), // clamped to 0
            3 => rng.gen_range(1.0f32..2.0),  // clamped to 1
            _ => rng.gen::<f32>(),
        })
        .collect();
    Case {
        image: Image::new(c, h, w, data).unwrap(),
        kappa: (indices.len() as f32 / pixels as f32).clamp(f32::MIN_POSITIVE, 1.0),
        indices,
        bits,
        uav_id: rng.gen(),
        frame_id: rng.gen(),
    }
}

fn case() -> impl Strategy<Value = Case> {
    (
        1usize..=64,
        1usize..=64,
        1usize..=4,
        1u8..=16,
        0u8..5,
        0.0f64..=1.0,
        any::<u64>(),
    )
        .prop_map(|(w, h, c, bits, mode, d, seed)| build(w, h, c, bits, mode, d, seed))
}

const CHOICES: [Option<IndexCodingKind>; 4] = [
    None,
    Some(IndexCodingKind::Bitmap),
    Some(IndexCodingKind::DeltaVarint),
    Some(IndexCodingKind::DeltaRice),
];

fn enc(case: &Case, choice: Option<IndexCodingKind>) -> Vec<u8> {
    encode_with(
        case.uav_id,
        case.frame_id,
        &case.image,
        &case.indices,
        case.kappa,
        case.bits,
        choice,
    )
    .unwrap()
}

fn index_len(bytes: &[u8]) -> usize {
    u32::from_le_bytes(bytes[36..40].try_into().unwrap()) as usize
}

fn fix_crc(b: &mut [u8]) {
    let body = b.len() - CRC_LEN;
    let crc = crc32(&b[..body]);
    b[body..].copy_from_slice(&crc.to_le_bytes());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn round_trip_every_coding(case in case()) {
        let img = &case.image;
        let pixels = img.pixels();
        let n = case.indices.len();
        let (bitmap, varint, rice, best_k) = index_section_sizes(&case.indices, pixels);
        for choice in CHOICES {
            let bytes = enc(&case, choice);
            let p = decode(&bytes).map_err(|e| TestCaseError::fail(format!("{choice:?}: {e}")))?;
            let h = p.header;
            prop_assert_eq!(h.uav_id, case.uav_id);
            prop_assert_eq!(h.frame_id, case.frame_id);
            prop_assert_eq!((h.width as usize, h.height as usize), (img.width, img.height));
            prop_assert_eq!(h.channels as usize, img.channels);
            prop_assert_eq!(h.bits, case.bits);
            prop_assert_eq!(h.kappa.to_bits(), case.kappa.to_bits());
            prop_assert_eq!(h.count as usize, n);
            prop_assert_eq!(&p.indices, &case.indices);
            let expected: Vec<u16> = case
                .indices
                .iter()
                .flat_map(|&q| (0..img.channels).map(move |c| (c, q as usize)))
                .map(|(c, q)| quantize(img.plane(c)[q], case.bits))
                .collect();
            prop_assert_eq!(&p.values, &expected);
            prop_assert_eq!(p.mask().iter().map(|&m| m as usize).sum::<usize>(), n);
            prop_assert_eq!(p.dequantized_values().len(), n * img.channels);

            let li = index_len(&bytes);
            let lv = value_section_len(n, img.channels as u8, case.bits);
            prop_assert_eq!(bytes.len(), HEADER_LEN + li + lv + CRC_LEN);
            match choice {
                None => {
                    prop_assert_eq!(li, bitmap.min(varint).min(rice));
                    prop_assert_eq!(bytes.len(), packet_len(&case.indices, pixels, img.channels as u8, case.bits));
                    let want = if bitmap <= varint && bitmap <= rice {
                        IndexCoding::Bitmap
                    } else if varint <= rice {
                        IndexCoding::DeltaVarint
                    } else {
                        IndexCoding::DeltaRice { k: best_k }
                    };
                    prop_assert_eq!(h.coding, want);
                    let plain = encode(case.uav_id, case.frame_id, img, &case.indices, case.kappa, case.bits).unwrap();
                    prop_assert_eq!(&plain, &bytes);
                }
                Some(IndexCodingKind::Bitmap) => {
                    prop_assert_eq!(h.coding, IndexCoding::Bitmap);
                    prop_assert_eq!(li, bitmap);
                }
                Some(IndexCodingKind::DeltaVarint) => {
                    prop_assert_eq!(h.coding, IndexCoding::DeltaVarint);
                    prop_assert_eq!(li, varint);
                }
                Some(IndexCodingKind::DeltaRice) => {
                    prop_assert_eq!(h.coding, IndexCoding::DeltaRice { k: best_k });
                    prop_assert_eq!(li, rice);
                }
            }
            // Canonical: the decoded packet encodes to the same bytes.
            prop_assert_eq!(&encode_packet(&p).unwrap(), &bytes);
        }
    }

    #[test]
    fn truncations_and_mutations_are_rejected(case in case(), seed in any::<u64>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for choice in CHOICES {
            let bytes = enc(&case, choice);
            let len = bytes.len();
            // Every truncation of short packets, a sample (with the section boundaries) otherwise.
            let li = index_len(&bytes);
            let mut cuts: Vec<usize> = if len <= 400 {
                (0..len).collect()
            } else {
                (0..48).map(|_| rng.gen_range(0..len)).collect()
            };
            cuts.extend([0, 1, HEADER_LEN, HEADER_LEN + CRC_LEN, HEADER_LEN + li, len - CRC_LEN, len - 1]);
            for cut in cuts {
                prop_assert!(decode(&bytes[..cut]).is_err(), "{:?} cut to {}", choice, cut);
            }
            let mut longer = bytes.clone();
            longer.push(rng.gen());
            prop_assert!(decode(&longer).is_err());
            for _ in 0..48 {
                let i = rng.gen_range(0..len);
                let x: u8 = rng.gen_range(1..=255);
                let mut m = bytes.clone();
                m[i] ^= x;
                // CRC-32 detects every error burst of ≤ 32 bits, so a single changed byte never
                // passes (the `Ok` arm the brief allows for a CRC collision cannot happen here).
                prop_assert!(decode(&m).is_err(), "{:?} byte {} ^ {:#04x}", choice, i, x);
                // With the CRC rewritten the deeper checks must hold: no panic, and whatever is
                // accepted is canonical.
                if i < len - CRC_LEN {
                    fix_crc(&mut m);
                    if let Ok(p) = decode(&m) {
                        prop_assert_eq!(encode_packet(&p).unwrap(), m);
                    }
                }
            }
        }
    }

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        prop_assert!(decode(&bytes).is_err());
    }

    #[test]
    fn quantization_error_is_at_most_half_a_step(v in 0.0f32..=1.0, bits in 1u8..=16) {
        let max = ((1u32 << bits) - 1) as f64;
        let q = quantize(v, bits);
        prop_assert!(q as f64 <= max);
        let err = (v as f64 - dequantize(q, bits) as f64).abs();
        // Half a step, plus the f32 rounding of q / (2^M − 1) itself.
        prop_assert!(err <= 0.5 / max + 1e-7, "v = {}, M = {}, q = {}, err = {}", v, bits, q, err);
        prop_assert_eq!(quantize(dequantize(q, bits), bits), q);
    }
}

proptest! {
    // Cheap cases; about 4 % of them decode, the rest stop at every kind of check.
    #![proptest_config(ProptestConfig { cases: 2048, ..ProptestConfig::default() })]

    /// Plausible headers (small frames, mostly in-range fields, section lengths mostly consistent)
    /// over random sections, with a valid CRC: decode must not panic, and anything it accepts
    /// re-encodes to the same bytes.
    #[test]
    fn header_shaped_noise_never_panics(
        (w, h) in (1u32..=12, 1u32..=12),
        coding in prop_oneof![9 => 0u8..=2, 1 => Just(3u8)],
        c in prop_oneof![9 => 1u8..=4, 1 => prop_oneof![Just(0u8), Just(5u8)]],
        bits in prop_oneof![9 => 1u8..=16, 1 => prop_oneof![Just(0u8), Just(17u8)]],
        k in prop_oneof![6 => 0u8..=4, 1 => 0u8..=33],
        count_frac in 0.0f64..=1.05,
        flags in any::<[bool; 4]>(),
        li_extra in 0u32..=3,
        noise in prop::collection::vec(any::<u8>(), 1..300),
    ) {
        let [sparse, tidy, exact_count, exact_len] = flags;
        let pixels = w * h;
        let k = if coding != 2 && tidy { 0 } else { k };
        let mut count = (count_frac * count_frac * pixels as f64).ceil() as u32;
        let li = match coding {
            0 => pixels.div_ceil(8) + if tidy { 0 } else { li_extra },
            1 => count + li_extra,
            _ => (count * (1 + k as u32)).div_ceil(8) + li_extra,
        } as usize;
        // Sparse noise (mostly zero bytes) makes valid delta sections far more likely.
        let mut byte = noise.iter().cycle().map(|&x| if sparse && x > 40 { 0 } else { x });
        let mut index: Vec<u8> = (0..li).map(|_| byte.next().unwrap()).collect();
        if coding == 0 && tidy {
            if pixels % 8 != 0 {
                if let Some(last) = index.last_mut() {
                    *last &= (1u8 << (pixels % 8)) - 1;
                }
            }
            if exact_count {
                count = index.iter().map(|x| x.count_ones()).sum::<u32>().max(1);
            }
        }
        let value_bits = count as u64 * c as u64 * bits as u64;
        let lv = if exact_len { value_bits.div_ceil(8) as usize } else { noise.len() % 64 };
        let mut values: Vec<u8> = (0..lv).map(|_| byte.next().unwrap()).collect();
        if tidy && value_bits & 7 != 0 {
            if let Some(last) = values.last_mut() {
                *last &= !(0xFFu8 >> (value_bits % 8));
            }
        }
        let mut b = Vec::with_capacity(HEADER_LEN + li + lv + CRC_LEN);
        b.extend_from_slice(b"BHUS");
        b.extend_from_slice(&[1, coding, 0, 0, 0, 0, 0, 0]);
        b.extend_from_slice(&w.to_le_bytes());
        b.extend_from_slice(&h.to_le_bytes());
        b.extend_from_slice(&[c, bits, 0, 0]);
        b.extend_from_slice(&0.5f32.to_le_bytes());
        b.extend_from_slice(&count.to_le_bytes());
        b.extend_from_slice(&[k, 0, 0, 0]);
        b.extend_from_slice(&(li as u32).to_le_bytes());
        b.extend_from_slice(&index);
        b.extend_from_slice(&values);
        b.extend_from_slice(&[0; CRC_LEN]);
        fix_crc(&mut b);
        if let Ok(p) = decode(&b) {
            prop_assert_eq!(encode_packet(&p).unwrap(), b);
        }
    }
}

#[test]
fn eight_bits_map_k_over_255_to_k() {
    for k in 0..=255u16 {
        assert_eq!(quantize(k as f32 / 255.0, 8), k);
        assert_eq!(dequantize(k, 8), k as f32 / 255.0);
    }
}

#[test]
fn single_pixel_and_full_frames_at_the_edges() {
    // Last pixel of a 64×64 frame alone, and every pixel of it, at M = 1 and M = 16.
    for bits in [1u8, 16] {
        for indices in [vec![4095u32], (0..4096).collect::<Vec<u32>>()] {
            let img = Image::new(
                4,
                64,
                64,
                (0..4 * 4096).map(|i| (i % 7) as f32 / 6.0).collect(),
            )
            .unwrap();
            for choice in CHOICES {
                let bytes = encode_with(1, 2, &img, &indices, 1.0, bits, choice).unwrap();
                let p = decode(&bytes).unwrap();
                assert_eq!(p.indices, indices);
                assert_eq!(encode_packet(&p).unwrap(), bytes);
            }
        }
    }
}
