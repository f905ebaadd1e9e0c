//! Index-section sizes, from one pass over the gaps: the encoder picks the smallest coding (and
//! the best Rice k) before it writes anything.

// Only for the link in `packet_len`'s docs.
#[cfg(doc)]
use super::encode::encode;
use super::{CRC_LEN, HEADER_LEN, MAX_RICE_K};

/// Σ (g_i >> k) for k below this comes out of the single statistics pass.
const FUSED_K: usize = 4;

/// Gap statistics of an index set, for the section sizes.
pub(super) struct GapStats<'a> {
    indices: &'a [u32],
    pub(super) varint_bytes: u64,
    /// Σ (g_i >> k) for k < [`FUSED_K`].
    low_sums: [u64; FUSED_K],
}

/// Gaps g_0 = p_0, g_i = p_i − p_{i−1} − 1 (wrapping, so any input is accepted).
#[inline]
pub(super) fn gaps(indices: &[u32]) -> impl Iterator<Item = u32> + '_ {
    // g_i = p_i − (p_{i−1} + 1), with p_{−1} + 1 = 0.
    let mut next = 0u32;
    indices.iter().map(move |&p| {
        let g = p.wrapping_sub(next);
        next = p.wrapping_add(1);
        g
    })
}

/// LEB128 length of g: 1 + ⌊(bit length − 1) / 7⌋, branch-free.
#[inline]
fn varint_len(g: u32) -> u64 {
    1 + ((31 - (g | 1).leading_zeros()) / 7) as u64
}

/// The LEB128 length and Σ (g >> k) for k < [`FUSED_K`] of one gap, added into `acc`.
#[inline]
fn add_gap(acc: &mut (u64, [u64; FUSED_K]), g: u32) {
    acc.0 += varint_len(g);
    for (k, s) in acc.1.iter_mut().enumerate() {
        *s += (g >> k) as u64;
    }
}

/// One branch-free pass: the varint length and the low-k Rice sums.
pub(super) fn gap_stats(indices: &[u32]) -> GapStats<'_> {
    let mut acc = (0u64, [0u64; FUSED_K]);
    if let Some(&first) = indices.first() {
        add_gap(&mut acc, first);
        for w in indices.windows(2) {
            add_gap(&mut acc, w[1].wrapping_sub(w[0]).wrapping_sub(1));
        }
    }
    GapStats {
        indices,
        varint_bytes: acc.0,
        low_sums: acc.1,
    }
}

/// [`gap_stats`] of a strictly increasing index set below 2^28, whose gaps sum to less than 2^28
/// (so u32 sums are exact): the same numbers from one branch-free pass over u32 lanes.
#[inline(always)]
pub(super) fn gap_stats_increasing(indices: &[u32]) -> GapStats<'_> {
    let Some(&first) = indices.first() else {
        return gap_stats(indices);
    };
    // Gaps at or above 2^7, 2^14, 2^21, 2^28 (each adds a LEB128 byte), and Σ (g >> k).
    let mut longer = [0u32; 4];
    let mut sums = [0u32; FUSED_K];
    let mut add = |g: u32| {
        for (j, c) in longer.iter_mut().enumerate() {
            *c = c.wrapping_add((g >= 1 << (7 * (j + 1))) as u32);
        }
        for (k, s) in sums.iter_mut().enumerate() {
            *s = s.wrapping_add(g >> k);
        }
    };
    add(first);
    for (&a, &b) in indices.iter().zip(&indices[1..]) {
        add(b.wrapping_sub(a).wrapping_sub(1));
    }
    GapStats {
        indices,
        varint_bytes: indices.len() as u64 + longer.iter().map(|&c| c as u64).sum::<u64>(),
        low_sums: sums.map(|s| s as u64),
    }
}

impl GapStats<'_> {
    /// Σ (g_i >> k): from the statistics pass for small k, else one branch-free pass.
    fn shifted_sum(&self, k: u8) -> u64 {
        if let Some(&s) = self.low_sums.get(k as usize) {
            return s;
        }
        let k = k as u32;
        match self.indices.first() {
            None => 0,
            Some(&first) => {
                (first >> k) as u64
                    + self
                        .indices
                        .windows(2)
                        .map(|w| (w[1].wrapping_sub(w[0]).wrapping_sub(1) >> k) as u64)
                        .sum::<u64>()
            }
        }
    }

    /// Rice stream length in bits for parameter k: n·(1 + k) + Σ (g_i >> k).
    pub(super) fn rice_bits(&self, k: u8) -> u64 {
        self.indices.len() as u64 * (1 + k as u64) + self.shifted_sum(k)
    }

    /// The k minimising the Rice bit count (smallest on ties) and the section length in bytes.
    ///
    /// The bit count f(k) is convex in k: f(k+1) − f(k) = n − Σ ⌈⌊g/2^k⌋ / 2⌉, and each term of
    /// the sum is non-increasing in k. So the first k with f(k+1) ≥ f(k) is the smallest
    /// minimiser, and only k* + 2 sums are needed instead of 32 (those for k < 4 come from the
    /// statistics pass).
    pub(super) fn best_rice(&self) -> (u8, u64) {
        let mut k = 0u8;
        let mut bits = self.rice_bits(0);
        while k < MAX_RICE_K {
            let next = self.rice_bits(k + 1);
            if next >= bits {
                break;
            }
            k += 1;
            bits = next;
        }
        (k, bits.div_ceil(8))
    }
}

pub(super) fn bitmap_len(pixels: usize) -> usize {
    pixels.div_ceil(8)
}

/// Index-section sizes in bytes of `indices` (strictly increasing, each < `pixels`) for a frame of
/// `pixels` pixels: (bitmap, delta varint, delta Rice with the best k, that best k).
///
/// For other input the sizes are those of the wrapping gaps; nothing panics.
pub fn index_section_sizes(indices: &[u32], pixels: usize) -> (usize, usize, usize, u8) {
    let stats = gap_stats(indices);
    let (k, rice) = stats.best_rice();
    (
        bitmap_len(pixels),
        stats.varint_bytes as usize,
        rice as usize,
        k,
    )
}

/// L_v = ceil(n·C·M / 8).
pub fn value_section_len(count: usize, channels: u8, bits: u8) -> usize {
    (count as u64 * channels as u64 * bits as u64).div_ceil(8) as usize
}

/// Total length of the packet [`encode`] writes for these indices (smallest index coding).
pub fn packet_len(indices: &[u32], pixels: usize, channels: u8, bits: u8) -> usize {
    let (b, v, r, _) = index_section_sizes(indices, pixels);
    HEADER_LEN + b.min(v).min(r) + value_section_len(indices.len(), channels, bits) + CRC_LEN
}
