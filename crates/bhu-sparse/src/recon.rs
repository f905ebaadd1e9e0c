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

/// Pixels per block of the convolution kernels: four AVX registers of f32, so four independent
/// accumulators hide the add latency.
const LANES: usize = 32;

/// 1-D convolution of every row of `src` (h × w) with `taps` (length 2r+1), window clipped.
#[inline(always)]
fn conv_rows(src: &[f32], h: usize, w: usize, taps: &[f32], dst: &mut [f32]) {
    let r = taps.len() / 2;
    for y in 0..h {
        let (row, out) = (&src[y * w..(y + 1) * w], &mut dst[y * w..(y + 1) * w]);
        // Interior x ∈ [r, w − r): every tap inside; accumulate in registers, LANES at a time.
        let (lo, hi) = (r.min(w), w.saturating_sub(r).max(r.min(w)));
        let mut x = lo;
        let block = |x: usize, out: &mut [f32]| {
            let mut acc = [0.0f32; LANES];
            for (t, &g) in taps.iter().enumerate() {
                let s = &row[x + t - r..x + t - r + LANES];
                for l in 0..LANES {
                    acc[l] += g * s[l];
                }
            }
            out[x..x + LANES].copy_from_slice(&acc);
        };
        while x + LANES <= hi {
            block(x, out);
            x += LANES;
        }
        // The interior tail as one more block aligned to its end (recomputing a few pixels).
        if x < hi && hi - lo >= LANES {
            block(hi - LANES, out);
            x = hi;
        }
        // Borders and the interior tail: clipped sums, one pixel at a time.
        for x in (0..lo).chain(x..w) {
            // Border pixels (and a short interior if the row is narrower than a block).
            let mut acc = 0.0f32;
            for (t, &g) in taps.iter().enumerate() {
                let j = x as i64 + t as i64 - r as i64;
                if j >= 0 && (j as usize) < w {
                    acc += g * row[j as usize];
                }
            }
            out[x] = acc;
        }
    }
}

/// 1-D convolution along columns of `src` (h × w) with `taps`, window clipped.
#[inline(always)]
fn conv_cols(src: &[f32], h: usize, w: usize, taps: &[f32], dst: &mut [f32]) {
    let r = taps.len() / 2;
    let mut rows: Vec<(f32, &[f32])> = Vec::with_capacity(taps.len());
    for y in 0..h {
        rows.clear();
        for (t, &g) in taps.iter().enumerate() {
            let yy = y as i64 + t as i64 - r as i64;
            if yy >= 0 && yy < h as i64 {
                rows.push((g, &src[yy as usize * w..(yy as usize + 1) * w]));
            }
        }
        let out = &mut dst[y * w..(y + 1) * w];
        let mut x = 0;
        while x + LANES <= w {
            let mut acc = [0.0f32; LANES];
            for (g, row) in &rows {
                let s = &row[x..x + LANES];
                for l in 0..LANES {
                    acc[l] += g * s[l];
                }
            }
            out[x..x + LANES].copy_from_slice(&acc);
            x += LANES;
        }
        for (xx, o) in out.iter_mut().enumerate().skip(x) {
            *o = rows.iter().map(|(g, row)| g * row[xx]).sum();
        }
    }
}

