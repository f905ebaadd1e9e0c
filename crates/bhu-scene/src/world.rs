//! The static world of a scene: a grid road network with lanes, markings, crosswalks and signals,
//! sidewalks, parking lots, buildings and trees, the sun, and the baked ground texture.
//!
//! Conventions: world frame x east, y north, z up (metres), ground plane z = 0, right-hand traffic.
//! Roads are straight and span the whole world; every crossing of a north–south (`Axis::Y`) and an
//! east–west (`Axis::X`) road is a signalised four-way intersection.

use crate::geometry::{cross, dot, Vec3};
use crate::mesh::{Mesh, ObjectKind};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Lane width, metres.
pub const LANE_WIDTH_M: f64 = 3.5;
/// Kerbside parking lane width, metres.
pub const PARKING_WIDTH_M: f64 = 2.5;
/// Sidewalk width, metres.
pub const SIDEWALK_WIDTH_M: f64 = 3.0;
/// Map mask resolution, metres per pixel (the nuScenes devkit's default `map_resolution`).
pub const MAP_RESOLUTION_M: f64 = 0.1;
/// Ground texture resolution, metres per texel.
pub const TEXEL_M: f64 = 0.1;

/// Direction a road runs along.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    /// Along x (east–west); its `offset` is a y coordinate.
    X,
    /// Along y (north–south); its `offset` is an x coordinate.
    Y,
}

/// A straight two-way road spanning the world.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// Direction of the road.
    pub axis: Axis,
    /// Centre-line coordinate across the road (y for `Axis::X`, x for `Axis::Y`), metres.
    pub offset: f64,
    /// Driving lanes per direction.
    pub lanes_per_direction: u32,
    /// Whether a kerbside parking lane runs on both sides.
    pub parking: bool,
}

impl Road {
    /// Half width of the carriageway (driving + parking lanes), metres.
    pub fn carriage_half_width(&self) -> f64 {
        self.lanes_per_direction as f64 * LANE_WIDTH_M
            + if self.parking { PARKING_WIDTH_M } else { 0.0 }
    }

    /// Half width including the sidewalks, metres.
    pub fn outer_half_width(&self) -> f64 {
        self.carriage_half_width() + SIDEWALK_WIDTH_M
    }

    /// Road-local coordinates (along, across) of a world point; `across` is signed along +y for an
    /// `Axis::X` road and along +x for an `Axis::Y` road.
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        match self.axis {
            Axis::X => (x, y - self.offset),
            Axis::Y => (y, x - self.offset),
        }
    }

    /// World point of road-local (along, across).
    pub fn world(&self, along: f64, across: f64) -> (f64, f64) {
        match self.axis {
            Axis::X => (along, self.offset + across),
            Axis::Y => (self.offset + across, along),
        }
    }

    /// Unit heading of travel direction `dir` (+1 along +axis, −1 against).
    pub fn heading(&self, dir: i32) -> (f64, f64) {
        let s = dir as f64;
        match self.axis {
            Axis::X => (s, 0.0),
            Axis::Y => (0.0, s),
        }
    }

    /// Signed `across` of the centre of lane `k` (0 = next to the centre line) for direction
    /// `dir`: lanes lie to the right of the heading.
    pub fn lane_across(&self, dir: i32, k: u32) -> f64 {
        let (hx, hy) = self.heading(dir);
        // Right of heading (hx, hy) is (hy, −hx); project it on the across axis.
        let right_across = match self.axis {
            Axis::X => -hx,
            Axis::Y => hy,
        };
        right_across * (k as f64 + 0.5) * LANE_WIDTH_M
    }

    /// Sign (±1) of `across` on the side where traffic of direction `dir` drives.
    pub fn side_of(&self, dir: i32) -> f64 {
        self.lane_across(dir, 0).signum()
    }
}

