//! The realistic corpus through the pipeline: each surface's verdict in both triangulations, and errors that name the stage, the figure and the place.

use glam::DVec3;
use serde_json::Value;
use solver::corpus::{Surface, Triangulation, Verdict, surfaces};
use solver::params::DesignParams;
use solver::pipeline::analyze;
use solver::progress::Monitor;

fn params_for(surface: &Surface) -> DesignParams {
    DesignParams {
        deployment: surface.deployment,
        ..DesignParams::default()
    }
}

fn analysis_json(surface: &Surface, kind: Triangulation) -> (bool, Value) {
    let obj = surface.obj_bytes(kind);
    let a = analyze(
        &obj,
        Some("corpus.obj"),
        &params_for(surface),
        &Monitor::silent(),
    )
    .unwrap_or_else(|e| panic!("{} {kind:?}: {e}", surface.name));
    let report = crate::common::json_artifact(&a.artifacts, "analysis.json");
    (a.feasible, report)
}

/// Below this largest displacement (of the bbox diagonal) a repair only evens out the curvature
/// noise of the remeshed surface: a fifth of the on-surface target.
const REPAIR_NOISE_MAX: f64 = 1e-4;

/// Every surface is feasible at the default parameters in both triangulations, the CAD-like
/// ones are remeshed and the clean ones with angles of 20 degrees and more kept, and in its clean triangulation the repair moves
/// vertices by more than noise exactly on the surfaces that need it. The two triangulations'
/// scale ratios agree within 2% wherever the remeshing could be used; where it could not (the
/// CAD-like bell, whose slit sides lie closer than an edge at the pole), the report says so.
#[test]
fn every_corpus_surface_gets_its_verdict_in_both_triangulations() {
    let mut failures = Vec::new();
    for s in surfaces() {
        let mut ratios = Vec::new();
        for kind in Triangulation::ALL {
            let (feasible, report) = analysis_json(&s, kind);
            let moved = report["repair"]["vertices_moved"].as_u64().unwrap_or(0);
            let displacement = report["repair"]["displacement_max_rel"]
                .as_f64()
                .unwrap_or(0.0);
            let ratio = report["scale"]["ratio"].as_f64().unwrap_or(f64::NAN);
            let applied = report["remesh"]["outcome"] != "rejected";
            let angle = report["remesh"]["angle_min_before_deg"].as_f64().unwrap();
            if kind == Triangulation::CadLike && report["remesh"]["outcome"] == "well_shaped"
                || angle >= 20.0 && report["remesh"]["outcome"] != "well_shaped"
            {
                failures.push(format!(
                    "{} {}: remesh {}",
                    s.name,
                    kind.name(),
                    report["remesh"]
                ));
            }
            let line = format!(
                "{} {}: feasible {feasible}, {moved} vertices repaired (by up to {displacement:.1e}), scale ratio {ratio:.4}, remeshed {applied}, expected {}",
                s.name,
                kind.name(),
                s.verdict.name()
            );
            println!("{line}");
            let repaired = displacement > REPAIR_NOISE_MAX;
            if !feasible
                || (kind == Triangulation::Clean && repaired != (s.verdict == Verdict::NeedsRepair))
            {
                failures.push(line);
            } else if !applied {
                let said = report["warnings"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|w| w.as_str().unwrap().contains("the isotropic remeshing"));
                if !said {
                    failures.push(format!("{line}: no warning says why"));
                }
            }
            ratios.push((ratio, applied));
        }
        if let [(clean, true), (cad, true)] = ratios[..]
            && (cad / clean - 1.0).abs() > 0.02
        {
            failures.push(format!("{}: scale ratios {clean} and {cad}", s.name));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The OBJ of a corpus surface reads back as the same mesh, and names itself in its header.
#[test]
fn corpus_obj_files_read_back_as_the_same_mesh() {
    let s = solver::corpus::surface("shell_l_shaped").unwrap();
    for kind in Triangulation::ALL {
        let obj = s.obj_bytes(kind);
        let text = String::from_utf8(obj.clone()).unwrap();
        assert!(text.starts_with("# auxetic example shell_l_shaped"));
        let valid = solver::input::validate::valid_mesh_from_bytes(
            &obj,
            Some("x.obj"),
            &Default::default(),
        )
        .unwrap();
        let mesh = s.mesh(kind);
        assert_eq!(valid.mesh.faces, mesh.faces);
        let max_diff = valid
            .mesh
            .positions
            .iter()
            .zip(&mesh.positions)
            .map(|(a, b): (&DVec3, &DVec3)| (*a - *b).length())
            .fold(0.0, f64::max);
        assert_eq!(max_diff, 0.0);
    }
}

/// A deployed state whose sizes span more than a factor 2 stops the rest state with both
/// extreme triangles named and located, and with a known surface scale ratio within the limit
/// it blames the solver, not the surface: it never advises cones or a lower limit.
#[test]
fn a_deployed_size_range_names_its_extreme_triangles_and_no_false_remedy() {
    use solver::linkage::kagome::kagome_linkage;
    use solver::linkage::lattice::triangle_lattice;
    use solver::linkage::lift::{FlatLocator, lifted_points};
    use solver::linkage::rest::{Rest2dError, rest_positions};
    use solver::progress::Stop;

    let mesh = solver::corpus::flat_disk(50.0, 12);
    let flat: Vec<glam::DVec2> = mesh.positions.iter().map(|p| p.truncate()).collect();
    let locator = FlatLocator::new(&mesh, &flat).unwrap();
    let lattice = triangle_lattice(&mesh, &flat, &locator, 300, 0.0, &Monitor::silent()).unwrap();
    let kagome = kagome_linkage(&lattice).unwrap();
    // Stretch the half x > 20 mm threefold away from the line x = 20: its triangles grow.
    let deployed: Vec<DVec3> = lifted_points(&mesh, &locator, &kagome.vertex_flat)
        .unwrap()
        .into_iter()
        .map(|p| {
            if p.x > 20.0 {
                DVec3::new(20.0 + 3.0 * (p.x - 20.0), 3.0 * p.y, p.z)
            } else {
                p
            }
        })
        .collect();
    let Err(Stop::Failed(Rest2dError::ScaleRange(mut range))) = rest_positions(
        &kagome,
        &lattice,
        &deployed,
        0.5,
        &DesignParams::default().solver,
        &Monitor::silent(),
    ) else {
        panic!("a size range of about 3 must stop the rest state");
    };
    assert!(range.factor() > 2.0, "{}", range.factor());
    assert!(range.largest.centroid_mm.x > 20.0, "{:?}", range.largest);
    assert!(range.smallest.centroid_mm.x < 20.0, "{:?}", range.smallest);
    let plain = range.to_string();
    for figure in [
        format!("{:.3} mm", range.smallest.side_mm),
        format!("{:.3} mm", range.largest.side_mm),
        format!("triangle {}", range.largest.triangle),
        format!("factor {:.2}", range.factor()),
    ] {
        assert!(plain.contains(&figure), "{figure} missing from: {plain}");
    }
    range.scale_ratio = Some((1.33, 1.8));
    range.largest.surface_vertex = Some(17);
    let blamed = range.to_string();
    assert!(blamed.contains("1.330") && blamed.contains("near surface vertex 17"));
    assert!(blamed.contains("would not change"), "{blamed}");
    assert!(!blamed.contains("add cones") && !blamed.contains("lower scale_ratio_max"));
}

/// `report.json` of corpus surface `name` (clean) designed at `triangles` with its default
/// parameters, with the deployment check or without it.
fn design_report(name: &str, triangles: usize, check: bool) -> Value {
    let s = solver::corpus::surface(name).unwrap();
    let mut params = DesignParams {
        triangles_target: triangles,
        ..params_for(&s)
    };
    if !check {
        params.solver.iterations_max_simulation = 0;
    }
    let d = solver::pipeline::design(
        &s.obj_bytes(Triangulation::Clean),
        Some("corpus.obj"),
        &params,
        &Monitor::silent(),
    )
    .unwrap();
    crate::common::json_artifact(&d.artifacts, "report.json")
}

/// The design's quality section and warnings for corpus surface `name` (clean) at `triangles`,
/// the deployment check skipped (it is not what is tested here).
fn quality_of(name: &str, triangles: usize) -> (Value, Vec<String>) {
    let report = design_report(name, triangles, false);
    let warnings = crate::common::warnings_of(&report);
    (report["quality"].clone(), warnings)
}

/// The equilateral warning names the worst triangle and gives the remedy that holds where it
/// is. On the double dome it sits inside, where the surface is smooth, and a finer lattice
/// lowers it as the warning says; on the L-shaped shell it sits at the re-entrant corner of the
/// outline, where the surface's curvature grows without bound and a finer lattice does not
/// lower it, and the warning says that instead of advising one.
#[test]
fn the_equilateral_warning_names_the_place_and_a_remedy_that_holds_there() {
    let warning = |warnings: &[String]| {
        warnings
            .iter()
            .find(|w| w.starts_with("the equilateral error"))
            .cloned()
            .unwrap_or_default()
    };
    let (coarse, warnings) = quality_of("double_dome", 500);
    let (fine, _) = quality_of("double_dome", 2000);
    let w = warning(&warnings);
    let site = &coarse["equilateral_worst"];
    assert!(
        w.contains(&format!("at triangle {} near", site["triangle"])),
        "{w}"
    );
    assert!(w.contains("raise `triangles_target`"), "{w}");
    let error = |q: &Value| q["equilateral_error"].as_f64().unwrap();
    assert!(error(&fine) < 0.5 * error(&coarse), "{coarse} {fine}");

    let (coarse, _) = quality_of("shell_l_shaped", 500);
    let (fine, warnings) = quality_of("shell_l_shaped", 2000);
    let w = warning(&warnings);
    let site = &fine["equilateral_worst"];
    let [x, y] = [0, 1].map(|i| site["position_mm"][i].as_f64().unwrap());
    // The L's re-entrant corner is at (54, 54) mm: two 27 mm blocks along each side.
    assert!((x - 54.0).hypot(y - 54.0) < 10.0, "{site}");
    assert!(
        w.contains("from the boundary") && !w.contains("raise"),
        "{w}"
    );
    assert!(error(&fine) > 0.8 * error(&coarse), "{coarse} {fine}");
}

/// A tall sheet pulled halfway to its anchors' plane is squashed through itself and cannot be
/// made rigid again (the 2000-triangle vase, cut open along a seam and anchored on both rims
/// and the seam, ended "no descent"); the check then starts over pulled less, and still starts
/// far from the answer: more than ten times the deviation limit away.
#[test]
fn a_tall_sheet_that_cannot_start_halfway_starts_closer_and_verifies() {
    let report = design_report("vase", 2000, true);
    let sim = &report["simulation"];
    assert_eq!(report["verified"], true, "{sim}");
    let start = sim["start"].as_str().unwrap();
    assert!(!start.contains("pulled 0.5 "), "{start}");
    let deviation_max = solver::targets::DEVIATION_MAX;
    assert!(
        sim["start_deviation_max"].as_f64().unwrap() > 10.0 * deviation_max,
        "{sim}"
    );
}