/// Separable 2-D convolution (rows, then columns) with a ring of 2r+1 row-filtered rows, so the
/// intermediate image never leaves the cache. `fill(y, row)` writes source row y (the source image
/// itself is never materialised).
#[inline(always)]
fn conv_2d(
    fill: impl Fn(usize, &mut [f32]),
    h: usize,
    w: usize,
    taps: &[f32],
    ring: &mut [f32],
    source_row: &mut [f32],
    dst: &mut [f32],
) {
    let r = taps.len() / 2;
    let slots = taps.len();
    let mut next = 0; // next source row to filter into the ring
    for y in 0..h {
        let last = (y + r).min(h - 1);
        while next <= last {
            let slot = next % slots;
            fill(next, source_row);
            conv_rows(source_row, 1, w, taps, &mut ring[slot * w..(slot + 1) * w]);
            next += 1;
        }
        let out = &mut dst[y * w..(y + 1) * w];
        let lo = y.saturating_sub(r);
        let mut rows: [(f32, &[f32]); 65] = [(0.0, &[]); 65];
        let mut count = 0;
        for yy in lo..=last {
            let slot = yy % slots;
            rows[count] = (taps[yy + r - y], &ring[slot * w..(slot + 1) * w]);
            count += 1;
        }
        let rows = &rows[..count];
        let mut x = 0;
        while x + LANES <= w {
            let mut acc = [0.0f32; LANES];
            for (g, row) in rows {
                let s = &row[x..x + LANES];
                for l in 0..LANES {
                    acc[l] += g * s[l];
                }
            }
            out[x..x + LANES].copy_from_slice(&acc);
            x += LANES;
        }
        for (xx, o) in out.iter_mut().enumerate().skip(x) {
            *o = rows.iter().map(|(g, row)| g * row[xx]).sum();
        }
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
    tmp: Vec<f32>,
    conv: Vec<f32>,
    levels: Vec<Level>,
}

impl Reconstructor {
    pub fn new(params: ReconParams) -> Self {
        Self {
            params,
            planes: Vec::new(),
            tmp: Vec::new(),
            conv: Vec::new(),
            levels: Vec::new(),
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
        out.channels = sparse.channels;
        out.height = sparse.height;
        out.width = sparse.width;
        out.data.resize(sparse.data.len(), 0.0);
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports the features `run_avx2` is compiled for (checked above).
                return unsafe { self.run_avx2(sparse, mask, out) };
            }
        }
        self.run_impl(sparse, mask, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn run_avx2(
        &mut self,
        sparse: &Image,
        mask: &[u8],
        out: &mut Image,
    ) -> Result<(), SparseError> {
        self.run_impl(sparse, mask, out)
    }

    #[inline(always)]
    fn run_impl(
        &mut self,
        sparse: &Image,
        mask: &[u8],
        out: &mut Image,
    ) -> Result<(), SparseError> {
        let params = self.params;
        let (h, w, n, c_len) = (
            sparse.height,
            sparse.width,
            sparse.pixels(),
            sparse.channels,
        );
        if mask.len() != n {
            return Err(SparseError::Shape(format!(
                "mask has {} pixels, image {n}",
                mask.len()
            )));
        }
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
        let len = (c_len + 1) * n;
        for buf in [&mut self.planes, &mut self.conv] {
            buf.resize(len, 0.0);
        }
        if 2 * r >= 65 {
            self.tmp.resize(len, 0.0);
        }
        // Plane 0: the mask m; planes 1..=C: m·Ĩ_c. Both passes run over every plane.
        if 2 * r < 65 {
            self.tmp.resize(taps.len() * w, 0.0);
            self.planes.resize(w, 0.0);
            for k in 0..=c_len {
                let dst = &mut self.conv[k * n..(k + 1) * n];
                if k == 0 {
                    let fill = |y: usize, row: &mut [f32]| {
                        for (o, &mv) in row.iter_mut().zip(&mask[y * w..(y + 1) * w]) {
                            *o = (mv != 0) as u8 as f32;
                        }
                    };
                    conv_2d(fill, h, w, &taps, &mut self.tmp, &mut self.planes[..w], dst);
                } else {
                    let plane = sparse.plane(k - 1);
                    let fill = |y: usize, row: &mut [f32]| {
                        let (src, mm) = (&plane[y * w..(y + 1) * w], &mask[y * w..(y + 1) * w]);
                        for ((o, &v), &mv) in row.iter_mut().zip(src).zip(mm) {
                            *o = v * ((mv != 0) as u8 as f32);
                        }
                    };
                    conv_2d(fill, h, w, &taps, &mut self.tmp, &mut self.planes[..w], dst);
                }
            }
        } else {
            mask_planes(sparse, mask, &mut self.planes);
            for k in 0..=c_len {
                let range = k * n..(k + 1) * n;
                conv_rows(
                    &self.planes[range.clone()],
                    h,
                    w,
                    &taps,
                    &mut self.tmp[range.clone()],
                );
                conv_cols(&self.tmp[range.clone()], h, w, &taps, &mut self.conv[range]);
            }
        }
        let (den_masked, nums) = self.conv.split_at(n);
        // Σ g over the clipped window = (Σ clipped taps in y)(Σ clipped taps in x).
        let clipped = |i: usize, len: usize| -> f32 {
            (0..taps.len())
                .filter(|&t| {
                    let j = i as i64 + t as i64 - r as i64;
                    j >= 0 && j < len as i64
                })
                .map(|t| taps[t])
                .sum()
        };
        let gx: Vec<f32> = (0..w).map(|x| clipped(x, w)).collect();
        let keep = if params.keep_received { 1.0f32 } else { 0.0 };
        for c in 0..c_len {
            let (num, rec) = (&nums[c * n..(c + 1) * n], sparse.plane(c));
            let dst = &mut out.data[c * n..(c + 1) * n];
            for y in 0..h {
                let row = y * w..(y + 1) * w;
                let gy = clipped(y, h);
                let (d, nu, re, mm, dm) = (
                    &mut dst[row.clone()],
                    &num[row.clone()],
                    &rec[row.clone()],
                    &mask[row.clone()],
                    &den_masked[row],
                );
                // Branch-free: the interpolated value, then the received value where kept
                // (k ∈ {0, 1}, so the blend is exact). num = 0 wherever Σ g·m = 0.
                match params.form {
                    ReconForm::Masked => {
                        for ((((o, &a), &b), &mv), &dv) in
                            d.iter_mut().zip(nu).zip(re).zip(mm).zip(dm)
                        {
                            let q = a / dv.max(f32::MIN_POSITIVE);
                            let k = ((mv != 0) as u8 as f32) * keep;
                            *o = b * k + q * (1.0 - k);
                        }
                    }
                    ReconForm::Formula => {
                        for ((((o, &a), &b), &mv), &g) in
                            d.iter_mut().zip(nu).zip(re).zip(mm).zip(&gx)
                        {
                            let q = a / (gy * g);
                            let k = ((mv != 0) as u8 as f32) * keep;
                            *o = b * k + q * (1.0 - k);
                        }
                    }
                }
            }
        }
        // No received pixel in the window ⇔ Σ g·m = 0 (weights are positive): push–pull. A few
        // such pixels are filled from direct block sums (the same 2^l × 2^l blocks the pyramid
        // holds); many build the pyramid once.
        let holes: Vec<usize> = (0..n).filter(|&p| den_masked[p] <= 0.0).collect();
        if !holes.is_empty() && holes.len() <= 64 {
            for &p in &holes {
                let (y, x) = (p / w, p % w);
                for l in 1..usize::BITS {
                    let (y0, x0) = ((y >> l) << l, (x >> l) << l);
                    let (y1, x1) = ((y0 + (1 << l)).min(h), (x0 + (1 << l)).min(w));
                    let weight: f32 = (y0..y1)
                        .map(|yy| {
                            mask[yy * w + x0..yy * w + x1]
                                .iter()
                                .filter(|&&v| v != 0)
                                .count() as f32
                        })
                        .sum();
                    if weight > 0.0 {
                        for c in 0..c_len {
                            let plane = sparse.plane(c);
                            let sum: f32 = (y0..y1)
                                .flat_map(|yy| (x0..x1).map(move |xx| yy * w + xx))
                                .filter(|&q| mask[q] != 0)
                                .map(|q| plane[q])
                                .sum();
                            out.data[c * n + p] = sum / weight;
                        }
                        break;
                    }
                    if y0 == 0 && x0 == 0 && y1 == h && x1 == w {
                        break; // the whole image holds no received pixel: stays 0
                    }
                }
            }
        } else if !holes.is_empty() {
            mask_planes(sparse, mask, &mut self.planes);
            let count = build_pyramid(&mut self.levels, &self.planes, h, w, c_len + 1);
            let levels = &self.levels[..count];
            for &p in &holes {
                for c in 0..c_len {
                    out.data[c * n + p] = pull(levels, c, p / w, p % w);
                }
            }
        }
        Ok(())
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
