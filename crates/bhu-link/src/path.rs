//! Multipath rays and their OFDM frequency response (TR 38.901 eq. 7.5-22, 7.5-28, 7.5-29).
//!
//! The uplink channel from UAV port t to BS port r at subcarrier offset f_k (Hz, relative to the
//! carrier) and time t_s (s) is
//!
//! H[r,t](f_k, t_s) = Σ_n a_n · [F_r,θ F_r,φ] · M_n · [F_t,θ F_t,φ]ᵀ · e^{j2π r̂_bs,n·d_r} · e^{j2π r̂_ue,n·d_t}
//!                       · e^{j2π r̂_ue,n·Δx(t_s)/λ} · e^{−j2π f_k τ_n},
//!
//! with a_n the ray amplitude (√power), M_n its 2×2 polarisation matrix (phases and XPR), r̂ the ray
//! direction at each end, d the port positions in wavelengths, Δx the UAV's displacement since the ray
//! set was drawn (hovering drift; its time derivative is the Doppler of eq. 7.5-25), and τ_n the delay.

use crate::array::{element_gain_linear, ElementPattern, PortResponse, UpaConfig};
use crate::geometry::{dot, Direction, Orientation, Vec3};
use crate::C64;
use serde::{Deserialize, Serialize};

/// One propagation ray between the BS and a UAV.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ray {
    /// Amplitude a_n = √(power), linear (includes path loss when the generator applies it).
    pub amplitude: f64,
    /// Delay τ_n in seconds.
    pub delay_s: f64,
    /// Direction of the ray at the BS (pointing from the BS towards where the ray comes from).
    pub bs_dir: Direction,
    /// Direction of the ray at the UAV (pointing from the UAV towards where the ray goes).
    pub ue_dir: Direction,
    /// Polarisation matrix M_n = [[θθ, θφ], [φθ, φφ]] (BS side rows, UAV side columns).
    pub polarization: [[C64; 2]; 2],
}

/// Rays grouped by delay tap: rays of one (sub-)cluster share a delay, so the per-subcarrier phase is
/// computed once per tap instead of once per ray.
#[derive(Clone, Debug)]
struct Tap {
    delay_s: f64,
    rays: Vec<usize>,
}

fn group_taps(rays: &[Ray]) -> Vec<Tap> {
    let mut taps: Vec<Tap> = Vec::new();
    for (i, r) in rays.iter().enumerate() {
        match taps.iter_mut().find(|t| t.delay_s == r.delay_s) {
            Some(t) => t.rays.push(i),
            None => taps.push(Tap {
                delay_s: r.delay_s,
                rays: vec![i],
            }),
        }
    }
    taps
}

/// Both ends of a link: arrays, orientations and the carrier.
#[derive(Clone, Copy, Debug)]
pub struct LinkEnds<'a> {
    pub bs_array: &'a UpaConfig,
    pub bs_orientation: Orientation,
    pub ue_array: &'a UpaConfig,
    pub ue_orientation: Orientation,
    pub carrier_hz: f64,
}

/// The spatial matrix of one ray, S_n[r][t] (row-major, rx × tx), without delay or drift terms.
pub fn ray_spatial_matrix(ray: &Ray, ends: &LinkEnds) -> Vec<C64> {
    let bs = ends
        .bs_array
        .port_responses(&ends.bs_orientation, ray.bs_dir);
    let ue = ends
        .ue_array
        .port_responses(&ends.ue_orientation, ray.ue_dir);
    let mut out = Vec::with_capacity(bs.len() * ue.len());
    spatial_from_responses(ray, &bs, &ue, |v| out.push(v));
    out
}

/// S_n[r][t] from both ends' port responses, in row-major order (the one formula of
/// [`ray_spatial_matrix`] and of the synthesis).
#[inline(always)]
fn spatial_from_responses(
    ray: &Ray,
    bs: &[PortResponse],
    ue: &[PortResponse],
    mut emit: impl FnMut(C64),
) {
    let m = &ray.polarization;
    for b in bs {
        // Row vector [F_θ F_φ] · M.
        let left = [
            m[0][0] * b.f_theta + m[1][0] * b.f_phi,
            m[0][1] * b.f_theta + m[1][1] * b.f_phi,
        ];
        for u in ue {
            let pol = left[0] * u.f_theta + left[1] * u.f_phi;
            emit(pol * b.array_phase * u.array_phase * ray.amplitude);
        }
    }
}

