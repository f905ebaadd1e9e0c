//! End-to-end tests of the `bhu` binary: exact output contracts and clean failures on bad input.
//!
//! Every test runs the real binary (`CARGO_BIN_EXE_bhu`) in its own temporary directory and uses
//! small link configurations, so the whole file runs in a few seconds on the dev profile.

use serde_json::Value;
use std::path::{Path, PathBuf};

mod common;
use common::{
    assert_close, bhu, f64_of, fails, listing, npy_bytes, ok, ok_json, parse_npy_header, text, tmp,
    write,
};

// ------------------------------------------------------------------------------------------ helpers

/// Asserts that running `args` fails cleanly (as [`fails`]) and leaves `dir` exactly as it was.
fn fails_leaving_nothing(args: &[&str], dir: &Path, words: &[&str]) -> String {
    let before = listing(dir);
    let stderr = fails(args, dir, words);
    assert_eq!(
        listing(dir),
        before,
        "bhu {args:?} left files behind after failing"
    );
    stderr
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("{v} is not an array"))
        .iter()
        .map(f64_of)
        .collect()
}

/// A small link configuration: 6 subcarriers × 2 symbols, the default 4 UAVs and arrays.
const SMALL: &str = "subcarriers = 6\nsymbols = 2\n";
/// As SMALL with only two UAVs (32² = 1024 combinations per frame in `simulate`).
const SMALL_TWO_UAVS: &str = "subcarriers = 6\nsymbols = 2\n\
    uav_positions_m = [[-25.0, -25.0, 50.0], [25.0, 25.0, 50.0]]\n";

// ------------------------------------------------------------------------------------- .npy helpers

/// Complex128 values of a `<c16` file, as (re, im) pairs.
fn npy_c16(bytes: &[u8]) -> (Vec<usize>, Vec<(f64, f64)>) {
    let h = parse_npy_header(bytes);
    assert_eq!(h.descr, "<c16");
    assert!(!h.fortran);
    let body = &bytes[h.data_offset..];
    let n: usize = h.shape.iter().product();
    assert_eq!(body.len(), n * 16, "data size does not match the shape");
    let vals = body
        .chunks_exact(16)
        .map(|c| {
            (
                f64::from_le_bytes(c[..8].try_into().unwrap()),
                f64::from_le_bytes(c[8..].try_into().unwrap()),
            )
        })
        .collect();
    (h.shape, vals)
}

fn c16_body(values: &[(f64, f64)]) -> Vec<u8> {
    let mut b = Vec::with_capacity(values.len() * 16);
    for &(re, im) in values {
        b.extend_from_slice(&re.to_le_bytes());
        b.extend_from_slice(&im.to_le_bytes());
    }
    b
}

fn write_c16(dir: &Path, name: &str, shape: &[usize], values: &[(f64, f64)]) -> PathBuf {
    assert_eq!(shape.iter().product::<usize>(), values.len());
    write(dir, name, npy_bytes("<c16", shape, &c16_body(values)))
}

/// Deterministic pseudo-random complex values in [-1, 1)².
fn pseudo_random(n: usize, seed: u64) -> Vec<(f64, f64)> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n).map(|_| (next(), next())).collect()
}

/// Generates a small channel file `ch.npy` (+ `ch.json`) in `dir`: [2, 4, 6, 2, 8, 4].
fn small_channel(dir: &Path) -> PathBuf {
    write(dir, "small.toml", SMALL);
    ok(
        &[
            "link",
            "channel",
            "--config",
            "small.toml",
            "--seed",
            "3",
            "--frames",
            "2",
            "--out",
            "ch.npy",
        ],
        dir,
    );
    dir.join("ch.npy")
}

// ------------------------------------------------------------------------------------------- help

#[test]
fn help_succeeds_and_mentions_units() {
    let d = tmp();
    let top = ok(&["--help"], d.path());
    assert!(top.contains("link"), "{top}");
    let link = ok(&["link", "--help"], d.path());
    for word in ["codebook", "sinr", "channel", "search", "simulate"] {
        assert!(link.contains(word), "bhu link --help lacks {word}:\n{link}");
    }
    // The link help names the units of the channel file and σ².
    assert!(link.contains("√W") && link.contains("σ² (W)"), "{link}");
    let search = ok(&["link", "search", "--help"], d.path());
    assert!(search.contains("bits") && search.contains("Hz"), "{search}");
}

/// The top-level `--help` carries the doc comment's "Units:" paragraph.
#[test]
fn top_level_help_lists_units() {
    let d = tmp();
    let top = ok(&["--help"], d.path());
    assert!(top.contains("Units") && top.contains("bit/s/Hz"), "{top}");
}

#[test]
fn version_and_unknown_subcommand() {
    let d = tmp();
    assert!(ok(&["--version"], d.path()).contains("bhu"));
    fails(&["link", "frobnicate"], d.path(), &["frobnicate"]);
    fails(&[], d.path(), &["usage"]);
}

// --------------------------------------------------------------------------------------- codebook

fn check_codebook(ports: usize, expect: (u64, u64, u64, u64), count: usize) -> Value {
    let d = tmp();
    let v = ok_json(
        &["link", "codebook", "--ports", &ports.to_string(), "--json"],
        d.path(),
    );
    let got = (
        v["n1"].as_u64().unwrap(),
        v["n2"].as_u64().unwrap(),
        v["o1"].as_u64().unwrap(),
        v["o2"].as_u64().unwrap(),
    );
    assert_eq!(got, expect, "(n1, n2, o1, o2) for {ports} ports");
    let words = v["codewords"].as_array().unwrap();
    assert_eq!(words.len(), count);
    let mut seen = std::collections::HashSet::new();
    for c in words {
        let (i11, i12, i2) = (
            c["i11"].as_u64().unwrap(),
            c["i12"].as_u64().unwrap(),
            c["i2"].as_u64().unwrap(),
        );
        assert!(i11 < got.0 * got.2 && i12 < got.1 * got.3 && i2 < 4, "{c}");
        assert!(seen.insert((i11, i12, i2)), "duplicate codeword {c}");
        let w = c["w"].as_array().unwrap();
        assert_eq!(w.len(), ports);
        let norm2: f64 = w
            .iter()
            .map(|x| {
                let p = f64s(x);
                assert_eq!(p.len(), 2, "w entries are [re, im] pairs");
                p[0] * p[0] + p[1] * p[1]
            })
            .sum();
        assert!((norm2 - 1.0).abs() < 1e-12, "‖w‖² = {norm2}");
        // Every entry of a Type-I codeword has magnitude 1/√P.
        for x in w {
            let p = f64s(x);
            assert!((p[0].hypot(p[1]) - 1.0 / (ports as f64).sqrt()).abs() < 1e-12);
        }
    }
    v
}

