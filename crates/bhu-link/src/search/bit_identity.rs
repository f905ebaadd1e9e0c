//! Bit-identity of the search against the former walk (the fused leaf kernel the search used before
//! the hoisted cache, the paired leaves and the logarithm filter), kept here verbatim as the
//! reference, for every build of the kernel this CPU can run.

use super::*;
use rand::{Rng, SeedableRng};

/// Rates for leaf codeword `c` with the fused kernel for N = n levels: levels 0..N−1 must be set;
/// level N−1 is computed in registers, one block of [`LANES`] resource elements at a time.
fn leaf_rates<const N: usize>(state: &State, t: &Tables, c: usize, out: &mut [f64]) {
    let j = N - 1;
    let e_len = state.e;
    let n = state.n;
    let at = |r: usize, i: usize, e0: usize| (r * n + i) * e_len + e0;
    let mut prod = [[1.0f64; LANES]; N];
    let mut exps = [[0i64; LANES]; N];
    let mut pairs: [(&[f64], &[f64]); N] = [(&[], &[]); N];
    for (i, p) in pairs.iter_mut().enumerate().take(j) {
        *p = t.pair(i, j, state.choice[i], c);
    }
    let a_jj = t.diag(j, c);
    for (block, e0) in (0..e_len).step_by(LANES).enumerate() {
        let lanes = |v: &[f64], o: usize| -> [f64; LANES] {
            let mut x = [0.0; LANES];
            x.copy_from_slice(&v[o..o + LANES]);
            x
        };
        let mut l_re = [[0.0; LANES]; N];
        let mut l_im = [[0.0; LANES]; N];
        for i in 0..j {
            let (mut v_re, a_im) = (lanes(pairs[i].0, e0), lanes(pairs[i].1, e0));
            let mut v_im = a_im.map(|x| -x);
            for tt in 0..i {
                let (q_re, q_im) = (
                    lanes(&state.q_re, at(i, tt, e0)),
                    lanes(&state.q_im, at(i, tt, e0)),
                );
                for x in 0..LANES {
                    v_re[x] -= l_re[tt][x] * q_re[x] - l_im[tt][x] * q_im[x];
                    v_im[x] -= l_re[tt][x] * q_im[x] + l_im[tt][x] * q_re[x];
                }
            }
            let dinv = lanes(&state.dinv, i * e_len + e0);
            for x in 0..LANES {
                l_re[i][x] = v_re[x] * dinv[x];
                l_im[i][x] = v_im[x] * dinv[x];
            }
        }
        let mut d = lanes(a_jj, e0);
        for tt in 0..j {
            let d_t = lanes(&state.d, tt * e_len + e0);
            for x in 0..LANES {
                d[x] -= d_t[x] * (l_re[tt][x] * l_re[tt][x] + l_im[tt][x] * l_im[tt][x]);
            }
        }
        let dinv = d.map(|v| 1.0 / v.max(1.0));
        for i in 0..j {
            let (mut m_re, mut m_im) = (l_re[i].map(|v| -v), l_im[i].map(|v| -v));
            for tt in i + 1..j {
                let (p_re, p_im) = (
                    lanes(&state.m_re, at(tt, i, e0)),
                    lanes(&state.m_im, at(tt, i, e0)),
                );
                for x in 0..LANES {
                    m_re[x] -= l_re[tt][x] * p_re[x] - l_im[tt][x] * p_im[x];
                    m_im[x] -= l_re[tt][x] * p_im[x] + l_im[tt][x] * p_re[x];
                }
            }
            let s_prev = lanes(&state.s, at(j - 1, i, e0));
            for x in 0..LANES {
                let diag = s_prev[x] + (m_re[x] * m_re[x] + m_im[x] * m_im[x]) * dinv[x];
                prod[i][x] *= diag.max(1e-18);
            }
        }
        for x in 0..LANES {
            prod[j][x] *= dinv[x].max(1e-18);
        }
        // Renormalise every 16 blocks: 16 factors ≥ 1e−18 cannot underflow.
        if block % 16 == 15 {
            for u in 0..N {
                renormalise(&mut prod[u], &mut exps[u]);
            }
        }
    }
    for u in 0..N {
        renormalise(&mut prod[u], &mut exps[u]);
        let mantissa: f64 = prod[u].iter().product();
        let exponent: i64 = exps[u].iter().sum();
        out[u] = -(mantissa.log2() + exponent as f64) / t.res_true as f64;
    }
}

