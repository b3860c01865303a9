//! Physics plugins: correspondence, materials, damage, finite elements, contact, rigid
//! projectiles, walls, viscosity, zero-energy control and mass scaling. Each adds its own
//! systems and tables; the engine runs whichever a scene asks for. `lifecycle` marks the
//! entities with what the damage and erosion systems did.

pub mod bond_pass;
pub mod contact;
pub mod correspondence;
pub mod damage;
pub mod fe;
pub mod lifecycle;
pub mod mass_scaling;
pub mod material;
pub mod prescribed_motion;
pub mod projectile;
pub mod reference_update;
pub mod stabilisation;
pub mod verlet;
pub mod viscosity;
pub mod wall;