#[test]
fn codebook_four_ports() {
    check_codebook(4, (2, 1, 4, 1), 32);
}

#[test]
fn codebook_eight_ports() {
    check_codebook(8, (2, 2, 4, 4), 256);
}

#[test]
fn codebook_two_ports() {
    check_codebook(2, (1, 1, 1, 1), 4);
}

#[test]
fn codebook_text_output() {
    let d = tmp();
    let out = ok(&["link", "codebook", "--ports", "4"], d.path());
    assert!(out.contains("32 codewords"), "{out}");
    assert_eq!(out.lines().count(), 2 + 32);
}

#[test]
fn codebook_bad_ports_and_dimensions() {
    let d = tmp();
    fails(
        &["link", "codebook", "--ports", "6"],
        d.path(),
        &["6 ports"],
    );
    fails(
        &["link", "codebook", "--ports", "0", "--json"],
        d.path(),
        &["ports"],
    );
    fails(
        &["link", "codebook", "--ports", "4", "--n1", "4"],
        d.path(),
        &["ports"],
    );
    fails(
        &["link", "codebook", "--ports", "4", "--o1", "2"],
        d.path(),
        &["O1"],
    );
    // Sizes that overflow `2·N1·N2` or `N1·O1` are errors, not arithmetic panics.
    fails(
        &[
            "link",
            "codebook",
            "--ports",
            "4",
            "--n1",
            "9223372036854775808",
        ],
        d.path(),
        &["ports"],
    );
    fails(
        &[
            "link",
            "codebook",
            "--ports",
            "4",
            "--o1",
            "9223372036854775808",
            "--nonstandard",
        ],
        d.path(),
        &["o1"],
    );
    fails(
        &["link", "codebook", "--ports", "four"],
        d.path(),
        &["invalid value"],
    );
}

// ------------------------------------------------------------------------------------------- sinr

fn heff_json(rows: &[Vec<(f64, f64)>]) -> String {
    let rows: Vec<Value> = rows
        .iter()
        .map(|r| Value::from(r.iter().map(|&(a, b)| vec![a, b]).collect::<Vec<_>>()))
        .collect();
    serde_json::json!({ "heff": rows }).to_string()
}

