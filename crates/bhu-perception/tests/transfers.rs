//! Device → host reads per training step: a few, and the same whatever the model's depth
//! (counted by `bhu_perception::transfers` on the calling thread; the CPU makes the same reads a
//! GPU would).

use bhu_perception::config::PerceptionConfig;
use bhu_perception::train::{train, StepReport, TrainObserver, TrainOptions};
use bhu_perception::transfers::Transfers;
use bhu_perception::Device;
use bhu_scene::nuscenes::fixture::write_tiny_dataset;

const TINY: &str = include_str!("data/tiny_model.toml");

struct Steps(Vec<Transfers>);
impl TrainObserver for Steps {
    fn on_step(&mut self, step: &StepReport) {
        self.0.push(step.transfers);
    }
}

fn reads_per_step(toml: &str) -> Vec<Transfers> {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_tiny_dataset(&data).unwrap();
    let cfg =
        PerceptionConfig::from_toml(&format!("{toml}[train]\nepochs = 1\nseed = 2\n")).unwrap();
    let mut steps = Steps(Vec::new());
    train(
        &cfg,
        &TrainOptions {
            data,
            out: dir.path().join("run"),
            resume: false,
            max_steps: Some(2),
            init_weights: None,
            device: Device::flex(),
        },
        &mut steps,
    )
    .unwrap();
    steps.0
}

#[test]
fn a_training_step_reads_back_a_few_tensors_whatever_the_depth() {
    let shallow = reads_per_step(TINY);
    // Twice the Swin blocks and encoder layers, three times the temporal blocks: about twice
    // the parameter tensors.
    let deep_toml = TINY
        .replace("depths = [2, 1, 1, 1]", "depths = [2, 2, 2, 2]")
        .replace("encoder_layers = 1", "encoder_layers = 2")
        .replace("num_blocks = 1", "num_blocks = 3");
    assert_ne!(deep_toml, TINY);
    let deep = reads_per_step(&deep_toml);
    assert_eq!((shallow.len(), deep.len()), (2, 2));
    // The forward's interpolation (σ and Σ g·m), the three loss values, the clipping's sums and
    // the parameter check (finiteness, σ): six reads, at any depth. (Before they were batched,
    // the clipping and the check read one value per parameter tensor: hundreds per step.)
    for t in shallow.iter().chain(&deep) {
        assert_eq!(t.reads, 6, "{t:?}");
    }
    // What comes back is dominated by the interpolation's Σ g·m (one value per received pixel);
    // the deeper model adds two values per extra parameter tensor (its Σ g² and its flag).
    let (a, b) = (shallow[0].values_read, deep[0].values_read);
    assert!(b > a && b - a < a / 100, "{a} vs {b} values read");
}
