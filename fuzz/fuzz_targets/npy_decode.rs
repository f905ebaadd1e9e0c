//! Fuzz target: `bhu_npy::read_npy` must never panic on any bytes, and whatever it accepts must
//! survive a write/read round trip unchanged.
#![no_main]

use bhu_npy::{read_npy, to_npy_bytes, NpyArray, NpyData};
use libfuzzer_sys::fuzz_target;

/// Bitwise equality, so that NaN payloads and signed zeros count as equal to themselves.
fn same(a: &NpyArray, b: &NpyArray) -> bool {
    if a.shape != b.shape {
        return false;
    }
    match (&a.data, &b.data) {
        (NpyData::Bool(x), NpyData::Bool(y)) => x == y,
        (NpyData::U8(x), NpyData::U8(y)) => x == y,
        (NpyData::I32(x), NpyData::I32(y)) => x == y,
        (NpyData::I64(x), NpyData::I64(y)) => x == y,
        (NpyData::F32(x), NpyData::F32(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
        }
        (NpyData::F64(x), NpyData::F64(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
        }
        (NpyData::C64(x), NpyData::C64(y)) => {
            x.len() == y.len()
                && x.iter().zip(y).all(|(p, q)| {
                    p.re.to_bits() == q.re.to_bits() && p.im.to_bits() == q.im.to_bits()
                })
        }
        (NpyData::C128(x), NpyData::C128(y)) => {
            x.len() == y.len()
                && x.iter().zip(y).all(|(p, q)| {
                    p.re.to_bits() == q.re.to_bits() && p.im.to_bits() == q.im.to_bits()
                })
        }
        _ => false,
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(array) = read_npy(data) else {
        return;
    };
    // The shape must describe exactly the data that was read.
    let count = array
        .shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d));
    assert_eq!(count, Some(array.data.len()), "shape {:?}", array.shape);
    // Written back (little-endian, C order, canonical header), it reads back identically ...
    let bytes = to_npy_bytes(&array);
    let again = read_npy(&bytes).expect("to_npy_bytes output must be readable");
    assert!(same(&array, &again), "round trip changed the array");
    // ... and writing is a fixed point.
    assert_eq!(
        to_npy_bytes(&again),
        bytes,
        "to_npy_bytes is not idempotent"
    );
    // Headers are padded so that the data starts 64-byte aligned.
    assert_eq!(data_offset(&bytes) % 64, 0);
});

fn data_offset(bytes: &[u8]) -> usize {
    match bytes[6] {
        1 => 10 + u16::from_le_bytes([bytes[8], bytes[9]]) as usize,
        _ => 12 + u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
    }
}
