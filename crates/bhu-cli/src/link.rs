//! `bhu link …`: the wireless link layer from the command line.

use crate::output::{
    ensure_dir, parse_list, parse_uav_list, print_json, progress, write_atomic, write_json,
};
use crate::plot::{cdf_panels, CdfSeries, PALETTE};
use anyhow::{anyhow, bail, Context, Result};
use bhu_link::bounds;
use bhu_link::channel::{ChannelSimulator, Frame, LinkConfig};
use bhu_link::codebook::{Codebook, CodebookConfig};
use bhu_link::linalg::CMatrix;
use bhu_link::mimo::{latency_s, mmse_sinr, sic_sum_rate, UplinkChannel};
use bhu_link::policy::{first_symbols, link_policies, PrecoderOutcome};
use bhu_link::search::{
    best_single, exhaustive_search, Objective, SearchProblem, DEFAULT_MAX_COMBINATIONS,
};
use bhu_link::tr38901::LargeScale;
use bhu_link::C64;
use bhu_npy::NpyData;
use clap::{Args, Subcommand, ValueEnum};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Default data size per UAV for latencies: a 480×224 RGB image at 8 bit and κ = 0.25, in bits.
pub const DEFAULT_BITS_PER_UAV: f64 = 0.25 * 480.0 * 224.0 * 3.0 * 8.0;

#[derive(Subcommand, Debug)]
pub enum LinkCommand {
    /// Print the TS 38.214 Type-I single-panel codebook (rank 1, codebookMode 1).
    Codebook(CodebookArgs),
    /// MMSE SINR, rates and MMSE-SIC sum rate of one effective channel H_eff (JSON file).
    Sinr(SinrArgs),
    /// Generate multi-frame uplink channels as a complex128 .npy [frame, uav, subcarrier, symbol, rx, tx]
    /// (the power-scaled √p·H, in √W) with a JSON beside it holding the noise variance σ² (W).
    Channel(ChannelArgs),
    /// Exact precoder search (joint exhaustive over |P|^n combinations) on a channel .npy file.
    Search(SearchArgs),
    /// Simulate N frames: per-frame, per-UAV SINR, rates and latencies (CSV) under the joint search,
    /// each UAV's own best codeword and a fixed codeword, the bounds, and a PNG of the rate CDFs.
    Simulate(SimulateArgs),
}

pub fn run(cmd: LinkCommand) -> Result<()> {
    match cmd {
        LinkCommand::Codebook(a) => codebook(&a),
        LinkCommand::Sinr(a) => sinr(&a),
        LinkCommand::Channel(a) => channel(&a),
        LinkCommand::Search(a) => search(&a),
        LinkCommand::Simulate(a) => {
            simulate(&a)?;
            Ok(())
        }
    }
}

// ---------------------------------------------------------------------------------------- codebook

#[derive(Args, Debug)]
pub struct CodebookArgs {
    /// Number of CSI-RS antenna ports P (2, 4, 8, 12, 16, 24 or 32).
    #[arg(long)]
    ports: usize,
    /// N1 (first dimension); with --n2 overrides the standard choice for P.
    #[arg(long)]
    n1: Option<usize>,
    /// N2 (second dimension).
    #[arg(long)]
    n2: Option<usize>,
    /// Oversampling O1 (default 4).
    #[arg(long)]
    o1: Option<usize>,
    /// Oversampling O2 (default 4 if N2 > 1, else 1).
    #[arg(long)]
    o2: Option<usize>,
    /// Allow (N1, N2, O1, O2) outside TS 38.214 Table 5.2.2.2.1-2.
    #[arg(long)]
    nonstandard: bool,
    /// Print JSON {"n1","n2","o1","o2","codewords":[{"i11","i12","i2","w":[[re,im],…]}]}.
    #[arg(long)]
    json: bool,
}

