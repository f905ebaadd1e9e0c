//! TS 38.214 §5.2.2.2.1 Type-I single-panel codebook, rank 1, codebookMode 1 (the paper's Remark 1,
//! eq. `B1`–`B6`).
//!
//! For P = 2·N1·N2 ≥ 4 ports with oversampling (O1, O2):
//! u_m[n2] = e^{j2π m n2 /(O2 N2)},  v_{l,m}[n1·N2 + n2] = e^{j2π l n1 /(O1 N1)} · u_m[n2],
//! φ_n = e^{jπ n/2},  W_{l,m,n} = [v_{l,m}; φ_n v_{l,m}] / √P,
//! with l = i11 ∈ 0..N1·O1, m = i12 ∈ 0..N2·O2, n = i2 ∈ 0..4 (Table 5.2.2.2.1-5, υ = 1).
//! For P = 2 ports (Table 5.2.2.2.1-1, υ = 1): W_n = [1, φ_n]ᵀ / √2, n ∈ 0..4.
//! Supported (N1, N2) follow Table 5.2.2.2.1-2 by default; other shapes are allowed with
//! `allow_nonstandard` for experiments. Every codeword has unit norm (constraint `o1c`).

use crate::{LinkError, C64};
use serde::{Deserialize, Serialize};

/// Codebook configuration (the RRC parameters n1-n2 and the oversampling of Table 5.2.2.2.1-2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CodebookConfig {
    /// N1 (first dimension; 1 for 2 ports).
    pub n1: usize,
    /// N2 (second dimension; 1 for 2 ports).
    pub n2: usize,
    /// O1 (4 for P ≥ 4; 1 for 2 ports).
    pub o1: usize,
    /// O2 (4 when N2 > 1, else 1).
    pub o2: usize,
}

/// (N1, N2) pairs of TS 38.214 Table 5.2.2.2.1-2 (P ≥ 4); all use O1 = 4 and O2 = 4 (or 1 if N2 = 1).
pub const STANDARD_N1_N2: &[(usize, usize)] = &[
    (2, 1),
    (2, 2),
    (4, 1),
    (3, 2),
    (6, 1),
    (4, 2),
    (8, 1),
    (4, 3),
    (6, 2),
    (12, 1),
    (4, 4),
    (8, 2),
    (16, 1),
];

/// Sanity limits of a (non-standard) codebook configuration, far above TS 38.214's largest
/// (32 ports, N1·O1 ≤ 64): antenna elements per panel side N1, N2.
pub const MAX_PANEL_SIDE: usize = 32;
/// Oversampling O1, O2.
pub const MAX_OVERSAMPLING: usize = 1024;
/// Ports P = 2·N1·N2.
pub const MAX_PORTS: usize = 64;
/// DFT beams along one axis, N·O.
pub const MAX_BEAMS_PER_AXIS: usize = 1024;
/// DFT beams in all, N1·O1·N2·O2 (each with its co-phasings: the codebook's memory bound).
pub const MAX_BEAMS: usize = 16384;

impl CodebookConfig {
    /// The standard configuration for `ports` (the first (N1, N2) of Table 5.2.2.2.1-2 for that P).
    pub fn for_ports(ports: usize) -> Result<Self, LinkError> {
        if ports == 2 {
            return Ok(Self::two_port());
        }
        STANDARD_N1_N2
            .iter()
            .find(|(a, b)| 2 * a * b == ports)
            .map(|&(n1, n2)| Self::standard(n1, n2))
            .ok_or_else(|| {
                LinkError::InvalidParameter(format!(
                    "no Type-I single-panel configuration has {ports} ports (2, 4, 8, 12, 16, 24, 32)"
                ))
            })
    }

    pub fn two_port() -> Self {
        Self {
            n1: 1,
            n2: 1,
            o1: 1,
            o2: 1,
        }
    }

    /// (N1, N2) with the standard oversampling O1 = 4, O2 = 4 (1 when N2 = 1).
    pub fn standard(n1: usize, n2: usize) -> Self {
        Self {
            n1,
            n2,
            o1: 4,
            o2: if n2 > 1 { 4 } else { 1 },
        }
    }

    pub fn ports(&self) -> usize {
        2 * self.n1 * self.n2
    }

    fn is_two_port(&self) -> bool {
        self.n1 == 1 && self.n2 == 1
    }

