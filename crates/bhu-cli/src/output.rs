//! Writing results: atomic files, JSON to stdout, CSV.

use anyhow::{Context, Result};
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file and a rename, so nothing is half-written.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    bhu_npy::write_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Writes a set of files so that a failure leaves none of them: targets that are folders are
/// refused first, every file is written and synced to a temporary sibling, and only when all are
/// on disk are they renamed into place. If a rename still fails, the files this call already put
/// in place are removed (a file that was there before under one of the names is not restored).
pub fn write_all_atomic(files: &[(std::path::PathBuf, Vec<u8>)]) -> Result<()> {
    for (path, _) in files {
        if path.is_dir() {
            anyhow::bail!("cannot write {}: it is a folder", path.display());
        }
    }
    let tmp_of = |path: &Path| {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        path.with_file_name(format!(".{name}.set{}", std::process::id()))
    };
    let mut temps = Vec::with_capacity(files.len());
    for (path, bytes) in files {
        let tmp = tmp_of(path);
        let written = std::fs::File::create(&tmp)
            .and_then(|mut f| std::io::Write::write_all(&mut f, bytes).and_then(|()| f.sync_all()));
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            for t in &temps {
                let _ = std::fs::remove_file(t);
            }
            return Err(e).with_context(|| format!("writing {}", path.display()));
        }
        temps.push(tmp);
    }
    for (i, ((path, _), tmp)) in files.iter().zip(&temps).enumerate() {
        if let Err(e) = std::fs::rename(tmp, path) {
            for (p, _) in &files[..i] {
                let _ = std::fs::remove_file(p);
            }
            for t in &temps[i..] {
                let _ = std::fs::remove_file(t);
            }
            return Err(e).with_context(|| format!("writing {}", path.display()));
        }
    }
    Ok(())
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

/// Environment variable that sets [`memory_limit_bytes`], in GB (10⁹ bytes).
pub const MEMORY_LIMIT_ENV: &str = "BHU_MEMORY_LIMIT_GB";

/// Default ceiling of [`memory_limit_bytes`]: 16 GB.
pub const DEFAULT_MEMORY_LIMIT_BYTES: u64 = 16_000_000_000;

/// The memory one command may plan for buffers whose size comes from its options or input:
/// `BHU_MEMORY_LIMIT_GB` when set (a positive number), else half of the machine's memory
/// (`/proc/meminfo`, or the container's cgroup limit when lower) and at most 16 GB (16 GB where
/// the memory is unknown).
pub fn memory_limit_bytes() -> Result<u64> {
    if let Ok(text) = std::env::var(MEMORY_LIMIT_ENV) {
        let gb: f64 = text
            .trim()
            .parse()
            .ok()
            .filter(|g: &f64| g.is_finite() && *g > 0.0)
            .ok_or_else(|| {
                anyhow::anyhow!("{MEMORY_LIMIT_ENV}={text:?}: give a positive number of GB")
            })?;
        return Ok((gb * 1e9) as u64);
    }
    let machine = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kb| kb * 1024)
    });
    // A container's own limit (cgroup v2), where one is set.
    let container = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|t| t.trim().parse::<u64>().ok());
    let total = match (machine, container) {
        (Some(m), Some(c)) => Some(m.min(c)),
        (m, c) => m.or(c),
    };
    Ok(total.map_or(DEFAULT_MEMORY_LIMIT_BYTES, |t| {
        (t / 2).min(DEFAULT_MEMORY_LIMIT_BYTES)
    }))
}

/// Refuses work whose estimated memory `bytes` is above [`memory_limit_bytes`], before anything
/// is allocated: the message names `what` (the option and its value), the estimate, the limit
/// and `advice`.
pub fn check_memory(what: &str, bytes: u128, advice: &str) -> Result<()> {
    let limit = memory_limit_bytes()?;
    if bytes > limit as u128 {
        anyhow::bail!(
            "{what} needs about {:.1} GB of memory, above the limit of {:.1} GB: {advice} (or \
             set {MEMORY_LIMIT_ENV})",
            bytes as f64 / 1e9,
            limit as f64 / 1e9
        );
    }
    Ok(())
}

/// Bytes free for this user on the file system holding `path` (its folder); `None` where that
/// cannot be read.
pub fn free_disk_bytes(path: &Path) -> Option<u64> {
    // The nearest folder that exists (the target's folder may not be created yet).
    let mut dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    while !dir.is_dir() {
        dir = match dir.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
    }
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated path and `st` a writable statvfs.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    let block = if st.f_frsize > 0 {
        st.f_frsize
    } else {
        st.f_bsize
    };
    Some((st.f_bavail as u64).saturating_mul(block as u64))
}

/// Refuses to write a file of `bytes` to `path` when the disk holding it has less free space,
/// before anything is written; the message names `what` (the option and its value) and `advice`.
pub fn check_disk(path: &Path, bytes: u128, what: &str, advice: &str) -> Result<()> {
    if let Some(free) = free_disk_bytes(path) {
        if bytes > free as u128 {
            anyhow::bail!(
                "{what} would write {:.1} GB to {}, more than the {:.1} GB free there: {advice}",
                bytes as f64 / 1e9,
                path.display(),
                free as f64 / 1e9
            );
        }
    }
    Ok(())
}

/// Name of the lock file that [`lock_dir`] keeps in a folder.
pub const LOCK_FILE: &str = ".bhu.lock";

/// An exclusive hold on a folder for one writing command; released when dropped or when the
/// process dies (an OS file lock, so a killed writer never leaves the folder locked).
#[derive(Debug)]
pub struct DirLock {
    _file: std::fs::File,
}

/// Takes `dir/.bhu.lock` (creating `dir`), or refuses when another process holds it, naming that
/// process's PID and command. The file stays (removing it would let a third writer lock a new
/// file while the second still holds the old one); it holds the PID and command of the last
/// holder.
pub fn lock_dir(dir: &Path, command: &str) -> Result<DirLock> {
    use std::io::{Read, Seek, Write};
    ensure_dir(dir)?;
    let path = dir.join(LOCK_FILE);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening the lock file {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            anyhow::bail!(
                "{} is being written by another process ({}): wait for it to finish, or \
                 choose another folder",
                dir.display(),
                if holder.is_empty() { "unknown" } else { holder }
            );
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(e).with_context(|| format!("locking {}", path.display()));
        }
    }
    let note = format!("PID {}, bhu {command}\n", std::process::id());
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| file.write_all(note.as_bytes()))
        .with_context(|| format!("writing the lock file {}", path.display()))?;
    Ok(DirLock { _file: file })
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
