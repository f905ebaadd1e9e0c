//! The whole transmission path of one UAV image: score → select → encode, and on the ground
//! decode → reconstruct.

use crate::image::Image;
use crate::importance::ImportanceMap;
use crate::packet::{self, DecodeLimits, Packet};
use crate::recon::{PacketPixels, ReconParams, Reconstructor};
use crate::score::{scores_into, ScoreKind};
use crate::select::select_top_k_into;
use crate::SparseError;

/// Sender-side parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparsifyParams {
    /// Top-K ratio κ ∈ (0, 1].
    pub kappa: f64,
    /// Score used for the selection. Default: the paper's.
    pub score: ScoreKind,
    /// Bits per value M (1..=16). Default 8.
    pub bits: u8,
    pub uav_id: u16,
    pub frame_id: u32,
}

impl Default for SparsifyParams {
    fn default() -> Self {
        Self {
            kappa: 0.25,
            score: ScoreKind::Paper,
            bits: 8,
            uav_id: 0,
            frame_id: 0,
        }
    }
}

/// What the UAV sends.
#[derive(Clone, Debug, PartialEq)]
pub struct Transmission {
    /// Selected pixel indices, ascending.
    pub indices: Vec<u32>,
    /// The encoded packet.
    pub packet: Vec<u8>,
}

/// Scores the importance map, selects the Top-K pixels and encodes them.
pub fn transmit(
    image: &Image,
    importance: &ImportanceMap,
    p: &SparsifyParams,
) -> Result<Transmission, SparseError> {
    let mut tx = Transmitter::new(*p);
    let packet = tx.transmit(image, importance)?;
    Ok(Transmission {
        indices: std::mem::take(&mut tx.indices),
        packet,
    })
}

/// The UAV's side for one stream of frames: keeps its score, key and index buffers.
#[derive(Clone, Debug)]
pub struct Transmitter {
    pub params: SparsifyParams,
    scores: Vec<f64>,
    keys: Vec<u64>,
    indices: Vec<u32>,
}

impl Transmitter {
    pub fn new(params: SparsifyParams) -> Self {
        Self {
            params,
            scores: Vec::new(),
            keys: Vec::new(),
            indices: Vec::new(),
        }
    }

    /// Selected pixel indices of the last frame, ascending.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }

    /// Scores, selects and encodes one frame; returns the packet.
    pub fn transmit(
        &mut self,
        image: &Image,
        importance: &ImportanceMap,
    ) -> Result<Vec<u8>, SparseError> {
        let p = &self.params;
        if importance.height != image.height || importance.width != image.width {
            return Err(SparseError::Shape(format!(
                "importance map is {}×{} (H×W) but the image is {}×{}",
                importance.height, importance.width, image.height, image.width
            )));
        }
        scores_into(importance, p.score, &mut self.scores);
        select_top_k_into(&self.scores, p.kappa, &mut self.keys, &mut self.indices)?;
        // κ in the header is informational; keep a tiny valid κ representable in f32.
        let kappa_f32 = (p.kappa as f32).max(f32::MIN_POSITIVE);
        packet::encode(
            p.uav_id,
            p.frame_id,
            image,
            &self.indices,
            kappa_f32,
            p.bits,
        )
    }
}

/// The received image Ĩ (dequantised values at received pixels, zeros elsewhere) and its mask.
pub fn received_image(packet: &Packet) -> (Image, Vec<u8>) {
    let mut img = Image::zeros(1, 1, 1);
    let mut mask = Vec::new();
    fill_received(packet, &mut img, &mut mask);
    (img, mask)
}

/// Writes the received values into `img` (reshaped, zeros at unreceived pixels) and the mask into
/// `mask`.
fn fill_received(packet: &Packet, img: &mut Image, mask: &mut Vec<u8>) {
    let h = &packet.header;
    let (c, height, width) = (h.channels as usize, h.height as usize, h.width as usize);
    let n = height * width;
    img.channels = c;
    img.height = height;
    img.width = width;
    img.data.clear();
    img.data.resize(c * n, 0.0);
    mask.clear();
    mask.resize(n, 0);
    let bits = h.bits;
    let table = dequantize_table(packet);
    match c {
        1 => scatter::<1>(packet, &table, mask, &mut img.data),
        2 => scatter::<2>(packet, &table, mask, &mut img.data),
        3 => scatter::<3>(packet, &table, mask, &mut img.data),
        4 => scatter::<4>(packet, &table, mask, &mut img.data),
        _ => {
            for &p in &packet.indices {
                mask[p as usize] = 1;
            }
            for (k, &p) in packet.indices.iter().enumerate() {
                for ch in 0..c {
                    img.data[ch * n + p as usize] =
                        packet::dequantize(packet.values[k * c + ch], bits);
                }
            }
        }
    }
}

