//! The surface class of every ground point: carriageways and their markings, kerbs,
//! sidewalks, parking lots, grass.

use super::{Road, World, LANE_WIDTH_M, SIDEWALK_WIDTH_M, STALL_DEPTH_M, STALL_WIDTH_M};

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

impl World {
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
}
