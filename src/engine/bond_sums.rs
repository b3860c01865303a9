//! The per-row bond sums of the two correspondence passes (gradient and force), in a portable
//! form and an x86-64 AVX2 form chosen at run time.
//!
//! The AVX2 form holds a 3-vector in four lanes (the fourth ignored) and does, lane by lane,
//! exactly the multiplications and additions of the portable form in the same order, with no
//! fused multiply-add: the two give bitwise the same sums (tested below), so which one a machine
//! runs never changes a result. What it saves is instructions: the compiler's own code keeps a
//! 3-vector in one two-lane register and one scalar, and the passes are bound by instruction
//! throughput, not memory (the hot bond data is 8 bytes a bond and the rows' neighbours are
//! close in memory).

use crate::points::RefPoint;
use glam::{DMat3, DVec3};

/// Columns of sum_j w V_j Y_ij (x) xi_ij and, when the rate is wanted, of
/// sum_j w V_j (v_j - v_i) (x) xi_ij, for one row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientSums {
    pub n: [DVec3; 3],
    pub d: [DVec3; 3],
}

/// The sums of one row of the force pass: sum w V_j xi, sum w V_j C_j xi and, with the
/// stabilisation, sum w V_j Y and sum w V_j k_j Y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceSums {
    pub wxi: DVec3,
    pub c_wxi: DVec3,
    pub w_y: DVec3,
    pub k_y: DVec3,
}

/// What the passes read of one row and of the points.
#[derive(Clone, Copy)]
pub struct RowBonds<'a> {
    pub neighbours: &'a [u32],
    pub weights: &'a [f32],
    pub reference: &'a [RefPoint],
    pub position: &'a [DVec3],
    /// The row itself.
    pub i: usize,
}

/// Gradient sums of one row; `velocity` is read only when `RATE`.
pub fn gradient_row<const RATE: bool>(row: RowBonds, velocity: &[DVec3]) -> GradientSums {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { avx2::gradient_row::<RATE>(row, velocity) };
    }
    portable::gradient_row::<RATE>(row, velocity)
}

/// Force sums of one row, with C_j from `c`; `stiffness` is read only when `STABILISED`.
pub fn force_row<const STABILISED: bool>(row: RowBonds, c: &[DMat3], stiffness: &[f64]) -> ForceSums {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { avx2::force_row::<STABILISED>(row, c, stiffness) };
    }
    portable::force_row::<STABILISED>(row, c, stiffness)
}

/// The reference form, and the one every machine without AVX2 runs.
pub mod portable {
    use super::{ForceSums, GradientSums, RowBonds};
    use glam::{DMat3, DVec3};

    pub fn gradient_row<const RATE: bool>(row: RowBonds, velocity: &[DVec3]) -> GradientSums {
        let (x_i, y_i) = (row.reference[row.i].x, row.position[row.i]);
        let v_i = if RATE { velocity[row.i] } else { DVec3::ZERO };
        // Bond slices are zipped once per row: this form keeps all six sums in registers.
        let (mut n0, mut n1, mut n2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
        let (mut d0, mut d1, mut d2) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO);
        for (&j, &w) in row.neighbours.iter().zip(row.weights) {
            let j = j as usize;
            let r = row.reference[j];
            let wxi = (r.x - x_i) * (w as f64 * r.volume);
            let y = row.position[j] - y_i;
            n0 += y * wxi.x;
            n1 += y * wxi.y;
            n2 += y * wxi.z;
            if RATE {
                let dv = velocity[j] - v_i;
                d0 += dv * wxi.x;
                d1 += dv * wxi.y;
                d2 += dv * wxi.z;
            }
        }
        GradientSums { n: [n0, n1, n2], d: [d0, d1, d2] }
    }

