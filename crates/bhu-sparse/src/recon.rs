//! Receiver-side reconstruction by Gaussian interpolation (eq. `Gaussian interpolation`).
//!
//! With Ĩ the received image (dequantised values at received pixels, 0 elsewhere), m the mask,
//! g(d) = exp(−‖d‖²/(2σ²)) over the (2r+1)² square window W(p) clipped to the image (r = ⌈3σ⌉ unless
//! given):
//! - [`ReconForm::Formula`] (as written): Î(p) = Σ_{q∈W(p)} g(p−q) Ĩ(q) / Σ_{q∈W(p)} g(p−q);
//! - [`ReconForm::Masked`] (default): Î(p) = Σ_q g m Ĩ / Σ_q g m — normalised over received pixels
//!   only, so sparse regions are not darkened.
//!
//! Fallback: a pixel with no received pixel in its window takes the push–pull value (Gortler et al.
//! 1996): the mask-weighted average of the smallest enclosing 2^l × 2^l block (of a pyramid of 2×2
//! sums) that holds a received pixel. Received pixels are kept exactly unless `keep_received` is off.
//! Both weights factor as g(dy)·g(dx), so the sums are two 1-D convolutions: O(X·Y·C·r).

use crate::image::Image;
use crate::SparseError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ReconForm {
    Formula,
    #[default]
    Masked,
}

/// Reconstruction parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReconParams {
    /// Distance factor σ_u in pixels (> 0). Default 1.
    pub sigma: f32,
    /// Window radius r; default ⌈3σ⌉.
    pub radius: Option<usize>,
    pub form: ReconForm,
    /// Keep received pixels exactly. Default true.
    pub keep_received: bool,
}

impl Default for ReconParams {
    fn default() -> Self {
        Self {
            sigma: 1.0,
            radius: None,
            form: ReconForm::Masked,
            keep_received: true,
        }
    }
}

impl ReconParams {
    pub fn radius(&self) -> usize {
        self.radius
            .unwrap_or_else(|| (3.0 * self.sigma).ceil() as usize)
    }
}

/// Pixels per block of the fused kernels: two AVX registers of f32 per plane, so the (C+1) planes
/// give 2·(C+1) independent accumulators that hide the add latency.
const BLK: usize = 16;

/// Scratch of the fused convolution (see [`fused_pass`]).
#[derive(Clone, Debug, Default)]
struct Fused {
    /// Ring of staged source rows: slots × P zero-padded rows, each r + S + r long (S = W
    /// rounded up to [`BLK`]).
    stage: Vec<f32>,
    /// Ring of row-filtered rows: slots × P × S.
    ring: Vec<f32>,
    /// Σ of the clipped x taps of every column, S long (the formula form's normaliser).
    gx: Vec<f32>,
    /// The rows of the current output row's window: (tap, offset of its ring slot).
    window: Vec<(f32, usize)>,
    /// Pixels (raster order) whose window holds no received pixel: Σ g·m = 0.
    holes: Vec<usize>,
}

/// Σ of the taps whose position i + t − r lies inside 0..len (the clipped window's 1-D weight).
fn clipped(taps: &[f32], i: usize, len: usize) -> f32 {
    let r = taps.len() / 2;
    (0..taps.len())
        .filter(|&t| {
            let j = i as i64 + t as i64 - r as i64;
            j >= 0 && j < len as i64
        })
        .map(|t| taps[t])
        .sum()
}

/// The received pixels of a decoded packet: C quantised values per pixel, pixel-major, at strictly
/// increasing indices below H·W (what [`crate::packet::decode`] guarantees).
#[derive(Clone, Copy, Debug)]
pub(crate) struct PacketPixels<'a> {
    pub(crate) height: usize,
    pub(crate) width: usize,
    pub(crate) channels: usize,
    pub(crate) indices: &'a [u32],
    pub(crate) values: &'a [u16],
    /// v̂ of every code (2^M entries; every value is a code).
    pub(crate) table: &'a [f32],
}

impl PacketPixels<'_> {
    /// v̂ of code q.
    #[inline(always)]
    fn dequantize(&self, q: u16) -> f32 {
        self.table[q as usize]
    }

    /// v̂ of channel c of the k-th received pixel.
    #[inline(always)]
    fn value(&self, k: usize, c: usize) -> f32 {
        self.dequantize(self.values[k * self.channels + c])
    }
}

/// Where a reconstruction reads the received pixels.
#[derive(Clone, Copy)]
enum Src<'a> {
    /// The received image Ĩ (anything at unreceived pixels) and its mask (nonzero = received).
    Image { sparse: &'a Image, mask: &'a [u8] },
    /// A packet's pixels, with `rows[y]..rows[y + 1]` the positions of row y's pixels. It gives
    /// the same reconstruction as the image it fills (zeros elsewhere): an unreceived pixel's
    /// value only ever enters as m·v = v·0 = +0 or rec·k = rec·0 = +0 (v̂ ≥ 0, finite).
    Packet {
        px: &'a PacketPixels<'a>,
        rows: &'a [usize],
    },
}

/// Read access to the received pixels for the hole fill.
trait Received {
    /// (pixel, packet position) of the received pixels of row `yy` in `x0..x1`, in raster order.
    fn selected(&self, yy: usize, x0: usize, x1: usize) -> impl Iterator<Item = (usize, usize)>;
    /// The value of channel c at received pixel q (packet position k).
    fn value(&self, q: usize, k: usize, c: usize) -> f32;
}

impl Received for (&Image, &[u8]) {
    fn selected(&self, yy: usize, x0: usize, x1: usize) -> impl Iterator<Item = (usize, usize)> {
        let (w, mask) = (self.0.width, self.1);
        (x0..x1)
            .map(move |xx| yy * w + xx)
            .filter(move |&q| mask[q] != 0)
            .map(|q| (q, 0))
    }
    fn value(&self, q: usize, _: usize, c: usize) -> f32 {
        self.0.plane(c)[q]
    }
}

