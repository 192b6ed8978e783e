//! Rotation helpers that reproduce gymnasium-robotics' `utils/rotations.py` exactly.

/// 4 × machine epsilon: below this `cy` the matrix is treated as gimbal-locked (`_EPS4`).
const EPS4: f64 = f64::EPSILON * 4.0;

/// Euler angles of a row-major 3×3 rotation matrix, as `rotations.mat2euler` computes them
/// (the object-rotation entries of the Fetch observation).
pub fn mat2euler(m: &[f64; 9]) -> [f64; 3] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let cy = (at(2, 2) * at(2, 2) + at(1, 2) * at(1, 2)).sqrt();
    if cy > EPS4 {
        [
            -at(1, 2).atan2(at(2, 2)),
            -(-at(0, 2)).atan2(cy),
            -at(0, 1).atan2(at(0, 0)),
        ]
    } else {
        [0.0, -(-at(0, 2)).atan2(cy), -(-at(1, 0)).atan2(at(1, 1))]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A direct port of gymnasium-robotics' `rotations.euler2mat`, the inverse of mat2euler.
    fn euler2mat(e: [f64; 3]) -> [f64; 9] {
        let (ai, aj, ak) = (-e[2], -e[1], -e[0]);
        let (si, sj, sk) = (ai.sin(), aj.sin(), ak.sin());
        let (ci, cj, ck) = (ai.cos(), aj.cos(), ak.cos());
        let (cc, cs) = (ci * ck, ci * sk);
        let (sc, ss) = (si * ck, si * sk);
        let mut m = [0.0; 9];
        let mut set = |r: usize, c: usize, v: f64| m[3 * r + c] = v;
        set(2, 2, cj * ck);
        set(2, 1, sj * sc - cs);
        set(2, 0, sj * cc + ss);
        set(1, 2, cj * sk);
        set(1, 1, sj * ss + cc);
        set(1, 0, sj * cs - sc);
        set(0, 2, -sj);
        set(0, 1, cj * si);
        set(0, 0, cj * ci);
        m
    }

    #[test]
    fn identity_is_zero() {
        let e = mat2euler(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        assert_eq!(e, [0.0, 0.0, 0.0]);
    }

    #[test]
    fn single_axis_rotations() {
        // Rotation about z by θ: [[c,-s,0],[s,c,0],[0,0,1]] -> euler z = θ (sign per mat2euler).
        let th: f64 = 0.3;
        let (s, c) = th.sin_cos();
        let e = mat2euler(&[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]);
        assert!(
            (e[2] - th).abs() < 1e-15 && e[0].abs() < 1e-15 && e[1].abs() < 1e-15,
            "{e:?}"
        );
        // About x by θ: [[1,0,0],[0,c,-s],[0,s,c]] -> euler x = θ.
        let e = mat2euler(&[1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c]);
        assert!((e[0] - th).abs() < 1e-15, "{e:?}");
    }

    #[test]
    fn round_trips_through_euler2mat() {
        for &e in &[[0.1, -0.2, 0.3], [1.0, 0.5, -2.0], [-3.0, 1.2, 0.7]] {
            let back = mat2euler(&euler2mat(e));
            for k in 0..3 {
                assert!((back[k] - e[k]).abs() < 1e-12, "{e:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn gimbal_lock_branch() {
        // Rotation about y by +90°: m[2][2] = m[1][2] = 0 exactly, so cy = 0 and x is set to 0.
        let e = mat2euler(&[0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
        assert_eq!(e[0], 0.0);
        assert!(
            (e[1].abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-15,
            "{e:?}"
        );
    }
}