    pub fn force_row<const STABILISED: bool>(row: RowBonds, c: &[DMat3], stiffness: &[f64]) -> ForceSums {
        let (x_i, y_i) = (row.reference[row.i].x, row.position[row.i]);
        let mut sums = ForceSums { wxi: DVec3::ZERO, c_wxi: DVec3::ZERO, w_y: DVec3::ZERO, k_y: DVec3::ZERO };
        for (&j, &w) in row.neighbours.iter().zip(row.weights) {
            let j = j as usize;
            let r = row.reference[j];
            let wv = w as f64 * r.volume;
            let wxi = (r.x - x_i) * wv;
            sums.wxi += wxi;
            sums.c_wxi += c[j] * wxi;
            if STABILISED {
                let wy = (row.position[j] - y_i) * wv;
                sums.w_y += wy;
                sums.k_y += wy * stiffness[j];
            }
        }
        sums
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{ForceSums, GradientSums, RowBonds};
    use glam::{DMat3, DVec3};
    use std::arch::x86_64::*;

    /// A point's three coordinates in lanes 0-2; the fourth lane is never read from memory.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn load3(v: &DVec3) -> __m256d {
        let mask = _mm256_setr_epi64x(-1, -1, -1, 0);
        // SAFETY: DVec3 is repr(C) with three f64; the masked load does not touch the fourth.
        unsafe { _mm256_maskload_pd(v as *const DVec3 as *const f64, mask) }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes(v: DVec3) -> __m256d {
        _mm256_setr_pd(v.x, v.y, v.z, 0.0)
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn vec3(v: __m256d) -> DVec3 {
        let mut a = [0.0; 4];
        // SAFETY: `a` holds four f64.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        DVec3::new(a[0], a[1], a[2])
    }

    /// The columns of a 3x3 matrix, each in lanes 0-2.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn columns(m: &DMat3) -> (__m256d, __m256d, __m256d) {
        let p = m as *const DMat3 as *const f64;
        // SAFETY: DMat3 is repr(C), nine f64 in column order; the loads read elements 0-3, 3-6
        // and 5-8, all inside it. The last is rotated so the third column sits in lanes 0-2.
        unsafe {
            let x = _mm256_loadu_pd(p);
            let y = _mm256_loadu_pd(p.add(3));
            let z = _mm256_permute4x64_pd::<0b00_11_10_01>(_mm256_loadu_pd(p.add(5)));
            (x, y, z)
        }
    }

    /// The row's reference point minus `x_i` in lanes 0-2, its volume in lane 3.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn reference_minus(r: &crate::points::RefPoint, x_i: __m256d) -> __m256d {
        // SAFETY: RefPoint is repr(C): x (three f64) then the volume, 32 bytes.
        let v = unsafe { _mm256_loadu_pd(r as *const crate::points::RefPoint as *const f64) };
        _mm256_sub_pd(v, x_i)
    }

