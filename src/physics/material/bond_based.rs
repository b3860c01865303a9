//! Bond-based peridynamics: the prototype microelastic brittle material (PMB) of Silling &
//! Askari (2005), "A meshfree method based on the peridynamic model of solid mechanics",
//! Computers & Structures 83.
//!
//! Each bond is a linear spring in its stretch s = (|Y| - |xi|)/|xi|: the pairwise force
//! density is w c s M, M = Y/|Y|, with micropotential w c s^2 |xi| / 2 (per unit volume
//! squared, half to each end), so a particle stores W_i = 1/4 sum_j w c s^2 |xi| V_j and the
//! force f_i = V_i sum_j w c s M V_j is the exact gradient of sum_i V_i W_i (energy is
//! conserved by the integrator, not just approximately booked). In gather form each
//! particle sums over its own row; bonds are stored both ways, so f_ij = -f_ji to round-off.
//!
//! Micromodulus. An isotropic stretch s gives every bond stretch s, so W = 1/4 c s^2
//! sum_j w |xi| V_j must equal the continuum 9/2 K s^2 (theta = 3 s, W = K theta^2 / 2):
//! c = 18 K / sum_j w |xi| V_j. With w = 1 and the sum an integral over the sphere,
//! sum -> 4 pi int_0^delta r^3 dr = pi delta^4 and c = 18 K / (pi delta^4), Silling & Askari's
//! constant. Here the sum is taken over the bulk family of the body's actual lattice, influence
//! function and partial volumes (`FamilySpec::bulk_family_sum`), so the bulk modulus of an
//! interior particle is exactly K at any resolution and for every influence function, and thin
//! bodies (no interior particle) are still calibrated on the full family. Surface particles
//! have fewer bonds and are softer: the usual peridynamic surface effect, not corrected.
//!
//! Elastic constants. A pairwise central force fixes Poisson's ratio at 1/4 in 3D (Cauchy
//! relation), so G = 3K/5 and E = 3K/2; a scene gives either `youngs_modulus` or
//! `bulk_modulus`, and `poisson_ratio`, if given at all, must be 0.25.
//!
//! Stable step: Silling & Askari's eq. (15), dt_i = sqrt(2 rho / sum_j V_j w c / |xi|), the
//! Gershgorin bound on the largest frequency of the linearised lattice, taken at its smallest
//! over the body's rows (interior ones) and handed to the step control as the speed
//! spacing / dt. Broken bonds only lower the frequencies, so the bound stays safe as the
//! lead's damage cuts bonds (weight 0 in `FamilyTable`: that bond carries no force and no
//! energy; nothing else in this model changes).

