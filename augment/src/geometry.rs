//! Small 3D helpers: vectors, axis-angle rotation, and the least-squares plane fit.

pub type V3 = [f32; 3];

pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: V3) -> f32 {
    dot(a, a).sqrt()
}
pub fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / norm(a).max(1e-12))
}

/// The rotation matrix of `angle` radians about the unit `axis` (Rodrigues).
pub fn rotation(axis: V3, angle: f32) -> [[f32; 3]; 3] {
    let [x, y, z] = normalize(axis);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}

pub fn apply(m: &[[f32; 3]; 3], v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// `p` rotated by `m` about `centre`.
pub fn rotate_about(m: &[[f32; 3]; 3], centre: V3, p: V3) -> V3 {
    add(centre, apply(m, sub(p, centre)))
}

/// A plane with an orthonormal in-plane basis (b1, b2) and normal n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub centroid: V3,
    pub b1: V3,
    pub b2: V3,
    pub n: V3,
}

/// Least-squares plane through `points` (total least squares: the normal is the eigenvector of
/// the smallest eigenvalue of their covariance). The normal is oriented "up" in camera space
/// (negative y, since y points down); b1 is the in-plane direction closest to the camera x axis,
/// b2 = n x b1 (pointing away from the camera for a floor in front of it). `None` for fewer than
/// 3 points or a degenerate set.
pub fn fit_plane(points: &[V3]) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let n_pts = points.len() as f64;
    let mut c = [0f64; 3];
    for p in points {
        for i in 0..3 {
            c[i] += p[i] as f64 / n_pts;
        }
    }
    let mut cov = [[0f64; 3]; 3];
    for p in points {
        let d = [p[0] as f64 - c[0], p[1] as f64 - c[1], p[2] as f64 - c[2]];
        for i in 0..3 {
            for j in 0..3 {
                cov[i][j] += d[i] * d[j];
            }
        }
    }
    let (vals, vecs) = jacobi_eigen(cov);
    let order = {
        let mut o = [0usize, 1, 2];
        o.sort_by(|&a, &b| vals[a].partial_cmp(&vals[b]).unwrap_or(std::cmp::Ordering::Equal));
        o
    };
    // Degenerate: the two largest spreads must be real (points not on a line).
    if !(vals[order[1]] > 1e-9 * vals[order[2]].max(1e-30)) {
        return None;
    }
    let e = order[0];
    let mut n = [vecs[0][e] as f32, vecs[1][e] as f32, vecs[2][e] as f32];
    if n[1] > 0.0 {
        n = scale(n, -1.0);
    }
    let n = normalize(n);
    let x = [1.0, 0.0, 0.0];
    let mut b1 = sub(x, scale(n, dot(x, n)));
    if norm(b1) < 1e-6 {
        // The plane is perpendicular to the camera x axis; any in-plane direction will do.
        b1 = sub([0.0, 0.0, 1.0], scale(n, n[2]));
    }
    let b1 = normalize(b1);
    let b2 = normalize(cross(n, b1));
    let centroid = [c[0] as f32, c[1] as f32, c[2] as f32];
    Some(Plane { centroid, b1, b2, n })
}

/// Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations. Returns the
/// eigenvalues and the eigenvectors as columns.
fn jacobi_eigen(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-15 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for k in 0..3 {
                let (vkp, vkq) = (v[k][p], v[k][q]);
                v[k][p] = c * vkp - s * vkq;
                v[k][q] = s * vkp + c * vkq;
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2]], v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use potr3d_core::rng::Rng;

    #[test]
    fn rotation_is_orthonormal_and_turns_the_right_way() {
        let m = rotation([0.0, 0.0, 1.0], std::f32::consts::FRAC_PI_2);
        let v = apply(&m, [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-6 && (v[1] - 1.0).abs() < 1e-6);
        let m = rotation([0.3, -0.5, 0.8], 1.1);
        for i in 0..3 {
            assert!((norm(m[i]) - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn plane_fit_recovers_a_known_plane_from_noisy_feet() {
        let mut rng = Rng::new(4);
        // A floor 1.5 m below the camera, tilted 20 degrees about the camera x axis.
        let tilt = rotation([1.0, 0.0, 0.0], 20f32.to_radians());
        let true_n = apply(&tilt, [0.0, -1.0, 0.0]);
        let origin = [0.0, 1.5, 6.0];
        let pts: Vec<V3> = (0..400)
            .map(|_| {
                let a = rng.range(-3.0, 3.0) as f32;
                let b = rng.range(-3.0, 3.0) as f32;
                let in_plane = apply(&tilt, [a, 0.0, b]);
                let noise = scale(true_n, 0.03 * rng.normal() as f32);
                add(add(origin, in_plane), noise)
            })
            .collect();
        let p = fit_plane(&pts).unwrap();
        assert!(dot(p.n, true_n) > 0.999, "normal {:?} vs {:?}", p.n, true_n);
        assert!(p.n[1] < 0.0, "normal points up");
        assert!(dot(p.b1, [1.0, 0.0, 0.0]) > 0.99);
        assert!(dot(p.b1, p.n).abs() < 1e-5 && dot(p.b2, p.n).abs() < 1e-5 && dot(p.b1, p.b2).abs() < 1e-5);
        assert!(p.b2[2] > 0.9, "b2 points away from the camera: {:?}", p.b2);
        // Negative control: points on a line have no plane.
        assert!(fit_plane(&[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]]).is_none());
    }
}