fn codebook(a: &CodebookArgs) -> Result<()> {
    let mut cfg = CodebookConfig::for_ports(a.ports)?;
    if a.n1.is_some() || a.n2.is_some() {
        let (n1, n2) = (a.n1.unwrap_or(cfg.n1), a.n2.unwrap_or(cfg.n2));
        cfg = CodebookConfig::standard(n1, n2);
        if n1.checked_mul(n2).and_then(|x| x.checked_mul(2)) != Some(a.ports) {
            bail!(
                "--n1 {n1} --n2 {n2} gives {} ports, not --ports {}",
                2u128 * n1 as u128 * n2 as u128,
                a.ports
            );
        }
    }
    if let Some(o1) = a.o1 {
        cfg.o1 = o1;
    }
    if let Some(o2) = a.o2 {
        cfg.o2 = o2;
    }
    cfg.validate(a.nonstandard)?;
    let cb = Codebook::new(cfg)?;
    if a.json {
        let words: Vec<Value> = cb
            .codewords
            .iter()
            .map(|c| json!({"i11": c.i11, "i12": c.i12, "i2": c.i2, "w": complex_list(&c.w)}))
            .collect();
        return print_json(
            &json!({"n1": cfg.n1, "n2": cfg.n2, "o1": cfg.o1, "o2": cfg.o2, "codewords": words}),
        );
    }
    println!(
        "Type-I single-panel codebook, rank 1: P = {} ports, (N1, N2) = ({}, {}), (O1, O2) = ({}, {}), {} codewords",
        cb.ports(),
        cfg.n1,
        cfg.n2,
        cfg.o1,
        cfg.o2,
        cb.len()
    );
    println!(
        "{:>5} {:>4} {:>4} {:>3}  w (unit norm)",
        "index", "i11", "i12", "i2"
    );
    for (k, c) in cb.codewords.iter().enumerate() {
        let mut w = String::new();
        for x in &c.w {
            let _ = write!(w, " {:+.3}{:+.3}j", x.re, x.im);
        }
        println!("{k:>5} {:>4} {:>4} {:>3} {w}", c.i11, c.i12, c.i2);
    }
    Ok(())
}

fn complex_list(v: &[C64]) -> Vec<[f64; 2]> {
    v.iter().map(|c| [c.re, c.im]).collect()
}

// -------------------------------------------------------------------------------------------- sinr

#[derive(Args, Debug)]
pub struct SinrArgs {
    /// JSON file {"heff": [[[re,im], … one per UAV], … one row per BS antenna]}.
    #[arg(long)]
    heff: PathBuf,
    /// Noise variance σ² (same units as |H_eff|²), > 0.
    #[arg(long, allow_negative_numbers = true)]
    noise_var: f64,
    /// Print JSON {"sinr","sinr_db","rate_bps_hz","sum_rate_mmse","sum_rate_sic"}.
    #[arg(long)]
    json: bool,
}

fn parse_complex(v: &Value, what: &str) -> Result<C64> {
    let pair = v
        .as_array()
        .filter(|a| a.len() == 2)
        .ok_or_else(|| anyhow!("{what} must be a [re, im] pair, got {v}"))?;
    let re = pair[0]
        .as_f64()
        .ok_or_else(|| anyhow!("{what}: real part is not a number"))?;
    let im = pair[1]
        .as_f64()
        .ok_or_else(|| anyhow!("{what}: imaginary part is not a number"))?;
    if !(re.is_finite() && im.is_finite()) {
        bail!("{what} is not finite");
    }
    Ok(C64::new(re, im))
}

/// Parses an H_eff JSON document into an rx × n matrix.
pub fn parse_heff(text: &str) -> Result<CMatrix> {
    let doc: Value = serde_json::from_str(text).context("H_eff file is not valid JSON")?;
    let rows = doc
        .get("heff")
        .and_then(Value::as_array)
        .ok_or_else(|| anyhow!("H_eff file needs a top-level \"heff\" array of rows"))?;
    if rows.is_empty() {
        bail!("\"heff\" has no rows (one row per BS antenna)");
    }
    let n = rows[0].as_array().map(|r| r.len()).unwrap_or(0);
    if n == 0 {
        bail!("\"heff\" rows must list one [re, im] entry per UAV");
    }
    let mut data = Vec::with_capacity(rows.len() * n);
    for (r, row) in rows.iter().enumerate() {
        let row = row
            .as_array()
            .ok_or_else(|| anyhow!("heff row {r} is not an array"))?;
        if row.len() != n {
            bail!("heff row {r} has {} entries, row 0 has {n}", row.len());
        }
        for (u, v) in row.iter().enumerate() {
            data.push(parse_complex(v, &format!("heff[{r}][{u}]"))?);
        }
    }
    Ok(CMatrix::from_rows(rows.len(), n, data))
}

/// Checks a physical size given on the command line (σ², a bandwidth): finite and > 0.
fn positive(option: &str, what: &str, v: f64) -> Result<f64> {
    if !(v.is_finite() && v > 0.0) {
        bail!("{option} must be a finite {what} > 0, got {v}");
    }
    Ok(v)
}

/// Checks data sizes D_u in bits: each finite and > 0.
fn check_bits(option: &str, bits: &[f64]) -> Result<()> {
    if let Some(b) = bits.iter().find(|b| !(b.is_finite() && **b > 0.0)) {
        bail!("{option}: data sizes must be finite and > 0 bits, got {b}");
    }
    Ok(())
}

