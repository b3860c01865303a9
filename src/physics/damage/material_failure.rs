//! Failure as the material defines it: the material publishes a failure state in [0, 1]
//! (`quantity::FAILURE_STATE`: a ceramic's comminution, say) and the point fails when it
//! reaches the law's threshold. The law knows nothing of the model; what the failed point
//! still carries is the material's own choice (`Constitutive::failed_stress`).

use super::{ParticleFailure, PendingDamage};
use crate::material_points::quantity::FAILURE_STATE;
use crate::material_points::{PointQuantities, request_quantity};
use crate::stage::{DamagePhase, SimBuilder};
use bevy_ecs::prelude::*;
use std::ops::Range;

/// The material rows of every body with the law, with its threshold, and the column read.
#[derive(Resource, Debug, Clone)]
struct MaterialFailureBodies {
    bodies: Vec<(Range<usize>, f64)>,
    column: usize,
}

/// The law for `bodies` (material rows, threshold): installed with them, or joined by them
/// where another body has it already.
pub(super) fn add(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, f64)>) {
    if let Some(mut law) = builder.world.get_resource_mut::<MaterialFailureBodies>() {
        law.bodies.extend(bodies);
        return;
    }
    install(builder, bodies);
}

fn install(builder: &mut SimBuilder, bodies: Vec<(Range<usize>, f64)>) {
    let column = request_quantity(&mut builder.world, FAILURE_STATE);
    builder.world.insert_resource(MaterialFailureBodies { bodies, column });
    crate::rows::follow(&mut builder.world, "material_failure", |world, change| {
        for (range, _) in world.resource_mut::<MaterialFailureBodies>().bodies.iter_mut() {
            *range = change.material.range(range.clone());
        }
    });
    builder.schedule.add_systems(fail_where_the_material_says.in_set(DamagePhase::Decide));
}

fn fail_where_the_material_says(
    law: Res<MaterialFailureBodies>,
    quantities: Res<PointQuantities>,
    failure: Res<ParticleFailure>,
    mut pending: ResMut<PendingDamage>,
) {
    let state = quantities.column(law.column);
    for (range, threshold) in &law.bodies {
        let failing = range.clone().filter(|&i| !failure.failed[i] && state[i] >= *threshold);
        pending.failing.extend(failing.map(|i| i as u32));
    }
}
