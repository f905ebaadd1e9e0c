//! # bhu-npy — NumPy `.npy` arrays, read and written without panics
//!
//! Format (NumPy NEP 1, versions 1.0, 2.0 and 3.0): the magic `\x93NUMPY`, a major and minor version
//! byte, a header length (u16 little-endian for 1.0, u32 for 2.0/3.0), and an ASCII Python-dict header
//! `{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }` padded with spaces to a multiple of 64
//! bytes and ended by `\n`; then the raw C-order data.
//!
//! Supported dtypes: `b1`, `u1`, `i4`, `i8`, `f4`, `f8`, `c8`, `c16`, little- or big-endian on read,
//! little-endian on write. Fortran-order arrays are rejected with an error. [`read_npy`] never panics,
//! whatever the bytes; writes to a path go through a temporary file and a rename, so a failed write
//! leaves nothing half-written.

use num_complex::Complex;
use std::io::Write;
use std::path::Path;

/// Errors from reading or writing `.npy` data.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("not a .npy file: {0}")]
    Format(String),
    #[error("unsupported .npy content: {0}")]
    Unsupported(String),
    #[error("cannot access {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// A file that could not be read or written: its path and what went wrong. The crates whose
/// errors name files (training, the optimizer, the loop) share it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FileError {
    /// The file.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