fn sinr(a: &SinrArgs) -> Result<()> {
    positive("--noise-var", "noise variance", a.noise_var)?;
    let text = std::fs::read_to_string(&a.heff)
        .with_context(|| format!("reading {}", a.heff.display()))?;
    let h = parse_heff(&text).with_context(|| format!("in {}", a.heff.display()))?;
    let s = mmse_sinr(&h, a.noise_var)?;
    let rates: Vec<f64> = s.iter().map(|x| (1.0 + x).log2()).collect();
    let sic = sic_sum_rate(&h, a.noise_var)?;
    let db: Vec<f64> = s.iter().map(|x| 10.0 * x.log10()).collect();
    let out = json!({
        "sinr": s,
        "sinr_db": db.iter().map(|&v| finite_or_null(v)).collect::<Vec<_>>(),
        "rate_bps_hz": rates,
        "sum_rate_mmse": rates.iter().sum::<f64>(),
        "sum_rate_sic": sic,
    });
    if a.json {
        return print_json(&out);
    }
    println!(
        "{:>4} {:>12} {:>10} {:>12}",
        "UAV", "SINR", "SINR dB", "bit/s/Hz"
    );
    for u in 0..s.len() {
        println!("{u:>4} {:>12.5} {:>10.3} {:>12.5}", s[u], db[u], rates[u]);
    }
    println!(
        "sum rate: MMSE {:.5}, MMSE-SIC {:.5} bit/s/Hz",
        rates.iter().sum::<f64>(),
        sic
    );
    Ok(())
}

fn finite_or_null(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

// ----------------------------------------------------------------------------------------- channel

#[derive(Args, Debug)]
pub struct ChannelArgs {
    /// Link configuration (TOML; every field optional, see README for the defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run seed (every random draw derives from it).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of frames (2 Hz by default).
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Output .npy path; the JSON with σ² and the link states is written beside it (same stem, .json).
    #[arg(long)]
    out: PathBuf,
}

/// Loads a TOML link config, or the defaults.
pub fn load_config(path: Option<&Path>) -> Result<LinkConfig> {
    let cfg = match path {
        None => LinkConfig::default(),
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<LinkConfig>(&text)
                .with_context(|| format!("invalid link config {}", p.display()))?
        }
    };
    cfg.validate().context("invalid link config")?;
    Ok(cfg)
}

fn sidecar_path(npy: &Path) -> PathBuf {
    npy.with_extension("json")
}

fn channel(a: &ChannelArgs) -> Result<()> {
    let cfg = load_config(a.config.as_deref())?;
    if a.frames == 0 {
        bail!("--frames must be ≥ 1");
    }
    if a.out.is_dir() {
        bail!("--out {} is a folder; give a .npy path", a.out.display());
    }
    if sidecar_path(&a.out) == a.out {
        bail!(
            "--out {} would be overwritten by the JSON sidecar; use a .npy path",
            a.out.display()
        );
    }
    let shape = vec![
        a.frames,
        cfg.uav_positions_m.len(),
        cfg.subcarriers,
        cfg.symbols,
        cfg.bs_array.ports(),
        cfg.uav_array.ports(),
    ];
    // Frames are streamed to the file (memory stays one frame); the file must fit on the disk.
    let file_bytes = cfg.frame_channel_bytes() as u128 * a.frames as u128;
    crate::output::check_disk(
        &a.out,
        file_bytes,
        &format!("--frames {}", a.frames),
        "generate fewer frames per file",
    )?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        ensure_dir(dir)?;
    }
    let sim = ChannelSimulator::new(cfg.clone(), a.seed)?;
    let head = json!({
        "file": a.out.file_name().map(|s| s.to_string_lossy().into_owned()),
        "shape": shape,
        "axes": ["frame", "uav", "subcarrier", "symbol", "rx", "tx"],
        "content": "power-scaled uplink channel sqrt(p)·H (sqrt(W)); use noise_var with unit transmit power",
        "noise_var": sim.noise_var(),
        "noise_var_unit": "W per subcarrier",
        "noise_var_dbm": 10.0 * sim.noise_var().log10() + 30.0,
        "power_per_re_w": cfg.power_per_re_w(),
        "bandwidth_hz": cfg.bandwidth_hz(),
        "subcarrier_spacing_hz": cfg.subcarrier_spacing_hz,
        "frame_interval_s": cfg.frame_interval_s,
        "seed": a.seed,
        "config": serde_json::to_value(&cfg)?,
    });
    // Both files are streamed, a frame at a time, so memory stays flat in the frame count: the
    // sidecar is its head, then "frames": [...] written as they come. Each file appears under
    // its name only when complete; the sidecar goes if the array cannot be put in place.
    let head = serde_json::to_string_pretty(&head)?;
    let head = head.strip_suffix("\n}").unwrap_or(&head);
    let mut sidecar = bhu_npy::AtomicFile::create(sidecar_path(&a.out))?;
    sidecar.write_all(format!("{head},\n  \"frames\": [").as_bytes())?;
    let bar = progress(a.frames as u64, "channel");
    let mut writer = bhu_npy::NpyC128Writer::create(&a.out, &shape)?;
    for f in 0..a.frames {
        let fr = sim.frame(f)?;
        let sep = if f == 0 { "\n    " } else { ",\n    " };
        let meta = serde_json::to_string(&frame_meta(f, &fr, &cfg))?;
        sidecar.write_all(format!("{sep}{meta}").as_bytes())?;
        writer.push_c128(&fr.channel.data)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    sidecar.write_all(b"\n  ]\n}\n")?;
    // Both complete and synced first; then the two renames, the sidecar first.
    let array = writer.prepare()?;
    sidecar.prepare()?.commit()?;
    if let Err(e) = array.commit() {
        let _ = std::fs::remove_file(sidecar_path(&a.out));
        return Err(e).with_context(|| format!("writing {}", a.out.display()));
    }
    eprintln!(
        "wrote {} ({} frames, σ² = {:.3e} W) and {}",
        a.out.display(),
        a.frames,
        sim.noise_var(),
        sidecar_path(&a.out).display()
    );
    Ok(())
}