use super::{BondMaterial, MaterialError, check_density};
use crate::bond_pass::{BondSum, Bonds, SEGMENT, Segment};
use crate::cadence::{FieldTable, output_due};
use crate::correspondence::FamilyTable;
use crate::damage::CriticalStretchBodies;
use crate::damage::fused::sum_and_judge;
use crate::energy::EnergyLedger;
use crate::integrate::WaveSpeeds;
use crate::math::chunked_sum;
use crate::points::{Bodies, Points, RefPoint};
use crate::row_share::RowShare;
use crate::stage::{EnginePlugin, ForcePhase, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Poisson's ratio of every bond-based material in 3D.
pub const PMB_POISSON_RATIO: f64 = 0.25;

/// Parameters of a PMB material (scene name `PMB`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename = "PMB", deny_unknown_fields)]
pub struct Pmb {
    /// kg/m^3
    pub density: f64,
    /// Pa; give this or `bulk_modulus`.
    #[serde(default)]
    pub youngs_modulus: Option<f64>,
    /// Pa; give this or `youngs_modulus`.
    #[serde(default)]
    pub bulk_modulus: Option<f64>,
    /// Only 0.25 is accepted: it is there so that a value copied from a data sheet is refused
    /// with the reason rather than silently ignored.
    #[serde(default)]
    pub poisson_ratio: Option<f64>,
}

impl Pmb {
    /// Bulk modulus K (Pa): E = 3 K (1 - 2 nu) with nu = 1/4.
    pub fn bulk(&self) -> f64 {
        match (self.bulk_modulus, self.youngs_modulus) {
            (Some(k), _) => k,
            (None, Some(e)) => e / (3.0 * (1.0 - 2.0 * PMB_POISSON_RATIO)),
            (None, None) => f64::NAN,
        }
    }

    /// Shear modulus G = 3K/5 (nu = 1/4).
    pub fn shear(&self) -> f64 {
        0.6 * self.bulk()
    }

    pub fn youngs(&self) -> f64 {
        1.5 * self.bulk()
    }
}

impl BondMaterial for Pmb {
    const NAME: &'static str = "PMB";

    fn validate(&self) -> Result<(), MaterialError> {
        check_density(self.density)?;
        let (field, value) = match (self.youngs_modulus, self.bulk_modulus) {
            (Some(_), Some(_)) => {
                return Err(MaterialError::field(
                    "bulk_modulus",
                    "give youngs_modulus or bulk_modulus, not both (with Poisson's ratio fixed at 1/4, K = 2E/3)",
                ));
            }
            (None, None) => {
                return Err(MaterialError::field(
                    "youngs_modulus",
                    "give youngs_modulus or bulk_modulus (Pa); Poisson's ratio is fixed at 1/4 in bond-based peridynamics",
                ));
            }
            (Some(e), None) => ("youngs_modulus", e),
            (None, Some(k)) => ("bulk_modulus", k),
        };
        if !(value > 0.0 && value.is_finite()) {
            return Err(MaterialError::field(field, format!("must be positive (Pa), got {value}")));
        }
        if let Some(nu) = self.poisson_ratio
            && nu != PMB_POISSON_RATIO
        {
            return Err(MaterialError::field(
                "poisson_ratio",
                format!(
                    "bond-based peridynamics fixes Poisson's ratio at 0.25 (pairwise central forces), got {nu}; use LPS for another ratio"
                ),
            ));
        }
        Ok(())
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn wave_speed(&self) -> f64 {
        ((self.bulk() + 4.0 * self.shear() / 3.0) / self.density).sqrt()
    }

    fn field_names(&self) -> &'static [&'static str] {
        &["strain_energy_density"]
    }

    fn install(&self, builder: &mut SimBuilder, body: usize, points: Range<usize>) {
        builder.add_plugin(PmbPlugin);
        for name in self.field_names() {
            builder.world.resource_mut::<FieldTable>().declare(name);
        }
        let world = &builder.world;
        let info = &world.resource::<Bodies>().0[body];
        let fam = &world.resource::<FamilyTable>().0;
        let pts = world.resource::<Points>();
        let volume = pts.reference[points.start].volume;
        let micromodulus = 18.0 * self.bulk() / info.family.bulk_family_sum(|r, w| w * r * volume);
        // Silling & Askari eq. (15) at the row with the largest sum.
        let stiffest = points
            .clone()
            .into_par_iter()
            .map(|i| {
                let x_i = pts.reference[i].x;
                fam.row(i)
                    .map(|b| {
                        let r = pts.reference[fam.neighbours[b] as usize];
                        fam.weight[b] as f64 * r.volume * micromodulus / (r.x - x_i).length()
                    })
                    .sum::<f64>()
            })
            .reduce(|| 0.0, f64::max);
        let stable_dt = (2.0 * self.density / stiffest).sqrt();
        let pmb = PmbBody { body, points, micromodulus, wave_speed: info.spacing / stable_dt };
        builder.world.resource_mut::<PmbBodies>().0.push(pmb);
    }
}

/// One PMB body: its rows and the constants calibrated at install.
#[derive(Debug, Clone)]
pub struct PmbBody {
    pub body: usize,
    pub points: Range<usize>,
    /// c (N/m^6 per unit stretch: force per unit volume squared).
    pub micromodulus: f64,
    /// spacing / stable step (m/s), for the step control.
    pub wave_speed: f64,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct PmbBodies(pub Vec<PmbBody>);

/// The PMB bond sum: f_i = V_i c sum_j w (|Y| - |xi|) / (|xi| |Y|) Y V_j.
struct PmbForce<'a> {
    micromodulus: f64,
    reference: &'a [RefPoint],
}

impl BondSum for PmbForce<'_> {
    type Acc = DVec3;
    type Out = DVec3;

    fn start(&self, _: usize) -> DVec3 {
        DVec3::ZERO
    }

    fn bond(&self, sum: &mut DVec3, seg: &Segment, k: usize) {
        *sum = pmb_bonds(seg, k..k + 1, *sum);
    }

    /// `bond` for a segment: the square roots and divisions lane-wise (correctly rounded, so
    /// the same bits), the sum taken in bond order as `bond` takes it.
    #[inline(always)]
    fn segment(&self, sum: &mut DVec3, seg: &Segment) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            *sum = unsafe { segment_avx2(seg, *sum) };
            return;
        }
        *sum = pmb_bonds(seg, 0..seg.n, *sum);
    }

    fn finish(&self, sum: DVec3, i: usize, force: &mut DVec3) {
        *force += sum * (self.micromodulus * self.reference[i].volume);
    }
}

