//! Traffic: vehicle classes and sizes, lane routes through the road grid, signals, car following
//! with the Intelligent Driver Model, and parked vehicles.
//!
//! Each moving vehicle follows a precomputed route (a polyline through lane centres with Bézier
//! connectors for turns at intersections). Its longitudinal motion is the IDM (Treiber et al.,
//! 2000):
//!
//! a = a_max · [1 − (v / v₀)⁴ − (s* / s)²],  s* = s₀ + max(0, v·T + v·Δv / (2·√(a_max·b)))
//!
//! with s the bumper-to-bumper gap to the obstacle ahead (a vehicle on the route corridor, or the
//! stop line of a red/yellow signal), Δv the closing speed, v₀ the desired speed lowered before
//! turns so that vehicles brake into curves (v ≤ √(v_turn² + 2·b·d) at distance d before a curve).
//! Integration is explicit with dt = 0.1 s; the state is sampled at 2 Hz.

use crate::model::{VehicleClass, VehicleState};
use crate::world::{approach_of, Axis, Signal, World, SIDEWALK_WIDTH_M};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp};

/// Simulation time step, seconds.
pub const DT_S: f64 = 0.1;
/// Longest parked vehicle body, metres (see [`Traffic::new`]).
pub const MAX_PARKED_LENGTH_M: f64 = 5.2;
/// Speed below which a vehicle on the road counts as stopped, m/s.
pub const STOPPED_BELOW_MPS: f64 = 0.5;

/// The body of one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    /// Class.
    pub class: VehicleClass,
    /// `[width, length, height]`, metres.
    pub size: [f64; 3],
    /// Body albedo.
    pub paint: [f32; 3],
}

const PAINTS: [([f32; 3], f64); 11] = [
    ([0.85, 0.85, 0.86], 0.22),
    ([0.06, 0.06, 0.07], 0.18),
    ([0.55, 0.56, 0.58], 0.15),
    ([0.33, 0.34, 0.36], 0.12),
    ([0.62, 0.08, 0.07], 0.08),
    ([0.10, 0.20, 0.52], 0.08),
    ([0.12, 0.30, 0.18], 0.04),
    ([0.85, 0.70, 0.10], 0.03),
    ([0.85, 0.40, 0.08], 0.03),
    ([0.70, 0.62, 0.48], 0.04),
    ([0.35, 0.15, 0.40], 0.03),
];

/// Draws a vehicle of `class`: size from class ranges, a paint from a weighted palette.
pub fn draw_spec(rng: &mut ChaCha8Rng, class: VehicleClass) -> VehicleSpec {
    let (w, l, h) = match class {
        VehicleClass::Car => (
            rng.gen_range(1.72..1.92),
            rng.gen_range(4.1..4.9),
            rng.gen_range(1.40..1.62),
        ),
        VehicleClass::Van => (
            rng.gen_range(1.9..2.05),
            rng.gen_range(4.8..5.6),
            rng.gen_range(1.9..2.3),
        ),
        VehicleClass::Truck => (
            rng.gen_range(2.35..2.55),
            rng.gen_range(6.8..10.0),
            rng.gen_range(3.0..3.8),
        ),
        VehicleClass::Bus => (
            rng.gen_range(2.45..2.55),
            rng.gen_range(10.5..12.5),
            rng.gen_range(3.0..3.3),
        ),
        VehicleClass::Motorcycle => (
            rng.gen_range(0.7..0.9),
            rng.gen_range(1.9..2.2),
            rng.gen_range(1.3..1.5),
        ),
    };
    let total: f64 = PAINTS.iter().map(|p| p.1).sum();
    let mut u = rng.gen_range(0.0..total);
    let mut paint = PAINTS[0].0;
    for (c, p) in PAINTS {
        if u < p {
            paint = c;
            break;
        }
        u -= p;
    }
    let shade = rng.gen_range(0.9f32..1.1);
    VehicleSpec {
        class,
        size: [w, l, h],
        paint: paint.map(|c| (c * shade).clamp(0.0, 1.0)),
    }
}

/// Draws a class for moving traffic (car 62 %, van 12 %, motorcycle 12 %, truck 8 %, bus 6 %).
pub fn draw_moving_class(rng: &mut ChaCha8Rng) -> VehicleClass {
    let u: f64 = rng.gen();
    match u {
        u if u < 0.62 => VehicleClass::Car,
        u if u < 0.74 => VehicleClass::Van,
        u if u < 0.86 => VehicleClass::Motorcycle,
        u if u < 0.94 => VehicleClass::Truck,
        _ => VehicleClass::Bus,
    }
}

