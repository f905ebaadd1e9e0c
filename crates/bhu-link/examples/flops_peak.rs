//! Measured double-precision peak of this machine, the reference for the joint search's fraction of
//! peak (README, "Performance → Link layer").
//!
//! `cargo run --release -p bhu-link --example flops_peak [-- SECONDS]`
//!
//! Runs, on 1 thread and on every core (`std::thread::available_parallelism`), loops of independent
//! vector chains that keep the floating-point pipes busy:
//! - `fma`: 12 chains of x ← x·a + b (one FMA = 2 FLOPs);
//! - `mul+add`: 6 chains of x ← x·a and 6 of y ← y + b in the same loop, the separate multiplies and
//!   adds the search kernel uses (it has no FMA, to stay bit-identical across SIMD widths).
//!
//! Each is built for AVX-512 (8 doubles) and AVX2 + FMA (4 doubles) where the CPU has them (x86-64
//! only), and prints GFLOP/s. The peak is the largest of them.

use std::hint::black_box;
use std::time::{Duration, Instant};

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// One build of the two kernels with explicit intrinsics (so that every chain stays in a register).
macro_rules! kernels {
    ($fma:ident, $muladd:ident, $feat:literal, $t:ty, $set1:ident, $fmadd:ident, $mul:ident,
     $add:ident, $store:ident, $w:expr) => {
        /// 12 independent FMA chains, `iters` times; returns a checksum.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        unsafe fn $fma(iters: u64, a: f64, b: f64) -> f64 {
            let (va, vb) = ($set1(a), $set1(b));
            let mut x: [$t; 12] = [$set1(1.0); 12];
            for _ in 0..iters {
                x[0] = $fmadd(x[0], va, vb);
                x[1] = $fmadd(x[1], va, vb);
                x[2] = $fmadd(x[2], va, vb);
                x[3] = $fmadd(x[3], va, vb);
                x[4] = $fmadd(x[4], va, vb);
                x[5] = $fmadd(x[5], va, vb);
                x[6] = $fmadd(x[6], va, vb);
                x[7] = $fmadd(x[7], va, vb);
                x[8] = $fmadd(x[8], va, vb);
                x[9] = $fmadd(x[9], va, vb);
                x[10] = $fmadd(x[10], va, vb);
                x[11] = $fmadd(x[11], va, vb);
            }
            checksum::<$t, $w>(&x, |v, out| unsafe { $store(out.as_mut_ptr(), v) })
        }

        /// 6 independent multiply chains and 6 independent add chains (all in registers, also with
        /// AVX2's 16).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        unsafe fn $muladd(iters: u64, a: f64, b: f64) -> f64 {
            let (va, vb) = ($set1(a), $set1(b));
            let mut x: [$t; 6] = [$set1(1.0); 6];
            let mut y: [$t; 6] = [$set1(1.0); 6];
            for _ in 0..iters {
                x[0] = $mul(x[0], va);
                y[0] = $add(y[0], vb);
                x[1] = $mul(x[1], va);
                y[1] = $add(y[1], vb);
                x[2] = $mul(x[2], va);
                y[2] = $add(y[2], vb);
                x[3] = $mul(x[3], va);
                y[3] = $add(y[3], vb);
                x[4] = $mul(x[4], va);
                y[4] = $add(y[4], vb);
                x[5] = $mul(x[5], va);
                y[5] = $add(y[5], vb);
            }
            checksum::<$t, $w>(&x, |v, out| unsafe { $store(out.as_mut_ptr(), v) })
                + checksum::<$t, $w>(&y, |v, out| unsafe { $store(out.as_mut_ptr(), v) })
        }
    };
}

/// Sum of every lane of `v` (keeps the chains alive).
fn checksum<T: Copy, const W: usize>(v: &[T], store: impl Fn(T, &mut [f64; W])) -> f64 {
    let mut out = [0.0; W];
    v.iter()
        .map(|&x| {
            store(x, &mut out);
            out.iter().sum::<f64>()
        })
        .sum()
}

kernels!(
    fma_512,
    muladd_512,
    "avx512f",
    __m512d,
    _mm512_set1_pd,
    _mm512_fmadd_pd,
    _mm512_mul_pd,
    _mm512_add_pd,
    _mm512_storeu_pd,
    8
);
kernels!(
    fma_256,
    muladd_256,
    "avx2,fma",
    __m256d,
    _mm256_set1_pd,
    _mm256_fmadd_pd,
    _mm256_mul_pd,
    _mm256_add_pd,
    _mm256_storeu_pd,
    4
);

/// FLOPs per iteration of each kernel per double of vector width.
const FMA_FLOPS: f64 = 12.0 * 2.0;
const MULADD_FLOPS: f64 = 12.0;

/// Runs `f(iters)` on `threads` threads for about `secs` seconds; returns iterations per second
/// summed over the threads.
fn rate(threads: usize, secs: f64, f: fn(u64) -> f64) -> f64 {
    // Calibrate one thread to ~50 ms.
    let mut iters = 1_000u64;
    loop {
        let t0 = Instant::now();
        black_box(f(iters));
        if t0.elapsed() > Duration::from_millis(50) {
            break;
        }
        iters *= 2;
    }
    let reps = ((secs / 0.05).ceil() as u64).max(1);
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                for _ in 0..reps {
                    black_box(f(iters));
                }
            });
        }
    });
    (threads as u64 * reps * iters) as f64 / t0.elapsed().as_secs_f64()
}

/// A build: name, vector width in doubles, the FMA kernel and the mul+add kernel.
type Build = (&'static str, usize, fn(u64) -> f64, fn(u64) -> f64);

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("SECONDS is a number"))
        .unwrap_or(1.0);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    // FMA chains x ← 0.9999999·x + 1e-9 converge to 0.01 and multiply chains x ← 1·x stay at 1, so
    // every value stays normal; black_box keeps the compiler from folding the constants.
    #[allow(unused_mut)]
    let mut builds: Vec<Build> = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features (checked above).
            builds.push((
                "avx512",
                8,
                |n| unsafe { fma_512(n, black_box(0.999_999_9), black_box(1e-9)) },
                |n| unsafe { muladd_512(n, black_box(1.0), black_box(1e-9)) },
            ));
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: as above.
            builds.push((
                "avx2",
                4,
                |n| unsafe { fma_256(n, black_box(0.999_999_9), black_box(1e-9)) },
                |n| unsafe { muladd_256(n, black_box(1.0), black_box(1e-9)) },
            ));
        }
    }
    println!("threads build    kernel   GFLOP/s");
    let mut peak: f64 = 0.0;
    for threads in [1, cores] {
        for &(name, w, fma, muladd) in &builds {
            for (kernel, f, flops) in [("fma", fma, FMA_FLOPS), ("mul+add", muladd, MULADD_FLOPS)] {
                let g = rate(threads, secs, f) * flops * w as f64 / 1e9;
                peak = peak.max(g);
                println!("{threads:7} {name:8} {kernel:8} {g:8.1}");
            }
        }
        if cores == 1 {
            break;
        }
    }
    println!("peak {peak:.1} GFLOP/s on {cores} threads");
}
