//! perimpact: Lagrangian simulation of ballistic impact with state-based peridynamics
//! (constitutive correspondence) on an entity-component engine.
//!
//! A scene (RON) names materials and bodies; `build` discretises it into particles and bonds
//! (entities, with their hot data in dense tables) and assembles a step schedule from only
//! the plugins the scene needs; `Simulation::run` steps it to the end time.

pub mod atomic;
pub mod bond_sums;
pub mod build;
pub mod cadence;
pub mod checkpoint;
pub mod contact;
pub mod correspondence;
pub mod damage;
pub mod energy;
pub mod extension;
pub mod family;
pub mod fe;
pub mod geometry;
pub mod guard;
pub mod integrate;
pub mod lifecycle;
pub mod mass_scaling;
pub mod material;
pub mod math;
pub mod output;
pub mod points;
pub mod profile;
pub mod projectile;
pub mod render;
pub mod ron_text;
pub mod rows;
pub mod runner;
pub mod scene;
pub mod sim;
pub mod stabilisation;
pub mod stage;
pub mod sweep;
pub mod topology;
pub mod viscosity;
pub mod wall;

pub use build::{RunOptions, build};
pub use sim::Simulation;
