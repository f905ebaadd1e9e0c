//! The joint discrete action of the Q-network: which UAVs send (eq. `UAV selection`) and the
//! Top-K ratio κ_u of each selected UAV from a finite set 𝕂 (eq. `TopK selection`).
//!
//! Every UAV takes one of N_κ + 1 "digits": 0 = not selected (a_u = 0), d ≥ 1 = selected with
//! κ_u = 𝕂[d − 1]. The all-zero assignment (no UAV) is excluded, so the action index is the
//! base-(N_κ + 1) number of the digits (UAV 0 most significant) minus one, and
//!
//! |A| = Σ_{n=1}^{U} C(U, n)·N_κⁿ = (N_κ + 1)^U − 1   (4 UAVs, 3 levels: 255).

use serde::{Deserialize, Serialize};

use crate::OptError;

/// Largest supported action space (the Q-network has one output per action).
pub const MAX_ACTIONS: usize = 1 << 16;

/// One joint action: the selected UAVs (ascending) and the κ level index of each.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Action {
    /// Selected UAVs (a_u = 1), ascending.
    pub uavs: Vec<usize>,
    /// Index into the κ set of each selected UAV, same order as `uavs`.
    pub levels: Vec<usize>,
}

/// The action space of U UAVs and the κ set 𝕂.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionSpace {
    /// Number of UAVs U.
    pub uavs: usize,
    /// The κ set 𝕂, ascending, each in (0, 1].
    pub kappas: Vec<f64>,
}

impl ActionSpace {
    /// Checks U ≥ 1, a non-empty ascending κ set in (0, 1] and |A| ≤ [`MAX_ACTIONS`].
    pub fn new(uavs: usize, kappas: Vec<f64>) -> Result<Self, OptError> {
        if uavs == 0 {
            return Err(OptError::Invalid(
                "the action space needs at least one UAV".into(),
            ));
        }
        if kappas.is_empty() {
            return Err(OptError::Invalid("the κ set is empty".into()));
        }
        if let Some(k) = kappas
            .iter()
            .find(|k| !(k.is_finite() && **k > 0.0 && **k <= 1.0))
        {
            return Err(OptError::Invalid(format!("κ = {k} is outside (0, 1]")));
        }
        if kappas.windows(2).any(|w| w[0] >= w[1]) {
            return Err(OptError::Invalid(format!(
                "the κ set must be strictly ascending, got {kappas:?}"
            )));
        }
        let count = (0..uavs).try_fold(1usize, |acc, _| acc.checked_mul(kappas.len() + 1));
        match count {
            Some(c) if c - 1 <= MAX_ACTIONS => Ok(Self { uavs, kappas }),
            _ => Err(OptError::Invalid(format!(
                "{uavs} UAVs × {} κ levels give more than {MAX_ACTIONS} joint actions",
                kappas.len()
            ))),
        }
    }

    /// Number of joint actions (N_κ + 1)^U − 1.
    pub fn len(&self) -> usize {
        (self.kappas.len() + 1).pow(self.uavs as u32) - 1
    }

    /// Always false: an action space has at least one action.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The action of an index.
    pub fn action(&self, index: usize) -> Result<Action, OptError> {
        if index >= self.len() {
            return Err(OptError::Invalid(format!(
                "action index {index} out of range (0..{})",
                self.len()
            )));
        }
        let base = self.kappas.len() + 1;
        let mut rest = index + 1;
        let mut digits = vec![0usize; self.uavs];
        for d in digits.iter_mut().rev() {
            *d = rest % base;
            rest /= base;
        }
        let (uavs, levels) = digits
            .iter()
            .enumerate()
            .filter(|(_, &d)| d > 0)
            .map(|(u, &d)| (u, d - 1))
            .unzip();
        Ok(Action { uavs, levels })
    }

    /// Every action, in index order.
    pub fn actions(&self) -> Vec<Action> {
        (0..self.len())
            .map(|i| self.action(i).expect("index in range"))
            .collect()
    }

    /// The index of an action.
    pub fn index(&self, a: &Action) -> Result<usize, OptError> {
        if a.uavs.is_empty() || a.uavs.len() != a.levels.len() {
            return Err(OptError::Invalid(format!(
                "an action needs ≥ 1 UAV and one κ level per UAV, got {:?} / {:?}",
                a.uavs, a.levels
            )));
        }
        let mut digits = vec![0usize; self.uavs];
        for (i, (&u, &l)) in a.uavs.iter().zip(&a.levels).enumerate() {
            if u >= self.uavs || (i > 0 && a.uavs[i - 1] >= u) {
                return Err(OptError::Invalid(format!(
                    "UAVs must be ascending and below {}, got {:?}",
                    self.uavs, a.uavs
                )));
            }
            if l >= self.kappas.len() {
                return Err(OptError::Invalid(format!(
                    "κ level {l} out of range (the set has {})",
                    self.kappas.len()
                )));
            }
            digits[u] = l + 1;
        }
        let base = self.kappas.len() + 1;
        Ok(digits.iter().fold(0usize, |acc, &d| acc * base + d) - 1)
    }

