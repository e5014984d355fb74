//! Scene building: clump templates, the particle factory and the rigs.

pub mod factory;
pub mod meter;
pub mod quick;
pub mod rig;
pub mod stl;
pub mod template;
