//! The static world of a scene: a grid road network with lanes, markings, crosswalks and signals,
//! sidewalks, parking lots, buildings and trees, the sun, and the baked ground texture.
//!
//! Conventions: world frame x east, y north, z up (metres), ground plane z = 0, right-hand traffic.
//! Roads are straight and span the whole world; every crossing of a north–south (`Axis::Y`) and an
//! east–west (`Axis::X`) road is a signalised four-way intersection.

mod generate;
mod ground;
mod lighting;
mod objects;
mod roads;
mod surface;

pub use ground::{
    lattice_hash, polygon_row_span, to_u8, value_noise, GroundTexture, MAP_RESOLUTION_M, TEXEL_M,
};
pub use lighting::Lighting;
pub use objects::{Building, ParkingLot, Rect, Tree, STALL_DEPTH_M, STALL_WIDTH_M};
pub use roads::{
    approach_of, Axis, Intersection, Road, Signal, CLEARANCE_S, GREEN_S, LANE_WIDTH_M,
    PARKING_WIDTH_M, SIDEWALK_WIDTH_M, YELLOW_S,
};
pub use surface::Surface;

use crate::geometry::Vec3;

/// World generation parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// Half side of the square world, metres (roads and buildings lie in [−h, h]²). Default 100.
    pub half_extent_m: f64,
    /// Half side of the textured ground, metres (beyond it: plain fields). Default 125.
    pub ground_half_extent_m: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            half_extent_m: 100.0,
            ground_half_extent_m: 125.0,
        }
    }
}

/// Per-scene colour palette.
#[derive(Debug, Clone, PartialEq)]
struct Palette {
    asphalt: [f32; 3],
    lot: [f32; 3],
    sidewalk: [f32; 3],
    kerb: [f32; 3],
    grass: [f32; 3],
    grass2: [f32; 3],
    white: [f32; 3],
    yellow: [f32; 3],
}

/// The static world.
#[derive(Debug, Clone)]
pub struct World {
    /// Parameters.
    pub config: WorldConfig,
    /// Roads.
    pub roads: Vec<Road>,
    /// Intersections.
    pub intersections: Vec<Intersection>,
    /// Buildings.
    pub buildings: Vec<Building>,
    /// Trees.
    pub trees: Vec<Tree>,
    /// Parking lots.
    pub lots: Vec<ParkingLot>,
    /// Light.
    pub lighting: Lighting,
    palette: Palette,
    noise_seed: u64,
    /// Lit ground texture, see [`GroundTexture`].
    pub ground: GroundTexture,
}

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

impl World {
    /// Whether `r` grown by `margin` stays off every road and sidewalk.
    pub fn free_of_roads(&self, r: &Rect, margin: f64) -> bool {
        self.roads.iter().all(|road| {
            let w = road.outer_half_width() + margin;
            match road.axis {
                Axis::X => r.y1 < road.offset - w || r.y0 > road.offset + w,
                Axis::Y => r.x1 < road.offset - w || r.x0 > road.offset + w,
            }
        })
    }

    /// Offset from world to dataset coordinates, (h, h, 0): the dataset's global frame has its
    /// origin at the south-west corner of the world, as nuScenes maps do.
    pub fn dataset_offset(&self) -> Vec3 {
        [self.config.half_extent_m, self.config.half_extent_m, 0.0]
    }
}
