//! End-to-end tests of `bhu sparsify`: the JSON and file contracts of one image, the options
//! (importance, score, resize, bits, sigma, form), `--decode`, `--sweep`, and clean failures.
//!
//! Every test runs the real binary (`CARGO_BIN_EXE_bhu`) in its own temporary directory. Test
//! images are written by tiny hand-made PNG (stored zlib blocks) and JPEG (DC-only baseline)
//! encoders, so the tests need no image library. Pixels of the PNGs the binary writes are read
//! back through the binary itself: at κ = 1, M = 8 with a uniform map the packet holds every
//! pixel's 8-bit value, bitmap-coded, in raster order (see `pixels_of`).

use serde_json::Value;
use std::path::{Path, PathBuf};

mod common;
use common::{
    assert_close, f64_of, fails, listing, npy_bytes, ok, ok_json, parse_npy_header, text, tmp,
    write,
};

// ------------------------------------------------------------------------------------------ helpers

/// Asserts that `args` fails cleanly, leaves the working directory `dir` as it was and does not
/// create `out`.
fn fails_creating_nothing(args: &[&str], dir: &Path, out: &Path, words: &[&str]) -> String {
    let before = listing(dir);
    let stderr = fails(args, dir, words);
    assert!(
        !out.exists(),
        "bhu {args:?} created {} although it failed",
        out.display()
    );
    assert_eq!(
        listing(dir),
        before,
        "bhu {args:?} left files behind after failing"
    );
    stderr
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 temporary path")
}

fn u64_of(v: &Value) -> u64 {
    v.as_u64()
        .unwrap_or_else(|| panic!("{v} is not an unsigned integer"))
}

/// Deterministic pseudo-random u64 stream (xorshift64).
fn rng(seed: u64) -> impl FnMut() -> u64 {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    }
}

fn random_bytes(n: usize, seed: u64) -> Vec<u8> {
    let mut r = rng(seed);
    (0..n).map(|_| (r() >> 24) as u8).collect()
}

/// Uniform [0, 1) values.
fn random_f64(n: usize, seed: u64) -> Vec<f64> {
    let mut r = rng(seed);
    (0..n)
        .map(|_| (r() >> 11) as f64 / (1u64 << 53) as f64)
        .collect()
}

// ---------------------------------------------------------------------------------- CRC, PNG, JPEG

/// CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320), bitwise — the one PNG and the packet use.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &v in bytes {
        a = (a + v as u32) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

fn png_chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
}

/// A minimal PNG: colour type `color` (0 grey, 2 RGB, 4 grey+alpha, 6 RGBA), bit depth `depth`
/// (8 or 16), `raw` the interleaved samples row after row (16-bit samples big-endian), filter 0,
/// zlib stored blocks.
fn png_bytes(width: u32, height: u32, color: u8, depth: u8, raw: &[u8]) -> Vec<u8> {
    let samples = match color {
        0 => 1,
        2 => 3,
        4 => 2,
        6 => 4,
        c => panic!("colour type {c}"),
    };
    let row = width as usize * samples * (depth as usize / 8);
    assert_eq!(raw.len(), row * height as usize, "raw size");
    let mut filtered = Vec::with_capacity((row + 1) * height as usize);
    for r in raw.chunks_exact(row) {
        filtered.push(0);
        filtered.extend_from_slice(r);
    }
    let mut z = vec![0x78, 0x01];
    let blocks: Vec<&[u8]> = filtered.chunks(65535).collect();
    for (i, b) in blocks.iter().enumerate() {
        z.push((i + 1 == blocks.len()) as u8);
        z.extend_from_slice(&(b.len() as u16).to_le_bytes());
        z.extend_from_slice(&(!(b.len() as u16)).to_le_bytes());
        z.extend_from_slice(b);
    }
    z.extend_from_slice(&adler32(&filtered).to_be_bytes());
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&width.to_be_bytes());
    ihdr.extend_from_slice(&height.to_be_bytes());
    ihdr.extend_from_slice(&[depth, color, 0, 0, 0]);
    png_chunk(&mut out, b"IHDR", &ihdr);
    png_chunk(&mut out, b"IDAT", &z);
    png_chunk(&mut out, b"IEND", &[]);
    out
}

/// A textured test image (interleaved 8-bit samples): smooth ramps plus noise, so neither the
/// gradient map nor the reconstruction is trivial.
fn texture(width: usize, height: usize, channels: usize, seed: u64) -> Vec<u8> {
    let noise = random_bytes(width * height * channels, seed);
    let mut v = Vec::with_capacity(width * height * channels);
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                let ramp = (x * 255 / width.max(2)) * (c + 1) + y * 17;
                let n = noise[(y * width + x) * channels + c] as usize % 64;
                v.push(((ramp + n) % 256) as u8);
            }
        }
    }
    v
}

/// The standard 17×11 RGB test image; returns its path and samples.
fn rgb_image(dir: &Path) -> (PathBuf, Vec<u8>) {
    let raw = texture(17, 11, 3, 1);
    (write(dir, "in.png", png_bytes(17, 11, 2, 8, &raw)), raw)
}

/// The standard 8×8 grey test image.
fn grey_image(dir: &Path) -> (PathBuf, Vec<u8>) {
    let raw = texture(8, 8, 1, 2);
    (write(dir, "grey.png", png_bytes(8, 8, 0, 8, &raw)), raw)
}

/// IHDR of a PNG file (checking signature, chunk CRCs and the IHDR/IEND framing):
/// (width, height, bit depth, colour type).
fn png_info(bytes: &[u8]) -> (u32, u32, u8, u8) {
    assert!(bytes.len() > 8, "PNG too short");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG magic");
    let mut at = 8;
    let mut ihdr = None;
    let mut kinds = Vec::new();
    while at + 12 <= bytes.len() {
        let len = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
        let kind = &bytes[at + 4..at + 8];
        let body = &bytes[at + 4..at + 8 + len];
        let crc = u32::from_be_bytes(bytes[at + 8 + len..at + 12 + len].try_into().unwrap());
        assert_eq!(crc, crc32(body), "CRC of chunk {}", text(kind));
        if kind == b"IHDR" {
            let d = &bytes[at + 8..at + 8 + len];
            ihdr = Some((
                u32::from_be_bytes(d[0..4].try_into().unwrap()),
                u32::from_be_bytes(d[4..8].try_into().unwrap()),
                d[8],
                d[9],
            ));
        }
        kinds.push(text(kind));
        at += 12 + len;
    }
    assert_eq!(at, bytes.len(), "trailing bytes after the chunks");
    assert_eq!(kinds.first().map(String::as_str), Some("IHDR"));
    assert_eq!(kinds.last().map(String::as_str), Some("IEND"));
    assert!(kinds.iter().any(|k| k == "IDAT"));
    ihdr.expect("IHDR")
}

fn png_file_info(p: &Path) -> (u32, u32, u8, u8) {
    png_info(&std::fs::read(p).unwrap_or_else(|e| panic!("reading {}: {e}", p.display())))
}

fn jpeg_segment(out: &mut Vec<u8>, marker: u8, body: &[u8]) {
    out.extend_from_slice(&[0xFF, marker]);
    out.extend_from_slice(&((body.len() + 2) as u16).to_be_bytes());
    out.extend_from_slice(body);
}

