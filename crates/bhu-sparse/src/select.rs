//! Top-K selection (eq. `top_k score`, constraint `o1a`): exactly n = max(1, ⌊κ·X·Y⌋) pixels with
//! the largest scores; equal scores are ordered by pixel index (smaller first), so the set is unique.
//! Expected linear time: a sampled bracket and a quickselect on a total order (integer keys).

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

/// A u64 whose ascending order is the ascending `f64::total_cmp` order of the score (the sign
/// bit flipped for positive scores, every bit for negative ones).
#[inline]
fn key(v: f64) -> u64 {
    let bits = v.to_bits();
    bits ^ ((((bits as i64) >> 63) as u64) | (1 << 63))
}

/// Below this many scores the sample is the whole input.
const SAMPLE_MIN: usize = 4096;

/// Indices (ascending) of the n pixels with the largest scores.
///
/// The n-th largest score t is found on order-preserving integer keys: a strided sample brackets
/// it, one pass counts the keys above the bracket and gathers those inside it, and a quickselect
/// over the (few) gathered keys finds t (should the bracket miss, over all keys). Then one pass in
/// index order takes every score above t and the first ties equal to t.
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
    let args = SelectArgs(scores, selection_count(kappa, scores.len())?, keys, out);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU supports AVX2 and POPCNT (checked above).
            return unsafe { select_avx2(args) };
        }
    }
    select_impl::<false>(args)
}

/// `scores`, n, `keys` and `out` of a selection, as one value for its portable and AVX2 builds.
struct SelectArgs<'a>(&'a [f64], usize, &'a mut Vec<u64>, &'a mut Vec<u32>);

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn select_avx2(args: SelectArgs<'_>) -> Result<(), SparseError> {
    select_impl::<true>(args)
}

/// The selection of n ≥ 1 of `scores` (1 ≤ len ≤ 2^32 − 1); `SIMD`: with the AVX2 passes (only
/// where the CPU has AVX2).
#[inline(always)]
fn select_impl<const SIMD: bool>(args: SelectArgs<'_>) -> Result<(), SparseError> {
    let SelectArgs(scores, n, keys, out) = args;
    let len = scores.len();
    let (lo, hi) = if len >= SAMPLE_MIN && n < len {
        bracket(scores, n)
    } else {
        (0, u64::MAX)
    };
    let (mut above, nan) = partition::<SIMD>(scores, lo, hi, keys);
    if nan {
        let p = scores.iter().position(|v| v.is_nan()).unwrap_or(0);
        return Err(SparseError::InvalidParameter(format!(
            "score of pixel {p} is NaN"
        )));
    }
    out.clear();
    if n == len {
        out.extend(0..len as u32);
        return Ok(());
    }
    if !(above < n && n <= above + keys.len()) {
        // The sample's bracket missed the n-th largest key: select over all keys.
        above = partition::<SIMD>(scores, 0, u64::MAX, keys).0;
    }
    // The (n − above)-th largest of the bracketed keys is the n-th largest of all.
    let m = n - above;
    let at = keys.len() - m;
    let threshold = *keys.select_nth_unstable(at).1;
    let greater = above + keys[at + 1..].iter().filter(|&&k| k > threshold).count();
    gather::<SIMD>(scores, key_signed(threshold), n, n - greater, out);
    Ok(())
}

/// A key as a signed integer with the same order (what AVX2 compares).
#[inline]
fn key_signed(k: u64) -> i64 {
    (k ^ (1 << 63)) as i64
}

/// Keys (lo, hi) that bracket the n-th largest key of `scores` with high probability: order
/// statistics of a strided sample a few standard deviations of the sample rank on either side.
fn bracket(scores: &[f64], n: usize) -> (u64, u64) {
    let len = scores.len();
    let s = ((len as f64).sqrt() as usize * 16).clamp(1024, len);
    let mut sample: Vec<u64> = (0..s)
        .map(|i| key(scores[(i * len + len / 2) / s]))
        .collect();
    let p = n as f64 / len as f64;
    let margin = (4.0 * (s as f64 * p * (1.0 - p)).sqrt()) as usize + 2;
    // The sample's expected count above the n-th largest key, and the ascending rank it is at.
    let rank = s - ((n as f64 * s as f64 / len as f64) as usize).min(s);
    let lo = match rank.checked_sub(margin) {
        Some(i) => *sample.select_nth_unstable(i).1,
        None => 0,
    };
    let lo_at = rank.saturating_sub(margin);
    let hi = match rank + margin {
        i if i < s => *sample[lo_at..].select_nth_unstable(i - lo_at).1,
        _ => u64::MAX,
    };
    (lo, hi)
}

