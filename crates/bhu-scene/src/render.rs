//! The renderer: a deterministic, multi-threaded z-buffer rasteriser for the UAV cameras.
//!
//! Per view:
//! 1. **Ground**: every pixel's ray p(t) = C + t·d (d = R·K⁻¹·(u, v, 1)ᵀ, camera z-depth t) meets the
//!    plane z = 0 at t = −C_z / d_z; the lit ground texture (static shadows baked in) is sampled
//!    bilinearly from the mip level whose texel matches the pixel footprint on the ground,
//!    ρ = t / (f_x·√|d_z|) for d = R·(x, y, 1) (the geometric mean of the pixel's extent across the
//!    ray, t / (f_x·√|d|), and along it on the ground, stretched by |d| / |d_z|).
//! 2. **Vehicle shadows**: each vehicle's shadow (convex hull of its box corners projected along
//!    the sun direction onto z = 0) is drawn as a ground decal that darkens ground pixels not
//!    already in shadow by ambient / (ambient + sun·cos θ).
//! 3. **Triangles** (buildings, windows, trees, vehicles): back faces culled, clipped against the
//!    near plane z = `NEAR_M`, rasterised with exact edge-function spans at pixel centres; the depth
//!    test keeps the largest 1/z (1/z is affine in screen space), ties keep the earlier triangle.
//! 4. Exposure and sensor noise: v ← clamp(g·v + n), n from a per-pixel hash of the seed.
//!
//! Rows are split into bands rendered in parallel; each pixel belongs to one band and sees the
//! triangles in mesh order, so the image does not depend on the thread count.

use crate::geometry::{mat_vec, transpose, Intrinsics, Pose, Vec3};
use crate::mesh::{Mesh, ObjectKind};
use crate::model::ObjectBox;
use crate::world::{lattice_hash, GroundTexture, Lighting, World, TEXEL_M};
use rayon::prelude::*;

/// Near clipping plane, metres.
pub const NEAR_M: f64 = 0.3;
/// Rows per parallel band.
const BAND_ROWS: usize = 16;

/// A camera: intrinsics, image size and camera → world pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Pinhole intrinsics.
    pub intrinsics: Intrinsics,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Camera → world.
    pub camera_to_world: Pose,
}

/// A rendered view.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOutput {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB, row-major `[height, width, 3]`.
    pub rgb: Vec<u8>,
    /// 1 / camera z-depth per pixel (0 for the sky), `[height, width]`.
    pub inv_depth: Vec<f32>,
    /// Object id per pixel (see [`ObjectKind::id`]), `[height, width]`.
    pub ids: Vec<u32>,
}

/// Photometric settings of one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Photometry {
    /// Exposure gain g.
    pub exposure: f32,
    /// Noise amplitude (uniform ±a grey levels).
    pub noise: f32,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for Photometry {
    fn default() -> Self {
        Photometry {
            exposure: 1.0,
            noise: 0.0,
            seed: 0,
        }
    }
}

/// Ground texture with its mip pyramid (each level halves the resolution by 2×2 averaging).
pub struct GroundMips {
    levels: Vec<GroundTexture>,
}

