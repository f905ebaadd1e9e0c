//! Multi-UAV, multi-frame uplink channels: geometry, link budget, hovering drift and the channel
//! model (TR 38.901 / 36.777 clustered, or the paper's parametric form).
//!
//! A run is split into *drops* of `frames_per_drop` frames (default 40 = one 20 s Air-Co-Pred scene at
//! 2 Hz). Within a drop each BS–UAV link keeps its large-scale state and rays; frames differ by the
//! UAV's hovering drift, an Ornstein–Uhlenbeck process around the nominal position, which enters the
//! ray phases exactly (the displacement term of [`crate::path::frequency_response`]), so consecutive
//! frames are correlated and decorrelate over a few wavelengths of drift.
//!
//! Link budget: the UAV spreads `uav_tx_power_dbm` evenly over the K subcarriers, p = P/K (W per
//! resource element); the noise per subcarrier is σ² = k_B T · Δf · NF, i.e.
//! σ²_dBm = `thermal_noise_dbm_hz` + 10 log₁₀ Δf + `noise_figure_db`. The channel returned by
//! [`ChannelSimulator::frame`] is the power-scaled √p·H (so precoder searches use unit power), and
//! [`ChannelSimulator::noise_var`] is σ² in the same units (W).

use crate::array::UpaConfig;
use crate::geometry::{norm, sub, Direction, Orientation, Vec3};
use crate::mimo::UplinkChannel;
use crate::parametric::ParametricChannel;
use crate::path::{frequency_response_into, subcarrier_offsets_hz, symbol_times_s, LinkEnds, Ray};
use crate::rng::stream;
use crate::tr38901::{self, AerialFastFading, ClusterOptions, LargeScale, LinkGeometry, Scenario};
use crate::{LinkError, C64};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which channel model generates the rays.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ChannelModel {
    /// TR 38.901 §7.5 clustered model with the TR 36.777 aerial extensions.
    Tr38901 {
        /// `uma-av` (default), `umi-av` or `rma-av`.
        #[serde(default)]
        scenario: Scenario,
        /// TR 36.777 fast-fading alternative at aerial heights (`modified-lsp` or `constant-k`).
        #[serde(default)]
        aerial_model: AerialFastFading,
        /// Force every link LoS (`true`) or NLoS (`false`); drawn from the LoS probability if absent.
        #[serde(default)]
        force_los: Option<bool>,
    },
    /// The paper's eq. `Rician model` with path loss from the same scenario's LoS formula.
    Parametric {
        /// Rician K-factor, dB. Default 9.
        #[serde(default = "default_k_db")]
        k_factor_db: f64,
        /// Number of NLoS paths L. Default 8.
        #[serde(default = "default_paths")]
        paths: usize,
        /// Mean excess delay of the NLoS paths, s. Default 100 ns.
        #[serde(default = "default_ds")]
        delay_spread_s: f64,
        /// Angular spread of the NLoS paths around the LoS directions, degrees. Default 10.
        #[serde(default = "default_as")]
        angle_spread_deg: f64,
    },
}

fn default_k_db() -> f64 {
    9.0
}
fn default_paths() -> usize {
    8
}
fn default_ds() -> f64 {
    100e-9
}
fn default_as() -> f64 {
    10.0
}

impl Default for ChannelModel {
    fn default() -> Self {
        ChannelModel::Tr38901 {
            scenario: Scenario::UmaAv,
            aerial_model: AerialFastFading::ModifiedLsp,
            force_los: None,
        }
    }
}

/// Hovering drift: an Ornstein–Uhlenbeck process per axis around the nominal position.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriftConfig {
    /// Stationary standard deviation of the horizontal drift, m. Default 0.5.
    pub horizontal_std_m: f64,
    /// Stationary standard deviation of the vertical drift, m. Default 0.2.
    pub vertical_std_m: f64,
    /// Correlation time of the drift, s. Default 4.
    pub time_constant_s: f64,
}

impl Default for DriftConfig {
    fn default() -> Self {
        Self {
            horizontal_std_m: 0.5,
            vertical_std_m: 0.2,
            time_constant_s: 4.0,
        }
    }
}