impl Received for (&PacketPixels<'_>, &[usize]) {
    fn selected(&self, yy: usize, x0: usize, x1: usize) -> impl Iterator<Item = (usize, usize)> {
        let (px, rows) = *self;
        let w = px.width;
        let row = &px.indices[rows[yy]..rows[yy + 1]];
        let lo = row.partition_point(|&p| (p as usize) < yy * w + x0);
        let hi = row.partition_point(|&p| (p as usize) < yy * w + x1);
        (lo..hi).map(move |j| (row[j] as usize, rows[yy] + j))
    }
    fn value(&self, _: usize, k: usize, c: usize) -> f32 {
        self.0.value(k, c)
    }
}

/// A few holes from direct block sums: the mask-weighted mean of the smallest enclosing
/// 2^l × 2^l block that holds a received pixel (the pyramid's blocks, summed in raster order).
fn fill_few_holes<R: Received>(
    src: &R,
    holes: &[usize],
    h: usize,
    w: usize,
    c_len: usize,
    out: &mut [f32],
) {
    let n = h * w;
    for &p in holes {
        let (y, x) = (p / w, p % w);
        for l in 1..usize::BITS {
            let (y0, x0) = ((y >> l) << l, (x >> l) << l);
            let (y1, x1) = ((y0 + (1 << l)).min(h), (x0 + (1 << l)).min(w));
            let weight: f32 = (y0..y1)
                .map(|yy| src.selected(yy, x0, x1).count() as f32)
                .sum();
            if weight > 0.0 {
                for c in 0..c_len {
                    let sum: f32 = (y0..y1)
                        .flat_map(|yy| src.selected(yy, x0, x1))
                        .map(|(q, k)| src.value(q, k, c))
                        .sum();
                    out[c * n + p] = sum / weight;
                }
                break;
            }
            if y0 == 0 && x0 == 0 && y1 == h && x1 == w {
                break; // the whole image holds no received pixel: stays 0
            }
        }
    }
}

/// What finishing one output row needs: one group of channels (P − 1 ≤ 4 of them) of row y.
struct RowOut<'a> {
    /// Row y of the mask as staged: 1.0 where received, 0.0 elsewhere.
    m: &'a [f32],
    /// Row y of the received channels of the group (the first P − 1 are used).
    rec: [&'a [f32]; 4],
    /// Row y of the output channels of the group.
    out: [&'a mut [f32]; 4],
    form: ReconForm,
    /// Σ of the clipped y taps of the row (the formula form's normaliser).
    gy: f32,
    gx: &'a [f32],
    /// 1 to keep received pixels, 0 not to.
    keep: f32,
    /// Raster index of the row's first pixel.
    base: usize,
    /// Where holes are collected (None: not collected in this pass).
    holes: Option<&'a mut Vec<usize>>,
}

/// Filters P staged rows (each `ls` long, zero-padded) along x into `dst` (P rows of S).
#[inline(always)]
fn filter_x<const P: usize>(stage: &[f32], ls: usize, taps: &[f32], s: usize, dst: &mut [f32]) {
    for p in 0..P {
        let (src, d) = (&stage[p * ls..(p + 1) * ls], &mut dst[p * s..(p + 1) * s]);
        for xb in (0..s).step_by(BLK) {
            let mut acc = [0.0f32; BLK];
            for (t, &g) in taps.iter().enumerate() {
                for (a, &v) in acc.iter_mut().zip(&src[xb + t..xb + t + BLK]) {
                    *a += g * v;
                }
            }
            d[xb..xb + BLK].copy_from_slice(&acc);
        }
    }
}

/// Filters the window's ring rows along y and finishes one output row.
#[inline(always)]
fn filter_y_finish<const P: usize>(
    ring: &[f32],
    window: &[(f32, usize)],
    s: usize,
    w: usize,
    o: &mut RowOut<'_>,
) {
    for xb in (0..s).step_by(BLK) {
        let mut acc = [[0.0f32; BLK]; P];
        for (p, acc) in acc.iter_mut().enumerate() {
            for &(g, off) in window {
                for (a, &v) in acc.iter_mut().zip(&ring[off + p * s + xb..][..BLK]) {
                    *a += g * v;
                }
            }
        }
        finish_lanes::<P>(&acc, xb, BLK.min(w - xb), o);
    }
}

/// The last step of `lanes` pixels from x = `xb` of an output row: Î = num / den (masked) or
/// num / (g_y·g_x) (formula), blended with the received value where it is kept; records holes.
#[inline(always)]
fn finish_lanes<const P: usize>(
    acc: &[[f32; BLK]; P],
    xb: usize,
    lanes: usize,
    o: &mut RowOut<'_>,
) {
    let den = &acc[0][..lanes];
    if let Some(holes) = o.holes.as_deref_mut() {
        for (l, &d) in den.iter().enumerate() {
            if d <= 0.0 {
                holes.push(o.base + xb + l);
            }
        }
    }
    let m = &o.m[xb..xb + lanes];
    for j in 0..P - 1 {
        let (num, rec) = (&acc[j + 1][..lanes], &o.rec[j][xb..xb + lanes]);
        let dst = &mut o.out[j][xb..xb + lanes];
        // Branch-free: the interpolated value, then the received value where kept (k ∈ {0, 1},
        // so the blend is exact). num = 0 wherever Σ g·m = 0.
        for l in 0..lanes {
            let q = match o.form {
                ReconForm::Masked => num[l] / den[l].max(f32::MIN_POSITIVE),
                ReconForm::Formula => num[l] / (o.gy * o.gx[xb + l]),
            };
            let k = m[l] * o.keep;
            dst[l] = rec[l] * k + q * (1.0 - k);
        }
    }
}

/// The same kernels in AVX2: the same operations in the same order, eight pixels per register.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{finish_lanes, ReconForm, RowOut, BLK};
    use std::arch::x86_64::*;

    /// [`super::filter_x`].
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn filter_x<const P: usize>(
        stage: &[f32],
        ls: usize,
        taps: &[f32],
        s: usize,
        dst: &mut [f32],
    ) {
        // Every load below reads stage[p·ls + xb + t ..][..BLK] with xb + BLK ≤ s, t < taps.len().
        assert!(s & (BLK - 1) == 0 && s + taps.len() <= ls + 1);
        assert!(stage.len() >= P * ls && dst.len() >= P * s);
        let (sp, dp) = (stage.as_ptr(), dst.as_mut_ptr());
        for xb in (0..s).step_by(BLK) {
            let mut acc = [[_mm256_setzero_ps(); 2]; P];
            for (t, &g) in taps.iter().enumerate() {
                let g = _mm256_set1_ps(g);
                for (p, a) in acc.iter_mut().enumerate() {
                    let src = sp.add(p * ls + xb + t);
                    a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(g, _mm256_loadu_ps(src)));
                    a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(g, _mm256_loadu_ps(src.add(8))));
                }
            }
            for (p, a) in acc.iter().enumerate() {
                _mm256_storeu_ps(dp.add(p * s + xb), a[0]);
                _mm256_storeu_ps(dp.add(p * s + xb + 8), a[1]);
            }
        }
    }

    /// [`super::filter_y_finish`].
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn filter_y_finish<const P: usize>(
        ring: &[f32],
        window: &[(f32, usize)],
        s: usize,
        w: usize,
        o: &mut RowOut<'_>,
    ) {
        assert!(s & (BLK - 1) == 0 && w <= s && o.m.len() == w);
        assert!(window.iter().all(|&(_, off)| off + P * s <= ring.len()));
        assert!((0..P - 1).all(|j| o.rec[j].len() == w && o.out[j].len() == w));
        assert!(o.form == ReconForm::Masked || o.gx.len() >= s);
        let rp = ring.as_ptr();
        for xb in (0..s).step_by(BLK) {
            let mut acc = [[_mm256_setzero_ps(); 2]; P];
            for &(g, off) in window {
                let g = _mm256_set1_ps(g);
                for (p, a) in acc.iter_mut().enumerate() {
                    let src = rp.add(off + p * s + xb);
                    a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(g, _mm256_loadu_ps(src)));
                    a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(g, _mm256_loadu_ps(src.add(8))));
                }
            }
            if xb + BLK <= w {
                finish16::<P>(&acc, xb, o);
            } else {
                let mut lanes = [[0.0f32; BLK]; P];
                for (l, a) in lanes.iter_mut().zip(&acc) {
                    _mm256_storeu_ps(l.as_mut_ptr(), a[0]);
                    _mm256_storeu_ps(l.as_mut_ptr().add(8), a[1]);
                }
                finish_lanes::<P>(&lanes, xb, w - xb, o);
            }
        }
    }

    /// [`super::finish_lanes`] for a whole block (xb + BLK ≤ w).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn finish16<const P: usize>(acc: &[[__m256; 2]; P], xb: usize, o: &mut RowOut<'_>) {
        let zero = _mm256_setzero_ps();
        let keep = _mm256_set1_ps(o.keep);
        let one = _mm256_set1_ps(1.0);
        for (half, &den) in acc[0].iter().enumerate() {
            let x = xb + 8 * half;
            if let Some(holes) = o.holes.as_deref_mut() {
                let le = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(den, zero));
                if le != 0 {
                    holes.extend((0..8).filter(|l| le >> l & 1 == 1).map(|l| o.base + x + l));
                }
            }
            // k = m·keep and 1 − k; max(den, MIN_POSITIVE) takes MIN_POSITIVE for a NaN den, as
            // f32::max does.
            let k = _mm256_mul_ps(_mm256_loadu_ps(o.m.as_ptr().add(x)), keep);
            let one_minus_k = _mm256_sub_ps(one, k);
            let div = match o.form {
                ReconForm::Masked => _mm256_max_ps(den, _mm256_set1_ps(f32::MIN_POSITIVE)),
                ReconForm::Formula => {
                    _mm256_mul_ps(_mm256_set1_ps(o.gy), _mm256_loadu_ps(o.gx.as_ptr().add(x)))
                }
            };
            for j in 0..P - 1 {
                let q = _mm256_div_ps(acc[j + 1][half], div);
                let rec = _mm256_loadu_ps(o.rec[j].as_ptr().add(x));
                let v = _mm256_add_ps(_mm256_mul_ps(rec, k), _mm256_mul_ps(q, one_minus_k));
                _mm256_storeu_ps(o.out[j].as_mut_ptr().add(x), v);
            }
        }
    }
}