    /// One past the largest neighbour index of the row (a vectorised max, about an eighth of
    /// an instruction a bond), so the loops below can index without a check per bond.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn neighbour_bound(neighbours: &[u32]) -> usize {
        neighbours.iter().copied().max().map_or(0, |m| m as usize + 1)
    }

    #[target_feature(enable = "avx2")]
    pub fn gradient_row<const RATE: bool>(row: RowBonds, velocity: &[DVec3]) -> GradientSums {
        let bound = neighbour_bound(row.neighbours);
        assert!(bound <= row.reference.len() && bound <= row.position.len() && (!RATE || bound <= velocity.len()));
        let x_i = lanes(row.reference[row.i].x);
        let y_i = lanes(row.position[row.i]);
        let v_i = if RATE { lanes(velocity[row.i]) } else { _mm256_setzero_pd() };
        let zero = _mm256_setzero_pd();
        let (mut n0, mut n1, mut n2) = (zero, zero, zero);
        let (mut d0, mut d1, mut d2) = (zero, zero, zero);
        for (&j, &w) in row.neighbours.iter().zip(row.weights) {
            let j = j as usize;
            // SAFETY (every get_unchecked below): j < bound, checked against each slice above.
            let r = unsafe { row.reference.get_unchecked(j) };
            let wv = _mm256_set1_pd(w as f64 * r.volume);
            let wxi = _mm256_mul_pd(reference_minus(r, x_i), wv);
            let (wx, wy, wz) = (
                _mm256_permute4x64_pd::<0x00>(wxi),
                _mm256_permute4x64_pd::<0x55>(wxi),
                _mm256_permute4x64_pd::<0xAA>(wxi),
            );
            let y = _mm256_sub_pd(load3(unsafe { row.position.get_unchecked(j) }), y_i);
            n0 = _mm256_add_pd(n0, _mm256_mul_pd(y, wx));
            n1 = _mm256_add_pd(n1, _mm256_mul_pd(y, wy));
            n2 = _mm256_add_pd(n2, _mm256_mul_pd(y, wz));
            if RATE {
                let dv = _mm256_sub_pd(load3(unsafe { velocity.get_unchecked(j) }), v_i);
                d0 = _mm256_add_pd(d0, _mm256_mul_pd(dv, wx));
                d1 = _mm256_add_pd(d1, _mm256_mul_pd(dv, wy));
                d2 = _mm256_add_pd(d2, _mm256_mul_pd(dv, wz));
            }
        }
        GradientSums { n: [vec3(n0), vec3(n1), vec3(n2)], d: [vec3(d0), vec3(d1), vec3(d2)] }
    }

    #[target_feature(enable = "avx2")]
    pub fn force_row<const STABILISED: bool>(row: RowBonds, c: &[DMat3], stiffness: &[f64]) -> ForceSums {
        let bound = neighbour_bound(row.neighbours);
        assert!(bound <= row.reference.len() && bound <= c.len());
        assert!(!STABILISED || (bound <= row.position.len() && bound <= stiffness.len()));
        let x_i = lanes(row.reference[row.i].x);
        let y_i = lanes(row.position[row.i]);
        let zero = _mm256_setzero_pd();
        let (mut s_wxi, mut s_c_wxi, mut s_w_y, mut s_k_y) = (zero, zero, zero, zero);
        for (&j, &w) in row.neighbours.iter().zip(row.weights) {
            let j = j as usize;
            // SAFETY (every get_unchecked below): j < bound, checked against each slice above.
            let r = unsafe { row.reference.get_unchecked(j) };
            let scalar_wv = w as f64 * r.volume;
            let wv = _mm256_set1_pd(scalar_wv);
            let wxi = _mm256_mul_pd(reference_minus(r, x_i), wv);
            s_wxi = _mm256_add_pd(s_wxi, wxi);
            // C_j wxi as glam forms it: (x_axis wxi.x + y_axis wxi.y) + z_axis wxi.z.
            let (cx, cy, cz) = columns(unsafe { c.get_unchecked(j) });
            let mut t = _mm256_mul_pd(cx, _mm256_permute4x64_pd::<0x00>(wxi));
            t = _mm256_add_pd(t, _mm256_mul_pd(cy, _mm256_permute4x64_pd::<0x55>(wxi)));
            t = _mm256_add_pd(t, _mm256_mul_pd(cz, _mm256_permute4x64_pd::<0xAA>(wxi)));
            s_c_wxi = _mm256_add_pd(s_c_wxi, t);
            if STABILISED {
                let wy = _mm256_mul_pd(_mm256_sub_pd(load3(unsafe { row.position.get_unchecked(j) }), y_i), wv);
                s_w_y = _mm256_add_pd(s_w_y, wy);
                s_k_y = _mm256_add_pd(s_k_y, _mm256_mul_pd(wy, _mm256_set1_pd(unsafe { *stiffness.get_unchecked(j) })));
            }
        }
        ForceSums { wxi: vec3(s_wxi), c_wxi: vec3(s_c_wxi), w_y: vec3(s_w_y), k_y: vec3(s_k_y) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small irregular cloud, row 0 bonded to every other point, positions and velocities
    /// perturbed, and rough matrices: sums with no special structure.
    struct Cloud {
        reference: Vec<RefPoint>,
        position: Vec<DVec3>,
        velocity: Vec<DVec3>,
        c: Vec<DMat3>,
        stiffness: Vec<f64>,
        neighbours: Vec<u32>,
        weights: Vec<f32>,
    }

    fn cloud() -> Cloud {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let n = 40;
        let mut cloud = Cloud {
            reference: Vec::new(),
            position: Vec::new(),
            velocity: Vec::new(),
            c: Vec::new(),
            stiffness: Vec::new(),
            neighbours: (1..n as u32).collect(),
            weights: Vec::new(),
        };
        for _ in 0..n {
            let x = DVec3::new(next(), next(), next()) * 1e-3;
            cloud.reference.push(RefPoint { x, volume: 1e-9 * (1.0 + next()) });
            cloud.position.push(x * 1.3 + DVec3::new(next(), next(), next()) * 1e-4);
            cloud.velocity.push(DVec3::new(next(), next(), next()) * 200.0);
            cloud.c.push(DMat3::from_cols_array(&std::array::from_fn(|_| next() * 1e15)));
            cloud.stiffness.push((1.0 + next()) * 1e20);
        }
        cloud.weights = (1..n).map(|_| (0.5 + next()) as f32).collect();
        cloud
    }

    /// The dispatching functions run the AVX2 form on a CPU that has it (every x86-64 machine
    /// this project builds on), so this compares the two; elsewhere both sides are portable.
    #[test]
    fn the_machine_form_gives_bitwise_the_portable_sums() {
        let Cloud { reference, position, velocity, c, stiffness, neighbours, weights } = cloud();
        let row =
            RowBonds { neighbours: &neighbours, weights: &weights, reference: &reference, position: &position, i: 0 };
        assert_eq!(gradient_row::<true>(row, &velocity), portable::gradient_row::<true>(row, &velocity));
        assert_eq!(gradient_row::<false>(row, &velocity), portable::gradient_row::<false>(row, &velocity));
        assert_eq!(force_row::<true>(row, &c, &stiffness), portable::force_row::<true>(row, &c, &stiffness));
        assert_eq!(force_row::<false>(row, &c, &stiffness), portable::force_row::<false>(row, &c, &stiffness));
        // The sums are not trivially equal: the rate and stabilisation terms are there.
        let g = portable::gradient_row::<true>(row, &velocity);
        assert!(g.d.iter().all(|v| v.length() > 0.0) && g.n.iter().all(|v| v.length() > 0.0));
    }
}
