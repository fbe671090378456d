//! Pure geometry for programmable auxetics: mesh input, conformal flattening, linkage design, simulation and fabrication output.
//!
//! No async, no network, no database: every stage is a plain function with a typed result.

pub mod analyze;
pub mod closest_point;
pub mod design;
pub mod export;
pub mod feasibility;
pub mod flatten;
pub mod io;
pub mod kagome;
pub mod kagome_fixture;
pub mod lattice;
pub mod lift;
pub mod linkage;
pub mod linkage_design;
pub mod linkage_quality;
pub mod mesh;
pub mod operators;
pub mod optimize_3d;
pub mod orientation;
pub mod params;
pub mod progress;
pub mod projective;
pub mod repair;
pub mod rest_2d;
pub mod simulate;
pub mod surfaces;
pub mod topology;
pub mod validate;
