//! The refinement: a repaired surface whose first design deploys beside itself is moved towards its equilibrium until its check holds; one whose first check holds is delivered as it is.

use crate::common::{artifact, assert_same_artifacts, json_artifact};
use glam::DVec3;
use serde_json::Value;
use solver::corpus::Triangulation;
use solver::params::DesignParams;
use solver::pipeline::{Design, analyze, design};
use solver::progress::Monitor;
use solver::targets::{DEVIATION_MAX, REFINED_DEVIATION_MAX};

/// The repaired dimpled dome of the corpus (clean) at 500 triangles, with `rounds_max`.
fn dimpled_dome(rounds_max: usize) -> (Design, Vec<u8>) {
    let surface = solver::corpus::surface("dome_dimpled").unwrap();
    let mut params = DesignParams {
        deployment: surface.deployment,
        triangles_target: 500,
        ..DesignParams::default()
    };
    params.solver.refine_rounds_max = rounds_max;
    let obj = surface.obj_bytes(Triangulation::Clean);
    let analysed = analyze(&obj, Some("dimple.obj"), &params, &Monitor::silent()).unwrap();
    let analysed_obj = artifact(&analysed.artifacts, "target.obj").to_vec();
    let d = design(&obj, Some("dimple.obj"), &params, &Monitor::silent()).unwrap();
    (d, analysed_obj)
}

fn obj_vertices(bytes: &[u8]) -> Vec<DVec3> {
    std::str::from_utf8(bytes)
        .unwrap()
        .lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let c: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            DVec3::new(c[0], c[1], c[2])
        })
        .collect()
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The dimple is lifted by the repair to H = epsilon, where the pressure barely holds the
/// sheet: the first design's check finds a stable equilibrium well off the design. The
/// refinement moves the target towards it, each round nearer, until the check holds within
/// half the limit; the delivered surface keeps the outline, and the report says how far it
/// moved.
#[test]
fn a_repaired_dimple_is_refined_until_its_check_holds() {
    let (d, analysed_obj) = dimpled_dome(DesignParams::default().solver.refine_rounds_max);
    let report = json_artifact(&d.artifacts, "report.json");
    let refinement = &report["refinement"];
    let rounds = refinement["rounds"].as_array().unwrap();
    assert!(
        number(&rounds[0]["deviation_max"]) > 2.0 * DEVIATION_MAX,
        "the first design must miss the limit for this test to mean anything: {refinement}"
    );
    assert_eq!(report["verified"], true, "{refinement}");
    assert!(d.verification.verified);
    assert_eq!(refinement["stopped"], "verified");
    let delivered = refinement["round_delivered"].as_u64().unwrap() as usize;
    assert!(
        delivered >= 1 && delivered == rounds.len() - 1,
        "{refinement}"
    );
    for pair in rounds.windows(2) {
        assert!(
            number(&pair[1]["deviation_max"]) < number(&pair[0]["deviation_max"]),
            "{refinement}"
        );
    }
    let sim = &report["simulation"];
    assert_eq!(sim["deviation_max"], rounds[delivered]["deviation_max"]);
    assert!(number(&sim["deviation_max"]) <= REFINED_DEVIATION_MAX);

    // The delivered target is the analysed one moved: the same vertices in the same order, the
    // boundary where it was, and the largest move the report gives.
    let analysed = obj_vertices(&analysed_obj);
    let delivered_target = obj_vertices(artifact(&d.artifacts, "target.obj"));
    assert_eq!(analysed.len(), delivered_target.len());
    let moved_mm = number(&refinement["target_moved_max_mm"]);
    assert!(moved_mm > 0.0);
    let moved: Vec<f64> = analysed
        .iter()
        .zip(&delivered_target)
        .map(|(a, b)| a.distance(*b))
        .collect();
    let moved_max = moved.iter().copied().fold(0.0, f64::max);
    // A vertex moves along its normal, so its distance to the analysed surface is at most
    // its move and, on this smooth dome, nearly all of it.
    assert!(
        moved_mm <= moved_max * (1.0 + 1e-9),
        "{moved_mm} {moved_max}"
    );
    assert!(moved_mm >= 0.9 * moved_max, "{moved_mm} {moved_max}");
    let unmoved = moved.iter().filter(|&&m| m == 0.0).count();
    assert!(unmoved > 0, "the outline must stay where it was");

    // The equilibrium's distance to the analysed surface is bounded by the three distances it
    // is made of: to the design, the design's to its target, the target's move.
    let diagonal = moved_mm / number(&refinement["target_moved_max"]);
    let bound = number(&sim["deviation_max"])
        + number(&report["quality"]["surface_distance"])
        + moved_mm / diagonal;
    assert!(
        number(&sim["target_distance_max"]) <= 1.05 * bound,
        "{sim} {bound}"
    );
    let warnings = crate::common::warnings_of(&report);
    assert!(
        warnings
            .iter()
            .any(|w| w.starts_with("the target was refined") && w.contains(" mm ")),
        "{warnings:?}"
    );

    // The rounds are deterministic: the same design again, byte for byte.
    let (again, _) = dimpled_dome(DesignParams::default().solver.refine_rounds_max);
    assert_same_artifacts(&d.artifacts, &again.artifacts);
}

/// With the refinement off the first design is delivered as it is: unverified, on the
/// analysed surface, with the reason.
#[test]
fn without_refinement_the_first_design_is_delivered_unverified() {
    let (d, analysed_obj) = dimpled_dome(0);
    let report = json_artifact(&d.artifacts, "report.json");
    let refinement = &report["refinement"];
    assert_eq!(refinement["rounds"].as_array().unwrap().len(), 1);
    assert_eq!(refinement["stopped"], "rounds_max");
    assert_eq!(refinement["round_delivered"], 0);
    assert_eq!(number(&refinement["target_moved_max_mm"]), 0.0);
    assert_eq!(report["verified"], false);
    assert!(!d.verification.verified);
    assert_eq!(artifact(&d.artifacts, "target.obj"), &analysed_obj[..]);
}