/// The whole interpolation of P planes — the mask m and the channels c0..c0 + P − 1 — in one
/// sweep down the image: each source row is staged (m and m·Ĩ_c, zero-padded by r on both sides),
/// filtered along x into a ring of row-filtered rows, and every output row is filtered along y
/// from the ring and finished at once (division, blend with the received value). Nothing
/// image-sized is written but the output. `SIMD`: the AVX2 kernels (the caller has checked the CPU).
///
/// Both passes accumulate g·v from 0.0 in window order, one mul and one add at a time, exactly as
/// the clipped sums of the definition do: a zero-padded tap adds g·0 = +0, which leaves every
/// partial sum unchanged (a sum that starts at +0 is never −0), so the padding changes no bit.
/// Holes (Σ g·m ≤ 0) are collected in raster order when `collect_holes`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn fused_pass<const P: usize, const SIMD: bool>(
    f: &mut Fused,
    src: Src<'_>,
    c0: usize,
    taps: &[f32],
    params: &ReconParams,
    out: &mut [f32],
    collect_holes: bool,
) {
    let (h, w) = match src {
        Src::Image { sparse, .. } => (sparse.height, sparse.width),
        Src::Packet { px, .. } => (px.height, px.width),
    };
    let n = h * w;
    let t_len = taps.len();
    let r = t_len / 2;
    let s = w.div_ceil(BLK) * BLK;
    let ls = s + 2 * r;
    let slots = t_len.min(h);
    f.stage.clear();
    f.stage.resize(slots * P * ls, 0.0);
    f.ring.resize(slots * P * s, 0.0);
    if params.form == ReconForm::Formula {
        f.gx.clear();
        f.gx.extend((0..w).map(|x| clipped(taps, x, w)));
        f.gx.resize(s, 1.0);
    }
    let planes: [&[f32]; P] = std::array::from_fn(|p| match src {
        Src::Image { sparse, .. } if p > 0 => sparse.plane(c0 + p - 1),
        _ => &[][..],
    });
    let keep = if params.keep_received { 1.0f32 } else { 0.0 };
    let Fused {
        stage,
        ring,
        gx,
        window,
        holes,
    } = f;
    let mut next = 0; // next source row to stage and filter into the ring
    for y in 0..h {
        let last = (y + r).min(h - 1);
        while next <= last {
            // Stage m, then m·Ĩ_c, between the zero pads, in the row's slot.
            let row = next * w..(next + 1) * w;
            let slot = &mut stage[(next % slots) * P * ls..][..P * ls];
            let (m_stage, rest) = slot.split_at_mut(ls);
            let m_stage = &mut m_stage[r..r + w];
            match src {
                Src::Image { mask, .. } => {
                    for (d, &mv) in m_stage.iter_mut().zip(&mask[row.clone()]) {
                        *d = (mv != 0) as u8 as f32;
                    }
                    for (plane, d) in planes[1..].iter().zip(rest.chunks_exact_mut(ls)) {
                        let d = &mut d[r..r + w];
                        for ((d, &v), &m) in d.iter_mut().zip(&plane[row.clone()]).zip(&*m_stage) {
                            *d = v * m;
                        }
                    }
                }
                Src::Packet { px, rows } => {
                    // m = 1 and m·v̂ = v̂ at the row's pixels, 0 elsewhere; a channel at a time.
                    // (Locals, so that the stores cannot alias them.)
                    let (k0, k1, c, table) = (rows[next], rows[next + 1], px.channels, px.table);
                    let (idx, codes) = (&px.indices[k0..k1], &px.values[k0 * c..k1 * c]);
                    let start = row.start;
                    m_stage.fill(0.0);
                    for d in rest.chunks_exact_mut(ls) {
                        d[r..r + w].fill(0.0);
                    }
                    if P == 4 && c == 3 && c0 == 0 {
                        // RGB: one pass, four stores per pixel.
                        let (d0, rest) = rest.split_at_mut(ls);
                        let (d1, d2) = rest.split_at_mut(ls);
                        let (d0, d1, d2) =
                            (&mut d0[r..r + w], &mut d1[r..r + w], &mut d2[r..r + w]);
                        for (&p, q) in idx.iter().zip(codes.chunks_exact(3)) {
                            let x = p as usize - start;
                            m_stage[x] = 1.0;
                            d0[x] = table[q[0] as usize];
                            d1[x] = table[q[1] as usize];
                            d2[x] = table[q[2] as usize];
                        }
                    } else {
                        for &p in idx {
                            m_stage[p as usize - start] = 1.0;
                        }
                        for (j, d) in rest.chunks_exact_mut(ls).enumerate() {
                            let d = &mut d[r..r + w];
                            for (&p, &q) in idx.iter().zip(codes.iter().skip(c0 + j).step_by(c)) {
                                d[p as usize - start] = table[q as usize];
                            }
                        }
                    }
                }
            }
            let dst = &mut ring[(next % slots) * P * s..][..P * s];
            next += 1;
            #[cfg(target_arch = "x86_64")]
            if SIMD {
                // SAFETY: SIMD is set only when the CPU has AVX2.
                unsafe { avx2::filter_x::<P>(slot, ls, taps, s, dst) };
                continue;
            }
            filter_x::<P>(slot, ls, taps, s, dst);
        }
        window.clear();
        for yy in y.saturating_sub(r)..=last {
            window.push((taps[yy + r - y], (yy % slots) * P * s));
        }
        // Row y is still staged: its m row (0/1) and, for a packet, its m·v̂ = received rows.
        let row = y * w..(y + 1) * w;
        let staged = &stage[(y % slots) * P * ls..][..P * ls];
        let mut o = RowOut {
            m: &staged[r..r + w],
            rec: [&[]; 4],
            out: Default::default(),
            form: params.form,
            gy: if params.form == ReconForm::Formula {
                clipped(taps, y, h)
            } else {
                1.0
            },
            gx,
            keep,
            base: y * w,
            holes: if collect_holes {
                Some(&mut *holes)
            } else {
                None
            },
        };
        for (j, plane) in out.chunks_mut(n).skip(c0).take(P - 1).enumerate() {
            o.rec[j] = match src {
                Src::Image { .. } => &planes[j + 1][row.clone()],
                Src::Packet { .. } => &staged[(j + 1) * ls + r..][..w],
            };
            o.out[j] = &mut plane[row.clone()];
        }
        #[cfg(target_arch = "x86_64")]
        if SIMD {
            // SAFETY: SIMD is set only when the CPU has AVX2.
            unsafe { avx2::filter_y_finish::<P>(ring, window, s, w, &mut o) };
            continue;
        }
        filter_y_finish::<P>(ring, window, s, w, &mut o);
    }
}

