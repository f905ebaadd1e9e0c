//! `bhu report`: one self-contained HTML file of a loop run (no network: images inline as data
//! URIs, one inline script). A frame slider shows each frame's decision, every UAV's view with
//! the pixels it sent and the server's reconstruction, and the BEV prediction over the ground
//! truth; time series of SINR, rate, latency, κ and reward follow the slider; the summary tables
//! close the page.
//!
//! Opening the file with `#selftest` runs a check inside the page (the slider moves to the last
//! frame and the frame shown must follow) and writes `SELFTEST PASS` or the failure, and any
//! script error, into the page: a headless browser's DOM dump is then the test.

use std::path::Path;

use serde_json::{json, Value};

use crate::run::{summarise, RunIdentity, SceneRecord};
use crate::{inv, io_err, LoopError};

/// What the report holds.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportStats {
    /// Frames on the slider.
    pub frames: usize,
    /// Pictures embedded.
    pub pictures: usize,
    /// Size of the HTML file, bytes.
    pub bytes: usize,
}

const BASE64: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(BASE64[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn data_uri(path: &Path, mime: &str) -> Result<Option<String>, LoopError> {
    match std::fs::read(path) {
        Ok(b) => Ok(Some(format!("data:{mime};base64,{}", base64(&b)))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(io_err(path, e)),
    }
}

/// Reads a finished (or partly finished) run folder and writes its report to `html`.
pub fn write_report(run: &Path, html: &Path) -> Result<ReportStats, LoopError> {
    let id_path = run.join("run.json");
    let text = std::fs::read(&id_path).map_err(crate::not_a(run, "a `bhu run` output folder"))?;
    let id: RunIdentity = serde_json::from_slice(&text).map_err(|e| io_err(&id_path, e))?;
    let mut records: Vec<SceneRecord> = Vec::new();
    let dir = run.join("scenes");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .map_err(|e| io_err(&dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    names.sort();
    for p in names {
        let bytes = std::fs::read(&p).map_err(|e| io_err(&p, e))?;
        records.push(serde_json::from_slice(&bytes).map_err(|e| io_err(&p, e))?);
    }
    if records.is_empty() {
        return Err(inv(format!(
            "{}: no finished scene yet (scenes/ is empty)",
            run.display()
        )));
    }
    records.sort_by_key(|r| r.ordinal);
    let summary = summarise(&id.policy, &records);
    let mut pictures = 0;
    let mut frames = Vec::new();
    for r in &records {
        for f in &r.frames {
            let stem = format!("{:05}-{:04}", r.ordinal, f.sample);
            let bev = data_uri(&run.join("bev").join(format!("{stem}.png")), "image/png")?;
            pictures += bev.is_some() as usize;
            let mut uavs = Vec::new();
            for u in &f.uavs {
                let view = |kind: &str| {
                    data_uri(
                        &run.join("views")
                            .join(format!("{stem}-u{}-{kind}.jpg", u.uav)),
                        "image/jpeg",
                    )
                };
                let (sent, recon) = (view("sent")?, view("recon")?);
                pictures += sent.is_some() as usize + recon.is_some() as usize;
                uavs.push(json!({
                    "uav": u.uav, "los": u.los, "pathloss_db": u.pathloss_db,
                    "selected": u.selected, "kappa": u.kappa, "codeword": u.codeword,
                    "sinr_db": u.sinr_db, "rate": u.rate_bps_hz, "bits": u.packet_bits,
                    "latency_s": u.latency_s, "on_time": u.on_time, "arrives_at": u.arrives_at,
                    "sent": sent, "recon": recon,
                }));
            }
            frames.push(json!({
                "scene": r.scene, "sample": f.sample, "token": f.token, "action": f.action,
                "max_latency_s": f.max_latency_s, "prediction": f.prediction, "bev": bev,
                "uavs": uavs,
            }));
        }
    }
    let data = json!({
        "policy": id.policy,
        "perception_sha256": id.perception_sha256,
        "config": id.config,
        "summary": summary,
        "frames": frames,
    });
    let page = render(&data)?;
    bhu_npy::write_atomic(html, page.as_bytes()).map_err(|e| io_err(html, e))?;
    Ok(ReportStats {
        frames: frames.len(),
        pictures,
        bytes: page.len(),
    })
}

fn render(data: &Value) -> Result<String, LoopError> {
    // No `<`, `>` or `&` inside the script: nothing in the data can end it or change how the
    // HTML parser reads it (the escapes are JSON's own, inside strings).
    let blob = serde_json::to_string(data)
        .map_err(inv)?
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026");
    Ok(PAGE.replace("/*DATA*/null", &blob))
}

const PAGE: &str = r##"<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>bhu closed-loop report</title>
<style>
body { font: 14px/1.4 system-ui, sans-serif; margin: 16px 24px; color: #222; background: #fafafa; }
h1 { font-size: 20px; margin: 0 0 4px; } h2 { font-size: 16px; margin: 18px 0 6px; }
.muted { color: #666; } .row { display: flex; flex-wrap: wrap; gap: 12px; align-items: flex-start; }
.card { background: #fff; border: 1px solid #ddd; border-radius: 6px; padding: 8px; }
.uav .pics { display: flex; gap: 4px; } .uav figure { margin: 0; } .uav img { display: block; width: 240px; }
.uav figcaption, .uav .t { font-size: 12px; margin-top: 2px; }
.bev img { width: 240px; image-rendering: pixelated; } table { border-collapse: collapse; }
td, th { padding: 2px 8px; border-bottom: 1px solid #eee; text-align: right; }
th { text-align: left; } #slider { width: 100%; } svg { background: #fff; border: 1px solid #ddd; }
.off { opacity: .45; } .legend span { display: inline-block; width: 10px; height: 10px; margin: 0 4px 0 10px; }
#errors { color: #b00; }
</style>
</head>
<body>
<h1>bhu closed loop — <span id="policy"></span></h1>
<div class="muted" id="meta"></div>
<h2>Frame</h2>
<input type="range" id="slider" min="0" value="0" step="1">
<div id="frame-label"></div>
<div class="row" id="decision"></div>
<div class="row" id="views"></div>
<h2>Time series</h2>
<div class="row" id="series"></div>
<h2>Summary</h2>
<div class="row" id="summary"></div>
<pre id="errors"></pre>
<pre id="selftest"></pre>
<script>
"use strict";
const DATA = /*DATA*/null;
const errors = [];
window.addEventListener("error", e => { errors.push(String(e.message)); document.getElementById("errors").textContent = errors.join("\n"); });
const $ = id => document.getElementById(id);
const fmt = (v, d) => v === null || v === undefined ? "–" : Number(v).toFixed(d);
const F = DATA.frames;
$("policy").textContent = DATA.policy;
$("meta").textContent = `${DATA.summary.scenes} scenes, ${F.length} frames, ${DATA.summary.predictions} predictions · perception ${DATA.perception_sha256.slice(0, 12)}`;
const slider = $("slider");
slider.max = String(F.length - 1);

function el(tag, attrs, text) {
  const e = document.createElement(tag);
  for (const k in attrs || {}) e.setAttribute(k, attrs[k]);
  if (text !== undefined) e.textContent = text;
  return e;
}

function mean(xs) { const v = xs.filter(x => x !== null && x !== undefined); return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null; }
const SERIES = [
  ["mean SINR (dB)", f => mean(f.uavs.map(u => u.sinr_db))],
  ["min rate (bit/s/Hz)", f => { const v = f.uavs.filter(u => u.selected).map(u => u.rate); return v.length ? Math.min(...v) : null; }],
  ["max latency (ms)", f => 1e3 * f.max_latency_s],
  ["mean κ", f => mean(f.uavs.map(u => u.kappa))],
  ["reward", f => f.prediction ? f.prediction.reward : null],
];

function chart(title, values, frame) {
  const W = 300, H = 120, P = 24;
  const v = values.filter(x => x !== null && isFinite(x));
  const lo = v.length ? Math.min(...v) : 0, hi = v.length ? Math.max(...v) : 1;
  const span = hi > lo ? hi - lo : 1;
  const x = i => P + (W - 2 * P) * (F.length > 1 ? i / (F.length - 1) : 0.5);
  const y = val => H - P - (H - 2 * P) * (val - lo) / span;
  const ns = "http://www.w3.org/2000/svg";
  const svg = document.createElementNS(ns, "svg");
  svg.setAttribute("width", W); svg.setAttribute("height", H);
  const add = (tag, attrs, text) => { const e = document.createElementNS(ns, tag); for (const k in attrs) e.setAttribute(k, attrs[k]); if (text !== undefined) e.textContent = text; svg.appendChild(e); return e; };
  let d = "", pen = false;
  values.forEach((val, i) => { if (val === null || !isFinite(val)) { pen = false; return; } d += (pen ? "L" : "M") + x(i).toFixed(1) + " " + y(val).toFixed(1); pen = true; });
  add("path", { d, fill: "none", stroke: "#2a6fdb", "stroke-width": 1.5 });
  add("line", { x1: x(frame), x2: x(frame), y1: P / 2, y2: H - P / 2, stroke: "#d33", "stroke-width": 1 });
  add("text", { x: P, y: 14, "font-size": 12 }, title);
  add("text", { x: W - P, y: 14, "font-size": 11, "text-anchor": "end" }, fmt(values[frame], 3));
  add("text", { x: 2, y: H - P, "font-size": 10 }, fmt(lo, 2));
  add("text", { x: 2, y: P + 4, "font-size": 10 }, fmt(hi, 2));
  return svg;
}

function show(i) {
  const f = F[i];
  $("frame-label").textContent = `frame ${i + 1}/${F.length} · ${f.scene} sample ${f.sample} · token ${f.token}`;
  const dec = $("decision"); dec.replaceChildren();
  const sel = f.uavs.filter(u => u.selected);
  const card = el("div", { class: "card" });
  card.appendChild(el("div", {}, `action ${f.action}: UAVs ${sel.map(u => u.uav).join(", ")} at κ ${sel.map(u => u.kappa).join(", ")} · max latency ${fmt(1e3 * f.max_latency_s, 1)} ms`));
  const p = f.prediction;
  card.appendChild(el("div", {}, p ? `prediction from ${p.images_received} images: IoU ${fmt(p.iou, 4)}, VPQ ${fmt(p.pq, 4)}, utility ${fmt(p.utility, 4)}, reward ${fmt(p.reward, 4)}` : "no prediction at this frame (it needs two past frames and four future ones)"));
  dec.appendChild(card);
  if (f.bev) { const b = el("div", { class: "card bev" }); b.appendChild(el("img", { src: f.bev, alt: "BEV" })); b.appendChild(el("div", { class: "legend" }, "")).innerHTML = 'BEV t0<span style="background:#e6b428"></span>truth<span style="background:#326ef0"></span>prediction<span style="background:#ebebeb;border:1px solid #999"></span>both'; dec.appendChild(b); }
  const views = $("views"); views.replaceChildren();
  for (const u of f.uavs) {
    const c = el("div", { class: "card uav" + (u.selected ? "" : " off") });
    const pics = el("div", { class: "pics" });
    for (const [src, caption] of [[u.sent, "view, sent pixels bright"], [u.recon, "server reconstruction"]]) {
      if (!src) continue;
      const fig = el("figure");
      fig.appendChild(el("img", { src, alt: `UAV ${u.uav}: ${caption}` }));
      fig.appendChild(el("figcaption", {}, caption));
      pics.appendChild(fig);
    }
    c.appendChild(pics);
    c.appendChild(el("div", { class: "t" }, u.selected
      ? `UAV ${u.uav} · ${u.los ? "LoS" : "NLoS"} · κ ${u.kappa} · cw ${u.codeword} · SINR ${fmt(u.sinr_db, 1)} dB · ${fmt(u.rate, 2)} bit/s/Hz · ${fmt(u.bits / 1e3, 1)} kbit · ${fmt(1e3 * u.latency_s, 1)} ms ${u.on_time ? "on time" : "late"}`
      : `UAV ${u.uav} · ${u.los ? "LoS" : "NLoS"} · not selected`));
    views.appendChild(c);
  }
  const series = $("series"); series.replaceChildren();
  for (const [title, fn] of SERIES) series.appendChild(chart(title, F.map(fn), i));
}

function summaryTables() {
  const s = DATA.summary, box = $("summary");
  const table = rows => { const t = el("table", { class: "card" }); for (const [k, v] of rows) { const tr = el("tr"); tr.appendChild(el("th", {}, k)); tr.appendChild(el("td", {}, v)); t.appendChild(tr); } return t; };
  box.appendChild(table([
    ["reward", fmt(s.reward, 4)], ["utility", fmt(s.utility, 4)], ["IoU", fmt(s.iou, 4)], ["VPQ", fmt(s.pq, 4)],
    ["UAVs per frame", fmt(s.uavs_per_frame, 2)], ["mean κ", fmt(s.kappa, 3)], ["on time", fmt(100 * s.on_time, 1) + " %"],
    ["kbit per frame", fmt(s.bits_per_frame.mean / 1e3, 1)], ["images per prediction", fmt(s.images_received, 2)],
  ]));
  const sp = (name, x, scale, d) => [name, `${fmt(scale * x.p10, d)} / ${fmt(scale * x.p50, d)} / ${fmt(scale * x.p90, d)} / ${fmt(scale * x.max, d)}`];
  box.appendChild(table([
    ["", "p10 / p50 / p90 / max"], sp("max latency (ms)", s.max_latency_s, 1e3, 1), sp("SINR (dB)", s.sinr_db, 1, 1), sp("rate (bit/s/Hz)", s.rate_bps_hz, 1, 2),
  ]));
  const t = s.timing;
  box.appendChild(table([
    ["frames/s", fmt(t.frames_per_s, 2)], ["channel ms", fmt(t.channel_ms, 1)], ["onboard ms", fmt(t.onboard_ms, 1)], ["decision ms", fmt(t.decision_ms, 1)],
    ["link ms", fmt(t.link_ms, 1)], ["perception ms", fmt(t.perception_ms, 1)], ["metrics ms", fmt(t.metrics_ms, 1)],
  ]));
  box.appendChild(el("pre", { class: "card" }, DATA.config));
}

slider.addEventListener("input", () => show(Number(slider.value)));
summaryTables();
if (F.length) show(0);

if (location.hash === "#selftest") {
  const out = $("selftest");
  try {
    const before = $("frame-label").textContent;
    const last = F.length - 1;
    slider.value = String(last);
    slider.dispatchEvent(new Event("input"));
    const after = $("frame-label").textContent;
    const ok = (F.length === 1 || before !== after) && after.includes(F[last].token) && $("series").children.length === SERIES.length && $("views").children.length === F[last].uavs.length;
    out.textContent = errors.length ? "SELFTEST FAIL: " + errors.join("; ") : ok ? "SELFTEST PASS" : "SELFTEST FAIL: the slider did not change the frame";
  } catch (e) {
    out.textContent = "SELFTEST FAIL: " + e;
  }
}
</script>
</body>
</html>
"##;

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_matches_the_rfc_4648_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded, "{plain:?}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn data_cannot_end_or_confuse_the_script() {
        let page = super::render(&serde_json::json!({"scene": "<!--<script></script>&"})).unwrap();
        let script = page.split("const DATA = ").nth(1).unwrap();
        let blob = script.split(";\nconst errors").next().unwrap();
        assert!(
            !blob.contains('<') && !blob.contains('>') && !blob.contains('&'),
            "{blob}"
        );
        let back: serde_json::Value = serde_json::from_str(blob).unwrap();
        assert_eq!(back["scene"], "<!--<script></script>&");
    }
}