/// A stop line on a route.
#[derive(Debug, Clone, PartialEq)]
pub struct StopPoint {
    /// Arc length of the stop line along the route, metres.
    pub s: f64,
    /// Intersection index.
    pub intersection: usize,
    /// Approach index (see [`crate::world::Intersection::signal`]).
    pub approach: usize,
}

/// A route: polyline with cumulative arc length and per-segment speed limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Points (x, y).
    pub pts: Vec<(f64, f64)>,
    /// Cumulative arc length at each point.
    pub cum: Vec<f64>,
    /// Speed limit of the segment ending at point i (m/s; `f64::INFINITY` = free).
    pub limit: Vec<f64>,
    /// Stop lines in route order.
    pub stops: Vec<StopPoint>,
}

impl Route {
    fn push(&mut self, p: (f64, f64), limit: f64) {
        let s = match self.pts.last() {
            Some(q) => self.cum[self.cum.len() - 1] + (p.0 - q.0).hypot(p.1 - q.1),
            None => 0.0,
        };
        self.pts.push(p);
        self.cum.push(s);
        self.limit.push(limit);
    }

    /// Total length, metres.
    pub fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    fn segment(&self, s: f64) -> usize {
        let i = self.cum.partition_point(|&c| c <= s);
        i.clamp(1, self.pts.len() - 1)
    }

    /// Position and heading (rad) at arc length `s` (clamped to the route).
    pub fn pose_at(&self, s: f64) -> ((f64, f64), f64) {
        let i = self.segment(s);
        let (a, b) = (self.pts[i - 1], self.pts[i]);
        let len = (self.cum[i] - self.cum[i - 1]).max(1e-9);
        let t = ((s - self.cum[i - 1]) / len).clamp(0.0, 1.0);
        (
            (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t),
            (b.1 - a.1).atan2(b.0 - a.0),
        )
    }

    /// The speed a vehicle at `s` may drive so that it can brake with `b` to each later limit:
    /// min over segments ahead of √(limit² + 2·b·distance).
    pub fn allowed_speed(&self, s: f64, b: f64, horizon: f64) -> f64 {
        let mut v = f64::INFINITY;
        let start = self.segment(s);
        for i in start..self.pts.len() {
            let seg_start = self.cum[i - 1];
            if seg_start > s + horizon {
                break;
            }
            if self.limit[i].is_finite() {
                let d = (seg_start - s).max(0.0);
                v = v.min((self.limit[i] * self.limit[i] + 2.0 * b * d).sqrt());
            }
        }
        v
    }
}