    /// Checks the configuration against Table 5.2.2.2.1-2 (or only for sanity if `allow_nonstandard`).
    pub fn validate(&self, allow_nonstandard: bool) -> Result<(), LinkError> {
        let bad = |m: String| Err(LinkError::InvalidParameter(m));
        if self.n1 == 0 || self.n2 == 0 || self.o1 == 0 || self.o2 == 0 {
            return bad(format!("codebook dimensions must be ≥ 1, got {self:?}"));
        }
        if [self.n1, self.n2].iter().any(|&n| n > MAX_PANEL_SIDE)
            || [self.o1, self.o2].iter().any(|&o| o > MAX_OVERSAMPLING)
            || self.ports() > MAX_PORTS
            || self.n1 * self.o1 > MAX_BEAMS_PER_AXIS
            || self.n2 * self.o2 > MAX_BEAMS_PER_AXIS
            || self.n1 * self.o1 * self.n2 * self.o2 > MAX_BEAMS
        {
            return bad(format!("codebook {self:?} is too large"));
        }
        if allow_nonstandard || self.is_two_port() && self.o1 == 1 && self.o2 == 1 {
            return Ok(());
        }
        if !STANDARD_N1_N2.contains(&(self.n1, self.n2)) {
            return bad(format!(
                "(N1, N2) = ({}, {}) is not in TS 38.214 Table 5.2.2.2.1-2",
                self.n1, self.n2
            ));
        }
        let o2 = if self.n2 > 1 { 4 } else { 1 };
        if self.o1 != 4 || self.o2 != o2 {
            return bad(format!(
                "(O1, O2) must be (4, {o2}) for (N1, N2) = ({}, {})",
                self.n1, self.n2
            ));
        }
        Ok(())
    }
}

/// One codeword with its PMI.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Codeword {
    pub i11: usize,
    pub i12: usize,
    pub i2: usize,
    /// Precoder W ∈ C^P (unit norm).
    pub w: Vec<C64>,
}

/// The rank-1 codebook: every (i11, i12, i2), ordered with i11 outermost and i2 innermost, so that
/// flat index = (i11·N2·O2 + i12)·4 + i2.
#[derive(Clone, Debug, PartialEq)]
pub struct Codebook {
    pub config: CodebookConfig,
    pub codewords: Vec<Codeword>,
}

impl Codebook {
    /// Builds the codebook, the precoder set P_tx of constraint `o1b`.
    ///
    /// The paper's Remark 1 with N_x = N1, N_y = N2, n_x = i11, n_y = i12, m = i2: the DFT
    /// vectors C_{n_x}, C_{n_y} (eqs. `B1`, `B2`), the co-phasing ψ_m = e^{jπm/2} (eq. `B4`),
    /// v = C_{n_x} ⊗ C_{n_y} (eq. `B5`, n2 fastest) and W = [v; ψ_m v]/√(2·N1·N2) (eq. `B6`, i.e.
    /// the block form with W_adj of eqs. `B2`, `B3`). Every codeword has unit norm (constraint
    /// `o1c`). The 2-port case (TS 38.214 Table 5.2.2.2.1-1) has no DFT part.
    pub fn new(config: CodebookConfig) -> Result<Self, LinkError> {
        config.validate(true)?;
        let p = config.ports();
        let scale = 1.0 / (p as f64).sqrt();
        let two_pi = 2.0 * std::f64::consts::PI;
        let phi = |n: usize| C64::from_polar(1.0, std::f64::consts::FRAC_PI_2 * n as f64);
        let mut codewords = Vec::new();
        for i11 in 0..config.n1 * config.o1 {
            for i12 in 0..config.n2 * config.o2 {
                let v: Vec<C64> = (0..config.n1)
                    .flat_map(|n1| {
                        (0..config.n2).map(move |n2| {
                            let a = i11 as f64 * n1 as f64 / (config.o1 * config.n1) as f64;
                            let b = i12 as f64 * n2 as f64 / (config.o2 * config.n2) as f64;
                            C64::from_polar(1.0, two_pi * (a + b))
                        })
                    })
                    .collect();
                for i2 in 0..4 {
                    let w = v
                        .iter()
                        .map(|x| x * scale)
                        .chain(v.iter().map(|x| x * phi(i2) * scale))
                        .collect();
                    codewords.push(Codeword { i11, i12, i2, w });
                }
            }
        }
        Ok(Self { config, codewords })
    }

