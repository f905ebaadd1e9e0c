//! Helpers shared by the CLI test files: run the real `bhu` binary and check clean results.

#![allow(dead_code)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bhu(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bhu"))
        .args(args)
        .current_dir(cwd)
        .env("RUST_BACKTRACE", "0")
        .env_remove("BHU_MEMORY_LIMIT_GB")
        .output()
        .expect("the bhu binary runs")
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs bhu, asserts success, returns stdout.
pub fn ok(args: &[&str], cwd: &Path) -> String {
    let out = bhu(args, cwd);
    assert!(
        out.status.success(),
        "bhu {args:?} failed ({:?})\nstdout:\n{}\nstderr:\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    assert!(!text(&out.stderr).contains("panicked"));
    text(&out.stdout)
}

/// Runs bhu with `--json` output and parses stdout.
pub fn ok_json(args: &[&str], cwd: &Path) -> Value {
    let stdout = ok(args, cwd);
    serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("bhu {args:?} printed invalid JSON ({e}):\n{stdout}"))
}

/// Runs bhu, asserts a clean failure: non-zero exit, no panic, and a stderr message containing
/// every one of `words` (case-insensitive). Returns stderr.
pub fn fails(args: &[&str], cwd: &Path, words: &[&str]) -> String {
    let out = bhu(args, cwd);
    let stderr = text(&out.stderr);
    assert!(
        !out.status.success(),
        "bhu {args:?} should fail but succeeded\nstdout:\n{}",
        text(&out.stdout)
    );
    assert_ne!(
        out.status.code(),
        Some(101),
        "bhu {args:?} exited like a panic:\n{stderr}"
    );
    assert!(
        out.status.code().is_some(),
        "bhu {args:?} died from a signal:\n{stderr}"
    );
    assert!(
        !stderr.contains("panicked"),
        "bhu {args:?} panicked:\n{stderr}"
    );
    assert!(!stderr.trim().is_empty(), "bhu {args:?} failed silently");
    let lower = stderr.to_lowercase();
    for w in words {
        assert!(
            lower.contains(&w.to_lowercase()),
            "bhu {args:?}: stderr lacks {w:?}:\n{stderr}"
        );
    }
    stderr
}

/// Sorted names of the entries of `dir`.
pub fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

pub fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

pub fn write(dir: &Path, name: &str, content: impl AsRef<[u8]>) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

pub fn f64_of(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

pub fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
}

pub fn assert_close(a: f64, b: f64, rel: f64, what: &str) {
    assert!(close(a, b, rel), "{what}: {a} vs {b} (rel tol {rel})");
}

/// A minimal `.npy` (version 1.0) writer for test inputs: `descr` such as '<c16' or '<f8', and the
/// raw little-endian body.
pub fn npy_bytes(descr: &str, shape: &[usize], body: &[u8]) -> Vec<u8> {
    let shape_text = match shape.len() {
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(body);
    out
}

/// A parsed `.npy` header, read independently of bhu-npy.
#[derive(Debug)]
pub struct NpyHeader {
    pub descr: String,
    pub fortran: bool,
    pub shape: Vec<usize>,
    pub data_offset: usize,
}

pub fn parse_npy_header(bytes: &[u8]) -> NpyHeader {
    assert!(bytes.len() >= 10, "file too short for a .npy header");
    assert_eq!(&bytes[..6], b"\x93NUMPY", "bad magic");
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => panic!("unknown .npy version {v}"),
    };
    let end = start + len;
    assert_eq!(
        end % 64,
        0,
        "data must start 64-byte aligned (NumPy convention)"
    );
    let header = std::str::from_utf8(&bytes[start..end]).expect("ASCII header");
    assert!(header.ends_with('\n'), "header must end with a newline");
    let after = |key: &str| -> &str {
        let p = header
            .find(&format!("'{key}':"))
            .unwrap_or_else(|| panic!("no {key} in {header}"));
        header[p + key.len() + 3..].trim_start()
    };
    let descr_text = after("descr");
    let descr = descr_text[1..descr_text[1..].find('\'').unwrap() + 1].to_string();
    let fortran = after("fortran_order").starts_with("True");
    let shape_text = after("shape");
    let shape = shape_text[1..shape_text.find(')').unwrap()]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    NpyHeader {
        descr,
        fortran,
        shape,
        data_offset: end,
    }
}

/// A tiny perception run folder (`config.toml` + `model.safetensors`, seeded weights) at `dir`.
pub fn tiny_perception_run(dir: &Path, seed: u64) -> PathBuf {
    use bhu_perception::checkpoint::save_safetensors;
    use bhu_perception::config::PerceptionConfig;
    std::fs::create_dir_all(dir).unwrap();
    let text = include_str!("../../../bhu-perception/tests/data/tiny_model.toml");
    std::fs::write(dir.join("config.toml"), text).unwrap();
    let cfg = PerceptionConfig::from_toml(text).unwrap();
    let model = cfg
        .init_seeded(seed, &bhu_perception::Device::flex())
        .unwrap();
    save_safetensors(&model, &dir.join("model.safetensors")).unwrap();
    dir.to_path_buf()
}

/// A closed-loop configuration for the fixture: 2 UAVs (cameras 0 and 2) on a small link, every
/// scene.
pub const TINY_LOOP: &str = r#"
cameras = [0, 2]
kappas = [0.1, 0.25]
split = "all"
[env.link]
uav_tx_power_dbm = -20.0
subcarriers = 12
symbols = 2
uav_positions_m = [[-25.0, -25.0, 50.0], [25.0, 25.0, 50.0]]
"#;
