//! Ordinary state-based peridynamics: the linear peridynamic solid (LPS) of Silling, Epton,
//! Weckner, Xu & Askari (2007), "Peridynamic states and constitutive modeling", J. Elasticity
//! 88, section 15, in the form Peridigm's elastic model implements
//! (src/materials/elastic.cxx, computeInternalForceLinearElastic; weighted volume and
//! dilatation in material_utilities.cxx), which is the form followed here:
//!
//! - weighted volume m_i = sum_j w |xi|^2 V_j, from the reference bonds, once (Peridigm keeps
//!   it too when bonds break);
//! - extension e = |Y| - |xi|, dilatation theta_i = 3/m_i sum_j w |xi| e V_j over intact
//!   bonds (a broken bond, weight 0, drops out of theta);
//! - scalar force state t_ij = w [ (3 K theta_i / m_i) |xi| + (15 G / m_i) e^d ],
//!   e^d = e - theta_i |xi| / 3; Peridigm writes it w [(3K/m - alpha/3) theta |xi| + alpha e]
//!   with alpha = 15 G / m, which is the same;
//! - force in gather form f_i = V_i sum_j (t_ij + t_ji) M_ij V_j, M = Y/|Y|: a first pass
//!   forms theta for every row, the second sums each row, so each particle writes only its
//!   own force and f_ij = -f_ji to round-off.
//!
//! Stored energy. The paper's W_i = K theta^2 / 2 + (15 G / 2 m) sum_j w e^d e^d V_j is,
//! expanded with sum_j w |xi| e V_j = m theta / 3, the same as
//! W_i = (K - 5G/3) theta^2 / 2 + (15 G / 2 m) sum_j w e^2 V_j, whose derivative in e_ij is
//! exactly t_ij V_j. The second form is what is reported: identical while the family is
//! intact, and still the exact potential of the force above once bonds are broken with m kept
//! at its reference value (the paper's form then differs from it by
//! (5 G theta^2 / 6)(1 - m_intact / m)), so the energy breakdown closes in either case.
//!
//! Stable step. With a = max(9K, 15G) / (2 m), Cauchy-Schwarz on theta gives
//! W_i <= a_i sum_j w e^2 V_j: the LPS energy is bounded by a pairwise spring network of bond
//! stiffness 2 w (a_i + a_j) V_i V_j, whose Gershgorin bound (as Silling & Askari's for PMB)
//! gives dt_i = sqrt(rho / sum_j w (a_i + a_j) V_j). For nu = 1/4 (9K = 15G) the LPS energy is
//! that network and the bound is PMB's. Its smallest value over the body's rows becomes the
//! speed spacing / dt for the step control.

use super::{BondMaterial, MaterialError, check_density};
use crate::bond_pass::{BondSum, Bonds, Segment};
use crate::cadence::{FieldTable, output_due};
use crate::correspondence::FamilyTable;
use crate::damage::CriticalStretchBodies;
use crate::damage::fused::sum_and_judge;
use crate::energy::EnergyLedger;
use crate::family::Families;
use crate::integrate::WaveSpeeds;
use crate::math::{ROW_MIN_LEN, chunked_sum};
use crate::points::{Bodies, Points};
use crate::row_share::RowShare;
use crate::stage::{EnginePlugin, ForcePhase, OutputPhase, SimBuilder};
use bevy_ecs::prelude::*;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// Parameters of an LPS material (scene name `LPS`): bulk and shear moduli, or Young's
/// modulus and Poisson's ratio.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename = "LPS", deny_unknown_fields)]
pub struct Lps {
    /// kg/m^3
    pub density: f64,
    /// Pa
    #[serde(default)]
    pub bulk_modulus: Option<f64>,
    /// Pa
    #[serde(default)]
    pub shear_modulus: Option<f64>,
    /// Pa
    #[serde(default)]
    pub youngs_modulus: Option<f64>,
    #[serde(default)]
    pub poisson_ratio: Option<f64>,
}

impl Lps {
    /// (K, G) in Pa.
    pub fn moduli(&self) -> (f64, f64) {
        match (self.bulk_modulus, self.shear_modulus, self.youngs_modulus, self.poisson_ratio) {
            (Some(k), Some(g), _, _) => (k, g),
            (_, _, Some(e), Some(nu)) => (e / (3.0 * (1.0 - 2.0 * nu)), e / (2.0 * (1.0 + nu))),
            _ => (f64::NAN, f64::NAN),
        }
    }
}

fn positive(field: &str, value: f64) -> Result<(), MaterialError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(MaterialError::field(field, format!("must be positive (Pa), got {value}")))
    }
}

impl BondMaterial for Lps {
    const NAME: &'static str = "LPS";

