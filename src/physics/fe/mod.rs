//! Explicit finite elements (thesis ch. 2.3, issue 6): element kernels, meshes, and the FE
//! bodies and stages that put them in the same world and schedule as the particles.

pub mod body;
pub mod conversion;
pub mod element;
pub mod gmsh;
pub mod mesh;
pub mod mesh_tie;
pub mod systems;

pub use body::{AssembledMesh, FeBodies, FeBody, assemble};
pub use element::TetKind;
pub use systems::{ElementFailure, FiniteElementErosionPlugin, FiniteElementPlugin, KeptFailedElements};