/// How each UAV's panel is oriented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum UavPanelOrientation {
    /// Boresight towards the BS from the nominal position (default).
    #[default]
    FacingBs,
    /// Boresight straight down (belly-mounted panel).
    Down,
}

/// Everything the link layer needs; every field has a documented default (`LinkConfig::default()`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// Carrier frequency f_c, Hz. Default 3.5e9 (the paper).
    pub carrier_hz: f64,
    /// Number of subcarriers K. Default 72 (the paper).
    pub subcarriers: usize,
    /// Subcarrier spacing Δf, Hz. Default 15e3 (bandwidth K·Δf = 1.08 MHz).
    pub subcarrier_spacing_hz: f64,
    /// OFDM symbols S per frame. Default 14 (one slot).
    pub symbols: usize,
    /// Time between perception frames, s. Default 0.5 (2 Hz).
    pub frame_interval_s: f64,
    /// Frames per drop (large-scale state redrawn between drops). Default 40.
    pub frames_per_drop: usize,
    /// UAV transmit power P, dBm, spread over the K subcarriers. Default 23 (TR 36.777 UE power).
    pub uav_tx_power_dbm: f64,
    /// Thermal noise density, dBm/Hz. Default −174.
    pub thermal_noise_dbm_hz: f64,
    /// BS receiver noise figure, dB. Default 5 (TR 36.777 evaluation assumption).
    pub noise_figure_db: f64,
    /// BS position, m. Default [−200, 0, 25] (25 m mast, 200 m west of the area centre).
    pub bs_position_m: Vec3,
    /// BS array. Default 2×2 dual-polarised (8 elements).
    pub bs_array: UpaConfig,
    /// BS panel orientation; default (absent) boresight towards the centroid of `uav_positions_m`
    /// ([0, 0, 50] for the default layout).
    pub bs_orientation: Option<Orientation>,
    /// UAV array. Default 2×1 dual-polarised (4 ports).
    pub uav_array: UpaConfig,
    /// UAV panel orientation rule. Default facing the BS.
    pub uav_panel: UavPanelOrientation,
    /// Nominal UAV positions, m. Default four UAVs at 50 m over the corners of a 50 m square centred
    /// in the 100 m × 100 m area.
    pub uav_positions_m: Vec<Vec3>,
    /// Channel model. Default TR 38.901 UMa-AV.
    pub model: ChannelModel,
    /// Hovering drift.
    pub drift: DriftConfig,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            carrier_hz: 3.5e9,
            subcarriers: 72,
            subcarrier_spacing_hz: 15e3,
            symbols: 14,
            frame_interval_s: 0.5,
            frames_per_drop: 40,
            uav_tx_power_dbm: 23.0,
            thermal_noise_dbm_hz: -174.0,
            noise_figure_db: 5.0,
            bs_position_m: [-200.0, 0.0, 25.0],
            bs_array: UpaConfig::bs_default(),
            bs_orientation: None,
            uav_array: UpaConfig::uav_default(),
            uav_panel: UavPanelOrientation::FacingBs,
            uav_positions_m: vec![
                [-25.0, -25.0, 50.0],
                [25.0, -25.0, 50.0],
                [25.0, 25.0, 50.0],
                [-25.0, 25.0, 50.0],
            ],
            model: ChannelModel::default(),
            drift: DriftConfig::default(),
        }
    }
}

/// Largest channel one frame may hold, bytes (1 GiB): 520 times the default frame (4 UAVs × 72
/// subcarriers × 14 symbols × 8 × 4 ports, 2.1 MB), well inside a laptop's memory.
pub const MAX_FRAME_CHANNEL_BYTES: u64 = 1 << 30;

impl LinkConfig {
    /// Bytes of one frame's channel: U·K·S·N_BS·N_UAV complex values of 16 bytes.
    pub fn frame_channel_bytes(&self) -> u64 {
        [
            self.uav_positions_m.len(),
            self.subcarriers,
            self.symbols,
            self.bs_array.ports(),
            self.uav_array.ports(),
        ]
        .iter()
        .fold(16u64, |acc, &n| acc.saturating_mul(n as u64))
    }