impl FileError {
    /// The error of `path`, with `e`'s message.
    pub fn new(path: &Path, e: impl std::fmt::Display) -> Self {
        FileError {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

/// The element data of an array, in C order.
#[derive(Clone, Debug, PartialEq)]
pub enum NpyData {
    Bool(Vec<bool>),
    U8(Vec<u8>),
    I32(Vec<i32>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
    C64(Vec<Complex<f32>>),
    C128(Vec<Complex<f64>>),
}

impl NpyData {
    pub fn len(&self) -> usize {
        match self {
            NpyData::Bool(v) => v.len(),
            NpyData::U8(v) => v.len(),
            NpyData::I32(v) => v.len(),
            NpyData::I64(v) => v.len(),
            NpyData::F32(v) => v.len(),
            NpyData::F64(v) => v.len(),
            NpyData::C64(v) => v.len(),
            NpyData::C128(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// NumPy type string (little-endian).
    pub fn descr(&self) -> &'static str {
        match self {
            NpyData::Bool(_) => "|b1",
            NpyData::U8(_) => "|u1",
            NpyData::I32(_) => "<i4",
            NpyData::I64(_) => "<i8",
            NpyData::F32(_) => "<f4",
            NpyData::F64(_) => "<f8",
            NpyData::C64(_) => "<c8",
            NpyData::C128(_) => "<c16",
        }
    }

    /// The data as f64 (real dtypes only), for callers that accept any real array.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        Some(match self {
            NpyData::Bool(v) => v.iter().map(|&b| b as u8 as f64).collect(),
            NpyData::U8(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::I32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::I64(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::F64(v) => v.clone(),
            NpyData::C64(_) | NpyData::C128(_) => return None,
        })
    }

    /// The data as complex f64 (any dtype; reals get a zero imaginary part).
    pub fn to_c128(&self) -> Vec<Complex<f64>> {
        match self {
            NpyData::C64(v) => v
                .iter()
                .map(|c| Complex::new(c.re as f64, c.im as f64))
                .collect(),
            NpyData::C128(v) => v.clone(),
            other => other
                .to_f64()
                .unwrap_or_default()
                .into_iter()
                .map(|x| Complex::new(x, 0.0))
                .collect(),
        }
    }
}

/// An n-dimensional array.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl NpyArray {
    /// Builds an array, checking that the shape holds exactly the data.
    pub fn new(shape: Vec<usize>, data: NpyData) -> Result<Self, NpyError> {
        let n = element_count(&shape)
            .ok_or_else(|| NpyError::Format(format!("shape {shape:?} overflows")))?;
        if n != data.len() {
            return Err(NpyError::Format(format!(
                "shape {shape:?} holds {n} elements but {} were given",
                data.len()
            )));
        }
        Ok(Self { shape, data })
    }
}

fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
}

const MAGIC: &[u8] = b"\x93NUMPY";

/// Parses `.npy` bytes.
///
/// ```
/// use bhu_npy::{read_npy, to_npy_bytes, NpyArray, NpyData};
///
/// let a = NpyArray::new(vec![2, 3], NpyData::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0])).unwrap();
/// let bytes = to_npy_bytes(&a);
/// assert_eq!(&bytes[..6], b"\x93NUMPY");
/// assert_eq!(read_npy(&bytes).unwrap(), a);
/// assert!(read_npy(b"not an array").is_err());
/// assert!(read_npy(&bytes[..bytes.len() - 1]).is_err());
/// ```
pub fn read_npy(bytes: &[u8]) -> Result<NpyArray, NpyError> {
    let fmt = |m: &str| NpyError::Format(m.to_string());
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(fmt("missing \\x93NUMPY magic"));
    }
    let major = bytes[6];
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(fmt("truncated header length"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(NpyError::Unsupported(format!("format version {v}"))),
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| fmt("header longer than the file"))?;
    let header = std::str::from_utf8(&bytes[start..end]).map_err(|_| fmt("header is not text"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| fmt("header has no 'descr'"))?;
    let descr = descr.trim().trim_matches(|c| c == '\'' || c == '"');
    let fortran = dict_value(header, "fortran_order").ok_or_else(|| fmt("no 'fortran_order'"))?;
    if fortran.trim().starts_with("True") {
        return Err(NpyError::Unsupported(
            "fortran_order arrays (save with C order)".into(),
        ));
    }
    let shape = parse_shape(dict_value(header, "shape").ok_or_else(|| fmt("no 'shape'"))?)?;
    let count = element_count(&shape).ok_or_else(|| fmt("shape overflows"))?;
    let body = &bytes[end..];
    let (endian, kind) = match descr.as_bytes() {
        [e @ (b'<' | b'>' | b'|' | b'='), rest @ ..] => {
            (*e, std::str::from_utf8(rest).unwrap_or(""))
        }
        _ => (b'<', descr),
    };
    let big = endian == b'>';
    let width = match kind {
        "b1" | "u1" => 1,
        "i4" | "f4" => 4,
        "i8" | "f8" | "c8" => 8,
        "c16" => 16,
        other => return Err(NpyError::Unsupported(format!("dtype '{other}'"))),
    };
    let need = count
        .checked_mul(width)
        .ok_or_else(|| fmt("data size overflows"))?;
    if body.len() != need {
        return Err(fmt(&format!(
            "data has {} bytes, shape {shape:?} of {descr} needs {need}",
            body.len()
        )));
    }
    let word = |chunk: &[u8]| -> [u8; 8] {
        let mut b = [0u8; 8];
        b[..chunk.len()].copy_from_slice(chunk);
        if big {
            b[..chunk.len()].reverse();
        }
        b
    };
    let f32s = |c: &[u8]| {
        let b = word(c);
        f32::from_le_bytes([b[0], b[1], b[2], b[3]])
    };
    let f64s = |c: &[u8]| f64::from_le_bytes(word(c));
    let data = match kind {
        "b1" => NpyData::Bool(
            body.iter()
                .map(|&b| match b {
                    0 => Ok(false),
                    1 => Ok(true),
                    _ => Err(fmt("bool byte other than 0 or 1")),
                })
                .collect::<Result<_, _>>()?,
        ),
        "u1" => NpyData::U8(body.to_vec()),
        "i4" => NpyData::I32(
            body.chunks_exact(4)
                .map(|c| {
                    let b = word(c);
                    i32::from_le_bytes([b[0], b[1], b[2], b[3]])
                })
                .collect(),
        ),
        "i8" => NpyData::I64(
            body.chunks_exact(8)
                .map(|c| i64::from_le_bytes(word(c)))
                .collect(),
        ),
        "f4" => NpyData::F32(body.chunks_exact(4).map(f32s).collect()),
        "f8" => NpyData::F64(body.chunks_exact(8).map(f64s).collect()),
        "c8" => NpyData::C64(
            body.chunks_exact(8)
                .map(|c| Complex::new(f32s(&c[..4]), f32s(&c[4..])))
                .collect(),
        ),
        _ => NpyData::C128(
            body.chunks_exact(16)
                .map(|c| Complex::new(f64s(&c[..8]), f64s(&c[8..])))
                .collect(),
        ),
    };
    Ok(NpyArray { shape, data })
}

/// The text after `'key':` up to the next top-level comma of the dict.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_a = format!("'{key}'");
    let pat_b = format!("\"{key}\"");
    let pos = header
        .find(&pat_a)
        .map(|p| p + pat_a.len())
        .or_else(|| header.find(&pat_b).map(|p| p + pat_b.len()))?;
    let rest = header[pos..].trim_start().strip_prefix(':')?.trim_start();
    if rest.starts_with('(') {
        let close = rest.find(')')?;
        return Some(&rest[..=close]);
    }
    let stop = rest.find([',', '}']).unwrap_or(rest.len());
    Some(&rest[..stop])
}

fn parse_shape(s: &str) -> Result<Vec<usize>, NpyError> {
    let inner = s
        .trim()
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| NpyError::Format(format!("shape '{s}' is not a tuple")))?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.trim_end_matches('L')
                .parse::<usize>()
                .map_err(|_| NpyError::Format(format!("shape entry '{t}' is not a size")))
        })
        .collect()
}