/// One coarse level of the push–pull pyramid: `planes` = (C+1) planes of h × w, plane 0 the block
/// sums of the mask (weights), planes 1..=C the block sums of the mask-weighted values.
#[derive(Clone, Debug, Default)]
struct Level {
    h: usize,
    w: usize,
    planes: Vec<f32>,
}

/// Sums 2×2 blocks of an h × w plane into a ⌈h/2⌉ × ⌈w/2⌉ plane (cells beyond the edge add 0).
#[inline(always)]
fn downsample(src: &[f32], h: usize, w: usize, dst: &mut [f32]) {
    let (nh, nw) = (h.div_ceil(2), w.div_ceil(2));
    for yy in 0..nh {
        let r0 = &src[2 * yy * w..(2 * yy + 1) * w];
        let r1 = (2 * yy + 1 < h).then(|| &src[(2 * yy + 1) * w..(2 * yy + 2) * w]);
        let o = &mut dst[yy * nw..(yy + 1) * nw];
        let full = w / 2;
        for (xx, v) in o[..full].iter_mut().enumerate() {
            let top = r0[2 * xx] + r0[2 * xx + 1];
            *v = match r1 {
                Some(r1) => top + (r1[2 * xx] + r1[2 * xx + 1]),
                None => top,
            };
        }
        if nw > full {
            o[full] = r0[w - 1] + r1.map_or(0.0, |r1| r1[w - 1]);
        }
    }
}