impl GroundMips {
    /// Builds the pyramid down to 64 texels per side.
    pub fn new(base: &GroundTexture) -> GroundMips {
        let mut levels = vec![base.clone()];
        while levels.last().map(|l| l.size / 2 >= 64).unwrap_or(false) {
            let prev = levels.last().cloned().unwrap_or_else(|| base.clone());
            let size = prev.size / 2;
            let mut texels = vec![[0u8; 4]; size * size];
            texels
                .par_chunks_mut(size)
                .enumerate()
                .for_each(|(i, row)| {
                    for (j, t) in row.iter_mut().enumerate() {
                        let mut acc = [0u32; 4];
                        for (di, dj) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                            let s = prev.texels[(2 * i + di) * prev.size + 2 * j + dj];
                            for k in 0..4 {
                                acc[k] += s[k] as u32;
                            }
                        }
                        *t = acc.map(|a| ((a + 2) / 4) as u8);
                    }
                });
            levels.push(GroundTexture {
                x0: prev.x0,
                y0: prev.y0,
                size,
                texels,
                outside: prev.outside,
            });
        }
        GroundMips { levels }
    }

    /// Bilinear sample at (x, y) from the level whose texel is closest to `footprint_m`.
    /// Returns RGB and whether the nearest texel is in static shadow.
    #[inline]
    fn sample(&self, x: f64, y: f64, footprint_m: f64) -> ([f32; 3], bool) {
        let level = if footprint_m > TEXEL_M {
            ((footprint_m / TEXEL_M).log2().round() as usize).min(self.levels.len() - 1)
        } else {
            0
        };
        let tex = &self.levels[level];
        let texel = TEXEL_M * (1 << level) as f64;
        let u = (x - tex.x0) / texel - 0.5;
        let v = (y - tex.y0) / texel - 0.5;
        let n = tex.size as f64;
        if !(u >= 0.0 && v >= 0.0 && u < n - 1.0 && v < n - 1.0) {
            let o = tex.outside;
            return ([o[0] as f32, o[1] as f32, o[2] as f32], false);
        }
        let (i, j) = (v as usize, u as usize);
        let (fv, fu) = ((v - i as f64) as f32, (u - j as f64) as f32);
        let s = tex.size;
        let t00 = tex.texels[i * s + j];
        let t01 = tex.texels[i * s + j + 1];
        let t10 = tex.texels[(i + 1) * s + j];
        let t11 = tex.texels[(i + 1) * s + j + 1];
        let mut out = [0.0f32; 3];
        for k in 0..3 {
            let top = t00[k] as f32 + (t01[k] as f32 - t00[k] as f32) * fu;
            let bot = t10[k] as f32 + (t11[k] as f32 - t10[k] as f32) * fu;
            out[k] = top + (bot - top) * fv;
        }
        let nearest = match (fv >= 0.5, fu >= 0.5) {
            (false, false) => t00,
            (false, true) => t01,
            (true, false) => t10,
            (true, true) => t11,
        };
        (out, nearest[3] > 127)
    }
}

/// A triangle in screen space, ready to rasterise.
#[derive(Debug, Clone, Copy)]
struct ScreenTri {
    // Edge functions E_k(x, y) = a_k·x + b_k·y + c_k ≥ 0 inside.
    a: [f64; 3],
    b: [f64; 3],
    c: [f64; 3],
    // 1/z plane: iz = pa·x + pb·y + pc.
    pa: f64,
    pb: f64,
    pc: f64,
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
    color: [u8; 3],
    id: u32,
}

