//! Top-K selection (eq. `top_k score`, constraint `o1a`): exactly n = max(1, ⌊κ·X·Y⌋) pixels with
//! the largest scores; equal scores are ordered by pixel index (smaller first), so the set is unique.
//! Expected linear time: a quickselect (`select_nth_unstable_by`) on a total order.

use crate::SparseError;

/// n = max(1, ⌊κ·pixels⌋) for κ ∈ (0, 1].
pub fn selection_count(kappa: f64, pixels: usize) -> Result<usize, SparseError> {
    if !(kappa.is_finite() && kappa > 0.0 && kappa <= 1.0) {
        return Err(SparseError::InvalidParameter(format!(
            "κ must be in (0, 1], got {kappa}"
        )));
    }
    Ok(((kappa * pixels as f64).floor() as usize).clamp(1, pixels.max(1)))
}

/// A u64 whose ascending order is the descending `f64::total_cmp` order of the score.
#[inline]
fn descending_key(v: f64) -> u64 {
    let bits = v.to_bits();
    let ascending = if bits >> 63 == 1 {
        !bits
    } else {
        bits | (1 << 63)
    };
    !ascending
}

/// Indices (ascending) of the n pixels with the largest scores.
///
/// The n-th largest score t is found by quickselect on order-preserving integer keys; then one
/// pass in index order takes every score above t and the first ties equal to t.
///
/// ```
/// use bhu_sparse::select::select_top_k;
///
/// // κ = 0.5 of 6 pixels keeps ⌊0.5·6⌋ = 3: 0.9, 0.8 and the first of the tied 0.5s.
/// let kept = select_top_k(&[0.1, 0.9, 0.5, 0.8, 0.5, 0.2], 0.5).unwrap();
/// assert_eq!(kept, vec![1, 2, 3]);
/// assert!(select_top_k(&[0.1, f64::NAN], 0.5).is_err());
/// assert!(select_top_k(&[0.1, 0.2], 0.0).is_err());
/// ```
pub fn select_top_k(scores: &[f64], kappa: f64) -> Result<Vec<u32>, SparseError> {
    let (mut keys, mut out) = (Vec::new(), Vec::new());
    select_top_k_into(scores, kappa, &mut keys, &mut out)?;
    Ok(out)
}

/// Like [`select_top_k`], with reusable buffers: `keys` is scratch, `out` receives the indices.
pub fn select_top_k_into(
    scores: &[f64],
    kappa: f64,
    keys: &mut Vec<u64>,
    out: &mut Vec<u32>,
) -> Result<(), SparseError> {
    if scores.is_empty() || scores.len() > u32::MAX as usize {
        return Err(SparseError::Shape(format!(
            "cannot select from {} scores",
            scores.len()
        )));
    }
    let n = selection_count(kappa, scores.len())?;
    keys.clear();
    let mut nan = false;
    for &v in scores {
        nan |= v.is_nan();
        keys.push(descending_key(v));
    }
    if nan {
        let p = scores.iter().position(|v| v.is_nan()).unwrap_or(0);
        return Err(SparseError::InvalidParameter(format!(
            "score of pixel {p} is NaN"
        )));
    }
    out.clear();
    if n == scores.len() {
        out.extend(0..scores.len() as u32);
        return Ok(());
    }
    let threshold = *keys.select_nth_unstable(n - 1).1;
    // Branch-free gather of the keys above the threshold (ascending index order). At most n − 1
    // keys lie strictly above the n-th, so every write lands inside the buffer.
    out.resize(n, 0);
    let mut len = 0;
    for (p, &v) in scores.iter().enumerate() {
        out[len] = p as u32;
        len += (descending_key(v) < threshold) as usize;
    }
    out.truncate(len);
    // The first ties at the threshold fill the rest, merged in index order.
    let ties: Vec<u32> = scores
        .iter()
        .enumerate()
        .filter(|(_, &v)| descending_key(v) == threshold)
        .take(n - len)
        .map(|(p, _)| p as u32)
        .collect();
    if ties.is_empty() {
        return Ok(());
    }
    let above = std::mem::take(out);
    out.reserve(n);
    let (mut i, mut j) = (0, 0);
    while i < above.len() || j < ties.len() {
        if j == ties.len() || (i < above.len() && above[i] < ties[j]) {
            out.push(above[i]);
            i += 1;
        } else {
            out.push(ties[j]);
            j += 1;
        }
    }
    Ok(())
}

/// 0/1 mask (`[H][W]`, 1 = selected) of a sorted index set.
pub fn mask_of(indices: &[u32], pixels: usize) -> Vec<u8> {
    let mut m = vec![0u8; pixels];
    for &i in indices {
        if let Some(v) = m.get_mut(i as usize) {
            *v = 1;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ties_go_to_the_smaller_index_and_count_is_floor() {
        let s = vec![1.0, 2.0, 2.0, 0.0, 2.0];
        assert_eq!(select_top_k(&s, 0.4).unwrap(), vec![1, 2]);
        assert_eq!(select_top_k(&s, 1e-9).unwrap(), vec![1]);
        assert_eq!(select_top_k(&s, 1.0).unwrap().len(), 5);
        assert!(select_top_k(&s, 0.0).is_err());
        assert!(select_top_k(&s, 1.5).is_err());
        assert!(select_top_k(&[f64::NAN], 1.0).is_err());
    }

    proptest! {
        #[test]
        fn selection_equals_sorting(scores in proptest::collection::vec(-3i32..3, 1..200), kappa in 0.001f64..1.0) {
            let s: Vec<f64> = scores.iter().map(|&v| v as f64).collect();
            let got = select_top_k(&s, kappa).unwrap();
            let mut order: Vec<usize> = (0..s.len()).collect();
            order.sort_by(|&a, &b| s[b].total_cmp(&s[a]).then(a.cmp(&b)));
            let n = selection_count(kappa, s.len()).unwrap();
            let mut want: Vec<u32> = order[..n].iter().map(|&i| i as u32).collect();
            want.sort_unstable();
            prop_assert_eq!(got, want);
        }
    }
}
