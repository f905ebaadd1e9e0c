//! `bhu sparsify`: Top-K sparsification of one image, packet decoding, and the κ sweep.

use crate::output::{ensure_dir, print_json, write_all_atomic, write_atomic};
use crate::plot::{line_panels, LineSeries2, PALETTE};
use anyhow::{anyhow, bail, Context, Result};
use bhu_npy::{NpyArray, NpyData};
use bhu_sparse::cost::paper_bits;
use bhu_sparse::image::Image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::packet::{DecodeLimits, IndexCoding};
use bhu_sparse::pipeline::{receive, receive_with, received_image, transmit, SparsifyParams};
use bhu_sparse::recon::{ReconForm, ReconParams};
use bhu_sparse::score::ScoreKind;
use clap::{Args, ValueEnum};
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum FormName {
    /// Normalised over received pixels only (default).
    Masked,
    /// Eq. `Gaussian interpolation` as written: normalised over all window weights.
    Formula,
}

/// Top-K sparsification (paper §IV.A): score an importance map, keep the ⌊κ·X·Y⌋ best pixels, pack
/// them (header, bitmap or delta-coded index set, M-bit values, CRC-32), reconstruct by Gaussian
/// interpolation. Three modes: one image (default), `--decode PACKET`, `--sweep`.
#[derive(Args, Debug)]
pub struct SparsifyArgs {
    /// Input image (PNG or JPEG). Grey images have 1 channel, colour images 3.
    #[arg(long)]
    image: Option<PathBuf>,
    /// Top-K ratio κ ∈ (0, 1].
    #[arg(long, allow_negative_numbers = true)]
    kappa: Option<f64>,
    /// Importance map: uniform, random, gradient (Sobel of luminance) or an .npy [H, W] file.
    #[arg(long, default_value = "gradient")]
    importance: String,
    /// Score: paper (eq. importance score), dhd (sigmoid variant) or raw.
    #[arg(long, default_value = "paper")]
    score: String,
    /// Resize the image to W×H pixels first (e.g. 480x224), bilinear.
    #[arg(long)]
    resize: Option<String>,
    /// Bits per value M (1..=16).
    #[arg(long, default_value_t = 8)]
    bits: u8,
    /// Gaussian distance factor σ in pixels (> 0).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    sigma: f32,
    /// Reconstruction form.
    #[arg(long, value_enum, default_value_t = FormName::Masked)]
    form: FormName,
    /// Seed of the random importance map.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// UAV id written into the packet header.
    #[arg(long, default_value_t = 0)]
    uav_id: u16,
    /// Frame id written into the packet header.
    #[arg(long, default_value_t = 0)]
    frame_id: u32,
    /// Rebuild an image from a packet alone (writes the PNG given by --out).
    #[arg(long)]
    decode: Option<PathBuf>,
    /// Largest frame (X·Y pixels) a packet given to --decode may declare; the default is just
    /// above a 1920×1080 image, the format's own ceiling is 2^28.
    #[arg(long, default_value_t = bhu_sparse::packet::DEFAULT_MAX_DECODE_PIXELS)]
    max_decode_pixels: u64,
    /// Largest image (X·Y pixels, after --resize) that --image may give; the default, just above
    /// 1920×1080, is the largest frame a default receiver accepts; the format's ceiling is 2^28.
    /// Checked on the file's header before the image is decoded.
    #[arg(long, default_value_t = bhu_sparse::packet::DEFAULT_MAX_DECODE_PIXELS)]
    max_image_pixels: u64,
    /// Sweep κ = 0.05…1.0 for every built-in importance map: CSV and PNG of PSNR and packet size.
    #[arg(long)]
    sweep: bool,
    /// Output directory (or the PNG path with --decode).
    #[arg(long)]
    out: PathBuf,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: &SparsifyArgs) -> Result<()> {
    if let Some(p) = &a.decode {
        return decode(a, p);
    }
    let path = a
        .image
        .as_ref()
        .ok_or_else(|| anyhow!("--image is required (or --decode PACKET)"))?;
    if a.max_image_pixels == 0 || a.max_image_pixels > bhu_sparse::packet::MAX_PIXELS {
        bail!(
            "--max-image-pixels must be in 1..={}, got {}",
            bhu_sparse::packet::MAX_PIXELS,
            a.max_image_pixels
        );
    }
    let image = load_image(path, a.resize.as_deref(), a.max_image_pixels)?;
    let score: ScoreKind = a.score.parse()?;
    let recon = recon_params(a)?;
    if a.sweep {
        return sweep(a, &image, score, &recon);
    }
    let kappa = a
        .kappa
        .ok_or_else(|| anyhow!("--kappa is required (a ratio in (0, 1])"))?;
    let importance = importance_map(&a.importance, &image, a.seed)?;
    let tx = transmit(&image, &importance, &params_at(a, kappa, score))?;
    let (recon_img, packet) = receive(&tx.packet, &recon)?;
    let (sparse, mask) = received_image(&packet);
    let psnr = recon_img.psnr_db(&image)?;
    let summary = json!({
        "width": image.width,
        "height": image.height,
        "channels": image.channels,
        "kappa": kappa,
        "selected": tx.indices.len(),
        "paper_bits": paper_bits(kappa, image.width, image.height, image.channels, a.bits),
        "packet_bytes": tx.packet.len(),
        "psnr_db": if psnr.is_finite() { json!(psnr) } else { Value::Null },
        "index_coding": coding_name(&packet.header.coding),
        "bits": a.bits,
        "sigma": a.sigma,
        "score": a.score,
        "importance": a.importance,
    });
    // Everything is computed; now write the set, all of it or nothing.
    let mask_npy = NpyArray::new(vec![image.height, image.width], NpyData::U8(mask.clone()))?;
    let mask_img = Image::new(
        1,
        image.height,
        image.width,
        mask.iter().map(|&m| m as f32).collect(),
    )?;
    let files = vec![
        (a.out.join("mask.npy"), bhu_npy::to_npy_bytes(&mask_npy)),
        (a.out.join("mask.png"), png_bytes(&mask_img)?),
        (a.out.join("sparse.png"), png_bytes(&sparse)?),
        (a.out.join("recon.png"), png_bytes(&recon_img)?),
        (a.out.join("packet.bin"), tx.packet.clone()),
    ];
    ensure_dir(&a.out)?;
    write_all_atomic(&files)?;
    if a.json {
        print_json(&summary)
    } else {
        println!(
            "{}×{}×{}: kept {} pixels (κ = {kappa}), packet {} bytes ({}), paper D_u = {:.0} bits, PSNR {:.2} dB → {}",
            image.width,
            image.height,
            image.channels,
            tx.indices.len(),
            tx.packet.len(),
            coding_name(&packet.header.coding),
            summary["paper_bits"].as_f64().unwrap_or(0.0),
            psnr,
            a.out.display()
        );
        Ok(())
    }
}