/// Counts the keys above `hi` and gathers into `keys` those in lo..=hi (in index order); also
/// says whether any score is NaN.
#[inline(always)]
fn partition<const SIMD: bool>(
    scores: &[f64],
    lo: u64,
    hi: u64,
    keys: &mut Vec<u64>,
) -> (usize, bool) {
    keys.clear();
    let mut done = 0;
    let (mut above, mut nan) = (0, false);
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: SIMD is set only when the CPU has AVX2 and POPCNT.
        (done, above, nan) = unsafe { simd::partition(scores, lo, hi, keys) };
    }
    for &v in &scores[done..] {
        let k = key(v);
        nan |= v.is_nan();
        above += (k > hi) as usize;
        if k >= lo && k <= hi {
            keys.push(k);
        }
    }
    (above, nan)
}

/// Writes to `out` (in index order) every index whose key is above `threshold` (signed form) and
/// the first `ties` indices whose key equals it: n indices in all.
#[inline(always)]
fn gather<const SIMD: bool>(
    scores: &[f64],
    threshold: i64,
    n: usize,
    mut ties: usize,
    out: &mut Vec<u32>,
) {
    out.clear();
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if SIMD {
        // SAFETY: SIMD is set only when the CPU has AVX2 and POPCNT.
        (done, ties) = unsafe { simd::gather(scores, threshold, n, ties, out) };
    }
    for (p, &v) in scores.iter().enumerate().skip(done) {
        let k = key_signed(key(v));
        if k > threshold || (k == threshold && ties > 0) {
            ties -= (k == threshold) as usize;
            out.push(p as u32);
        }
    }
}

/// The two passes over all scores in AVX2, four keys per register, with branch-free
/// compress-stores through lane tables.
#[cfg(target_arch = "x86_64")]
mod simd {
    use std::arch::x86_64::*;

    /// For each `LANES`-bit lane mask, the u32 lanes (`WIDTH` per lane: a 64-bit lane is two)
    /// of its set lanes, packed to the front.
    const fn packed_lanes<const MASKS: usize, const LANES: usize, const WIDTH: usize>(
    ) -> [[u32; 8]; MASKS] {
        let mut t = [[0u32; 8]; MASKS];
        let mut m = 0;
        while m < MASKS {
            let (mut j, mut lane) = (0, 0);
            while lane < LANES {
                if m >> lane & 1 == 1 {
                    let mut k = 0;
                    while k < WIDTH {
                        t[m][WIDTH * j + k] = (WIDTH * lane + k) as u32;
                        k += 1;
                    }
                    j += 1;
                }
                lane += 1;
            }
            m += 1;
        }
        t
    }

    /// For each 4-bit lane mask, the u32 lane pairs of its 64-bit lanes, packed to the front.
    static PACK64: [[u32; 8]; 16] = packed_lanes::<16, 4, 2>();

    /// For each 8-bit lane mask, its set lanes' numbers, packed to the front.
    static LANES8: [[u32; 8]; 256] = packed_lanes::<256, 8, 1>();