#[test]
fn sinr_single_uav_is_snr() {
    let d = tmp();
    // h = [1 + 0j, 0 + 2j, -1 - 1j]: ‖h‖² = 1 + 4 + 2 = 7; σ² = 0.5 → SINR = 14.
    write(
        d.path(),
        "h.json",
        heff_json(&[vec![(1.0, 0.0)], vec![(0.0, 2.0)], vec![(-1.0, -1.0)]]),
    );
    let v = ok_json(
        &[
            "link",
            "sinr",
            "--heff",
            "h.json",
            "--noise-var",
            "0.5",
            "--json",
        ],
        d.path(),
    );
    for key in [
        "sinr",
        "sinr_db",
        "rate_bps_hz",
        "sum_rate_mmse",
        "sum_rate_sic",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    let s = f64s(&v["sinr"]);
    assert_eq!(s.len(), 1);
    assert_close(s[0], 14.0, 1e-12, "SINR");
    assert_close(
        f64s(&v["sinr_db"])[0],
        10.0 * 14f64.log10(),
        1e-12,
        "SINR dB",
    );
    assert_close(f64s(&v["rate_bps_hz"])[0], 15f64.log2(), 1e-12, "rate");
    assert_close(
        f64_of(&v["sum_rate_mmse"]),
        15f64.log2(),
        1e-12,
        "MMSE sum rate",
    );
    assert_close(
        f64_of(&v["sum_rate_sic"]),
        15f64.log2(),
        1e-12,
        "SIC sum rate",
    );
}

#[test]
fn sinr_orthogonal_columns_do_not_interfere() {
    let d = tmp();
    // Columns h0 = [1, j, 0], h1 = [1, -j, 2]: h0ᴴ h1 = 1 + (-j)(-j) + 0 = 0. ‖h0‖² = 2, ‖h1‖² = 6.
    write(
        d.path(),
        "h.json",
        heff_json(&[
            vec![(1.0, 0.0), (1.0, 0.0)],
            vec![(0.0, 1.0), (0.0, -1.0)],
            vec![(0.0, 0.0), (2.0, 0.0)],
        ]),
    );
    let v = ok_json(
        &[
            "link",
            "sinr",
            "--heff",
            "h.json",
            "--noise-var",
            "0.25",
            "--json",
        ],
        d.path(),
    );
    let s = f64s(&v["sinr"]);
    assert_eq!(s.len(), 2);
    assert_close(s[0], 8.0, 1e-12, "SINR UAV 0");
    assert_close(s[1], 24.0, 1e-12, "SINR UAV 1");
    let rates = f64s(&v["rate_bps_hz"]);
    assert_close(rates[0], 9f64.log2(), 1e-12, "rate 0");
    assert_close(rates[1], 25f64.log2(), 1e-12, "rate 1");
    let sum = 9f64.log2() + 25f64.log2();
    assert_close(f64_of(&v["sum_rate_mmse"]), sum, 1e-12, "MMSE sum");
    // Orthogonal columns: det(I + HᴴH/σ²) = (1 + 8)(1 + 24), so SIC gains nothing.
    assert_close(f64_of(&v["sum_rate_sic"]), sum, 1e-12, "SIC sum");
}

#[test]
fn sinr_interfering_columns_sic_bound() {
    let d = tmp();
    // Two identical columns h = [1, 1], σ² = 1, a = ‖h‖²/σ² = 2. MMSE SINR of either user:
    // hᴴ(hhᴴ + σ²I)⁻¹h = a − a²/(1 + a) = a/(1 + a). HᴴH/σ² has eigenvalues 2a and 0, so the
    // MMSE-SIC sum rate is log2(1 + 2a), and the MMSE sum is below it.
    write(
        d.path(),
        "h.json",
        heff_json(&[vec![(1.0, 0.0), (1.0, 0.0)], vec![(1.0, 0.0), (1.0, 0.0)]]),
    );
    let v = ok_json(
        &[
            "link",
            "sinr",
            "--heff",
            "h.json",
            "--noise-var",
            "1",
            "--json",
        ],
        d.path(),
    );
    let a = 2.0;
    let s = f64s(&v["sinr"]);
    assert_close(s[0], a / (1.0 + a), 1e-12, "SINR with full interference");
    assert_close(s[1], a / (1.0 + a), 1e-12, "SINR with full interference");
    assert_close(
        f64_of(&v["sum_rate_sic"]),
        (1.0 + 2.0 * a).log2(),
        1e-12,
        "SIC",
    );
    assert!(f64_of(&v["sum_rate_mmse"]) <= f64_of(&v["sum_rate_sic"]) + 1e-12);
}

#[test]
fn sinr_text_output() {
    let d = tmp();
    write(d.path(), "h.json", heff_json(&[vec![(1.0, 0.0)]]));
    let out = ok(
        &["link", "sinr", "--heff", "h.json", "--noise-var", "1"],
        d.path(),
    );
    assert!(
        out.contains("bit/s/Hz") && out.contains("MMSE-SIC"),
        "{out}"
    );
}

#[test]
fn sinr_bad_inputs() {
    let d = tmp();
    let p = d.path();
    write(p, "h.json", heff_json(&[vec![(1.0, 0.0)]]));
    for nv in [
        "--noise-var=-1",
        "--noise-var=0",
        "--noise-var=NaN",
        "--noise-var=inf",
    ] {
        fails_leaving_nothing(
            &["link", "sinr", "--heff", "h.json", nv],
            p,
            &["noise variance"],
        );
    }
    // The space-separated form of a negative number reaches the same check.
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "h.json", "--noise-var", "-1"],
        p,
        &["noise variance"],
    );
    write(p, "bad.json", "{\"heff\": [[[1, 0]], ");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "bad.json", "--noise-var", "1"],
        p,
        &["JSON"],
    );
    write(p, "ragged.json", "{\"heff\": [[[1, 0], [0, 1]], [[1, 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "ragged.json", "--noise-var", "1"],
        p,
        &["row 1", "entries"],
    );
    write(p, "norows.json", "{\"heff\": []}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "norows.json", "--noise-var", "1"],
        p,
        &["no rows"],
    );
    write(p, "nokey.json", "{\"h\": [[[1, 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "nokey.json", "--noise-var", "1"],
        p,
        &["heff"],
    );
    write(p, "triple.json", "{\"heff\": [[[1, 0, 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "triple.json", "--noise-var", "1"],
        p,
        &["[re, im]"],
    );
    write(p, "str.json", "{\"heff\": [[[\"1\", 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "str.json", "--noise-var", "1"],
        p,
        &["not a number"],
    );
    // JSON has no NaN or infinity; an overflowing literal is rejected by the parser.
    write(p, "inf.json", "{\"heff\": [[[1e999, 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "inf.json", "--noise-var", "1"],
        p,
        &["JSON", "out of range"],
    );
    write(p, "nan.json", "{\"heff\": [[[NaN, 0]]]}");
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "nan.json", "--noise-var", "1"],
        p,
        &["JSON"],
    );
    fails_leaving_nothing(
        &["link", "sinr", "--heff", "missing.json", "--noise-var", "1"],
        p,
        &["missing.json"],
    );
}

// ---------------------------------------------------------------------------------------- channel

#[test]
fn channel_default_shape_and_sidecar() {
    let d = tmp();
    ok(
        &[
            "link", "channel", "--seed", "3", "--frames", "2", "--out", "ch.npy",
        ],
        d.path(),
    );
    let bytes = std::fs::read(d.path().join("ch.npy")).unwrap();
    let h = parse_npy_header(&bytes);
    assert_eq!(h.descr, "<c16");
    assert!(!h.fortran);
    assert_eq!(h.shape, vec![2, 4, 72, 14, 8, 4]);
    let (_, vals) = npy_c16(&bytes);
    assert!(vals.iter().all(|(a, b)| a.is_finite() && b.is_finite()));
    assert!(vals.iter().any(|&(a, b)| a != 0.0 || b != 0.0));
    let meta: Value =
        serde_json::from_slice(&std::fs::read(d.path().join("ch.json")).unwrap()).unwrap();
    let nv = f64_of(&meta["noise_var"]);
    assert!(nv > 0.0 && nv.is_finite(), "noise_var {nv}");
    assert_eq!(meta["shape"], serde_json::json!([2, 4, 72, 14, 8, 4]));
    assert_eq!(meta["file"], "ch.npy");
    assert_eq!(meta["frames"].as_array().unwrap().len(), 2);
    // K·Δf = 72 × 15 kHz.
    assert_close(f64_of(&meta["bandwidth_hz"]), 1.08e6, 1e-12, "bandwidth");
    // No temporary files are left beside the outputs.
    assert_eq!(listing(d.path()), vec!["ch.json", "ch.npy"]);
}

#[test]
fn channel_small_config_is_deterministic_per_seed() {
    let d = tmp();
    let p = d.path();
    write(p, "small.toml", SMALL);
    let gen = |seed: &str, out: &str| {
        ok(
            &[
                "link",
                "channel",
                "--config",
                "small.toml",
                "--seed",
                seed,
                "--frames",
                "2",
                "--out",
                out,
            ],
            p,
        );
        std::fs::read(p.join(out)).unwrap()
    };
    let a = gen("3", "a.npy");
    let b = gen("3", "b.npy");
    let c = gen("4", "c.npy");
    assert_eq!(parse_npy_header(&a).shape, vec![2, 4, 6, 2, 8, 4]);
    assert!(a == b, "same seed must give identical bytes");
    assert!(a != c, "different seeds must give different channels");
    // The sidecars agree too (apart from the file name).
    let meta = |name: &str| -> Value {
        serde_json::from_slice(&std::fs::read(p.join(name)).unwrap()).unwrap()
    };
    assert_eq!(meta("a.json")["noise_var"], meta("b.json")["noise_var"]);
    assert_eq!(meta("a.json")["frames"], meta("b.json")["frames"]);
    assert_eq!(meta("a.json")["config"]["subcarriers"], 6);
    assert_eq!(meta("a.json")["config"]["symbols"], 2);
    // Frames of one file differ (the drift and the fast fading evolve).
    let (_, vals) = npy_c16(&a);
    let half = vals.len() / 2;
    assert!(vals[..half] != vals[half..]);
}

