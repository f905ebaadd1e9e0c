//! Drawing a world from a random generator: roads, palette and light, lots, buildings, trees.

use super::{
    lerp3, Axis, Building, GroundTexture, Intersection, Lighting, Palette, ParkingLot, Rect, Road,
    Surface, Tree, World, WorldConfig, CLEARANCE_S, GREEN_S, SIDEWALK_WIDTH_M, YELLOW_S,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let s = 1.0 + rng.gen_range(-amount..amount);
    [
        (c[0] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
        (c[1] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
        (c[2] * s * (1.0 + rng.gen_range(-0.05..0.05))).clamp(0.0, 1.0),
    ]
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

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