/// [`spatial_from_responses`] with the parts apart, row by row: the same products per entry,
/// written so that they vectorise across the UAV ports. `ue_split` is a work buffer.
fn spatial_split(
    ray: &Ray,
    bs: &[PortResponse],
    ue: &[PortResponse],
    ue_split: &mut [Vec<f64>; 4],
    re: &mut [f64],
    im: &mut [f64],
) {
    let m = &ray.polarization;
    let [ft, fp, ph_re, ph_im] = ue_split;
    ft.clear();
    ft.extend(ue.iter().map(|u| u.f_theta));
    fp.clear();
    fp.extend(ue.iter().map(|u| u.f_phi));
    ph_re.clear();
    ph_re.extend(ue.iter().map(|u| u.array_phase.re));
    ph_im.clear();
    ph_im.extend(ue.iter().map(|u| u.array_phase.im));
    let tx = ue.len();
    if tx == 0 {
        return;
    }
    for ((b, row_re), row_im) in bs
        .iter()
        .zip(re.chunks_exact_mut(tx))
        .zip(im.chunks_exact_mut(tx))
    {
        // Row vector [F_θ F_φ] · M.
        let left = [
            m[0][0] * b.f_theta + m[1][0] * b.f_phi,
            m[0][1] * b.f_theta + m[1][1] * b.f_phi,
        ];
        let bph = b.array_phase;
        for u in 0..tx {
            // pol = left[0]·F_θ + left[1]·F_φ (complex times real).
            let pol_re = left[0].re * ft[u] + left[1].re * fp[u];
            let pol_im = left[0].im * ft[u] + left[1].im * fp[u];
            // (pol · bph) · uph · a.
            let t_re = pol_re * bph.re - pol_im * bph.im;
            let t_im = pol_re * bph.im + pol_im * bph.re;
            let w_re = t_re * ph_re[u] - t_im * ph_im[u];
            let w_im = t_re * ph_im[u] + t_im * ph_re[u];
            row_re[u] = w_re * ray.amplitude;
            row_im[u] = w_im * ray.amplitude;
        }
    }
}

/// The direction-independent part of [`UpaConfig::port_responses`] for one panel: its rotation
/// matrix, the slant of each polarisation and each port's position in the GCS. [`Panel::responses`]
/// evaluates the same expressions as `port_responses`, in the same order, so its values are
/// bit-identical (a test checks it), while the per-port rotations and slants are computed once per
/// link instead of once per ray.
struct Panel {
    element: ElementPattern,
    matrix: [[f64; 3]; 3],
    /// (sin ζ, cos ζ) of each polarisation.
    slant: Vec<(f64, f64)>,
    /// Per port: its polarisation and the slot of its GCS position in `positions`.
    ports: Vec<(usize, usize)>,
    /// The distinct GCS port positions (the polarisations of an element share one).
    positions: Vec<Vec3>,
}

impl Panel {
    fn new(array: &UpaConfig, orientation: &Orientation) -> Self {
        let slant_rad = |p: usize| array.polarization.slant_rad(p);
        let mut positions: Vec<Vec3> = Vec::new();
        let ports = (0..array.ports())
            .map(|p| {
                let d = orientation.to_global(array.port_position_wl(p));
                let bits = |v: &Vec3| v.map(f64::to_bits);
                let slot = match positions.iter().position(|q| bits(q) == bits(&d)) {
                    Some(slot) => slot,
                    None => {
                        positions.push(d);
                        positions.len() - 1
                    }
                };
                (array.port_polarization(p), slot)
            })
            .collect();
        Self {
            element: array.element,
            matrix: orientation.matrix(),
            slant: (0..array.polarization.count())
                .map(|p| slant_rad(p).sin_cos())
                .collect(),
            ports,
            positions,
        }
    }

    /// `port_responses(orientation, dir)` into `out` (cleared first); returns r̂(dir).
    fn responses(
        &self,
        dir: Direction,
        phases: &mut Vec<C64>,
        out: &mut Vec<PortResponse>,
    ) -> Vec3 {
        let m = &self.matrix;
        let r_global = dir.unit_vector();
        let v = r_global;
        // Orientation::to_local (Rᵀ v).
        let r_local = [
            m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
            m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
            m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
        ];
        let local = Direction::from_vector(r_local);
        let amplitude = element_gain_linear(self.element, local).sqrt();
        let (theta_hat_l, phi_hat_l) = (local.theta_hat(), local.phi_hat());
        let (theta_hat_g, phi_hat_g) = (dir.theta_hat(), dir.phi_hat());
        // The field of a port depends on its polarisation only.
        let mut fields = [(0.0, 0.0); 2];
        for (field, &(s, c)) in fields.iter_mut().zip(&self.slant) {
            let f_local = [
                amplitude * (c * theta_hat_l[0] + s * phi_hat_l[0]),
                amplitude * (c * theta_hat_l[1] + s * phi_hat_l[1]),
                amplitude * (c * theta_hat_l[2] + s * phi_hat_l[2]),
            ];
            // Orientation::to_global (R v).
            let f_global = [dot(m[0], f_local), dot(m[1], f_local), dot(m[2], f_local)];
            *field = (dot(f_global, theta_hat_g), dot(f_global, phi_hat_g));
        }
        // The array phase depends on the port's position only.
        phases.clear();
        phases.extend(self.positions.iter().map(|&d| {
            let phase = 2.0 * std::f64::consts::PI * dot(r_global, d);
            if phase == 0.0 {
                // cos ±0 = 1, sin ±0 = ±0 exactly (C Annex F), without the call.
                C64::new(1.0, phase)
            } else {
                C64::from_polar(1.0, phase)
            }
        }));
        out.clear();
        out.extend(self.ports.iter().map(|&(q, slot)| PortResponse {
            f_theta: fields[q].0,
            f_phi: fields[q].1,
            array_phase: phases[slot],
        }));
        r_global
    }
}