    /// Checks every field; the message names the field and the valid range.
    pub fn validate(&self) -> Result<(), LinkError> {
        let bad = |m: String| Err(LinkError::InvalidParameter(m));
        let positive = [
            ("carrier_hz", self.carrier_hz),
            ("subcarrier_spacing_hz", self.subcarrier_spacing_hz),
            ("frame_interval_s", self.frame_interval_s),
            ("drift.time_constant_s", self.drift.time_constant_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be positive and finite, got {v}"));
            }
        }
        for (name, v) in [
            ("uav_tx_power_dbm", self.uav_tx_power_dbm),
            ("thermal_noise_dbm_hz", self.thermal_noise_dbm_hz),
            ("noise_figure_db", self.noise_figure_db),
            ("drift.horizontal_std_m", self.drift.horizontal_std_m),
            ("drift.vertical_std_m", self.drift.vertical_std_m),
        ] {
            if !v.is_finite() {
                return bad(format!("{name} must be finite, got {v}"));
            }
        }
        if self.drift.horizontal_std_m < 0.0 || self.drift.vertical_std_m < 0.0 {
            return bad("drift standard deviations must be ≥ 0".into());
        }
        if !(1..=4096).contains(&self.subcarriers) || !(1..=1024).contains(&self.symbols) {
            return bad(format!(
                "subcarriers must be 1..=4096 and symbols 1..=1024, got {} and {}",
                self.subcarriers, self.symbols
            ));
        }
        if self.frames_per_drop == 0 {
            return bad("frames_per_drop must be ≥ 1".into());
        }
        if self.uav_positions_m.is_empty() || self.uav_positions_m.len() > 64 {
            return bad(format!(
                "need 1..=64 UAV positions, got {}",
                self.uav_positions_m.len()
            ));
        }
        if self.bs_position_m.iter().any(|v| !v.is_finite()) {
            return bad(format!(
                "bs_position_m must be finite, got {:?}",
                self.bs_position_m
            ));
        }
        if let Some(o) = &self.bs_orientation {
            if ![o.bearing_rad, o.downtilt_rad, o.slant_rad]
                .iter()
                .all(|v| v.is_finite())
            {
                return bad(format!("bs_orientation angles must be finite, got {o:?}"));
            }
        }
        self.bs_array.validate()?;
        self.uav_array.validate()?;
        let frame_bytes = self.frame_channel_bytes();
        if frame_bytes > MAX_FRAME_CHANNEL_BYTES {
            return bad(format!(
                "one frame's channel (UAVs {} × subcarriers {} × symbols {} × BS ports {} × UAV \
                 ports {} complex values) would take {:.1} GB, above the {:.1} GB a frame may \
                 hold: use fewer subcarriers, symbols, ports or UAVs",
                self.uav_positions_m.len(),
                self.subcarriers,
                self.symbols,
                self.bs_array.ports(),
                self.uav_array.ports(),
                frame_bytes as f64 / 1e9,
                MAX_FRAME_CHANNEL_BYTES as f64 / 1e9
            ));
        }
        for (u, p) in self.uav_positions_m.iter().enumerate() {
            if p.iter().any(|v| !v.is_finite()) {
                return bad(format!("UAV {u} position must be finite, got {p:?}"));
            }
            if norm(sub(*p, self.bs_position_m)) < 1.0 {
                return bad(format!("UAV {u} is less than 1 m from the BS"));
            }
        }
        if let ChannelModel::Parametric {
            k_factor_db,
            paths,
            delay_spread_s,
            angle_spread_deg,
        } = &self.model
        {
            if !k_factor_db.is_finite() || *paths > 4096 {
                return bad(format!("parametric k_factor_db must be finite and paths ≤ 4096, got {k_factor_db}, {paths}"));
            }
            if !(delay_spread_s.is_finite()
                && *delay_spread_s >= 0.0
                && angle_spread_deg.is_finite()
                && *angle_spread_deg >= 0.0)
            {
                return bad("parametric delay_spread_s and angle_spread_deg must be ≥ 0".into());
            }
        }
        Ok(())
    }

    pub fn bandwidth_hz(&self) -> f64 {
        self.subcarriers as f64 * self.subcarrier_spacing_hz
    }