    /// The standard codebook for `ports` antenna ports.
    ///
    /// ```
    /// use bhu_link::codebook::Codebook;
    ///
    /// // 4 ports: (N1, N2) = (2, 1), O1 = 4, so 8 beams (i11) × 4 co-phasings (i2).
    /// let codebook = Codebook::for_ports(4).unwrap();
    /// assert_eq!(codebook.len(), 32);
    /// for c in &codebook.codewords {
    ///     let norm: f64 = c.w.iter().map(|x| x.norm_sqr()).sum();
    ///     assert!((norm - 1.0).abs() < 1e-12);
    /// }
    /// assert!(Codebook::for_ports(3).is_err());
    /// ```
    pub fn for_ports(ports: usize) -> Result<Self, LinkError> {
        Self::new(CodebookConfig::for_ports(ports)?)
    }

    pub fn len(&self) -> usize {
        self.codewords.len()
    }

    pub fn is_empty(&self) -> bool {
        self.codewords.is_empty()
    }

    pub fn ports(&self) -> usize {
        self.config.ports()
    }

    /// Flat index of (i11, i12, i2).
    pub fn index_of(&self, i11: usize, i12: usize, i2: usize) -> Option<usize> {
        let c = &self.config;
        (i11 < c.n1 * c.o1 && i12 < c.n2 * c.o2 && i2 < 4)
            .then(|| (i11 * c.n2 * c.o2 + i12) * 4 + i2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn inner(a: &[C64], b: &[C64]) -> C64 {
        a.iter().zip(b).map(|(x, y)| x.conj() * y).sum()
    }

    #[test]
    fn sizes_match_the_design() {
        assert_eq!(Codebook::for_ports(2).unwrap().len(), 4);
        assert_eq!(Codebook::for_ports(4).unwrap().len(), 32);
        assert_eq!(Codebook::for_ports(8).unwrap().len(), 256);
        assert_eq!(
            Codebook::new(CodebookConfig::standard(4, 1)).unwrap().len(),
            64
        );
        assert!(Codebook::for_ports(6).is_err());
        assert!(CodebookConfig::standard(5, 1).validate(false).is_err());
    }

    #[test]
    fn four_port_codeword_by_hand() {
        // (i11, i12, i2) = (1, 0, 1): v = [1, e^{jπ/4}], φ_1 = j, W = [1, e^{jπ/4}, j, j e^{jπ/4}] / 2.
        let cb = Codebook::for_ports(4).unwrap();
        let k = cb.index_of(1, 0, 1).unwrap();
        let w = &cb.codewords[k].w;
        let e = C64::from_polar(1.0, std::f64::consts::FRAC_PI_4);
        let j = C64::new(0.0, 1.0);
        let want = [C64::new(1.0, 0.0), e, j, j * e].map(|x| x * 0.5);
        for (a, b) in w.iter().zip(want) {
            assert!((a - b).norm() < 1e-12);
        }
    }

    proptest! {
        #[test]
        fn codewords_unit_norm_and_beams_l_l_plus_o1_orthogonal(idx in 0usize..STANDARD_N1_N2.len(), pick in any::<u64>()) {
            let (n1, n2) = STANDARD_N1_N2[idx];
            let cb = Codebook::new(CodebookConfig::standard(n1, n2)).unwrap();
            let c = cb.config;
            let k = (pick as usize) % cb.len();
            let cw = &cb.codewords[k];
            let norm: f64 = cw.w.iter().map(|x| x.norm_sqr()).sum();
            prop_assert!((norm - 1.0).abs() < 1e-12);
            prop_assert_eq!(cb.index_of(cw.i11, cw.i12, cw.i2), Some(k));
            // Beams l and l + O1 (same i12, i2) are orthogonal when N1 > 1.
            if n1 > 1 {
                let l2 = (cw.i11 + c.o1) % (c.n1 * c.o1);
                let other = &cb.codewords[cb.index_of(l2, cw.i12, cw.i2).unwrap()];
                prop_assert!(inner(&cw.w, &other.w).norm() < 1e-12);
            }
            // Co-phasing i2 and i2 + 2 give orthogonal codewords.
            let opp = &cb.codewords[cb.index_of(cw.i11, cw.i12, (cw.i2 + 2) % 4).unwrap()];
            prop_assert!(inner(&cw.w, &opp.w).norm() < 1e-12);
        }
    }
}