/// The former task: fixes the first `split` codewords and walks all completions with an odometer,
/// the leaf level through [`leaf_rates`] (2 ≤ n ≤ 8) or [`State::rates`].
fn former_task(t: &Tables, objectives: &[Objective], split: usize, task: usize) -> Vec<Best> {
    let (n, nc) = (t.n, t.codewords);
    let mut state = State::new(n, t.res);
    let mut rates = vec![0.0; n];
    let mut best = vec![Best::NONE; objectives.len()];
    let mut rest = task;
    let mut prefix = vec![0; split];
    for slot in prefix.iter_mut().rev() {
        *slot = rest % nc;
        rest /= nc;
    }
    for (j, &c) in prefix.iter().enumerate() {
        state.push(t, j, c);
    }
    let mut index = task as u64 * (nc as u64).pow((n - split) as u32);
    if split == n {
        state.rates(t.res_true, &mut rates);
        record(&mut best, objectives, &rates, index);
        return best;
    }
    let mut code = vec![0usize; n];
    let fused = (2..=8).contains(&n);
    for j in split..n - usize::from(fused) {
        state.push(t, j, 0);
    }
    loop {
        if fused {
            let c = code[n - 1];
            match n {
                2 => leaf_rates::<2>(&state, t, c, &mut rates),
                3 => leaf_rates::<3>(&state, t, c, &mut rates),
                4 => leaf_rates::<4>(&state, t, c, &mut rates),
                5 => leaf_rates::<5>(&state, t, c, &mut rates),
                6 => leaf_rates::<6>(&state, t, c, &mut rates),
                7 => leaf_rates::<7>(&state, t, c, &mut rates),
                _ => leaf_rates::<8>(&state, t, c, &mut rates),
            }
        } else {
            state.rates(t.res_true, &mut rates);
        }
        record(&mut best, objectives, &rates, index);
        index += 1;
        let mut j = n - 1;
        loop {
            code[j] += 1;
            if code[j] < nc {
                break;
            }
            if j == split {
                return best;
            }
            code[j] = 0;
            j -= 1;
        }
        for (jj, &c) in code.iter().enumerate().take(n - usize::from(fused)).skip(j) {
            state.push(t, jj, c);
        }
    }
}

/// The former walk, one task after another.
fn former_walk(t: &Tables, objectives: &[Objective]) -> Vec<Best> {
    let (n, nc) = (t.n, t.codewords);
    let split = if n >= 3 { 2 } else { 1 }.min(n);
    (0..nc.pow(split as u32))
        .map(|task| former_task(t, objectives, split, task))
        .fold(vec![Best::NONE; objectives.len()], |a, b| {
            a.into_iter().zip(b).map(|(x, y)| x.better(y)).collect()
        })
}

/// A random channel, with UAV 1 silent (`variant` 1: ties over its codewords) or a copy of UAV 0
/// (`variant` 2: symmetric ties); plain for any other variant.
fn channel(seed: u64, uavs: usize, res: usize, rx: usize, tx: usize, variant: u8) -> UplinkChannel {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
    let per = res * rx * tx;
    let mut data: Vec<crate::C64> = (0..uavs * per)
        .map(|_| crate::C64::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5))
        .collect();
    match variant {
        1 => data[per..2 * per].fill(crate::C64::new(0.0, 0.0)),
        2 => data.copy_within(..per, per),
        _ => {}
    }
    UplinkChannel::new([uavs, res, 1, rx, tx], data).unwrap()
}

fn same(a: &[Best], b: &[Best]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.index == y.index && x.score.to_bits() == y.score.to_bits())
}

