//! The dataset manifest: the size and SHA-256 of every file a dataset holds, so that a reader can
//! tell that the images belong to the tables.
//!
//! [`NuScenesWriter::finish`](super::NuScenesWriter::finish) writes `ROOT/<version>/manifest.json`
//! last, from the bytes the writer's caller produced (camera images, see
//! [`NuScenesWriter::record_file`](super::NuScenesWriter::record_file)) and the bytes the writer
//! wrote itself (tables, `splits.json`, maps, the empty lidar files). A file that another process
//! replaced after it was written therefore no longer matches. [`verify`] checks a dataset against
//! it; `bhu scene info` runs it.
//!
//! ```text
//! {"format": "bhu-manifest-1",
//!  "files": {"samples/UAV_1/scene-0001__UAV_1__1000000.jpg": {"bytes": 51234, "sha256": "9f…"}, …}}
//! ```
//!
//! Paths are relative to the dataset root, with `/` separators. Datasets written by other tools
//! (nuScenes itself) have no manifest: [`verify`] reports that and checks only that every camera
//! image exists.

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::DatasetError;

/// File name of the manifest, inside the version folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The `format` field of the manifests this version writes.
pub const MANIFEST_FORMAT: &str = "bhu-manifest-1";

/// SHA-256 of `bytes`, as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// SHA-256 of a file, read in 1 MiB pieces.
fn sha256_of_file(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

/// Size and hash of one file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Size, bytes.
    pub bytes: u64,
    /// SHA-256, lowercase hex.
    pub sha256: String,
}

impl FileEntry {
    /// The entry of a file holding `bytes`.
    pub fn of(bytes: &[u8]) -> FileEntry {
        FileEntry {
            bytes: bytes.len() as u64,
            sha256: sha256_hex(bytes),
        }
    }
}

/// The manifest file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`MANIFEST_FORMAT`].
    pub format: String,
    /// Relative path → entry.
    pub files: BTreeMap<String, FileEntry>,
}

/// What [`verify`] found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ManifestCheck {
    /// Whether the dataset has a manifest (else only the camera images' existence was checked).
    pub manifest: bool,
    /// Files checked.
    pub files: usize,
    /// Their total size, bytes.
    pub bytes: u64,
}

/// Checks `root` against `root/<version>/manifest.json`: every file it lists exists with its
/// size and hash, and every path in `required` (the camera images of `sample_data`) is listed.
/// Without a manifest, checks only that every `required` file exists. `progress(done, total)` is
/// called as files are hashed. The first mismatch is [`DatasetError::Manifest`], naming the
/// file; files are read in parallel, and which mismatch is named does not depend on the thread
/// count (the first in path order).
pub fn verify(
    root: &Path,
    version: &str,
    required: &[&str],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ManifestCheck, DatasetError> {
    let path = root.join(version).join(MANIFEST_FILE);
    if !path.is_file() {
        for f in required {
            let p = root.join(f);
            if !p.is_file() {
                return Err(DatasetError::MissingFile {
                    path: p.display().to_string(),
                });
            }
        }
        return Ok(ManifestCheck {
            manifest: false,
            files: required.len(),
            bytes: 0,
        });
    }
    let bad = |reason: String| DatasetError::Manifest {
        path: path.display().to_string(),
        reason,
    };
    let text = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    let manifest: Manifest =
        serde_json::from_slice(&text).map_err(|e| super::tables::json_error(&path, &e))?;
    if manifest.format != MANIFEST_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {MANIFEST_FORMAT:?}",
            manifest.format
        )));
    }
    if let Some(f) = required.iter().find(|f| !manifest.files.contains_key(**f)) {
        return Err(bad(format!(
            "{f} is in sample_data but not in the manifest: the tables and the manifest come \
             from different writes"
        )));
    }
    if let Some(name) = manifest
        .files
        .keys()
        .find(|n| !super::writer::is_safe_relative_path(n))
    {
        return Err(bad(format!(
            "{name:?} is not a relative path inside the dataset"
        )));
    }
    let total = manifest.files.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let entries: Vec<(&String, &FileEntry)> = manifest.files.iter().collect();
    let results: Vec<Result<(), String>> = entries
        .par_iter()
        .map(|(name, want)| {
            let p = root.join(name);
            // The size first (no read of a file that cannot match), then the hash, streamed.
            let bytes = match std::fs::metadata(&p) {
                Ok(m) if m.is_file() => m.len(),
                Ok(_) => return Err(format!("{name} is not a file")),
                Err(e) => return Err(format!("{name}: {e}")),
            };
            if bytes != want.bytes {
                return Err(format!(
                    "{name} has {bytes} bytes, the manifest says {}",
                    want.bytes
                ));
            }
            let sha256 = sha256_of_file(&p).map_err(|e| format!("{name}: {e}"))?;
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(n, total);
            if sha256 != want.sha256 {
                return Err(format!(
                    "{name} does not match its SHA-256 in the manifest (the file was replaced \
                     after the dataset was written, e.g. by a second writer)"
                ));
            }
            Ok(())
        })
        .collect();
    if let Some(Err(reason)) = results.into_iter().find(Result::is_err) {
        return Err(bad(reason));
    }
    Ok(ManifestCheck {
        manifest: true,
        files: total,
        bytes: manifest.files.values().map(|e| e.bytes).sum(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_abc_is_the_fips_vector() {
        // FIPS 180-2, appendix B.1.
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