/// Frequency response of a ray set.
///
/// # Shapes
/// - `subcarrier_offsets_hz`: `[K]`, `symbol_times_s`: `[S]`, `displacement_m`: the UAV's displacement
///   at each symbol time `[S]` (use zeros for a static UAV).
/// - output: `[K][S][rx·tx]` flattened as `((k·S + s)·rx + r)·tx + t`.
///
/// # Panics
/// If `displacement_m` does not hold one displacement per symbol time.
pub fn frequency_response(
    rays: &[Ray],
    ends: &LinkEnds,
    subcarrier_offsets_hz: &[f64],
    symbol_times_s: &[f64],
    displacement_m: &[Vec3],
) -> Vec<C64> {
    let n = ends.bs_array.ports() * ends.ue_array.ports();
    let len = subcarrier_offsets_hz.len() * symbol_times_s.len() * n;
    let mut out = vec![C64::new(0.0, 0.0); len];
    frequency_response_into(
        rays,
        ends,
        subcarrier_offsets_hz,
        symbol_times_s,
        displacement_m,
        1.0,
        &mut out,
        true,
    );
    out
}

/// `C64::from_polar(1.0, theta)`, kept out of line so that its cosine and sine stay one `sincos`
/// call (inlined into a loop, the bounds checks between them split it into two calls).
#[inline(never)]
fn unit_phasor(theta: f64) -> C64 {
    C64::from_polar(1.0, theta)
}

/// Per-thread work buffers of the synthesis (kept between calls).
#[derive(Default)]
struct Scratch {
    bs: Vec<PortResponse>,
    ue: Vec<PortResponse>,
    phases: Vec<C64>,
    /// The UAV ports' F_θ, F_φ and array phase (re, im) of the current ray.
    ue_split: [Vec<f64>; 4],
    /// Spatial matrices S_n, `[ray][rx·tx]`, real and imaginary parts.
    spatial_re: Vec<f64>,
    spatial_im: Vec<f64>,
    /// Drift phasors, `[ray][symbol]`.
    drift_re: Vec<f64>,
    drift_im: Vec<f64>,
    /// Per-tap sums over its rays, `[tap][symbol of the pass][rx·tx]`.
    tap_re: Vec<f64>,
    tap_im: Vec<f64>,
    /// Delay phasors, `[subcarrier][tap]`.
    delay_re: Vec<f64>,
    delay_im: Vec<f64>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Sets the length of a work buffer (its entries are all overwritten before they are read).
fn resize(v: &mut Vec<f64>, len: usize) {
    v.resize(len, 0.0);
}

/// [`frequency_response`] times `scale`, written into `out` (`[K][S][rx·tx]`, every entry
/// overwritten).
///
/// The values are bit-identical to the direct evaluation of the sums: for every entry, the rays of
/// a tap are summed in order, S_n·e^{j2π r̂·Δx/λ}, from zero; then the taps, in order of first
/// appearance, T·e^{−j2π f τ}, from zero; then the sum is multiplied by `scale` (every product with
/// the complex product of `num_complex`, no fused multiply-add). Only the order of the loops
/// differs (the sums are kept in registers, SIMD across the entries), and the array responses are
/// computed with the panel constants hoisted ([`Panel`]).
///
/// SIMD kernels are used where the CPU has them if `simd` (the tests compare both paths).
///
/// # Panics
/// If `displacement_m` does not hold one displacement per symbol time, or `out` has the wrong length.
#[allow(clippy::too_many_arguments)]
pub(crate) fn frequency_response_into(
    rays: &[Ray],
    ends: &LinkEnds,
    subcarrier_offsets_hz: &[f64],
    symbol_times_s: &[f64],
    displacement_m: &[Vec3],
    scale: f64,
    out: &mut [C64],
    simd: bool,
) {
    let (rx, tx) = (ends.bs_array.ports(), ends.ue_array.ports());
    let n = rx * tx;
    let (k_len, s_len) = (subcarrier_offsets_hz.len(), symbol_times_s.len());
    assert_eq!(displacement_m.len(), s_len, "one displacement per symbol");
    assert_eq!(out.len(), k_len * s_len * n, "output length");
    let wavelength = crate::geometry::SPEED_OF_LIGHT_M_S / ends.carrier_hz;
    let two_pi = 2.0 * std::f64::consts::PI;
    let taps = group_taps(rays);
    let bs_panel = Panel::new(ends.bs_array, &ends.bs_orientation);
    let ue_panel = Panel::new(ends.ue_array, &ends.ue_orientation);
    SCRATCH.with(|cell| {
        let sc = &mut *cell.borrow_mut();
        // Per ray: S_n and the drift phasors.
        resize(&mut sc.spatial_re, rays.len() * n);
        resize(&mut sc.spatial_im, rays.len() * n);
        resize(&mut sc.drift_re, rays.len() * s_len);
        resize(&mut sc.drift_im, rays.len() * s_len);
        for (i, ray) in rays.iter().enumerate() {
            bs_panel.responses(ray.bs_dir, &mut sc.phases, &mut sc.bs);
            let r_ue = ue_panel.responses(ray.ue_dir, &mut sc.phases, &mut sc.ue);
            let (re, im) = (
                &mut sc.spatial_re[i * n..(i + 1) * n],
                &mut sc.spatial_im[i * n..(i + 1) * n],
            );
            spatial_split(ray, &sc.bs, &sc.ue, &mut sc.ue_split, re, im);
            for (s, dx) in displacement_m.iter().enumerate() {
                let drift = unit_phasor(two_pi * dot(r_ue, *dx) / wavelength);
                sc.drift_re[i * s_len + s] = drift.re;
                sc.drift_im[i * s_len + s] = drift.im;
            }
        }
        // Per tap and subcarrier: the delay phasors, `[k][tap]`.
        resize(&mut sc.delay_re, k_len * taps.len());
        resize(&mut sc.delay_im, k_len * taps.len());
        for (t, tap) in taps.iter().enumerate() {
            for (k, f) in subcarrier_offsets_hz.iter().enumerate() {
                let phase = unit_phasor(-two_pi * f * tap.delay_s);
                sc.delay_re[k * taps.len() + t] = phase.re;
                sc.delay_im[k * taps.len() + t] = phase.im;
            }
        }
        // The tap sums of a group of symbols at a time, so that they take at most
        // TAP_SUMS_BYTES (one symbol at least) whatever the sizes.
        let per_symbol = (taps.len() * n * 16).max(1);
        let group = (TAP_SUMS_BYTES / per_symbol).clamp(1, s_len.max(1));
        resize(&mut sc.tap_re, taps.len() * group * n);
        resize(&mut sc.tap_im, taps.len() * group * n);
        let mut s0 = 0;
        while s0 < s_len {
            let sums = Sums {
                n,
                s_len,
                k_len,
                s0,
                s_count: group.min(s_len - s0),
                scale,
                simd,
            };
            sums.run(&taps, sc, out);
            s0 += group;
        }
    });
}

/// Bound on the tap sums held at once (real and imaginary parts), bytes.
const TAP_SUMS_BYTES: usize = 1 << 20;

/// The two sums of the synthesis over precomputed factors (see [`frequency_response_into`]).
struct Sums {
    /// rx·tx.
    n: usize,
    /// Symbols in all.
    s_len: usize,
    k_len: usize,
    /// The symbols s0..s0 + s_count of this pass.
    s0: usize,
    s_count: usize,
    scale: f64,
    /// Use the SIMD kernels where the CPU has them.
    simd: bool,
}

impl Sums {
    fn run(&self, taps: &[Tap], sc: &mut Scratch, out: &mut [C64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.simd && std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports the feature the functions were compiled for (checked
                // above).
                unsafe {
                    avx2::tap_sums(self, taps, sc);
                    avx2::subcarrier_sums(self, taps.len(), sc, out);
                }
                return;
            }
        }
        self.tap_sums(taps, sc);
        self.subcarrier_sums(taps.len(), sc, out);
    }