    fn validate(&self) -> Result<(), MaterialError> {
        check_density(self.density)?;
        let moduli = self.bulk_modulus.is_some() || self.shear_modulus.is_some();
        let engineering = self.youngs_modulus.is_some() || self.poisson_ratio.is_some();
        if moduli && engineering {
            let field = if self.youngs_modulus.is_some() { "youngs_modulus" } else { "poisson_ratio" };
            return Err(MaterialError::field(
                field,
                "give bulk_modulus and shear_modulus, or youngs_modulus and poisson_ratio, not a mix",
            ));
        }
        match (self.bulk_modulus, self.shear_modulus, self.youngs_modulus, self.poisson_ratio) {
            (Some(k), Some(g), None, None) => {
                positive("bulk_modulus", k)?;
                positive("shear_modulus", g)
            }
            (Some(_), None, ..) => Err(MaterialError::field("shear_modulus", "is required with bulk_modulus (Pa)")),
            (None, Some(_), ..) => Err(MaterialError::field("bulk_modulus", "is required with shear_modulus (Pa)")),
            (None, None, Some(e), Some(nu)) => {
                positive("youngs_modulus", e)?;
                if nu > -1.0 && nu < 0.5 {
                    Ok(())
                } else {
                    Err(MaterialError::field("poisson_ratio", format!("must lie in (-1, 0.5), got {nu}")))
                }
            }
            (None, None, Some(_), None) => {
                Err(MaterialError::field("poisson_ratio", "is required with youngs_modulus"))
            }
            (None, None, None, Some(_)) => {
                Err(MaterialError::field("youngs_modulus", "is required with poisson_ratio (Pa)"))
            }
            _ => Err(MaterialError::field(
                "bulk_modulus",
                "give bulk_modulus and shear_modulus (Pa), or youngs_modulus (Pa) and poisson_ratio",
            )),
        }
    }

    fn density(&self) -> f64 {
        self.density
    }

    fn wave_speed(&self) -> f64 {
        let (k, g) = self.moduli();
        ((k + 4.0 * g / 3.0) / self.density).sqrt()
    }

    fn field_names(&self) -> &'static [&'static str] {
        &["dilatation", "strain_energy_density"]
    }

    fn install(&self, builder: &mut SimBuilder, body: usize, points: Range<usize>) {
        builder.add_plugin(LpsPlugin);
        for name in self.field_names() {
            builder.world.resource_mut::<FieldTable>().declare(name);
        }
        let (bulk, shear) = self.moduli();
        let world = &builder.world;
        let spacing = world.resource::<Bodies>().0[body].spacing;
        let fam = &world.resource::<FamilyTable>().0;
        let pts = world.resource::<Points>();
        let weighted_volume: Vec<f64> = points
            .clone()
            .into_par_iter()
            .map(|i| {
                let x_i = pts.reference[i].x;
                fam.row(i)
                    .map(|b| {
                        let r = pts.reference[fam.neighbours[b] as usize];
                        fam.weight[b] as f64 * r.volume * (r.x - x_i).length_squared()
                    })
                    .sum::<f64>()
            })
            .collect();
        let first = points.start;
        let bound = |i: usize| (9.0 * bulk).max(15.0 * shear) / (2.0 * weighted_volume[i - first]);
        let stiffest = points
            .clone()
            .into_par_iter()
            .map(|i| {
                fam.row(i)
                    .map(|b| {
                        let j = fam.neighbours[b] as usize;
                        fam.weight[b] as f64 * pts.reference[j].volume * (bound(i) + bound(j))
                    })
                    .sum::<f64>()
            })
            .reduce(|| 0.0, f64::max);
        let stable_dt = (self.density / stiffest).sqrt();
        let n = points.len();
        let lps = LpsBody {
            body,
            points,
            bulk,
            shear,
            coefficients: weighted_volume.iter().map(|m| [15.0 * shear / m, 0.0]).collect(),
            weighted_volume,
            dilatation: vec![0.0; n],
            wave_speed: spacing / stable_dt,
        };
        builder.world.resource_mut::<LpsBodies>().0.push(lps);
    }
}

/// One LPS body: its rows, moduli, reference weighted volumes and the per-step dilatation.
#[derive(Debug, Clone)]
pub struct LpsBody {
    pub body: usize,
    pub points: Range<usize>,
    pub bulk: f64,
    pub shear: f64,
    /// m_i of every row of the body (reference bonds).
    pub weighted_volume: Vec<f64>,
    /// theta_i of every row, from the current positions (formed in the force stage).
    pub dilatation: Vec<f64>,
    /// Per row [alpha, beta] = [15 G / m, (3K - 5G) theta / m], so that
    /// t_ij = w (beta_i |xi| + alpha_i e): one read per neighbour in the force pass.
    pub coefficients: Vec<[f64; 2]>,
    /// spacing / stable step (m/s), for the step control.
    pub wave_speed: f64,
}