/// Builds a route entering the world on lane `lane` of road `road` in direction `dir`, choosing
/// turns at intersections at random (at most two turns; right turns from the kerbside lane, left
/// turns from the inner lane).
pub fn build_route(world: &World, road: usize, dir: i32, lane: u32, rng: &mut ChaCha8Rng) -> Route {
    let h = world.config.half_extent_m;
    let mut route = Route {
        pts: Vec::new(),
        cum: Vec::new(),
        limit: Vec::new(),
        stops: Vec::new(),
    };
    let (mut road, mut dir, mut lane) = (road, dir, lane);
    let mut along = -(dir as f64) * (h + 8.0);
    let mut turns = 0;
    let r = &world.roads[road];
    route.push(r.world(along, r.lane_across(dir, lane)), f64::INFINITY);
    loop {
        let r = &world.roads[road];
        let across = r.lane_across(dir, lane);
        // Next crossing ahead.
        let next = world
            .intersections
            .iter()
            .enumerate()
            .filter_map(|(k, i)| {
                let (other, a_c) = match r.axis {
                    Axis::X => (i.ns, i.center.0),
                    Axis::Y => (i.ew, i.center.1),
                };
                let on_road = match r.axis {
                    Axis::X => i.ew == road,
                    Axis::Y => i.ns == road,
                };
                (on_road && (a_c - along) * dir as f64 > 1e-6).then_some((k, other, a_c))
            })
            .min_by(|a, b| ((a.2 - along).abs()).total_cmp(&(b.2 - along).abs()));
        let Some((k, other, a_c)) = next else {
            route.push(r.world((dir as f64) * (h + 8.0), across), f64::INFINITY);
            return route;
        };
        let o = &world.roads[other];
        let och = o.carriage_half_width();
        let d = dir as f64;
        let here = r.world(along, across);
        let last = route.pts[route.pts.len() - 1];
        let s_here = route.length() + (here.0 - last.0).hypot(here.1 - last.1);
        let a_stop = a_c - d * (och + SIDEWALK_WIDTH_M + 0.5);
        let heading = r.heading(dir);
        route.stops.push(StopPoint {
            s: s_here + (a_stop - along).abs(),
            intersection: k,
            approach: approach_of(heading),
        });

        let outer = r.lanes_per_direction - 1;
        let can_right = lane == outer && turns < 2;
        let can_left = lane == 0 && turns < 2;
        let u: f64 = rng.gen();
        let choice = if can_right && u < 0.22 {
            1
        } else if can_left && u > 0.78 {
            -1
        } else {
            0
        };
        if choice == 0 {
            along = a_c;
            continue;
        }
        // Turn: right = clockwise heading change, left = counter-clockwise.
        let e = r.world(a_c - d * och, across);
        route.push(e, f64::INFINITY);
        let h2 = if choice == 1 {
            (heading.1, -heading.0)
        } else {
            (-heading.1, heading.0)
        };
        let dir2 = match o.axis {
            Axis::X => h2.0.signum() as i32,
            Axis::Y => h2.1.signum() as i32,
        };
        let lane2 = if choice == 1 {
            o.lanes_per_direction - 1
        } else {
            0
        };
        let a_x = r.offset + dir2 as f64 * r.carriage_half_width();
        let x = o.world(a_x, o.lane_across(dir2, lane2));
        let dist = (x.0 - e.0).hypot(x.1 - e.1);
        let k_ctrl = 0.5523 * dist / std::f64::consts::SQRT_2;
        let p1 = (e.0 + heading.0 * k_ctrl, e.1 + heading.1 * k_ctrl);
        let p2 = (x.0 - h2.0 * k_ctrl, x.1 - h2.1 * k_ctrl);
        let v_turn = if choice == 1 { 4.5 } else { 6.0 };
        for j in 1..=12 {
            let t = j as f64 / 12.0;
            let (a, b, c, dd) = (
                (1.0 - t).powi(3),
                3.0 * (1.0 - t).powi(2) * t,
                3.0 * (1.0 - t) * t * t,
                t.powi(3),
            );
            route.push(
                (
                    a * e.0 + b * p1.0 + c * p2.0 + dd * x.0,
                    a * e.1 + b * p1.1 + c * p2.1 + dd * x.1,
                ),
                v_turn,
            );
        }
        road = other;
        dir = dir2;
        lane = lane2;
        along = a_x;
        turns += 1;
    }
}

/// Driver parameters of one vehicle.
#[derive(Debug, Clone, PartialEq)]
struct Driver {
    v0: f64,
    a_max: f64,
    b: f64,
    headway_s: f64,
    s0: f64,
}

/// A moving vehicle.
#[derive(Debug, Clone, PartialEq)]
struct Mover {
    instance: u32,
    spec: VehicleSpec,
    driver: Driver,
    route: Route,
    s: f64,
    v: f64,
    next_stop: usize,
    stopped_for_s: f64,
}

/// A vehicle at a sampled instant.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSnapshot {
    /// Scene instance index.
    pub instance: u32,
    /// Body.
    pub spec: VehicleSpec,
    /// Centre (x, y) on the ground, metres.
    pub position: (f64, f64),
    /// Heading, rad.
    pub yaw: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Motion state.
    pub state: VehicleState,
}

/// Traffic simulation parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficConfig {
    /// Arrivals per second on each entering lane (Poisson). Default drawn per scene in
    /// [0.05, 0.16].
    pub arrival_rate_per_lane: f64,
    /// Probability that a kerbside parking stall is occupied. Default 0.35.
    pub kerb_parking_p: f64,
    /// Probability that a parking-lot stall is occupied. Default 0.55.
    pub lot_parking_p: f64,
    /// Simulated time before the first sample, seconds. Default 50.
    pub warmup_s: f64,
}

/// The traffic of one scene.
pub struct Traffic {
    config: TrafficConfig,
    parked: Vec<VehicleSnapshot>,
    movers: Vec<Mover>,
    entries: Vec<(usize, i32, u32, f64)>,
    next_instance: u32,
    t_s: f64,
    rng: ChaCha8Rng,
}

