//! Helpers shared by the CLI test files: run the real `bhu` binary and check clean results.

#![allow(dead_code)]

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

pub fn bhu(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bhu"))
        .args(args)
        .current_dir(cwd)
        .env("RUST_BACKTRACE", "0")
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