#[derive(Resource, Debug, Clone, Default)]
pub struct LpsBodies(pub Vec<LpsBody>);

/// theta_i = 3/m_i sum_j w |xi| (|Y| - |xi|) V_j.
pub fn dilatation(fam: &Families, points: &Points, weighted_volume: f64, i: usize) -> f64 {
    let (x_i, y_i) = (points.reference[i].x, points.position[i]);
    let (s, e) = (fam.offsets[i] as usize, fam.offsets[i + 1] as usize);
    let mut sum = 0.0;
    for (&j, &w) in fam.neighbours[s..e].iter().zip(&fam.weight[s..e]) {
        let r = points.reference[j as usize];
        let (length2, current2) = ((r.x - x_i).length_squared(), (points.position[j as usize] - y_i).length_squared());
        sum += dilatation_term(w as f64, r.volume, length2, current2);
    }
    3.0 * sum / weighted_volume
}

/// One bond's part of sum_j w |xi| (|Y| - |xi|) V_j, from the squared lengths.
#[inline(always)]
fn dilatation_term(w: f64, volume: f64, length2: f64, current2: f64) -> f64 {
    let (l0, l) = (length2.sqrt(), current2.sqrt());
    w * volume * l0 * (l - l0)
}

/// The dilatation as a bond sum, so that a bond-breaking law is judged in the same walk
/// (`bond_pass`); it adds what `dilatation` adds, in the same order.
struct LpsDilatation<'a> {
    first: usize,
    weighted_volume: &'a [f64],
}

impl BondSum for LpsDilatation<'_> {
    type Acc = f64;
    type Out = f64;

    fn start(&self, _: usize) -> f64 {
        0.0
    }

    fn bond(&self, sum: &mut f64, seg: &Segment, k: usize) {
        *sum += dilatation_term(seg.w[k], seg.volume[k], seg.length2[k], seg.current2[k]);
    }

    /// The default loop, with the sum in a local: through `sum` the compiler keeps it in memory,
    /// a store and a load on every bond's chain.
    fn segment(&self, sum: &mut f64, seg: &Segment) {
        let mut total = *sum;
        for k in 0..seg.n {
            total += dilatation_term(seg.w[k], seg.volume[k], seg.length2[k], seg.current2[k]);
        }
        *sum = total;
    }

    fn finish(&self, sum: f64, i: usize, theta: &mut f64) {
        *theta = 3.0 * sum / self.weighted_volume[i - self.first];
    }
}

fn lps_force(
    families: Res<FamilyTable>,
    mut bodies: ResMut<LpsBodies>,
    mut points: ResMut<Points>,
    mut speeds: ResMut<WaveSpeeds>,
    mut stretch: Option<ResMut<CriticalStretchBodies>>,
    share: Option<Res<RowShare>>,
) {
    let fam = &families.0;
    let share = share.as_deref();
    for lb in bodies.0.iter_mut() {
        let first = lb.points.start;
        let (m, three_k_minus_five_g) = (&lb.weighted_volume, 3.0 * lb.bulk - 5.0 * lb.shear);
        // The first walk (the dilatation) judges the bonds of a breaking body as well.
        let sum = LpsDilatation { first, weighted_volume: m };
        let (reference, position) = (&points.reference, &points.position);
        let rows = lb.points.clone();
        sum_and_judge(
            &sum,
            stretch.as_deref_mut(),
            Bonds { fam, reference, position },
            rows,
            &mut lb.dilatation,
            share,
        );
        lb.coefficients
            .par_iter_mut()
            .zip(&lb.dilatation)
            .enumerate()
            .with_min_len(ROW_MIN_LEN)
            .for_each(|(row, (coefficients, theta))| coefficients[1] = three_k_minus_five_g * theta / m[row]);
        let (offsets, neighbours, weights) = (&fam.offsets, &fam.neighbours, &fam.weight);
        let Points { reference, position, force, .. } = &mut *points;
        let (reference, position, coefficients) = (&*reference, &*position, &lb.coefficients);
        // Shared between processes, each forms its part of the rows and gathers the others'.
        let part = share.map_or(lb.points.clone(), |s| s.part(&lb.points, offsets));
        force[part.clone()].par_iter_mut().enumerate().with_min_len(ROW_MIN_LEN).for_each(|(k, force)| {
            let i = part.start + k;
            let row = i - first;
            let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
            let (x_i, y_i) = (reference[i].x, position[i]);
            let [alpha_i, beta_i] = coefficients[row];
            let mut sum = DVec3::ZERO;
            for (&j, &w) in neighbours[s..e].iter().zip(&weights[s..e]) {
                // A broken bond would add a signed zero to a sum that cannot be -0: skipping it
                // changes no bit.
                if w == 0.0 {
                    continue;
                }
                let j = j as usize;
                let r = reference[j];
                let y = position[j] - y_i;
                let (l0, l) = ((r.x - x_i).length(), y.length());
                // Bonds never cross bodies: j is a row of this body.
                let [alpha_j, beta_j] = coefficients[j - first];
                let t = (beta_i + beta_j) * l0 + (alpha_i + alpha_j) * (l - l0);
                // Coincident particles have no bond direction; the pair then pulls nothing.
                if l > 0.0 {
                    sum += y * (w as f64 * r.volume * t / l);
                }
            }
            *force += sum * reference[i].volume;
        });
        if let Some(share) = share {
            share.gather(force, &lb.points, offsets);
        }
        speeds.0[lb.body] = lb.wave_speed;
    }
}

