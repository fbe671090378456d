//! Pure geometry for programmable auxetics: mesh input, conformal flattening, linkage design, simulation and fabrication output.
//!
//! No async, no network, no database: every stage is a plain function with a typed result.

pub mod closest_point;
pub mod design;
pub mod kagome;
pub mod lattice;
pub mod lift;
pub mod linkage;
pub mod linkage_design;
pub mod linkage_quality;
pub mod mesh;
pub mod optimize_3d;
pub mod params;
pub mod progress;
pub mod projective;
pub mod rest_2d;
pub mod surfaces;
pub mod topology;
