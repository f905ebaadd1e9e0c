//! Constructed utility tables for tests of the agent and the command line: one action is known
//! to be best. Never used to produce results.

use super::{ActionEntry, SequenceInfo, UtilityIndex, UtilityTable};
use crate::action::ActionSpace;

/// A table of `scenes × per_scene` rows whose action `best` has utility (0.9, 0.9) and every
/// other action (0.3, 0.2); packet bits scale with κ.
pub fn synthetic_table(
    uavs: usize,
    kappas: Vec<f64>,
    scenes: usize,
    per_scene: usize,
    best: usize,
) -> UtilityTable {
    let space = ActionSpace::new(uavs, kappas).expect("a valid action space");
    let actions = ActionEntry::all(&space);
    let sequences: Vec<SequenceInfo> = (0..scenes)
        .flat_map(|s| {
            (0..per_scene).map(move |i| SequenceInfo {
                scene: format!("scene-{s:04}"),
                start: i,
                t0_token: format!("t{s}-{i}"),
            })
        })
        .collect();
    let index = UtilityIndex {
        version: 1,
        actions,
        sequences,
        cameras: (0..uavs).collect(),
        checkpoint_sha256: "0".repeat(64),
        image: [480, 224, 3, 8],
        image_features: 1 + space.kappas.len(),
        shard: [0, 1],
        split: "opt".into(),
        range: "long".into(),
        space: space.clone(),
    };
    let mut t = UtilityTable::empty(index);
    let (s, a, k) = (t.sequences(), space.len(), space.kappas.len());
    for row in 0..s {
        for act in 0..a {
            let (iou, pq) = if act == best { (0.9, 0.9) } else { (0.3, 0.2) };
            t.values[(row * a + act) * 2] = iou;
            t.values[(row * a + act) * 2 + 1] = pq;
        }
        for u in 0..uavs {
            for l in 0..k {
                t.packet_bits[(row * uavs + u) * k + l] =
                    645_120.0 * space.kappas[l] / 0.25 * (1.0 + 0.01 * u as f64);
            }
            let f =
                &mut t.image_features[(row * uavs + u) * (1 + k)..(row * uavs + u + 1) * (1 + k)];
            f[0] = 0.2;
            for l in 0..k {
                f[1 + l] = space.kappas[l] as f32 * 2.0;
            }
        }
    }
    t.validate().expect("a consistent synthetic table");
    t
}
