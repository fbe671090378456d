//! Pure geometry for programmable auxetics: mesh input, conformal flattening, linkage design, simulation and fabrication output.
//!
//! No async, no network, no database: every stage is a plain function with a typed result.
//! The folders are the pipeline, in order: `input` (read and validate a mesh), `analysis`
//! (orientation, repair, flattening, the scale verdict), `linkage` (lattice, lift, Kagome
//! linkage, deployed and rest states), `simulation` (the deployment check) and `export`
//! (artifacts), with `pipeline` running them as one function. `mesh` and `projective` are
//! the shared machinery underneath; `params`, `progress`, `targets` and `error` are read by
//! every stage; `corpus` holds the generated test surfaces; `report` the typed `analysis.json` and
//! `report.json`.

pub mod analysis;
pub mod corpus;
pub mod error;
pub mod export;
#[cfg(any(test, feature = "fixtures"))]
pub mod fixtures;
pub mod input;
pub mod linkage;
pub mod mesh;
pub mod params;
pub mod pipeline;
pub mod progress;
pub mod projective;
pub mod report;
pub mod simulation;
pub mod targets;

pub use params::DesignParams;
pub use pipeline::{
    Analysis, Artifact, Design, DesignError, InputSummary, Source, analyze, check_input,
    check_source, design, design_source,
};
pub use progress::{Cancelled, Monitor, Progress, Stage, Stop};