    /// T_tap[s][e] = Σ_{n ∈ tap} S_n[e]·d_n[s], rays in order, from zero (`[tap][s − s0][e]`).
    fn tap_sums(&self, taps: &[Tap], sc: &mut Scratch) {
        let (n, s_len) = (self.n, self.s_len);
        for (t, tap) in taps.iter().enumerate() {
            for s in self.s0..self.s0 + self.s_count {
                let row = (t * self.s_count + s - self.s0) * n;
                let acc_re = &mut sc.tap_re[row..row + n];
                let acc_im = &mut sc.tap_im[row..row + n];
                acc_re.fill(0.0);
                acc_im.fill(0.0);
                for &i in &tap.rays {
                    let d = (sc.drift_re[i * s_len + s], sc.drift_im[i * s_len + s]);
                    let v = (
                        &sc.spatial_re[i * n..(i + 1) * n],
                        &sc.spatial_im[i * n..(i + 1) * n],
                    );
                    add_product((acc_re, acc_im), v, d);
                }
            }
        }
    }

    /// out[k][s][e] = scale · Σ_tap T_tap[s][e]·p_tap[k], taps in order, from zero, for the
    /// symbols of this pass (j = (s − s0)·n + e).
    fn subcarrier_sums(&self, taps: usize, sc: &Scratch, out: &mut [C64]) {
        let j_len = self.s_count * self.n;
        let (k_stride, at) = (self.s_len * self.n, self.s0 * self.n);
        let mut acc_re = vec![0.0; j_len];
        let mut acc_im = vec![0.0; j_len];
        for k in 0..self.k_len {
            acc_re.fill(0.0);
            acc_im.fill(0.0);
            for t in 0..taps {
                let p = (sc.delay_re[k * taps + t], sc.delay_im[k * taps + t]);
                let v = (
                    &sc.tap_re[t * j_len..(t + 1) * j_len],
                    &sc.tap_im[t * j_len..(t + 1) * j_len],
                );
                add_product((&mut acc_re, &mut acc_im), v, p);
            }
            for (o, (r, i)) in out[k * k_stride + at..k * k_stride + at + j_len]
                .iter_mut()
                .zip(acc_re.iter().zip(&acc_im))
            {
                *o = C64::new(r * self.scale, i * self.scale);
            }
        }
    }
}

/// acc[e] += v[e]·c for every entry (split re/im; `num_complex`'s product, no FMA).
#[inline(always)]
fn add_product(acc: (&mut [f64], &mut [f64]), v: (&[f64], &[f64]), c: (f64, f64)) {
    let ((acc_re, acc_im), (vr, vi), (cr, ci)) = (acc, v, c);
    for e in 0..acc_re.len() {
        acc_re[e] += vr[e] * cr - vi[e] * ci;
        acc_im[e] += vr[e] * ci + vi[e] * cr;
    }
}

/// The two sums with AVX2: the same products and sums per entry as [`Sums::tap_sums`] and
/// [`Sums::subcarrier_sums`] (separate multiplies and adds, no FMA, so the values are
/// bit-identical), 4 entries per register and 16 entries' sums held in registers across the rays
/// or taps.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Scratch, Sums, Tap};
    use crate::C64;
    use std::arch::x86_64::*;

