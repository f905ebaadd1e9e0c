//! The training target of φ_RGB: the image-space vehicle mask of a camera frame, from the 3-D
//! boxes (framework-free, plain f64).
//!
//! Each `vehicle*` box's 8 corners go world → camera (`CameraView::sensor_to_world` inverted),
//! the box is clipped to the half space in front of the camera (z ≥ [`NEAR_PLANE_M`]: corners
//! behind are replaced by the points where the box edges cross the plane), the remaining points
//! are projected with the intrinsics of the preprocessed image (`Preprocess::intrinsics`), and
//! the convex hull of the projections is filled. Projection of a convex solid is the convex hull
//! of its projected vertices, so the mask is the box's exact silhouette (occlusion between boxes
//! is ignored: a hidden vehicle is still marked). A pixel (row r, column c) is inside when its
//! centre (u = c, v = r, OpenCV convention) lies in the closed hull.

use bhu_scene::geometry::{
    add, convex_chord, convex_hull, mat_vec, quat_to_mat, Intrinsics, Pose, Vec3,
};
use bhu_scene::nuscenes::{AnnotationView, CameraView, Preprocess, SampleView};

/// Category prefix of the boxes that make the mask.
pub const VEHICLE_PREFIX: &str = "vehicle";

/// Near clipping plane, metres along the optical axis.
pub const NEAR_PLANE_M: f64 = 0.1;

/// Tolerance of the point-in-hull test, pixels (pixel centres exactly on an edge are inside).
const EDGE_EPS: f64 = 1e-9;

/// The 8 corners of a box in world coordinates: centre + R · (±l/2, ±w/2, ±h/2), with size
/// `[w, l, h]` (nuScenes; length along the box's x axis). Corner k has signs (bit 0 → x,
/// bit 1 → y, bit 2 → z; bit set = +).
pub fn box_corners(a: &AnnotationView) -> [Vec3; 8] {
    let r = quat_to_mat(a.rotation);
    let [w, l, h] = a.size;
    let mut out = [[0.0; 3]; 8];
    for (k, c) in out.iter_mut().enumerate() {
        let s = |bit: usize| if k >> bit & 1 == 1 { 0.5 } else { -0.5 };
        *c = add(a.translation, mat_vec(&r, [s(0) * l, s(1) * w, s(2) * h]));
    }
    out
}

/// The 12 edges of [`box_corners`] (corner pairs differing in one bit).
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// The vehicle mask of one camera frame of a sample, on the image `p` makes of it
/// (`final_height × final_width`, row-major, 1 = vehicle).
pub fn vehicle_mask(sample: &SampleView, camera: &CameraView, p: &Preprocess) -> Vec<u8> {
    let k = p.intrinsics(&camera.intrinsics, camera.width, camera.height);
    vehicle_mask_with(
        sample
            .annotations
            .iter()
            .filter(|a| a.category_name.starts_with(VEHICLE_PREFIX)),
        &camera.sensor_to_world(),
        &k,
        p.final_width as usize,
        p.final_height as usize,
    )
}

/// The mask of `boxes` (all of them, whatever their category) seen by a camera with pose
/// `sensor_to_world` and intrinsics `k` (pixels of the `width × height` image).
pub fn vehicle_mask_with<'a>(
    boxes: impl IntoIterator<Item = &'a AnnotationView>,
    sensor_to_world: &Pose,
    k: &Intrinsics,
    width: usize,
    height: usize,
) -> Vec<u8> {
    let mut mask = vec![0u8; width * height];
    let world_to_cam = sensor_to_world.inverse();
    for a in boxes {
        let cam = box_corners(a).map(|p| world_to_cam.apply(p));
        let mut pts: Vec<(f64, f64)> = Vec::with_capacity(12);
        for c in &cam {
            if c[2] >= NEAR_PLANE_M {
                pts.extend(k.project(*c));
            }
        }
        for &(i, j) in &EDGES {
            let (a, b) = (cam[i], cam[j]);
            if (a[2] - NEAR_PLANE_M) * (b[2] - NEAR_PLANE_M) < 0.0 {
                let t = (NEAR_PLANE_M - a[2]) / (b[2] - a[2]);
                let q = [
                    a[0] + t * (b[0] - a[0]),
                    a[1] + t * (b[1] - a[1]),
                    NEAR_PLANE_M,
                ];
                pts.extend(k.project(q));
            }
        }
        fill_convex(&convex_hull(pts), width, height, &mut mask);
    }
    mask
}

/// Sets to 1 every pixel of the `width × height` mask whose centre lies in the closed convex
/// polygon `hull` (as [`convex_hull`] returns it; fewer than 3 vertices fill nothing).
pub fn fill_convex(hull: &[(f64, f64)], width: usize, height: usize, mask: &mut [u8]) {
    if hull.len() < 3 || width == 0 || height == 0 {
        return;
    }
    let (v_lo, v_hi) = hull
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
    let r0 = (v_lo - EDGE_EPS).ceil().max(0.0);
    let r1 = (v_hi + EDGE_EPS).floor().min(height as f64 - 1.0);
    if r0 > r1 {
        return;
    }
    for r in r0 as usize..=r1 as usize {
        let v = r as f64;
        // The row's chord: the u range where the line v = r meets the polygon.
        let Some((u_lo, u_hi)) = convex_chord(hull, v, EDGE_EPS, EDGE_EPS.next_up()) else {
            continue;
        };
        let c0 = (u_lo - EDGE_EPS).ceil().max(0.0);
        let c1 = (u_hi + EDGE_EPS).floor().min(width as f64 - 1.0);
        if c0 > c1 {
            continue;
        }
        mask[r * width + c0 as usize..=r * width + c1 as usize].fill(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_interior_points() {
        let h = convex_hull(vec![
            (0.0, 0.0),
            (2.0, 0.0),
            (1.0, 1.0),
            (2.0, 2.0),
            (0.0, 2.0),
            (1.0, 0.0),
        ]);
        assert_eq!(h.len(), 4);
        let mut m = vec![0u8; 5 * 5];
        fill_convex(&h, 5, 5, &mut m);
        let on: Vec<usize> = (0..25).filter(|&i| m[i] == 1).collect();
        // centres (c, r) with 0 ≤ c, r ≤ 2: a 3×3 block, edges included.
        assert_eq!(on, vec![0, 1, 2, 5, 6, 7, 10, 11, 12]);
    }

    #[test]
    fn triangle_and_clipping_at_the_border() {
        // The triangle (−3, −3), (10, −3), (−3, 10): centres with c + r ≤ 7 and c, r ≥ 0.
        let h = convex_hull(vec![(-3.0, -3.0), (10.0, -3.0), (-3.0, 10.0)]);
        let mut m = vec![0u8; 6 * 4];
        fill_convex(&h, 6, 4, &mut m);
        for r in 0..4 {
            for c in 0..6 {
                assert_eq!(m[r * 6 + c] == 1, c + r <= 7, "({c}, {r})");
            }
        }
        // Degenerate hulls fill nothing.
        let mut m = vec![0u8; 16];
        fill_convex(
            &convex_hull(vec![(0.0, 0.0), (3.0, 3.0), (1.0, 1.0)]),
            4,
            4,
            &mut m,
        );
        assert!(m.iter().all(|&v| v == 0));
    }
}