    /// The action selecting `uavs` with κ level `level` for each.
    pub fn uniform(&self, uavs: &[usize], level: usize) -> Result<usize, OptError> {
        self.index(&Action {
            uavs: uavs.to_vec(),
            levels: vec![level; uavs.len()],
        })
    }

    /// κ_u of every selected UAV of an action.
    pub fn kappas_of(&self, a: &Action) -> Vec<f64> {
        a.levels.iter().map(|&l| self.kappas[l]).collect()
    }

    /// Parses a κ list such as `0.05,0.15,0.25`.
    pub fn parse_kappas(text: &str) -> Result<Vec<f64>, OptError> {
        text.split(',')
            .map(str::trim)
            .enumerate()
            .map(|(i, s)| {
                if s.is_empty() {
                    return Err(OptError::Invalid(format!(
                        "κ list {text:?}: item {} is empty (a stray comma?)",
                        i + 1
                    )));
                }
                match s.parse::<f64>() {
                    Ok(k) if k.is_finite() => Ok(k),
                    _ => Err(OptError::Invalid(format!(
                        "κ list: {s:?} is not a finite number"
                    ))),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn binomial(n: usize, k: usize) -> usize {
        (0..k).fold(1, |acc, i| acc * (n - i) / (i + 1))
    }

    #[test]
    fn kappa_lists_reject_empty_items_and_non_numbers() {
        assert_eq!(
            ActionSpace::parse_kappas("0.05, 0.15,0.25").unwrap(),
            vec![0.05, 0.15, 0.25]
        );
        for bad in [
            "0.1,,0.2", "0.1,", ",0.1", "", "0.1,nan", "0.1,inf", "0.1,x",
        ] {
            assert!(ActionSpace::parse_kappas(bad).is_err(), "{bad:?}");
        }
        let e = ActionSpace::parse_kappas("0.1,,0.2")
            .unwrap_err()
            .to_string();
        assert!(e.contains("item 2 is empty"), "{e}");
    }

    #[test]
    fn count_is_the_papers_sum() {
        for u in 1..=5 {
            for nk in 1usize..=4 {
                let space =
                    ActionSpace::new(u, (1..=nk).map(|i| i as f64 / 10.0).collect()).unwrap();
                let paper: usize = (1..=u).map(|n| binomial(u, n) * nk.pow(n as u32)).sum();
                assert_eq!(space.len(), paper, "U = {u}, N = {nk}");
            }
        }
        assert_eq!(
            ActionSpace::new(4, vec![0.05, 0.15, 0.25]).unwrap().len(),
            255
        );
    }

    #[test]
    fn index_is_a_bijection() {
        let space = ActionSpace::new(4, vec![0.05, 0.15, 0.25]).unwrap();
        let mut seen = std::collections::HashSet::new();
        for i in 0..space.len() {
            let a = space.action(i).unwrap();
            assert!(!a.uavs.is_empty());
            assert!(a.uavs.windows(2).all(|w| w[0] < w[1]));
            assert_eq!(space.index(&a).unwrap(), i);
            assert!(seen.insert(a));
        }
        // Every (subset, κ-vector) appears: count per subset size is C(4, n)·3ⁿ.
        for n in 1..=4 {
            let c = seen.iter().filter(|a| a.uavs.len() == n).count();
            assert_eq!(c, binomial(4, n) * 3usize.pow(n as u32));
        }
        assert!(space.action(255).is_err());
    }

    #[test]
    fn bad_spaces_and_actions_are_errors() {
        assert!(ActionSpace::new(0, vec![0.1]).is_err());
        assert!(ActionSpace::new(4, vec![]).is_err());
        assert!(ActionSpace::new(4, vec![0.2, 0.1]).is_err());
        assert!(ActionSpace::new(4, vec![0.0, 0.1]).is_err());
        assert!(ActionSpace::new(4, vec![f64::NAN]).is_err());
        assert!(ActionSpace::new(64, vec![0.1, 0.2]).is_err());
        let space = ActionSpace::new(4, vec![0.05, 0.15, 0.25]).unwrap();
        let bad =
            |uavs: Vec<usize>, levels: Vec<usize>| space.index(&Action { uavs, levels }).is_err();
        assert!(bad(vec![], vec![]));
        assert!(bad(vec![4], vec![0]));
        assert!(bad(vec![1, 0], vec![0, 0]));
        assert!(bad(vec![0], vec![3]));
        assert!(bad(vec![0, 1], vec![0]));
    }
}
