//! Measurements of a pile: the angle of repose from a picture, by the paper's pipeline
//! (section 2.3 of ../shared/seeds/000_270b0b7dd631360a.txt), for simulations (rendered
//! silhouettes) and photographs alike.

pub mod bed;
pub mod cone;
pub mod repose;
pub mod silhouette;
