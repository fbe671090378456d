//! Helpers shared by the solver's integration tests: mesh file encoders, flat maps of the analytic surfaces, the glTF validator, the cut pattern as the pipeline writes it, the SVG reader, artifacts by name.

pub mod encoders;
pub mod flat_maps;
pub mod gltf_validator;
pub mod pattern;
pub mod svg;

/// Asserts that a design wrote every artifact DESIGN.md names (`names`: what it wrote).
pub fn assert_every_artifact(names: &[&str]) {
    for name in solver::pipeline::DESIGN_ARTIFACTS {
        assert!(names.contains(&name), "{name} not in {names:?}");
    }
}

/// Asserts that two runs of one design wrote the same bytes in every artifact but the timed one.
pub fn assert_same_artifacts(a: &[solver::pipeline::Artifact], b: &[solver::pipeline::Artifact]) {
    assert_eq!(
        a.iter().map(|x| x.name).collect::<Vec<_>>(),
        b.iter().map(|x| x.name).collect::<Vec<_>>()
    );
    for x in a
        .iter()
        .filter(|x| x.name != solver::pipeline::TIMED_ARTIFACT)
    {
        assert!(
            x.bytes == artifact(b, x.name),
            "{} differs between two runs",
            x.name
        );
    }
}

/// The bytes of the artifact called `name`.
pub fn artifact<'a>(artifacts: &'a [solver::pipeline::Artifact], name: &str) -> &'a [u8] {
    &artifacts
        .iter()
        .find(|a| a.name == name)
        .unwrap_or_else(|| panic!("{name} missing"))
        .bytes
}

/// The JSON artifact called `name`, parsed.
pub fn json_artifact(artifacts: &[solver::pipeline::Artifact], name: &str) -> serde_json::Value {
    serde_json::from_slice(artifact(artifacts, name))
        .unwrap_or_else(|e| panic!("{name} is not JSON: {e}"))
}

/// The `warnings` of a parsed `report.json`.
pub fn warnings_of(report: &serde_json::Value) -> Vec<String> {
    report["warnings"]
        .as_array()
        .expect("warnings is an array")
        .iter()
        .map(|w| w.as_str().expect("a warning is a string").to_string())
        .collect()
}
