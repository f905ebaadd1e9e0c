//! Fuzz target: `bhu_sparse::packet::decode` must never panic on any bytes, and whatever it
//! accepts must be exactly what the encoder writes for the decoded packet.
//!
//! Each input is tried twice: as it is, and with its last four bytes replaced by the CRC-32 of the
//! rest, so that mutations get past the CRC check into the header and section validation.
//!
//! Every accepted packet also goes the ground server's way, `received_image` (the X·Y mask and the
//! X·Y·C frame), so that a packet declaring a huge frame in a few bytes shows up as an allocation
//! above libFuzzer's `-malloc_limit_mb` / `-rss_limit_mb` (the receiver's `DecodeLimits` must
//! refuse it first).
#![no_main]

use bhu_sparse::image::Image;
use bhu_sparse::packet::{crc32, decode, encode_packet, encode_with, IndexCoding, CRC_LEN};
use bhu_sparse::pipeline::received_image;
use libfuzzer_sys::fuzz_target;

/// Frames up to this many values also take the image route (bounds the fuzzer's memory).
const IMAGE_ROUTE_MAX_VALUES: usize = 1 << 20;

fuzz_target!(|data: &[u8]| {
    check(data);
    if data.len() >= CRC_LEN {
        let mut fixed = data.to_vec();
        let body = fixed.len() - CRC_LEN;
        let crc = crc32(&fixed[..body]);
        fixed[body..].copy_from_slice(&crc.to_le_bytes());
        check(&fixed);
    }
});

fn check(data: &[u8]) {
    let Ok(packet) = decode(data) else {
        return;
    };
    let h = packet.header;
    let n = h.count as usize;
    let channels = h.channels as usize;
    let pixels = h.pixels();

    // The decoded packet is self-consistent.
    assert_eq!(packet.indices.len(), n);
    assert_eq!(packet.values.len(), n * channels);
    assert!(
        packet.indices.windows(2).all(|w| w[0] < w[1]),
        "indices not increasing"
    );
    assert!((*packet.indices.last().expect("n ≥ 1") as usize) < pixels);
    let max = (1u32 << h.bits) - 1;
    assert!(
        packet.values.iter().all(|&q| q as u32 <= max),
        "value wider than M bits"
    );

    // What the server allocates for it (bounded by the default DecodeLimits).
    let (frame, mask) = received_image(&packet);
    assert_eq!(mask.len(), pixels);
    assert_eq!(mask.iter().filter(|&&m| m == 1).count(), n);
    assert_eq!(frame.data.len(), pixels * channels);

    // Re-encoded with the same coding (Rice with the same k), the bytes are identical: the format
    // is canonical.
    let again = encode_packet(&packet).expect("a decoded packet must encode");
    assert_eq!(again, data, "re-encoding changed the bytes");

    // The image route: the dequantised values placed at their pixels quantise back to the same
    // values, and `encode_with` forced to the same coding kind writes the same bytes (for Rice
    // when the packet's k is the encoder's own choice, else the same indices and values).
    if pixels.saturating_mul(channels) <= IMAGE_ROUTE_MAX_VALUES {
        let mut image = Image::zeros(channels, h.height as usize, h.width as usize);
        let values = packet.dequantized_values();
        for c in 0..channels {
            let plane = image.plane_mut(c);
            for (i, &p) in packet.indices.iter().enumerate() {
                plane[p as usize] = values[i * channels + c];
            }
        }
        let bytes = encode_with(
            h.uav_id,
            h.frame_id,
            &image,
            &packet.indices,
            h.kappa,
            h.bits,
            Some(h.coding.kind()),
        )
        .expect("the image route must encode");
        let back = decode(&bytes).expect("encoder output must decode");
        assert_eq!(back.indices, packet.indices);
        assert_eq!(
            back.values, packet.values,
            "dequantise → quantise is not the identity"
        );
        let same_k = match (h.coding, back.header.coding) {
            (IndexCoding::DeltaRice { k }, IndexCoding::DeltaRice { k: chosen }) => k == chosen,
            _ => true,
        };
        if same_k {
            assert_eq!(bytes, data, "encode_with differs from the packet's bytes");
        }
    }
}
