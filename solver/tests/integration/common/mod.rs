//! Helpers shared by the solver's integration tests: mesh file encoders, flat maps of the analytic surfaces, the glTF validator, the cut pattern as the pipeline writes it, the SVG reader, the artifact list.

pub mod encoders;
pub mod flat_maps;
pub mod gltf_validator;
pub mod pattern;
pub mod svg;

/// Asserts that a design wrote every artifact DESIGN.md names (`names`: what it wrote).
pub fn assert_every_artifact(names: &[&str]) {
    for name in [
        "linkage.json",
        "pattern.svg",
        "pattern.dxf",
        "deployed.glb",
        "target.obj",
        "report.json",
    ] {
        assert!(names.contains(&name), "{name} not in {names:?}");
    }
}