/// A baseline JPEG of DC-only 8×8 blocks: quantisation table of ones, a DC Huffman table with
/// codes "0" (category 0) and "10" (category 10), an AC table with the single code "0" (EOB).
/// `components` are (id) with 1×1 sampling; `scan` is the entropy-coded data.
fn jpeg_bytes(width: u16, height: u16, components: u8, scan: &[u8]) -> Vec<u8> {
    let mut out = vec![0xFF, 0xD8];
    let mut dqt = vec![0u8];
    dqt.extend_from_slice(&[1u8; 64]);
    jpeg_segment(&mut out, 0xDB, &dqt);
    let mut sof = vec![8];
    sof.extend_from_slice(&height.to_be_bytes());
    sof.extend_from_slice(&width.to_be_bytes());
    sof.push(components);
    for id in 1..=components {
        sof.extend_from_slice(&[id, 0x11, 0]);
    }
    jpeg_segment(&mut out, 0xC0, &sof);
    let mut dc = vec![0x00, 1, 1];
    dc.extend_from_slice(&[0u8; 14]);
    dc.extend_from_slice(&[0, 10]);
    jpeg_segment(&mut out, 0xC4, &dc);
    let mut ac = vec![0x10, 1];
    ac.extend_from_slice(&[0u8; 15]);
    ac.push(0x00);
    jpeg_segment(&mut out, 0xC4, &ac);
    let mut sos = vec![components];
    for id in 1..=components {
        sos.extend_from_slice(&[id, 0x00]);
    }
    sos.extend_from_slice(&[0, 63, 0]);
    jpeg_segment(&mut out, 0xDA, &sos);
    out.extend_from_slice(scan);
    out.extend_from_slice(&[0xFF, 0xD9]);
    out
}

/// 16×8 grey JPEG: left block 128 (DC diff 0), right block 192 (DC diff +512 → 512/8 + 128).
/// Bits: "0" "0" | "10" "1000000000" "0" | padding ones → 0x28 0x01.
fn jpeg_grey_edge() -> Vec<u8> {
    jpeg_bytes(16, 8, 1, &[0x28, 0x01])
}

/// 8×8 colour JPEG, Y = Cb = Cr = 128 → RGB (128, 128, 128). Bits "00" ×3, padding → 0x03.
fn jpeg_rgb_flat() -> Vec<u8> {
    jpeg_bytes(8, 8, 3, &[0x03])
}

// ------------------------------------------------------------------------------------------- .npy

/// A parsed `.npy` file, read independently of bhu-npy: (descr, shape, body); C order required.
fn parse_npy(bytes: &[u8]) -> (String, Vec<usize>, Vec<u8>) {
    let h = parse_npy_header(bytes);
    assert!(!h.fortran, "C order expected");
    (h.descr, h.shape, bytes[h.data_offset..].to_vec())
}

fn write_f8(dir: &Path, name: &str, shape: &[usize], values: &[f64]) -> PathBuf {
    assert_eq!(shape.iter().product::<usize>(), values.len());
    let body: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    write(dir, name, npy_bytes("<f8", shape, &body))
}

/// The mask of a run: checks dtype '|u1', shape (H, W) and 0/1 values.
fn read_mask(out: &Path, width: usize, height: usize) -> Vec<u8> {
    let (descr, shape, body) = parse_npy(&std::fs::read(out.join("mask.npy")).unwrap());
    assert_eq!(descr, "|u1");
    assert_eq!(shape, vec![height, width], "mask.npy shape is (H, W)");
    assert_eq!(body.len(), width * height);
    assert!(body.iter().all(|&m| m <= 1), "mask values are 0/1");
    body
}

fn ones(mask: &[u8]) -> Vec<usize> {
    (0..mask.len()).filter(|&p| mask[p] == 1).collect()
}

// --------------------------------------------------------------------------------------- packets

const HEADER_LEN: usize = 40;

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

/// Checks the fixed framing of a packet (magic, version, reserved bytes, CRC, length) and returns
/// (uav id, frame id, width, height, channels, bits, κ, count, coding, index length).
#[allow(clippy::type_complexity)]
fn packet_header(p: &[u8]) -> (u16, u32, u32, u32, u8, u8, f32, u32, u8, usize) {
    assert!(p.len() >= HEADER_LEN + 4);
    assert_eq!(&p[..4], b"BHUS", "packet magic");
    assert_eq!(p[4], 1, "packet version");
    assert_eq!(&p[22..24], &[0, 0], "reserved");
    assert_eq!(&p[33..36], &[0, 0, 0], "reserved");
    let body = p.len() - 4;
    assert_eq!(le_u32(p, body), crc32(&p[..body]), "packet CRC-32");
    let h = (
        u16::from_le_bytes([p[6], p[7]]),
        le_u32(p, 8),
        le_u32(p, 12),
        le_u32(p, 16),
        p[20],
        p[21],
        f32::from_le_bytes(p[24..28].try_into().unwrap()),
        le_u32(p, 28),
        p[5],
        le_u32(p, 36) as usize,
    );
    let value_len = (h.7 as usize * h.4 as usize * h.5 as usize).div_ceil(8);
    assert_eq!(p.len(), HEADER_LEN + h.9 + value_len + 4, "packet length");
    h
}

/// Replaces the CRC of a (modified) packet with the right one.
fn fix_crc(p: &mut [u8]) {
    let body = p.len() - 4;
    let c = crc32(&p[..body]);
    p[body..].copy_from_slice(&c.to_le_bytes());
}

/// Pixels of an image file as the binary reads them: (width, height, channels, interleaved
/// 8-bit samples). At κ = 1, M = 8 and a uniform map the packet is bitmap-coded (the bitmap ties
/// with Rice k = 0 and wins ties) and its value section is every sample, pixel-major.
fn pixels_of(image: &Path, scratch: &Path) -> (usize, usize, usize, Vec<u8>) {
    let out = scratch.join(format!(
        "dump-{}",
        image.file_name().unwrap().to_string_lossy()
    ));
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(image),
            "--kappa",
            "1",
            "--importance",
            "uniform",
            "--bits",
            "8",
            "--out",
            s(&out),
            "--json",
        ],
        scratch,
    );
    let p = std::fs::read(out.join("packet.bin")).unwrap();
    let h = packet_header(&p);
    let (w, hh, c) = (h.2 as usize, h.3 as usize, h.4 as usize);
    assert_eq!(u64_of(&v["width"]) as usize, w);
    assert_eq!(h.8, 0, "κ = 1 packets are bitmap-coded");
    assert_eq!(h.9, (w * hh).div_ceil(8));
    let start = HEADER_LEN + h.9;
    let vals = p[start..start + w * hh * c].to_vec();
    std::fs::remove_dir_all(&out).unwrap();
    (w, hh, c, vals)
}

// ------------------------------------------------------------------------------- reference scores

/// Score of every pixel as the paper (or DHD) defines it: mean over the in-image 8-neighbours of
/// S(q) (paper: minus S(p); DHD: of σ(S(q) − S(p))); neighbours summed in row-major order.
fn reference_scores(map: &[f64], h: usize, w: usize, kind: &str) -> Vec<f64> {
    if kind == "raw" {
        return map.to_vec();
    }
    let sig = |z: f64| 1.0 / (1.0 + (-z).exp());
    let mut out = vec![0.0; h * w];
    for y in 0..h {
        for x in 0..w {
            let centre = map[y * w + x];
            let (mut sum, mut count) = (0.0, 0usize);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                    if (dy == 0 && dx == 0) || yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64
                    {
                        continue;
                    }
                    let v = map[yy as usize * w + xx as usize];
                    sum += if kind == "paper" { v } else { sig(v - centre) };
                    count += 1;
                }
            }
            out[y * w + x] = match (kind, count) {
                (_, 0) => 0.0,
                ("paper", c) => sum / c as f64 - centre,
                (_, c) => sum / c as f64,
            };
        }
    }
    out
}

