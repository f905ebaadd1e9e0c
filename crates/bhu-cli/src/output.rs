//! Writing results: atomic files, JSON to stdout, CSV.

use anyhow::{Context, Result};
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file and a rename, so nothing is half-written.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    bhu_npy::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Pretty JSON of `value` to `path`.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Prints JSON to stdout.
pub fn print_json(value: &serde_json::Value) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

/// Creates `dir` (and parents) with a clear message on failure.
pub fn ensure_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating directory {}", dir.display()))
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>10} [{bar:40.cyan/blue}] {pos}/{len} ({elapsed_precise}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// A value of a comma-separated option list: parsed with [`FromStr`](std::str::FromStr), then
/// checked (numbers must be finite).
pub trait ListItem: std::str::FromStr {
    /// Whether the parsed value is usable (false for NaN and ±∞).
    fn is_finite_value(&self) -> bool {
        true
    }
}

impl ListItem for usize {}
impl ListItem for u32 {}
impl ListItem for u64 {}
impl ListItem for f64 {
    fn is_finite_value(&self) -> bool {
        self.is_finite()
    }
}
impl ListItem for f32 {
    fn is_finite_value(&self) -> bool {
        self.is_finite()
    }
}

/// Parses a comma-separated option value such as "0,2,3" or "0.05,0.15" (spaces around items
/// are allowed). Every list option of the CLI goes through here: an empty list, an empty item
/// ("0,,1", a leading or trailing comma), a value that does not parse and a non-finite number
/// (NaN, inf) are errors naming the option `what`.
pub fn parse_list<T: ListItem>(text: &str, what: &str) -> Result<Vec<T>> {
    if text.trim().is_empty() {
        anyhow::bail!("{what} is empty: give comma-separated values");
    }
    text.split(',')
        .map(str::trim)
        .enumerate()
        .map(|(i, s)| {
            if s.is_empty() {
                anyhow::bail!("{what} {text:?}: item {} is empty (a stray comma?)", i + 1);
            }
            let v = s
                .parse::<T>()
                .map_err(|_| anyhow::anyhow!("{what}: '{s}' is not a valid value"))?;
            if !v.is_finite_value() {
                anyhow::bail!("{what}: '{s}' is not a finite number");
            }
            Ok(v)
        })
        .collect()
}

/// Parses a UAV index list such as "0,2,3" with [`parse_list`]; it must name at least one UAV and
/// no UAV twice.
pub fn parse_uav_list(text: &str, what: &str) -> Result<Vec<usize>> {
    if text.split(',').all(|s| s.trim().is_empty()) {
        anyhow::bail!("{what} must list at least one UAV, e.g. 0,1,2,3");
    }
    let uavs: Vec<usize> = parse_list(text, what)?;
    for (j, u) in uavs.iter().enumerate() {
        if uavs[..j].contains(u) {
            anyhow::bail!("{what} {text:?} lists UAV {u} twice");
        }
    }
    Ok(uavs)
}