impl Traffic {
    /// Places parked vehicles and prepares the entering lanes; `rng` drives all later draws.
    pub fn new(world: &World, config: TrafficConfig, mut rng: ChaCha8Rng) -> Traffic {
        let h = world.config.half_extent_m;
        let mut parked = Vec::new();
        let mut next_instance = 0;
        let mut park =
            |rng: &mut ChaCha8Rng, pos: (f64, f64), yaw: f64, parked: &mut Vec<VehicleSnapshot>| {
                let class = if rng.gen_bool(0.8) {
                    VehicleClass::Car
                } else {
                    VehicleClass::Van
                };
                // Stalls are 5.5 m deep and face each other, kerb slots are 6 m apart with ±0.3 m
                // jitter: parked bodies are at most 5.2 m long so neighbours never overlap.
                let mut spec = draw_spec(rng, class);
                spec.size[1] = spec.size[1].min(MAX_PARKED_LENGTH_M);
                parked.push(VehicleSnapshot {
                    instance: next_instance,
                    spec,
                    position: pos,
                    yaw,
                    speed: 0.0,
                    state: VehicleState::Parked,
                });
                next_instance += 1;
            };
        for r in world.roads.iter().filter(|r| r.parking) {
            for dir in [1, -1] {
                let across = r.side_of(dir)
                    * (r.lanes_per_direction as f64 * crate::world::LANE_WIDTH_M
                        + crate::world::PARKING_WIDTH_M / 2.0);
                let mut a = -h + 3.0;
                while a < h - 3.0 {
                    let near_crossing = world
                        .roads
                        .iter()
                        .filter(|o| o.axis != r.axis)
                        .any(|o| (a - o.offset).abs() < o.outer_half_width() + 7.0);
                    if !near_crossing && rng.gen_bool(config.kerb_parking_p) {
                        let (hx, hy) = r.heading(dir);
                        let jitter = rng.gen_range(-0.3..0.3);
                        park(
                            &mut rng,
                            r.world(a + jitter, across),
                            hy.atan2(hx),
                            &mut parked,
                        );
                    }
                    a += 6.0;
                }
            }
        }
        for lot in &world.lots {
            for (pos, yaw) in lot.stalls() {
                if rng.gen_bool(config.lot_parking_p) {
                    let flip = if rng.gen_bool(0.3) {
                        std::f64::consts::PI
                    } else {
                        0.0
                    };
                    let wobble = rng.gen_range(-0.05..0.05);
                    park(&mut rng, pos, yaw + flip + wobble, &mut parked);
                }
            }
        }
        let mut entries = Vec::new();
        for (ri, r) in world.roads.iter().enumerate() {
            for dir in [1, -1] {
                for lane in 0..r.lanes_per_direction {
                    let first = Exp::new(config.arrival_rate_per_lane.max(1e-6))
                        .map(|e| e.sample(&mut rng))
                        .unwrap_or(1e9);
                    entries.push((ri, dir, lane, first));
                }
            }
        }
        Traffic {
            config,
            parked,
            movers: Vec::new(),
            entries,
            next_instance,
            t_s: -0.0,
            rng,
        }
    }

    /// Runs the warm-up (`warmup_s`) so that the first sample finds traffic in place.
    pub fn warm_up(&mut self, world: &World) {
        let steps = (self.config.warmup_s / DT_S).round() as usize;
        for _ in 0..steps {
            self.step(world);
        }
    }

    /// Simulated time since the start of the warm-up, seconds.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// Advances by `duration_s` (rounded to whole steps).
    pub fn advance(&mut self, world: &World, duration_s: f64) {
        for _ in 0..(duration_s / DT_S).round() as usize {
            self.step(world);
        }
    }

    /// All vehicles now: parked first, then moving ones in spawn order.
    pub fn snapshot(&self) -> Vec<VehicleSnapshot> {
        let mut out = self.parked.clone();
        for m in &self.movers {
            let (position, yaw) = m.route.pose_at(m.s);
            out.push(VehicleSnapshot {
                instance: m.instance,
                spec: m.spec.clone(),
                position,
                yaw,
                speed: m.v,
                state: if m.v >= STOPPED_BELOW_MPS {
                    VehicleState::Moving
                } else {
                    VehicleState::Stopped
                },
            });
        }
        out
    }