/// The n largest scores' pixels (ties: smaller index first), ascending.
fn top_k(scores: &[f64], n: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    idx.truncate(n);
    idx.sort_unstable();
    idx
}

fn expected_count(kappa: f64, pixels: usize) -> usize {
    ((kappa * pixels as f64).floor() as usize).max(1)
}

const OUTPUTS: [&str; 5] = [
    "mask.npy",
    "mask.png",
    "packet.bin",
    "recon.png",
    "sparse.png",
];

// ------------------------------------------------------------------------------ the JSON contract

/// Checks the summary and every output file of one run; returns the mask.
fn check_run(
    v: &Value,
    out: &Path,
    (w, h, c): (usize, usize, usize),
    kappa: f64,
    bits: u8,
) -> Vec<u8> {
    for key in [
        "width",
        "height",
        "channels",
        "kappa",
        "selected",
        "paper_bits",
        "packet_bytes",
        "psnr_db",
    ] {
        assert!(v.get(key).is_some(), "summary lacks {key}: {v}");
    }
    assert_eq!(u64_of(&v["width"]) as usize, w);
    assert_eq!(u64_of(&v["height"]) as usize, h);
    assert_eq!(u64_of(&v["channels"]) as usize, c);
    assert_eq!(f64_of(&v["kappa"]), kappa);
    let n = expected_count(kappa, w * h);
    assert_eq!(
        u64_of(&v["selected"]) as usize,
        n,
        "selected = max(1, ⌊κ·W·H⌋)"
    );
    assert_close(
        f64_of(&v["paper_bits"]),
        kappa * w as f64 * h as f64 * c as f64 * bits as f64,
        1e-12,
        "paper_bits = κ·W·H·C·M",
    );
    assert!(
        v["psnr_db"].is_null() || v["psnr_db"].as_f64().is_some_and(f64::is_finite),
        "psnr_db is a finite number or null: {v}"
    );
    assert_eq!(u64_of(&v["bits"]), bits as u64);

    assert_eq!(
        listing(out),
        OUTPUTS,
        "files written to the output directory"
    );
    let mask = read_mask(out, w, h);
    assert_eq!(ones(&mask).len(), n, "ones in mask.npy = selected");

    let packet = std::fs::read(out.join("packet.bin")).unwrap();
    assert_eq!(&packet[..4], b"BHUS");
    assert_eq!(packet.len() as u64, u64_of(&v["packet_bytes"]));
    let ph = packet_header(&packet);
    assert_eq!((ph.2 as usize, ph.3 as usize, ph.4 as usize), (w, h, c));
    assert_eq!(ph.5, bits);
    assert_eq!(ph.6, kappa as f32);
    assert_eq!(ph.7 as usize, n);
    let coding = v["index_coding"].as_str().expect("index_coding string");
    match ph.8 {
        0 => assert_eq!(coding, "bitmap"),
        1 => assert_eq!(coding, "delta-varint"),
        2 => assert!(coding.starts_with("delta-rice(k="), "{coding}"),
        other => panic!("index coding {other}"),
    }
    let value_len = (n * c * bits as usize).div_ceil(8);
    assert!(
        ph.9 <= (w * h).div_ceil(8),
        "index section never beats the bitmap size"
    );
    assert_eq!(packet.len(), HEADER_LEN + ph.9 + value_len + 4);

    let colour = if c == 1 { 0 } else { 2 };
    assert_eq!(
        png_file_info(&out.join("mask.png")),
        (w as u32, h as u32, 8, 0)
    );
    for f in ["sparse.png", "recon.png"] {
        assert_eq!(
            png_file_info(&out.join(f)),
            (w as u32, h as u32, 8, colour),
            "{f}"
        );
    }
    mask
}

#[test]
fn rgb_image_json_contract_and_files() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.25",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    check_run(&v, &out, (17, 11, 3), 0.25, 8);
    assert_eq!(u64_of(&v["selected"]), 46); // ⌊0.25·187⌋
    assert_close(f64_of(&v["paper_bits"]), 0.25 * 187.0 * 24.0, 1e-12, "D_u");
    assert!(f64_of(&v["psnr_db"]) > 5.0, "{v}");
    // Extra keys echo the options (defaults here).
    assert_eq!(v["score"], "paper");
    assert_eq!(v["importance"], "gradient");
    assert_eq!(f64_of(&v["sigma"]), 1.0);
    // Defaults of the header ids.
    let p = std::fs::read(out.join("packet.bin")).unwrap();
    let h = packet_header(&p);
    assert_eq!((h.0, h.1), (0, 0));
}

#[test]
fn grey_image_has_one_channel() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.3",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    check_run(&v, &out, (8, 8, 1), 0.3, 8);
    assert_eq!(u64_of(&v["selected"]), 19);
}

#[test]
fn text_output_mentions_the_run() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    let stdout = ok(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
    );
    assert!(stdout.contains("8×8×1"), "{stdout}");
    assert!(stdout.contains("kept 32 pixels"), "{stdout}");
    assert!(stdout.contains("PSNR"), "{stdout}");
    assert_eq!(listing(&out), OUTPUTS);
}

#[test]
fn lossless_at_kappa_one_and_eight_bits() {
    let d = tmp();
    let (img, raw) = rgb_image(d.path());
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "1",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    check_run(&v, &out, (17, 11, 3), 1.0, 8);
    assert!(
        v["psnr_db"].is_null(),
        "lossless → infinite PSNR → null: {v}"
    );
    assert_eq!(u64_of(&v["selected"]), 187);
    // All pixels: bitmap of ⌈187/8⌉ = 24 bytes, 187·3 value bytes.
    assert_eq!(u64_of(&v["packet_bytes"]), 40 + 24 + 187 * 3 + 4);
    assert_eq!(v["index_coding"], "bitmap");
    let mask = read_mask(&out, 17, 11);
    assert!(mask.iter().all(|&m| m == 1));
    // The packet carries the input's samples exactly, and so do sparse.png and recon.png.
    let p = std::fs::read(out.join("packet.bin")).unwrap();
    assert_eq!(&p[HEADER_LEN + 24..HEADER_LEN + 24 + 187 * 3], &raw[..]);
    for f in ["sparse.png", "recon.png"] {
        let (w, h, c, px) = pixels_of(&out.join(f), d.path());
        assert_eq!((w, h, c), (17, 11, 3));
        assert_eq!(px, raw, "{f} at κ = 1");
    }
    let (_, _, c, px) = pixels_of(&out.join("mask.png"), d.path());
    assert_eq!(c, 1);
    assert!(px.iter().all(|&v| v == 255), "mask.png all white at κ = 1");
    // 16 bits are lossless too (q = 257·b); 4 bits are not.
    let v16 = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "1",
            "--bits",
            "16",
            "--out",
            s(&d.path().join("r16")),
            "--json",
        ],
        d.path(),
    );
    assert!(v16["psnr_db"].is_null(), "{v16}");
    let v4 = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "1",
            "--bits",
            "4",
            "--out",
            s(&d.path().join("r4")),
            "--json",
        ],
        d.path(),
    );
    let p4 = f64_of(&v4["psnr_db"]);
    assert!(p4.is_finite() && p4 > 20.0 && p4 < 40.0, "4-bit PSNR {p4}");
}