fn frame_meta(f: usize, fr: &Frame, cfg: &LinkConfig) -> Value {
    let bs = cfg.bs_position_m;
    // Per link: 2-D and 3-D BS–UAV distances and the UAV height h_UT (TR 38.901 notation).
    let geometry: Vec<Value> = fr
        .positions_m
        .iter()
        .map(|p| {
            let d2 = ((p[0] - bs[0]).powi(2) + (p[1] - bs[1]).powi(2)).sqrt();
            let d3 = (d2 * d2 + (p[2] - bs[2]).powi(2)).sqrt();
            json!({"d2d_m": d2, "d3d_m": d3, "h_ut_m": p[2]})
        })
        .collect();
    json!({
        "frame": f,
        "drop": f / cfg.frames_per_drop,
        "positions_m": fr.positions_m,
        "links": serde_json::to_value(&fr.large_scale).unwrap_or(Value::Null),
        "geometry": geometry,
    })
}

// ------------------------------------------------------------------------------------------ search

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum ObjectiveName {
    /// Maximise Σ_u R_u.
    SumRate,
    /// Maximise min_u R_u.
    MinRate,
    /// Minimise max_u D_u / (R_u·B) (needs --bits).
    MinMaxLatency,
}

#[derive(Args, Debug)]
pub struct SearchArgs {
    /// Channel .npy: complex [frame, uav, subcarrier, symbol, rx, tx], [uav, subcarrier, symbol, rx, tx]
    /// or [uav, subcarrier, rx, tx].
    #[arg(long)]
    channel: PathBuf,
    /// Noise variance σ² in the file's units, > 0; default: the `noise_var` of the JSON beside the
    /// file. When both are given and differ, --noise-var wins and a note on stderr says so.
    #[arg(long, allow_negative_numbers = true)]
    noise_var: Option<f64>,
    /// What to optimise.
    #[arg(long, value_enum)]
    objective: ObjectiveName,
    /// Selected UAVs, e.g. 0,2,3 (default: all).
    #[arg(long)]
    uavs: Option<String>,
    /// Data size D_u in bits (> 0) per selected UAV, e.g. 645120,645120 (for min-max-latency and
    /// latencies).
    #[arg(long)]
    bits: Option<String>,
    /// Bandwidth B in Hz (> 0) for throughput and latency (default: the `bandwidth_hz` of the JSON
    /// beside the file, else 1.08e6). When both are given and differ, --bandwidth-hz wins and a
    /// note on stderr says so.
    #[arg(long, allow_negative_numbers = true)]
    bandwidth_hz: Option<f64>,
    /// Frame index for 6-D files.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Refuse searches with more combinations than this.
    #[arg(long, default_value_t = DEFAULT_MAX_COMBINATIONS)]
    max_combinations: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Reads one frame of a channel .npy (see [`SearchArgs::channel`]) and the frame count.
pub fn load_channel(path: &Path, frame: usize) -> Result<(UplinkChannel, usize)> {
    let arr =
        bhu_npy::read_file(path).with_context(|| format!("reading channel {}", path.display()))?;
    let data = match &arr.data {
        NpyData::C128(_) | NpyData::C64(_) => arr.data.to_c128(),
        other => bail!(
            "channel {} has dtype {}, expected complex128 or complex64",
            path.display(),
            other.descr()
        ),
    };
    let (frames, shape): (usize, [usize; 5]) = match arr.shape.as_slice() {
        &[f, u, k, s, r, t] => (f, [u, k, s, r, t]),
        &[u, k, s, r, t] => (1, [u, k, s, r, t]),
        &[u, k, r, t] => (1, [u, k, 1, r, t]),
        other => bail!(
            "channel {} has shape {other:?}; expected [frame, uav, subcarrier, symbol, rx, tx], [uav, subcarrier, symbol, rx, tx] or [uav, subcarrier, rx, tx]",
            path.display()
        ),
    };
    if frame >= frames {
        bail!("--frame {frame} out of range: the file has {frames} frame(s)");
    }
    let per = shape.iter().product::<usize>();
    let slice = data[frame * per..(frame + 1) * per].to_vec();
    let ch =
        UplinkChannel::new(shape, slice).with_context(|| format!("channel {}", path.display()))?;
    Ok((ch, frames))
}

/// The channel file's JSON sidecar: `None` when there is none; an error naming the file when it
/// exists but cannot be read or is not a JSON object (a malformed sidecar is never ignored).
fn sidecar(channel: &Path) -> Result<Option<Value>> {
    let path = sidecar_path(channel);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e)
                .with_context(|| format!("reading the channel's sidecar {}", path.display()))
        }
    };
    let meta: Value = serde_json::from_str(&text)
        .with_context(|| format!("the channel's sidecar {} is malformed", path.display()))?;
    if !meta.is_object() {
        bail!(
            "the channel's sidecar {} is malformed: expected a JSON object, got {}",
            path.display(),
            meta
        );
    }
    Ok(Some(meta))
}

