//! Tubes through the whole pipeline, from an annulus mesh and from a stent description, checked against analytic answers: a straight cylinder develops isometrically with the ring polygon as period, a frustum's scale ratio is r2 / r1.

use crate::common::svg::parse_svg;
use crate::common::{artifact, json_artifact};
use solver::input::formats::obj_bytes;
use solver::input::tube;
use solver::params::DesignParams;
use solver::pipeline::{Design, DesignError, Source, analyze, check_source, design_source};
use solver::progress::Monitor;
use solver::targets::{
    COCIRCULARITY_ERROR_MAX, DEVIATION_MAX, EQUILATERAL_ERROR_MAX, REST_EDGE_ERROR_MAX,
    SURFACE_DISTANCE_MAX,
};
use std::f64::consts::PI;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// A 3 mm by 18 mm coronary stent, gently curved and tapering from 3.0 to 2.7 mm.
const STENT: &str = r#"{"centreline_mm": [[0, 0, 0], [0.5, 0, 6], [1.5, 0, 12], [3, 0, 17.5]],
    "radius_mm": [1.5, 1.45, 1.4, 1.35], "ends": "straight"}"#;

/// The pattern as written: its closed cuts (the openings), its open cuts (the rims, each
/// ending one circumference from its start) and the seam layer.
/// Both rims run between the seam lines, overshooting them by no more than a lattice cell
/// (`cell`, the rest spacing).
fn assert_unrolled_pattern(d: &Design, openings: usize, circumference: f64, cell: f64) {
    let svg_bytes = artifact(&d.artifacts, "pattern.svg");
    let svg = parse_svg(svg_bytes);
    assert_eq!(svg.cut.len(), openings, "every opening cut once");
    assert_eq!(svg.open.len(), 2, "two rims");
    for rim in &svg.open {
        let (start, end) = (rim[0].a, rim[rim.len() - 1].b);
        // The SVG holds nanometres.
        assert!(
            ((end - start).x.abs() - circumference).abs() < 1e-5 && (end - start).y.abs() < 1e-5,
            "a rim runs from {start:?} to {end:?}, not once round {circumference}"
        );
        let (lo, hi) = rim
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), s| {
                (lo.min(s.a.x.min(s.b.x)), hi.max(s.a.x.max(s.b.x)))
            });
        assert!(
            hi - lo < circumference + 2.0 * cell,
            "a rim spans {lo} to {hi}"
        );
    }
    assert!(svg.width >= circumference);
    let text = std::str::from_utf8(svg_bytes).unwrap();
    assert_eq!(text.matches("<line ").count(), 2, "two seam lines");
    assert!(text.contains(r#"<g id="seam""#));
    let dxf = std::str::from_utf8(artifact(&d.artifacts, "pattern.dxf")).unwrap();
    assert!(dxf.contains("SEAM"));
}

#[test]
fn a_straight_cylinder_designs_to_a_seamless_tube_with_the_ring_polygon_as_period() {
    // A 3 mm tube, 6 mm long, four mesh segments per lattice cell round it.
    let (r, n) = (1.5, 128);
    let mesh = tube::cylinder(r, 6.0, n);
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let params = DesignParams {
        triangles_target: 2000,
        ..DesignParams::default()
    };
    let source = Source::Mesh {
        bytes: &bytes,
        file_name: Some("cylinder.obj"),
    };
    let d = design_source(source, &params, &Monitor::silent()).unwrap();
    let report = json_artifact(&d.artifacts, "report.json");
    let t = &report["tube"];
    let q = &report["quality"];
    eprintln!("{t:#}\n{q:#}\n{}", report["fabrication"]);

    // The period is the ring's polygon, not the circle, and the map is an isometry.
    let polygon = 2.0 * n as f64 * r * (PI / n as f64).sin();
    assert!((f(&t["period_flat_mm"]) - polygon).abs() < 1e-9 * polygon);
    assert!(f(&report["scale_ratio"]) < 1.0 + 1e-9);
    // Rotation 0: lattice edges round the tube, chirality (a, 0), whole rows of 2a triangles.
    let (a, b) = (
        t["chirality"][0].as_i64().unwrap(),
        t["chirality"][1].as_i64().unwrap(),
    );
    assert_eq!(b, 0);
    let triangles = report["triangles"].as_u64().unwrap();
    assert_eq!(triangles % (2 * a as u64), 0);
    assert_eq!(t["triangles"].as_u64(), Some(triangles));
    let h = f(&t["lattice_spacing_flat_mm"]);
    assert!((h - polygon / a as f64).abs() < 1e-12 * polygon);
    assert!(
        t["triangle_count"]
            .as_str()
            .unwrap()
            .contains(&format!("({a}, 0)"))
    );
    // The rolled tube: the rest period is the flat one times H / h; its diameter that over pi.
    let rest_spacing = f(&q["rest_spacing_mm"]);
    let period = f(&t["period_mm"]);
    assert!((period - polygon * rest_spacing / h).abs() < 1e-9 * period);
    assert!((f(&t["rolled_diameter_mm"]) - period / PI).abs() < 1e-12);
    // Deployed, the tube is the target: its circumference is the polygon's everywhere.
    for key in ["deployed_diameter_min_mm", "deployed_diameter_max_mm"] {
        assert!(
            (f(&t[key]) - polygon / PI).abs() < 1e-4 * polygon,
            "{key}: {}",
            t[key]
        );
    }
    // Two independent measures of the expansion agree: the triangles' sides against the rest
    // spacing, and the deployed diameter against the rolled one (all sides are near h / 2).
    let expansion = f(&t["expansion_ratio_min"]);
    let diameters = f(&t["diameter_expansion_min"]);
    assert!(expansion > 1.0 && expansion <= 2.0, "{expansion}");
    assert!(
        (expansion - diameters).abs() < 0.03 * diameters,
        "{expansion} {diameters}"
    );
    // Every quality target of the disk case.
    assert!(f(&q["equilateral_error"]) < EQUILATERAL_ERROR_MAX);
    assert!(f(&q["cocircularity_error"]) < COCIRCULARITY_ERROR_MAX);
    assert!(f(&q["surface_distance"]) < SURFACE_DISTANCE_MAX);
    assert!(f(&q["rest_edge_error"]) < REST_EDGE_ERROR_MAX);
    assert_eq!(q["overlapping_pairs"].as_u64(), Some(0));
    assert_eq!(q["mirrored"].as_u64(), Some(0));
    assert_eq!(q["anchors"].as_u64(), Some(0));

    // Seams: the pairs coincide deployed and lie one rest period apart flat.
    let linkage = json_artifact(&d.artifacts, "linkage.json");
    let seams = linkage["seams"].as_array().unwrap();
    assert_eq!(seams.len() as u64, t["seams"].as_u64().unwrap());
    assert!(!seams.is_empty());
    assert_eq!(f(&t["seam_gap_deployed_max_mm"]), 0.0);
    let point = |key: &str, v: &serde_json::Value| -> Vec<f64> {
        let i = v.as_u64().unwrap() as usize;
        linkage[key][i].as_array().unwrap().iter().map(f).collect()
    };
    for pair in seams {
        let (home, shifted) = (&pair[0], &pair[1]);
        assert_eq!(
            point("vertices_deployed", home),
            point("vertices_deployed", shifted)
        );
        let (p, q) = (
            point("vertices_rest", home),
            point("vertices_rest", shifted),
        );
        let dx = q[0] - p[0];
        let periods = (dx / period).round();
        assert!(periods != 0.0);
        assert!((dx - periods * period).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
    }
    assert_eq!(linkage["anchors"].as_array().map(Vec::len), Some(0));
    let openings = q["openings"].as_u64().unwrap() as usize;
    assert_unrolled_pattern(&d, openings, period, rest_spacing);
    assert_flat_sheet(&d, seams.len(), period, rest_spacing);

    // The deployment check: the seam pairs merged, from the rolled rest state with the rims
    // carried open, and the equilibrium (rigidly aligned) within 0.001 of the design.
    let sim = &report["simulation"];
    assert_eq!(sim["run"], true);
    assert!(sim["start"].as_str().unwrap().contains("rolled"), "{sim}");
    assert_eq!(sim["aligned_rigidly"], true);
    assert_eq!(sim["seams_merged"].as_u64(), Some(seams.len() as u64));
    assert_eq!(sim["converged"], true, "{sim}");
    assert!(f(&sim["deviation_max"]) <= DEVIATION_MAX, "{sim}");
    assert!(
        f(&sim["start_deviation_max"]) > 10.0 * DEVIATION_MAX,
        "{sim}"
    );
    assert_eq!(sim["stability"]["stable"], true, "{sim}");
    assert_eq!(report["verified"], true, "{}", report["warnings"]);
    assert!(d.verification.verified);
}

/// The flat-sheet variant: a joint hole at both copies of every seam hinge, and each pair's
/// tag `S<k>` engraved twice, the two one rest period apart across the sheet (within a cell).
fn assert_flat_sheet(d: &Design, seams: usize, period: f64, cell: f64) {
    let svg = parse_svg(artifact(&d.artifacts, "pattern_flat.svg"));
    let report = json_artifact(&d.artifacts, "report.json");
    let flat = &report["tube"]["flat_sheet"];
    assert_eq!(flat["seam_pairs_tagged"].as_u64(), Some(seams as u64));
    assert_eq!(flat["joint_holes"].as_u64(), Some(2 * seams as u64));
    assert!(
        svg.open.is_empty(),
        "a flat sheet has no rims that wrap round"
    );
    assert!(f(&flat["joint_hole_diameter_mm"]) > f(&report["fabrication"]["kerf_mm"]["value_mm"]));
    // Holes of the flat sheet are only the joints (bridge style has no others).
    assert_eq!(svg.holes.len(), 2 * seams);
    for k in 0..seams {
        let tag = format!("S{k}");
        let at: Vec<_> = svg
            .labels
            .iter()
            .filter(|(t, _)| *t == tag)
            .map(|l| l.1)
            .collect();
        assert_eq!(at.len(), 2, "{tag} is engraved {} times", at.len());
        let apart = (at[1] - at[0]).length();
        assert!(
            (apart - period).abs() < 2.0 * cell,
            "{tag}: {apart} apart, period {period}"
        );
        // Each tag sits next to a joint hole, inside the same triangle.
        for p in &at {
            let nearest = svg
                .holes
                .iter()
                .map(|(c, _)| (*c - *p).length())
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < cell, "{tag} at {p:?} is {nearest} mm from a hole");
        }
    }
    let dxf = std::str::from_utf8(artifact(&d.artifacts, "pattern_flat.dxf")).unwrap();
    assert!(dxf.contains("CIRCLE") && dxf.contains("S0"));
    assert!(!dxf.contains("SEAM"));
}

#[test]
fn a_stent_description_designs_with_sizes_for_a_fibre_laser() {
    // The stent's check needs about 700 Newton steps (its rims carried from the crimped
    // radius), more than the default cap of 400.
    let mut params = DesignParams {
        triangles_target: 4000,
        ..DesignParams::default()
    };
    params.solver.iterations_max_simulation = 1000;
    let summary = check_source(Source::Tube(STENT.as_bytes()), &params).unwrap();
    assert!(summary.n_faces > 0);
    let d = design_source(Source::Tube(STENT.as_bytes()), &params, &Monitor::silent()).unwrap();
    let names: Vec<&str> = d.artifacts.iter().map(|a| a.name).collect();
    crate::common::assert_every_artifact(&names);
    let report = json_artifact(&d.artifacts, "report.json");
    let t = &report["tube"];
    let fab = &report["fabrication"];
    eprintln!(
        "{t:#}\n{fab:#}\n{:#}\n{}",
        report["quality"], report["warnings"]
    );
    assert_eq!(t["ends"], "straight");
    assert!(f(&t["centreline"]["length_mm"]) > 17.0);
    // The deployed tube spans the vessel's diameters, 2.7 to 3.0 mm (rings are polygons of
    // many segments, a little inside the circles).
    let (d_min, d_max) = (
        f(&t["deployed_diameter_min_mm"]),
        f(&t["deployed_diameter_max_mm"]),
    );
    assert!(d_min > 0.97 * 2.7 && d_min < 2.8, "{d_min}");
    assert!(d_max > 2.9 && d_max <= 3.0, "{d_max}");
    assert!(f(&t["rolled_diameter_mm"]) < d_min);
    assert!(f(&t["expansion_ratio_min"]) > 1.0);
    // Stent-sized fabrication: a kerf of micrometres and struts of tens of micrometres.
    let (kerf, bridge) = (
        f(&fab["kerf_mm"]["value_mm"]),
        f(&fab["hinge_width_mm"]["value_mm"]),
    );
    assert!(kerf > 0.002 && kerf < 0.03, "kerf {kerf} mm");
    assert!(bridge > 0.01 && bridge < 0.1, "bridge {bridge} mm");
    let q = &report["quality"];
    let openings = q["openings"].as_u64().unwrap() as usize;
    let cell = f(&q["rest_spacing_mm"]);
    assert_unrolled_pattern(&d, openings, f(&t["period_mm"]), cell);
    // At this density (about 30 cells round a 3 mm tube) every quality target of the disk
    // case holds.
    assert!(f(&q["equilateral_error"]) < EQUILATERAL_ERROR_MAX);
    assert!(f(&q["cocircularity_error"]) < COCIRCULARITY_ERROR_MAX);
    assert!(f(&q["surface_distance"]) < SURFACE_DISTANCE_MAX);
    assert!(f(&q["rest_edge_error"]) < REST_EDGE_ERROR_MAX);
    assert_eq!(q["overlapping_pairs"].as_u64(), Some(0));
    // The stent is simulated from its crimped state and proved: a stable equilibrium within
    // 0.001 of the design.
    let sim = &report["simulation"];
    assert_eq!(sim["run"], true);
    assert!(sim["start"].as_str().unwrap().contains("rolled"), "{sim}");
    assert_eq!(sim["aligned_rigidly"], true);
    assert_eq!(sim["seams_merged"], report["tube"]["seams"]);
    assert_eq!(sim["converged"], true, "{sim}");
    assert_eq!(sim["stability"]["stable"], true, "{sim}");
    assert!(f(&sim["deviation_max"]) <= DEVIATION_MAX, "{sim}");
    assert!(
        f(&sim["start_deviation_max"]) > 10.0 * DEVIATION_MAX,
        "{sim}"
    );
    assert_eq!(report["verified"], true, "{}", report["warnings"]);
    assert!(d.verification.verified);
    let seams = report["tube"]["seams"].as_u64().unwrap() as usize;
    assert_flat_sheet(&d, seams, f(&t["period_mm"]), cell);
    // The same description and parameters give the same files.
    let again = design_source(Source::Tube(STENT.as_bytes()), &params, &Monitor::silent()).unwrap();
    crate::common::assert_same_artifacts(&d.artifacts, &again.artifacts);
}

#[test]
fn a_frustum_mesh_analyses_as_a_periodic_strip_with_scale_ratio_r2_over_r1() {
    let (r1, r2) = (1.0, 1.5);
    let mesh = tube::frustum(r1, r2, 5.0, 48);
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let a = analyze(
        &bytes,
        Some("frustum.obj"),
        &DesignParams::default(),
        &Monitor::silent(),
    )
    .unwrap();
    let report = json_artifact(&a.artifacts, "analysis.json");
    assert!(a.feasible, "{}", a.summary);
    assert!(a.summary.starts_with("surface: tube"), "{}", a.summary);
    let ratio = f(&report["scale_ratio"]);
    assert!((ratio - r2 / r1).abs() < 0.01 * r2 / r1, "{ratio}");
    assert_eq!(report["flattening"]["method"], "periodic_strip");
    assert_eq!(report["flattening"]["flipped_triangles"].as_u64(), Some(0));
    assert!(f(&report["flattening"]["periodic"]["rotation_around_rad"]).abs() < 1e-9);
}

#[test]
fn a_bent_tube_analyses_with_scale_ratio_outer_over_inner_radius() {
    // A torus segment: the conformal scale runs from the inside of the bend, R - r from the
    // axis, to the outside, R + r. Half a turn, so that the free ends (where the map relaxes
    // the scale towards the middle) are a small part of it: a quarter turn gives 4.8% less.
    let (bend, r) = (6.0, 1.5);
    let mesh = tube::torus_segment(bend, r, PI, 64);
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    let params = DesignParams::default();
    let a = analyze(&bytes, Some("torus.obj"), &params, &Monitor::silent()).unwrap();
    let report = json_artifact(&a.artifacts, "analysis.json");
    let exact = (bend + r) / (bend - r);
    let ratio = f(&report["scale_ratio"]);
    eprintln!("torus: scale ratio {ratio}, exact {exact}");
    assert!(
        (ratio - exact).abs() < 0.05 * exact,
        "{ratio} against {exact}"
    );
    assert_eq!(report["flattening"]["flipped_triangles"].as_u64(), Some(0));
}

#[test]
fn a_kinked_stent_description_is_refused_as_bad_input() {
    let kinked =
        r#"{"centreline_mm": [[0, 0, 0], [0, 0, 10], [10, 0, 10]], "radius_mm": [1.5, 1.5, 1.5]}"#;
    let e = check_source(Source::Tube(kinked.as_bytes()), &DesignParams::default()).unwrap_err();
    assert!(matches!(e, DesignError::Input(_)), "{e}");
    assert_eq!(e.code(), "tube_bend_too_sharp");
    let e = check_source(
        Source::Tube(b"{\"centreline_mm\": 1}"),
        &DesignParams::default(),
    )
    .unwrap_err();
    assert_eq!(e.code(), "tube_invalid");
}