/// The sparsifier's parameters at one κ, the rest from the options.
fn params_at(a: &SparsifyArgs, kappa: f64, score: ScoreKind) -> SparsifyParams {
    SparsifyParams {
        kappa,
        score,
        bits: a.bits,
        uav_id: a.uav_id,
        frame_id: a.frame_id,
    }
}

/// Largest bit depth M of a transmitted value (the packet format's 16-bit values).
const MAX_BITS: u8 = 16;
/// Largest reconstruction distance factor σ, pixels (the window grows as 3σ).
const MAX_SIGMA_PX: f32 = 100.0;
/// Largest side of `--resize`, pixels.
const MAX_RESIZE_SIDE: u32 = 16384;

fn recon_params(a: &SparsifyArgs) -> Result<ReconParams> {
    if !(1..=MAX_BITS).contains(&a.bits) {
        bail!(
            "--bits must be 1..={MAX_BITS} bits per value, got {}",
            a.bits
        );
    }
    if !(a.sigma.is_finite() && a.sigma > 0.0 && a.sigma <= MAX_SIGMA_PX) {
        bail!(
            "--sigma must be in (0, {MAX_SIGMA_PX}] pixels, got {}",
            a.sigma
        );
    }
    Ok(ReconParams {
        sigma: a.sigma,
        radius: None,
        form: match a.form {
            FormName::Masked => ReconForm::Masked,
            FormName::Formula => ReconForm::Formula,
        },
        keep_received: true,
    })
}

fn coding_name(c: &IndexCoding) -> String {
    match c {
        IndexCoding::Bitmap => "bitmap".into(),
        IndexCoding::DeltaVarint => "delta-varint".into(),
        IndexCoding::DeltaRice { k } => format!("delta-rice(k={k})"),
    }
}

fn decode(a: &SparsifyArgs, path: &Path) -> Result<()> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let recon = recon_params(a)?;
    if a.max_decode_pixels == 0 || a.max_decode_pixels > bhu_sparse::packet::MAX_PIXELS {
        bail!(
            "--max-decode-pixels must be in 1..={}, got {}",
            bhu_sparse::packet::MAX_PIXELS,
            a.max_decode_pixels
        );
    }
    let limits = DecodeLimits {
        max_pixels: a.max_decode_pixels,
    };
    let (img, packet) = receive_with(&bytes, &recon, &limits)
        .with_context(|| format!("decoding {}", path.display()))?;
    write_png(&a.out, &img)?;
    let h = &packet.header;
    let out = json!({
        "uav_id": h.uav_id, "frame_id": h.frame_id, "width": h.width, "height": h.height,
        "channels": h.channels, "bits": h.bits, "kappa": h.kappa, "selected": h.count,
        "index_coding": coding_name(&h.coding), "packet_bytes": bytes.len(),
    });
    if a.json {
        print_json(&out)
    } else {
        println!(
            "packet from UAV {} frame {}: {}×{}×{}, {} pixels → {}",
            h.uav_id,
            h.frame_id,
            h.width,
            h.height,
            h.channels,
            h.count,
            a.out.display()
        );
        Ok(())
    }
}

