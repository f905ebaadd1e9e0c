//! Communication cost of a sparsified image.
//!
//! The paper's data size (eq. `transmission data`) is D_u = κ_u · X · Y · C · M bits; it counts the
//! values only. The real packet adds a 40-byte header, the index set (bitmap or delta-coded) and a
//! 4-byte CRC — the index overhead the paper leaves out. Latency L_u = D_u / R_u (eq.
//! `transmission data1`) with R_u the throughput in bit/s.

/// D_u = κ·X·Y·C·M in bits.
pub fn paper_bits(kappa: f64, width: usize, height: usize, channels: usize, bits: u8) -> f64 {
    kappa * width as f64 * height as f64 * channels as f64 * bits as f64
}

/// Latency in seconds of `bits` at `throughput_bps` (∞ at zero throughput).
pub fn latency_s(bits: f64, throughput_bps: f64) -> f64 {
    if throughput_bps > 0.0 {
        bits / throughput_bps
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_size_of_the_design_image() {
        // 480×224 RGB at 8 bit and κ = 0.25: 0.25·480·224·3·8 = 645,120 bits.
        assert_eq!(paper_bits(0.25, 480, 224, 3, 8), 645_120.0);
        assert_eq!(latency_s(1e6, 2e6), 0.5);
    }
}
