//! Pure geometry for programmable auxetics: mesh input, conformal flattening, linkage design, simulation and fabrication output.
//!
//! No async, no network, no database: every stage is a plain function with a typed result.
pub mod analyze;
pub mod design;
pub mod feasibility;
pub mod flatten;
pub mod io;
pub mod linkage;
pub mod mesh;
pub mod operators;
pub mod orientation;
pub mod params;
pub mod progress;
pub mod repair;
pub mod surfaces;
pub mod topology;
pub mod validate;
