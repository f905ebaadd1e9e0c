//! Multi-user MIMO uplink with a linear MMSE receiver (paper eq. `received signal 2` … `Mean_Rate_UAV`).
//!
//! Effective channel of the selected UAVs (a_u = 1): H_eff = [√p_u H_u W_u]_u ∈ C^{rx×n}.
//! MMSE equaliser (eq. `MMSE q`): G = (H_effᴴ H_eff + σ² I)⁻¹ H_effᴴ.
//! Post-equalisation SINR (eq. `SINR_UAV`):
//! SINR_u = |g_uᴴ h_u|² / (Σ_{u'≠u} |g_uᴴ h_u'|² + σ² ‖g_u‖²) = 1 / [(I + H_effᴴ H_eff / σ²)⁻¹]_uu − 1.
//! Rate (eq. `Mean_Rate_UAV`): R_u = (1/KS) Σ_k Σ_s log₂(1 + SINR_u[k][s]) in bit/s/Hz;
//! throughput R_u·B in bit/s for a bandwidth B; latency L_u = D_u / (R_u·B) in s (eq. `transmission data1`).

use crate::linalg::{CMatrix, Ldl};
use crate::{LinkError, C64};

/// Uplink channel of one frame for every UAV: H_u[k][s] ∈ C^{rx×tx}.
///
/// # Shapes
/// `data` is `[uav, subcarrier, symbol, rx, tx]` in C order.
#[derive(Clone, Debug, PartialEq)]
pub struct UplinkChannel {
    pub uavs: usize,
    pub subcarriers: usize,
    pub symbols: usize,
    pub rx: usize,
    pub tx: usize,
    pub data: Vec<C64>,
}

impl UplinkChannel {
    /// Checks shape and finiteness.
    pub fn new(shape: [usize; 5], data: Vec<C64>) -> Result<Self, LinkError> {
        let [uavs, subcarriers, symbols, rx, tx] = shape;
        let n = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or_else(|| LinkError::Shape(format!("shape {shape:?} overflows")))?;
        if shape.contains(&0) {
            return Err(LinkError::Shape(format!(
                "shape {shape:?} has an empty axis"
            )));
        }
        if data.len() != n {
            return Err(LinkError::Shape(format!(
                "shape {shape:?} needs {n} values, got {}",
                data.len()
            )));
        }
        if let Some(i) = data
            .iter()
            .position(|c| !(c.re.is_finite() && c.im.is_finite()))
        {
            return Err(LinkError::NonFinite(format!("channel entry {i}")));
        }
        Ok(Self {
            uavs,
            subcarriers,
            symbols,
            rx,
            tx,
            data,
        })
    }

    /// Number of resource elements K·S.
    pub fn resource_elements(&self) -> usize {
        self.subcarriers * self.symbols
    }

    /// H_u at resource element `re` = k·S + s, row-major rx × tx.
    #[inline]
    pub fn matrix(&self, uav: usize, re: usize) -> &[C64] {
        let n = self.rx * self.tx;
        let off = (uav * self.resource_elements() + re) * n;
        &self.data[off..off + n]
    }

    /// H_u w at resource element `re`.
    pub fn apply_precoder(&self, uav: usize, re: usize, w: &[C64]) -> Vec<C64> {
        let h = self.matrix(uav, re);
        (0..self.rx)
            .map(|r| (0..self.tx).map(|t| h[r * self.tx + t] * w[t]).sum())
            .collect()
    }

    /// H_eff at resource element `re` for the given (uav, precoder, power) triples.
    ///
    /// This is H_eff = A_b H_b W_b of eq. `received signal 2`, with A_u = a_u I (eq. `uppercase_a`),
    /// the block matrices of eq. `transmit symbol vector` and the stacked form of
    /// eq. `received signal 1`. bhu never forms the block-diagonal H_b, W_b or the 0/1 selector A_b:
    /// column j is √p_u H_u W_u of the j-th listed UAV. A UAV with a_u = 0 is not listed, so it gets
    /// no column, where the paper's H_eff has a zero column. bhu's own callers pass p = 1, because
    /// [`crate::channel::ChannelSimulator::frame`] already returns √p·H.
    pub fn effective(&self, re: usize, users: &[(usize, &[C64], f64)]) -> CMatrix {
        let mut m = CMatrix::zeros(self.rx, users.len());
        for (j, &(u, w, p)) in users.iter().enumerate() {
            let col = self.apply_precoder(u, re, w);
            for (r, v) in col.into_iter().enumerate() {
                m.set(r, j, v * p.sqrt());
            }
        }
        m
    }
}

fn check_noise(noise_var: f64) -> Result<(), LinkError> {
    if !(noise_var.is_finite() && noise_var > 0.0) {
        return Err(LinkError::InvalidParameter(format!(
            "noise variance must be a positive finite number, got {noise_var}"
        )));
    }
    Ok(())
}

