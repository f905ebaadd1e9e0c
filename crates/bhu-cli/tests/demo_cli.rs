//! `bhu demo` ends with the closed loop on its own scene, run with the shipped checkpoints
//! (`checkpoints/`): the loop's metrics reproduce the ones recorded in
//! `checkpoints/demo-metrics.json` (measured with the release build) within its stated
//! tolerance, and the demo ends with the path of a self-contained report. Without checkpoints
//! the loop still runs, on link and packets only, and says why.

mod common;
use common::{f64_of, ok, tmp};
use serde_json::Value;

fn json(path: &std::path::Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn demo_reproduces_the_recorded_loop_metrics_with_the_shipped_checkpoints() {
    let dir = tmp();
    let out = dir.path().join("demo");
    let said = ok(
        &["demo", "--frames", "2", "--out", out.to_str().unwrap()],
        dir.path(),
    );
    assert!(said.contains("Report: "), "{said}");
    assert!(out.join("report.html").is_file());
    let got = json(&out.join("loop/summary.json"));
    let want = json(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../checkpoints/demo-metrics.json"),
    );
    let tol = f64_of(&want["tolerance"]);
    assert_eq!(got["frames"], want["frames"]);
    assert_eq!(got["predictions"], want["predictions"]);
    for k in [
        "iou",
        "pq",
        "utility",
        "reward",
        "uavs_per_frame",
        "kappa",
        "on_time",
    ] {
        let (g, w) = (f64_of(&got[k]), f64_of(&want[k]));
        assert!(
            (g - w).abs() <= tol,
            "{k}: {g} vs recorded {w} (tolerance {tol})"
        );
    }
    assert!(got["policy"].as_str().unwrap().starts_with("drl:"));
}

#[test]
fn demo_without_checkpoints_runs_link_and_packets_only() {
    let dir = tmp();
    let out = dir.path().join("demo");
    let none = dir.path().join("none");
    let said = ok(
        &[
            "demo",
            "--frames",
            "1",
            "--checkpoints",
            none.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(said.contains("no shipped checkpoints"), "{said}");
    let got = json(&out.join("loop/summary.json"));
    assert_eq!(got["predictions"], 0);
    assert_eq!(got["frames"], 8);
    assert_eq!(got["policy"], "fixed:0,1,2,3@0.25");
    assert!(out.join("report.html").is_file());
}