/// Builds the coarse levels above `base` ((C+1) planes of h × w) until a level is 1×1 or has
/// weight everywhere; reuses the allocations in `levels`.
#[inline(always)]
fn build_pyramid(
    levels: &mut Vec<Level>,
    base: &[f32],
    h: usize,
    w: usize,
    planes: usize,
) -> usize {
    let mut count = 0;
    let (mut ph, mut pw) = (h, w);
    loop {
        let done = {
            let prev: &[f32] = if count == 0 {
                base
            } else {
                &levels[count - 1].planes
            };
            (ph == 1 && pw == 1) || prev[..ph * pw].iter().all(|&v| v > 0.0)
        };
        if done {
            return count;
        }
        let (nh, nw) = (ph.div_ceil(2), pw.div_ceil(2));
        if levels.len() == count {
            levels.push(Level::default());
        }
        let (before, after) = levels.split_at_mut(count);
        let prev: &[f32] = if count == 0 {
            base
        } else {
            &before[count - 1].planes
        };
        let lev = &mut after[0];
        lev.h = nh;
        lev.w = nw;
        lev.planes.resize(planes * nh * nw, 0.0);
        for k in 0..planes {
            downsample(
                &prev[k * ph * pw..(k + 1) * ph * pw],
                ph,
                pw,
                &mut lev.planes[k * nh * nw..(k + 1) * nh * nw],
            );
        }
        count += 1;
        ph = nh;
        pw = nw;
    }
}

/// Pull value of channel c at an unreceived pixel (y, x): the mask-weighted mean of the first
/// coarse level whose enclosing block has weight (0 if none).
#[inline(always)]
fn pull(levels: &[Level], c: usize, y: usize, x: usize) -> f32 {
    for (l, lev) in levels.iter().enumerate() {
        let q = (y >> (l + 1)) * lev.w + (x >> (l + 1));
        let weight = lev.planes[q];
        if weight > 0.0 {
            return lev.planes[(c + 1) * lev.h * lev.w + q] / weight;
        }
    }
    0.0
}

/// The push–pull pyramid's block sums computed on demand, for a few holes: cell (y, x) of level
/// l of plane k is added up from level l − 1 exactly as [`downsample`] does (same pairs, same
/// order), down to the (C+1) planes of [`mask_planes`] at level 0, so every sum is bit-identical
/// to the pyramid's. Cells of levels ≥ 2 are memoised.
struct LazyPyramid<'a> {
    sparse: &'a Image,
    mask: &'a [u8],
    /// (height, width) of every level, level 0 the image, up to the first 1×1 level.
    dims: Vec<(usize, usize)>,
    memo: std::collections::HashMap<(usize, usize, usize), f32>,
    /// Cells computed so far.
    work: usize,
}

impl<'a> LazyPyramid<'a> {
    fn new(sparse: &'a Image, mask: &'a [u8]) -> Self {
        let mut dims = vec![(sparse.height, sparse.width)];
        while let Some(&(h, w)) = dims.last().filter(|&&d| d != (1, 1)) {
            dims.push((h.div_ceil(2), w.div_ceil(2)));
        }
        Self {
            sparse,
            mask,
            dims,
            memo: std::collections::HashMap::new(),
            work: 0,
        }
    }

    /// Cell (y, x) of level l of plane k (0: the mask weights, c + 1: channel c).
    fn cell(&mut self, l: usize, k: usize, y: usize, x: usize) -> f32 {
        if l == 0 {
            let p = y * self.sparse.width + x;
            let m = (self.mask[p] != 0) as u8 as f32;
            return if k == 0 {
                m
            } else {
                self.sparse.plane(k - 1)[p] * m
            };
        }
        let key = (l * (self.sparse.channels + 1) + k, y, x);
        if l >= 2 {
            if let Some(&v) = self.memo.get(&key) {
                return v;
            }
        }
        self.work += 1;
        let (ph, pw) = self.dims[l - 1];
        let below = 2 * y + 1 < ph;
        let v = if x < pw / 2 {
            let top = self.cell(l - 1, k, 2 * y, 2 * x) + self.cell(l - 1, k, 2 * y, 2 * x + 1);
            if below {
                top + (self.cell(l - 1, k, 2 * y + 1, 2 * x)
                    + self.cell(l - 1, k, 2 * y + 1, 2 * x + 1))
            } else {
                top
            }
        } else {
            // The last column of an odd width.
            self.cell(l - 1, k, 2 * y, pw - 1)
                + if below {
                    self.cell(l - 1, k, 2 * y + 1, pw - 1)
                } else {
                    0.0
                }
        };
        if l >= 2 {
            self.memo.insert(key, v);
        }
        v
    }

    /// [`pull`] of every channel at (y, x), written to `out[c·n + p]`.
    fn pull_into(&mut self, y: usize, x: usize, out: &mut [f32], p: usize) {
        let n = self.sparse.pixels();
        for l in 1..self.dims.len() {
            let (by, bx) = (y >> l, x >> l);
            let weight = self.cell(l, 0, by, bx);
            if weight > 0.0 {
                for c in 0..self.sparse.channels {
                    out[c * n + p] = self.cell(l, c + 1, by, bx) / weight;
                }
                return;
            }
        }
        for c in 0..self.sparse.channels {
            out[c * n + p] = 0.0;
        }
    }
}

/// (C+1) planes: the 0/1 mask, then the mask-weighted channels.
fn mask_planes(sparse: &Image, mask: &[u8], planes: &mut Vec<f32>) {
    let n = sparse.pixels();
    planes.resize((sparse.channels + 1) * n, 0.0);
    let (m, received) = planes.split_at_mut(n);
    for (dst, &mv) in m.iter_mut().zip(mask) {
        *dst = (mv != 0) as u8 as f32;
    }
    for c in 0..sparse.channels {
        for ((dst, &v), &mm) in received[c * n..(c + 1) * n]
            .iter_mut()
            .zip(sparse.plane(c))
            .zip(m.iter())
        {
            *dst = v * mm;
        }
    }
}

/// Push–pull fill: value of every pixel from the mask-weighted pyramid (see the module docs);
/// received pixels keep their value.
pub fn push_pull(sparse: &Image, mask: &[u8]) -> Image {
    let (h, w, n) = (sparse.height, sparse.width, sparse.pixels());
    let mut planes = Vec::new();
    mask_planes(sparse, mask, &mut planes);
    let mut levels = Vec::new();
    let count = build_pyramid(&mut levels, &planes, h, w, sparse.channels + 1);
    let mut out = Image::zeros(sparse.channels, h, w);
    for c in 0..sparse.channels {
        for p in 0..n {
            out.plane_mut(c)[p] = if planes[p] > 0.0 {
                planes[(c + 1) * n + p]
            } else {
                pull(&levels[..count], c, p / w, p % w)
            };
        }
    }
    out
}

