//! What stands beside the roads: buildings, trees and parking lots, and their meshes.

use super::{lattice_hash, lerp3, World};
use crate::mesh::{Mesh, ObjectKind};

/// An axis-aligned rectangle [x0, x1] × [y0, y1], metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Minimum x.
    pub x0: f64,
    /// Minimum y.
    pub y0: f64,
    /// Maximum x.
    pub x1: f64,
    /// Maximum y.
    pub y1: f64,
}

impl Rect {
    /// Whether the two rectangles overlap after growing `self` by `margin`.
    pub fn overlaps(&self, o: &Rect, margin: f64) -> bool {
        self.x0 - margin < o.x1
            && o.x0 < self.x1 + margin
            && self.y0 - margin < o.y1
            && o.y0 < self.y1 + margin
    }

    /// Whether (x, y) is inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
}

/// A box-shaped building.
#[derive(Debug, Clone, PartialEq)]
pub struct Building {
    /// Footprint.
    pub footprint: Rect,
    /// Height, metres.
    pub height_m: f64,
    /// Wall albedo (linear RGB in [0, 1]).
    pub wall: [f32; 3],
    /// Roof albedo.
    pub roof: [f32; 3],
    /// Window albedo.
    pub window: [f32; 3],
}

/// A tree: a trunk and a roughly spherical crown.
#[derive(Debug, Clone, PartialEq)]
pub struct Tree {
    /// Trunk position (x, y).
    pub position: (f64, f64),
    /// Crown centre height, metres.
    pub crown_height_m: f64,
    /// Crown radius, metres.
    pub crown_radius_m: f64,
    /// Crown albedo.
    pub leaves: [f32; 3],
}

/// A parking lot with stalls in rows along x.
#[derive(Debug, Clone, PartialEq)]
pub struct ParkingLot {
    /// Paved area.
    pub area: Rect,
}

/// Stall width and depth of parking lots, metres.
pub const STALL_WIDTH_M: f64 = 2.7;
/// Stall depth, metres.
pub const STALL_DEPTH_M: f64 = 5.5;

impl ParkingLot {
    /// Stall centres and the yaw a parked car faces, row by row (rows of stalls along x, separated
    /// by a 6 m aisle).
    pub fn stalls(&self) -> Vec<((f64, f64), f64)> {
        let mut out = Vec::new();
        let a = &self.area;
        let mut y = a.y0 + 0.5;
        let mut row = 0;
        while y + STALL_DEPTH_M <= a.y1 - 0.5 {
            let yaw = if row % 2 == 0 {
                std::f64::consts::FRAC_PI_2
            } else {
                -std::f64::consts::FRAC_PI_2
            };
            let mut x = a.x0 + 0.5;
            while x + STALL_WIDTH_M <= a.x1 - 0.5 {
                out.push(((x + STALL_WIDTH_M / 2.0, y + STALL_DEPTH_M / 2.0), yaw));
                x += STALL_WIDTH_M;
            }
            y += STALL_DEPTH_M + if row % 2 == 0 { 0.0 } else { 6.0 };
            row += 1;
        }
        out
    }
}

impl World {
    /// Meshes of the buildings and trees (lit, flat-shaded).
    pub fn static_mesh(&self) -> Mesh {
        let mut mesh = Mesh::default();
        let light = &self.lighting;
        for (bi, b) in self.buildings.iter().enumerate() {
            let r = &b.footprint;
            let c = [(r.x0 + r.x1) / 2.0, (r.y0 + r.y1) / 2.0, b.height_m / 2.0];
            let half = [(r.x1 - r.x0) / 2.0, (r.y1 - r.y0) / 2.0, b.height_m / 2.0];
            mesh.push_box(
                c,
                half,
                0.0,
                [b.wall, b.wall, b.wall, b.wall, b.roof],
                light,
                ObjectKind::Building,
            );
            // Window rows on every wall, 3 m per storey, slightly proud of the wall.
            let storeys = (b.height_m / 3.0).floor() as i32;
            for s in 0..storeys {
                let z0 = s as f64 * 3.0 + 1.0;
                let z1 = z0 + 1.4;
                if z1 > b.height_m - 0.4 {
                    break;
                }
                let hash = lattice_hash(bi as u64, s as i64, 7);
                let lit_window = lerp3(b.window, [0.45, 0.5, 0.55], hash * 0.5);
                for wall in 0..4 {
                    mesh.push_window_row(r, wall, z0, z1, lit_window, light);
                }
            }
        }
        for t in &self.trees {
            let trunk_top = t.crown_height_m - 0.6 * t.crown_radius_m;
            mesh.push_box(
                [t.position.0, t.position.1, trunk_top / 2.0],
                [0.18, 0.18, trunk_top / 2.0],
                0.3,
                [[0.30, 0.22, 0.15]; 5],
                light,
                ObjectKind::Tree,
            );
            mesh.push_crown(
                [t.position.0, t.position.1, t.crown_height_m],
                t.crown_radius_m,
                t.leaves,
                light,
            );
        }
        mesh
    }
}