    /// Transmit power per resource element p = P/K, W.
    pub fn power_per_re_w(&self) -> f64 {
        10f64.powf((self.uav_tx_power_dbm - 30.0) / 10.0) / self.subcarriers as f64
    }

    /// Noise variance per subcarrier σ², W.
    pub fn noise_var_w(&self) -> f64 {
        let dbm = self.thermal_noise_dbm_hz
            + 10.0 * self.subcarrier_spacing_hz.log10()
            + self.noise_figure_db;
        10f64.powf((dbm - 30.0) / 10.0)
    }

    /// The BS panel's orientation: `bs_orientation` if set, else boresight towards the centroid of
    /// the nominal UAV positions (so any layout gets the array gain of a panel facing its UAVs).
    pub fn bs_orientation(&self) -> Orientation {
        self.bs_orientation
            .unwrap_or_else(|| Orientation::facing(self.bs_position_m, self.uav_centroid_m()))
    }

    /// Mean of the nominal UAV positions, m.
    pub fn uav_centroid_m(&self) -> Vec3 {
        let n = self.uav_positions_m.len().max(1) as f64;
        let mut c = [0.0; 3];
        for p in &self.uav_positions_m {
            for i in 0..3 {
                c[i] += p[i] / n;
            }
        }
        c
    }

    fn uav_orientation(&self, u: usize) -> Orientation {
        match self.uav_panel {
            UavPanelOrientation::FacingBs => {
                Orientation::facing(self.uav_positions_m[u], self.bs_position_m)
            }
            UavPanelOrientation::Down => Orientation::new(0.0, std::f64::consts::FRAC_PI_2, 0.0),
        }
    }
}

/// Index of the first entry of `block` with a non-finite part (the check of `UplinkChannel::new`).
/// Each chunk is first tested branch-free, in a form that vectorises over the interleaved parts:
/// x·0 is ±0 for a finite x and NaN otherwise, and a sum of such terms is NaN iff one of them is.
fn first_non_finite(block: &[C64]) -> Option<usize> {
    const CHUNK: usize = 256;
    let poisoned = |chunk: &[C64]| {
        let mut acc = [0.0f64; 8];
        let mut quads = chunk.chunks_exact(4);
        for q in &mut quads {
            for (l, z) in q.iter().enumerate() {
                acc[2 * l] += z.re * 0.0;
                acc[2 * l + 1] += z.im * 0.0;
            }
        }
        let tail = quads
            .remainder()
            .iter()
            .any(|z| !(z.re.is_finite() && z.im.is_finite()));
        tail || acc.iter().any(|a| a.is_nan())
    };
    let chunk = block.chunks(CHUNK).position(poisoned)?;
    let start = chunk * CHUNK;
    block[start..]
        .iter()
        .position(|z| !(z.re.is_finite() && z.im.is_finite()))
        .map(|i| start + i)
}

/// One frame of the multi-UAV uplink.
#[derive(Clone, Debug)]
pub struct Frame {
    /// √p·H for every UAV, `[uav, subcarrier, symbol, rx, tx]`.
    pub channel: UplinkChannel,
    /// Large-scale state of each UAV's link in this drop.
    pub large_scale: Vec<LargeScale>,
    /// Actual UAV positions at the frame (nominal + drift), m.
    pub positions_m: Vec<Vec3>,
}

/// Deterministic generator of frames: frame f is a pure function of (config, seed, f).
#[derive(Clone, Debug)]
pub struct ChannelSimulator {
    config: LinkConfig,
    seed: u64,
}

impl ChannelSimulator {
    pub fn new(config: LinkConfig, seed: u64) -> Result<Self, LinkError> {
        config.validate()?;
        Ok(Self { config, seed })
    }

    pub fn config(&self) -> &LinkConfig {
        &self.config
    }

    /// σ² per subcarrier in the units of the frame's channel (W).
    pub fn noise_var(&self) -> f64 {
        self.config.noise_var_w()
    }