/// The PMB sum over bonds `bonds` of a segment, bond by bond.
fn pmb_bonds(seg: &Segment, bonds: std::ops::Range<usize>, sum: DVec3) -> DVec3 {
    let mut total = sum;
    for k in bonds {
        let (l0, l) = (seg.length2[k].sqrt(), seg.current2[k].sqrt());
        // Coincident particles have no bond direction; the pair then pulls nothing.
        if l > 0.0 {
            total += seg.y[k] * (seg.w[k] * seg.volume[k] * (l - l0) / (l0 * l));
        }
    }
    total
}

/// The PMB sum of a segment with AVX2: w V (l - l0) / (l0 l) four lanes at a time, then the
/// sum in bond order with each 3-vector in four lanes (the fourth never read back), lane by
/// lane the operations of the portable form, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn segment_avx2(seg: &Segment, sum: DVec3) -> DVec3 {
    use std::arch::x86_64::*;
    let mut coefficient = [0.0; SEGMENT];
    let mut length = [0.0; SEGMENT];
    for k in (0..seg.lanes()).step_by(4) {
        // SAFETY: k + 4 <= SEGMENT (lanes() is a multiple of 4, at most SEGMENT).
        unsafe {
            let l0 = _mm256_sqrt_pd(_mm256_loadu_pd(seg.length2.as_ptr().add(k)));
            let l = _mm256_sqrt_pd(_mm256_loadu_pd(seg.current2.as_ptr().add(k)));
            let wv = _mm256_mul_pd(_mm256_loadu_pd(seg.w.as_ptr().add(k)), _mm256_loadu_pd(seg.volume.as_ptr().add(k)));
            let c = _mm256_div_pd(_mm256_mul_pd(wv, _mm256_sub_pd(l, l0)), _mm256_mul_pd(l0, l));
            _mm256_storeu_pd(coefficient.as_mut_ptr().add(k), c);
            _mm256_storeu_pd(length.as_mut_ptr().add(k), l);
        }
    }
    let first3 = _mm256_setr_epi64x(-1, -1, -1, 0);
    let mut total = _mm256_setr_pd(sum.x, sum.y, sum.z, 0.0);
    for k in 0..seg.n {
        // Coincident particles have no bond direction; the pair then pulls nothing.
        if length[k] > 0.0 {
            // SAFETY: DVec3 is repr(C) with three f64; the masked load does not touch a fourth.
            let y = unsafe { _mm256_maskload_pd(&seg.y[k] as *const DVec3 as *const f64, first3) };
            total = _mm256_add_pd(total, _mm256_mul_pd(y, _mm256_set1_pd(coefficient[k])));
        }
    }
    let mut out = [0.0; 4];
    // SAFETY: `out` holds four f64.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), total) };
    DVec3::new(out[0], out[1], out[2])
}

/// The PMB force over the rows of every PMB body, with the body's bond-breaking law judged in
/// the same pass where it has one (`bond_pass`).
pub fn pmb_force(
    families: Res<FamilyTable>,
    bodies: Res<PmbBodies>,
    mut points: ResMut<Points>,
    mut speeds: ResMut<WaveSpeeds>,
    mut stretch: Option<ResMut<CriticalStretchBodies>>,
    share: Option<Res<RowShare>>,
) {
    let Points { reference, position, force, .. } = &mut *points;
    for pb in &bodies.0 {
        let sum = PmbForce { micromodulus: pb.micromodulus, reference };
        let rows = pb.points.clone();
        let force = &mut force[rows.clone()];
        let bonds = Bonds { fam: &families.0, reference, position };
        sum_and_judge(&sum, stretch.as_deref_mut(), bonds, rows, force, share.as_deref());
        speeds.0[pb.body] = pb.wave_speed;
    }
}