/// The dequantised value of every code, when there are fewer codes than values (else empty): the
/// same division as [`packet::dequantize`], so the same f32, once per code.
fn dequantize_table(packet: &Packet) -> Vec<f32> {
    let bits = packet.header.bits;
    let codes = 1usize << bits.clamp(1, 16);
    if codes <= packet.values.len() {
        (0..codes)
            .map(|q| packet::dequantize(q as u16, bits))
            .collect()
    } else {
        Vec::new()
    }
}

/// Marks every received pixel in `mask` and writes its C dequantised values into the planes of
/// `data` (through `table` where it covers the code).
fn scatter<const C: usize>(packet: &Packet, table: &[f32], mask: &mut [u8], data: &mut [f32]) {
    let n = mask.len();
    let bits = packet.header.bits;
    let mut planes = data.chunks_exact_mut(n);
    let mut planes: [&mut [f32]; C] = std::array::from_fn(|_| planes.next().unwrap_or_default());
    for (&p, q) in packet.indices.iter().zip(packet.values.chunks_exact(C)) {
        let p = p as usize;
        mask[p] = 1;
        for (plane, &q) in planes.iter_mut().zip(q) {
            plane[p] = match table.get(q as usize) {
                Some(&v) => v,
                None => packet::dequantize(q, bits),
            };
        }
    }
}

/// Decodes a packet (default [`DecodeLimits`]) and reconstructs the full image.
pub fn receive(bytes: &[u8], recon: &ReconParams) -> Result<(Image, Packet), SparseError> {
    receive_with(bytes, recon, &DecodeLimits::default())
}

/// [`receive`] under explicit receiver limits.
pub fn receive_with(
    bytes: &[u8],
    recon: &ReconParams,
    limits: &DecodeLimits,
) -> Result<(Image, Packet), SparseError> {
    let mut rx = Receiver::new(*recon);
    rx.limits = *limits;
    let packet = rx.receive(bytes)?.1;
    Ok((rx.image, packet))
}

/// The ground server's side for one stream of packets: keeps its reconstruction buffers.
#[derive(Clone, Debug)]
pub struct Receiver {
    /// What a packet may declare (default [`DecodeLimits::default`]).
    pub limits: DecodeLimits,
    recon: Reconstructor,
    sparse: Image,
    mask: Vec<u8>,
    image: Image,
}

impl Receiver {
    pub fn new(params: ReconParams) -> Self {
        Self {
            limits: DecodeLimits::default(),
            recon: Reconstructor::new(params),
            sparse: Image::zeros(1, 1, 1),
            mask: Vec::new(),
            image: Image::zeros(1, 1, 1),
        }
    }

    /// Decodes a packet and reconstructs the full image into the receiver's frame buffer.
    pub fn receive(&mut self, bytes: &[u8]) -> Result<(&Image, Packet), SparseError> {
        let packet = packet::decode_with(bytes, &self.limits)?;
        let h = &packet.header;
        let table = dequantize_table(&packet);
        if table.len() == 1 << h.bits {
            // Straight from the packet's pixels: the reconstruction of `received_image(&packet)`
            // without building that image.
            let px = PacketPixels {
                height: h.height as usize,
                width: h.width as usize,
                channels: h.channels as usize,
                indices: &packet.indices,
                values: &packet.values,
                table: &table,
            };
            self.recon.run_packet(&px, &mut self.image)?;
        } else {
            // Fewer values than codes: through the received image.
            fill_received(&packet, &mut self.sparse, &mut self.mask);
            self.recon
                .run_into(&self.sparse, &self.mask, &mut self.image)?;
        }
        Ok((&self.image, packet))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recon::reconstruct;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_receiver_reconstructs_the_received_image_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut rx = Receiver::new(ReconParams::default());
        for case in 0..40 {
            let (c, h, w) = (
                rng.gen_range(1..=4),
                rng.gen_range(1..40),
                rng.gen_range(1..60),
            );
            let data = (0..c * h * w).map(|_| rng.gen::<f32>()).collect();
            let image = Image::new(c, h, w, data).unwrap();
            let importance = ImportanceMap::gradient(&image);
            let params = SparsifyParams {
                kappa: [0.002, 0.05, 0.25, 1.0][case % 4],
                bits: [8, 3, 12, 16][case % 4],
                ..Default::default()
            };
            let tx = transmit(&image, &importance, &params).unwrap();
            let packet = packet::decode(&tx.packet).unwrap();
            let (sparse, mask) = received_image(&packet);
            let want = reconstruct(&sparse, &mask, &ReconParams::default()).unwrap();
            let got = rx.receive(&tx.packet).unwrap().0;
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got.data), bits(&want.data), "case {case}");
        }
    }
}
