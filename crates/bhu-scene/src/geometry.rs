//! Rigid transforms and pinhole cameras in the nuScenes conventions.
//!
//! - World frame: x east, y north, z up, metres; the ground is the plane z = 0.
//! - A [`Pose`] maps points of a child frame into its parent frame: p_parent = R·p_child + t, with R
//!   given as a unit quaternion `[w, x, y, z]` (nuScenes `rotation`, `translation` fields).
//! - Camera frame (nuScenes / OpenCV): x right, y down, z forward (optical axis).
//! - Pixel coordinates: (u, v) = (column, row); the centre of pixel (c, r) is at (c, r) (OpenCV), so
//!   u = f_x·x/z + c_x, v = f_y·y/z + c_y.

use serde::{Deserialize, Serialize};

/// 3-vector.
pub type Vec3 = [f64; 3];
/// Row-major 3×3 matrix.
pub type Mat3 = [[f64; 3]; 3];

/// Dot product.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product a × b.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// a − b.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// a + b.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// s·a.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// a / |a| (a zero vector stays zero).
pub fn normalize(a: Vec3) -> Vec3 {
    let n = dot(a, a).sqrt();
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// M·v.
pub fn mat_vec(m: &Mat3, v: Vec3) -> Vec3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// Mᵀ.
pub fn transpose(m: &Mat3) -> Mat3 {
    [
        [m[0][0], m[1][0], m[2][0]],
        [m[0][1], m[1][1], m[2][1]],
        [m[0][2], m[1][2], m[2][2]],
    ]
}

/// A·B.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

/// Unit quaternion `[w, x, y, z]` → rotation matrix (the input is normalised first; a zero
/// quaternion gives the identity).
pub fn quat_to_mat(q: [f64; 4]) -> Mat3 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n == 0.0 || !n.is_finite() {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Rotation matrix → unit quaternion `[w, x, y, z]` with w ≥ 0 (Shepperd's method).
pub fn mat_to_quat(m: &Mat3) -> [f64; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    }
}

/// Quaternion of a rotation by `yaw` (rad) about +z: [cos(yaw/2), 0, 0, sin(yaw/2)].
pub fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// Yaw (rad) of a rotation quaternion exactly as pyquaternion's `yaw_pitch_roll[0]`, which
/// PowerBEV uses to flatten the lidar ego pose: atan2(2(wz − xy), 1 − 2(y² + z²)). For a rotation
/// about +z alone this is the rotation angle; with roll or pitch it differs from the ZYX Euler yaw
/// (which has +xy), and bhu follows PowerBEV so that its BEV frames match on real data.
pub fn quat_yaw(q: [f64; 4]) -> f64 {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if n2 == 0.0 {
        return 0.0;
    }
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z - x * y)).atan2(n2 - 2.0 * (y * y + z * z))
}

/// A rigid transform child → parent: p_parent = R(rotation)·p_child + translation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Translation in metres.
    pub translation: Vec3,
    /// Unit quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
}

impl Pose {
    /// The identity.
    pub const IDENTITY: Pose = Pose {
        translation: [0.0; 3],
        rotation: [1.0, 0.0, 0.0, 0.0],
    };

    /// From a rotation matrix and a translation.
    pub fn from_matrix(rotation: &Mat3, translation: Vec3) -> Pose {
        Pose {
            translation,
            rotation: mat_to_quat(rotation),
        }
    }

    /// A pose with rotation `yaw` about +z.
    pub fn from_yaw(translation: Vec3, yaw: f64) -> Pose {
        Pose {
            translation,
            rotation: yaw_quat(yaw),
        }
    }

    /// Rotation matrix.
    pub fn matrix(&self) -> Mat3 {
        quat_to_mat(self.rotation)
    }