    /// Signed order-preserving keys of four scores (the scalar `key` with the sign bit flipped)
    /// and their NaN lanes.
    #[inline]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn keys4(p: *const f64) -> (__m256i, __m256d) {
        let v = _mm256_loadu_pd(p);
        let x = _mm256_castpd_si256(v);
        let negative = _mm256_cmpgt_epi64(_mm256_setzero_si256(), x);
        let k = _mm256_xor_si256(x, _mm256_srli_epi64::<1>(negative));
        (k, _mm256_cmp_pd::<_CMP_UNORD_Q>(v, v))
    }

    /// `super::partition` over the leading multiple of 4 scores; returns (scores done, count
    /// above, any NaN). `keys` is empty on entry.
    #[target_feature(enable = "avx2,popcnt")]
    pub(super) unsafe fn partition(
        scores: &[f64],
        lo: u64,
        hi: u64,
        keys: &mut Vec<u64>,
    ) -> (usize, usize, bool) {
        let len = scores.len() / 4 * 4;
        // Each store writes four keys at the fill level, which is ≤ the scores done before it.
        keys.reserve(len + 4);
        let dst = keys.as_mut_ptr();
        let sign = _mm256_set1_epi64x(i64::MIN);
        let lo_s = _mm256_set1_epi64x(super::key_signed(lo));
        let hi_s = _mm256_set1_epi64x(super::key_signed(hi));
        let (mut fill, mut above) = (0usize, 0usize);
        let mut nan = _mm256_setzero_pd();
        for i in (0..len).step_by(4) {
            let (k, unordered) = keys4(scores.as_ptr().add(i));
            nan = _mm256_or_pd(nan, unordered);
            let gt = _mm256_cmpgt_epi64(k, hi_s);
            let outside = _mm256_or_si256(gt, _mm256_cmpgt_epi64(lo_s, k));
            above += (_mm256_movemask_pd(_mm256_castsi256_pd(gt)) as u32).count_ones() as usize;
            let inside = (_mm256_movemask_pd(_mm256_castsi256_pd(outside)) ^ 0xF) as usize;
            let pack = _mm256_loadu_si256(PACK64[inside].as_ptr().cast());
            let packed = _mm256_permutevar8x32_epi32(_mm256_xor_si256(k, sign), pack);
            _mm256_storeu_si256(dst.add(fill).cast(), packed);
            fill += (inside as u32).count_ones() as usize;
        }
        keys.set_len(fill);
        (len, above, _mm256_movemask_pd(nan) != 0)
    }

    /// The sign bits of the four 64-bit lanes.
    #[inline]
    #[target_feature(enable = "avx2,popcnt")]
    unsafe fn mask(m: __m256i) -> usize {
        _mm256_movemask_pd(_mm256_castsi256_pd(m)) as usize
    }

    /// `super::gather` over the leading multiple of 8 scores; returns (scores done, ties left).
    /// `out` is empty on entry.
    #[target_feature(enable = "avx2,popcnt")]
    pub(super) unsafe fn gather(
        scores: &[f64],
        threshold: i64,
        n: usize,
        mut ties: usize,
        out: &mut Vec<u32>,
    ) -> (usize, usize) {
        let len = scores.len() / 8 * 8;
        // At most n indices are taken, and each store writes eight at the fill level.
        out.reserve(n + 8);
        let dst = out.as_mut_ptr();
        let t = _mm256_set1_epi64x(threshold);
        let mut fill = 0usize;
        for i in (0..len).step_by(8) {
            let (k0, _) = keys4(scores.as_ptr().add(i));
            let (k1, _) = keys4(scores.as_ptr().add(i + 4));
            let gt = mask(_mm256_cmpgt_epi64(k0, t)) | mask(_mm256_cmpgt_epi64(k1, t)) << 4;
            let eq = mask(_mm256_cmpeq_epi64(k0, t)) | mask(_mm256_cmpeq_epi64(k1, t)) << 4;
            if eq != 0 && ties > 0 {
                for lane in 0..8 {
                    let take_tie = eq >> lane & 1 == 1 && ties > 0;
                    if gt >> lane & 1 == 1 || take_tie {
                        *dst.add(fill) = (i + lane) as u32;
                        fill += 1;
                        ties -= take_tie as usize;
                    }
                }
                continue;
            }
            let lanes = _mm256_loadu_si256(LANES8[gt].as_ptr().cast());
            let idx = _mm256_add_epi32(lanes, _mm256_set1_epi32(i as i32));
            _mm256_storeu_si256(dst.add(fill).cast(), idx);
            fill += (gt as u32).count_ones() as usize;
        }
        out.set_len(fill);
        (len, ties)
    }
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

    /// The definition: sort by descending total order, ties by index, keep n, ascending.
    fn by_sorting(s: &[f64], kappa: f64) -> Vec<u32> {
        let mut order: Vec<usize> = (0..s.len()).collect();
        order.sort_by(|&a, &b| s[b].total_cmp(&s[a]).then(a.cmp(&b)));
        let n = selection_count(kappa, s.len()).unwrap();
        let mut want: Vec<u32> = order[..n].iter().map(|&i| i as u32).collect();
        want.sort_unstable();
        want
    }

    #[test]
    fn large_inputs_with_ties_and_zeros_of_both_signs_equal_sorting() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for case in 0..40 {
            let len = rng.gen_range(SAMPLE_MIN..60_000);
            let s: Vec<f64> = match case % 4 {
                0 => (0..len).map(|_| rng.gen::<f64>()).collect(),
                1 => (0..len)
                    .map(|_| rng.gen_range(-4i32..4) as f64 * 0.5)
                    .collect(),
                2 => (0..len)
                    .map(|i| [0.0, -0.0, 1.0, f64::INFINITY][(i * 7 + i / 13) % 4])
                    .collect(),
                // A periodic pattern, to defeat the strided sample.
                _ => (0..len).map(|i| ((i % 37) as f64).sin()).collect(),
            };
            let kappa = [0.25, 0.001, 0.5, 0.9999, rng.gen_range(0.0001..1.0)][case % 5];
            let want = by_sorting(&s, kappa);
            assert_eq!(select_top_k(&s, kappa).unwrap(), want, "case {case}");
            let (mut keys, mut out) = (Vec::new(), Vec::new());
            let n = selection_count(kappa, s.len()).unwrap();
            select_impl::<false>(SelectArgs(&s, n, &mut keys, &mut out)).unwrap();
            assert_eq!(out, want, "portable, case {case}");
        }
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
