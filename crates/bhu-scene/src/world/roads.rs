//! The road network: straight two-way roads with lanes, and their signalised intersections.

/// Lane width, metres.
pub const LANE_WIDTH_M: f64 = 3.5;
/// Kerbside parking lane width, metres.
pub const PARKING_WIDTH_M: f64 = 2.5;
/// Sidewalk width, metres.
pub const SIDEWALK_WIDTH_M: f64 = 3.0;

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