/// Parses "480x224".
fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| anyhow!("--resize must look like 480x224, got '{s}'"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| anyhow!("--resize width '{w}' is not a number"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| anyhow!("--resize height '{h}' is not a number"))?;
    if w == 0 || h == 0 || w > MAX_RESIZE_SIDE || h > MAX_RESIZE_SIDE {
        bail!("--resize {w}x{h}: each side must be 1..={MAX_RESIZE_SIDE}");
    }
    Ok((w, h))
}

/// Memory the sparsifier holds per pixel of its image, bytes: the decoded file and its RGB copy,
/// the f32 planes, the importance map, the selection's sort keys, the reconstruction and its
/// weights and the written PNG (an upper estimate of what `bhu sparsify --image` allocates).
const SPARSIFY_BYTES_PER_PIXEL: u128 = 64;

/// Loads a PNG/JPEG as an [`Image`] (grey → 1 channel, otherwise RGB), optionally resized.
/// The file's declared size and the --resize target must each be at most `max_pixels` (X·Y),
/// and their memory within the limit; both are checked on the header, before decoding.
pub fn load_image(path: &Path, resize: Option<&str>, max_pixels: u64) -> Result<Image> {
    // The format comes from the file's content (the extension only as a fallback), so a PNG
    // named .jpg or without an extension still reads.
    let open = || {
        image::io::Reader::open(path)
            .and_then(|r| r.with_guessed_format())
            .with_context(|| format!("cannot read image {}", path.display()))
    };
    let (w0, h0) = open()?
        .into_dimensions()
        .with_context(|| format!("cannot read image {}", path.display()))?;
    let size = resize.map(parse_size).transpose()?;
    // The image that is sent must fit the limit; a file that is resized only has to be decodable
    // (the format's ceiling) and fit in memory.
    let (w, h) = size.unwrap_or((w0, h0));
    let pixels = w as u64 * h as u64;
    if pixels > max_pixels {
        bail!(
            "{} {} {w}×{h} = {pixels} pixels, above --max-image-pixels {max_pixels} (the largest \
             frame a default receiver accepts): --resize it, or raise --max-image-pixels",
            path.display(),
            if size.is_some() {
                "is resized to"
            } else {
                "is"
            }
        );
    }
    let source = w0 as u64 * h0 as u64;
    if source > bhu_sparse::packet::MAX_PIXELS {
        bail!(
            "{} is {w0}×{h0} = {source} pixels, above the format's ceiling of {}",
            path.display(),
            bhu_sparse::packet::MAX_PIXELS
        );
    }
    let (lw, lh) = if source >= pixels { (w0, h0) } else { (w, h) };
    crate::output::check_memory(
        &format!("{} at {lw}×{lh}", path.display()),
        source.max(pixels) as u128 * SPARSIFY_BYTES_PER_PIXEL,
        "--resize it to a smaller size",
    )?;
    let dynimg = open()?
        .decode()
        .with_context(|| format!("cannot read image {}", path.display()))?;
    let grey = matches!(
        dynimg.color(),
        image::ColorType::L8
            | image::ColorType::L16
            | image::ColorType::La8
            | image::ColorType::La16
    );
    let (c, w, h, bytes) = if grey {
        let mut g = dynimg.to_luma8();
        if let Some((w, h)) = size {
            g = image::imageops::resize(&g, w, h, image::imageops::FilterType::Triangle);
        }
        (1, g.width(), g.height(), g.into_raw())
    } else {
        let mut g = dynimg.to_rgb8();
        if let Some((w, h)) = size {
            g = image::imageops::resize(&g, w, h, image::imageops::FilterType::Triangle);
        }
        (3, g.width(), g.height(), g.into_raw())
    };
    Ok(Image::from_interleaved_u8(
        c, h as usize, w as usize, &bytes,
    )?)
}

/// Writes an image as PNG (atomically).
pub fn write_png(path: &Path, img: &Image) -> Result<()> {
    write_atomic(path, &png_bytes(img)?)
}

/// The PNG file of a 1- or 3-channel image.
pub fn png_bytes(img: &Image) -> Result<Vec<u8>> {
    let raw = img.to_interleaved_u8();
    let color = if img.channels == 1 {
        image::ColorType::L8
    } else if img.channels == 3 {
        image::ColorType::Rgb8
    } else {
        bail!("cannot write a {}-channel PNG", img.channels)
    };
    let mut out = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut out),
        &raw,
        img.width as u32,
        img.height as u32,
        color,
    )?;
    Ok(out)
}