fn setup_polygon(
    pts: &[(f64, f64, f64)],
    color: [u8; 3],
    id: u32,
    w: usize,
    h: usize,
    out: &mut Vec<ScreenTri>,
) {
    // pts: (u, v, 1/z) after projection; fan triangulation.
    for k in 1..pts.len().saturating_sub(1) {
        let v = [pts[0], pts[k], pts[k + 1]];
        let area = (v[1].0 - v[0].0) * (v[2].1 - v[0].1) - (v[1].1 - v[0].1) * (v[2].0 - v[0].0);
        if !area.is_finite() || area.abs() < 1e-9 {
            continue;
        }
        let sgn = area.signum();
        let mut a = [0.0; 3];
        let mut b = [0.0; 3];
        let mut c = [0.0; 3];
        for e in 0..3 {
            let (p, q) = (v[e], v[(e + 1) % 3]);
            // E(x, y) = (q.x − p.x)(y − p.y) − (q.y − p.y)(x − p.x), sign-normalised.
            a[e] = -(q.1 - p.1) * sgn;
            b[e] = (q.0 - p.0) * sgn;
            c[e] = ((q.1 - p.1) * p.0 - (q.0 - p.0) * p.1) * sgn;
        }
        // 1/z plane through the three vertices.
        let (dx1, dy1, dz1) = (v[1].0 - v[0].0, v[1].1 - v[0].1, v[1].2 - v[0].2);
        let (dx2, dy2, dz2) = (v[2].0 - v[0].0, v[2].1 - v[0].1, v[2].2 - v[0].2);
        let det = dx1 * dy2 - dx2 * dy1;
        let pa = (dz1 * dy2 - dz2 * dy1) / det;
        let pb = (dx1 * dz2 - dx2 * dz1) / det;
        let pc = v[0].2 - pa * v[0].0 - pb * v[0].1;
        let (lo, hi) = v.iter().fold(
            (
                (f64::INFINITY, f64::INFINITY),
                (f64::NEG_INFINITY, f64::NEG_INFINITY),
            ),
            |(lo, hi), p| {
                (
                    (lo.0.min(p.0), lo.1.min(p.1)),
                    (hi.0.max(p.0), hi.1.max(p.1)),
                )
            },
        );
        let (minx, maxx) = (lo.0.ceil().max(0.0), hi.0.floor().min(w as f64 - 1.0));
        let (miny, maxy) = (lo.1.ceil().max(0.0), hi.1.floor().min(h as f64 - 1.0));
        if minx > maxx || miny > maxy {
            continue;
        }
        out.push(ScreenTri {
            a,
            b,
            c,
            pa,
            pb,
            pc,
            x0: minx as usize,
            x1: maxx as usize,
            y0: miny as usize,
            y1: maxy as usize,
            color,
            id,
        });
    }
}

/// Clips a camera-space polygon against z ≥ NEAR_M (Sutherland–Hodgman).
fn clip_near(poly: &[Vec3]) -> Vec<Vec3> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    for i in 0..poly.len() {
        let (p, q) = (poly[i], poly[(i + 1) % poly.len()]);
        let (pin, qin) = (p[2] >= NEAR_M, q[2] >= NEAR_M);
        if pin {
            out.push(p);
        }
        if pin != qin {
            let t = (NEAR_M - p[2]) / (q[2] - p[2]);
            out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), NEAR_M]);
        }
    }
    out
}

/// Per-view transform helpers.
struct View {
    k: Intrinsics,
    r_wc: [[f64; 3]; 3],
    r_cw: [[f64; 3]; 3],
    c: Vec3,
    w: usize,
    h: usize,
}

impl View {
    fn new(camera: &Camera) -> View {
        let r_cw = camera.camera_to_world.matrix();
        View {
            k: camera.intrinsics,
            r_wc: transpose(&r_cw),
            r_cw,
            c: camera.camera_to_world.translation,
            w: camera.width as usize,
            h: camera.height as usize,
        }
    }

    fn to_camera(&self, p: Vec3) -> Vec3 {
        mat_vec(
            &self.r_wc,
            [p[0] - self.c[0], p[1] - self.c[1], p[2] - self.c[2]],
        )
    }

    fn project_polygon(&self, cam_pts: &[Vec3]) -> Vec<(f64, f64, f64)> {
        clip_near(cam_pts)
            .iter()
            .map(|p| {
                (
                    self.k.fx * p[0] / p[2] + self.k.cx,
                    self.k.fy * p[1] / p[2] + self.k.cy,
                    1.0 / p[2],
                )
            })
            .collect()
    }

    fn screen_tris(&self, mesh: &Mesh) -> Vec<ScreenTri> {
        let chunks: Vec<Vec<ScreenTri>> = mesh
            .tris
            .par_chunks(512)
            .map(|chunk| {
                let mut out = Vec::with_capacity(chunk.len());
                for t in chunk {
                    let p0 = [t.p[0][0] as f64, t.p[0][1] as f64, t.p[0][2] as f64];
                    let n = [t.n[0] as f64, t.n[1] as f64, t.n[2] as f64];
                    let to_cam = [self.c[0] - p0[0], self.c[1] - p0[1], self.c[2] - p0[2]];
                    if n[0] * to_cam[0] + n[1] * to_cam[1] + n[2] * to_cam[2] <= 0.0 {
                        continue;
                    }
                    let cam: Vec<Vec3> =
                        t.p.iter()
                            .map(|p| self.to_camera([p[0] as f64, p[1] as f64, p[2] as f64]))
                            .collect();
                    if cam.iter().all(|p| p[2] < NEAR_M) {
                        continue;
                    }
                    let proj = self.project_polygon(&cam);
                    let color = t.color.map(crate::world::to_u8);
                    setup_polygon(&proj, color, t.id, self.w, self.h, &mut out);
                }
                out
            })
            .collect();
        chunks.concat()
    }
}