    fn spawn(&mut self, world: &World, road: usize, dir: i32, lane: u32) -> bool {
        let route = build_route(world, road, dir, lane, &mut self.rng);
        let start = route.pts[0];
        // The entry must be clear for 14 m.
        let blocked = self.movers.iter().any(|m| {
            let (p, _) = m.route.pose_at(m.s);
            (p.0 - start.0).hypot(p.1 - start.1) < 14.0 + m.spec.size[1] / 2.0
        });
        if blocked {
            return false;
        }
        let class = draw_moving_class(&mut self.rng);
        let spec = draw_spec(&mut self.rng, class);
        let heavy = matches!(class, VehicleClass::Truck | VehicleClass::Bus);
        let driver = Driver {
            v0: if heavy {
                self.rng.gen_range(8.5..11.5)
            } else {
                self.rng.gen_range(10.0..14.5)
            },
            a_max: match class {
                VehicleClass::Motorcycle => self.rng.gen_range(2.2..3.0),
                VehicleClass::Truck | VehicleClass::Bus => self.rng.gen_range(0.8..1.2),
                _ => self.rng.gen_range(1.3..2.0),
            },
            b: self.rng.gen_range(2.0..3.0),
            headway_s: self.rng.gen_range(1.0..1.7),
            s0: if class == VehicleClass::Motorcycle {
                1.5
            } else {
                2.0
            },
        };
        let v = 0.7 * driver.v0;
        self.movers.push(Mover {
            instance: self.next_instance,
            spec,
            driver,
            route,
            s: 0.0,
            v,
            next_stop: 0,
            stopped_for_s: 0.0,
        });
        self.next_instance += 1;
        true
    }

