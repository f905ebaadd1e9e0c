use bhu_link::codebook::Codebook;
use bhu_link::mimo::UplinkChannel;
use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
use bhu_link::C64;
use rand::{Rng, SeedableRng};

fn main() {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(1);
    let (u, k, rx, tx) = (4, 72, 8, 4);
    let data: Vec<C64> = (0..u * k * rx * tx)
        .map(|_| C64::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5))
        .collect();
    let ch = UplinkChannel::new([u, k, 1, rx, tx], data).unwrap();
    let cb = Codebook::for_ports(4).unwrap();
    let p = SearchProblem { channel: &ch, codebook: &cb, uavs: vec![0, 1, 2, 3], powers: vec![1.0; 4], noise_var: 0.1 };
    for _ in 0..3 {
        let t = std::time::Instant::now();
        let r = exhaustive_search(&p, &Objective::SumRate, u64::MAX).unwrap();
        println!("{:?} {:.3}s", r, t.elapsed().as_secs_f64());
    }
}