/// Per-user MMSE SINR by the closed form 1/[(I + H_effᴴH_eff/σ²)⁻¹]_uu − 1.
///
/// # Shapes
/// `heff`: `[rx, n]`; output `[n]` (linear SINR).
pub fn mmse_sinr(heff: &CMatrix, noise_var: f64) -> Result<Vec<f64>, LinkError> {
    check_noise(noise_var)?;
    if !heff.is_finite() {
        return Err(LinkError::NonFinite("effective channel".into()));
    }
    let ldl = regularised_gram(heff, noise_var)?;
    Ok(ldl
        .inverse_diagonal()
        .into_iter()
        .map(|x| (1.0 / x - 1.0).max(0.0))
        .collect())
}

/// LDLᴴ of I + H_effᴴH_eff/σ².
fn regularised_gram(heff: &CMatrix, noise_var: f64) -> Result<Ldl, LinkError> {
    let mut a = heff.gram();
    for v in a.data.iter_mut() {
        *v /= noise_var;
    }
    for i in 0..a.rows {
        a.data[i * a.cols + i] += 1.0;
    }
    Ldl::new(&a).ok_or_else(|| LinkError::NonFinite("I + HᴴH/σ² is not positive definite".into()))
}

/// MMSE equaliser G = (H_effᴴH_eff + σ²I)⁻¹ H_effᴴ (eqs. `MMSE`, `MMSE q`: the same formula, the
/// second written with H_eff = A_b H_b W_b), `[n, rx]`.
pub fn mmse_equalizer(heff: &CMatrix, noise_var: f64) -> Result<CMatrix, LinkError> {
    check_noise(noise_var)?;
    let mut a = heff.gram();
    for i in 0..a.rows {
        a.data[i * a.cols + i] += noise_var;
    }
    let ldl = Ldl::new(&a).ok_or_else(|| LinkError::NonFinite("HᴴH + σ²I".into()))?;
    Ok(ldl.inverse().matmul(&heff.adjoint()))
}

/// SINR from an explicit equaliser (eq. `SINR_UAV`), the definition the closed form must equal.
///
/// `gh` = G·H_eff is the U×U matrix of eq. `post-equalization vector`; its row u splits x̂_u into
/// the wanted, interference and noise terms of eq. `received signal_MUMIMO`, whose powers form the
/// ratio. Only the powers are computed, no symbols.
pub fn sinr_from_equalizer(g: &CMatrix, heff: &CMatrix, noise_var: f64) -> Vec<f64> {
    let gh = g.matmul(heff);
    (0..heff.cols)
        .map(|u| {
            let signal = gh.at(u, u).norm_sqr();
            let interference: f64 = (0..heff.cols)
                .filter(|&v| v != u)
                .map(|v| gh.at(u, v).norm_sqr())
                .sum();
            let g_norm: f64 = (0..g.cols).map(|r| g.at(u, r).norm_sqr()).sum();
            signal / (interference + noise_var * g_norm)
        })
        .collect()
}

/// MMSE-SIC sum capacity log₂ det(I + H_effᴴH_eff/σ²) in bit/s/Hz.
pub fn sic_sum_rate(heff: &CMatrix, noise_var: f64) -> Result<f64, LinkError> {
    check_noise(noise_var)?;
    Ok(regularised_gram(heff, noise_var)?.ln_det() / std::f64::consts::LN_2)
}

/// log₂(1 + SINR) in bit/s/Hz.
pub fn rate_bps_hz(sinr: f64) -> f64 {
    (1.0 + sinr).log2()
}

/// Per-UAV rates R_u (bit/s/Hz) averaged over every resource element, for precoders `w[j]` and powers
/// `p[j]` of the users `uavs[j]`.
pub fn mean_rates(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
    noise_var: f64,
) -> Result<Vec<f64>, LinkError> {
    let res = per_re_sinr(channel, uavs, precoders, powers, noise_var)?;
    let mut rates = vec![0.0; uavs.len()];
    for sinr in &res {
        for (r, s) in rates.iter_mut().zip(sinr) {
            *r += rate_bps_hz(*s);
        }
    }
    let n = res.len() as f64;
    Ok(rates.into_iter().map(|r| r / n).collect())
}

/// SINR of each user at each resource element, `[K·S][n]`.
///
/// One H_eff per resource element (k, s) of the signal model of eq. `received signal`:
/// y_b[k][s] = Σ_u a_u H_u[k][s] W_u √p_u x_u[k][s] + n_b. The association a_u ∈ {0, 1}
/// (eq. `lowercase_x`, constraint `o1d`) is the list `uavs`: a_u = 1 exactly for the UAVs in it.
/// bhu has one BS, so a_{u,b} is a_u. No symbols x or noise n are drawn: the SINR depends only on
/// H_eff and σ², so the model is evaluated in closed form ([`mmse_sinr`]).
pub fn per_re_sinr(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
    noise_var: f64,
) -> Result<Vec<Vec<f64>>, LinkError> {
    let users = checked_users(channel, uavs, precoders, powers)?;
    (0..channel.resource_elements())
        .map(|re| mmse_sinr(&channel.effective(re, &users), noise_var))
        .collect()
}