    /// UAV u's displacement from its nominal position at every frame 0..=frame of its drop
    /// (exact OU discretisation: x' = a·x + σ√(1−a²)·N(0,1), a = e^{−Δt/τ}; starts stationary).
    fn drift_path(&self, drop: usize, u: usize, frames: usize) -> Vec<Vec3> {
        let d = &self.config.drift;
        let a = (-self.config.frame_interval_s / d.time_constant_s).exp();
        let b = (1.0 - a * a).sqrt();
        let mut rng = stream(self.seed, "drift", &[drop as u64, u as u64]);
        let std = [d.horizontal_std_m, d.horizontal_std_m, d.vertical_std_m];
        let mut x = [0.0; 3];
        for (i, v) in x.iter_mut().enumerate() {
            let n: f64 = StandardNormal.sample(&mut rng);
            *v = std[i] * n;
        }
        let mut out = vec![x];
        for _ in 0..frames {
            for (i, v) in x.iter_mut().enumerate() {
                let n: f64 = StandardNormal.sample(&mut rng);
                *v = a * *v + std[i] * b * n;
            }
            out.push(x);
        }
        out
    }

    /// Rays of UAV u's clustered link in `drop` (drawn at the nominal position) and its
    /// large-scale state (an error for the parametric model, which has no rays).
    pub fn link_rays(&self, drop: usize, u: usize) -> Result<(Vec<Ray>, LargeScale), LinkError> {
        let c = &self.config;
        let mut rng = stream(self.seed, "link", &[drop as u64, u as u64]);
        let geometry = LinkGeometry {
            bs_position_m: c.bs_position_m,
            ue_position_m: c.uav_positions_m[u],
            carrier_hz: c.carrier_hz,
        };
        match &c.model {
            ChannelModel::Tr38901 {
                scenario,
                aerial_model,
                force_los,
            } => {
                let opts = ClusterOptions {
                    force_los: *force_los,
                    apply_pathloss: true,
                    aerial_model: *aerial_model,
                };
                let link = tr38901::generate_link(*scenario, &geometry, &opts, &mut rng)?;
                Ok((link.rays, link.large_scale))
            }
            ChannelModel::Parametric { .. } => Err(LinkError::InvalidParameter(
                "parametric links have no clustered rays".into(),
            )),
        }
    }

