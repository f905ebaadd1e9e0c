//! Flat-shaded triangle meshes: buildings, trees and vehicles, lit once when built.
//!
//! Every triangle carries its outward unit normal (for back-face culling), its lit colour and the
//! id of the object it belongs to (see [`ObjectKind::id`]).

use crate::geometry::{cross, normalize, sub, Vec3};
use crate::model::VehicleClass;
use crate::world::{lattice_hash, Lighting, Rect};

/// What a pixel shows; its id is stored in the renderer's id buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    /// No surface (id 0).
    Sky,
    /// The ground plane (id 1).
    Ground,
    /// A building (id 2).
    Building,
    /// A tree (id 3).
    Tree,
    /// A vehicle with its scene instance index (id 16 + instance).
    Vehicle(u32),
}

/// First id used for vehicles.
pub const VEHICLE_ID_BASE: u32 = 16;

impl ObjectKind {
    /// The id-buffer value.
    pub fn id(self) -> u32 {
        match self {
            ObjectKind::Sky => 0,
            ObjectKind::Ground => 1,
            ObjectKind::Building => 2,
            ObjectKind::Tree => 3,
            ObjectKind::Vehicle(i) => VEHICLE_ID_BASE + i,
        }
    }
}

/// One triangle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tri {
    /// Vertices in the world frame, metres.
    pub p: [[f32; 3]; 3],
    /// Outward unit normal.
    pub n: [f32; 3],
    /// Lit colour, linear [0, 1].
    pub color: [f32; 3],
    /// Object id.
    pub id: u32,
}

/// A list of triangles.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Triangles, drawn in this order (ties in depth keep the earlier one).
    pub tris: Vec<Tri>,
}

fn f32x3(v: Vec3) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

impl Mesh {
    /// Appends another mesh.
    pub fn extend(&mut self, other: &Mesh) {
        self.tris.extend_from_slice(&other.tris);
    }

    /// A planar quad a-b-c-d (counter-clockwise seen from outside, outward normal `n`).
    pub fn push_quad(&mut self, q: [Vec3; 4], n: Vec3, color: [f32; 3], id: u32) {
        let n = f32x3(n);
        let p = q.map(f32x3);
        self.tris.push(Tri {
            p: [p[0], p[1], p[2]],
            n,
            color,
            id,
        });
        self.tris.push(Tri {
            p: [p[0], p[2], p[3]],
            n,
            color,
            id,
        });
    }

    /// A box with centre `c`, half sizes `half` (local x, y, z) and heading `yaw` about +z; faces
    /// +x, −x, +y, −y (local) and top get `albedo[0..5]`; no bottom face.
    pub fn push_box(
        &mut self,
        c: Vec3,
        half: Vec3,
        yaw: f64,
        albedo: [[f32; 3]; 5],
        light: &Lighting,
        kind: ObjectKind,
    ) {
        let (cs, sn) = (yaw.cos(), yaw.sin());
        let w = |lx: f64, ly: f64, lz: f64| -> Vec3 {
            let (x, y) = (lx * half[0], ly * half[1]);
            [
                c[0] + cs * x - sn * y,
                c[1] + sn * x + cs * y,
                c[2] + lz * half[2],
            ]
        };
        let rot = |n: Vec3| -> Vec3 { [cs * n[0] - sn * n[1], sn * n[0] + cs * n[1], n[2]] };
        let id = kind.id();
        let faces: [([Vec3; 4], Vec3); 5] = [
            (
                [
                    w(1., -1., -1.),
                    w(1., 1., -1.),
                    w(1., 1., 1.),
                    w(1., -1., 1.),
                ],
                [1., 0., 0.],
            ),
            (
                [
                    w(-1., 1., -1.),
                    w(-1., -1., -1.),
                    w(-1., -1., 1.),
                    w(-1., 1., 1.),
                ],
                [-1., 0., 0.],
            ),
            (
                [
                    w(1., 1., -1.),
                    w(-1., 1., -1.),
                    w(-1., 1., 1.),
                    w(1., 1., 1.),
                ],
                [0., 1., 0.],
            ),
            (
                [
                    w(-1., -1., -1.),
                    w(1., -1., -1.),
                    w(1., -1., 1.),
                    w(-1., -1., 1.),
                ],
                [0., -1., 0.],
            ),
            (
                [
                    w(-1., -1., 1.),
                    w(1., -1., 1.),
                    w(1., 1., 1.),
                    w(-1., 1., 1.),
                ],
                [0., 0., 1.],
            ),
        ];
        for (k, (q, n)) in faces.into_iter().enumerate() {
            let n = rot(n);
            self.push_quad(q, n, light.shade(albedo[k], n), id);
        }
    }

