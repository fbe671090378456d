//! Helpers shared by the solver's integration tests: mesh file encoders, flat maps of the analytic surfaces, the glTF validator, the cut pattern as the pipeline writes it, the SVG reader.

pub mod encoders;
pub mod flat_maps;
pub mod gltf_validator;
pub mod pattern;
pub mod svg;