    /// Arrays, orientations and carrier of UAV u's link.
    pub fn link_ends(&self, u: usize) -> LinkEnds<'_> {
        let c = &self.config;
        LinkEnds {
            bs_array: &c.bs_array,
            bs_orientation: c.bs_orientation(),
            ue_array: &c.uav_array,
            ue_orientation: c.uav_orientation(u),
            carrier_hz: c.carrier_hz,
        }
    }

    /// Frame `f` (drop f / frames_per_drop).
    pub fn frame(&self, f: usize) -> Result<Frame, LinkError> {
        let c = &self.config;
        let (drop, within) = (f / c.frames_per_drop, f % c.frames_per_drop);
        let offsets = subcarrier_offsets_hz(c.subcarriers, c.subcarrier_spacing_hz);
        let times = symbol_times_s(c.symbols, c.subcarrier_spacing_hz);
        let amp = c.power_per_re_w().sqrt();
        // Every UAV writes its √p·H straight into its block of the frame.
        let per_uav = c.subcarriers * c.symbols * c.bs_array.ports() * c.uav_array.ports();
        let mut data = vec![C64::new(0.0, 0.0); per_uav * c.uav_positions_m.len()];
        type UavState = Result<(LargeScale, Vec3, Option<usize>), LinkError>;
        let states: Vec<UavState> = data
            .par_chunks_mut(per_uav)
            .enumerate()
            .map(|(u, block)| {
                let path = self.drift_path(drop, u, within + 1);
                let (x0, x1) = (path[within], path[within + 1]);
                // Velocity of the drift between this frame and the next gives the within-frame motion.
                let v: Vec3 = std::array::from_fn(|i| (x1[i] - x0[i]) / c.frame_interval_s);
                let displacement: Vec<Vec3> = times
                    .iter()
                    .map(|t| std::array::from_fn(|i| x0[i] + v[i] * t))
                    .collect();
                let position = std::array::from_fn(|i| c.uav_positions_m[u][i] + x0[i]);
                let ls = match &c.model {
                    ChannelModel::Parametric { .. } => {
                        let (h, ls) = self.parametric_link(drop, u, &offsets, &times, x0)?;
                        if h.len() != per_uav {
                            return Err(LinkError::Shape(format!(
                                "UAV {u}: {} channel values, expected {per_uav}",
                                h.len()
                            )));
                        }
                        for (o, x) in block.iter_mut().zip(h) {
                            *o = x * amp;
                        }
                        ls
                    }
                    _ => {
                        let (rays, ls) = self.link_rays(drop, u)?;
                        let ends = self.link_ends(u);
                        frequency_response_into(
                            &rays,
                            &ends,
                            &offsets,
                            &times,
                            &displacement,
                            amp,
                            block,
                            true,
                        );
                        ls
                    }
                };
                Ok((ls, position, first_non_finite(block)))
            })
            .collect();
        let mut large_scale = Vec::new();
        let mut positions_m = Vec::new();
        let mut non_finite = None;
        for (u, r) in states.into_iter().enumerate() {
            let (ls, p, bad) = r?;
            large_scale.push(ls);
            positions_m.push(p);
            if let (None, Some(i)) = (non_finite, bad) {
                non_finite = Some(u * per_uav + i);
            }
        }
        // The checks of `UplinkChannel::new`, done above: the shape is valid (every axis ≥ 1 and
        // the size within MAX_FRAME_CHANNEL_BYTES, by `LinkConfig::validate`) and every entry is
        // finite (checked per UAV, in parallel; the same error for the same first entry).
        if let Some(i) = non_finite {
            return Err(LinkError::NonFinite(format!("channel entry {i}")));
        }
        let channel = UplinkChannel {
            uavs: c.uav_positions_m.len(),
            subcarriers: c.subcarriers,
            symbols: c.symbols,
            rx: c.bs_array.ports(),
            tx: c.uav_array.ports(),
            data,
        };
        Ok(Frame {
            channel,
            large_scale,
            positions_m,
        })
    }

    /// The paper's parametric link: LoS path loss of the UMa-AV formula, the Rician mix of
    /// [`ParametricChannel`], and the drift as the LoS path's phase rotation.
    fn parametric_link(
        &self,
        drop: usize,
        u: usize,
        offsets: &[f64],
        times: &[f64],
        x0: Vec3,
    ) -> Result<(Vec<C64>, LargeScale), LinkError> {
        let c = &self.config;
        let ChannelModel::Parametric {
            k_factor_db,
            paths,
            delay_spread_s,
            angle_spread_deg,
        } = &c.model
        else {
            return Err(LinkError::InvalidParameter("not a parametric model".into()));
        };
        let mut rng = stream(self.seed, "link", &[drop as u64, u as u64]);
        let uav = c.uav_positions_m[u];
        let to_uav = sub(uav, c.bs_position_m);
        let aoa = Direction::from_vector(to_uav);
        let aod = Direction::from_vector(sub(c.bs_position_m, uav));
        let wavelength = crate::geometry::SPEED_OF_LIGHT_M_S / c.carrier_hz;
        // Hovering speed sets the Doppler range.
        let max_doppler = (c.drift.horizontal_std_m / c.drift.time_constant_s) / wavelength;
        let mut ch = ParametricChannel::random(
            &mut rng,
            aoa,
            aod,
            *k_factor_db,
            *paths,
            *delay_spread_s,
            angle_spread_deg.to_radians(),
            max_doppler,
            10.0,
        )?;
        let d3d = norm(to_uav);
        let d2d = (to_uav[0].powi(2) + to_uav[1].powi(2)).sqrt();
        let pl = tr38901::pathloss_db(
            Scenario::UmaAv,
            true,
            d2d,
            d3d,
            c.bs_position_m[2],
            uav[2],
            c.carrier_hz,
        )?;
        let gain = 10f64.powf(-pl / 20.0);
        // The drift moves the UAV along the LoS direction by r̂·Δx: a common phase on every path.
        let r_ue = aod.unit_vector();
        let shift = crate::geometry::dot(r_ue, x0);
        let phase = C64::from_polar(gain, 2.0 * std::f64::consts::PI * shift / wavelength);
        ch.los.gain *= phase;
        ch.nlos.iter_mut().for_each(|p| p.gain *= phase);
        let h = ch.frequency_response(&c.bs_array, &c.uav_array, offsets, times);
        Ok((
            h,
            LargeScale {
                los: true,
                los_probability: 1.0,
                pathloss_db: pl,
                shadow_fading_db: 0.0,
                k_factor_db: Some(*k_factor_db),
                delay_spread_s: *delay_spread_s,
                asd_deg: *angle_spread_deg,
                asa_deg: *angle_spread_deg,
                zsd_deg: *angle_spread_deg,
                zsa_deg: *angle_spread_deg,
                num_clusters: *paths,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bs_faces_the_uav_centroid_by_default() {
        let default = LinkConfig::default();
        assert_eq!(default.uav_centroid_m(), [0.0, 0.0, 50.0]);
        assert_eq!(
            default.bs_orientation(),
            Orientation::facing(default.bs_position_m, [0.0, 0.0, 50.0])
        );
        // Another layout: the boresight follows the UAVs, not [0, 0, 50].
        let moved = LinkConfig {
            uav_positions_m: vec![[300.0, 200.0, 60.0], [340.0, 240.0, 40.0]],
            ..LinkConfig::default()
        };
        let o = moved.bs_orientation();
        let want = Orientation::facing(moved.bs_position_m, [320.0, 220.0, 50.0]);
        assert_eq!(o, want);
        assert_ne!(o, default.bs_orientation());
        // An explicit orientation wins.
        let fixed = Orientation::new(0.1, 0.2, 0.0);
        let explicit = LinkConfig {
            bs_orientation: Some(fixed),
            ..moved
        };
        assert_eq!(explicit.bs_orientation(), fixed);
    }

    #[test]
    fn link_budget_numbers() {
        let c = LinkConfig::default();
        // −174 + 10·log10(15 kHz) + 5 = −127.24 dBm.
        let want = 10f64.powf((-174.0 + 10.0 * 15e3f64.log10() + 5.0 - 30.0) / 10.0);
        assert!((c.noise_var_w() / want - 1.0).abs() < 1e-12);
        assert!((c.power_per_re_w() - 0.19952623149688797 / 72.0).abs() < 1e-15);
        assert!((c.bandwidth_hz() - 1.08e6).abs() < 1e-6);
    }

    #[test]
    fn invalid_configs_are_rejected() {
        let c = LinkConfig {
            carrier_hz: -1.0,
            ..LinkConfig::default()
        };
        assert!(c.validate().is_err());
        let mut c = LinkConfig::default();
        c.uav_positions_m.clear();
        assert!(c.validate().is_err());
        let mut c = LinkConfig::default();
        c.drift.horizontal_std_m = f64::NAN;
        assert!(c.validate().is_err());
    }

    fn correlation(a: &[C64], b: &[C64]) -> f64 {
        let ab: C64 = a.iter().zip(b).map(|(x, y)| x.conj() * y).sum();
        let na: f64 = a.iter().map(|x| x.norm_sqr()).sum();
        let nb: f64 = b.iter().map(|x| x.norm_sqr()).sum();
        ab.norm() / (na * nb).sqrt()
    }

    #[test]
    fn frames_are_reproducible_and_correlated_within_a_drop() {
        let cfg = LinkConfig {
            subcarriers: 12,
            symbols: 2,
            frames_per_drop: 3,
            ..LinkConfig::default()
        };
        let sim = ChannelSimulator::new(cfg, 7).unwrap();
        let f0 = sim.frame(0).unwrap().channel;
        assert_eq!(f0.data, sim.frame(0).unwrap().channel.data);
        let f1 = sim.frame(1).unwrap().channel;
        let f3 = sim.frame(3).unwrap().channel;
        // Mean over UAVs of the correlation of each UAV's channel between two frames.
        let per_uav = |a: &UplinkChannel, b: &UplinkChannel| {
            let n = a.data.len() / a.uavs;
            (0..a.uavs)
                .map(|u| correlation(&a.data[u * n..(u + 1) * n], &b.data[u * n..(u + 1) * n]))
                .sum::<f64>()
                / a.uavs as f64
        };
        // 0.5 s of drift moves a UAV by ≈ 0.24 m per axis (≈ 3 wavelengths at 3.5 GHz): the
        // scattered part decorrelates, the LoS part and the large-scale state persist. A new drop
        // is an independent draw.
        let next = per_uav(&f0, &f1);
        assert!(next > 0.5 && next < 1.0 - 1e-9, "{next}");
        assert!(per_uav(&f0, &f3) < next);
        // The large-scale state is shared within a drop.
        assert_eq!(
            sim.frame(0).unwrap().large_scale,
            sim.frame(2).unwrap().large_scale
        );
    }

    #[test]
    fn frame_blocks_are_each_uavs_scaled_frequency_response() {
        let cfg = LinkConfig {
            frames_per_drop: 4,
            ..LinkConfig::default()
        };
        let sim = ChannelSimulator::new(cfg.clone(), 11).unwrap();
        let offsets = subcarrier_offsets_hz(cfg.subcarriers, cfg.subcarrier_spacing_hz);
        let times = symbol_times_s(cfg.symbols, cfg.subcarrier_spacing_hz);
        let amp = cfg.power_per_re_w().sqrt();
        for f in [0, 6] {
            let (drop, within) = (f / 4, f % 4);
            let frame = sim.frame(f).unwrap();
            let n = frame.channel.data.len() / frame.channel.uavs;
            for u in 0..cfg.uav_positions_m.len() {
                // The frame as first written: per UAV, the synthesis, then √p.
                let path = sim.drift_path(drop, u, within + 1);
                let (x0, x1) = (path[within], path[within + 1]);
                let v: Vec3 = std::array::from_fn(|i| (x1[i] - x0[i]) / cfg.frame_interval_s);
                let displacement: Vec<Vec3> = times
                    .iter()
                    .map(|t| std::array::from_fn(|i| x0[i] + v[i] * t))
                    .collect();
                let (rays, _) = sim.link_rays(drop, u).unwrap();
                let mut h = crate::path::frequency_response(
                    &rays,
                    &sim.link_ends(u),
                    &offsets,
                    &times,
                    &displacement,
                );
                h.iter_mut().for_each(|x| *x *= amp);
                let got = &frame.channel.data[u * n..(u + 1) * n];
                assert!(
                    got.iter()
                        .zip(&h)
                        .all(|(a, b)| a.re.to_bits() == b.re.to_bits()
                            && a.im.to_bits() == b.im.to_bits()),
                    "frame {f}, UAV {u}"
                );
            }
        }
    }

    #[test]
    fn non_finite_channels_are_an_error() {
        let mut block = vec![C64::new(1.0, -2.0); 1000];
        assert_eq!(first_non_finite(&block), None);
        block[700].im = f64::NAN;
        block[900].re = f64::INFINITY;
        assert_eq!(first_non_finite(&block), Some(700));
        block[3].re = f64::NEG_INFINITY;
        assert_eq!(first_non_finite(&block), Some(3));
        assert_eq!(first_non_finite(&[]), None);
        // A transmit power whose watts overflow: √p = ∞, every entry is ∞ or NaN.
        let cfg = LinkConfig {
            subcarriers: 4,
            symbols: 1,
            uav_tx_power_dbm: 4000.0,
            ..LinkConfig::default()
        };
        let sim = ChannelSimulator::new(cfg, 1).unwrap();
        match sim.frame(0) {
            Err(LinkError::NonFinite(m)) => assert_eq!(m, "channel entry 0"),
            other => panic!("expected a non-finite error, got {other:?}"),
        }
    }

    #[test]
    fn parametric_model_runs_and_has_the_los_pathloss() {
        let cfg = LinkConfig {
            subcarriers: 4,
            symbols: 1,
            model: ChannelModel::Parametric {
                k_factor_db: 9.0,
                paths: 4,
                delay_spread_s: 1e-7,
                angle_spread_deg: 5.0,
            },
            ..LinkConfig::default()
        };
        let sim = ChannelSimulator::new(cfg.clone(), 1).unwrap();
        let fr = sim.frame(0).unwrap();
        assert!(fr.large_scale.iter().all(|l| l.los && l.pathloss_db > 60.0));
        assert_eq!(fr.channel.rx, 8);
        assert_eq!(fr.channel.tx, 4);
    }
}