#[test]
fn output_pngs_hold_mask_sparse_and_received_pixels() {
    let d = tmp();
    let (img, raw) = rgb_image(d.path());
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.2",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    let mask = check_run(&v, &out, (17, 11, 3), 0.2, 8);
    let (_, _, c, m) = pixels_of(&out.join("mask.png"), d.path());
    assert_eq!(c, 1);
    let want: Vec<u8> = mask.iter().map(|&b| b * 255).collect();
    assert_eq!(m, want, "mask.png = 255·mask.npy");
    let (_, _, _, sp) = pixels_of(&out.join("sparse.png"), d.path());
    let (_, _, _, rc) = pixels_of(&out.join("recon.png"), d.path());
    for (p, &received) in mask.iter().enumerate().take(187) {
        for ch in 0..3 {
            let i = p * 3 + ch;
            if received == 1 {
                assert_eq!(sp[i], raw[i], "sparse.png keeps received pixel {p}");
                assert_eq!(rc[i], raw[i], "recon.png keeps received pixel {p}");
            } else {
                assert_eq!(sp[i], 0, "sparse.png is zero at unreceived pixel {p}");
            }
        }
    }
    assert_ne!(rc, sp, "recon.png fills the unreceived pixels");
}

#[test]
fn selected_count_follows_kappa() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    for (i, kappa) in [1e-9, 0.001, 0.05, 0.1, 1.0 / 3.0, 0.5, 0.75, 0.99, 0.999999]
        .into_iter()
        .enumerate()
    {
        let out = d.path().join(format!("k{i}"));
        let k = format!("{kappa}");
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                &k,
                "--importance",
                "uniform",
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        let mask = check_run(&v, &out, (17, 11, 3), kappa, 8);
        // A uniform map ties everywhere: the first n pixels in raster order.
        let n = expected_count(kappa, 187);
        assert_eq!(ones(&mask), (0..n).collect::<Vec<_>>(), "κ = {kappa}");
    }
}

#[test]
fn single_pixel_image() {
    let d = tmp();
    let img = write(d.path(), "one.png", png_bytes(1, 1, 2, 8, &[10, 200, 30]));
    for (name, kappa) in [("a", "0.01"), ("b", "1")] {
        let out = d.path().join(name);
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                kappa,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        check_run(&v, &out, (1, 1, 3), kappa.parse().unwrap(), 8);
        assert_eq!(u64_of(&v["selected"]), 1);
        assert!(v["psnr_db"].is_null(), "the one pixel is sent exactly: {v}");
    }
}

// -------------------------------------------------------------------------- importance and scores

#[test]
fn importance_file_with_each_score_selects_the_top_k() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let map = random_f64(187, 7);
    let npy = write_f8(d.path(), "imp.npy", &[11, 17], &map);
    let mut masks = Vec::new();
    for score in ["paper", "dhd", "raw"] {
        let out = d.path().join(score);
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.3",
                "--importance",
                s(&npy),
                "--score",
                score,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        assert_eq!(v["score"], score);
        let mask = check_run(&v, &out, (17, 11, 3), 0.3, 8);
        let want = top_k(&reference_scores(&map, 11, 17, score), 56);
        assert_eq!(ones(&mask), want, "score {score}");
        masks.push(mask);
    }
    assert_ne!(
        masks[0], masks[2],
        "paper and raw scores pick different pixels"
    );
    assert_ne!(
        masks[1], masks[2],
        "dhd and raw scores pick different pixels"
    );
}

#[test]
fn importance_file_in_single_precision() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let map: Vec<f32> = (0..64).map(|p| ((p * 37) % 64) as f32).collect();
    let body: Vec<u8> = map.iter().flat_map(|v| v.to_le_bytes()).collect();
    let npy = write(d.path(), "imp4.npy", npy_bytes("<f4", &[8, 8], &body));
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.125",
            "--importance",
            s(&npy),
            "--score",
            "raw",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    let mask = check_run(&v, &out, (8, 8, 1), 0.125, 8);
    let map64: Vec<f64> = map.iter().map(|&v| v as f64).collect();
    assert_eq!(ones(&mask), top_k(&map64, 8));
}

#[test]
fn gradient_importance_finds_an_edge() {
    let d = tmp();
    // Left 8 columns black, right 9 white: the Sobel magnitude is nonzero in columns 7 and 8 only.
    let raw: Vec<u8> = (0..11 * 17)
        .map(|p| if p % 17 < 8 { 0 } else { 255 })
        .collect();
    let img = write(d.path(), "edge.png", png_bytes(17, 11, 0, 8, &raw));
    let out = d.path().join("run");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.118",
            "--importance",
            "gradient",
            "--score",
            "raw",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    let mask = check_run(&v, &out, (17, 11, 1), 0.118, 8);
    assert_eq!(u64_of(&v["selected"]), 22);
    let want: Vec<usize> = (0..187).filter(|p| p % 17 == 7 || p % 17 == 8).collect();
    assert_eq!(ones(&mask), want);
    assert!(f64_of(&v["psnr_db"]) > 0.0, "{v}");
}

#[test]
fn random_importance_depends_on_the_seed_only() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let run = |name: &str, seed: &str| {
        let out = d.path().join(name);
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.4",
                "--importance",
                "random",
                "--seed",
                seed,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        assert_eq!(v["importance"], "random");
        (
            check_run(&v, &out, (17, 11, 3), 0.4, 8),
            std::fs::read(out.join("packet.bin")).unwrap(),
        )
    };
    let (m1, p1) = run("a", "5");
    let (m2, p2) = run("b", "5");
    let (m3, _) = run("c", "6");
    assert_eq!(m1, m2);
    assert_eq!(p1, p2, "same seed, same packet");
    assert_ne!(m1, m3, "another seed, another selection");
}

#[test]
fn uniform_and_gradient_differ_on_texture() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let run = |imp: &str| {
        let out = d.path().join(imp);
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.3",
                "--importance",
                imp,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        check_run(&v, &out, (17, 11, 3), 0.3, 8)
    };
    let u = run("uniform");
    assert_eq!(ones(&u), (0..56).collect::<Vec<_>>());
    assert_ne!(run("gradient"), u);
}

// --------------------------------------------------------------------------- resize, bits, sigma

#[test]
fn resize_sets_the_output_size() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    for (i, (spec, w, h)) in [
        ("9x5", 9, 5),
        ("30X20", 30, 20),
        ("1x1", 1, 1),
        (" 4 x 3 ", 4, 3),
    ]
    .into_iter()
    .enumerate()
    {
        let out = d.path().join(format!("r{i}"));
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.5",
                "--resize",
                spec,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        check_run(&v, &out, (w, h, 3), 0.5, 8);
    }
    // Grey stays grey when resized.
    let (g, _) = grey_image(d.path());
    let out = d.path().join("grey");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&g),
            "--kappa",
            "0.5",
            "--resize",
            "5x7",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    check_run(&v, &out, (5, 7, 1), 0.5, 8);
}