/// One selected UAV for [`UplinkChannel::effective`]: its index, precoder and power.
pub(crate) type User<'a> = (usize, &'a [C64], f64);

/// The users of [`UplinkChannel::effective`], after [`check_users`].
pub(crate) fn checked_users<'a>(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&'a [C64]],
    powers: &[f64],
) -> Result<Vec<User<'a>>, LinkError> {
    check_users(channel, uavs, precoders, powers)?;
    Ok(uavs
        .iter()
        .zip(precoders)
        .zip(powers)
        .map(|((&u, &w), &p)| (u, w, p))
        .collect())
}

fn check_users(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
) -> Result<(), LinkError> {
    if uavs.is_empty() {
        return Err(LinkError::InvalidParameter("no UAV selected".into()));
    }
    if precoders.len() != uavs.len() || powers.len() != uavs.len() {
        return Err(LinkError::Shape(format!(
            "{} UAVs but {} precoders and {} powers",
            uavs.len(),
            precoders.len(),
            powers.len()
        )));
    }
    for (i, &u) in uavs.iter().enumerate() {
        if u >= channel.uavs {
            return Err(LinkError::InvalidParameter(format!(
                "UAV index {u} out of range (channel has {} UAVs)",
                channel.uavs
            )));
        }
        if uavs[..i].contains(&u) {
            return Err(LinkError::InvalidParameter(format!(
                "UAV {u} selected twice"
            )));
        }
        if precoders[i].len() != channel.tx {
            return Err(LinkError::Shape(format!(
                "precoder of UAV {u} has {} entries, channel has {} transmit ports",
                precoders[i].len(),
                channel.tx
            )));
        }
        if !(powers[i].is_finite() && powers[i] >= 0.0) {
            return Err(LinkError::InvalidParameter(format!(
                "power of UAV {u} must be finite and ≥ 0, got {}",
                powers[i]
            )));
        }
    }
    Ok(())
}

/// Throughput R_u·B in bit/s.
pub fn throughput_bps(rate_bps_hz: f64, bandwidth_hz: f64) -> f64 {
    rate_bps_hz * bandwidth_hz
}

/// Latency L_u = D_u / (R_u·B) in seconds (∞ when the rate is zero).
pub fn latency_s(bits: f64, rate_bps_hz: f64, bandwidth_hz: f64) -> f64 {
    let t = throughput_bps(rate_bps_hz, bandwidth_hz);
    if t > 0.0 {
        bits / t
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn matrix(rows: usize, cols: usize, v: &[f64]) -> CMatrix {
        CMatrix::from_rows(
            rows,
            cols,
            (0..rows * cols)
                .map(|i| C64::new(v[2 * i], v[2 * i + 1]))
                .collect(),
        )
    }

    #[test]
    fn single_user_sinr_is_matched_filter_snr() {
        // One user: SINR = ‖h‖²/σ² exactly.
        let h = matrix(2, 1, &[1.0, 0.0, 0.0, 2.0]);
        let s = mmse_sinr(&h, 0.5).unwrap();
        assert!((s[0] - 10.0).abs() < 1e-12);
        assert!((sic_sum_rate(&h, 0.5).unwrap() - 11f64.log2()).abs() < 1e-12);
    }

    #[test]
    fn bad_noise_is_an_error() {
        let h = matrix(1, 1, &[1.0, 0.0]);
        assert!(mmse_sinr(&h, -1.0).is_err());
        assert!(mmse_sinr(&h, f64::NAN).is_err());
        assert!(mmse_sinr(&matrix(1, 1, &[f64::NAN, 0.0]), 1.0).is_err());
    }

    proptest! {
        #[test]
        fn closed_form_equals_equalizer_definition(
            rx in 1usize..9, n in 1usize..5,
            vals in proptest::collection::vec(-2.0f64..2.0, 128),
            noise in 0.05f64..5.0,
        ) {
            let h = matrix(rx, n, &vals);
            let closed = mmse_sinr(&h, noise).unwrap();
            let g = mmse_equalizer(&h, noise).unwrap();
            let direct = sinr_from_equalizer(&g, &h, noise);
            for (a, b) in closed.iter().zip(&direct) {
                prop_assert!((a - b).abs() <= 1e-8 * (1.0 + b.abs()), "{} vs {}", a, b);
            }
            // MMSE sum rate never exceeds the MMSE-SIC capacity.
            let mmse: f64 = closed.iter().map(|&s| rate_bps_hz(s)).sum();
            prop_assert!(mmse <= sic_sum_rate(&h, noise).unwrap() + 1e-9);
        }
    }
}
