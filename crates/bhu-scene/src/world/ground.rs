//! The ground: texture noise, the baked lit ground texture with static shadows, and the map
//! mask.

use super::{lerp3, Surface, World};
use crate::geometry::{cross, dot};

/// Map mask resolution, metres per pixel (the nuScenes devkit's default `map_resolution`).
pub const MAP_RESOLUTION_M: f64 = 0.1;
/// Ground texture resolution, metres per texel.
pub const TEXEL_M: f64 = 0.1;

/// The baked ground: RGB after lighting and static shadows, plus a shadow flag, on a square grid
/// of `TEXEL_M` texels; texel (i, j) (row i along y, column j along x) covers
/// [x0 + j·TEXEL_M, x0 + (j+1)·TEXEL_M) × [y0 + i·TEXEL_M, …).
#[derive(Debug, Clone)]
pub struct GroundTexture {
    /// x of the first column edge, metres.
    pub x0: f64,
    /// y of the first row edge, metres.
    pub y0: f64,
    /// Texels per side.
    pub size: usize,
    /// RGBA texels: A = 255 where in static shadow, 0 elsewhere.
    pub texels: Vec<[u8; 4]>,
    /// Colour of the fields beyond the texture.
    pub outside: [u8; 4],
}

impl GroundTexture {
    /// Whether the ground at (x, y) lies in a static shadow (nearest texel; false off the texture).
    pub fn in_shadow(&self, x: f64, y: f64) -> bool {
        let j = ((x - self.x0) / TEXEL_M).floor();
        let i = ((y - self.y0) / TEXEL_M).floor();
        if i < 0.0 || j < 0.0 || i >= self.size as f64 || j >= self.size as f64 {
            return false;
        }
        self.texels[i as usize * self.size + j as usize][3] > 127
    }
}

/// Hash-based value noise in [0, 1] on a lattice of `cell` metres (smoothstep interpolation).
pub fn value_noise(seed: u64, x: f64, y: f64, cell: f64) -> f32 {
    let (fx, fy) = (x / cell, y / cell);
    let (ix, iy) = (fx.floor(), fy.floor());
    let (tx, ty) = ((fx - ix) as f32, (fy - iy) as f32);
    let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
    let (ix, iy) = (ix as i64, iy as i64);
    let h = |a: i64, b: i64| lattice_hash(seed, a, b);
    let top = h(ix, iy) + (h(ix + 1, iy) - h(ix, iy)) * sx;
    let bot = h(ix, iy + 1) + (h(ix + 1, iy + 1) - h(ix, iy + 1)) * sx;
    top + (bot - top) * sy
}