/// The magic, version, length and padded header of a C-order `.npy` file of `descr` and `shape`
/// (version 1.0, or 2.0 when the header needs it); the data follows it.
pub fn npy_header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let shape = match shape.len() {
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
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let v1 = header.len() + 11 < 65536;
    let prefix = if v1 { 10 } else { 12 };
    let total = (prefix + header.len() + 1).div_ceil(64) * 64;
    header.push_str(&" ".repeat(total - prefix - header.len() - 1));
    header.push('\n');
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    if v1 {
        out.extend_from_slice(&[1, 0]);
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&[2, 0]);
        out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    }
    out.extend_from_slice(header.as_bytes());
    out
}

/// Serialises an array as `.npy` (version 1.0, or 2.0 when the header needs it).
pub fn to_npy_bytes(array: &NpyArray) -> Vec<u8> {
    let mut out = npy_header(array.data.descr(), &array.shape);
    out.reserve(array.data.len() * 16);
    match &array.data {
        NpyData::Bool(v) => out.extend(v.iter().map(|&b| b as u8)),
        NpyData::U8(v) => out.extend_from_slice(v),
        NpyData::I32(v) => put_le(&mut out, v, i32::to_le_bytes),
        NpyData::I64(v) => put_le(&mut out, v, i64::to_le_bytes),
        NpyData::F32(v) => put_le(&mut out, v, f32::to_le_bytes),
        NpyData::F64(v) => put_le(&mut out, v, f64::to_le_bytes),
        NpyData::C64(v) => v
            .iter()
            .for_each(|c| put_le(&mut out, &[c.re, c.im], f32::to_le_bytes)),
        NpyData::C128(v) => v
            .iter()
            .for_each(|c| put_le(&mut out, &[c.re, c.im], f64::to_le_bytes)),
    }
    out
}

/// Appends each value's little-endian bytes: the data of a `<`-descr `.npy` array.
fn put_le<T: Copy, const N: usize>(out: &mut Vec<u8>, v: &[T], bytes: fn(T) -> [u8; N]) {
    v.iter().for_each(|&x| out.extend_from_slice(&bytes(x)));
}

/// Reads a `.npy` file.
pub fn read_file(path: impl AsRef<Path>) -> Result<NpyArray, NpyError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|source| NpyError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_npy(&bytes)
}

/// Writes bytes to `path` atomically: a temporary file beside it, then a rename.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), NpyError> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes)?;
    file.commit()
}

/// A file written through a temporary sibling and renamed into place by
/// [`commit`](Self::commit); dropped uncommitted (an error on the way), it removes the temporary
/// file, so a failed write leaves nothing and never a half-written file under the final name.
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Starts `path` (the temporary file is `.<name>.tmp<pid>` beside it).
    pub fn create(path: impl AsRef<Path>) -> Result<AtomicFile, NpyError> {
        let path = path.as_ref().to_path_buf();
        let file_name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let tmp = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
        let file = std::fs::File::create(&tmp).map_err(|source| NpyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(AtomicFile {
            path,
            tmp,
            file: Some(std::io::BufWriter::new(file)),
        })
    }

    /// Appends bytes.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<(), NpyError> {
        let result = match self.file.as_mut() {
            Some(f) => f.write_all(bytes),
            None => Ok(()),
        };
        result.map_err(|source| NpyError::Io {
            path: self.path.display().to_string(),
            source,
        })
    }

    /// Flushes, syncs and renames the file into place.
    pub fn commit(self) -> Result<(), NpyError> {
        self.prepare()?.commit()
    }

    /// Flushes and syncs the temporary file, leaving only the rename to do: files that must
    /// appear together are all prepared first, then committed one right after the other.
    pub fn prepare(mut self) -> Result<PreparedFile, NpyError> {
        let io = |source| NpyError::Io {
            path: self.path.display().to_string(),
            source,
        };
        let Some(file) = self.file.take() else {
            return Err(io(std::io::Error::other("already committed")));
        };
        let prepared = PreparedFile {
            path: self.path.clone(),
            tmp: Some(self.tmp.clone()),
        };
        file.into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_all())
            .map_err(io)?;
        Ok(prepared)
    }
}