    /// p ↦ R·p + t.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        add(mat_vec(&self.matrix(), p), self.translation)
    }

    /// The inverse transform (parent → child).
    pub fn inverse(&self) -> Pose {
        let rt = transpose(&self.matrix());
        let t = mat_vec(&rt, self.translation);
        Pose::from_matrix(&rt, [-t[0], -t[1], -t[2]])
    }

    /// self ∘ other: first `other`, then `self` (other's child → self's parent).
    pub fn compose(&self, other: &Pose) -> Pose {
        let r = mat_mul(&self.matrix(), &other.matrix());
        Pose::from_matrix(&r, self.apply(other.translation))
    }

    /// Homogeneous 4×4 matrix, row-major.
    pub fn homogeneous(&self) -> [[f64; 4]; 4] {
        let r = self.matrix();
        let t = self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// Pinhole intrinsics in pixels (OpenCV centre convention, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along u (columns), pixels.
    pub fx: f64,
    /// Focal length along v (rows), pixels.
    pub fy: f64,
    /// Principal point, column.
    pub cx: f64,
    /// Principal point, row.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics of an image `width`×`height` with horizontal field of view `hfov_deg`, square
    /// pixels and the principal point at the image centre.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Intrinsics {
        let f = 0.5 * width as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Intrinsics {
            fx: f,
            fy: f,
            cx: 0.5 * (width as f64 - 1.0),
            cy: 0.5 * (height as f64 - 1.0),
        }
    }

    /// K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
    pub fn matrix(&self) -> Mat3 {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// From a nuScenes `camera_intrinsic` matrix (skew must be zero, last row [0, 0, 1]).
    pub fn from_matrix(k: &Mat3) -> Option<Intrinsics> {
        let ok = k[0][1] == 0.0
            && k[1][0] == 0.0
            && k[2] == [0.0, 0.0, 1.0]
            && k[0][0] > 0.0
            && k[1][1] > 0.0
            && k.iter().flatten().all(|x| x.is_finite());
        ok.then(|| Intrinsics {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
        })
    }

    /// After resizing by (`scale_w`, `scale_h`) and cropping `left`, `top` pixels (PowerBEV's
    /// `update_intrinsics`): f·s, c·s − crop.
    pub fn resized_cropped(&self, scale_w: f64, scale_h: f64, left: f64, top: f64) -> Intrinsics {
        Intrinsics {
            fx: self.fx * scale_w,
            fy: self.fy * scale_h,
            cx: self.cx * scale_w - left,
            cy: self.cy * scale_h - top,
        }
    }

    /// Camera-frame point → pixel (u, v); `None` behind the camera (z ≤ 1e-6).
    pub fn project(&self, p: Vec3) -> Option<(f64, f64)> {
        (p[2] > 1e-6).then(|| {
            (
                self.fx * p[0] / p[2] + self.cx,
                self.fy * p[1] / p[2] + self.cy,
            )
        })
    }
}

/// Convex hull of planar points (Andrew's monotone chain): counter-clockwise, collinear points
/// dropped, non-finite points ignored; fewer than 3 distinct points come back as they are (sorted).
/// One implementation for the renderer's shadows, the scene's shadow polygons and the
/// importance network's box masks.
pub fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // the last point starts the other chain
    }
    hull
}