/// A positive physical value `key` of a sidecar: `None` when the key is absent, an error naming
/// the file and the key when it is not a finite number > 0.
fn sidecar_positive(meta: &Value, key: &str, what: &str, channel: &Path) -> Result<Option<f64>> {
    let v = match meta.get(key) {
        None => return Ok(None),
        Some(v) => v,
    };
    let x = v.as_f64().ok_or_else(|| {
        anyhow!(
            "the channel's sidecar {}: {key} must be a number, got {v}",
            sidecar_path(channel).display()
        )
    })?;
    positive(key, what, x)
        .map(Some)
        .with_context(|| format!("the channel's sidecar {}", sidecar_path(channel).display()))
}

/// σ² from the channel file's JSON sidecar (checked: finite and > 0; a malformed sidecar is an
/// error naming it).
pub fn sidecar_noise_var(channel: &Path) -> Result<f64> {
    sidecar(channel)?
        .map(|m| sidecar_positive(&m, "noise_var", "noise variance", channel))
        .transpose()?
        .flatten()
        .ok_or_else(|| {
            anyhow!(
                "no {} with a noise_var beside the channel",
                sidecar_path(channel).display()
            )
        })
}

/// An option that overrides a sidecar value: the option if given (with a note on stderr when
/// the sidecar says otherwise), else the sidecar's value.
fn option_over_sidecar(
    option: &str,
    given: Option<f64>,
    from_sidecar: Option<f64>,
    key: &str,
    channel: &Path,
) -> Option<f64> {
    if let (Some(g), Some(f)) = (given, from_sidecar) {
        if (g - f).abs() > 1e-12 * g.abs().max(f.abs()) {
            eprintln!(
                "note: {option} {g:e} overrides {key} = {f:e} of {}",
                sidecar_path(channel).display()
            );
        }
    }
    given.or(from_sidecar)
}