/// A deterministic hash of (seed, a, b) mapped to [0, 1).
pub fn lattice_hash(seed: u64, a: i64, b: i64) -> f32 {
    let mut z = seed
        ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

impl World {
    /// Unlit albedo of the ground at (x, y) with texture noise.
    fn ground_albedo(&self, x: f64, y: f64) -> [f32; 3] {
        let p = &self.palette;
        let s = self.noise_seed;
        let fine = lattice_hash(s, (x * 10.0).floor() as i64, (y * 10.0).floor() as i64) - 0.5;
        let mid = value_noise(s ^ 1, x, y, 1.7) - 0.5;
        let coarse = value_noise(s ^ 2, x, y, 9.0) - 0.5;
        let (base, amp) = match self.surface_at(x, y) {
            Surface::Asphalt => (p.asphalt, [0.10, 0.10, 0.25]),
            Surface::Lot => (p.lot, [0.10, 0.10, 0.2]),
            Surface::MarkingWhite => (p.white, [0.06, 0.06, 0.12]),
            Surface::MarkingYellow => (p.yellow, [0.06, 0.06, 0.1]),
            Surface::Kerb => (p.kerb, [0.06, 0.05, 0.05]),
            Surface::Sidewalk => {
                // Paving slabs with dark joints every 1.5 m.
                let joint = x.rem_euclid(1.5) < 0.05 || y.rem_euclid(1.5) < 0.05;
                let c = if joint {
                    [
                        p.sidewalk[0] * 0.7,
                        p.sidewalk[1] * 0.7,
                        p.sidewalk[2] * 0.7,
                    ]
                } else {
                    p.sidewalk
                };
                (c, [0.06, 0.06, 0.08])
            }
            Surface::Grass => {
                let t = value_noise(s ^ 3, x, y, 6.0);
                (lerp3(p.grass, p.grass2, t), [0.18, 0.15, 0.2])
            }
        };
        let f = 1.0 + amp[0] * fine * 2.0 + amp[1] * mid * 2.0 + amp[2] * coarse * 2.0;
        [
            (base[0] * f).clamp(0.0, 1.0),
            (base[1] * f).clamp(0.0, 1.0),
            (base[2] * f).clamp(0.0, 1.0),
        ]
    }

    /// Static shadow polygons (convex, on the ground) of buildings, as lists of (x, y).
    fn building_shadows(&self) -> Vec<Vec<(f64, f64)>> {
        let l = self.lighting.sun_dir;
        let k = 1.0 / l[2].max(0.05);
        self.buildings
            .iter()
            .map(|b| {
                let r = &b.footprint;
                let (dx, dy) = (-l[0] * k * b.height_m, -l[1] * k * b.height_m);
                let mut pts = Vec::with_capacity(8);
                for &(x, y) in &[(r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1)] {
                    pts.push((x, y));
                    pts.push((x + dx, y + dy));
                }
                crate::geometry::convex_hull(pts)
            })
            .collect()
    }

    /// Bakes the lit ground texture with static shadows of buildings and tree crowns.
    pub(super) fn bake_ground(&self) -> GroundTexture {
        use rayon::prelude::*;
        let half = self.config.ground_half_extent_m;
        let size = (2.0 * half / TEXEL_M).round() as usize;
        let (x0, y0) = (-half, -half);
        let lit = self.lighting.shade([1.0, 1.0, 1.0], [0.0, 0.0, 1.0]);
        let shadow_polys = self.building_shadows();
        let l = self.lighting.sun_dir;
        let mut texels = vec![[0u8; 4]; size * size];
        texels
            .par_chunks_mut(size)
            .enumerate()
            .for_each(|(i, row)| {
                let y = y0 + (i as f64 + 0.5) * TEXEL_M;
                // Shadow spans of this row: from building polygons and tree crowns.
                let mut spans: Vec<(f64, f64)> = Vec::new();
                for poly in &shadow_polys {
                    if let Some(s) = polygon_row_span(poly, y) {
                        spans.push(s);
                    }
                }
                for t in &self.trees {
                    // Points p on the ground whose sun ray p + s·l passes within r of the crown centre.
                    let c = [t.position.0, t.position.1, t.crown_height_m];
                    let k = c[2] / l[2].max(0.05);
                    let (sx, sy) = (c[0] - l[0] * k, c[1] - l[1] * k);
                    let reach = t.crown_radius_m / l[2].max(0.05);
                    if (y - sy).abs() > reach {
                        continue;
                    }
                    // Solve |(c − p) × l| < r on this row numerically over the span's bound.
                    let (lo, hi) = (sx - reach, sx + reach);
                    let mut first = None;
                    let mut last = None;
                    let mut x = lo;
                    while x <= hi {
                        let d = [c[0] - x, c[1] - y, c[2]];
                        let cr = cross(d, l);
                        if dot(cr, cr) < t.crown_radius_m * t.crown_radius_m {
                            first.get_or_insert(x);
                            last = Some(x);
                        }
                        x += TEXEL_M;
                    }
                    if let (Some(a), Some(b)) = (first, last) {
                        spans.push((a, b));
                    }
                }
                for (j, texel) in row.iter_mut().enumerate() {
                    let x = x0 + (j as f64 + 0.5) * TEXEL_M;
                    let albedo = self.ground_albedo(x, y);
                    let shadowed = spans.iter().any(|&(a, b)| x >= a && x <= b);
                    let light = if shadowed { self.lighting.ambient } else { lit };
                    *texel = [
                        to_u8(albedo[0] * light[0]),
                        to_u8(albedo[1] * light[1]),
                        to_u8(albedo[2] * light[2]),
                        if shadowed { 255 } else { 0 },
                    ];
                }
            });
        let field = lerp3(self.palette.grass, self.palette.grass2, 0.5);
        let outside = [
            to_u8(field[0] * lit[0]),
            to_u8(field[1] * lit[1]),
            to_u8(field[2] * lit[2]),
            0,
        ];
        GroundTexture {
            x0,
            y0,
            size,
            texels,
            outside,
        }
    }

    /// The map mask (nuScenes `map`, category `semantic_prior`): the drivable surface (roads,
    /// intersections, parking lots) as an 8-bit grey PNG, 255 = drivable, at the devkit's default
    /// 0.1 m per pixel. It covers the world in *dataset* coordinates (world + (h, h), see
    /// [`World::dataset_offset`]), with the devkit's `MapMask` convention: pixel column c covers
    /// x ∈ [c·0.1, (c+1)·0.1) and row r covers y ∈ [2h − (r+1)·0.1, 2h − r·0.1) (row 0 is north).
    pub fn map_png(&self) -> Vec<u8> {
        use rayon::prelude::*;
        let h = self.config.half_extent_m;
        let res = MAP_RESOLUTION_M;
        let n = (2.0 * h / res).round() as usize;
        let mut mask = vec![0u8; n * n];
        mask.par_chunks_mut(n).enumerate().for_each(|(r, row)| {
            let y = h - (r as f64 + 0.5) * res;
            for (c, px) in row.iter_mut().enumerate() {
                let x = -h + (c as f64 + 0.5) * res;
                let surface = self.surface_at(x, y);
                let lot = self.lots.iter().any(|l| l.area.contains(x, y));
                let drivable = matches!(surface, Surface::Asphalt | Surface::Lot)
                    || (matches!(surface, Surface::MarkingWhite | Surface::MarkingYellow)
                        && (lot
                            || self.roads.iter().any(|road| {
                                road.local(x, y).1.abs() <= road.carriage_half_width()
                            })));
                *px = if drivable { 255 } else { 0 };
            }
        });
        let mut out = Vec::new();
        // Encoding an in-memory grey image into a Vec cannot fail.
        if let Some(img) = image::GrayImage::from_raw(n as u32, n as u32, mask) {
            let _ = img.write_to(
                &mut std::io::Cursor::new(&mut out),
                image::ImageOutputFormat::Png,
            );
        }
        out
    }
}

/// f32 in [0, 1] → u8 with rounding and clamping.
pub fn to_u8(v: f32) -> u8 {
    (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The x-interval where the horizontal line y crosses a convex polygon, if any.
pub fn polygon_row_span(poly: &[(f64, f64)], y: f64) -> Option<(f64, f64)> {
    crate::geometry::convex_chord(poly, y, 0.0, 1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_and_span() {
        let hull = crate::geometry::convex_hull(vec![
            (0.0, 0.0),
            (2.0, 0.0),
            (1.0, 1.0),
            (2.0, 2.0),
            (0.0, 2.0),
            (1.0, 0.5),
        ]);
        assert_eq!(hull.len(), 4);
        let (a, b) = polygon_row_span(&hull, 1.0).unwrap();
        assert!((a - 0.0).abs() < 1e-12 && (b - 2.0).abs() < 1e-12);
        assert!(polygon_row_span(&hull, 3.0).is_none());
    }
}