/// A signalised four-way intersection of road `ns` (`Axis::Y`) and road `ew` (`Axis::X`).
#[derive(Debug, Clone, PartialEq)]
pub struct Intersection {
    /// Index of the north–south road.
    pub ns: usize,
    /// Index of the east–west road.
    pub ew: usize,
    /// Centre (x, y), metres.
    pub center: (f64, f64),
    /// Signal cycle offset, seconds.
    pub phase_offset_s: f64,
}

/// Signal timing: the four approaches get green in turn (exclusive phases, so turning traffic never
/// conflicts), each for `GREEN_S`, then `YELLOW_S`, then `CLEARANCE_S` all-red.
pub const GREEN_S: f64 = 9.0;
/// Yellow time, seconds.
pub const YELLOW_S: f64 = 2.5;
/// All-red clearance time, seconds.
pub const CLEARANCE_S: f64 = 2.0;

/// What an approach's signal shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Go.
    Green,
    /// Stop if you can.
    Yellow,
    /// Stop.
    Red,
}

impl Intersection {
    /// Signal of approach `approach` ∈ 0..4 (0: heading +x, 1: +y, 2: −x, 3: −y) at time `t_s`.
    pub fn signal(&self, approach: usize, t_s: f64) -> Signal {
        let slot = GREEN_S + YELLOW_S + CLEARANCE_S;
        let t = (t_s + self.phase_offset_s).rem_euclid(4.0 * slot);
        let active = (t / slot) as usize;
        let within = t - active as f64 * slot;
        if active != approach {
            Signal::Red
        } else if within < GREEN_S {
            Signal::Green
        } else if within < GREEN_S + YELLOW_S {
            Signal::Yellow
        } else {
            Signal::Red
        }
    }
}

/// Approach index of a heading (0: +x, 1: +y, 2: −x, 3: −y).
pub fn approach_of(heading: (f64, f64)) -> usize {
    if heading.0.abs() > heading.1.abs() {
        if heading.0 > 0.0 {
            0
        } else {
            2
        }
    } else if heading.1 > 0.0 {
        1
    } else {
        3
    }
}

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

/// Sun and sky light.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun.
    pub sun_dir: Vec3,
    /// Direct sun irradiance (RGB multiplier).
    pub sun: [f32; 3],
    /// Ambient (sky) irradiance.
    pub ambient: [f32; 3],
}

impl Lighting {
    /// Lambertian shading of `albedo` on a surface with unit normal `n`:
    /// c = albedo ⊙ (ambient + sun · max(0, n·l)).
    pub fn shade(&self, albedo: [f32; 3], n: Vec3) -> [f32; 3] {
        let cos = dot(n, self.sun_dir).max(0.0) as f32;
        [
            albedo[0] * (self.ambient[0] + self.sun[0] * cos),
            albedo[1] * (self.ambient[1] + self.sun[1] * cos),
            albedo[2] * (self.ambient[2] + self.sun[2] * cos),
        ]
    }

    /// Shading of a shadowed surface: albedo ⊙ ambient.
    pub fn shade_shadow(&self, albedo: [f32; 3]) -> [f32; 3] {
        [
            albedo[0] * self.ambient[0],
            albedo[1] * self.ambient[1],
            albedo[2] * self.ambient[2],
        ]
    }

    /// Shadow darkening factor of the ground (per channel): ambient / (ambient + sun·cos θ_sun).
    pub fn ground_shadow_factor(&self) -> [f32; 3] {
        let cos = self.sun_dir[2].max(0.0) as f32;
        [
            self.ambient[0] / (self.ambient[0] + self.sun[0] * cos),
            self.ambient[1] / (self.ambient[1] + self.sun[1] * cos),
            self.ambient[2] / (self.ambient[2] + self.sun[2] * cos),
        ]
    }
}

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

/// Surface classes of the ground (also the map raster).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// Road asphalt.
    Asphalt,
    /// White paint.
    MarkingWhite,
    /// Yellow paint.
    MarkingYellow,
    /// Kerb stone.
    Kerb,
    /// Sidewalk.
    Sidewalk,
    /// Parking lot asphalt.
    Lot,
    /// Grass / soil.
    Grass,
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