fn importance_map(name: &str, image: &Image, seed: u64) -> Result<ImportanceMap> {
    Ok(match name {
        "uniform" => ImportanceMap::uniform(image.height, image.width),
        "random" => ImportanceMap::random(image.height, image.width, seed),
        "gradient" => ImportanceMap::gradient(image),
        file => {
            let arr = bhu_npy::read_file(file).with_context(|| {
                format!("--importance '{file}' is neither uniform, random, gradient nor a readable .npy file")
            })?;
            let m = ImportanceMap::from_npy(&arr)?;
            if m.height != image.height || m.width != image.width {
                bail!(
                    "importance map {file} is {}×{} (H×W) but the image is {}×{}",
                    m.height,
                    m.width,
                    image.height,
                    image.width
                );
            }
            m
        }
    })
}

/// κ values of the sweep.
pub const SWEEP_KAPPAS: [f64; 13] = [
    0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0,
];

fn sweep(a: &SparsifyArgs, image: &Image, score: ScoreKind, recon: &ReconParams) -> Result<()> {
    let maps = ["uniform", "random", "gradient"];
    let mut csv = String::from(
        "importance,score,kappa,selected,paper_bits,packet_bytes,index_coding,psnr_db\n",
    );
    let mut rows = Vec::new();
    let mut psnr_series = Vec::new();
    let mut size_series = Vec::new();
    let bar = crate::output::progress((maps.len() * SWEEP_KAPPAS.len()) as u64, "sweep");
    for (mi, name) in maps.iter().enumerate() {
        let importance = importance_map(name, image, a.seed)?;
        let (mut ps, mut sz) = (Vec::new(), Vec::new());
        for &kappa in &SWEEP_KAPPAS {
            let tx = transmit(image, &importance, &params_at(a, kappa, score))?;
            let (img, packet) = receive(&tx.packet, recon)?;
            let psnr = img.psnr_db(image)?;
            let d_u = paper_bits(kappa, image.width, image.height, image.channels, a.bits);
            let _ = writeln!(
                csv,
                "{name},{},{kappa},{},{d_u},{},{},{psnr:.4}",
                a.score,
                tx.indices.len(),
                tx.packet.len(),
                coding_name(&packet.header.coding)
            );
            rows.push(json!({"importance": name, "kappa": kappa, "selected": tx.indices.len(), "paper_bits": d_u,
                "packet_bytes": tx.packet.len(), "psnr_db": if psnr.is_finite() { json!(psnr) } else { Value::Null }}));
            if psnr.is_finite() {
                ps.push((kappa, psnr));
            }
            sz.push((kappa, tx.packet.len() as f64 / 1e3));
            bar.inc(1);
        }
        psnr_series.push(LineSeries2 {
            label: name.to_string(),
            points: ps,
            color: PALETTE[mi],
        });
        size_series.push(LineSeries2 {
            label: format!("{name} packet"),
            points: sz,
            color: PALETTE[mi],
        });
    }
    bar.finish_and_clear();
    size_series.push(LineSeries2 {
        label: "paper D_u / 8".into(),
        points: SWEEP_KAPPAS
            .iter()
            .map(|&k| {
                (
                    k,
                    paper_bits(k, image.width, image.height, image.channels, a.bits) / 8e3,
                )
            })
            .collect(),
        color: PALETTE[5],
    });
    ensure_dir(&a.out)?;
    // The plot is drawn beside, then written with the CSV as one set (both or neither).
    let drawn = a.out.join(format!(".sweep.draw{}.png", std::process::id()));
    let plot = line_panels(
        &drawn,
        "κ (Top-K ratio)",
        &[
            (
                format!("Reconstruction PSNR (score {})", a.score),
                "PSNR (dB)".to_string(),
                psnr_series,
            ),
            ("Packet size".to_string(), "kB".to_string(), size_series),
        ],
    )
    .and_then(|()| std::fs::read(&drawn).with_context(|| format!("reading {}", drawn.display())));
    let _ = std::fs::remove_file(&drawn);
    write_all_atomic(&[
        (a.out.join("sweep.csv"), csv.into_bytes()),
        (a.out.join("sweep.png"), plot?),
    ])?;
    if a.json {
        print_json(
            &json!({"rows": rows, "csv": a.out.join("sweep.csv"), "plot": a.out.join("sweep.png")}),
        )
    } else {
        println!(
            "wrote {}/sweep.csv and sweep.png ({} points)",
            a.out.display(),
            rows.len()
        );
        Ok(())
    }
}
