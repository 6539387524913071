//! Tiny fixed-size linear algebra for the IK: 6x6 Cholesky and 6x7 Jacobian products.

use super::DOF;

pub(super) type Mat6 = [[f64; 6]; 6];

/// Cholesky factor `L` (lower) of a symmetric positive-definite 6x6 matrix.
#[allow(clippy::needless_range_loop)]
pub(super) fn cholesky6(a: &Mat6) -> Option<Mat6> {
    let mut l = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

/// Solve `L Lᵀ x = b`.
#[allow(clippy::needless_range_loop)]
pub(super) fn chol_solve6(l: &Mat6, b: &[f64; 6]) -> [f64; 6] {
    let mut y = *b;
    for i in 0..6 {
        for k in 0..i {
            y[i] -= l[i][k] * y[k];
        }
        y[i] /= l[i][i];
    }
    for i in (0..6).rev() {
        for k in i + 1..6 {
            y[i] -= l[k][i] * y[k];
        }
        y[i] /= l[i][i];
    }
    y
}

/// `J v` for a 6x7 `J`.
pub(super) fn mul_jv(j: &[[f64; DOF]; 6], v: &[f64; DOF]) -> [f64; 6] {
    j.map(|row| row.iter().zip(v).map(|(a, b)| a * b).sum())
}

/// `Jᵀ y` for a 6x7 `J`.
pub(super) fn mul_jty(j: &[[f64; DOF]; 6], y: &[f64; 6]) -> [f64; DOF] {
    let mut out = [0.0; DOF];
    for (row, yi) in j.iter().zip(y) {
        for (o, a) in out.iter_mut().zip(row) {
            *o += a * yi;
        }
    }
    out
}

/// `J_f J_fᵀ + λ² I` for `J_f` = `j` with the columns of `frozen` joints removed, and `J_f`.
pub(super) fn normal_matrix(
    j: &[[f64; DOF]; 6],
    frozen: &[bool; DOF],
    lambda2: f64,
) -> (Mat6, [[f64; DOF]; 6]) {
    let mut jf = *j;
    for row in jf.iter_mut() {
        for (v, &f) in row.iter_mut().zip(frozen) {
            if f {
                *v = 0.0;
            }
        }
    }
    let mut a = [[0.0; 6]; 6];
    for (r, ar) in a.iter_mut().enumerate() {
        for (c, v) in ar.iter_mut().enumerate() {
            *v = jf[r].iter().zip(&jf[c]).map(|(x, y)| x * y).sum();
        }
        ar[r] += lambda2;
    }
    (a, jf)
}
