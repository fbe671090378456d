//! The whole pipeline through `pipeline::design` and `pipeline::analyze` on generated surfaces and the shared meshes.

use crate::common::gltf_validator;
use crate::common::{artifact, json_artifact};

use solver::corpus;
use solver::input::formats::obj_bytes;
use solver::params::DesignParams;
use solver::pipeline::{DesignError, Source, analyze, analyze_with_fields, check_input, design};
use solver::progress::Monitor;

fn dome_obj() -> Vec<u8> {
    let dome = corpus::paraboloid_dome(60.0, 18.0, 14);
    obj_bytes(&dome.positions, &dome.faces)
}

/// A file of the shared test meshes, as bytes.
fn shared_mesh(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/data/meshes/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {path}: {e}"))
}

fn small_params() -> DesignParams {
    DesignParams {
        triangles_target: 300,
        ..DesignParams::default()
    }
}

fn report_of(d: &solver::pipeline::Design) -> serde_json::Value {
    json_artifact(&d.artifacts, "report.json")
}

#[test]
fn a_dome_gives_every_artifact_and_a_report_with_the_fixed_keys() {
    let d = design(
        &dome_obj(),
        Some("dome.obj"),
        &small_params(),
        &Monitor::silent(),
    )
    .unwrap();
    let names: Vec<&str> = d.artifacts.iter().map(|a| a.name).collect();
    crate::common::assert_every_artifact(&names);
    let report = report_of(&d);
    assert_eq!(report["feasible"], true);
    assert!(report["scale_ratio"].as_f64().unwrap() < 1.8);
    let triangles = report["triangles"].as_u64().unwrap();
    assert!(
        (270..=330).contains(&triangles),
        "{triangles} triangles for a target of 300"
    );
    for stage in [
        "repair",
        "flatten",
        "lattice",
        "optimize_3d",
        "optimize_2d",
        "simulate",
        "export",
    ] {
        assert!(
            report["timings_s"][stage].is_number(),
            "timings_s.{stage} missing"
        );
    }
    assert!(report["quality"].is_object() && report["simulation"].is_object());
    let q = &report["quality"];
    assert!(q["equilateral_error"].as_f64().unwrap() < 0.005);
    assert!(q["cocircularity_error"].as_f64().unwrap() < 0.002);
    assert!(q["surface_distance"].as_f64().unwrap() < 0.0005);
    assert!(q["rest_edge_error"].as_f64().unwrap() < 0.0005);
    assert_eq!(q["overlapping_pairs"], 0);
    assert_eq!(q["mirrored"], 0);

    let linkage: serde_json::Value =
        serde_json::from_slice(artifact(&d.artifacts, "linkage.json")).unwrap();
    assert_eq!(linkage["format"], "auxetic-linkage");
    assert_eq!(
        linkage["triangles"].as_array().unwrap().len() as u64,
        triangles
    );
    assert!(
        std::str::from_utf8(artifact(&d.artifacts, "pattern.svg"))
            .unwrap()
            .contains("<g id=\"cut\"")
    );
    let simulation = &report["simulation"];
    assert_eq!(simulation["run"], true);
    assert_eq!(simulation["load"], "inflation");
    assert_eq!(simulation["converged"], true, "{simulation}");
    assert_eq!(simulation["stability"]["stable"], true, "{simulation}");
    assert!(simulation["deviation_max"].as_f64().unwrap() <= solver::targets::DEVIATION_MAX);
    assert!(simulation["frames"].as_u64().unwrap() >= 3);
    // A proven design says so at the top, and so does its verification.
    assert_eq!(report["verified"], true);
    assert!(d.verification.verified && d.verification.warning.is_none());
    assert!(report["timings_s"]["simulate"].as_f64().unwrap() > 0.0);
    // A design whose first check holds is delivered as it is, on the analysed surface.
    let refinement = &report["refinement"];
    assert_eq!(refinement["stopped"], "not_needed", "{refinement}");
    assert_eq!(refinement["round_delivered"], 0);
    assert_eq!(refinement["rounds"].as_array().unwrap().len(), 1);
    assert_eq!(refinement["target_moved_max_mm"], 0.0);

    // The GLB is valid and its `deploy` animation runs through the simulation's frames.
    let glb = artifact(&d.artifacts, "deployed.glb");
    gltf_validator::assert_valid(glb, "design_deployed.glb");
    let gltf = gltf::Gltf::from_slice(glb).unwrap();
    let deploy = gltf
        .animations()
        .find(|a| a.name() == Some("deploy"))
        .expect("a deploy animation");
    let keyframes = deploy.channels().next().unwrap().sampler().input().count();
    let frames = simulation["frames"].as_u64().unwrap() as usize;
    assert!(
        keyframes >= frames.min(solver::export::glb::KEYFRAMES_MAX),
        "{keyframes} keyframes for {frames} frames"
    );
}