/// A complete, synced temporary file waiting for its rename ([`AtomicFile::prepare`]); dropped
/// uncommitted, it removes the temporary file.
pub struct PreparedFile {
    path: std::path::PathBuf,
    tmp: Option<std::path::PathBuf>,
}

impl PreparedFile {
    /// Renames the file into place.
    pub fn commit(mut self) -> Result<(), NpyError> {
        let Some(tmp) = self.tmp.take() else {
            return Ok(());
        };
        std::fs::rename(&tmp, &self.path).map_err(|source| {
            let _ = std::fs::remove_file(&tmp);
            NpyError::Io {
                path: self.path.display().to_string(),
                source,
            }
        })
    }
}

impl Drop for PreparedFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes a complex128 (`<c16`) `.npy` file of a known shape piece by piece, so that memory stays
/// flat in the file's size: the header first, then [`push_c128`](Self::push_c128) in C order,
/// then [`finish`](Self::finish), which checks the element count and renames the file into
/// place ([`AtomicFile`]: a failed or abandoned write leaves nothing).
pub struct NpyC128Writer {
    file: AtomicFile,
    expected: u128,
    written: u128,
}

impl NpyC128Writer {
    /// Starts `path` for an array of `shape`.
    pub fn create(path: impl AsRef<Path>, shape: &[usize]) -> Result<NpyC128Writer, NpyError> {
        let mut file = AtomicFile::create(path)?;
        file.write_all(&npy_header("<c16", shape))?;
        Ok(NpyC128Writer {
            file,
            expected: shape.iter().map(|&d| d as u128).product(),
            written: 0,
        })
    }

    /// Appends elements in C order.
    pub fn push_c128(&mut self, values: &[Complex<f64>]) -> Result<(), NpyError> {
        self.written += values.len() as u128;
        if self.written > self.expected {
            return Err(NpyError::Format(format!(
                "{} elements pushed into an array of {}",
                self.written, self.expected
            )));
        }
        let mut bytes = Vec::with_capacity(values.len() * 16);
        for c in values {
            bytes.extend_from_slice(&c.re.to_le_bytes());
            bytes.extend_from_slice(&c.im.to_le_bytes());
        }
        self.file.write_all(&bytes)
    }

    /// Checks that every element was written and renames the file into place.
    pub fn finish(self) -> Result<(), NpyError> {
        self.prepare()?.commit()
    }

    /// Checks that every element was written and syncs the file, leaving the rename
    /// ([`AtomicFile::prepare`]).
    pub fn prepare(self) -> Result<PreparedFile, NpyError> {
        if self.written != self.expected {
            return Err(NpyError::Format(format!(
                "{} of {} elements written",
                self.written, self.expected
            )));
        }
        self.file.prepare()
    }
}

