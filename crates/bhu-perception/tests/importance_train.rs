//! Seeded training of φ_RGB is reproducible and learns. Alone in its test binary: burn's random
//! initialisers share one process-wide generator, so another test drawing random tensors in a
//! parallel thread would interleave with this test's seeded initialisation.

use bhu_perception::importance::data::{frames, load_frame};
use bhu_perception::importance::train::{train, ImportanceTrainOptions};
use bhu_perception::importance::ImportanceNetConfig;
use bhu_scene::nuscenes::{Dataset, Split};
use burn::module::Module;
use burn::tensor::{Device, Tensor};

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn seeded_training_is_reproducible_and_learns() {
    let dir = tempfile::tempdir().unwrap();
    bhu_scene::nuscenes::fixture::write_tiny_dataset(dir.path()).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let refs = frames(&ds, Split::Train);
    let fr: Vec<_> = refs
        .iter()
        .take(4)
        .map(|f| load_frame(&ds, f).unwrap())
        .collect();
    let cfg = ImportanceNetConfig::new().with_channels(vec![4, 8]);
    let opts = ImportanceTrainOptions {
        epochs: 6,
        batch_size: 2,
        learning_rate: 1e-2,
        ..Default::default()
    };
    let run = || {
        let mut losses = Vec::new();
        let net = train(&cfg, &fr, &opts, &Device::flex(), &mut |s| {
            losses.push(s.loss)
        })
        .unwrap();
        (losses, to_vec(net.head.weight.val()))
    };
    let (a, wa) = run();
    let (b, wb) = run();
    assert_eq!(a.len(), 12);
    assert_eq!(a, b);
    assert_eq!(wa, wb);
    let first = (a[0] + a[1]) / 2.0;
    let last = (a[10] + a[11]) / 2.0;
    assert!(last < first, "loss {first} → {last}");
    let bad = ImportanceTrainOptions {
        batch_size: 0,
        ..opts.clone()
    };
    assert!(train(&cfg, &fr, &bad, &Device::flex(), &mut |_| {}).is_err());
    assert!(train(&cfg, &[], &opts, &Device::flex(), &mut |_| {}).is_err());
    let _ = Module::num_params(&cfg.init(&Device::flex()).unwrap());
}
