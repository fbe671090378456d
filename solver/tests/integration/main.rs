//! The solver's integration tests, one module per area, linked as one binary (linking is what costs on two cores).

mod closed;
mod common;
mod cones;
mod corpus;
mod design;
mod export;
mod laser;
mod linkage;
mod meshes;
mod never_panics;
mod refine;
mod simulation;
mod tube;
