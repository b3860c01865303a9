//! Point fields for output and probes: the standard ones derived from the kinematic and
//! stress tables, and the ones materials export into `FieldTable`.

use crate::correspondence::{Deformation, StressTable};
use crate::math::{cauchy, pressure, von_mises};
use crate::points::Points;
use bevy_ecs::prelude::*;
use std::collections::BTreeMap;

/// Scalar fields every body has.
pub const STANDARD_FIELDS: [&str; 5] = ["von_mises", "pressure", "speed", "displacement_magnitude", "volume_ratio"];

/// Per-point scalar fields exported by materials (zero where a body's law lacks the field).
#[derive(Resource, Debug, Default, Clone)]
pub struct FieldTable {
    pub len: usize,
    pub columns: BTreeMap<String, Vec<f64>>,
}

impl FieldTable {
    pub fn declare(&mut self, name: &str) {
        let len = self.len;
        self.columns.entry(name.to_string()).or_insert_with(|| vec![0.0; len]);
    }

    pub fn column_mut(&mut self, name: &str) -> &mut Vec<f64> {
        let len = self.len;
        let column = self.columns.entry(name.to_string()).or_default();
        column.resize(len, 0.0);
        column
    }

    pub fn set_len(&mut self, len: usize) {
        self.len = len;
        for column in self.columns.values_mut() {
            column.resize(len, 0.0);
        }
    }
}

/// Read access to every point field.
pub struct FieldView<'a> {
    pub points: &'a Points,
    pub deformation: Option<&'a Deformation>,
    pub stress: Option<&'a StressTable>,
    pub fields: Option<&'a FieldTable>,
}

impl FieldView<'_> {
    pub fn from_world(world: &World) -> FieldView<'_> {
        FieldView {
            points: world.resource::<Points>(),
            deformation: world.get_resource::<Deformation>(),
            stress: world.get_resource::<StressTable>(),
            fields: world.get_resource::<FieldTable>(),
        }
    }

    fn cauchy(&self, i: usize) -> Option<glam::DMat3> {
        let (d, s) = (self.deformation?, self.stress?);
        (i < d.f.len() && i < s.p.len()).then(|| cauchy(&s.p[i], &d.f[i]))
    }

    /// Value of field `name` at point `i`, or None if there is no such field.
    pub fn scalar(&self, name: &str, i: usize) -> Option<f64> {
        match name {
            "von_mises" => Some(self.cauchy(i).map_or(0.0, |s| von_mises(&s))),
            "pressure" => Some(self.cauchy(i).map_or(0.0, |s| pressure(&s))),
            "speed" => Some(self.points.velocity[i].length()),
            "displacement_magnitude" => Some((self.points.position[i] - self.points.reference[i].x).length()),
            // J = det F: current over reference volume.
            "volume_ratio" => Some(self.deformation.and_then(|d| d.f.get(i)).map_or(1.0, |f| f.determinant())),
            other => self.fields?.columns.get(other).map(|c| c[i]),
        }
    }
}