    fn step(&mut self, world: &World) {
        // Arrivals.
        for k in 0..self.entries.len() {
            let (road, dir, lane, t_next) = self.entries[k];
            if self.t_s >= t_next {
                let next = if self.spawn(world, road, dir, lane) {
                    t_next
                        + Exp::new(self.config.arrival_rate_per_lane.max(1e-6))
                            .map(|e| e.sample(&mut self.rng))
                            .unwrap_or(1e9)
                } else {
                    t_next + 1.0
                };
                self.entries[k].3 = next;
            }
        }
        // Everyone's corridor ahead, sampled every metre (computed before anyone moves).
        let poses: Vec<((f64, f64), f64)> =
            self.movers.iter().map(|m| m.route.pose_at(m.s)).collect();
        let mut obstacles: Vec<((f64, f64), f64, f64, f64)> = self
            .parked
            .iter()
            .map(|p| (p.position, p.yaw, 0.0, p.spec.size[0]))
            .collect();
        let parked_count = obstacles.len();
        for (m, (p, yaw)) in self.movers.iter().zip(&poses) {
            obstacles.push((*p, *yaw, m.v, m.spec.size[0]));
        }
        let mut accel = vec![0.0; self.movers.len()];
        for (i, m) in self.movers.iter().enumerate() {
            let (pi, yaw_i) = poses[i];
            let (hx, hy) = (yaw_i.cos(), yaw_i.sin());
            let half_len = m.spec.size[1] / 2.0;
            let mut gap = f64::INFINITY;
            let mut lead_v = 0.0;
            let samples: Vec<(f64, (f64, f64))> = (1..=60)
                .map(|k| (k as f64, m.route.pose_at(m.s + k as f64).0))
                .filter(|(k, _)| m.s + k <= m.route.length())
                .collect();
            for (j, &(pj, yaw_j, vj, wj)) in obstacles.iter().enumerate() {
                if j == parked_count + i {
                    continue;
                }
                let (dx, dy) = (pj.0 - pi.0, pj.1 - pi.1);
                if dx * dx + dy * dy > 62.0 * 62.0 || dx * hx + dy * hy < 0.0 {
                    continue;
                }
                let aligned = (yaw_j - yaw_i).cos();
                if m.stopped_for_s > 20.0 && aligned < 0.5 {
                    continue;
                }
                let lateral = (m.spec.size[0] + wj) / 2.0 + 0.25;
                let other_len = if j < parked_count {
                    self.parked[j].spec.size[1]
                } else {
                    self.movers[j - parked_count].spec.size[1]
                };
                for &(d, q) in &samples {
                    if (q.0 - pj.0).hypot(q.1 - pj.1) < lateral {
                        let g = d - half_len - other_len / 2.0;
                        if g < gap {
                            gap = g;
                            lead_v = vj * aligned.max(0.0);
                        }
                        break;
                    }
                }
            }
            // Signals.
            if let Some(stop) = m.route.stops.get(m.next_stop) {
                let dist = stop.s - (m.s + half_len);
                let signal = world.intersections[stop.intersection].signal(stop.approach, self.t_s);
                let must_stop = match signal {
                    Signal::Green => false,
                    Signal::Red => true,
                    Signal::Yellow => dist > m.v * m.v / (2.0 * 3.0),
                };
                if must_stop && dist > -0.5 && dist < gap {
                    gap = dist.max(0.0);
                    lead_v = 0.0;
                }
            }
            let d = &m.driver;
            let v0 = d.v0.min(m.route.allowed_speed(m.s, d.b, 60.0)).max(0.5);
            let dv = m.v - lead_v;
            let s_star =
                d.s0 + (m.v * d.headway_s + m.v * dv / (2.0 * (d.a_max * d.b).sqrt())).max(0.0);
            let interaction = if gap.is_finite() {
                (s_star / gap.max(0.1)).powi(2)
            } else {
                0.0
            };
            accel[i] = (d.a_max * (1.0 - (m.v / v0).powi(4) - interaction)).clamp(-8.0, d.a_max);
        }
        for (m, a) in self.movers.iter_mut().zip(accel) {
            let v_new = (m.v + a * DT_S).max(0.0);
            m.s += 0.5 * (m.v + v_new) * DT_S;
            m.v = v_new;
            m.stopped_for_s = if m.v < STOPPED_BELOW_MPS {
                m.stopped_for_s + DT_S
            } else {
                0.0
            };
            while let Some(stop) = m.route.stops.get(m.next_stop) {
                if m.s + m.spec.size[1] / 2.0 > stop.s + 0.5 {
                    m.next_stop += 1;
                } else {
                    break;
                }
            }
        }
        self.movers.retain(|m| m.s < m.route.length());
        self.t_s += DT_S;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::WorldConfig;
    use rand::SeedableRng;

    fn world(seed: u64) -> World {
        World::generate(WorldConfig::default(), &mut ChaCha8Rng::seed_from_u64(seed))
    }

    #[test]
    fn routes_are_continuous_and_leave_the_world() {
        let w = world(3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let road = rng.gen_range(0..w.roads.len());
            let dir = if rng.gen_bool(0.5) { 1 } else { -1 };
            let lane = rng.gen_range(0..w.roads[road].lanes_per_direction);
            let r = build_route(&w, road, dir, lane, &mut rng);
            let end = *r.pts.last().unwrap();
            assert!(end.0.abs().max(end.1.abs()) > w.config.half_extent_m);
            for k in 1..r.pts.len() {
                let step = (r.pts[k].0 - r.pts[k - 1].0).hypot(r.pts[k].1 - r.pts[k - 1].1);
                assert!(step < 260.0);
            }
            // Stop lines are in route order.
            assert!(r.stops.windows(2).all(|s| s[0].s < s[1].s));
        }
    }

    #[test]
    fn vehicles_never_overlap_much_and_stop_at_red() {
        let w = world(11);
        let cfg = TrafficConfig {
            arrival_rate_per_lane: 0.15,
            kerb_parking_p: 0.35,
            lot_parking_p: 0.5,
            warmup_s: 40.0,
        };
        let mut t = Traffic::new(&w, cfg, ChaCha8Rng::seed_from_u64(2));
        t.warm_up(&w);
        let mut stopped_seen = false;
        for _ in 0..40 {
            t.advance(&w, 0.5);
            let snap = t.snapshot();
            for a in &snap {
                stopped_seen |= a.state == VehicleState::Stopped;
                assert!(a.speed <= 15.0);
            }
            // Centres of moving vehicles stay apart by more than a metre (no pile-ups).
            let moving: Vec<_> = snap
                .iter()
                .filter(|s| s.state != VehicleState::Parked)
                .collect();
            for i in 0..moving.len() {
                for j in i + 1..moving.len() {
                    let d = (moving[i].position.0 - moving[j].position.0)
                        .hypot(moving[i].position.1 - moving[j].position.1);
                    assert!(
                        d > 1.0,
                        "vehicles {} and {} at {d:.2} m",
                        moving[i].instance,
                        moving[j].instance
                    );
                }
            }
        }
        assert!(stopped_seen, "signals should make some vehicles queue");
    }
}