/// Reconstructs the full image from the received pixels (allocates its scratch; use a
/// [`Reconstructor`] to reuse buffers across frames).
///
/// # Shapes
/// `sparse`: `[C][H][W]` with zeros at unreceived pixels; `mask`: `[H·W]`, nonzero = received.
pub fn reconstruct(
    sparse: &Image,
    mask: &[u8],
    params: &ReconParams,
) -> Result<Image, SparseError> {
    Reconstructor::new(*params).run(sparse, mask)
}

/// Gaussian interpolation with scratch buffers kept between calls (a ground server reconstructs
/// every frame of every UAV with the same sizes).
#[derive(Clone, Debug)]
pub struct Reconstructor {
    params: ReconParams,
    planes: Vec<f32>,
    fused: Fused,
    levels: Vec<Level>,
    /// Row offsets of a packet's pixels, and the image and mask it makes (for many holes).
    rows: Vec<usize>,
    image: Image,
    mask: Vec<u8>,
}

impl Reconstructor {
    pub fn new(params: ReconParams) -> Self {
        Self {
            params,
            planes: Vec::new(),
            fused: Fused::default(),
            levels: Vec::new(),
            rows: Vec::new(),
            image: Image::zeros(1, 1, 1),
            mask: Vec::new(),
        }
    }

    pub fn params(&self) -> &ReconParams {
        &self.params
    }

    /// Reconstructs one image. See [`reconstruct`]. Uses AVX2 + FMA code when the CPU has it (the
    /// same arithmetic, wider SIMD).
    pub fn run(&mut self, sparse: &Image, mask: &[u8]) -> Result<Image, SparseError> {
        let mut out = Image::zeros(sparse.channels, sparse.height, sparse.width);
        self.run_into(sparse, mask, &mut out)?;
        Ok(out)
    }

    /// Like [`Reconstructor::run`], writing into `out` (resized as needed), so a stream of frames
    /// reuses one output buffer.
    pub fn run_into(
        &mut self,
        sparse: &Image,
        mask: &[u8],
        out: &mut Image,
    ) -> Result<(), SparseError> {
        if mask.len() != sparse.pixels() {
            return Err(SparseError::Shape(format!(
                "mask has {} pixels, image {}",
                mask.len(),
                sparse.pixels()
            )));
        }
        self.run_src(Src::Image { sparse, mask }, out)
    }

    /// Reconstructs the image a decoded packet's pixels make (zeros at unreceived pixels) straight
    /// from the packet: the same values as [`Reconstructor::run_into`] on that image and mask.
    pub(crate) fn run_packet(
        &mut self,
        px: &PacketPixels<'_>,
        out: &mut Image,
    ) -> Result<(), SparseError> {
        // rows[y]..rows[y + 1]: the positions of row y's pixels (indices increase).
        let mut rows = std::mem::take(&mut self.rows);
        rows.clear();
        let mut k = 0;
        for y in 0..=px.height {
            while k < px.indices.len() && (px.indices[k] as usize) < y * px.width {
                k += 1;
            }
            rows.push(k);
        }
        let result = self.run_src(Src::Packet { px, rows: &rows }, out);
        self.rows = rows;
        result
    }

    fn run_src(&mut self, src: Src<'_>, out: &mut Image) -> Result<(), SparseError> {
        let (c, h, w) = match src {
            Src::Image { sparse, .. } => (sparse.channels, sparse.height, sparse.width),
            Src::Packet { px, .. } => (px.channels, px.height, px.width),
        };
        out.channels = c;
        out.height = h;
        out.width = w;
        out.data.resize(c * h * w, 0.0);
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports the features `run_avx2` is compiled for (checked above).
                return unsafe { self.run_avx2(src, out) };
            }
        }
        self.run_impl::<false>(src, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(&mut self, src: Src<'_>, out: &mut Image) -> Result<(), SparseError> {
        self.run_impl::<true>(src, out)
    }

    /// The reconstruction; `SIMD`: with the AVX2 kernels (only where the CPU has AVX2).
    #[inline(always)]
    fn run_impl<const SIMD: bool>(
        &mut self,
        src: Src<'_>,
        out: &mut Image,
    ) -> Result<(), SparseError> {
        let params = self.params;
        let (h, w, c_len) = (out.height, out.width, out.channels);
        let n = h * w;
        if !(params.sigma.is_finite() && params.sigma > 0.0) {
            return Err(SparseError::InvalidParameter(format!(
                "σ must be positive, got {}",
                params.sigma
            )));
        }
        let r = params.radius();
        if r > 1024 {
            return Err(SparseError::InvalidParameter(format!(
                "window radius {r} is too large (≤ 1024)"
            )));
        }
        let taps: Vec<f32> = (0..=2 * r)
            .map(|t| {
                let d = t as f32 - r as f32;
                (-(d * d) / (2.0 * params.sigma * params.sigma)).exp()
            })
            .collect();
        if n == 0 {
            return Ok(());
        }
        // Channels in groups of up to four, each swept with the mask plane (one group for C ≤ 4).
        self.fused.holes.clear();
        let mut c0 = 0;
        while c0 < c_len {
            let group = (c_len - c0).min(4);
            let (f, d, first) = (&mut self.fused, &mut out.data[..], c0 == 0);
            match (group, SIMD) {
                (1, false) => fused_pass::<2, false>(f, src, c0, &taps, &params, d, first),
                (2, false) => fused_pass::<3, false>(f, src, c0, &taps, &params, d, first),
                (3, false) => fused_pass::<4, false>(f, src, c0, &taps, &params, d, first),
                (_, false) => fused_pass::<5, false>(f, src, c0, &taps, &params, d, first),
                (1, true) => fused_pass::<2, true>(f, src, c0, &taps, &params, d, first),
                (2, true) => fused_pass::<3, true>(f, src, c0, &taps, &params, d, first),
                (3, true) => fused_pass::<4, true>(f, src, c0, &taps, &params, d, first),
                (_, true) => fused_pass::<5, true>(f, src, c0, &taps, &params, d, first),
            }
            c0 += group;
        }
        let holes = std::mem::take(&mut self.fused.holes);
        // No received pixel in the window ⇔ Σ g·m = 0 (weights are positive): push–pull. A few
        // such pixels are filled from direct block sums (the same 2^l × 2^l blocks the pyramid
        // holds); many from the pyramid's blocks.
        if !holes.is_empty() && holes.len() <= 64 {
            match src {
                Src::Image { sparse, mask } => {
                    fill_few_holes(&(sparse, mask), &holes, h, w, c_len, &mut out.data)
                }
                Src::Packet { px, rows } => {
                    fill_few_holes(&(px, rows), &holes, h, w, c_len, &mut out.data)
                }
            }
        } else if !holes.is_empty() {
            let mut image = std::mem::replace(&mut self.image, Image::zeros(1, 1, 1));
            let mut image_mask = std::mem::take(&mut self.mask);
            let (sparse, mask) = match src {
                Src::Image { sparse, mask } => (sparse, mask),
                Src::Packet { px, .. } => {
                    materialize(px, &mut image, &mut image_mask);
                    (&image, &image_mask[..])
                }
            };
            self.fill_many_holes(sparse, mask, &holes, &mut out.data);
            self.image = image;
            self.mask = image_mask;
        }
        self.fused.holes = holes;
        Ok(())
    }

    /// Many holes from the pyramid's blocks: summed on demand, or the whole pyramid if that grows
    /// to a sizeable share of the image (both give the same sums, bit for bit).
    fn fill_many_holes(&mut self, sparse: &Image, mask: &[u8], holes: &[usize], out: &mut [f32]) {
        let (h, w, n, c_len) = (
            sparse.height,
            sparse.width,
            sparse.pixels(),
            sparse.channels,
        );
        let mut lazy = LazyPyramid::new(sparse, mask);
        let mut done = 0;
        while done < holes.len() && lazy.work <= n / 4 {
            let p = holes[done];
            lazy.pull_into(p / w, p % w, out, p);
            done += 1;
        }
        if done < holes.len() {
            mask_planes(sparse, mask, &mut self.planes);
            let count = build_pyramid(&mut self.levels, &self.planes, h, w, c_len + 1);
            let levels = &self.levels[..count];
            for &p in &holes[done..] {
                for c in 0..c_len {
                    out[c * n + p] = pull(levels, c, p / w, p % w);
                }
            }
        }
    }
}