fn search(a: &SearchArgs) -> Result<()> {
    // Options first, then the files: every bad value is named before any work.
    if let Some(x) = a.noise_var {
        positive("--noise-var", "noise variance", x)?;
    }
    if let Some(b) = a.bandwidth_hz {
        positive("--bandwidth-hz", "bandwidth in Hz", b)?;
    }
    let bits: Option<Vec<f64>> = a
        .bits
        .as_deref()
        .map(|s| parse_list(s, "--bits"))
        .transpose()?;
    if let Some(b) = &bits {
        check_bits("--bits", b)?;
    }
    let (ch, _) = load_channel(&a.channel, a.frame)?;
    let meta = sidecar(&a.channel)?;
    let (side_nv, side_bw) = match &meta {
        Some(m) => (
            sidecar_positive(m, "noise_var", "noise variance", &a.channel)?,
            sidecar_positive(m, "bandwidth_hz", "bandwidth in Hz", &a.channel)?,
        ),
        None => (None, None),
    };
    let noise_var =
        option_over_sidecar("--noise-var", a.noise_var, side_nv, "noise_var", &a.channel)
            .ok_or_else(|| {
                anyhow!(
                    "--noise-var is required: no {} with a noise_var beside the channel",
                    sidecar_path(&a.channel).display()
                )
            })?;
    let bandwidth_hz = option_over_sidecar(
        "--bandwidth-hz",
        a.bandwidth_hz,
        side_bw,
        "bandwidth_hz",
        &a.channel,
    )
    .unwrap_or(1.08e6);
    let uavs: Vec<usize> = match &a.uavs {
        Some(s) => parse_uav_list(s, "--uavs")?,
        None => (0..ch.uavs).collect(),
    };
    if let Some(b) = &bits {
        if b.len() != uavs.len() {
            bail!(
                "--bits lists {} sizes for {} selected UAVs",
                b.len(),
                uavs.len()
            );
        }
    }
    let objective = match a.objective {
        ObjectiveName::SumRate => Objective::SumRate,
        ObjectiveName::MinRate => Objective::MinRate,
        ObjectiveName::MinMaxLatency => Objective::MinMaxLatency {
            bits: bits.clone().ok_or_else(|| {
                anyhow!("--objective min-max-latency needs --bits (one size per selected UAV)")
            })?,
            bandwidth_hz,
        },
    };
    let cb = Codebook::for_ports(ch.tx)
        .with_context(|| format!("the channel has {} transmit antennas", ch.tx))?;
    let problem = SearchProblem {
        channel: &ch,
        codebook: &cb,
        powers: vec![1.0; uavs.len()],
        uavs: uavs.clone(),
        noise_var,
    };
    let t0 = std::time::Instant::now();
    let r = exhaustive_search(&problem, &objective, a.max_combinations)?;
    let elapsed = t0.elapsed().as_secs_f64();
    let singles: Vec<Value> = uavs
        .iter()
        .map(|&u| {
            best_single(&ch, &cb, u, 1.0, noise_var).map(|s| {
                let c = &cb.codewords[s.codewords[0]];
                json!({"uav": u, "index": s.codewords[0], "i11": c.i11, "i12": c.i12, "i2": c.i2, "rate_bps_hz": s.rates[0]})
            })
        })
        .collect::<Result<_, _>>()?;
    let codewords: Vec<Value> = uavs
        .iter()
        .zip(&r.codewords)
        .map(|(&u, &k)| {
            let c = &cb.codewords[k];
            json!({"uav": u, "index": k, "i11": c.i11, "i12": c.i12, "i2": c.i2})
        })
        .collect();
    let latencies: Option<Vec<Value>> = bits.as_ref().map(|b| {
        r.rates
            .iter()
            .zip(b)
            .map(|(&rate, &d)| finite_or_null(latency_s(d, rate, bandwidth_hz)))
            .collect()
    });
    let out = json!({
        "objective": objective.name(),
        "objective_value": r.objective,
        "objective_unit": if matches!(objective, Objective::MinMaxLatency { .. }) { "s" } else { "bit/s/Hz" },
        "uavs": uavs,
        "codewords": codewords,
        "rates_bps_hz": r.rates,
        "throughput_bps": r.rates.iter().map(|x| x * bandwidth_hz).collect::<Vec<_>>(),
        "latency_s": latencies,
        "bandwidth_hz": bandwidth_hz,
        "noise_var": noise_var,
        "frame": a.frame,
        "resource_elements": ch.resource_elements(),
        "combinations": r.combinations,
        "elapsed_s": elapsed,
        "single_user_best": singles,
    });
    if a.json {
        return print_json(&out);
    }
    println!(
        "{} over {} combinations in {:.3} s: objective {:.6} {}",
        objective.name(),
        r.combinations,
        elapsed,
        r.objective,
        out["objective_unit"].as_str().unwrap_or("")
    );
    println!(
        "{:>4} {:>6} {:>4} {:>4} {:>3} {:>10}",
        "UAV", "index", "i11", "i12", "i2", "bit/s/Hz"
    );
    for (j, &u) in uavs.iter().enumerate() {
        let c = &cb.codewords[r.codewords[j]];
        println!(
            "{u:>4} {:>6} {:>4} {:>4} {:>3} {:>10.4}",
            r.codewords[j], c.i11, c.i12, c.i2, r.rates[j]
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------- simulate

#[derive(Args, Debug, Clone)]
pub struct SimulateArgs {
    /// Link configuration (TOML); defaults if absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of frames.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (per_uav.csv, per_frame.csv, summary.json, rate_cdf.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Objective of the joint exhaustive search policy.
    #[arg(long, value_enum, default_value_t = ObjectiveName::SumRate)]
    pub objective: ObjectiveName,
    /// Data size per UAV in bits, > 0 (for latencies and min-max-latency). Default:
    /// 480×224×3×8 × κ=0.25.
    #[arg(long, default_value_t = DEFAULT_BITS_PER_UAV, allow_negative_numbers = true)]
    pub bits: f64,
    /// OFDM symbols (from the first) whose channel the precoder search sees (CSI at the slot start);
    /// rates are always averaged over every symbol.
    #[arg(long, default_value_t = 1)]
    pub search_symbols: usize,
}

/// One policy's outcome in one frame.
#[derive(Clone, Debug)]
pub struct PolicyFrame {
    pub policy: &'static str,
    pub codewords: Vec<usize>,
    pub rates: Vec<f64>,
    pub sinr_db: Vec<f64>,
    pub latencies_s: Vec<f64>,
}

/// Summary of a simulation, for the demo's table.
#[derive(Clone, Debug)]
pub struct SimulationSummary {
    /// Per frame: every link's large-scale state, the policies' outcomes and the bounds (the
    /// channel itself is not kept, so memory grows by about a kilobyte per frame).
    pub frames: Vec<(Vec<LargeScale>, Vec<PolicyFrame>, bounds::BoundsReport)>,
    pub noise_var: f64,
    pub bandwidth_hz: f64,
    pub bits: f64,
    pub codebook: Codebook,
    pub elapsed_s: f64,
}

impl PolicyFrame {
    fn new(policy: &'static str, o: PrecoderOutcome) -> Self {
        Self {
            policy,
            codewords: o.codewords,
            rates: o.rates,
            sinr_db: o.sinr_db,
            latencies_s: o.latencies_s,
        }
    }
}

/// Memory a simulated frame keeps per UAV until the outputs are written (its large-scale state,
/// the policies' codewords, rates, SINRs and latencies, and the CSV rows), bytes; an upper
/// estimate (measured: the resident set grows by 31 KB per 4-UAV frame).
const SIMULATED_BYTES_PER_UAV_FRAME: u128 = 8192;

/// Runs the simulation and writes its outputs; returns the per-frame results.
pub fn simulate(a: &SimulateArgs) -> Result<SimulationSummary> {
    let cfg = load_config(a.config.as_deref())?;
    if a.frames == 0 {
        bail!("--frames must be ≥ 1");
    }
    check_bits("--bits", &[a.bits])?;
    if a.search_symbols == 0 {
        bail!("--search-symbols must be ≥ 1");
    }
    let sim = ChannelSimulator::new(cfg.clone(), a.seed)?;
    let cb = Codebook::for_ports(cfg.uav_array.ports())
        .context("the UAV array's port count has no Type-I codebook")?;
    let (noise_var, bandwidth_hz) = (sim.noise_var(), cfg.bandwidth_hz());
    let n = cfg.uav_positions_m.len();
    let objective = match a.objective {
        ObjectiveName::SumRate => Objective::SumRate,
        ObjectiveName::MinRate => Objective::MinRate,
        ObjectiveName::MinMaxLatency => Objective::MinMaxLatency {
            bits: vec![a.bits; n],
            bandwidth_hz,
        },
    };
    crate::output::check_memory(
        &format!("--frames {}", a.frames),
        a.frames as u128 * (n as u128 * SIMULATED_BYTES_PER_UAV_FRAME + 256),
        "simulate fewer frames per run",
    )?;
    let t0 = std::time::Instant::now();
    let bar = progress(a.frames as u64, "simulate");
    let mut frames = Vec::with_capacity(a.frames);
    for f in 0..a.frames {
        let fr = sim.frame(f)?;
        let csi = first_symbols(&fr.channel, a.search_symbols)?;
        let policies: Vec<PolicyFrame> = link_policies(
            &fr.channel,
            &csi,
            &cb,
            &objective,
            &vec![a.bits; n],
            noise_var,
            bandwidth_hz,
            DEFAULT_MAX_COMBINATIONS,
        )?
        .into_iter()
        .map(|(name, o)| PolicyFrame::new(name, o))
        .collect();
        let w: Vec<&[C64]> = policies[0]
            .codewords
            .iter()
            .map(|&k| cb.codewords[k].w.as_slice())
            .collect();
        let b = bounds::bounds(
            &fr.channel,
            &(0..n).collect::<Vec<_>>(),
            &w,
            &vec![1.0; n],
            noise_var,
        )?;
        frames.push((fr.large_scale, policies, b));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let summary = SimulationSummary {
        frames,
        noise_var,
        bandwidth_hz,
        bits: a.bits,
        codebook: cb,
        elapsed_s: t0.elapsed().as_secs_f64(),
    };
    write_simulation(&a.out, &summary, &cfg, a)?;
    Ok(summary)
}

fn write_simulation(
    dir: &Path,
    s: &SimulationSummary,
    cfg: &LinkConfig,
    a: &SimulateArgs,
) -> Result<()> {
    ensure_dir(dir)?;
    let mut per_uav = String::from(
        "frame,drop,uav,los,pathloss_db,shadow_fading_db,policy,index,i11,i12,i2,sinr_db_mean,rate_bps_hz,throughput_bps,latency_s\n",
    );
    let mut per_frame = String::from(
        "frame,policy,min_rate_bps_hz,total_rate_bps_hz,max_latency_s,sic_bound_bps_hz,interference_free_sum_bps_hz,eigen_sum_bps_hz\n",
    );
    for (f, (fr, policies, b)) in s.frames.iter().enumerate() {
        for p in policies {
            for (u, ls) in fr.iter().enumerate().take(p.rates.len()) {
                let c = &s.codebook.codewords[p.codewords[u]];
                let _ = writeln!(
                    per_uav,
                    "{f},{},{u},{},{:.4},{:.4},{},{},{},{},{},{:.4},{:.6},{:.1},{:.6e}",
                    f / cfg.frames_per_drop,
                    ls.los as u8,
                    ls.pathloss_db,
                    ls.shadow_fading_db,
                    p.policy,
                    p.codewords[u],
                    c.i11,
                    c.i12,
                    c.i2,
                    p.sinr_db[u],
                    p.rates[u],
                    p.rates[u] * s.bandwidth_hz,
                    p.latencies_s[u]
                );
            }
            let min = p.rates.iter().cloned().fold(f64::INFINITY, f64::min);
            let total: f64 = p.rates.iter().sum();
            let lat = p.latencies_s.iter().cloned().fold(0.0, f64::max);
            let _ = writeln!(
                per_frame,
                "{f},{},{min:.6},{total:.6},{lat:.6e},{:.6},{:.6},{:.6}",
                p.policy, b.sum_rate_sic, b.interference_free_sum, b.eigen_sum
            );
        }
    }
    write_atomic(&dir.join("per_uav.csv"), per_uav.as_bytes())?;
    write_atomic(&dir.join("per_frame.csv"), per_frame.as_bytes())?;
    let policies = ["joint-search", "single-best", "fixed-0"];
    let collect = |pi: usize, f: &dyn Fn(&PolicyFrame) -> f64| -> Vec<f64> {
        s.frames.iter().map(|(_, p, _)| f(&p[pi])).collect()
    };
    let min_rate = |p: &PolicyFrame| p.rates.iter().cloned().fold(f64::INFINITY, f64::min);
    let total_rate = |p: &PolicyFrame| p.rates.iter().sum::<f64>();
    let max_lat = |p: &PolicyFrame| p.latencies_s.iter().cloned().fold(0.0, f64::max);
    let mut summary = serde_json::Map::new();
    for (pi, name) in policies.iter().enumerate() {
        summary.insert(
            name.to_string(),
            json!({
                "median_min_rate_bps_hz": median(collect(pi, &min_rate)),
                "median_total_rate_bps_hz": median(collect(pi, &total_rate)),
                "median_max_latency_s": median(collect(pi, &max_lat)),
            }),
        );
    }
    let bound = |f: &dyn Fn(&bounds::BoundsReport) -> f64| {
        median(s.frames.iter().map(|(_, _, b)| f(b)).collect())
    };
    summary.insert(
        "bounds".into(),
        json!({
            "median_sic_bps_hz": bound(&|b| b.sum_rate_sic),
            "median_interference_free_sum_bps_hz": bound(&|b| b.interference_free_sum),
            "median_eigen_sum_bps_hz": bound(&|b| b.eigen_sum),
        }),
    );
    let out = json!({
        "frames": s.frames.len(),
        "seed": a.seed,
        "objective": format!("{:?}", a.objective),
        "bits_per_uav": s.bits,
        "noise_var_w": s.noise_var,
        "bandwidth_hz": s.bandwidth_hz,
        "elapsed_s": s.elapsed_s,
        "policies": summary,
        "config": serde_json::to_value(cfg)?,
    });
    write_json(&dir.join("summary.json"), &out)?;
    let series = |f: &dyn Fn(&PolicyFrame) -> f64| -> Vec<CdfSeries> {
        policies
            .iter()
            .enumerate()
            .map(|(pi, name)| CdfSeries {
                label: name.to_string(),
                values: collect(pi, f),
                color: PALETTE[pi],
            })
            .collect()
    };
    let mut total = series(&total_rate);
    total.push(CdfSeries {
        label: "MMSE-SIC bound".into(),
        values: s.frames.iter().map(|(_, _, b)| b.sum_rate_sic).collect(),
        color: PALETTE[3],
    });
    total.push(CdfSeries {
        label: "eigen-BF bound".into(),
        values: s.frames.iter().map(|(_, _, b)| b.eigen_sum).collect(),
        color: PALETTE[4],
    });
    cdf_panels(
        &dir.join("rate_cdf.png"),
        "rate (bit/s/Hz)",
        &[
            ("Minimum UAV rate".into(), series(&min_rate)),
            ("Total rate".into(), total),
        ],
    )?;
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}