#[test]
fn bits_scale_paper_bits_and_the_value_section() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let mut overhead = None;
    for bits in [1u8, 3, 8, 12, 16] {
        let out = d.path().join(format!("m{bits}"));
        let b = bits.to_string();
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.25",
                "--bits",
                &b,
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        check_run(&v, &out, (17, 11, 3), 0.25, bits);
        assert_close(
            f64_of(&v["paper_bits"]),
            0.25 * 187.0 * 3.0 * bits as f64,
            1e-12,
            "paper_bits",
        );
        // The selection does not depend on M, so header + index section + CRC is constant.
        let rest = u64_of(&v["packet_bytes"]) - (46 * 3 * bits as u64).div_ceil(8);
        assert_eq!(*overhead.get_or_insert(rest), rest, "M = {bits}");
    }
}

#[test]
fn sigma_and_form_change_the_reconstruction_only() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let run = |name: &str, extra: &[&str]| {
        let out = d.path().join(name);
        let mut args = vec![
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.2",
            "--out",
            s(&out),
            "--json",
        ];
        args.extend_from_slice(extra);
        let v = ok_json(&args, d.path());
        check_run(&v, &out, (17, 11, 3), 0.2, 8);
        (
            v,
            std::fs::read(out.join("packet.bin")).unwrap(),
            std::fs::read(out.join("recon.png")).unwrap(),
        )
    };
    let (v1, p1, r1) = run("base", &[]);
    let (v2, p2, r2) = run("wide", &["--sigma", "2.5"]);
    let (v3, p3, r3) = run("formula", &["--form", "formula"]);
    let (_, p4, r4) = run("masked", &["--form", "masked", "--sigma", "1"]);
    assert_eq!(f64_of(&v2["sigma"]), 2.5);
    assert_eq!(p1, p2, "σ does not change the packet");
    assert_eq!(p1, p3, "the form does not change the packet");
    assert_eq!(p1, p4);
    assert_eq!(r1, r4, "defaults are σ = 1, masked");
    assert_ne!(r1, r2, "σ changes the reconstruction");
    assert_ne!(r1, r3, "the form changes the reconstruction");
    assert_ne!(v1["psnr_db"], v2["psnr_db"]);
    assert_ne!(v1["psnr_db"], v3["psnr_db"]);
}

// ---------------------------------------------------------------------------------- other inputs

#[test]
fn png_colour_types_map_to_one_or_three_channels() {
    let d = tmp();
    // 16-bit grey, grey + alpha → 1 channel; RGBA → 3 channels.
    let g16: Vec<u8> = (0..6 * 4)
        .flat_map(|p| ((p * 2731) as u16).to_be_bytes())
        .collect();
    let ga: Vec<u8> = (0..6 * 4).flat_map(|p| [(p * 10) as u8, 255]).collect();
    let rgba: Vec<u8> = (0..6 * 4)
        .flat_map(|p| [(p * 10) as u8, (p * 3) as u8, 7, 128])
        .collect();
    for (name, bytes, c) in [
        ("g16.png", png_bytes(6, 4, 0, 16, &g16), 1),
        ("ga.png", png_bytes(6, 4, 4, 8, &ga), 1),
        ("rgba.png", png_bytes(6, 4, 6, 8, &rgba), 3),
    ] {
        let img = write(d.path(), name, bytes);
        let out = d.path().join(format!("out-{name}"));
        let v = ok_json(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.5",
                "--out",
                s(&out),
                "--json",
            ],
            d.path(),
        );
        check_run(&v, &out, (6, 4, c), 0.5, 8);
    }
    // Grey + alpha: the grey samples, alpha dropped.
    let (_, _, _, px) = pixels_of(&d.path().join("ga.png"), d.path());
    assert_eq!(px, (0..24).map(|p| (p * 10) as u8).collect::<Vec<_>>());
    // RGBA: the colour samples, alpha dropped.
    let (_, _, _, px) = pixels_of(&d.path().join("rgba.png"), d.path());
    let want: Vec<u8> = (0..24)
        .flat_map(|p| [(p * 10) as u8, (p * 3) as u8, 7])
        .collect();
    assert_eq!(px, want);
}

#[test]
fn jpeg_input_grey_and_colour() {
    let d = tmp();
    let grey = write(d.path(), "edge.jpg", jpeg_grey_edge());
    let (w, h, c, px) = pixels_of(&grey, d.path());
    assert_eq!((w, h, c), (16, 8, 1));
    for (p, &v) in px.iter().enumerate() {
        let want = if p % 16 < 8 { 128 } else { 192 };
        assert!(
            (v as i32 - want).abs() <= 1,
            "pixel {p} of the JPEG is {v}, expected {want}"
        );
    }
    let out = d.path().join("grey");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&grey),
            "--kappa",
            "0.125",
            "--score",
            "raw",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    let mask = check_run(&v, &out, (16, 8, 1), 0.125, 8);
    let want: Vec<usize> = (0..128).filter(|p| p % 16 == 7 || p % 16 == 8).collect();
    assert_eq!(ones(&mask), want, "the gradient map finds the block edge");

    let colour = write(d.path(), "flat.jpeg", jpeg_rgb_flat());
    let (w, h, c, px) = pixels_of(&colour, d.path());
    assert_eq!((w, h, c), (8, 8, 3));
    assert!(px.iter().all(|&v| (v as i32 - 128).abs() <= 1), "{px:?}");
    let out = d.path().join("colour");
    let v = ok_json(
        &[
            "sparsify",
            "--image",
            s(&colour),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
            "--json",
        ],
        d.path(),
    );
    check_run(&v, &out, (8, 8, 3), 0.5, 8);
}

#[test]
fn image_format_comes_from_the_content_not_the_name() {
    let d = tmp();
    let raw = texture(8, 8, 1, 2);
    let png = png_bytes(8, 8, 0, 8, &raw);
    for name in ["png-named.jpg", "no-extension", "frame.dat", "UPPER.PNG"] {
        let img = write(d.path(), name, &png);
        let (w, h, c, px) = pixels_of(&img, d.path());
        assert_eq!((w, h, c), (8, 8, 1), "{name}");
        assert_eq!(px, raw, "{name}");
    }
    let jpg = write(d.path(), "jpeg-named.png", jpeg_rgb_flat());
    let (w, h, c, _) = pixels_of(&jpg, d.path());
    assert_eq!((w, h, c), (8, 8, 3));
    // Content that is no image under any name still fails cleanly.
    let out = d.path().join("out");
    let junk = write(d.path(), "junk", "GIF? no");
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&junk),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image", "junk"],
    );
}

#[test]
fn existing_output_directory_keeps_other_files() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    std::fs::create_dir(&out).unwrap();
    write(&out, "keep.txt", "mine");
    let args = [
        "sparsify",
        "--image",
        s(&img),
        "--kappa",
        "0.5",
        "--out",
        s(&out),
        "--json",
    ];
    let v1 = ok_json(&args, d.path());
    let p1 = std::fs::read(out.join("packet.bin")).unwrap();
    let v2 = ok_json(&args, d.path());
    assert_eq!(v1, v2, "deterministic");
    assert_eq!(std::fs::read(out.join("packet.bin")).unwrap(), p1);
    let mut want: Vec<String> = OUTPUTS.iter().map(|s| s.to_string()).collect();
    want.push("keep.txt".into());
    want.sort();
    assert_eq!(listing(&out), want, "no temporary files left behind");
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    // Nested, not yet existing directories are created.
    let nested = d.path().join("a/b/c");
    ok(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.5",
            "--out",
            s(&nested),
        ],
        d.path(),
    );
    assert_eq!(listing(&nested), OUTPUTS);
}

