//! Small tensor helpers and deterministic parallel reductions.
//!
//! Every reduction in the step goes through `chunked_sum`/`chunked_min` so that a result does
//! not depend on how rayon splits the work: partial results are formed over fixed-size chunks
//! and combined in chunk order, which makes runs bitwise identical for any thread count.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Points per work item in every parallel loop over points. Fixed, so that reductions
/// combine the same partial sums whatever the thread count.
pub const CHUNK: usize = 1024;

/// Deterministic parallel sum of `term(i)` for `i in 0..n`.
pub fn chunked_sum(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    let partials: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let end = ((c + 1) * CHUNK).min(n);
            (c * CHUNK..end).map(&term).sum::<f64>()
        })
        .collect();
    partials.iter().sum()
}

/// Deterministic parallel sum of a vector-valued term.
pub fn chunked_sum_vec(n: usize, term: impl Fn(usize) -> DVec3 + Sync) -> DVec3 {
    let partials: Vec<DVec3> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let end = ((c + 1) * CHUNK).min(n);
            (c * CHUNK..end).map(&term).fold(DVec3::ZERO, |a, b| a + b)
        })
        .collect();
    partials.iter().fold(DVec3::ZERO, |a, b| a + *b)
}

/// Parallel minimum; exact whatever the order.
pub fn par_min(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    (0..n).into_par_iter().map(&term).reduce(|| f64::INFINITY, f64::min)
}

/// Parallel maximum; exact whatever the order.
pub fn par_max(n: usize, term: impl Fn(usize) -> f64 + Sync) -> f64 {
    (0..n).into_par_iter().map(&term).reduce(|| f64::NEG_INFINITY, f64::max)
}

pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

pub fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

pub fn deviator(m: &DMat3) -> DMat3 {
    *m - DMat3::from_diagonal(DVec3::splat(trace(m) / 3.0))
}

/// Double contraction A : B.
pub fn ddot(a: &DMat3, b: &DMat3) -> f64 {
    a.x_axis.dot(b.x_axis) + a.y_axis.dot(b.y_axis) + a.z_axis.dot(b.z_axis)
}

pub fn sym(m: &DMat3) -> DMat3 {
    (*m + m.transpose()) * 0.5
}

/// Cauchy stress from the first Piola-Kirchhoff stress: sigma = P F^T / J.
pub fn cauchy(p: &DMat3, f: &DMat3) -> DMat3 {
    let j = f.determinant();
    (*p * f.transpose()) * (1.0 / j)
}

pub fn von_mises(sigma: &DMat3) -> f64 {
    let s = deviator(&sym(sigma));
    (1.5 * ddot(&s, &s)).sqrt()
}

/// Pressure, positive in compression.
pub fn pressure(sigma: &DMat3) -> f64 {
    -trace(sigma) / 3.0
}

pub fn mat_is_finite(m: &DMat3) -> bool {
    m.x_axis.is_finite() && m.y_axis.is_finite() && m.z_axis.is_finite()
}