#[test]
fn a_lattice_too_coarse_for_the_curvature_is_a_warning_with_the_remedy() {
    // The two-bump dome needs about 6000 triangles to meet every target (tests/linkage.rs).
    let mesh = corpus::two_bump_dome(200.0, 24);
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let mut params = DesignParams {
        triangles_target: 2000,
        // A metre-long dome, so that the default hinge bridges fit its openings.
        scale: 5.0,
        ..DesignParams::default()
    };
    params.fabrication.sheet_size_mm = [3000.0, 2000.0];
    // The simulation is not what this test is about.
    params.solver.iterations_max_simulation = 0;
    let d = design(&bytes, Some("two_bump.obj"), &params, &Monitor::silent()).unwrap();
    let report = report_of(&d);
    let q = &report["quality"];
    assert!(q["equilateral_error"].as_f64().unwrap() > 0.005, "{q}");
    let warnings = crate::common::warnings_of(&report);
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("equilateral error") && w.contains("raise `triangles_target`")),
        "{warnings:?}"
    );
}

#[test]
fn the_simulation_can_be_skipped_and_says_so() {
    let mut params = small_params();
    params.solver.iterations_max_simulation = 0;
    let d = design(&dome_obj(), Some("dome.obj"), &params, &Monitor::silent()).unwrap();
    let report = report_of(&d);
    assert_eq!(report["simulation"]["run"], false);
    // An unchecked design is never reported as verified.
    assert_eq!(report["verified"], false);
    assert!(!d.verification.verified);
    let warning = d.verification.warning.as_deref().unwrap();
    assert!(warning.starts_with("NOT VERIFIED") && warning.contains("skipped"));
    assert!(
        report["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w.as_str() == Some(warning))
    );
    gltf_validator::assert_valid(artifact(&d.artifacts, "deployed.glb"), "unsimulated.glb");
}

#[test]
fn gravity_needs_a_hanging_surface_and_simulates_under_gravity() {
    let gravity = DesignParams {
        deployment: solver::params::Deployment::Gravity,
        ..small_params()
    };
    // A dome bulges up: refused before any work, with a stable code.
    let err = check_input(&dome_obj(), Some("dome.obj"), &gravity).unwrap_err();
    assert_eq!(err.code(), "not_hanging", "{err}");
    assert!(err.to_string().contains("upside down"), "{err}");
    // The same dome turned upside down hangs.
    let dome = corpus::paraboloid_dome(60.0, 18.0, 14);
    let hanging: Vec<glam::DVec3> = dome
        .positions
        .iter()
        .map(|p| glam::DVec3::new(p.x, -p.y, -p.z))
        .collect();
    let bytes = obj_bytes(&hanging, &dome.faces);
    check_input(&bytes, Some("bowl.obj"), &gravity).unwrap();
    let d = design(&bytes, Some("bowl.obj"), &gravity, &Monitor::silent()).unwrap();
    let report = report_of(&d);
    let simulation = &report["simulation"];
    assert_eq!(simulation["load"], "gravity");
    assert_eq!(simulation["converged"], true, "{simulation}");
    assert!(simulation["deviation_max"].as_f64().unwrap() <= solver::targets::DEVIATION_MAX);
    let linkage: serde_json::Value =
        serde_json::from_slice(artifact(&d.artifacts, "linkage.json")).unwrap();
    assert_eq!(linkage["deployment"], "gravity");
}

#[test]
fn the_same_input_gives_byte_identical_geometry() {
    let a = design(
        &dome_obj(),
        Some("dome.obj"),
        &small_params(),
        &Monitor::silent(),
    )
    .unwrap();
    let b = design(
        &dome_obj(),
        Some("dome.obj"),
        &small_params(),
        &Monitor::silent(),
    )
    .unwrap();
    crate::common::assert_same_artifacts(&a.artifacts, &b.artifacts);
}

#[test]
fn the_hemisphere_is_infeasible_with_a_ratio_of_about_two() {
    let bytes = shared_mesh("hemisphere.obj");
    let analysis = analyze(
        &bytes,
        Some("hemisphere.obj"),
        &DesignParams::default(),
        &Monitor::silent(),
    )
    .unwrap();
    assert!(!analysis.feasible);
    let report = json_artifact(&analysis.artifacts, "analysis.json");
    let ratio = report["scale_ratio"].as_f64().unwrap();
    assert!((ratio - 2.0).abs() < 0.02, "ratio {ratio}");
    assert_eq!(report["feasible"], false);
    match design(
        &bytes,
        Some("hemisphere.obj"),
        &DesignParams::default(),
        &Monitor::silent(),
    ) {
        Err(e @ DesignError::Infeasible(_)) => assert_eq!(e.code(), "infeasible_surface"),
        other => panic!(
            "expected an infeasible surface, got {:?}",
            other.map(|d| d.artifacts.len())
        ),
    }
}

#[test]
fn flat_obj_has_the_vertex_order_of_target_obj() {
    let analysis = analyze(
        &dome_obj(),
        Some("dome.obj"),
        &DesignParams::default(),
        &Monitor::silent(),
    )
    .unwrap();
    let text = |name: &str| {
        String::from_utf8(
            analysis
                .artifacts
                .iter()
                .find(|a| a.name == name)
                .unwrap()
                .bytes
                .clone(),
        )
        .unwrap()
    };
    let (target, flat) = (text("target.obj"), text("flat.obj"));
    let faces = |s: &str| {
        s.lines()
            .filter(|l| l.starts_with("f "))
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    assert_eq!(faces(&target), faces(&flat));
    let vertices = |s: &str| s.lines().filter(|l| l.starts_with("v ")).count();
    assert_eq!(vertices(&target), vertices(&flat));
    assert!(flat.lines().filter(|l| l.starts_with("v ")).all(|l| {
        l.split_whitespace()
            .nth(3)
            .and_then(|z| z.parse::<f64>().ok())
            == Some(0.0)
    }));
}

fn analysis_report(analysis: &solver::pipeline::Analysis) -> serde_json::Value {
    json_artifact(&analysis.artifacts, "analysis.json")
}

#[test]
fn the_analysis_fields_agree_with_the_report_on_a_dome() {
    let dome = dome_obj();
    let source = Source::Mesh {
        bytes: &dome,
        file_name: Some("dome.obj"),
    };
    let (analysis, fields) =
        analyze_with_fields(source, &DesignParams::default(), &Monitor::silent()).unwrap();
    let report = analysis_report(&analysis);
    let n = fields.positions_mm.len();
    assert_eq!(fields.log_scale.len(), n);
    assert_eq!(fields.mean_curvature_per_mm.len(), n);
    assert_eq!(report["input"]["vertices"], n);
    assert_eq!(report["input"]["faces"], fields.faces.len());
    let (lo, hi) = fields
        .log_scale
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &u| {
            (lo.min(u), hi.max(u))
        });
    let ratio = report["scale_ratio"].as_f64().unwrap();
    assert!(((hi - lo).exp() - ratio).abs() < 1e-9 * ratio, "{ratio}");
    // A dome needs no repair; its interior curves positively, its boundary has no value.
    assert!(fields.repaired_vertices.is_empty());
    assert_eq!(report["repair"]["vertices_moved"], 0);
    let interior: Vec<f64> = fields
        .mean_curvature_per_mm
        .iter()
        .flatten()
        .copied()
        .collect();
    assert!(interior.len() < n && !interior.is_empty());
    assert!(interior.iter().all(|&h| h > 0.0));
}

#[test]
fn the_analysis_fields_mark_the_repaired_dent_of_a_dome() {
    // A dome with a dent at (18, 0): only the dent and its rim may move.
    let mut mesh = corpus::paraboloid_dome(60.0, 36.0, 12);
    for p in &mut mesh.positions {
        let r2 = (p.x - 18.0).powi(2) + p.y * p.y;
        p.z -= 4.8 * (-r2 / 36.0).exp();
    }
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let source = Source::Mesh {
        bytes: &bytes,
        file_name: Some("dent.obj"),
    };
    let (analysis, fields) =
        analyze_with_fields(source, &DesignParams::default(), &Monitor::silent()).unwrap();
    let report = analysis_report(&analysis);
    assert!(!fields.repaired_vertices.is_empty());
    assert_eq!(
        report["repair"]["vertices_moved"],
        fields.repaired_vertices.len()
    );
    assert!(fields.repaired_vertices.windows(2).all(|w| w[0] < w[1]));
    // The vertices are the remeshed surface's: the repaired ones all sit near the dent.
    for &v in &fields.repaired_vertices {
        let p = fields.positions_mm[v];
        assert!((p.x - 18.0).hypot(p.y) < 30.0, "vertex {v} at {p} moved");
    }
    // The repair reached its bound, so every interior vertex ends above it.
    assert_eq!(report["repair"]["converged"], true);
    let epsilon = report["repair"]["epsilon_abs"].as_f64().unwrap();
    assert!(
        fields
            .mean_curvature_per_mm
            .iter()
            .flatten()
            .all(|&h| h >= epsilon)
    );
}

#[test]
fn bad_input_and_bad_parameters_are_typed_errors() {
    let e = check_input(
        b"this is not a mesh",
        Some("x.obj"),
        &DesignParams::default(),
    )
    .unwrap_err();
    assert!(matches!(e, DesignError::Input(_)), "{e}");
    let params = DesignParams {
        scale_ratio_max: 3.0,
        ..DesignParams::default()
    };
    let e = check_input(&dome_obj(), Some("dome.obj"), &params).unwrap_err();
    assert_eq!(e.code(), "invalid_parameters");
    assert!(e.to_string().contains("scale_ratio_max"));
    let bytes = shared_mesh("punctured-torus.obj");
    let e = check_input(
        &bytes,
        Some("punctured-torus.obj"),
        &DesignParams::default(),
    )
    .unwrap_err();
    assert_eq!(e.code(), "unsupported_topology");
}

#[test]
fn cancellation_stops_the_pipeline() {
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let ignore = |_: &solver::progress::Progress| {};
    let monitor = Monitor::new(&ignore, &cancel);
    let e = design(&dome_obj(), Some("dome.obj"), &small_params(), &monitor).unwrap_err();
    assert_eq!(e.code(), "cancelled");
    assert!(e.is_cancelled());
}

/// A cancellation raised while any stage runs reaches the caller as the one cancellation,
/// and the stage that saw it stops: no later stage reports progress.
#[test]
fn a_cancel_in_every_stage_is_the_cancellation_at_the_boundary() {
    use solver::progress::{Progress, Stage};
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicBool, Ordering};
    let input = dome_obj();
    let params = small_params();
    // Reading the upload is the worker's stage; the pipeline reports from validation on.
    for stage in Stage::ALL.into_iter().filter(|&s| s != Stage::Read) {
        let cancel = AtomicBool::new(false);
        let after_cancel: Mutex<Vec<Stage>> = Mutex::new(Vec::new());
        let callback = |p: &Progress| {
            if cancel.load(Ordering::Relaxed) {
                after_cancel.lock().unwrap().push(p.stage);
            } else if p.stage == stage {
                cancel.store(true, Ordering::Relaxed);
            }
        };
        let monitor = Monitor::new(&callback, &cancel);
        let e = design(&input, Some("dome.obj"), &params, &monitor).expect_err(&format!(
            "a cancel in {} must stop the design",
            stage.name()
        ));
        assert!(e.is_cancelled(), "{}: {e} ({})", stage.name(), e.code());
        assert_eq!(e.code(), "cancelled", "{}", stage.name());
        let later: Vec<Stage> = after_cancel
            .into_inner()
            .unwrap()
            .into_iter()
            .filter(|&s| s != stage)
            .collect();
        assert!(later.is_empty(), "{}: then {later:?}", stage.name());
    }
}
