//! Rendering benchmarks: one UAV view at 480×224 and 1600×900 (ground, vehicle shadows, buildings,
//! trees, vehicles, exposure and noise), the per-box visibility of a view, and the setup of a
//! scene (world layout, baked ground texture, mip pyramid, meshes, traffic warm-up).
//!
//! `cargo bench -p bhu-scene --bench render`; images/s = 1 / (time per view).

use bhu_scene::generate::{SceneConfig, SceneGenerator};
use bhu_scene::mesh::Mesh;
use bhu_scene::render::{box_shadow, box_visibility, render, GroundMips, Photometry};
use criterion::{criterion_group, criterion_main, Criterion};

fn views(c: &mut Criterion) {
    for (w, h) in [(480u32, 224u32), (1600, 900)] {
        let mut cfg = SceneConfig::default();
        cfg.rig.width = w;
        cfg.rig.height = h;
        cfg.arrival_rate_per_lane = Some(0.12);
        let mut g = SceneGenerator::new(cfg, 1, 0);
        let mut sample = g.next_sample();
        // Records are in dataset coordinates (world + offset); the renderer works in the world.
        let offset = g.world.dataset_offset();
        for b in &mut sample.record.boxes {
            b.center = bhu_scene::geometry::sub(b.center, offset);
        }
        let mips = GroundMips::new(&g.world.ground);
        let static_mesh = g.world.static_mesh();
        let mut dynamic = Mesh::default();
        let mut shadows = Vec::new();
        for b in &sample.record.boxes {
            // Body colour does not change the cost; a mid grey stands in for the paint.
            dynamic.push_vehicle(
                b.class,
                (b.center[0], b.center[1]),
                b.yaw,
                b.size,
                [0.5; 3],
                b.instance,
                &g.world.lighting,
            );
            shadows.push(box_shadow(b, &g.world.lighting));
        }
        let cameras = g.cameras();
        let photo = Photometry {
            exposure: 1.02,
            noise: 2.0,
            seed: 3,
        };
        c.bench_function(
            &format!(
                "render one view {w}x{h} ({} boxes, {} triangles)",
                sample.record.boxes.len(),
                static_mesh.tris.len() + dynamic.tris.len()
            ),
            |b| {
                b.iter(|| {
                    render(
                        &g.world,
                        &mips,
                        &static_mesh,
                        &dynamic,
                        &shadows,
                        &cameras[0],
                        photo,
                    )
                })
            },
        );
        let out = render(
            &g.world,
            &mips,
            &static_mesh,
            &dynamic,
            &shadows,
            &cameras[0],
            photo,
        );
        c.bench_function(&format!("box visibility one view {w}x{h}"), |b| {
            b.iter(|| box_visibility(&out, &cameras[0], &sample.record.boxes))
        });
    }
    let mut group = c.benchmark_group("scene");
    group.sample_size(10);
    group.bench_function(
        "scene setup (world, ground bake, mips, meshes, 50 s traffic warm-up)",
        |b| b.iter(|| SceneGenerator::new(SceneConfig::default(), 1, 0)),
    );
    group.finish();
}

criterion_group!(benches, views);
criterion_main!(benches);
