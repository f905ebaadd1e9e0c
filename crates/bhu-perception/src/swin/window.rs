//! Window helpers of Swin: partition / reverse, the relative position index and the
//! shifted-window attention mask.

use burn::tensor::Tensor;

/// Splits a channel-last map into non-overlapping `m`×`m` windows.
///
/// # Shapes
/// - `x`: `[batch, H, W, C]` with `H` and `W` multiples of `m`
/// - returns `[batch · (H/m) · (W/m), m·m, C]`, windows in row-major order of their position
///   (batch outermost), tokens in row-major order inside each window
///
/// # Panics
/// If `H` or `W` is not a multiple of `m`.
pub fn window_partition(x: Tensor<4>, m: usize) -> Tensor<3> {
    let [b, h, w, c] = x.dims();
    assert!(
        h.is_multiple_of(m) && w.is_multiple_of(m),
        "window_partition: {h}×{w} is not a multiple of the window {m}"
    );
    x.reshape([b, h / m, m, w / m, m, c])
        .permute([0, 1, 3, 2, 4, 5])
        .reshape([b * (h / m) * (w / m), m * m, c])
}

/// Inverse of [`window_partition`].
///
/// # Shapes
/// - `windows`: `[batch · (H/m) · (W/m), m·m, C]`
/// - returns `[batch, H, W, C]`
///
/// # Panics
/// If a window does not hold m·m tokens or the window count does not tile `h` × `w`.
pub fn window_reverse(windows: Tensor<3>, m: usize, h: usize, w: usize) -> Tensor<4> {
    let [bn, n, c] = windows.dims();
    assert_eq!(
        n,
        m * m,
        "window_reverse: windows hold {n} tokens, not {m}×{m}"
    );
    let nw = (h / m) * (w / m);
    assert!(
        nw > 0 && bn.is_multiple_of(nw),
        "window_reverse: {bn} windows do not tile {h}×{w}"
    );
    let b = bn / nw;
    windows
        .reshape([b, h / m, w / m, m, m, c])
        .permute([0, 1, 3, 2, 4, 5])
        .reshape([b, h, w, c])
}

/// The relative position index of an `m`×`m` window: entry `[i·m² + j]` is the row of the
/// `(2m−1)²`-row bias table used for query token `i` and key token `j` (tokens row-major), i.e.
/// `(dy + m − 1)·(2m − 1) + (dx + m − 1)` with `(dy, dx)` = position of `i` − position of `j`.
pub fn relative_position_index(m: usize) -> Vec<i64> {
    let n = m * m;
    let mut index = Vec::with_capacity(n * n);
    for i in 0..n {
        let (yi, xi) = ((i / m) as i64, (i % m) as i64);
        for j in 0..n {
            let (yj, xj) = ((j / m) as i64, (j % m) as i64);
            let m = m as i64;
            index.push((yi - yj + m - 1) * (2 * m - 1) + (xi - xj + m - 1));
        }
    }
    index
}

/// Region labels of the cyclically shifted `hp`×`wp` map (row-major): along each axis the ranges
/// `[0, len−m)`, `[len−m, len−shift)` and `[len−shift, len)` get indices 0, 1, 2 and the label is
/// `3·row_range + col_range`, so tokens that were not neighbours before the shift get different
/// labels.
pub fn shift_region_labels(hp: usize, wp: usize, m: usize, shift: usize) -> Vec<u32> {
    let range = |p: usize, len: usize| -> u32 {
        if p < len - m {
            0
        } else if p < len - shift {
            1
        } else {
            2
        }
    };
    let mut labels = Vec::with_capacity(hp * wp);
    for y in 0..hp {
        for x in 0..wp {
            labels.push(3 * range(y, hp) + range(x, wp));
        }
    }
    labels
}

/// The additive attention mask of shifted-window attention over an `hp`×`wp` map (multiples of
/// `m`), windows of `m`×`m` and a cyclic shift of `shift` (0 < shift < m): entry
/// `[w·n² + i·n + j]` (`n = m²`) is 0 when tokens `i` and `j` of window `w` carry the same region
/// label ([`shift_region_labels`]) and −100 otherwise, as in the reference implementation.
///
/// # Shapes
/// returns `nW · n · n` values, `nW = (hp/m)·(wp/m)`
pub fn shifted_window_mask(hp: usize, wp: usize, m: usize, shift: usize) -> Vec<f32> {
    assert!(hp.is_multiple_of(m) && wp.is_multiple_of(m) && hp >= m && wp >= m);
    assert!(shift > 0 && shift < m);
    let labels = shift_region_labels(hp, wp, m, shift);
    let n = m * m;
    let (nh, nw) = (hp / m, wp / m);
    let mut mask = Vec::with_capacity(nh * nw * n * n);
    let mut window = vec![0u32; n];
    for wy in 0..nh {
        for wx in 0..nw {
            for (t, slot) in window.iter_mut().enumerate() {
                *slot = labels[(wy * m + t / m) * wp + wx * m + t % m];
            }
            for &li in &window {
                for &lj in &window {
                    mask.push(if li == lj { 0.0 } else { -100.0 });
                }
            }
        }
    }
    mask
}