/// Stored energy per reference volume of row i, W_i = 1/4 c sum_j w s^2 |xi| V_j.
pub fn energy_density(fam: &crate::family::Families, points: &Points, micromodulus: f64, i: usize) -> f64 {
    let (x_i, y_i) = (points.reference[i].x, points.position[i]);
    let sum: f64 = fam
        .row(i)
        .map(|b| {
            let r = points.reference[fam.neighbours[b] as usize];
            let l0 = (r.x - x_i).length();
            let stretch = ((points.position[fam.neighbours[b] as usize] - y_i).length() - l0) / l0;
            fam.weight[b] as f64 * r.volume * stretch * stretch * l0
        })
        .sum();
    0.25 * micromodulus * sum
}

/// Stored energy of every PMB body (J); None if the scene has none.
pub fn stored_energy(world: &World) -> Option<f64> {
    let bodies = world.get_resource::<PmbBodies>()?;
    let fam = &world.resource::<FamilyTable>().0;
    let points = world.resource::<Points>();
    Some(
        bodies
            .0
            .iter()
            .map(|pb| {
                let n = pb.points.len();
                chunked_sum(n, |k| {
                    let i = pb.points.start + k;
                    energy_density(fam, points, pb.micromodulus, i) * points.reference[i].volume
                })
            })
            .sum(),
    )
}

fn export_pmb(
    families: Res<FamilyTable>,
    bodies: Res<PmbBodies>,
    points: Res<Points>,
    mut fields: ResMut<FieldTable>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let fam = &families.0;
    let column = fields.column_mut("strain_energy_density");
    let mut stored = 0.0;
    for pb in &bodies.0 {
        let rows = &mut column[pb.points.clone()];
        rows.par_iter_mut()
            .enumerate()
            .for_each(|(k, w)| *w = energy_density(fam, &points, pb.micromodulus, pb.points.start + k));
        let rows = &*rows;
        stored += chunked_sum(rows.len(), |k| rows[k] * points.reference[pb.points.start + k].volume);
    }
    ledger.set_contribution("elastic", Pmb::NAME, stored);
}

/// The PMB force and its energy report; added when a body is made of PMB.
pub struct PmbPlugin;

impl EnginePlugin for PmbPlugin {
    fn name(&self) -> &'static str {
        "material:PMB"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.init_resource::<PmbBodies>();
        crate::rows::follow(&mut builder.world, "material:PMB", |world, change| {
            for b in world.resource_mut::<PmbBodies>().0.iter_mut() {
                b.points = change.points.range(b.points.clone());
            }
        });
        builder.schedule.add_systems(pmb_force.in_set(ForcePhase::Internal));
        builder.schedule.add_systems(export_pmb.in_set(OutputPhase::Export).run_if(output_due));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_segment_sum_is_the_portable_one_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        let mut seed = 99u64;
        let mut random = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        // Every segment length up to a full one, so partial four-lane groups are covered.
        for n in 1..=SEGMENT {
            let mut seg = Segment::new();
            seg.n = n;
            for k in 0..n {
                let y = DVec3::new(random() - 0.5, random() - 0.5, random() - 0.5) * 1e-3;
                seg.j[k] = k as u32;
                seg.w[k] = 0.5 + random();
                seg.volume[k] = 1e-10 * (1.0 + random());
                seg.length2[k] = y.length_squared() * (0.98 + 0.04 * random());
                // One coincident pair: no direction, no pull.
                seg.y[k] = if k == 7 { DVec3::ZERO } else { y };
                seg.current2[k] = seg.y[k].length_squared();
            }
            seg.pad();
            let start = DVec3::new(1e-3, -2e-3, 3e-3);
            let portable = pmb_bonds(&seg, 0..n, start);
            // SAFETY: the CPU has AVX2 (checked above).
            let avx2 = unsafe { segment_avx2(&seg, start) };
            assert_eq!(portable.to_array().map(f64::to_bits), avx2.to_array().map(f64::to_bits), "n = {n}");
            assert!(portable.is_finite() && portable != start);
        }
    }
}