    /// A row of windows on wall `wall` (0: +x, 1: −x, 2: +y, 3: −y) of a building footprint,
    /// between heights z0 and z1, 5 cm proud of the wall.
    pub fn push_window_row(
        &mut self,
        r: &Rect,
        wall: usize,
        z0: f64,
        z1: f64,
        albedo: [f32; 3],
        light: &Lighting,
    ) {
        let eps = 0.05;
        let (len, n): (f64, Vec3) = match wall {
            0 => (r.y1 - r.y0, [1., 0., 0.]),
            1 => (r.y1 - r.y0, [-1., 0., 0.]),
            2 => (r.x1 - r.x0, [0., 1., 0.]),
            _ => (r.x1 - r.x0, [0., -1., 0.]),
        };
        let count = ((len - 1.0) / 3.0).floor().max(0.0) as usize;
        let color = light.shade(albedo, n);
        let id = ObjectKind::Building.id();
        let margin = (len - count as f64 * 3.0) / 2.0;
        for k in 0..count {
            let a = margin + k as f64 * 3.0 + 0.7;
            let b = a + 1.6;
            let q = match wall {
                0 => [
                    [r.x1 + eps, r.y0 + a, z0],
                    [r.x1 + eps, r.y0 + b, z0],
                    [r.x1 + eps, r.y0 + b, z1],
                    [r.x1 + eps, r.y0 + a, z1],
                ],
                1 => [
                    [r.x0 - eps, r.y0 + b, z0],
                    [r.x0 - eps, r.y0 + a, z0],
                    [r.x0 - eps, r.y0 + a, z1],
                    [r.x0 - eps, r.y0 + b, z1],
                ],
                2 => [
                    [r.x0 + b, r.y1 + eps, z0],
                    [r.x0 + a, r.y1 + eps, z0],
                    [r.x0 + a, r.y1 + eps, z1],
                    [r.x0 + b, r.y1 + eps, z1],
                ],
                _ => [
                    [r.x0 + a, r.y0 - eps, z0],
                    [r.x0 + b, r.y0 - eps, z0],
                    [r.x0 + b, r.y0 - eps, z1],
                    [r.x0 + a, r.y0 - eps, z1],
                ],
            };
            self.push_quad(q, n, color, id);
        }
    }

    /// A tree crown: an icosahedron subdivided once (80 faces) with deterministic radial jitter
    /// and per-face colour variation.
    pub fn push_crown(&mut self, c: Vec3, radius: f64, leaves: [f32; 3], light: &Lighting) {
        let seed = ((c[0] * 1000.0) as i64).wrapping_mul(31) ^ (c[1] * 1000.0) as i64;
        let (verts, faces) = icosphere();
        let verts: Vec<Vec3> = verts
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let j = 0.85 + 0.3 * lattice_hash(seed as u64, i as i64, 1) as f64;
                [
                    c[0] + v[0] * radius * j,
                    c[1] + v[1] * radius * j,
                    c[2] + v[2] * radius * j * 0.85,
                ]
            })
            .collect();
        let id = ObjectKind::Tree.id();
        for (k, f) in faces.iter().enumerate() {
            let (a, b, d) = (verts[f[0]], verts[f[1]], verts[f[2]]);
            let n = normalize(cross(sub(b, a), sub(d, a)));
            let v = 0.8 + 0.4 * lattice_hash(seed as u64, k as i64, 2);
            let albedo = [leaves[0] * v, leaves[1] * v, leaves[2] * v];
            self.tris.push(Tri {
                p: [f32x3(a), f32x3(b), f32x3(d)],
                n: f32x3(n),
                color: light.shade(albedo, n),
                id,
            });
        }
    }

    /// A vehicle of `class` with footprint `length` × `width` and height `height`, centred at
    /// (x, y) on the ground, heading `yaw`, body albedo `paint`.
    #[allow(clippy::too_many_arguments)]
    pub fn push_vehicle(
        &mut self,
        class: VehicleClass,
        xy: (f64, f64),
        yaw: f64,
        size_wlh: Vec3,
        paint: [f32; 3],
        instance: u32,
        light: &Lighting,
    ) {
        let [w, l, h] = size_wlh;
        let kind = ObjectKind::Vehicle(instance);
        let (cs, sn) = (yaw.cos(), yaw.sin());
        // Local (forward, left, up) → world centre.
        let at = |fx: f64, fy: f64, z: f64| -> Vec3 {
            [xy.0 + cs * fx - sn * fy, xy.1 + sn * fx + cs * fy, z]
        };
        let glass = [0.08, 0.10, 0.13];
        let dark = [0.05, 0.05, 0.05];
        let clearance = 0.28_f64.min(h * 0.2);
        // A box `half_l` × `half_w` about local forward offset `fx`, from height z0 up to z1.
        let slab = |fx: f64, half_l: f64, half_w: f64, z0: f64, z1: f64| {
            (
                at(fx, 0.0, (z0 + z1) / 2.0),
                [half_l, half_w, (z1 - z0) / 2.0],
            )
        };
        // Wheels / underbody: a dark inset box.
        let underbody = (
            at(0.0, 0.0, clearance / 2.0 + 0.02),
            [l / 2.0 - 0.3, w / 2.0 - 0.1, clearance / 2.0],
        );
        let body = match class {
            VehicleClass::Car | VehicleClass::Van => {
                let (body_top, cabin_from, cabin_to) = if class == VehicleClass::Car {
                    (0.62 * h, -0.38, 0.18)
                } else {
                    (0.55 * h, -0.5, 0.3)
                };
                let (c0, c1) = (cabin_from * l, cabin_to * l);
                let ch = h - body_top;
                let cabin = (
                    at((c0 + c1) / 2.0, 0.0, body_top + ch / 2.0),
                    [(c1 - c0) / 2.0, w / 2.0 * 0.92, ch / 2.0],
                );
                [
                    (slab(0.0, l / 2.0, w / 2.0, clearance, body_top), [paint; 5]),
                    (cabin, [glass, glass, glass, glass, paint]),
                ]
            }
            VehicleClass::Truck => {
                let cab_len = 0.24 * l;
                let cab_h = 0.8 * h;
                let cargo = [0.85, 0.85, 0.83];
                let cargo_len = l - cab_len - 0.3;
                [
                    (
                        slab(
                            l / 2.0 - cab_len / 2.0,
                            cab_len / 2.0,
                            w / 2.0,
                            clearance,
                            cab_h,
                        ),
                        [glass, paint, paint, paint, paint],
                    ),
                    (
                        slab(
                            -l / 2.0 + cargo_len / 2.0,
                            cargo_len / 2.0,
                            w / 2.0,
                            clearance,
                            h,
                        ),
                        [cargo; 5],
                    ),
                ]
            }
            VehicleClass::Bus => {
                // Window band, slightly proud of the body.
                let (z0, z1) = (0.45 * h, 0.8 * h);
                [
                    (slab(0.0, l / 2.0, w / 2.0, clearance, h), [paint; 5]),
                    (
                        slab(0.0, l / 2.0 + 0.02, w / 2.0 + 0.02, z0, z1),
                        [glass, glass, glass, glass, paint],
                    ),
                ]
            }
            VehicleClass::Motorcycle => {
                // Rider.
                let jacket = [0.15, 0.15, 0.18];
                [
                    (
                        slab(0.0, l / 2.0, w / 2.0 * 0.6, clearance, 0.9),
                        [paint; 5],
                    ),
                    (slab(-0.1, 0.3, w / 2.0 * 0.9, 0.9, h), [jacket; 5]),
                ]
            }
        };
        for ((c, half), albedo) in std::iter::once((underbody, [dark; 5])).chain(body) {
            self.push_box(c, half, yaw, albedo, light, kind);
        }
    }
}