/// Ground shadow polygon of a box (convex hull of its 8 corners projected along the sun).
pub fn box_shadow(b: &ObjectBox, light: &Lighting) -> Vec<(f64, f64)> {
    let l = light.sun_dir;
    let k = 1.0 / l[2].max(0.05);
    let (cs, sn) = (b.yaw.cos(), b.yaw.sin());
    let [w, len, h] = b.size;
    let mut pts = Vec::with_capacity(8);
    for (fx, fy) in [(0.5, 0.5), (0.5, -0.5), (-0.5, -0.5), (-0.5, 0.5)] {
        let (x, y) = (
            b.center[0] + cs * fx * len - sn * fy * w,
            b.center[1] + sn * fx * len + cs * fy * w,
        );
        pts.push((x, y));
        // Vehicles are not solid to the roof line; 85 % of the box height casts the shadow.
        let z = 0.85 * h;
        pts.push((x - l[0] * k * z, y - l[1] * k * z));
    }
    crate::geometry::convex_hull(pts)
}

/// Renders one view of `world` with its static mesh, the dynamic mesh (vehicles) and their ground
/// shadow polygons.
pub fn render(
    world: &World,
    mips: &GroundMips,
    static_mesh: &Mesh,
    dynamic_mesh: &Mesh,
    shadows: &[Vec<(f64, f64)>],
    camera: &Camera,
    photometry: Photometry,
) -> RenderOutput {
    let view = View::new(camera);
    let (w, h) = (view.w, view.h);
    let mut tris = view.screen_tris(static_mesh);
    tris.extend(view.screen_tris(dynamic_mesh));
    // Shadow polygons in screen space (their ground points projected; convex stays convex).
    let shadow_polys: Vec<Vec<(f64, f64)>> = shadows
        .iter()
        .filter_map(|poly| {
            let cam: Vec<Vec3> = poly
                .iter()
                .map(|&(x, y)| view.to_camera([x, y, 0.0]))
                .collect();
            let p = view.project_polygon(&cam);
            (p.len() >= 3).then(|| p.iter().map(|q| (q.0, q.1)).collect())
        })
        .collect();
    let shadow_factor = world.lighting.ground_shadow_factor();
    let sky_top = [150.0f32, 180.0, 215.0];

    let mut rgb = vec![0u8; w * h * 3];
    let mut inv_depth = vec![0f32; w * h];
    let mut ids = vec![0u32; w * h];
    let k = view.k;
    let col = |j: usize| [view.r_cw[0][j], view.r_cw[1][j], view.r_cw[2][j]];
    let (cx_axis, cy_axis, cz_axis) = (col(0), col(1), col(2));
    let ground_id = ObjectKind::Ground.id();

    rgb.par_chunks_mut(w * 3 * BAND_ROWS)
        .zip(inv_depth.par_chunks_mut(w * BAND_ROWS))
        .zip(ids.par_chunks_mut(w * BAND_ROWS))
        .enumerate()
        .for_each(|(band, ((rgb, depth), ids))| {
            let r0 = band * BAND_ROWS;
            let rows = depth.len() / w;
            let mut flags = vec![0u8; rows * w];
            // 1. Ground and sky.
            for lr in 0..rows {
                let r = (r0 + lr) as f64;
                let vy = (r - k.cy) / k.fy;
                let base = [
                    cz_axis[0] + cy_axis[0] * vy - cx_axis[0] * k.cx / k.fx,
                    cz_axis[1] + cy_axis[1] * vy - cx_axis[1] * k.cx / k.fx,
                    cz_axis[2] + cy_axis[2] * vy - cx_axis[2] * k.cx / k.fx,
                ];
                let step = [cx_axis[0] / k.fx, cx_axis[1] / k.fx, cx_axis[2] / k.fx];
                for c in 0..w {
                    let cf = c as f64;
                    let d = [
                        base[0] + step[0] * cf,
                        base[1] + step[1] * cf,
                        base[2] + step[2] * cf,
                    ];
                    let px = lr * w + c;
                    if d[2] < -1e-9 && view.c[2] > 0.0 {
                        let t = -view.c[2] / d[2];
                        let (x, y) = (view.c[0] + t * d[0], view.c[1] + t * d[1]);
                        let footprint = t / (k.fx * (-d[2]).sqrt());
                        let (color, shadowed) = mips.sample(x, y, footprint);
                        rgb[px * 3] = color[0] as u8;
                        rgb[px * 3 + 1] = color[1] as u8;
                        rgb[px * 3 + 2] = color[2] as u8;
                        depth[px] = (1.0 / t) as f32;
                        ids[px] = ground_id;
                        flags[px] = shadowed as u8;
                    } else {
                        let g = (1.0 - (d[2] / (d[0].hypot(d[1]) + 1e-9)).clamp(0.0, 1.0)) as f32;
                        for ch in 0..3 {
                            rgb[px * 3 + ch] = (sky_top[ch] + (235.0 - sky_top[ch]) * g) as u8;
                        }
                    }
                }
            }
            // 2. Vehicle shadows on the ground.
            for poly in &shadow_polys {
                let n = poly.len();
                for lr in 0..rows {
                    let y = (r0 + lr) as f64;
                    let mut lo = f64::INFINITY;
                    let mut hi = f64::NEG_INFINITY;
                    for i in 0..n {
                        let (a, b) = (poly[i], poly[(i + 1) % n]);
                        if (a.1 <= y && b.1 > y) || (b.1 <= y && a.1 > y) {
                            let x = a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0);
                            lo = lo.min(x);
                            hi = hi.max(x);
                        }
                    }
                    if lo > hi {
                        continue;
                    }
                    let c0 = lo.ceil().max(0.0) as usize;
                    let c1 = hi.floor().min(w as f64 - 1.0);
                    if c1 < 0.0 {
                        continue;
                    }
                    for c in c0..=(c1 as usize) {
                        let px = lr * w + c;
                        if ids[px] == ground_id && flags[px] == 0 {
                            flags[px] = 2;
                            for ch in 0..3 {
                                rgb[px * 3 + ch] =
                                    (rgb[px * 3 + ch] as f32 * shadow_factor[ch] + 0.5) as u8;
                            }
                        }
                    }
                }
            }
            // 3. Triangles.
            let r1 = r0 + rows - 1;
            for t in &tris {
                if t.y1 < r0 || t.y0 > r1 {
                    continue;
                }
                for r in t.y0.max(r0)..=t.y1.min(r1) {
                    let y = r as f64;
                    let mut lo = t.x0 as f64;
                    let mut hi = t.x1 as f64;
                    let mut empty = false;
                    for e in 0..3 {
                        let rest = t.b[e] * y + t.c[e];
                        if t.a[e] > 0.0 {
                            lo = lo.max(-rest / t.a[e]);
                        } else if t.a[e] < 0.0 {
                            hi = hi.min(-rest / t.a[e]);
                        } else if rest < 0.0 {
                            empty = true;
                        }
                    }
                    if empty || lo > hi {
                        continue;
                    }
                    let (c0, c1) = (lo.ceil() as usize, hi.floor() as usize);
                    let lr = r - r0;
                    let iz_row = t.pb * y + t.pc;
                    for c in c0..=c1.min(w - 1) {
                        let iz = (t.pa * c as f64 + iz_row) as f32;
                        let px = lr * w + c;
                        if iz > depth[px] {
                            depth[px] = iz;
                            ids[px] = t.id;
                            rgb[px * 3..px * 3 + 3].copy_from_slice(&t.color);
                        }
                    }
                }
            }
            // 4. Exposure and noise.
            if photometry.exposure != 1.0 || photometry.noise > 0.0 {
                for (i, v) in rgb.iter_mut().enumerate() {
                    let n = if photometry.noise > 0.0 {
                        (lattice_hash(photometry.seed, (r0 * w * 3 + i) as i64, 0x5EED) - 0.5)
                            * 2.0
                            * photometry.noise
                    } else {
                        0.0
                    };
                    *v = (*v as f32 * photometry.exposure + n + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        });
    RenderOutput {
        width: w,
        height: h,
        rgb,
        inv_depth,
        ids,
    }
}

/// Visible fraction of each box in one view: points on a 6×6 grid on each box face that faces the
/// camera (bottom excluded) count as visible when they project into the image and are not behind
/// the rendered surface by more than 0.3 m.
pub fn box_visibility(view_out: &RenderOutput, camera: &Camera, boxes: &[ObjectBox]) -> Vec<f64> {
    let view = View::new(camera);
    let (w, h) = (view_out.width, view_out.height);
    boxes
        .iter()
        .map(|b| {
            let (cs, sn) = (b.yaw.cos(), b.yaw.sin());
            let [bw, bl, bh] = b.size;
            let axes = [[cs, sn, 0.0], [-sn, cs, 0.0], [0.0, 0.0, 1.0]];
            let half = [bl / 2.0, bw / 2.0, bh / 2.0];
            let (mut seen, mut total) = (0usize, 0usize);
            for (axis, sign) in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)] {
                let n = [
                    axes[axis][0] * sign,
                    axes[axis][1] * sign,
                    axes[axis][2] * sign,
                ];
                let fc = [
                    b.center[0] + n[0] * half[axis],
                    b.center[1] + n[1] * half[axis],
                    b.center[2] + n[2] * half[axis],
                ];
                let to_cam = [view.c[0] - fc[0], view.c[1] - fc[1], view.c[2] - fc[2]];
                if n[0] * to_cam[0] + n[1] * to_cam[1] + n[2] * to_cam[2] <= 0.0 {
                    continue;
                }
                let (u_ax, v_ax) = match axis {
                    0 => (1, 2),
                    1 => (0, 2),
                    _ => (0, 1),
                };
                for i in 0..6 {
                    for j in 0..6 {
                        let (su, sv) = (
                            (i as f64 + 0.5) / 6.0 * 2.0 - 1.0,
                            (j as f64 + 0.5) / 6.0 * 2.0 - 1.0,
                        );
                        let mut p = fc;
                        for d in 0..3 {
                            p[d] +=
                                axes[u_ax][d] * su * half[u_ax] + axes[v_ax][d] * sv * half[v_ax];
                        }
                        total += 1;
                        let pc = view.to_camera(p);
                        let Some((u, v)) = view.k.project(pc) else {
                            continue;
                        };
                        let (c, r) = (u.round(), v.round());
                        if c < 0.0 || r < 0.0 || c >= w as f64 || r >= h as f64 {
                            continue;
                        }
                        let buf = view_out.inv_depth[r as usize * w + c as usize] as f64;
                        if buf <= 0.0 || pc[2] <= 1.0 / buf + 0.3 {
                            seen += 1;
                        }
                    }
                }
            }
            if total == 0 {
                0.0
            } else {
                seen as f64 / total as f64
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldConfig;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A view without vehicle shadows and with neutral photometry.
    fn plain(
        world: &World,
        mips: &GroundMips,
        static_mesh: &Mesh,
        dynamic: &Mesh,
        cam: &Camera,
    ) -> RenderOutput {
        render(
            world,
            mips,
            static_mesh,
            dynamic,
            &[],
            cam,
            Photometry::default(),
        )
    }

    fn top_down(width: u32, height: u32, altitude: f64) -> Camera {
        // Looking straight down: camera z = −world z, camera x = world x, camera y = −world y.
        let r = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        Camera {
            intrinsics: Intrinsics::from_hfov(width, height, 60.0),
            width,
            height,
            camera_to_world: Pose::from_matrix(&r, [0.0, 0.0, altitude]),
        }
    }

    #[test]
    fn ground_depth_is_exact_and_a_box_occludes() {
        let world = World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(1));
        let mips = GroundMips::new(&world.ground);
        let cam = top_down(64, 48, 50.0);
        let empty = Mesh::default();
        let out = plain(&world, &mips, &empty, &empty, &cam);
        // Every pixel sees the ground at camera depth 50 m (looking straight down).
        assert!(out.inv_depth.iter().all(|&d| (d - 0.02).abs() < 1e-6));
        assert!(out.ids.iter().all(|&i| i == ObjectKind::Ground.id()));
        // A 10 m tall box under the camera covers the centre pixel at depth 40 m.
        let mut m = Mesh::default();
        m.push_box(
            [0.0, 0.0, 5.0],
            [3.0, 3.0, 5.0],
            0.0,
            [[0.5; 3]; 5],
            &world.lighting,
            ObjectKind::Vehicle(7),
        );
        let out = plain(&world, &mips, &empty, &m, &cam);
        let centre = 24 * 64 + 32;
        assert_eq!(out.ids[centre], ObjectKind::Vehicle(7).id());
        assert!((out.inv_depth[centre] - 1.0 / 40.0).abs() < 1e-6);
        // The box's top (6 m wide at 40 m depth) spans 6/40·f pixels.
        let f = cam.intrinsics.fx;
        let covered = out
            .ids
            .iter()
            .filter(|&&i| i == ObjectKind::Vehicle(7).id())
            .count() as f64;
        let expected = (6.0 / 40.0 * f).powi(2);
        assert!(
            (covered - expected).abs() / expected < 0.15,
            "{covered} vs {expected}"
        );
    }

    #[test]
    fn render_does_not_depend_on_thread_count() {
        let world = World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(2));
        let mips = GroundMips::new(&world.ground);
        let mesh = world.static_mesh();
        let cam = Camera {
            intrinsics: Intrinsics::from_hfov(160, 90, 90.0),
            width: 160,
            height: 90,
            camera_to_world: Pose::from_matrix(&crate::uav::camera_to_body(0.8), [30.0, 0.0, 50.0])
                .compose(&Pose::from_yaw([0.0; 3], 0.0)),
        };
        let photo = Photometry {
            exposure: 1.05,
            noise: 2.0,
            seed: 9,
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let a = one.install(|| render(&world, &mips, &mesh, &Mesh::default(), &[], &cam, photo));
        let b = render(&world, &mips, &mesh, &Mesh::default(), &[], &cam, photo);
        assert_eq!(a, b);
    }

    #[test]
    fn visibility_of_an_occluded_box() {
        let world = World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(3));
        let mips = GroundMips::new(&world.ground);
        let cam = top_down(128, 96, 50.0);
        let b = ObjectBox {
            instance: 0,
            class: crate::model::VehicleClass::Car,
            center: [0.0, 0.0, 0.75],
            size: [2.0, 4.0, 1.5],
            yaw: 0.3,
            state: crate::model::VehicleState::Parked,
            visibility: 0.0,
        };
        let empty = Mesh::default();
        let out = plain(&world, &mips, &empty, &empty, &cam);
        assert_eq!(
            box_visibility(&out, &cam, std::slice::from_ref(&b)),
            vec![1.0]
        );
        // A roof 10 m up over the box hides it completely.
        let mut roof = Mesh::default();
        roof.push_box(
            [0.0, 0.0, 10.0],
            [6.0, 6.0, 0.5],
            0.0,
            [[0.5; 3]; 5],
            &world.lighting,
            ObjectKind::Building,
        );
        let out = plain(&world, &mips, &roof, &empty, &cam);
        assert_eq!(box_visibility(&out, &cam, &[b]), vec![0.0]);
    }
}