/// Writes an array to a `.npy` file atomically.
pub fn write_file(path: impl AsRef<Path>, array: &NpyArray) -> Result<(), NpyError> {
    write_atomic(path, &to_npy_bytes(array))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    // Bytes of `np.save(f, np.arange(6, dtype='<f8').reshape(2, 3))` (NumPy 1.26):
    // header "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }" padded to 118 bytes.
    #[test]
    fn reads_numpy_written_header() {
        let mut bytes = b"\x93NUMPY\x01\x00\x76\x00".to_vec();
        let mut h = "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }".to_string();
        h.push_str(&" ".repeat(118 - h.len() - 1));
        h.push('\n');
        bytes.extend_from_slice(h.as_bytes());
        for i in 0..6 {
            bytes.extend_from_slice(&(i as f64).to_le_bytes());
        }
        let a = read_npy(&bytes).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.data, NpyData::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]));
        assert_eq!(to_npy_bytes(&a), bytes);
    }

    #[test]
    fn big_endian_and_scalar_shapes() {
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        let mut h = "{'descr': '>i4', 'fortran_order': False, 'shape': (), }".to_string();
        h.push_str(&" ".repeat(128 - 10 - h.len() - 1));
        h.push('\n');
        bytes.extend_from_slice(&(h.len() as u16).to_le_bytes());
        bytes.extend_from_slice(h.as_bytes());
        bytes.extend_from_slice(&7i32.to_be_bytes());
        let a = read_npy(&bytes).unwrap();
        assert!(a.shape.is_empty());
        assert_eq!(a.data, NpyData::I32(vec![7]));
    }

    #[test]
    fn rejects_fortran_and_short_data() {
        let a = NpyArray::new(vec![2, 2], NpyData::F32(vec![1.0; 4])).unwrap();
        let good = to_npy_bytes(&a);
        assert!(read_npy(&good[..good.len() - 1]).is_err());
        let bad = String::from_utf8_lossy(&good).replace("False", "True ");
        assert!(read_npy(bad.as_bytes()).is_err());
        assert!(NpyArray::new(vec![3], NpyData::U8(vec![1, 2])).is_err());
    }

    fn data_strategy() -> impl Strategy<Value = NpyData> {
        prop_oneof![
            proptest::collection::vec(any::<bool>(), 0..40).prop_map(NpyData::Bool),
            proptest::collection::vec(any::<u8>(), 0..40).prop_map(NpyData::U8),
            proptest::collection::vec(any::<i32>(), 0..40).prop_map(NpyData::I32),
            proptest::collection::vec(any::<i64>(), 0..40).prop_map(NpyData::I64),
            proptest::collection::vec(-1e6f32..1e6, 0..40).prop_map(NpyData::F32),
            proptest::collection::vec(-1e300f64..1e300, 0..40).prop_map(NpyData::F64),
            proptest::collection::vec((-1e6f32..1e6, -1e6f32..1e6), 0..40).prop_map(|v| {
                NpyData::C64(v.into_iter().map(|(a, b)| Complex::new(a, b)).collect())
            }),
            proptest::collection::vec((-1e9f64..1e9, -1e9f64..1e9), 0..40).prop_map(|v| {
                NpyData::C128(v.into_iter().map(|(a, b)| Complex::new(a, b)).collect())
            }),
        ]
    }

    #[test]
    fn streamed_file_equals_the_in_memory_bytes_and_a_short_one_leaves_nothing() {
        let dir = std::env::temp_dir().join(format!("bhu-npy-stream-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let values: Vec<Complex<f64>> = (0..24)
            .map(|i| Complex::new(i as f64, -0.5 * i as f64))
            .collect();
        let path = dir.join("h.npy");
        let mut w = NpyC128Writer::create(&path, &[2, 3, 4]).unwrap();
        for chunk in values.chunks(12) {
            w.push_c128(chunk).unwrap();
        }
        w.finish().unwrap();
        let a = NpyArray::new(vec![2, 3, 4], NpyData::C128(values.clone())).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), to_npy_bytes(&a));

        let short = dir.join("short.npy");
        let mut w = NpyC128Writer::create(&short, &[2, 3, 4]).unwrap();
        w.push_c128(&values[..12]).unwrap();
        assert!(w.finish().is_err());
        let mut w = NpyC128Writer::create(&short, &[2]).unwrap();
        assert!(w.push_c128(&values[..3]).is_err());
        drop(w);
        let left: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(left, vec![std::ffi::OsString::from("h.npy")]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    proptest! {
        #[test]
        fn round_trip(data in data_strategy(), split in 1usize..5) {
            let n = data.len();
            let shape = if n % split == 0 && n > 0 { vec![split, n / split] } else { vec![n] };
            let a = NpyArray::new(shape, data).unwrap();
            prop_assert_eq!(read_npy(&to_npy_bytes(&a)).unwrap(), a);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = read_npy(&bytes);
            let mut framed = b"\x93NUMPY\x01\x00".to_vec();
            framed.extend_from_slice(&bytes);
            let _ = read_npy(&framed);
        }

        #[test]
        fn mutated_files_never_panic(pos in 0usize..200, byte in any::<u8>()) {
            let a = NpyArray::new(vec![3, 4], NpyData::C128(vec![Complex::new(1.0, -2.0); 12])).unwrap();
            let mut b = to_npy_bytes(&a);
            let p = pos % b.len();
            b[p] = byte;
            let _ = read_npy(&b);
        }
    }
}