    /// Runs `body` on blocks of 4·L entries from `j0` while they fit below `len`, L = 4 vectors
    /// of 4 lanes, then L = 1 (the const `L` is in scope in `body`); `j0` ends at the remainder.
    macro_rules! in_blocks {
        ($j0:ident < $len:expr, $lanes:ident => $body:block) => {{
            {
                const $lanes: usize = 4;
                while $j0 + 4 * $lanes <= $len {
                    $body
                    $j0 += 4 * $lanes;
                }
            }
            {
                const $lanes: usize = 1;
                while $j0 + 4 * $lanes <= $len {
                    $body
                    $j0 += 4 * $lanes;
                }
            }
        }};
    }

    /// Σ_r src[rows[r] + j0 + l]·(c_re[r] + j c_im[r]) for the 4·V entries l from j0, from zero,
    /// in the order of `rows` (re = a·c − b·d, im = a·d + b·c, as `num_complex`).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn weighted_sum<const V: usize>(
        src_re: &[f64],
        src_im: &[f64],
        rows: &[usize],
        c_re: &[f64],
        c_im: &[f64],
        j0: usize,
    ) -> ([__m256d; V], [__m256d; V]) {
        let mut acc_re = [_mm256_setzero_pd(); V];
        let mut acc_im = [_mm256_setzero_pd(); V];
        for ((&row, &cr), &ci) in rows.iter().zip(c_re).zip(c_im) {
            let at = row + j0;
            let vr_s = &src_re[at..at + 4 * V];
            let vi_s = &src_im[at..at + 4 * V];
            let (pr, pi) = (_mm256_set1_pd(cr), _mm256_set1_pd(ci));
            for v in 0..V {
                // SAFETY: entries 4v..4v+4 lie inside the slices of 4V entries.
                let (vr, vi) = unsafe {
                    (
                        _mm256_loadu_pd(vr_s.as_ptr().add(4 * v)),
                        _mm256_loadu_pd(vi_s.as_ptr().add(4 * v)),
                    )
                };
                let re = _mm256_sub_pd(_mm256_mul_pd(vr, pr), _mm256_mul_pd(vi, pi));
                let im = _mm256_add_pd(_mm256_mul_pd(vr, pi), _mm256_mul_pd(vi, pr));
                acc_re[v] = _mm256_add_pd(acc_re[v], re);
                acc_im[v] = _mm256_add_pd(acc_im[v], im);
            }
        }
        (acc_re, acc_im)
    }

    /// Stores 4·V sums, real and imaginary parts apart.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn store_split<const V: usize>(
        dst_re: &mut [f64],
        dst_im: &mut [f64],
        re: [__m256d; V],
        im: [__m256d; V],
    ) {
        let (dst_re, dst_im) = (&mut dst_re[..4 * V], &mut dst_im[..4 * V]);
        for v in 0..V {
            // SAFETY: entries 4v..4v+4 lie inside the slices of 4V entries.
            unsafe {
                _mm256_storeu_pd(dst_re.as_mut_ptr().add(4 * v), re[v]);
                _mm256_storeu_pd(dst_im.as_mut_ptr().add(4 * v), im[v]);
            }
        }
    }

    /// Stores 4·V sums times `scale` as complex values.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn store_complex<const V: usize>(
        dst: &mut [C64],
        re: [__m256d; V],
        im: [__m256d; V],
        scale: __m256d,
    ) {
        let dst = &mut dst[..4 * V];
        // `Complex<f64>` is `repr(C)` { re, im }: 4V values are 8V consecutive f64.
        let ptr = dst.as_mut_ptr().cast::<f64>();
        for v in 0..V {
            let r = _mm256_mul_pd(re[v], scale);
            let i = _mm256_mul_pd(im[v], scale);
            let lo = _mm256_unpacklo_pd(r, i); // r0 i0 r2 i2
            let hi = _mm256_unpackhi_pd(r, i); // r1 i1 r3 i3
                                               // SAFETY: f64 entries 8v..8v+8 lie inside the 8V of `dst`.
            unsafe {
                _mm256_storeu_pd(ptr.add(8 * v), _mm256_permute2f128_pd(lo, hi, 0x20));
                _mm256_storeu_pd(ptr.add(8 * v + 4), _mm256_permute2f128_pd(lo, hi, 0x31));
            }
        }
    }

    /// [`Sums::tap_sums`].
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn tap_sums(p: &Sums, taps: &[Tap], sc: &mut Scratch) {
        let (n, s_len) = (p.n, p.s_len);
        let (mut rows, mut c_re, mut c_im) = (Vec::new(), Vec::new(), Vec::new());
        for (t, tap) in taps.iter().enumerate() {
            rows.clear();
            rows.extend(tap.rays.iter().map(|&i| i * n));
            for s in p.s0..p.s0 + p.s_count {
                c_re.clear();
                c_re.extend(tap.rays.iter().map(|&i| sc.drift_re[i * s_len + s]));
                c_im.clear();
                c_im.extend(tap.rays.iter().map(|&i| sc.drift_im[i * s_len + s]));
                let base = (t * p.s_count + s - p.s0) * n;
                let mut e0 = 0;
                in_blocks!(e0 < n, L => {
                    let (re, im) =
                        weighted_sum::<L>(&sc.spatial_re, &sc.spatial_im, &rows, &c_re, &c_im, e0);
                    let at = base + e0;
                    store_split(&mut sc.tap_re[at..], &mut sc.tap_im[at..], re, im);
                });
                for e in e0..n {
                    let (mut ar, mut ai) = (0.0, 0.0);
                    for ((&row, &dr), &di) in rows.iter().zip(&c_re).zip(&c_im) {
                        let (vr, vi) = (sc.spatial_re[row + e], sc.spatial_im[row + e]);
                        ar += vr * dr - vi * di;
                        ai += vr * di + vi * dr;
                    }
                    sc.tap_re[base + e] = ar;
                    sc.tap_im[base + e] = ai;
                }
            }
        }
    }

    /// [`Sums::subcarrier_sums`]: blocks of 16 entries, every subcarrier per block (the block's tap
    /// sums and all delay phasors stay in L1).
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn subcarrier_sums(p: &Sums, taps: usize, sc: &Scratch, out: &mut [C64]) {
        let j_len = p.s_count * p.n;
        // out[k][s0·n + j]: the pass's entries of subcarrier k.
        let (k_stride, at) = (p.s_len * p.n, p.s0 * p.n);
        let rows: Vec<usize> = (0..taps).map(|t| t * j_len).collect();
        let scale = _mm256_set1_pd(p.scale);
        let delays = |k: usize| {
            (
                &sc.delay_re[k * taps..(k + 1) * taps],
                &sc.delay_im[k * taps..(k + 1) * taps],
            )
        };
        let mut j0 = 0;
        in_blocks!(j0 < j_len, L => {
            for k in 0..p.k_len {
                let (c_re, c_im) = delays(k);
                let (re, im) = weighted_sum::<L>(&sc.tap_re, &sc.tap_im, &rows, c_re, c_im, j0);
                store_complex(&mut out[k * k_stride + at + j0..], re, im, scale);
            }
        });
        for j in j0..j_len {
            for k in 0..p.k_len {
                let (c_re, c_im) = delays(k);
                let (mut ar, mut ai) = (0.0, 0.0);
                for ((&row, &pr), &pi) in rows.iter().zip(c_re).zip(c_im) {
                    let (vr, vi) = (sc.tap_re[row + j], sc.tap_im[row + j]);
                    ar += vr * pr - vi * pi;
                    ai += vr * pi + vi * pr;
                }
                out[k * k_stride + at + j] = C64::new(ar * p.scale, ai * p.scale);
            }
        }
    }
}