/// The image and mask a packet's pixels make (zeros at unreceived pixels).
fn materialize(px: &PacketPixels<'_>, image: &mut Image, mask: &mut Vec<u8>) {
    let n = px.height * px.width;
    image.channels = px.channels;
    image.height = px.height;
    image.width = px.width;
    image.data.clear();
    image.data.resize(px.channels * n, 0.0);
    mask.clear();
    mask.resize(n, 0);
    for (k, &p) in px.indices.iter().enumerate() {
        mask[p as usize] = 1;
        for c in 0..px.channels {
            image.data[c * n + p as usize] = px.value(k, c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_image_is_reconstructed_exactly_by_the_masked_form() {
        let img = Image::new(1, 5, 6, vec![0.25; 30]).unwrap();
        let mask: Vec<u8> = (0..30).map(|p| (p % 7 == 0) as u8).collect();
        let sparse = Image::new(
            1,
            5,
            6,
            (0..30)
                .map(|p| if p % 7 == 0 { 0.25 } else { 0.0 })
                .collect(),
        )
        .unwrap();
        let out = reconstruct(
            &sparse,
            &mask,
            &ReconParams {
                sigma: 0.8,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(
            out.data.iter().all(|v| (v - 0.25).abs() < 1e-6),
            "{:?}",
            out.data
        );
        let _ = img;
    }

    use rand::{Rng, SeedableRng};

    /// The definition, term by term: clipped row sums, then clipped column sums, from 0.0 in window
    /// order; then the division and the blend. (Holes are left to the caller.)
    fn naive(sparse: &Image, mask: &[u8], p: &ReconParams) -> (Vec<f32>, Vec<bool>) {
        let (c_len, h, w, n) = (
            sparse.channels,
            sparse.height,
            sparse.width,
            sparse.pixels(),
        );
        let r = p.radius();
        let taps: Vec<f32> = (0..=2 * r)
            .map(|t| {
                let d = t as f32 - r as f32;
                (-(d * d) / (2.0 * p.sigma * p.sigma)).exp()
            })
            .collect();
        let m: Vec<f32> = mask.iter().map(|&v| (v != 0) as u8 as f32).collect();
        let conv = |src: &[f32]| {
            let mut rows = vec![0.0f32; n];
            for y in 0..h {
                for x in 0..w {
                    let mut acc = 0.0f32;
                    for (t, &g) in taps.iter().enumerate() {
                        let j = x as i64 + t as i64 - r as i64;
                        if j >= 0 && (j as usize) < w {
                            acc += g * src[y * w + j as usize];
                        }
                    }
                    rows[y * w + x] = acc;
                }
            }
            let mut out = vec![0.0f32; n];
            for y in 0..h {
                for x in 0..w {
                    let mut acc = 0.0f32;
                    for (t, &g) in taps.iter().enumerate() {
                        let j = y as i64 + t as i64 - r as i64;
                        if j >= 0 && (j as usize) < h {
                            acc += g * rows[j as usize * w + x];
                        }
                    }
                    out[y * w + x] = acc;
                }
            }
            out
        };
        let den = conv(&m);
        let keep = if p.keep_received { 1.0f32 } else { 0.0 };
        let mut out = vec![0.0f32; c_len * n];
        for c in 0..c_len {
            let v: Vec<f32> = sparse
                .plane(c)
                .iter()
                .zip(&m)
                .map(|(&v, &m)| v * m)
                .collect();
            let num = conv(&v);
            for q in 0..n {
                let (y, x) = (q / w, q % w);
                let d = match p.form {
                    ReconForm::Masked => den[q].max(f32::MIN_POSITIVE),
                    ReconForm::Formula => clipped(&taps, y, h) * clipped(&taps, x, w),
                };
                let k = m[q] * keep;
                out[c * n + q] = sparse.plane(c)[q] * k + (num[q] / d) * (1.0 - k);
            }
        }
        (out, den.iter().map(|&d| d <= 0.0).collect())
    }

    fn random_case(rng: &mut rand_chacha::ChaCha8Rng) -> (Image, Vec<u8>, ReconParams) {
        let (c, h, w) = (
            rng.gen_range(1..=6),
            rng.gen_range(1..40),
            rng.gen_range(1..70),
        );
        let density = [0.02, 0.1, 0.25, 0.6, 1.0][rng.gen_range(0..5)];
        let mask: Vec<u8> = (0..h * w)
            .map(|_| {
                if rng.gen_bool(density) {
                    rng.gen_range(1..=3)
                } else {
                    0
                }
            })
            .collect();
        let data = (0..c * h * w)
            .map(|_| rng.gen_range(-0.2f32..1.2))
            .collect();
        let params = ReconParams {
            sigma: rng.gen_range(0.3f32..3.0),
            radius: [None, Some(0), Some(1), Some(3), Some(9)][rng.gen_range(0..5)],
            form: if rng.gen_bool(0.3) {
                ReconForm::Formula
            } else {
                ReconForm::Masked
            },
            keep_received: rng.gen_bool(0.8),
        };
        (Image::new(c, h, w, data).unwrap(), mask, params)
    }

    fn bit_patterns(v: &[f32]) -> Vec<u32> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn the_fused_sweep_is_the_definition_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..60 {
            let (sparse, mask, params) = random_case(&mut rng);
            let (want, holes) = naive(&sparse, &mask, &params);
            let got = reconstruct(&sparse, &mask, &params).unwrap();
            let n = sparse.pixels();
            for (i, (a, b)) in got.data.iter().zip(&want).enumerate() {
                if !holes[i % n] {
                    assert_eq!(a.to_bits(), b.to_bits(), "{params:?} pixel {i}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn portable_and_simd_kernels_agree_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        for _ in 0..60 {
            let (sparse, mask, params) = random_case(&mut rng);
            let mut rec = Reconstructor::new(params);
            let simd = rec.run(&sparse, &mask).unwrap();
            let mut portable = Image::zeros(sparse.channels, sparse.height, sparse.width);
            rec.run_impl::<false>(
                Src::Image {
                    sparse: &sparse,
                    mask: &mask,
                },
                &mut portable,
            )
            .unwrap();
            assert_eq!(
                bit_patterns(&simd.data),
                bit_patterns(&portable.data),
                "{params:?}"
            );
        }
    }

    #[test]
    fn lazy_block_sums_are_the_pyramids() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..40 {
            let (c, h, w) = (
                rng.gen_range(1..=4),
                rng.gen_range(1..50),
                rng.gen_range(1..50),
            );
            let density = [0.0, 0.002, 0.02, 0.2][rng.gen_range(0..4)];
            let mask: Vec<u8> = (0..h * w).map(|_| rng.gen_bool(density) as u8).collect();
            let data = (0..c * h * w)
                .map(|_| rng.gen_range(-0.5f32..1.0))
                .collect();
            let sparse = Image::new(c, h, w, data).unwrap();
            let (mut planes, mut levels) = (Vec::new(), Vec::new());
            mask_planes(&sparse, &mask, &mut planes);
            let count = build_pyramid(&mut levels, &planes, h, w, c + 1);
            let mut lazy = LazyPyramid::new(&sparse, &mask);
            let mut got = vec![0.0f32; c * h * w];
            for p in 0..h * w {
                lazy.pull_into(p / w, p % w, &mut got, p);
                for ch in 0..c {
                    let want = pull(&levels[..count], ch, p / w, p % w);
                    assert_eq!(
                        got[ch * h * w + p].to_bits(),
                        want.to_bits(),
                        "{h}×{w} p {p}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_packets_pixels_reconstruct_as_their_image() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
        for _ in 0..60 {
            let (c, h, w) = (
                rng.gen_range(1..=4),
                rng.gen_range(1..40),
                rng.gen_range(1..70),
            );
            let bits = [1u8, 4, 8][rng.gen_range(0..3)];
            let density = [0.003, 0.05, 0.3, 1.0][rng.gen_range(0..4)];
            let indices: Vec<u32> = (0..(h * w) as u32)
                .filter(|_| rng.gen_bool(density))
                .collect();
            let codes = 1u32 << bits;
            let values: Vec<u16> = (0..indices.len() * c)
                .map(|_| rng.gen_range(0..codes) as u16)
                .collect();
            let table: Vec<f32> = (0..codes)
                .map(|q| crate::packet::dequantize(q as u16, bits))
                .collect();
            let px = PacketPixels {
                height: h,
                width: w,
                channels: c,
                indices: &indices,
                values: &values,
                table: &table,
            };
            let (mut image, mut mask) = (Image::zeros(1, 1, 1), Vec::new());
            materialize(&px, &mut image, &mut mask);
            let (_, _, params) = random_case(&mut rng);
            let mut rec = Reconstructor::new(params);
            let want = rec.run(&image, &mask).unwrap();
            let mut got = Image::zeros(1, 1, 1);
            rec.run_packet(&px, &mut got).unwrap();
            assert_eq!(
                bit_patterns(&got.data),
                bit_patterns(&want.data),
                "{params:?}"
            );
        }
    }

    #[test]
    fn push_pull_fills_from_the_enclosing_block() {
        // 1×4 row with one received pixel at x = 3: every pixel gets its value.
        let sparse = Image::new(1, 1, 4, vec![0.0, 0.0, 0.0, 0.8]).unwrap();
        let f = push_pull(&sparse, &[0, 0, 0, 1]);
        assert!(f.data.iter().all(|v| (v - 0.8).abs() < 1e-7));
        // Two received pixels in different 2-blocks: each block takes its own value.
        let sparse = Image::new(1, 1, 4, vec![0.2, 0.0, 0.0, 0.6]).unwrap();
        let f = push_pull(&sparse, &[1, 0, 0, 1]);
        assert_eq!(f.data, vec![0.2, 0.2, 0.6, 0.6]);
    }
}
