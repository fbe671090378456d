//! `report.json` and `analysis.json` of real runs validate against the schemas the OpenAPI document publishes for them.

use serde_json::{Value, json};
use solver::corpus;
use solver::input::formats::obj_bytes;
use solver::params::DesignParams;
use solver::pipeline::Source;
use solver::progress::Monitor;

/// The published schema `name` as a JSON Schema: a reference into the document's components,
/// with the components beside it so every reference resolves.
fn published_schema(name: &str) -> Value {
    let document = serde_json::to_value(server::http::openapi::document()).unwrap();
    assert!(
        document["components"]["schemas"][name].is_object(),
        "the document publishes no {name}"
    );
    json!({
        "$ref": format!("#/components/schemas/{name}"),
        "components": document["components"],
    })
}

/// Every way `instance` breaks `schema`, as text.
fn violations(schema: &Value, instance: &Value) -> Vec<String> {
    let validator = jsonschema::validator_for(schema).expect("the published schema compiles");
    validator
        .iter_errors(instance)
        .map(|e| e.to_string())
        .collect()
}

fn artifact_json(artifacts: &[solver::pipeline::Artifact], name: &str) -> Value {
    let artifact = artifacts
        .iter()
        .find(|a| a.name == name)
        .unwrap_or_else(|| panic!("{name} missing"));
    serde_json::from_slice(&artifact.bytes).unwrap()
}

fn dome_obj() -> Vec<u8> {
    let dome = corpus::paraboloid_dome(60.0, 18.0, 14);
    obj_bytes(&dome.positions, &dome.faces)
}

#[test]
fn a_designs_report_validates_against_the_published_schema() {
    let params = DesignParams {
        triangles_target: 300,
        ..DesignParams::default()
    };
    let design =
        solver::pipeline::design(&dome_obj(), Some("dome.obj"), &params, &Monitor::silent())
            .unwrap();
    let schema = published_schema("DesignReport");
    let report = artifact_json(&design.artifacts, "report.json");
    assert_eq!(report["simulation"]["run"], true);
    let broken = violations(&schema, &report);
    assert!(broken.is_empty(), "{broken:#?}");
    // The schema constrains what it names: a report missing a section, or with a stop reason
    // the enum does not list, is refused.
    let mut without_quality = report.clone();
    without_quality.as_object_mut().unwrap().remove("quality");
    assert!(!violations(&schema, &without_quality).is_empty());
    let mut unknown_stop = report.clone();
    unknown_stop["simulation"]["stopped"] = json!("tired");
    assert!(!violations(&schema, &unknown_stop).is_empty());
}

#[test]
fn a_report_with_cones_validates_against_the_published_schema() {
    // A hemisphere with a 300 degree cone at its pole: the cone and seam sections filled.
    let mesh = corpus::sphere_cap(40.0, std::f64::consts::FRAC_PI_2, 16);
    let params = DesignParams {
        triangles_target: 300,
        cones: vec![solver::params::ConeSpec {
            position_mm: [0.0, 0.0, 40.0],
            angle_deg: 300.0,
        }],
        ..DesignParams::default()
    };
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let design =
        solver::pipeline::design(&bytes, Some("hemisphere.obj"), &params, &Monitor::silent())
            .unwrap();
    let report = artifact_json(&design.artifacts, "report.json");
    assert!(
        report["cones"]["cones"][0]["vertex"].is_u64(),
        "{}",
        report["cones"]
    );
    assert_eq!(report["cone_lattice"]["cone_degrees"], json!([5]));
    let broken = violations(&published_schema("DesignReport"), &report);
    assert!(broken.is_empty(), "{broken:#?}");
    let analysis =
        solver::pipeline::analyze(&bytes, Some("hemisphere.obj"), &params, &Monitor::silent())
            .unwrap();
    let analysis_json = artifact_json(&analysis.artifacts, "analysis.json");
    let broken = violations(&published_schema("AnalysisReport"), &analysis_json);
    assert!(broken.is_empty(), "{broken:#?}");
}

/// A 3 mm by 18 mm coronary stent, gently curved and tapering from 3.0 to 2.7 mm.
const STENT: &str = r#"{"centreline_mm": [[0, 0, 0], [0.5, 0, 6], [1.5, 0, 12], [3, 0, 17.5]],
    "radius_mm": [1.5, 1.45, 1.4, 1.35], "ends": "straight"}"#;

#[test]
fn a_tubes_report_validates_against_the_published_schema() {
    // The check is skipped: a run's section is validated on the disk design, and this keeps
    // the skipped variant and its reason enum validated too.
    let mut params = DesignParams {
        triangles_target: 4000,
        ..DesignParams::default()
    };
    params.solver.iterations_max_simulation = 0;
    let design = solver::pipeline::design_source(
        Source::Tube(STENT.as_bytes()),
        &params,
        &Monitor::silent(),
    )
    .unwrap();
    let schema = published_schema("DesignReport");
    let report = artifact_json(&design.artifacts, "report.json");
    assert_eq!(report, serde_json::to_value(&design.report).unwrap());
    // The sections only a tube has are there, so the schema is checked on them too.
    assert_eq!(report["flattening"]["method"], "periodic_strip");
    assert_eq!(report["flattening"]["periodic"]["ends"], "straight");
    assert!(report["tube"]["centreline"].is_object());
    assert!(report["tube"]["flat_sheet"]["joint_holes"].as_u64() > Some(0));
    assert_eq!(report["simulation"]["run"], false);
    let broken = violations(&schema, &report);
    assert!(broken.is_empty(), "{broken:#?}");
    // A tube section missing a figure, or a skip reason the enum does not list, is refused.
    let mut without_period = report.clone();
    without_period["tube"]
        .as_object_mut()
        .unwrap()
        .remove("period_mm");
    assert!(!violations(&schema, &without_period).is_empty());
    let mut unknown_skip = report.clone();
    unknown_skip["simulation"]["reason"] = json!("bored");
    assert!(!violations(&schema, &unknown_skip).is_empty());
    let mut unknown_method = report;
    unknown_method["flattening"]["method"] = json!("origami");
    assert!(!violations(&schema, &unknown_method).is_empty());
}

#[test]
fn an_analysis_validates_against_the_published_schema_feasible_or_not() {
    let schema = published_schema("AnalysisReport");
    let hemisphere = corpus::sphere_cap(50.0, std::f64::consts::FRAC_PI_2, 8);
    for (mesh, feasible) in [
        (obj_bytes(&hemisphere.positions, &hemisphere.faces), false),
        (dome_obj(), true),
    ] {
        let analysis = solver::pipeline::analyze(
            &mesh,
            Some("surface.obj"),
            &DesignParams::default(),
            &Monitor::silent(),
        )
        .unwrap();
        assert_eq!(analysis.feasible, feasible);
        let report = artifact_json(&analysis.artifacts, "analysis.json");
        assert_eq!(report, serde_json::to_value(&analysis.report).unwrap());
        let broken = violations(&schema, &report);
        assert!(broken.is_empty(), "{broken:#?}");
    }
}
