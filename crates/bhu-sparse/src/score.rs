//! Pixel scores from an importance map (eq. `importance score`) and its variants.
//!
//! N(p) is the set of the 8 neighbours of p in the 3×3 window that lie inside the image (the centre
//! is excluded; border pixels have 3 or 5 neighbours, a 1×1 image none):
//! - [`ScoreKind::Paper`] (default): Score(p) = (1/|N|) Σ_{q∈N} S(q) − S(p), exactly eq.
//!   `importance score` (Where2comm's centre-excluded averaging kernel minus the centre).
//! - [`ScoreKind::Dhd`]: Score(p) = (1/|N|) Σ_{q∈N} σ(S(q) − S(p)), σ the logistic sigmoid (DHD).
//! - [`ScoreKind::Raw`]: Score(p) = S(p).
//!
//! The default is the paper's formula because bhu reproduces the paper; note what it favours: a
//! pixel scores high when its neighbourhood is more important than itself, i.e. the rim of an
//! important region rather than its peak. `raw` keeps the peaks. The sweep (`bhu sparsify --sweep`)
//! measures all of them; see the README for the numbers.
//! Neighbours are summed in row-major order so the result is bit-identical to the NumPy reference.

use crate::importance::ImportanceMap;
use crate::SparseError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ScoreKind {
    #[default]
    Paper,
    Dhd,
    Raw,
}

impl std::str::FromStr for ScoreKind {
    type Err = SparseError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(Self::Paper),
            "dhd" => Ok(Self::Dhd),
            "raw" => Ok(Self::Raw),
            other => Err(SparseError::InvalidParameter(format!(
                "unknown score '{other}' (paper, dhd or raw)"
            ))),
        }
    }
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

/// Scores of every pixel, row-major `[H][W]`.
pub fn scores(map: &ImportanceMap, kind: ScoreKind) -> Vec<f64> {
    let mut out = Vec::new();
    scores_into(map, kind, &mut out);
    out
}

/// Like [`scores`], into a reusable buffer (resized to H·W; every entry is written).
pub fn scores_into(map: &ImportanceMap, kind: ScoreKind, out: &mut Vec<f64>) {
    out.resize(map.height * map.width, 0.0);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { scores_avx2(map, kind, out) };
        }
    }
    scores_impl(map, kind, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn scores_avx2(map: &ImportanceMap, kind: ScoreKind, out: &mut [f64]) {
    scores_impl(map, kind, out)
}

#[inline(always)]
fn scores_impl(map: &ImportanceMap, kind: ScoreKind, out: &mut [f64]) {
    let (h, w, s) = (map.height, map.width, &map.data);
    if kind == ScoreKind::Raw {
        out.copy_from_slice(s);
        return;
    }
    // Interior rows, vectorised over x: neighbours summed from 0.0 in row-major order, as the
    // reference does (the order fixes the rounding, and 0.0 + v fixes the sign of zero).
    if h >= 3 && w >= 3 && kind == ScoreKind::Paper {
        for y in 1..h - 1 {
            let (a, b, c) = (
                &s[(y - 1) * w..y * w],
                &s[y * w..(y + 1) * w],
                &s[(y + 1) * w..(y + 2) * w],
            );
            let o = &mut out[y * w + 1..(y + 1) * w - 1];
            for (x, dst) in o.iter_mut().enumerate() {
                let sum =
                    0.0 + a[x] + a[x + 1] + a[x + 2] + b[x] + b[x + 2] + c[x] + c[x + 1] + c[x + 2];
                *dst = sum / 8.0 - b[x + 1];
            }
        }
    }
    // Border pixels (all pixels for DHD): neighbours clipped to the image, same order.
    let paper_interior = h >= 3 && w >= 3 && kind == ScoreKind::Paper;
    let mut border = |y: usize, x: usize| {
        let centre = s[y * w + x];
        let (mut sum, mut count) = (0.0, 0usize);
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let (yy, xx) = (y as i64 + dy, x as i64 + dx);
                if (dy == 0 && dx == 0) || yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                    continue;
                }
                let v = s[yy as usize * w + xx as usize];
                sum += if kind == ScoreKind::Paper {
                    v
                } else {
                    sigmoid(v - centre)
                };
                count += 1;
            }
        }
        out[y * w + x] = match (kind, count > 0) {
            (_, false) => 0.0,
            (ScoreKind::Paper, true) => sum / count as f64 - centre,
            _ => sum / count as f64,
        };
    };
    for y in 0..h {
        if paper_interior && y > 0 && y + 1 < h {
            border(y, 0);
            border(y, w - 1);
        } else {
            for x in 0..w {
                border(y, x);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_score_by_hand() {
        // 3×3 map of squares 0, 1, 4, …, 64: the centre (16) has neighbours summing to 188 →
        // 188/8 − 16 = 7.5; corner 0 has neighbours 1, 9, 16 → 26/3 − 0.
        let m = ImportanceMap::new(3, 3, (0..9).map(|v| (v * v) as f64).collect()).unwrap();
        let s = scores(&m, ScoreKind::Paper);
        assert!((s[4] - 7.5).abs() < 1e-15);
        assert!((s[0] - 26.0 / 3.0).abs() < 1e-15);
        let d = scores(&m, ScoreKind::Dhd);
        assert!(d.iter().all(|v| (0.0..=1.0).contains(v)));
        assert_eq!(scores(&m, ScoreKind::Raw), m.data);
    }

    #[test]
    fn single_pixel_has_zero_score() {
        let m = ImportanceMap::new(1, 1, vec![3.0]).unwrap();
        assert_eq!(scores(&m, ScoreKind::Paper), vec![0.0]);
    }
}