#[test]
fn channel_writes_into_new_directory() {
    let d = tmp();
    write(d.path(), "small.toml", SMALL);
    ok(
        &[
            "link",
            "channel",
            "--config",
            "small.toml",
            "--out",
            "sub/dir/x.npy",
        ],
        d.path(),
    );
    assert!(d.path().join("sub/dir/x.npy").is_file());
    assert!(d.path().join("sub/dir/x.json").is_file());
}

#[test]
fn channel_bad_inputs_leave_nothing() {
    let d = tmp();
    let p = d.path();
    write(p, "unknown.toml", "subcarriers = 6\nsubcarrier = 7\n");
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "unknown.toml",
            "--out",
            "x.npy",
        ],
        p,
        &["unknown field", "subcarrier"],
    );
    write(p, "zero.toml", "subcarriers = 0\n");
    fails_leaving_nothing(
        &["link", "channel", "--config", "zero.toml", "--out", "x.npy"],
        p,
        &["subcarriers"],
    );
    write(p, "syntax.toml", "subcarriers = = 6\n");
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "syntax.toml",
            "--out",
            "x.npy",
        ],
        p,
        &["invalid link config"],
    );
    write(p, "type.toml", "subcarriers = \"six\"\n");
    fails_leaving_nothing(
        &["link", "channel", "--config", "type.toml", "--out", "x.npy"],
        p,
        &["invalid"],
    );
    write(p, "nouav.toml", "uav_positions_m = []\n");
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "nouav.toml",
            "--out",
            "x.npy",
        ],
        p,
        &["UAV positions"],
    );
    // An array size whose port count overflows is an error, not an arithmetic panic.
    write(
        p,
        "huge.toml",
        "uav_array = { n_horizontal = 9223372036854775807, n_vertical = 4 }\n",
    );
    fails_leaving_nothing(
        &["link", "channel", "--config", "huge.toml", "--out", "x.npy"],
        p,
        &["64 ports"],
    );
    write(p, "small.toml", SMALL);
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "small.toml",
            "--frames",
            "0",
            "--out",
            "x.npy",
        ],
        p,
        &["--frames"],
    );
    // Frames are streamed to the file, so the bound is the disk: 10⁸ default frames are 206 TB.
    fails_leaving_nothing(
        &["link", "channel", "--frames", "100000000", "--out", "x.npy"],
        p,
        &["--frames 100000000", "GB", "free"],
    );
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "missing.toml",
            "--out",
            "x.npy",
        ],
        p,
        &["missing.toml"],
    );
    // The JSON sidecar would overwrite an output named *.json.
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "small.toml",
            "--out",
            "x.json",
        ],
        p,
        &["sidecar"],
    );
    // A failing config does not create the output directory either.
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "unknown.toml",
            "--out",
            "newdir/x.npy",
        ],
        p,
        &["unknown field"],
    );
}

// ----------------------------------------------------------------------------------------- search

fn search_json(p: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["link", "search", "--channel", "ch.npy", "--json"];
    args.extend_from_slice(extra);
    ok_json(&args, p)
}