/// Subcarrier offsets f_k = (k − (K−1)/2)·Δf in Hz, centred on the carrier.
pub fn subcarrier_offsets_hz(num_subcarriers: usize, spacing_hz: f64) -> Vec<f64> {
    let centre = (num_subcarriers as f64 - 1.0) / 2.0;
    (0..num_subcarriers)
        .map(|k| (k as f64 - centre) * spacing_hz)
        .collect()
}

/// The normal cyclic prefix as a fraction of the useful symbol (TS 38.211 §5.3.1: 144·κ·2^−μ of
/// 2048·κ·2^−μ samples, the symbols that do not start a half-subframe).
pub const NORMAL_CP_FRACTION: f64 = 144.0 / 2048.0;

/// OFDM symbol start times t_s = s·T_sym with T_sym = (1 + CP fraction)/Δf (normal CP ≈ 7 %).
pub fn symbol_times_s(num_symbols: usize, spacing_hz: f64) -> Vec<f64> {
    let t_sym = (1.0 + NORMAL_CP_FRACTION) / spacing_hz;
    (0..num_symbols).map(|s| s as f64 * t_sym).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::array::Polarization;

    fn iso(n1: usize, n2: usize) -> UpaConfig {
        UpaConfig::isotropic(n1, n2)
    }

    #[test]
    fn single_ray_is_rank_one_with_expected_power_and_delay_phase() {
        let (bs, ue) = (iso(2, 2), iso(2, 1));
        let ends = LinkEnds {
            bs_array: &bs,
            bs_orientation: Orientation::default(),
            ue_array: &ue,
            ue_orientation: Orientation::default(),
            carrier_hz: 3.5e9,
        };
        let one = C64::new(1.0, 0.0);
        let z = C64::new(0.0, 0.0);
        let ray = Ray {
            amplitude: 0.5,
            delay_s: 1e-6,
            bs_dir: Direction::new(1.2, 0.3),
            ue_dir: Direction::new(2.0, -1.0),
            polarization: [[one, z], [z, z]],
        };
        // Isotropic vertical elements with zero slant have F_θ = ±1 in the GCS.
        let f = [0.0, 15e3];
        let h = frequency_response(&[ray], &ends, &f, &[0.0], &[[0.0; 3]]);
        let power: f64 = h[..8].iter().map(|c| c.norm_sqr()).sum();
        assert!((power - 0.25 * 8.0).abs() < 1e-9);
        let expected = C64::from_polar(1.0, -2.0 * std::f64::consts::PI * 15e3 * 1e-6);
        assert!((h[8] / h[0] - expected).norm() < 1e-12);
    }

    #[test]
    fn subcarriers_are_centred() {
        let f = subcarrier_offsets_hz(4, 15e3);
        assert_eq!(f, vec![-22.5e3, -7.5e3, 7.5e3, 22.5e3]);
    }

    /// The synthesis as first written (one tap at a time, its sums in memory): the reference that
    /// the fast path must reproduce bit for bit.
    fn direct_frequency_response(
        rays: &[Ray],
        ends: &LinkEnds,
        subcarrier_offsets_hz: &[f64],
        symbol_times_s: &[f64],
        displacement_m: &[Vec3],
    ) -> Vec<C64> {
        let (rx, tx) = (ends.bs_array.ports(), ends.ue_array.ports());
        let n = rx * tx;
        let (k_len, s_len) = (subcarrier_offsets_hz.len(), symbol_times_s.len());
        let wavelength = crate::geometry::SPEED_OF_LIGHT_M_S / ends.carrier_hz;
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut out = vec![C64::new(0.0, 0.0); k_len * s_len * n];
        let mut tap_sum = vec![C64::new(0.0, 0.0); s_len * n];
        for tap in group_taps(rays) {
            tap_sum.iter_mut().for_each(|v| *v = C64::new(0.0, 0.0));
            for &i in &tap.rays {
                let ray = &rays[i];
                let spatial = ray_spatial_matrix(ray, ends);
                let r_ue = ray.ue_dir.unit_vector();
                for (s, dx) in displacement_m.iter().enumerate() {
                    let drift = C64::from_polar(1.0, two_pi * dot(r_ue, *dx) / wavelength);
                    for (acc, v) in tap_sum[s * n..(s + 1) * n].iter_mut().zip(&spatial) {
                        *acc += v * drift;
                    }
                }
            }
            for (k, f) in subcarrier_offsets_hz.iter().enumerate() {
                let phase = C64::from_polar(1.0, -two_pi * f * tap.delay_s);
                let block = &mut out[k * s_len * n..(k + 1) * s_len * n];
                for (o, v) in block.iter_mut().zip(&tap_sum) {
                    *o += v * phase;
                }
            }
        }
        out
    }

    fn bits(v: &[C64]) -> Vec<[u64; 2]> {
        v.iter().map(|c| [c.re.to_bits(), c.im.to_bits()]).collect()
    }

    fn drawn_rays(seed: u64, los: bool) -> Vec<Ray> {
        use crate::tr38901::{generate_link, ClusterOptions, LinkGeometry, Scenario};
        use rand::SeedableRng;
        let g = LinkGeometry {
            bs_position_m: [-200.0, 0.0, 25.0],
            ue_position_m: [-25.0, 25.0, 50.0],
            carrier_hz: 3.5e9,
        };
        let opts = ClusterOptions {
            force_los: Some(los),
            ..ClusterOptions::default()
        };
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
        generate_link(Scenario::UmaAv, &g, &opts, &mut rng)
            .unwrap()
            .rays
    }

    #[test]
    fn panel_responses_are_port_responses_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(17);
        let arrays = [
            UpaConfig::bs_default(),
            UpaConfig::uav_default(),
            iso(3, 2),
            UpaConfig {
                n_horizontal: 4,
                n_vertical: 2,
                spacing_horizontal_wl: 0.7,
                spacing_vertical_wl: 0.45,
                polarization: Polarization::Single,
                element: ElementPattern::Tr38901,
            },
        ];
        let orientations = [
            Orientation::default(),
            Orientation::new(0.3, -0.2, 0.1),
            Orientation::new(-2.0, std::f64::consts::FRAC_PI_2, 0.4),
            Orientation::facing([-200.0, 0.0, 25.0], [0.0, 0.0, 50.0]),
        ];
        let mut dirs = vec![
            Direction::new(0.0, 0.0),
            Direction::new(std::f64::consts::FRAC_PI_2, 0.0),
            Direction::new(std::f64::consts::PI, std::f64::consts::PI),
        ];
        for _ in 0..200 {
            dirs.push(Direction::new(
                rng.gen_range(0.0..=std::f64::consts::PI),
                rng.gen_range(-std::f64::consts::PI..=std::f64::consts::PI),
            ));
        }
        let (mut phases, mut got) = (Vec::new(), Vec::new());
        for array in &arrays {
            for o in &orientations {
                let panel = Panel::new(array, o);
                for &dir in &dirs {
                    let r = panel.responses(dir, &mut phases, &mut got);
                    assert_eq!(r, dir.unit_vector());
                    let want = array.port_responses(o, dir);
                    assert_eq!(got.len(), want.len());
                    for (a, b) in got.iter().zip(&want) {
                        assert_eq!(
                            a.f_theta.to_bits(),
                            b.f_theta.to_bits(),
                            "{array:?} {o:?} {dir:?}"
                        );
                        assert_eq!(
                            a.f_phi.to_bits(),
                            b.f_phi.to_bits(),
                            "{array:?} {o:?} {dir:?}"
                        );
                        assert_eq!(bits(&[a.array_phase]), bits(&[b.array_phase]), "{dir:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn synthesis_is_the_direct_sum_bit_for_bit() {
        let (bs_default, ue_default) = (UpaConfig::bs_default(), UpaConfig::uav_default());
        let (bs_three, ue_one) = (iso(3, 1), iso(1, 1));
        let bs_big = UpaConfig {
            n_horizontal: 4,
            n_vertical: 4,
            ..UpaConfig::bs_default()
        };
        let ends = |bs, ue| LinkEnds {
            bs_array: bs,
            bs_orientation: Orientation::facing([-200.0, 0.0, 25.0], [0.0, 0.0, 50.0]),
            ue_array: ue,
            ue_orientation: Orientation::facing([-25.0, 25.0, 50.0], [-200.0, 0.0, 25.0]),
            carrier_hz: 3.5e9,
        };
        // Rays sharing a delay that are not adjacent (one tap, in order of first appearance).
        let mut shuffled = drawn_rays(5, false);
        shuffled.swap(3, 57);
        shuffled.swap(10, 120);
        let cases: Vec<(Vec<Ray>, LinkEnds, usize, usize)> = vec![
            (drawn_rays(1, true), ends(&bs_default, &ue_default), 72, 14),
            (drawn_rays(2, false), ends(&bs_default, &ue_default), 72, 14),
            // rx·tx = 3 and 13 subcarriers: the SIMD blocks' remainders.
            (drawn_rays(3, false), ends(&bs_three, &ue_one), 13, 3),
            // rx·tx = 128, more than one block of 16.
            (drawn_rays(4, true), ends(&bs_big, &ue_default), 5, 2),
            (shuffled, ends(&bs_default, &ue_default), 7, 5),
            // Tap sums of more than TAP_SUMS_BYTES: the symbols in groups.
            (drawn_rays(6, false), ends(&bs_big, &ue_default), 3, 50),
            (Vec::new(), ends(&bs_default, &ue_default), 4, 2),
        ];
        let taps = group_taps(&cases[5].0).len();
        assert!(
            TAP_SUMS_BYTES / (taps * 128 * 16) < 50 / 2,
            "{taps} taps: one pass"
        );
        for (c, (rays, ends, k, s)) in cases.iter().enumerate() {
            let offsets = subcarrier_offsets_hz(*k, 15e3);
            let times = symbol_times_s(*s, 15e3);
            let displacement: Vec<Vec3> = times
                .iter()
                .map(|t| [0.31 - 0.2 * t, 0.1 + 0.05 * t, -0.07 + t])
                .collect();
            let want = direct_frequency_response(rays, ends, &offsets, &times, &displacement);
            let got = frequency_response(rays, ends, &offsets, &times, &displacement);
            assert_eq!(bits(&got), bits(&want), "case {c}");
            let scale = 0.0123;
            let scaled: Vec<C64> = want.iter().map(|x| x * scale).collect();
            for simd in [true, false] {
                let mut out = vec![C64::new(f64::NAN, f64::NAN); want.len()];
                frequency_response_into(
                    rays,
                    ends,
                    &offsets,
                    &times,
                    &displacement,
                    scale,
                    &mut out,
                    simd,
                );
                assert_eq!(bits(&out), bits(&scaled), "case {c}, simd {simd}");
            }
        }
    }
}