fn lerp3(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let s = 1.0 + rng.gen_range(-amount..amount);
    [
        (c[0] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
        (c[1] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
        (c[2] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
    ]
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
    /// Draws a world from `rng` (all randomness of the world comes from it).
    pub fn generate(config: WorldConfig, rng: &mut ChaCha8Rng) -> World {
        let h = config.half_extent_m;
        // Roads: a main crossing through the centre, and with some probability a second road of
        // each direction.
        let mut roads = vec![
            Road {
                axis: Axis::Y,
                offset: rng.gen_range(-6.0..6.0),
                lanes_per_direction: rng.gen_range(1..=2),
                parking: rng.gen_bool(0.5),
            },
            Road {
                axis: Axis::X,
                offset: rng.gen_range(-6.0..6.0),
                lanes_per_direction: rng.gen_range(1..=2),
                parking: rng.gen_bool(0.5),
            },
        ];
        for axis in [Axis::Y, Axis::X] {
            if rng.gen_bool(0.6) {
                let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                roads.push(Road {
                    axis,
                    offset: side * rng.gen_range(48.0..70.0),
                    lanes_per_direction: 1,
                    parking: rng.gen_bool(0.4),
                });
            }
        }
        let mut intersections = Vec::new();
        for (i, a) in roads.iter().enumerate().filter(|(_, r)| r.axis == Axis::Y) {
            for (j, b) in roads.iter().enumerate().filter(|(_, r)| r.axis == Axis::X) {
                intersections.push(Intersection {
                    ns: i,
                    ew: j,
                    center: (a.offset, b.offset),
                    phase_offset_s: rng.gen_range(0.0..4.0 * (GREEN_S + YELLOW_S + CLEARANCE_S)),
                });
            }
        }

        // Palette and light: every scene differs (dry or green grass, worn or new asphalt).
        let dry = rng.gen_bool(0.3);
        let palette = Palette {
            asphalt: jitter(rng, [0.20, 0.20, 0.21], 0.25),
            lot: jitter(rng, [0.30, 0.30, 0.30], 0.2),
            sidewalk: jitter(rng, [0.58, 0.56, 0.52], 0.15),
            kerb: jitter(rng, [0.70, 0.70, 0.68], 0.1),
            grass: if dry {
                jitter(rng, [0.42, 0.38, 0.22], 0.15)
            } else {
                jitter(rng, [0.18, 0.34, 0.12], 0.2)
            },
            grass2: if dry {
                jitter(rng, [0.50, 0.44, 0.30], 0.15)
            } else {
                jitter(rng, [0.26, 0.40, 0.16], 0.2)
            },
            white: jitter(rng, [0.88, 0.88, 0.86], 0.06),
            yellow: jitter(rng, [0.85, 0.68, 0.15], 0.08),
        };
        let elevation = rng.gen_range(25.0f64..70.0).to_radians();
        let azimuth = rng.gen_range(0.0..std::f64::consts::TAU);
        let warm = rng.gen_range(0.0f32..0.15);
        let sun_strength = rng.gen_range(0.75f32..1.05);
        let lighting = Lighting {
            sun_dir: [
                elevation.cos() * azimuth.cos(),
                elevation.cos() * azimuth.sin(),
                elevation.sin(),
            ],
            sun: [
                sun_strength * (1.0 + warm),
                sun_strength,
                sun_strength * (1.0 - warm),
            ],
            ambient: {
                let a = rng.gen_range(0.30f32..0.45);
                [a * 0.95, a, a * 1.08]
            },
        };

        let mut world = World {
            config,
            roads,
            intersections,
            buildings: Vec::new(),
            trees: Vec::new(),
            lots: Vec::new(),
            lighting,
            palette,
            noise_seed: rng.gen(),
            ground: GroundTexture {
                x0: 0.0,
                y0: 0.0,
                size: 0,
                texels: Vec::new(),
                outside: [0; 4],
            },
        };

        // Parking lots, then buildings, then trees, each avoiding what is already placed.
        let lot_count = rng.gen_range(0..=2);
        for _ in 0..200 {
            if world.lots.len() >= lot_count {
                break;
            }
            let (w, d) = (rng.gen_range(22.0..40.0), rng.gen_range(18.0..30.0));
            let (x, y) = (
                rng.gen_range(-h + 2.0..h - 2.0 - w),
                rng.gen_range(-h + 2.0..h - 2.0 - d),
            );
            let r = Rect {
                x0: x,
                y0: y,
                x1: x + w,
                y1: y + d,
            };
            if world.free_of_roads(&r, 1.0) && world.lots.iter().all(|l| !l.area.overlaps(&r, 3.0))
            {
                world.lots.push(ParkingLot { area: r });
            }
        }
        let building_target = rng.gen_range(12..36);
        for _ in 0..600 {
            if world.buildings.len() >= building_target {
                break;
            }
            let (w, d) = (rng.gen_range(8.0..30.0), rng.gen_range(8.0..30.0));
            let (x, y) = (rng.gen_range(-h..h - w), rng.gen_range(-h..h - d));
            let r = Rect {
                x0: x,
                y0: y,
                x1: x + w,
                y1: y + d,
            };
            let free = world.free_of_roads(&r, rng.gen_range(1.0..4.0))
                && world.lots.iter().all(|l| !l.area.overlaps(&r, 2.0))
                && world
                    .buildings
                    .iter()
                    .all(|b| !b.footprint.overlaps(&r, 2.0));
            if free {
                let tall: f64 = rng.gen_range(0.0..1.0);
                let height_m = 4.0 + 26.0 * tall * tall;
                let wall_base = match rng.gen_range(0..4) {
                    0 => [0.75, 0.72, 0.66],
                    1 => [0.62, 0.40, 0.32],
                    2 => [0.55, 0.57, 0.60],
                    _ => [0.85, 0.82, 0.74],
                };
                world.buildings.push(Building {
                    footprint: r,
                    height_m,
                    wall: jitter(rng, wall_base, 0.15),
                    roof: {
                        let base = if rng.gen_bool(0.5) {
                            [0.35, 0.34, 0.33]
                        } else {
                            [0.55, 0.30, 0.25]
                        };
                        jitter(rng, base, 0.2)
                    },
                    window: jitter(rng, [0.12, 0.16, 0.22], 0.3),
                });
            }
        }
        // Street trees along sidewalks, then a few in open ground.
        let street_tree_p = rng.gen_range(0.15..0.6);
        let road_list = world.roads.clone();
        for road in &road_list {
            let across = road.carriage_half_width() + SIDEWALK_WIDTH_M - 0.8;
            for side in [-1.0, 1.0] {
                let mut a = -h + rng.gen_range(0.0..8.0);
                while a < h {
                    a += rng.gen_range(7.0..12.0);
                    if !rng.gen_bool(street_tree_p) {
                        continue;
                    }
                    let (x, y) = road.world(a, side * across);
                    world.try_add_tree(rng, x, y);
                }
            }
        }
        let extra = rng.gen_range(0..25);
        for _ in 0..extra * 4 {
            if world.trees.len() >= extra + 200 {
                break;
            }
            let (x, y) = (rng.gen_range(-h..h), rng.gen_range(-h..h));
            if world.surface_at(x, y) == Surface::Grass {
                world.try_add_tree(rng, x, y);
            }
        }
        world.ground = world.bake_ground();
        world
    }

    fn try_add_tree(&mut self, rng: &mut ChaCha8Rng, x: f64, y: f64) {
        let crown_radius_m = rng.gen_range(1.6..3.4);
        let clear = |r: &Rect| {
            x > r.x0 - crown_radius_m
                && x < r.x1 + crown_radius_m
                && y > r.y0 - crown_radius_m
                && y < r.y1 + crown_radius_m
        };
        if self.buildings.iter().any(|b| clear(&b.footprint))
            || self.lots.iter().any(|l| clear(&l.area))
        {
            return;
        }
        // Not inside a carriageway, and not on the crosswalk corners.
        for road in &self.roads {
            let (_, c) = road.local(x, y);
            if c.abs() < road.carriage_half_width() + 0.3 {
                return;
            }
        }
        for i in &self.intersections {
            let (ns, ew) = (&self.roads[i.ns], &self.roads[i.ew]);
            if (x - i.center.0).abs() < ns.outer_half_width() + 1.0
                && (y - i.center.1).abs() < ew.outer_half_width() + 1.0
            {
                return;
            }
        }
        if self
            .trees
            .iter()
            .any(|t| (t.position.0 - x).hypot(t.position.1 - y) < 4.0)
        {
            return;
        }
        let green = rng.gen_range(0.0f32..1.0);
        self.trees.push(Tree {
            position: (x, y),
            crown_height_m: rng.gen_range(4.0..8.0),
            crown_radius_m,
            leaves: jitter(
                rng,
                lerp3([0.10, 0.26, 0.08], [0.26, 0.36, 0.12], green),
                0.2,
            ),
        });
    }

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

    /// The intersection whose carriageway square contains (x, y), if any.
    fn in_intersection(&self, x: f64, y: f64) -> bool {
        self.intersections.iter().any(|i| {
            (x - i.center.0).abs() <= self.roads[i.ns].carriage_half_width()
                && (y - i.center.1).abs() <= self.roads[i.ew].carriage_half_width()
        })
    }

    /// Surface class at (x, y).
    pub fn surface_at(&self, x: f64, y: f64) -> Surface {
        if self.in_intersection(x, y) {
            return Surface::Asphalt;
        }
        for road in &self.roads {
            let (a, c) = road.local(x, y);
            let ch = road.carriage_half_width();
            if c.abs() <= ch {
                return self.road_marking(road, a, c);
            }
        }
        for road in &self.roads {
            let (_, c) = road.local(x, y);
            let ch = road.carriage_half_width();
            if c.abs() <= ch + 0.25 {
                return Surface::Kerb;
            }
            if c.abs() <= ch + SIDEWALK_WIDTH_M {
                return Surface::Sidewalk;
            }
        }
        for lot in &self.lots {
            if lot.area.contains(x, y) {
                let (lx, ly) = (x - lot.area.x0 - 0.5, y - lot.area.y0 - 0.5);
                // Stall separators every STALL_WIDTH_M across each double row.
                let row_pitch = 2.0 * STALL_DEPTH_M + 6.0;
                let in_row = ly.rem_euclid(row_pitch) < 2.0 * STALL_DEPTH_M;
                let on_line =
                    lx.rem_euclid(STALL_WIDTH_M) < 0.12 && lx < lot.area.x1 - lot.area.x0 - 1.0;
                return if in_row && on_line {
                    Surface::MarkingWhite
                } else {
                    Surface::Lot
                };
            }
        }
        Surface::Grass
    }

    /// Markings of a carriageway point at road-local (along, across).
    fn road_marking(&self, road: &Road, a: f64, c: f64) -> Surface {
        let lanes = road.lanes_per_direction as f64;
        // Crosswalks and stop lines near crossing roads.
        for other in self.roads.iter().filter(|o| o.axis != road.axis) {
            let da = a - other.offset;
            let och = other.carriage_half_width();
            if da.abs() <= och {
                return Surface::Asphalt;
            }
            if da.abs() <= och + SIDEWALK_WIDTH_M {
                // Zebra stripes parallel to the traffic, 0.5 m wide every metre.
                let inside = c.abs() < lanes * LANE_WIDTH_M - 0.2;
                return if inside && c.rem_euclid(1.0) < 0.5 {
                    Surface::MarkingWhite
                } else {
                    Surface::Asphalt
                };
            }
            if da.abs() <= och + SIDEWALK_WIDTH_M + 0.9 && da.abs() >= och + SIDEWALK_WIDTH_M + 0.5
            {
                // Stop line on the approaching half: traffic heading towards the crossing.
                let dir = if da < 0.0 { 1 } else { -1 };
                if c * road.side_of(dir) > 0.0 && c.abs() < lanes * LANE_WIDTH_M {
                    return Surface::MarkingWhite;
                }
            }
        }
        let ac = c.abs();
        if (0.08..=0.22).contains(&ac) {
            return Surface::MarkingYellow;
        }
        for k in 1..road.lanes_per_direction {
            if (ac - k as f64 * LANE_WIDTH_M).abs() <= 0.075 && a.rem_euclid(9.0) < 3.0 {
                return Surface::MarkingWhite;
            }
        }
        let edge = lanes * LANE_WIDTH_M;
        if (ac - edge).abs() <= 0.08 {
            return Surface::MarkingWhite;
        }
        if road.parking && ac > edge + 0.3 && a.rem_euclid(6.0) < 0.12 {
            return Surface::MarkingWhite;
        }
        Surface::Asphalt
    }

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
    fn bake_ground(&self) -> GroundTexture {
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

    /// Offset from world to dataset coordinates, (h, h, 0): the dataset's global frame has its
    /// origin at the south-west corner of the world, as nuScenes maps do.
    pub fn dataset_offset(&self) -> Vec3 {
        [self.config.half_extent_m, self.config.half_extent_m, 0.0]
    }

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

/// f32 in [0, 1] → u8 with rounding and clamping.
pub fn to_u8(v: f32) -> u8 {
    (v * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The x-interval where the horizontal line y crosses a convex polygon, if any.
pub fn polygon_row_span(poly: &[(f64, f64)], y: f64) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a.1 <= y && b.1 >= y) || (b.1 <= y && a.1 >= y) {
            let x = if (b.1 - a.1).abs() < 1e-12 {
                lo = lo.min(a.0.min(b.0));
                hi = hi.max(a.0.max(b.0));
                continue;
            } else {
                a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0)
            };
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn lanes_are_right_of_heading() {
        let ew = Road {
            axis: Axis::X,
            offset: 10.0,
            lanes_per_direction: 2,
            parking: false,
        };
        // Heading east (+x): right is −y.
        assert!(ew.lane_across(1, 0) < 0.0 && ew.lane_across(-1, 0) > 0.0);
        let ns = Road {
            axis: Axis::Y,
            offset: 0.0,
            lanes_per_direction: 1,
            parking: true,
        };
        // Heading north (+y): right is +x.
        assert!(ns.lane_across(1, 0) > 0.0);
        assert_eq!(ns.carriage_half_width(), LANE_WIDTH_M + PARKING_WIDTH_M);
    }

    #[test]
    fn signal_gives_one_green_at_a_time() {
        let i = Intersection {
            ns: 0,
            ew: 1,
            center: (0.0, 0.0),
            phase_offset_s: 3.0,
        };
        let mut greens_seen = [false; 4];
        let mut t = 0.0;
        while t < 60.0 {
            let g: Vec<usize> = (0..4)
                .filter(|&a| i.signal(a, t) == Signal::Green)
                .collect();
            assert!(g.len() <= 1);
            for a in g {
                greens_seen[a] = true;
            }
            t += 0.25;
        }
        assert!(greens_seen.iter().all(|&g| g));
    }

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

    #[test]
    fn world_is_deterministic_and_consistent() {
        let w1 = World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(5));
        let w2 = World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(5));
        assert_eq!(w1.buildings, w2.buildings);
        assert_eq!(w1.ground.texels, w2.ground.texels);
        // Buildings never stand on a road or sidewalk.
        for b in &w1.buildings {
            assert!(w1.free_of_roads(&b.footprint, 0.5));
        }
        // The centre of the main crossing is asphalt.
        let c = &w1.intersections[0].center;
        assert_eq!(w1.surface_at(c.0, c.1), Surface::Asphalt);
    }
}