// ---------------------------------------------------------------------------------------- decode

#[test]
fn decode_rebuilds_recon_png_byte_for_byte() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    for (i, extra) in [
        vec![],
        vec!["--sigma", "2.5"],
        vec!["--form", "formula"],
        vec!["--sigma", "0.6", "--form", "formula", "--bits", "5"],
    ]
    .into_iter()
    .enumerate()
    {
        let out = d.path().join(format!("run{i}"));
        let mut args = vec![
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.15",
            "--out",
            s(&out),
            "--json",
            "--uav-id",
            "513",
            "--frame-id",
            "70000",
        ];
        args.extend_from_slice(&extra);
        let v = ok_json(&args, d.path());
        let packet = out.join("packet.bin");
        let rebuilt = d.path().join(format!("r{i}.png"));
        // Only σ and the form matter on the receiving side (bits are read from the packet).
        let mut dargs = vec![
            "sparsify",
            "--decode",
            s(&packet),
            "--out",
            s(&rebuilt),
            "--json",
        ];
        for pair in extra.chunks(2) {
            if pair[0] != "--bits" {
                dargs.extend_from_slice(pair);
            }
        }
        let dv = ok_json(&dargs, d.path());
        assert_eq!(
            std::fs::read(&rebuilt).unwrap(),
            std::fs::read(out.join("recon.png")).unwrap(),
            "decode {extra:?} rebuilds recon.png"
        );
        assert_eq!(u64_of(&dv["uav_id"]), 513);
        assert_eq!(u64_of(&dv["frame_id"]), 70000);
        assert_eq!(u64_of(&dv["width"]), 17);
        assert_eq!(u64_of(&dv["height"]), 11);
        assert_eq!(u64_of(&dv["channels"]), 3);
        assert_eq!(dv["selected"], v["selected"]);
        assert_eq!(dv["packet_bytes"], v["packet_bytes"]);
        assert_eq!(dv["index_coding"], v["index_coding"]);
        assert_eq!(dv["bits"], v["bits"]);
        assert_close(f64_of(&dv["kappa"]), 0.15, 1e-6, "κ in the header (f32)");
        let p = std::fs::read(&packet).unwrap();
        let h = packet_header(&p);
        assert_eq!((h.0, h.1), (513, 70000));
    }
    // A different σ at the receiver gives another image.
    let other = d.path().join("other.png");
    ok(
        &[
            "sparsify",
            "--decode",
            s(&d.path().join("run0/packet.bin")),
            "--sigma",
            "3",
            "--out",
            s(&other),
        ],
        d.path(),
    );
    assert_ne!(
        std::fs::read(&other).unwrap(),
        std::fs::read(d.path().join("run0/recon.png")).unwrap()
    );
    assert_eq!(png_file_info(&other), (17, 11, 8, 2));
}

#[test]
fn decode_text_output_and_a_re_signed_packet() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    ok(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.25",
            "--out",
            s(&out),
        ],
        d.path(),
    );
    // A packet edited with a correct CRC is a valid packet: the UAV id travels.
    let mut p = std::fs::read(out.join("packet.bin")).unwrap();
    p[6..8].copy_from_slice(&42u16.to_le_bytes());
    fix_crc(&mut p);
    let edited = write(d.path(), "edited.bin", &p);
    let png = d.path().join("e.png");
    let stdout = ok(
        &["sparsify", "--decode", s(&edited), "--out", s(&png)],
        d.path(),
    );
    assert!(stdout.contains("UAV 42"), "{stdout}");
    assert!(stdout.contains("8×8×1"), "{stdout}");
    assert_eq!(
        std::fs::read(&png).unwrap(),
        std::fs::read(out.join("recon.png")).unwrap()
    );
}

/// Asserts that decoding `bytes` fails with a packet error and creates no PNG.
fn decode_fails(d: &Path, bytes: &[u8], what: &str) {
    let bad = write(d, "bad.bin", bytes);
    let png = d.join("never.png");
    let stderr = fails_creating_nothing(
        &["sparsify", "--decode", s(&bad), "--out", s(&png)],
        d,
        &png,
        &["packet"],
    );
    assert!(
        stderr.contains("malformed packet"),
        "{what}: stderr does not name the packet problem:\n{stderr}"
    );
    std::fs::remove_file(&bad).unwrap();
}

#[test]
fn corrupted_packets_fail_cleanly() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    ok(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.25",
            "--out",
            s(&out),
        ],
        d.path(),
    );
    let good = std::fs::read(out.join("packet.bin")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    let work = d.path().join("work");
    std::fs::create_dir(&work).unwrap();
    let w = work.as_path();
    // Every single-byte change is caught (header checks or CRC-32).
    for i in 0..good.len() {
        for x in [0x01u8, 0xFF] {
            let mut p = good.clone();
            p[i] ^= x;
            decode_fails(w, &p, &format!("byte {i} ^ {x:#04x}"));
        }
    }
    // Every truncation, an extra byte, nothing, garbage.
    for len in 0..good.len() {
        decode_fails(w, &good[..len], &format!("truncated to {len}"));
    }
    let mut longer = good.clone();
    longer.push(0);
    decode_fails(w, &longer, "one byte appended");
    decode_fails(w, &[], "empty");
    for (n, seed) in [(1, 1), (43, 2), (44, 3), (good.len(), 4), (1000, 5)] {
        decode_fails(w, &random_bytes(n, seed), &format!("{n} random bytes"));
        // Random bytes behind a valid magic and version.
        let mut r = random_bytes(n.max(44), seed + 100);
        r[..5].copy_from_slice(b"BHUS\x01");
        decode_fails(w, &r, &format!("{n} random bytes after the magic"));
    }
    // Consistent CRC but inconsistent fields.
    let mut empty = good.clone();
    empty[12..16].copy_from_slice(&0u32.to_le_bytes());
    fix_crc(&mut empty);
    decode_fails(w, &empty, "width 0, CRC fixed");
    let mut rgb = good.clone();
    rgb[20] = 3;
    fix_crc(&mut rgb);
    decode_fails(w, &rgb, "3 channels in a 1-channel packet, CRC fixed");
    let mut bits = good.clone();
    bits[21] = 0;
    fix_crc(&mut bits);
    decode_fails(w, &bits, "bits 0, CRC fixed");
    let mut count = good.clone();
    count[28..32].copy_from_slice(&0u32.to_le_bytes());
    fix_crc(&mut count);
    decode_fails(w, &count, "count 0, CRC fixed");
    let mut huge = good.clone();
    huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    huge[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
    fix_crc(&mut huge);
    decode_fails(w, &huge, "huge frame, CRC fixed");
    assert!(listing(w).is_empty());
}

/// A well-formed packet declaring a 16384×16384×4 frame with one kept pixel (49 bytes): the
/// receiver refuses it by its declared size, before allocating the frame (4 GiB of values).
#[test]
fn decode_bombs_are_refused_before_allocation() {
    use bhu_sparse::packet::{encode_packet, IndexCoding, Packet, PacketHeader};
    let d = tmp();
    let w = d.path();
    let bomb = |width: u32, height: u32| {
        encode_packet(&Packet {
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
        })
        .unwrap()
    };
    let big = bomb(16384, 16384);
    assert_eq!(big.len(), 49);
    decode_fails(w, &big, "16384×16384×4 in 49 bytes");
    let path = write(w, "bomb.bin", &big);
    let png = w.join("never.png");
    let stderr = fails_creating_nothing(
        &["sparsify", "--decode", s(&path), "--out", s(&png)],
        w,
        &png,
        &["receiver's limit of 2097152"],
    );
    assert!(stderr.contains("268435456 pixels"), "{stderr}");
    // A limit that is not a size is an argument error.
    for bad in ["0", "268435457"] {
        fails_creating_nothing(
            &[
                "sparsify",
                "--decode",
                s(&path),
                "--out",
                s(&png),
                "--max-decode-pixels",
                bad,
            ],
            w,
            &png,
            &["--max-decode-pixels"],
        );
    }
    // One frame just above the default (2049×1024) is refused by name too.
    let small = write(w, "over.bin", bomb(2049, 1024));
    fails_creating_nothing(
        &["sparsify", "--decode", s(&small), "--out", s(&png)],
        w,
        &png,
        &["2098176 pixels"],
    );
}

#[test]
fn decode_bad_arguments() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("run");
    ok(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.25",
            "--out",
            s(&out),
        ],
        d.path(),
    );
    let packet = out.join("packet.bin");
    let png = d.path().join("never.png");
    fails_creating_nothing(
        &[
            "sparsify",
            "--decode",
            s(&d.path().join("missing.bin")),
            "--out",
            s(&png),
        ],
        d.path(),
        &png,
        &["missing.bin"],
    );
    fails_creating_nothing(
        &["sparsify", "--decode", s(d.path()), "--out", s(&png)],
        d.path(),
        &png,
        &["reading"],
    );
    for sigma in ["0", "-1", "NaN", "1000"] {
        let arg = format!("--sigma={sigma}");
        fails_creating_nothing(
            &["sparsify", "--decode", s(&packet), &arg, "--out", s(&png)],
            d.path(),
            &png,
            &["sigma"],
        );
    }
    // --out in a directory that does not exist.
    let deep = d.path().join("no/such/dir/r.png");
    fails(
        &["sparsify", "--decode", s(&packet), "--out", s(&deep)],
        d.path(),
        &["writing"],
    );
    assert!(!d.path().join("no").exists());
    // --out naming a directory.
    let before = listing(&out);
    fails(
        &["sparsify", "--decode", s(&packet), "--out", s(&out)],
        d.path(),
        &[],
    );
    assert_eq!(listing(&out), before);
    assert_eq!(
        listing(d.path()),
        vec!["grey.png".to_string(), "run".to_string()],
        "no temporary file left beside the directory"
    );
}

