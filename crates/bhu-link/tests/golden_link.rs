//! Golden tests against the independent NumPy reference.
//!
//! Golden data: `tests/golden/link_golden.json`, produced by
//! `python3 reference/link_reference.py golden --out crates/bhu-link/tests/golden/link_golden.json`
//! (NumPy 2.4.6; the script asserts its own invariants before writing).

use bhu_link::bounds;
use bhu_link::codebook::{Codebook, CodebookConfig};
use bhu_link::linalg::CMatrix;
use bhu_link::mimo::{mmse_sinr, sic_sum_rate, UplinkChannel};
use bhu_link::search::{best_single, exhaustive_search, Objective, SearchProblem};
use bhu_link::C64;
use serde_json::Value;

const TOL: f64 = 1e-9;

fn golden() -> Value {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/golden/link_golden.json"
    ))
    .expect("golden file");
    serde_json::from_str(&text).expect("golden JSON")
}

fn c(v: &Value) -> C64 {
    C64::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap())
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn fs(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(f).collect()
}

fn us(v: &Value) -> Vec<usize> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect()
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= TOL * (1.0 + b.abs()),
        "{what}: got {a}, reference {b}"
    );
}

fn codebook_of(v: &Value) -> Codebook {
    let g = |k: &str| v[k].as_u64().unwrap() as usize;
    Codebook::new(CodebookConfig {
        n1: g("n1"),
        n2: g("n2"),
        o1: g("o1"),
        o2: g("o2"),
    })
    .unwrap()
}

/// Flattens nested [.., [re, im]] arrays in C order.
fn flatten(v: &Value, out: &mut Vec<C64>) {
    let a = v.as_array().unwrap();
    if a.len() == 2 && a[0].is_number() {
        out.push(c(v));
    } else {
        for x in a {
            flatten(x, out);
        }
    }
}

#[test]
fn codebooks_match_reference() {
    let g = golden();
    for cb in g["codebooks"].as_array().unwrap() {
        let ours = codebook_of(cb);
        let theirs = cb["codewords"].as_array().unwrap();
        assert_eq!(ours.len(), theirs.len(), "{}", cb["name"]);
        for (a, b) in ours.codewords.iter().zip(theirs) {
            assert_eq!(a.i11 as u64, b["i11"].as_u64().unwrap());
            assert_eq!(a.i12 as u64, b["i12"].as_u64().unwrap());
            assert_eq!(a.i2 as u64, b["i2"].as_u64().unwrap());
            for (x, y) in a.w.iter().zip(b["w"].as_array().unwrap()) {
                assert!(
                    (x - c(y)).norm() < 1e-12,
                    "{} codeword {}",
                    cb["name"],
                    b["index"]
                );
            }
        }
    }
}

#[test]
fn mmse_sinr_and_sic_match_reference() {
    let g = golden();
    for case in g["mmse"].as_array().unwrap() {
        let rows = case["heff"].as_array().unwrap();
        let (rx, n) = (rows.len(), rows[0].as_array().unwrap().len());
        let mut data = Vec::new();
        flatten(&case["heff"], &mut data);
        let h = CMatrix::from_rows(rx, n, data);
        let sigma2 = f(&case["sigma2"]);
        let sinr = mmse_sinr(&h, sigma2).unwrap();
        for (a, b) in sinr.iter().zip(fs(&case["sinr"])) {
            close(*a, b, "sinr");
        }
        close(
            sic_sum_rate(&h, sigma2).unwrap(),
            f(&case["sum_rate_sic"]),
            "sum_rate_sic",
        );
        let mmse: f64 = sinr.iter().map(|s| (1.0 + s).log2()).sum();
        close(mmse, f(&case["sum_rate_mmse"]), "sum_rate_mmse");
    }
}

fn channel_of(case: &Value, with_symbols: bool) -> UplinkChannel {
    let g = |k: &str| case[k].as_u64().unwrap() as usize;
    let u = if with_symbols {
        g("uavs_total")
    } else {
        g("uavs")
    };
    let s = if with_symbols { g("symbols") } else { 1 };
    let mut data = Vec::new();
    flatten(&case["H"], &mut data);
    UplinkChannel::new([u, g("subcarriers"), s, g("rx"), g("tx")], data).unwrap()
}

#[test]
fn bounds_match_reference() {
    let g = golden();
    for case in g["bounds"].as_array().unwrap() {
        let ch = channel_of(case, false);
        let cb = codebook_of(&case["codebook"]);
        let choice = us(&case["choice"]);
        let uavs: Vec<usize> = (0..ch.uavs).collect();
        let w: Vec<&[C64]> = choice
            .iter()
            .map(|&k| cb.codewords[k].w.as_slice())
            .collect();
        let powers = fs(&case["powers"]);
        let sigma2 = f(&case["sigma2"]);
        let b = bounds::bounds(&ch, &uavs, &w, &powers, sigma2).unwrap();
        close(b.sum_rate_mmse, f(&case["sum_rate_mmse"]), "bounds mmse");
        close(b.sum_rate_sic, f(&case["sic"]), "bounds sic");
        for (a, r) in b
            .interference_free
            .iter()
            .zip(fs(&case["interference_free"]))
        {
            close(*a, r, "interference-free");
        }
        for (a, r) in b.eigen.iter().zip(fs(&case["eigen"])) {
            close(*a, r, "eigen");
        }
        // The reference's per-UAV best codeword alone = our single-UAV search.
        for (u, want) in us(&case["interference_free_best_index"])
            .into_iter()
            .enumerate()
        {
            let r = best_single(&ch, &cb, u, powers[u], sigma2).unwrap();
            assert_eq!(r.codewords, vec![want]);
            close(
                r.rates[0],
                fs(&case["interference_free_best"])[u],
                "best single rate",
            );
        }
    }
}

#[test]
fn exhaustive_search_matches_reference() {
    let g = golden();
    for case in g["search"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let ch = channel_of(case, true);
        let cb = codebook_of(&case["codebook"]);
        let subset = us(&case["subset"]);
        let powers_all = fs(&case["powers"]);
        let problem = SearchProblem {
            channel: &ch,
            codebook: &cb,
            powers: subset.iter().map(|&u| powers_all[u]).collect(),
            uavs: subset.clone(),
            noise_var: f(&case["sigma2"]),
        };
        let objective = match case["objective_name"].as_str().unwrap() {
            "sum-rate" => Objective::SumRate,
            "min-rate" => Objective::MinRate,
            _ => Objective::MinMaxLatency {
                bits: fs(&case["bits"]),
                bandwidth_hz: f(&case["bandwidth_hz"]),
            },
        };
        let r = exhaustive_search(&problem, &objective, u64::MAX).unwrap();
        let want = &case["result"];
        // Every stored optimum is unique by a margin far above the tolerance.
        assert!(f(&want["second_best_margin"]) > 1e-6);
        assert_eq!(r.codewords, us(&want["best"]), "{name}");
        assert_eq!(r.combinations, want["combinations"].as_u64().unwrap());
        close(r.objective, f(&want["objective"]), name);
        for (a, b) in r.rates.iter().zip(fs(&want["rates"])) {
            close(*a, b, name);
        }
        for single in case["best_single"].as_array().unwrap() {
            let u = single["uav"].as_u64().unwrap() as usize;
            let s = best_single(&ch, &cb, u, powers_all[u], problem.noise_var).unwrap();
            assert_eq!(
                s.codewords[0] as u64,
                single["index"].as_u64().unwrap(),
                "{name} single {u}"
            );
            close(s.rates[0], f(&single["rate"]), "single rate");
        }
    }
}