fn check_search_shape(v: &Value, uavs: &[u64], cb_len: u64) {
    let n = uavs.len();
    let words = v["codewords"].as_array().unwrap();
    assert_eq!(words.len(), n);
    for (c, &u) in words.iter().zip(uavs) {
        for key in ["uav", "index", "i11", "i12", "i2"] {
            assert!(c[key].is_u64(), "codeword lacks {key}: {c}");
        }
        assert_eq!(c["uav"].as_u64(), Some(u));
        let k = c["index"].as_u64().unwrap();
        assert!(k < cb_len);
        // Flat index of (i11, i12, i2) for the 4-port codebook (N2·O2 = 1): (i11 + i12)·4 + i2.
        if cb_len == 32 {
            assert_eq!(c["i12"].as_u64(), Some(0));
            assert_eq!(
                k,
                (c["i11"].as_u64().unwrap() + c["i12"].as_u64().unwrap()) * 4
                    + c["i2"].as_u64().unwrap()
            );
        }
    }
    assert_eq!(v["combinations"].as_u64(), Some(cb_len.pow(n as u32)));
    assert_eq!(f64s(&v["rates_bps_hz"]).len(), n);
    assert_eq!(
        v["uavs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect::<Vec<_>>(),
        uavs
    );
    assert_eq!(v["single_user_best"].as_array().unwrap().len(), n);
}

#[test]
fn search_sum_rate_on_generated_channel() {
    let d = tmp();
    let p = d.path();
    small_channel(p);
    let meta: Value = serde_json::from_slice(&std::fs::read(p.join("ch.json")).unwrap()).unwrap();
    let v = search_json(p, &["--objective", "sum-rate", "--uavs", "0,2"]);
    check_search_shape(&v, &[0, 2], 32);
    assert_eq!(v["objective"], "sum-rate");
    assert_eq!(v["objective_unit"], "bit/s/Hz");
    // σ² and B come from the sidecar.
    assert_eq!(v["noise_var"], meta["noise_var"]);
    assert_close(f64_of(&v["bandwidth_hz"]), 6.0 * 15e3, 1e-12, "bandwidth");
    assert_eq!(v["resource_elements"].as_u64(), Some(12));
    let rates = f64s(&v["rates_bps_hz"]);
    assert!(rates.iter().all(|r| r.is_finite() && *r > 0.0));
    assert_close(
        f64_of(&v["objective_value"]),
        rates.iter().sum(),
        1e-12,
        "objective",
    );
    let tp = f64s(&v["throughput_bps"]);
    assert_close(tp[0], rates[0] * 9e4, 1e-12, "throughput");
    assert!(v["latency_s"].is_null());

    // Alone, a UAV's joint optimum is its single-user best.
    let one = search_json(p, &["--objective", "sum-rate", "--uavs", "3"]);
    check_search_shape(&one, &[3], 32);
    let single = &one["single_user_best"][0];
    assert_eq!(one["codewords"][0]["index"], single["index"]);
    assert_close(
        f64s(&one["rates_bps_hz"])[0],
        f64_of(&single["rate_bps_hz"]),
        1e-12,
        "single-user rate",
    );

    // Explicit --noise-var overrides the sidecar and a larger σ² lowers the optimum.
    let nv = f64_of(&meta["noise_var"]) * 100.0;
    let noisier = search_json(
        p,
        &[
            "--objective",
            "sum-rate",
            "--uavs",
            "0,2",
            "--noise-var",
            &nv.to_string(),
        ],
    );
    assert!(f64_of(&noisier["objective_value"]) < f64_of(&v["objective_value"]));

    // Frame 1 of the 2-frame file is a different channel.
    let f1 = search_json(
        p,
        &["--objective", "sum-rate", "--uavs", "0,2", "--frame", "1"],
    );
    assert_eq!(f1["frame"].as_u64(), Some(1));
    assert_ne!(f1["objective_value"], v["objective_value"]);

    // Text output.
    let out = ok(
        &[
            "link",
            "search",
            "--channel",
            "ch.npy",
            "--objective",
            "sum-rate",
            "--uavs",
            "1",
        ],
        p,
    );
    assert!(
        out.contains("32 combinations") && out.contains("bit/s/Hz"),
        "{out}"
    );
}

#[test]
fn search_min_rate_and_min_max_latency() {
    let d = tmp();
    let p = d.path();
    small_channel(p);
    let v = search_json(p, &["--objective", "min-rate", "--uavs", "1,3"]);
    check_search_shape(&v, &[1, 3], 32);
    let rates = f64s(&v["rates_bps_hz"]);
    assert_close(
        f64_of(&v["objective_value"]),
        rates.iter().cloned().fold(f64::INFINITY, f64::min),
        1e-12,
        "min rate",
    );
    let sum = search_json(p, &["--objective", "sum-rate", "--uavs", "1,3"]);
    // Each objective is optimal for itself.
    assert!(
        rates.iter().sum::<f64>() <= f64_of(&sum["objective_value"]) + 1e-9,
        "min-rate's sum exceeds the sum-rate optimum"
    );
    let sum_rates = f64s(&sum["rates_bps_hz"]);
    assert!(
        sum_rates.iter().cloned().fold(f64::INFINITY, f64::min)
            <= f64_of(&v["objective_value"]) + 1e-9
    );

    let bits = [645120.0, 322560.0];
    let lat = search_json(
        p,
        &[
            "--objective",
            "min-max-latency",
            "--uavs",
            "1,3",
            "--bits",
            "645120,322560",
        ],
    );
    check_search_shape(&lat, &[1, 3], 32);
    assert_eq!(lat["objective_unit"], "s");
    let rates = f64s(&lat["rates_bps_hz"]);
    let l = f64s(&lat["latency_s"]);
    assert_eq!(l.len(), 2);
    for u in 0..2 {
        assert_close(l[u], bits[u] / (rates[u] * 9e4), 1e-9, "latency = D/(R·B)");
    }
    assert_close(
        f64_of(&lat["objective_value"]),
        l.iter().cloned().fold(0.0, f64::max),
        1e-9,
        "max latency",
    );
    // --bandwidth-hz overrides the sidecar's bandwidth.
    let wide = search_json(
        p,
        &[
            "--objective",
            "min-max-latency",
            "--uavs",
            "1,3",
            "--bits",
            "645120,322560",
            "--bandwidth-hz",
            "1.8e5",
        ],
    );
    assert_close(
        f64_of(&wide["objective_value"]),
        f64_of(&lat["objective_value"]) / 2.0,
        1e-9,
        "latency halves with twice the bandwidth",
    );
}

#[test]
fn search_accepts_4d_and_5d_files() {
    let d = tmp();
    let p = d.path();
    // [uav = 2, subcarrier = 3, rx = 2, tx = 4].
    let vals = pseudo_random(2 * 3 * 2 * 4, 7);
    write_c16(p, "h4.npy", &[2, 3, 2, 4], &vals);
    write_c16(p, "h5.npy", &[2, 3, 1, 2, 4], &vals);
    write_c16(p, "h6.npy", &[1, 2, 3, 1, 2, 4], &vals);
    let run = |file: &str| {
        ok_json(
            &[
                "link",
                "search",
                "--channel",
                file,
                "--objective",
                "sum-rate",
                "--noise-var",
                "0.1",
                "--json",
            ],
            p,
        )
    };
    let v4 = run("h4.npy");
    check_search_shape(&v4, &[0, 1], 32);
    assert_eq!(v4["resource_elements"].as_u64(), Some(3));
    // No sidecar: the bandwidth falls back to 1.08 MHz.
    assert_close(
        f64_of(&v4["bandwidth_hz"]),
        1.08e6,
        1e-12,
        "default bandwidth",
    );
    for other in ["h5.npy", "h6.npy"] {
        let v = run(other);
        assert_eq!(v["codewords"], v4["codewords"], "{other}");
        assert_eq!(v["rates_bps_hz"], v4["rates_bps_hz"], "{other}");
    }
    // complex64 is accepted too.
    let mut body = Vec::new();
    for &(a, b) in &vals {
        body.extend_from_slice(&(a as f32).to_le_bytes());
        body.extend_from_slice(&(b as f32).to_le_bytes());
    }
    write(p, "h8.npy", npy_bytes("<c8", &[2, 3, 2, 4], &body));
    check_search_shape(&run("h8.npy"), &[0, 1], 32);
    // 2 transmit antennas: the 2-port codebook (4 codewords).
    write_c16(p, "h2tx.npy", &[2, 1, 3, 2], &pseudo_random(12, 9));
    check_search_shape(&run("h2tx.npy"), &[0, 1], 4);
}

#[test]
fn search_finds_the_matched_codeword() {
    let d = tmp();
    let p = d.path();
    let cb = ok_json(&["link", "codebook", "--ports", "4", "--json"], p);
    let k = 13usize;
    let w: Vec<(f64, f64)> = cb["codewords"][k]["w"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| {
            let v = f64s(x);
            (v[0], -v[1]) // conj(w): h·w_k = ‖w_k‖² = 1, every other |h·w_j| < 1
        })
        .collect();
    write_c16(p, "m.npy", &[1, 1, 1, 4], &w);
    let v = ok_json(
        &[
            "link",
            "search",
            "--channel",
            "m.npy",
            "--objective",
            "sum-rate",
            "--noise-var",
            "0.25",
            "--json",
        ],
        p,
    );
    assert_eq!(v["codewords"][0]["index"].as_u64(), Some(k as u64));
    assert_eq!(v["codewords"][0]["i11"], cb["codewords"][k]["i11"]);
    assert_eq!(v["codewords"][0]["i2"], cb["codewords"][k]["i2"]);
    assert_close(
        f64s(&v["rates_bps_hz"])[0],
        5f64.log2(),
        1e-9,
        "rate = log2(1 + 1/σ²)",
    );
}

#[test]
fn search_bad_inputs_leave_nothing() {
    let d = tmp();
    let p = d.path();
    small_channel(p);
    let s = |extra: &[&str], words: &[&str]| {
        let mut args = vec!["link", "search", "--channel", "ch.npy"];
        args.extend_from_slice(extra);
        fails_leaving_nothing(&args, p, words)
    };
    s(&["--objective", "max-rate"], &["invalid value", "sum-rate"]);
    s(
        &["--objective", "sum-rate", "--uavs", "0,4"],
        &["out of range"],
    );
    s(&["--objective", "sum-rate", "--uavs", "1,1"], &["twice"]);
    s(&["--objective", "sum-rate", "--uavs", "x"], &["--uavs"]);
    s(
        &["--objective", "sum-rate", "--uavs", ","],
        &["at least one UAV"],
    );
    s(
        &["--objective", "sum-rate", "--uavs", "0", "--noise-var=-1"],
        &["noise variance"],
    );
    s(
        &[
            "--objective",
            "sum-rate",
            "--uavs",
            "0",
            "--noise-var",
            "-1",
        ],
        &["noise variance"],
    );
    s(
        &["--objective", "sum-rate", "--uavs", "0", "--noise-var", "0"],
        &["noise variance"],
    );
    s(
        &["--objective", "sum-rate", "--uavs", "0", "--frame", "2"],
        &["--frame 2", "out of range"],
    );
    s(
        &[
            "--objective",
            "min-max-latency",
            "--uavs",
            "0,1",
            "--bits",
            "645120",
        ],
        &["--bits", "1 sizes for 2"],
    );
    s(
        &["--objective", "min-max-latency", "--uavs", "0,1"],
        &["needs --bits"],
    );
    s(
        &["--objective", "min-max-latency", "--uavs", "0", "--bits=-5"],
        &["data sizes"],
    );
    s(
        &[
            "--objective",
            "min-max-latency",
            "--uavs",
            "0",
            "--bits",
            "1",
            "--bandwidth-hz",
            "0",
        ],
        &["bandwidth"],
    );
    s(
        &[
            "--objective",
            "sum-rate",
            "--uavs",
            "0,1",
            "--max-combinations",
            "1000",
        ],
        &["exceed"],
    );
    fails_leaving_nothing(
        &[
            "link",
            "search",
            "--channel",
            "other.npy",
            "--objective",
            "sum-rate",
        ],
        p,
        &["other.npy"],
    );

    // Hand-written files with wrong content.
    let vals = pseudo_random(2 * 3 * 2 * 4, 1);
    write_c16(p, "ok4.npy", &[2, 3, 2, 4], &vals);
    let file = |name: &str, extra: &[&str], words: &[&str]| {
        let mut args = vec![
            "link",
            "search",
            "--channel",
            name,
            "--objective",
            "sum-rate",
            "--noise-var",
            "1",
        ];
        args.extend_from_slice(extra);
        fails_leaving_nothing(&args, p, words)
    };
    // Without a sidecar, σ² must be given.
    fails_leaving_nothing(
        &[
            "link",
            "search",
            "--channel",
            "ok4.npy",
            "--objective",
            "sum-rate",
        ],
        p,
        &["--noise-var is required"],
    );
    file("ok4.npy", &["--frame", "1"], &["out of range", "1 frame"]);
    write_c16(p, "d3.npy", &[2, 3, 8], &pseudo_random(48, 2));
    file("d3.npy", &[], &["shape"]);
    write_c16(p, "d7.npy", &[1, 1, 1, 1, 1, 1, 4], &pseudo_random(4, 2));
    file("d7.npy", &[], &["shape"]);
    write_c16(p, "empty.npy", &[0, 3, 2, 4], &[]);
    file("empty.npy", &[], &["empty axis"]);
    write_c16(p, "tx3.npy", &[2, 3, 2, 3], &pseudo_random(36, 2));
    file("tx3.npy", &[], &["3 transmit antennas"]);
    let mut nan = vals.clone();
    nan[17] = (f64::NAN, 0.0);
    write_c16(p, "nan.npy", &[2, 3, 2, 4], &nan);
    file("nan.npy", &[], &["non-finite"]);
    let mut inf = vals.clone();
    inf[3] = (0.0, f64::INFINITY);
    write_c16(p, "inf.npy", &[2, 3, 2, 4], &inf);
    file("inf.npy", &[], &["non-finite"]);
    let good = std::fs::read(p.join("ok4.npy")).unwrap();
    write(p, "trunc.npy", &good[..good.len() - 5]);
    file("trunc.npy", &[], &["npy", "bytes"]);
    write(p, "trunc_header.npy", &good[..40]);
    file("trunc_header.npy", &[], &["npy"]);
    write(p, "garbage.npy", b"this is not numpy at all");
    file("garbage.npy", &[], &["magic"]);
    let reals: Vec<u8> = (0..48).flat_map(|i| (i as f64).to_le_bytes()).collect();
    write(p, "real.npy", npy_bytes("<f8", &[2, 3, 2, 4], &reals));
    file("real.npy", &[], &["dtype", "complex"]);
    let mut fortran = good.clone();
    let pos = fortran.windows(5).position(|w| w == b"False").unwrap();
    fortran[pos..pos + 5].copy_from_slice(b"True ");
    write(p, "fortran.npy", fortran);
    file("fortran.npy", &[], &["fortran"]);
    // A broken sidecar is reported as malformed, with or without an explicit σ² (see
    // malformed_sidecar_is_named_and_overrides_are_noted).
    write(p, "ok4.json", "{not json");
    fails_leaving_nothing(
        &[
            "link",
            "search",
            "--channel",
            "ok4.npy",
            "--objective",
            "sum-rate",
        ],
        p,
        &["ok4.json", "malformed"],
    );
    write(p, "ok4.json", "{\"noise_var\": -3}");
    fails_leaving_nothing(
        &[
            "link",
            "search",
            "--channel",
            "ok4.npy",
            "--objective",
            "sum-rate",
        ],
        p,
        &["noise variance"],
    );
}

#[test]
fn link_physical_options_are_checked() {
    let d = tmp();
    let p = d.path();
    small_channel(p);
    let search = |extra: &[&str], words: &[&str]| {
        let mut args = vec![
            "link",
            "search",
            "--channel",
            "ch.npy",
            "--objective",
            "sum-rate",
        ];
        args.extend_from_slice(extra);
        fails_leaving_nothing(&args, p, words)
    };
    // Every bandwidth, for every objective: finite and > 0.
    for bw in ["-5", "0", "NaN", "inf", "-inf"] {
        search(
            &[&format!("--bandwidth-hz={bw}")],
            &["--bandwidth-hz", "bandwidth", "> 0"],
        );
    }
    search(&["--bandwidth-hz", "-5"], &["--bandwidth-hz", "> 0"]);
    for nv in ["NaN", "inf"] {
        search(
            &[&format!("--noise-var={nv}")],
            &["--noise-var", "noise variance"],
        );
    }
    // Data sizes: finite and > 0 bits, also outside min-max-latency (they give the latencies).
    for bits in ["0,1", "1,NaN", "inf,1", "-1,1"] {
        search(&["--uavs", "0,1", &format!("--bits={bits}")], &["--bits"]);
    }
    // A sidecar's bandwidth is checked like the option.
    let meta: Value = serde_json::from_slice(&std::fs::read(p.join("ch.json")).unwrap()).unwrap();
    let mut bad = meta.clone();
    bad["bandwidth_hz"] = Value::from(-5.0);
    write(p, "ch.json", serde_json::to_vec(&bad).unwrap());
    search(&[], &["ch.json", "bandwidth_hz", "> 0"]);
    write(p, "ch.json", serde_json::to_vec(&meta).unwrap());
    // simulate's data size.
    write(p, "two.toml", SMALL_TWO_UAVS);
    for bits in ["0", "NaN", "inf"] {
        fails_leaving_nothing(
            &[
                "link",
                "simulate",
                "--config",
                "two.toml",
                &format!("--bits={bits}"),
                "--out",
                "sim",
            ],
            p,
            &["--bits", "> 0"],
        );
    }
    // Config positions and angles must be finite (TOML can write nan and inf).
    write(p, "nanbs.toml", "bs_position_m = [nan, 0.0, 25.0]\n");
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "nanbs.toml",
            "--out",
            "c.npy",
        ],
        p,
        &["bs_position_m", "finite"],
    );
    write(
        p,
        "nanor.toml",
        "[bs_orientation]\nbearing_rad = inf\ndowntilt_rad = 0.0\nslant_rad = 0.0\n",
    );
    fails_leaving_nothing(
        &[
            "link",
            "channel",
            "--config",
            "nanor.toml",
            "--out",
            "c.npy",
        ],
        p,
        &["bs_orientation", "finite"],
    );
}