// ----------------------------------------------------------------------------------------- sweep

const SWEEP_KAPPAS: [f64; 13] = [
    0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0,
];

#[test]
fn sweep_writes_csv_and_png() {
    let d = tmp();
    let (img, _) = rgb_image(d.path());
    let out = d.path().join("sweep");
    let stdout = ok(
        &["sparsify", "--sweep", "--image", s(&img), "--out", s(&out)],
        d.path(),
    );
    assert!(stdout.contains("39 points"), "{stdout}");
    assert_eq!(listing(&out), vec!["sweep.csv", "sweep.png"]);
    let png = std::fs::read(out.join("sweep.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let (pw, ph, _, _) = png_info(&png);
    assert!(pw >= 100 && ph >= 100, "plot size {pw}×{ph}");

    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("importance,score,kappa,selected,paper_bits,packet_bytes,index_coding,psnr_db")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3 * 13);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), 8, "row {i}: {r:?}");
        assert_eq!(r[0], ["uniform", "random", "gradient"][i / 13], "row {i}");
        assert_eq!(r[1], "paper");
        let kappa: f64 = r[2].parse().unwrap();
        assert_eq!(kappa, SWEEP_KAPPAS[i % 13], "row {i}");
        let n: usize = r[3].parse().unwrap();
        assert_eq!(n, expected_count(kappa, 187), "row {i}");
        let d_u: f64 = r[4].parse().unwrap();
        assert_close(d_u, kappa * 187.0 * 3.0 * 8.0, 1e-12, "paper_bits");
        let bytes: usize = r[5].parse().unwrap();
        let values = n * 3;
        assert!(
            bytes >= 44 + values && bytes <= 44 + values + 24,
            "row {i}: {bytes} bytes for {n} pixels"
        );
        assert!(
            r[6] == "bitmap" || r[6] == "delta-varint" || r[6].starts_with("delta-rice(k="),
            "row {i}: {}",
            r[6]
        );
        let psnr: f64 = r[7]
            .parse()
            .unwrap_or_else(|_| panic!("row {i}: psnr {}", r[7]));
        if kappa == 1.0 {
            assert!(psnr.is_infinite() && psnr > 0.0, "row {i}: lossless");
            assert_eq!(bytes, 40 + 24 + 187 * 3 + 4);
        } else {
            assert!(psnr.is_finite() && psnr > 0.0, "row {i}: {psnr}");
        }
    }
    // The uniform map picks a prefix of the raster (one run): the delta codes beat the bitmap.
    assert_ne!(rows[0][6], "bitmap");
}

#[test]
fn sweep_json_and_options() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("sweep");
    let v = ok_json(
        &[
            "sparsify",
            "--sweep",
            "--image",
            s(&img),
            "--out",
            s(&out),
            "--json",
            "--score",
            "raw",
            "--bits",
            "4",
            "--resize",
            "6x5",
        ],
        d.path(),
    );
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 39);
    for (i, r) in rows.iter().enumerate() {
        let kappa = f64_of(&r["kappa"]);
        assert_eq!(kappa, SWEEP_KAPPAS[i % 13]);
        assert_eq!(u64_of(&r["selected"]) as usize, expected_count(kappa, 30));
        assert_close(
            f64_of(&r["paper_bits"]),
            kappa * 30.0 * 4.0,
            1e-12,
            "paper_bits with M = 4 and 6×5 grey",
        );
        assert!(r["psnr_db"].is_null() || r["psnr_db"].as_f64().is_some());
    }
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 40);
    assert!(csv
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(1) == Some("raw")));
    assert!(out.join("sweep.png").exists());
}

// ------------------------------------------------------------------------------------ bad inputs

#[test]
fn bad_kappa_fails_and_creates_nothing() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("out");
    for kappa in [
        "0",
        "1.5",
        "NaN",
        "nan",
        "inf",
        "-0.25",
        "1.0000001",
        "1e-400",
    ] {
        let arg = format!("--kappa={kappa}");
        fails_creating_nothing(
            &["sparsify", "--image", s(&img), &arg, "--out", s(&out)],
            d.path(),
            &out,
            &["κ", "(0, 1]"],
        );
    }
    // Not a number at all: clap's message.
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "half",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["kappa"],
    );
    fails_creating_nothing(
        &["sparsify", "--image", s(&img), "--out", s(&out)],
        d.path(),
        &out,
        &["--kappa is required"],
    );
}

