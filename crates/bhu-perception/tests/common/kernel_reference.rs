//! Helpers shared by the kernel tests (`tests/kernels.rs`) and the Swin kernel bench
//! (`benches/swin_kernels.rs`): tensor readback, seeded uniforms and burn's own window attention.

use burn::tensor::{Tensor, TensorData};

pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// splitmix64 uniforms in [lo, hi).
pub fn uniform(seed: u64, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    let mut state = seed;
    (0..n)
        .map(|_| {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            lo + (hi - lo) * ((z >> 11) as f64 / (1u64 << 53) as f64) as f32
        })
        .collect()
}

/// Window attention with burn's own operations (the generic path of `swin::WindowAttention`).
pub fn window_attention_burn(
    qkv: Tensor<3>,
    table: Tensor<2>,
    mask: Option<Tensor<3>>,
    heads: usize,
    m: usize,
) -> Tensor<3> {
    use burn::tensor::{activation::softmax, Int};
    let [bn, n, c3] = qkv.dims();
    let c = c3 / 3;
    let d = c / heads;
    let qkv = qkv.reshape([bn, n, 3, heads, d]).permute([2, 0, 3, 1, 4]);
    let part = |i: usize| qkv.clone().narrow(0, i, 1).reshape([bn, heads, n, d]);
    let (q, k, v) = (part(0), part(1), part(2));
    let q = q.mul_scalar((d as f64).powf(-0.5));
    let index = Tensor::<1, Int>::from_data(
        TensorData::new(
            bhu_perception::swin::window::relative_position_index(m),
            [n * n],
        ),
        &table.device(),
    );
    let bias = table
        .select(0, index)
        .reshape([n, n, heads])
        .permute([2, 0, 1]);
    let mut attn = q.matmul(k.swap_dims(2, 3)) + bias.unsqueeze_dim::<4>(0);
    if let Some(mask) = mask {
        let nw = mask.dims()[0];
        attn = (attn.reshape([bn / nw, nw, heads, n, n])
            + mask.unsqueeze_dim::<4>(1).unsqueeze_dim::<5>(0))
        .reshape([bn, heads, n, n]);
    }
    softmax(attn, 3)
        .matmul(v)
        .swap_dims(1, 2)
        .reshape([bn, n, c])
}