#[test]
fn malformed_sidecar_is_named_and_overrides_are_noted() {
    let d = tmp();
    let p = d.path();
    let vals = pseudo_random(2 * 3 * 2 * 4, 4);
    write_c16(p, "h.npy", &[2, 3, 2, 4], &vals);
    let args = |extra: &[&'static str]| -> Vec<&'static str> {
        let mut a = vec![
            "link",
            "search",
            "--channel",
            "h.npy",
            "--objective",
            "sum-rate",
        ];
        a.extend_from_slice(extra);
        a
    };
    // Malformed JSON and a JSON that is not an object: named, with the parse error, whether or
    // not --noise-var is given.
    for (body, words) in [
        ("{\"noise_var\": 0.5,", &["h.json", "malformed", "EOF"][..]),
        ("[0.5]", &["h.json", "malformed", "object"][..]),
        (
            "{\"noise_var\": \"x\"}",
            &["h.json", "noise_var", "number"][..],
        ),
    ] {
        write(p, "h.json", body);
        fails_leaving_nothing(&args(&[]), p, words);
        fails_leaving_nothing(&args(&["--noise-var", "1"]), p, words);
    }
    // No sidecar: --noise-var is required and the message names the file looked for.
    std::fs::remove_file(p.join("h.json")).unwrap();
    fails_leaving_nothing(&args(&[]), p, &["--noise-var is required", "h.json"]);
    // Sidecar and --noise-var disagree: the option wins, documented in --help, and stderr says so.
    write(p, "h.json", "{\"noise_var\": 0.5, \"bandwidth_hz\": 2e5}");
    let run = |extra: &[&'static str]| {
        let out = bhu(&args(extra), p);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        (v, text(&out.stderr))
    };
    let (v, err) = run(&["--json"]);
    assert_eq!(f64_of(&v["noise_var"]), 0.5);
    assert_eq!(f64_of(&v["bandwidth_hz"]), 2e5);
    assert!(!err.contains("overrides"), "{err}");
    let (v, err) = run(&["--json", "--noise-var", "1", "--bandwidth-hz", "1e5"]);
    assert_eq!(f64_of(&v["noise_var"]), 1.0);
    assert_eq!(f64_of(&v["bandwidth_hz"]), 1e5);
    for w in ["--noise-var", "--bandwidth-hz", "overrides", "h.json"] {
        assert!(err.contains(w), "stderr lacks {w}: {err}");
    }
    // The same value is no disagreement.
    let (_, err) = run(&["--json", "--noise-var", "0.5"]);
    assert!(!err.contains("overrides"), "{err}");
    let help = ok(&["link", "search", "--help"], p);
    assert!(help.contains("--noise-var wins"), "{help}");
}

#[test]
fn list_options_reject_empty_items_duplicates_and_non_finite_numbers() {
    let d = tmp();
    let p = d.path();
    small_channel(p);
    let search = |extra: &[&str], words: &[&str]| {
        let mut args = vec![
            "link",
            "search",
            "--channel",
            "ch.npy",
            "--objective",
            "sum-rate",
        ];
        args.extend_from_slice(extra);
        fails_leaving_nothing(&args, p, words)
    };
    for uavs in ["0,,1", "0,1,", ",0", "0, ,1"] {
        search(&["--uavs", uavs], &["--uavs", "empty"]);
    }
    search(&["--uavs", "0,1,0"], &["--uavs", "UAV 0 twice"]);
    search(
        &["--uavs", "0,1", "--bits", "1,,2"],
        &["--bits", "item 2 is empty"],
    );
    search(
        &["--uavs", "0", "--bits", "NaN"],
        &["--bits", "not a finite number"],
    );
    // The same helper parses every list option of the CLI, before any file is read.
    let d1 = p.join("no-data");
    let dd = d1.to_str().unwrap();
    fails_leaving_nothing(
        &[
            "importance",
            "eval",
            "--checkpoint",
            "no-run",
            "--data",
            dd,
            "--kappas=0.1,,0.2",
        ],
        p,
        &["--kappas", "empty"],
    );
    fails_leaving_nothing(
        &[
            "importance",
            "eval",
            "--checkpoint",
            "no-run",
            "--data",
            dd,
            "--kappas=0.1,NaN",
        ],
        p,
        &["--kappas", "not a finite number"],
    );
    fails_leaving_nothing(
        &[
            "importance",
            "train",
            "--data",
            dd,
            "--out",
            "run",
            "--channels",
            "4,,8",
        ],
        p,
        &["--channels", "empty"],
    );
    for (uavs, words) in [("0,,1", "empty"), ("1,1", "UAV 1 twice")] {
        fails_leaving_nothing(
            &[
                "eval",
                "--checkpoint",
                "no-run",
                "--data",
                dd,
                "--uavs",
                uavs,
            ],
            p,
            &["--uavs", words],
        );
    }
}

// --------------------------------------------------------------------------------------- simulate

#[test]
fn simulate_writes_tables_summary_and_png() {
    let d = tmp();
    let p = d.path();
    write(p, "two.toml", SMALL_TWO_UAVS);
    ok(
        &[
            "link", "simulate", "--config", "two.toml", "--frames", "2", "--out", "sim",
        ],
        p,
    );
    let dir = p.join("sim");
    assert_eq!(
        listing(&dir),
        vec![
            "per_frame.csv",
            "per_uav.csv",
            "rate_cdf.png",
            "summary.json"
        ]
    );
    let per_uav = std::fs::read_to_string(dir.join("per_uav.csv")).unwrap();
    let mut lines = per_uav.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "frame");
    for col in [
        "uav",
        "policy",
        "index",
        "i11",
        "i12",
        "i2",
        "rate_bps_hz",
        "latency_s",
    ] {
        assert!(header.contains(&col), "per_uav.csv lacks {col}");
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // 2 frames × 3 policies × 2 UAVs.
    assert_eq!(rows.len(), 12);
    let rate_col = header.iter().position(|c| *c == "rate_bps_hz").unwrap();
    for r in &rows {
        assert_eq!(r.len(), header.len());
        let rate: f64 = r[rate_col].parse().unwrap();
        assert!(rate.is_finite() && rate >= 0.0);
    }
    let policy_col = header.iter().position(|c| *c == "policy").unwrap();
    let policies: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[policy_col]).collect();
    assert_eq!(
        policies.into_iter().collect::<Vec<_>>(),
        vec!["fixed-0", "joint-search", "single-best"]
    );
    let per_frame = std::fs::read_to_string(dir.join("per_frame.csv")).unwrap();
    assert!(per_frame.starts_with("frame,policy,"));
    assert_eq!(per_frame.lines().count(), 1 + 2 * 3);
    let summary: Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames"].as_u64(), Some(2));
    assert!(f64_of(&summary["noise_var_w"]) > 0.0);
    for pol in ["joint-search", "single-best", "fixed-0", "bounds"] {
        assert!(
            summary["policies"].get(pol).is_some(),
            "summary lacks {pol}"
        );
    }
    let png = std::fs::read(dir.join("rate_cdf.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn simulate_bad_inputs_leave_nothing() {
    let d = tmp();
    let p = d.path();
    write(p, "unknown.toml", "subcarriers = 6\nfrobnicate = true\n");
    fails_leaving_nothing(
        &[
            "link",
            "simulate",
            "--config",
            "unknown.toml",
            "--frames",
            "1",
            "--out",
            "sim",
        ],
        p,
        &["unknown field", "frobnicate"],
    );
    write(p, "two.toml", SMALL_TWO_UAVS);
    fails_leaving_nothing(
        &[
            "link", "simulate", "--config", "two.toml", "--frames", "0", "--out", "sim",
        ],
        p,
        &["--frames"],
    );
    fails_leaving_nothing(
        &[
            "link",
            "simulate",
            "--config",
            "two.toml",
            "--bits=-1",
            "--out",
            "sim",
        ],
        p,
        &["--bits"],
    );
    fails_leaving_nothing(
        &[
            "link",
            "simulate",
            "--config",
            "two.toml",
            "--search-symbols",
            "0",
            "--out",
            "sim",
        ],
        p,
        &["--search-symbols"],
    );
    fails_leaving_nothing(
        &[
            "link",
            "simulate",
            "--config",
            "two.toml",
            "--objective",
            "best",
            "--out",
            "sim",
        ],
        p,
        &["invalid value"],
    );
}