#[test]
fn missing_or_unreadable_image_fails_and_creates_nothing() {
    let d = tmp();
    let out = d.path().join("out");
    fails_creating_nothing(
        &["sparsify", "--kappa", "0.5", "--out", s(&out)],
        d.path(),
        &out,
        &["--image is required"],
    );
    let missing = d.path().join("missing.png");
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&missing),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image", "missing.png"],
    );
    let text_file = write(d.path(), "notes.png", "this is not a PNG");
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&text_file),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image", "notes.png"],
    );
    let txt = write(d.path(), "notes.txt", "plain text");
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&txt),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    let empty = write(d.path(), "empty.png", "");
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&empty),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    // A PNG cut in half, and one with a broken IDAT CRC.
    let good = png_bytes(17, 11, 2, 8, &texture(17, 11, 3, 1));
    let half = write(d.path(), "half.png", &good[..good.len() / 2]);
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&half),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    let jpeg_cut = jpeg_grey_edge();
    let cut = write(d.path(), "cut.jpg", &jpeg_cut[..40]);
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&cut),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    let sub = d.path().join("adir.png");
    std::fs::create_dir(&sub).unwrap();
    fails_creating_nothing(
        &[
            "sparsify",
            "--image",
            s(&sub),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    // Also in sweep mode.
    fails_creating_nothing(
        &[
            "sparsify",
            "--sweep",
            "--image",
            s(&missing),
            "--out",
            s(&out),
        ],
        d.path(),
        &out,
        &["cannot read image"],
    );
    fails_creating_nothing(
        &["sparsify", "--sweep", "--out", s(&out)],
        d.path(),
        &out,
        &["--image is required"],
    );
}

#[test]
fn bad_importance_fails_and_creates_nothing() {
    let d = tmp();
    let (img, _) = rgb_image(d.path()); // 17×11
    let out = d.path().join("out");
    let run = |imp: &str, words: &[&str]| {
        fails_creating_nothing(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.5",
                "--importance",
                imp,
                "--out",
                s(&out),
            ],
            d.path(),
            &out,
            words,
        )
    };
    // Wrong size: transposed, smaller, bigger.
    let t = write_f8(d.path(), "t.npy", &[17, 11], &random_f64(187, 1));
    run(s(&t), &["importance", "17×11", "11×17"]);
    let small = write_f8(d.path(), "small.npy", &[5, 5], &random_f64(25, 2));
    run(s(&small), &["importance", "5×5"]);
    let big = write_f8(d.path(), "big.npy", &[12, 17], &random_f64(204, 3));
    run(s(&big), &["importance"]);
    // Wrong rank, non-finite values, not an .npy at all, complex dtype.
    let flat = write_f8(d.path(), "flat.npy", &[187], &random_f64(187, 4));
    run(s(&flat), &["2-D"]);
    let mut vals = random_f64(187, 5);
    vals[100] = f64::NAN;
    let nan = write_f8(d.path(), "nan.npy", &[11, 17], &vals);
    run(s(&nan), &["non-finite"]);
    let junk = write(d.path(), "junk.npy", "not numpy");
    run(s(&junk), &["--importance"]);
    let c16 = write(
        d.path(),
        "c.npy",
        npy_bytes("<c16", &[11, 17], &vec![0u8; 187 * 16]),
    );
    run(s(&c16), &["importance"]);
    // Unknown names that are not files.
    for name in ["sobel", "Uniform", "", "gradient.npy"] {
        run(name, &["--importance", "neither uniform, random, gradient"]);
    }
}

#[test]
fn bad_score_bits_sigma_form_fail_and_create_nothing() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("out");
    let run = |extra: &[&str], words: &[&str]| {
        let mut args = vec![
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.5",
            "--out",
            s(&out),
        ];
        args.extend_from_slice(extra);
        fails_creating_nothing(&args, d.path(), &out, words);
        // The sweep validates the same options before it writes anything.
        let mut args = vec!["sparsify", "--sweep", "--image", s(&img), "--out", s(&out)];
        args.extend_from_slice(extra);
        fails_creating_nothing(&args, d.path(), &out, words);
    };
    for score in ["sigmoid", "Paper", ""] {
        run(&["--score", score], &["unknown score", "paper, dhd or raw"]);
    }
    run(&["--bits", "0"], &["bits", "1..=16"]);
    run(&["--bits", "17"], &["bits", "1..=16"]);
    run(&["--bits", "256"], &["--bits"]);
    run(&["--bits=-1"], &["--bits"]);
    for sigma in ["0", "-1", "-0.5", "NaN", "inf", "100.5"] {
        run(&[&format!("--sigma={sigma}")], &["--sigma"]);
    }
    run(&["--form", "gaussian"], &["--form"]);
}

#[test]
fn bad_resize_fails_and_creates_nothing() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let out = d.path().join("out");
    for (spec, words) in [
        ("0x10", &["--resize", "1..=16384"][..]),
        ("10x0", &["--resize", "1..=16384"]),
        ("20000x10", &["--resize", "1..=16384"]),
        ("10", &["--resize", "480x224"]),
        ("", &["--resize"]),
        ("axb", &["--resize", "'a'", "not a number"]),
        ("10x", &["--resize", "not a number"]),
        ("x10", &["--resize", "not a number"]),
        ("-5x10", &["--resize", "not a number"]),
        ("2.5x3", &["--resize", "not a number"]),
        ("4x4x4", &["--resize", "not a number"]),
    ] {
        let arg = format!("--resize={spec}");
        fails_creating_nothing(
            &[
                "sparsify",
                "--image",
                s(&img),
                "--kappa",
                "0.5",
                &arg,
                "--out",
                s(&out),
            ],
            d.path(),
            &out,
            words,
        );
    }
}

#[test]
fn out_is_an_existing_file() {
    let d = tmp();
    let (img, _) = grey_image(d.path());
    let file = write(d.path(), "taken", "x");
    fails(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.5",
            "--out",
            s(&file),
        ],
        d.path(),
        &["taken"],
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
    assert_eq!(listing(d.path()), vec!["grey.png", "taken"]);
}

#[test]
fn help_lists_the_options() {
    let d = tmp();
    let stdout = ok(&["sparsify", "--help"], d.path());
    for opt in [
        "--image",
        "--kappa",
        "--importance",
        "--score",
        "--resize",
        "--bits",
        "--sigma",
        "--form",
        "--decode",
        "--sweep",
        "--out",
        "--json",
    ] {
        assert!(stdout.contains(opt), "help lacks {opt}:\n{stdout}");
    }
    fails(&["sparsify", "--kappa", "0.5"], d.path(), &["--out"]);
}

/// The outputs are one set: when one of them cannot be written (here `sparse.png` is a folder),
/// none is, and the folder holds only what was there before.
#[test]
fn a_failed_output_leaves_none_of_the_set() {
    let dir = tmp();
    let w = dir.path();
    let (img, _) = rgb_image(w);
    let out = w.join("out");
    std::fs::create_dir_all(out.join("sparse.png")).unwrap();
    std::fs::write(out.join("sparse.png").join("keep"), "x").unwrap();
    let before = listing(&out);
    fails(
        &[
            "sparsify",
            "--image",
            s(&img),
            "--kappa",
            "0.1",
            "--out",
            s(&out),
        ],
        w,
        &["sparse.png", "folder"],
    );
    assert_eq!(listing(&out), before);
    // The sweep's CSV and plot likewise.
    std::fs::create_dir_all(out.join("sweep.png")).unwrap();
    std::fs::write(out.join("sweep.png").join("keep"), "x").unwrap();
    let before = listing(&out);
    fails(
        &["sparsify", "--image", s(&img), "--sweep", "--out", s(&out)],
        w,
        &["sweep.png", "folder"],
    );
    assert_eq!(listing(&out), before);
}