#[test]
fn walk_is_bit_identical_to_the_former_walk_in_every_build() {
    // (UAVs, selected, resource elements, rx, ports): the fused walk for 2..=8 UAVs, the generic
    // one for 1 (above 8 UAVs the walk runs the former generic code unchanged); padding (E not a
    // multiple of 8) and more than 16 blocks (E > 128).
    let cases: &[(usize, usize, usize, usize, usize)] = &[
        (4, 1, 5, 8, 4),
        (4, 2, 13, 8, 4),
        (4, 3, 3, 8, 4),
        (4, 3, 9, 2, 4),
        (4, 4, 2, 8, 2),
        (4, 4, 137, 4, 2),
        (5, 5, 3, 8, 2),
        (6, 6, 2, 8, 2),
        (7, 7, 1, 8, 2),
        (8, 8, 1, 16, 2),
        (4, 2, 7, 8, 8),
    ];
    let kernels = Kernel::available();
    for (ci, &(uavs, n, res, rx, ports)) in cases.iter().enumerate() {
        let mut cb = Codebook::for_ports(ports).unwrap();
        if ci % 2 == 1 {
            // An odd number of codewords (the leaves run in pairs).
            cb.codewords.truncate(cb.len() - 1);
        }
        // The tie variants on the smaller searches only (the test runs unoptimised).
        // Variant 3: a plain channel at 120 dB SNR (the clamps of the kernel, large exponents).
        let variants = if cb.len().pow(n as u32) <= 40_000 {
            4
        } else {
            1
        };
        for variant in 0..variants {
            let ch = channel(100 + ci as u64, uavs, res, rx, ports, variant);
            let p = SearchProblem {
                channel: &ch,
                codebook: &cb,
                uavs: (0..n).collect(),
                powers: (0..n).map(|u| 0.5 + 0.25 * u as f64).collect(),
                noise_var: [0.05, 0.3, 2.0, 1e-12][variant as usize],
            };
            let mut bits: Vec<f64> = (0..n).map(|i| 1e5 * (1.0 + i as f64)).collect();
            if variant == 1 && n > 1 {
                bits[0] = 0.0;
            }
            let objectives = [
                Objective::SumRate,
                Objective::MinRate,
                Objective::MinMaxLatency {
                    bits,
                    bandwidth_hz: 1.08e6,
                },
                Objective::MinMaxLatency {
                    bits: vec![0.0; n],
                    bandwidth_hz: 1.08e6,
                },
            ];
            let t = Tables::new(&p, Kernel::Portable);
            let want = former_walk(&t, &objectives);
            for &kernel in &kernels {
                let tk = Tables::new(&p, kernel);
                assert!(tk.diag == t.diag && tk.pair_re == t.pair_re && tk.pair_im == t.pair_im);
                let got = walk(&tk, &objectives, kernel);
                assert!(
                    same(&got, &want),
                    "case {ci} variant {variant} {kernel:?}: {got:?} != {want:?}"
                );
            }
        }
    }
}

#[test]
fn rate_upper_bounds_bound_the_rates() {
    let chords = fused::Log2Chords::new();
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(3);
    // Lane products in [1, 2), with the edges of the chord intervals and of [1, 2).
    let mut values: Vec<f64> = vec![1.0, 1.0 + f64::EPSILON, 2.0 - f64::EPSILON];
    for i in 0..=64 {
        let a = 1.0 + i as f64 / 64.0;
        values.extend([a, a * (1.0 - 1e-16), a * (1.0 + 1e-15)]);
    }
    values.retain(|v| (1.0..2.0).contains(v));
    values.extend((0..40_000).map(|_| 1.0 + rng.gen::<f64>()));
    for (i, w) in values.windows(8).enumerate() {
        let mut lanes = [0.0; LANES];
        lanes.copy_from_slice(w);
        if i % 3 == 0 {
            lanes[i % 8] = w[0];
        }
        let exponent = -(i as i64 % 5000);
        let res_true = 1 + i % 200;
        let p = fused::Products::<1>::for_test([lanes], [exponent]);
        let mut exact = [0.0];
        p.rates_for_test(res_true, &mut exact);
        let upper = p.upper_for_test(&chords, res_true).unwrap();
        assert!(
            upper[0] >= exact[0],
            "{lanes:?} {exponent}: {upper:?} < {exact:?}"
        );
        // Tight enough to skip almost every leaf: 5·10⁻⁵ for the lane product.
        assert!(upper[0] - exact[0] <= 5e-5 / res_true as f64 + 1e-12);
        let coarse = p.coarse_for_test(res_true);
        assert!(
            coarse[0] >= exact[0],
            "{lanes:?} {exponent}: {coarse:?} < {exact:?}"
        );
        // 0.087 per lane.
        assert!(coarse[0] - exact[0] <= 8.0 * 0.087 / res_true as f64 + 1e-12);
    }
    // Renormalised lanes always lie in [1, 2); the chord bound still declines anything else.
    for bad in [0.0, -1.0, f64::INFINITY, f64::NAN, 1e-310] {
        let mut lanes = [1.5; LANES];
        lanes[3] = bad;
        let p = fused::Products::<2>::for_test([[1.25; LANES], lanes], [0, 0]);
        assert!(p.upper_for_test(&chords, 72).is_none());
    }
}