/// Stored energy per reference volume of row i with dilatation theta:
/// W = (K - 5G/3) theta^2 / 2 + (15 G / 2 m) sum_j w e^2 V_j (see the module notes).
pub fn energy_density(fam: &Families, points: &Points, lb: &LpsBody, i: usize, theta: f64) -> f64 {
    let (x_i, y_i) = (points.reference[i].x, points.position[i]);
    let sum: f64 = fam
        .row(i)
        .map(|b| {
            let j = fam.neighbours[b] as usize;
            let r = points.reference[j];
            let l0 = (r.x - x_i).length();
            let e = (points.position[j] - y_i).length() - l0;
            fam.weight[b] as f64 * r.volume * e * e
        })
        .sum();
    let m = lb.weighted_volume[i - lb.points.start];
    0.5 * (lb.bulk - 5.0 * lb.shear / 3.0) * theta * theta + 7.5 * lb.shear / m * sum
}

/// Stored energy of every LPS body at the current positions (J); None if the scene has none.
pub fn stored_energy(world: &World) -> Option<f64> {
    let bodies = world.get_resource::<LpsBodies>()?;
    let fam = &world.resource::<FamilyTable>().0;
    let points = world.resource::<Points>();
    Some(
        bodies
            .0
            .iter()
            .map(|lb| {
                chunked_sum(lb.points.len(), |k| {
                    let i = lb.points.start + k;
                    let theta = dilatation(fam, points, lb.weighted_volume[k], i);
                    energy_density(fam, points, lb, i, theta) * points.reference[i].volume
                })
            })
            .sum(),
    )
}

fn export_lps(
    families: Res<FamilyTable>,
    bodies: Res<LpsBodies>,
    points: Res<Points>,
    mut fields: ResMut<FieldTable>,
    mut ledger: ResMut<EnergyLedger>,
) {
    let fam = &families.0;
    let mut stored = 0.0;
    for lb in &bodies.0 {
        let rows = lb.points.clone();
        // Formed again rather than taken from the force stage: contact may have moved points
        // since, and the energy must be that of the positions the step ends on.
        let theta = &mut fields.column_mut("dilatation")[rows.clone()];
        theta
            .par_iter_mut()
            .enumerate()
            .for_each(|(k, t)| *t = dilatation(fam, &points, lb.weighted_volume[k], rows.start + k));
        let theta = theta.to_vec();
        let column = &mut fields.column_mut("strain_energy_density")[rows.clone()];
        column
            .par_iter_mut()
            .enumerate()
            .for_each(|(k, w)| *w = energy_density(fam, &points, lb, rows.start + k, theta[k]));
        let column = &*column;
        stored += chunked_sum(column.len(), |k| column[k] * points.reference[rows.start + k].volume);
    }
    ledger.set_contribution("elastic", Lps::NAME, stored);
}

/// The LPS force and its energy report; added when a body is made of LPS.
pub struct LpsPlugin;

impl EnginePlugin for LpsPlugin {
    fn name(&self) -> &'static str {
        "material:LPS"
    }

    fn build(&self, builder: &mut SimBuilder) {
        builder.world.init_resource::<LpsBodies>();
        crate::rows::follow(&mut builder.world, "material:LPS", |world, change| {
            for b in world.resource_mut::<LpsBodies>().0.iter_mut() {
                let rows = b.points.clone();
                change.points.body_table(rows.clone(), &mut b.weighted_volume, 0.0);
                change.points.body_table(rows.clone(), &mut b.dilatation, 0.0);
                change.points.body_table(rows.clone(), &mut b.coefficients, Default::default());
                b.points = change.points.range(rows);
            }
        });
        builder.schedule.add_systems(lps_force.in_set(ForcePhase::Internal));
        builder.schedule.add_systems(export_lps.in_set(OutputPhase::Export).run_if(output_due));
    }
}