/// The chord of a convex polygon on the line `second = at`: the interval of the first coordinate
/// where the line meets the polygon, or `None` when it misses it. For every edge (a, b) whose
/// second coordinates span `at` within `edge_eps`, the crossing is
/// a.0 + t·(b.0 − a.0) with t = (at − a.1)/(b.1 − a.1) clamped to [0, 1]; an edge flatter than
/// `flat_eps` (|b.1 − a.1| < `flat_eps`) contributes both ends. One implementation for the
/// world's shadow and lot fills (`edge_eps` 0), the BEV box raster and the importance network's
/// box masks (a small `edge_eps`, so a pixel centre on an edge is inside).
pub fn convex_chord(
    poly: &[(f64, f64)],
    at: f64,
    edge_eps: f64,
    flat_eps: f64,
) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        // Written so that a NaN `at` meets no edge.
        if !(at >= a.1.min(b.1) - edge_eps && at <= a.1.max(b.1) + edge_eps) {
            continue;
        }
        if (b.1 - a.1).abs() < flat_eps {
            lo = lo.min(a.0.min(b.0));
            hi = hi.max(a.0.max(b.0));
        } else {
            let t = ((at - a.1) / (b.1 - a.1)).clamp(0.0, 1.0);
            let x = a.0 + t * (b.0 - a.0);
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chord_of_a_triangle_and_its_edges() {
        // Triangle (0,0) (4,0) (0,4): on the line y = 1 the chord is x ∈ [0, 3].
        let tri = [(0.0, 0.0), (4.0, 0.0), (0.0, 4.0)];
        assert_eq!(convex_chord(&tri, 1.0, 0.0, 1e-12), Some((0.0, 3.0)));
        // The flat bottom edge gives both its ends; the apex a single point.
        assert_eq!(convex_chord(&tri, 0.0, 0.0, 1e-12), Some((0.0, 4.0)));
        assert_eq!(convex_chord(&tri, 4.0, 0.0, 1e-12), Some((0.0, 0.0)));
        // Just outside: missed exactly, met within the edge tolerance (at the clamped apex).
        assert_eq!(convex_chord(&tri, 4.0 + 1e-10, 0.0, 1e-12), None);
        assert_eq!(
            convex_chord(&tri, 4.0 + 1e-10, 1e-9, 1e-12),
            Some((0.0, 0.0))
        );
        assert_eq!(convex_chord(&tri, -1.0, 1e-9, 1e-12), None);
        assert_eq!(convex_chord(&[], 0.0, 0.0, 1e-12), None);
        assert_eq!(convex_chord(&tri, f64::NAN, 1e-9, 1e-12), None);
    }

    #[test]
    fn quaternion_round_trip_and_yaw() {
        for &yaw in &[-3.0, -1.2, 0.0, 0.4, 2.9] {
            let q = yaw_quat(yaw);
            assert!((quat_yaw(q) - yaw).abs() < 1e-12);
            let q2 = mat_to_quat(&quat_to_mat(q));
            for i in 0..4 {
                assert!((q[i] - q2[i]).abs() < 1e-12);
            }
        }
        // A general rotation survives matrix → quaternion → matrix.
        let q = [0.3, -0.5, 0.7, 0.1];
        let m = quat_to_mat(q);
        let m2 = quat_to_mat(mat_to_quat(&m));
        for i in 0..3 {
            for j in 0..3 {
                assert!((m[i][j] - m2[i][j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn pose_inverse_and_compose() {
        let a = Pose {
            translation: [1.0, -2.0, 3.0],
            rotation: [0.9, 0.1, -0.3, 0.2],
        };
        let b = Pose::from_yaw([5.0, 0.5, -1.0], 0.7);
        let p = [0.3, 0.2, -4.0];
        let q = a.inverse().apply(a.apply(p));
        let r = a.compose(&b).apply(p);
        let r2 = a.apply(b.apply(p));
        for i in 0..3 {
            assert!((q[i] - p[i]).abs() < 1e-12);
            assert!((r[i] - r2[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn intrinsics_project_and_update() {
        let k = Intrinsics::from_hfov(1600, 900, 90.0);
        assert!((k.fx - 800.0).abs() < 1e-9);
        let (u, v) = k.project([1.0, 0.5, 2.0]).unwrap();
        assert!((u - (400.0 + 799.5)).abs() < 1e-9 && (v - (200.0 + 449.5)).abs() < 1e-9);
        assert!(k.project([0.0, 0.0, -1.0]).is_none());
        let k2 = k.resized_cropped(0.3, 0.3, 0.0, 46.0);
        assert!((k2.fx - 240.0).abs() < 1e-9 && (k2.cy - (449.5 * 0.3 - 46.0)).abs() < 1e-9);
        assert_eq!(Intrinsics::from_matrix(&k.matrix()), Some(k));
    }
}
