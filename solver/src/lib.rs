//! Pure geometry for programmable auxetics: mesh input, conformal flattening, linkage design, simulation and fabrication output.
//!
//! No async, no network, no database: every stage is a plain function with a typed result.

pub mod design;
pub mod export;
pub mod kagome_fixture;
pub mod linkage;
pub mod mesh;
pub mod params;
pub mod progress;
pub mod surfaces;
pub mod topology;
