//! The decision's host path (plain GEMMs on copies of the weights) against burn's, on seeded
//! networks: the same Q-values and DDIM samples up to float rounding, and the same greedy actions
//! and projected codewords.

mod common;

use bhu_opt::agent::{condition, Agent, AgentConfig};
use bhu_opt::env::{EnvConfig, Environment};
use burn::tensor::Device;

fn setup() -> (Environment, Agent) {
    let table = common::synthetic_table(2, vec![0.05, 0.25], 2, 1, 0);
    let mut cfg = EnvConfig::default();
    cfg.link.uav_positions_m.truncate(2);
    cfg.link.subcarriers = 12;
    cfg.link.symbols = 1;
    let rows: Vec<usize> = (0..table.sequences()).collect();
    let env = Environment::new(table, cfg, &rows, &mut |_, _| {}).unwrap();
    let ac = AgentConfig {
        ddim_steps: 4,
        ..AgentConfig::default()
    };
    let agent = Agent::new(&ac, &env, &Device::flex()).unwrap();
    (env, agent)
}

/// |a − b| ≤ 1e-5·max(1, |b|).
fn close(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (a, b) in got.iter().zip(want) {
        assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} vs {b}");
    }
}

#[test]
fn host_q_values_and_ddim_chain_equal_burns() {
    let (env, agent) = setup();
    let states: Vec<Vec<f32>> = (0..env.frames.len())
        .map(|f| env.frames[f].state(env.space.uavs))
        .collect();
    let (host, burn) = (agent.q_values(&states), agent.q_values_burn(&states));
    for (h, b) in host.iter().zip(&burn) {
        close(h, b);
    }
    let k = 16;
    for f in 0..env.frames.len() {
        for a in 0..env.space.len() {
            let c = condition(&env, f, a, agent.config.condition);
            let noise = agent.noise("test", (f * 100 + a) as u64, k);
            let conds = vec![c.clone(); k];
            close(
                &agent.generate_host(&c, noise.clone(), k),
                &agent.generate(&conds, noise),
            );
        }
    }
}

#[test]
fn host_decisions_pick_the_same_actions_and_codewords_as_burn() {
    let (env, agent) = setup();
    for f in 0..env.frames.len() {
        let s = env.frames[f].state(env.space.uavs);
        assert_eq!(agent.greedy(&s), agent.greedy_burn(&s), "frame {f}");
        for a in 0..env.space.len() {
            assert_eq!(
                agent.candidates(&env, f, a, 5, 32),
                agent.candidates_burn(&env, f, a, 5, 32),
                "frame {f}, action {a}"
            );
        }
        let full = env.space.len() - 1;
        assert_eq!(
            agent.precoders(&env, f, full, 9),
            agent.precoders_burn(&env, f, full, 9),
            "frame {f}"
        );
    }
}