/// Unit icosphere (icosahedron subdivided once): 42 vertices, 80 faces, counter-clockwise outward.
fn icosphere() -> (Vec<Vec3>, Vec<[usize; 3]>) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&p| normalize(p))
    .collect();
    let faces: [[usize; 3]; 20] = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    let mut cache = std::collections::HashMap::new();
    let mut mid = |a: usize, b: usize, v: &mut Vec<Vec3>| -> usize {
        let key = (a.min(b), a.max(b));
        *cache.entry(key).or_insert_with(|| {
            let m = normalize([
                (v[a][0] + v[b][0]) / 2.0,
                (v[a][1] + v[b][1]) / 2.0,
                (v[a][2] + v[b][2]) / 2.0,
            ]);
            v.push(m);
            v.len() - 1
        })
    };
    let mut out = Vec::with_capacity(80);
    for f in faces {
        let a = mid(f[0], f[1], &mut v);
        let b = mid(f[1], f[2], &mut v);
        let c = mid(f[2], f[0], &mut v);
        out.extend_from_slice(&[[f[0], a, c], [f[1], b, a], [f[2], c, b], [a, b, c]]);
    }
    (v, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::dot;

    #[test]
    fn icosphere_faces_point_outwards() {
        let (v, f) = icosphere();
        assert_eq!((v.len(), f.len()), (42, 80));
        for t in f {
            let n = cross(sub(v[t[1]], v[t[0]]), sub(v[t[2]], v[t[0]]));
            assert!(dot(n, v[t[0]]) > 0.0);
        }
    }

    #[test]
    fn box_faces_point_outwards() {
        let light = Lighting {
            sun_dir: [0.0, 0.0, 1.0],
            sun: [1.0; 3],
            ambient: [0.3; 3],
        };
        let mut m = Mesh::default();
        let c = [3.0, -2.0, 1.0];
        m.push_box(
            c,
            [2.0, 1.0, 1.0],
            0.7,
            [[0.5; 3]; 5],
            &light,
            ObjectKind::Building,
        );
        assert_eq!(m.tris.len(), 10);
        for t in &m.tris {
            let p = t.p[0];
            let q = [p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]];
            let n = [t.n[0] as f64, t.n[1] as f64, t.n[2] as f64];
            assert!(dot(n, q) > 0.0);
            // Winding agrees with the normal.
            let e = cross(
                [
                    (t.p[1][0] - t.p[0][0]) as f64,
                    (t.p[1][1] - t.p[0][1]) as f64,
                    (t.p[1][2] - t.p[0][2]) as f64,
                ],
                [
                    (t.p[2][0] - t.p[0][0]) as f64,
                    (t.p[2][1] - t.p[0][1]) as f64,
                    (t.p[2][2] - t.p[0][2]) as f64,
                ],
            );
            assert!(dot(e, n) > 0.0);
        }
    }
}
