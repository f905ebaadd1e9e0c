//! Where one decision's time goes, on a trained run and its held-out frames:
//!
//! ```text
//! cargo run --release -p bhu-opt --example decision_profile -- RUN UTILITY FRAMES [KxD ...]
//! ```
//!
//! RUN is a `bhu opt train` folder, UTILITY its table (with the label cache `bhu opt eval`
//! writes beside it). For each sampling setting (K candidates, D DDIM steps; default the run's)
//! and the first FRAMES held-out frames, on the agent's greedy action, it times the Q-network,
//! the DDIM chain of K samples, their projection to codewords and the selection of the best
//! (each the fastest of three passes over the frames), counts the distinct candidates and
//! reports the precoders' efficiency against the exact search's labels (as `bhu opt eval`).

use std::path::PathBuf;
use std::time::Instant;

use bhu_opt::agent::{best_candidate, condition, project, Agent};
use bhu_opt::baselines::efficiency as search_share;
use bhu_opt::env::Environment;
use bhu_opt::utility::UtilityTable;
use burn::tensor::Device;

type Error = Box<dyn std::error::Error>;

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        return Err("usage: decision_profile RUN UTILITY FRAMES [KxD ...]".into());
    }
    let run = PathBuf::from(&args[0]);
    let udir = PathBuf::from(&args[1]);
    let n: usize = args[2].parse()?;
    let mut settings: Vec<(Option<usize>, Option<usize>)> = Vec::new();
    for s in &args[3..] {
        let (k, d) = s.split_once('x').ok_or("a setting is KxD, e.g. 96x3")?;
        settings.push((Some(k.parse()?), Some(d.parse()?)));
    }
    if settings.is_empty() {
        settings.push((None, None));
    }
    let (mut agent, cfg, _) = Agent::load(&run, &Device::flex())?;
    let table = UtilityTable::load(&udir)?;
    let (_, test) = cfg.split_rows(&table)?;
    let rows: Vec<usize> = (0..table.sequences()).collect();
    let env = Environment::with_cache(table, cfg.env.clone(), &rows, Some(&udir), &mut |_, _| {})?;
    let frames: Vec<usize> = env.frames_of_rows(&test).into_iter().take(n).collect();
    println!(
        "{:>4} {:>3} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "K", "D", "distinct", "Q µs", "chain µs", "proj µs", "select µs", "total µs", "efficiency"
    );
    for (k, d) in settings {
        agent.set_sampling(k, d)?;
        let (best, distinct, efficiency) = profile(&agent, &env, &frames)?;
        println!(
            "{:>4} {:>3} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10.4}",
            agent.config.ddim_candidates,
            agent.config.ddim_steps,
            distinct,
            best[0],
            best[1],
            best[2],
            best[3],
            best.iter().sum::<f64>(),
            efficiency
        );
    }
    Ok(())
}

/// (fastest µs per frame of each part, distinct candidates per frame, mean efficiency).
fn profile(
    agent: &Agent,
    env: &Environment,
    frames: &[usize],
) -> Result<([f64; 4], f64, f64), Error> {
    let k = agent.config.ddim_candidates;
    let dim = env.space.uavs * 2 * env.codebook.ports();
    let mut best = [f64::INFINITY; 4];
    let (mut distinct, mut efficiency) = (0usize, 0.0);
    for pass in 0..3 {
        let mut t = [0f64; 4];
        for (i, &f) in frames.iter().enumerate() {
            let state = env.frames[f].state(env.space.uavs);
            let t0 = Instant::now();
            let a = agent.greedy(&state);
            let t1 = Instant::now();
            let c = condition(env, f, a, agent.config.condition);
            let w = agent.generate_host(&c, agent.noise("ddim-decide", i as u64, k), k);
            let t2 = Instant::now();
            let uavs = env.space.action(a)?.uavs;
            let cands: Vec<Vec<usize>> = w
                .chunks(dim)
                .map(|s| project(&env.codebook, s, &uavs))
                .collect();
            let t3 = Instant::now();
            if pass == 0 {
                let mut seen: Vec<&Vec<usize>> = Vec::new();
                for cw in &cands {
                    if !seen.contains(&cw) {
                        seen.push(cw);
                    }
                }
                distinct += seen.len();
            }
            let chosen = best_candidate(env, f, a, cands);
            let t4 = Instant::now();
            if pass == 0 {
                let ld = env.step(f, a, &chosen)?.link.max_latency_s();
                let ls = env
                    .step(f, a, &env.frames[f].labels[a].codewords)?
                    .link
                    .max_latency_s();
                efficiency += search_share(ls, ld);
            }
            for (acc, (a, b)) in t.iter_mut().zip([(t0, t1), (t1, t2), (t2, t3), (t3, t4)]) {
                *acc += (b - a).as_secs_f64();
            }
        }
        for (b, v) in best.iter_mut().zip(t) {
            *b = b.min(1e6 * v / frames.len() as f64);
        }
    }
    let m = frames.len() as f64;
    Ok((best, distinct as f64 / m, efficiency / m))
}
