//! Closed surfaces: geodesic spheres with cones at the solid's vertices flatten, snap and lattice to exact geodesic polyhedra (the cones memo's T6 and T7), automatic cones design a sphere, and defects that do not sum to 720 degrees are refused.

use crate::common::{artifact, assert_same_artifacts, gltf_validator, json_artifact};
use glam::{DQuat, DVec3, EulerRot};
use serde_json::Value;
use solver::analysis::cones::cone_flattening;
use solver::corpus::{Solid, geodesic_sphere};
use solver::error::DesignError;
use solver::input::formats::obj_bytes;
use solver::linkage::cones::cone_quotient;
use solver::linkage::lift::FlatLocator;
use solver::linkage::snap::snapped_flattening;
use solver::mesh::TriMesh;
use solver::mesh::topology::topology;
use solver::params::{ConeSpec, DesignParams};
use solver::pipeline::{analyze, check_input, design};
use solver::progress::Monitor;

fn solid_cones(solid: Solid, radius: f64) -> Vec<ConeSpec> {
    let angle_deg = match solid {
        Solid::Octahedron => 240.0,
        Solid::Icosahedron => 300.0,
    };
    solid
        .vertices_and_faces()
        .0
        .iter()
        .map(|v| ConeSpec {
            position_mm: (*v * radius).to_array(),
            angle_deg,
        })
        .collect()
}

fn signed_volume(mesh: &TriMesh) -> f64 {
    mesh.faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|v| mesh.positions[v]);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// Lattice degree counts of the quotient lattice of `solid`'s sphere with cones at its
/// vertices: (faces, vertices, per degree count).
fn lattice_of(
    solid: Solid,
    frequency: usize,
    triangles: usize,
) -> (usize, usize, Vec<usize>, f64, f64) {
    let mesh = geodesic_sphere(50.0, solid, frequency);
    let topo = topology(&mesh).unwrap();
    assert!(topo.boundary_loops.is_empty());
    assert_eq!(topo.euler_characteristic(), 2);
    assert!(signed_volume(&mesh) > 0.0);
    let flat =
        cone_flattening(&mesh, &topo, &solid_cones(solid, 50.0), &Monitor::silent()).unwrap();
    assert!(flat.closed);
    assert!(flat.true_boundary.is_empty());
    let spacing = flat.spacing_target(triangles);
    let (snapped, frame, figures) = snapped_flattening(&flat, spacing, 0.0).unwrap();
    let locator = FlatLocator::new(&snapped.cut_mesh, &snapped.positions).unwrap();
    let q = cone_quotient(&snapped, &locator, frame, &Monitor::silent()).unwrap();
    let qt = q.as_lattice().topology().unwrap();
    assert_eq!(qt.euler_characteristic(), 2);
    assert!(qt.boundary_loops.is_empty());
    let mut degree = vec![0usize; q.nodes.len()];
    for f in &q.faces {
        for &c in f {
            degree[c] += 1;
        }
    }
    let mut counts = vec![0usize; 8];
    for d in degree {
        counts[d.min(7)] += 1;
    }
    (
        q.faces.len(),
        q.nodes.len(),
        counts,
        figures.cone_shift_max_spacings,
        frame.spacing,
    )
}

#[test]
fn an_icosahedral_sphere_snaps_to_a_geodesic_icosahedron() {
    for triangles in [500, 2000] {
        let (f, v, counts, shift, _) = lattice_of(Solid::Icosahedron, 12, triangles);
        // The symmetric cone metric is the icosahedron's: snapping moves the cones by no more
        // than the mesh's discretisation.
        assert!(shift <= 0.02, "{shift}");
        assert_eq!(counts[5], 12);
        assert_eq!(counts[6], v - 12, "{counts:?}");
        assert_eq!(f % 20, 0);
        let t = f / 20;
        assert!(eisenstein_norm(t), "{t}");
        assert_eq!(v, 10 * t + 2);
    }
}

#[test]
fn an_octahedral_sphere_snaps_to_a_geodesic_octahedron() {
    for triangles in [300, 1000] {
        let (f, v, counts, shift, _) = lattice_of(Solid::Octahedron, 12, triangles);
        assert!(shift <= 0.02, "{shift}");
        assert_eq!(counts[4], 6);
        assert_eq!(counts[6], v - 6, "{counts:?}");
        assert_eq!(f % 8, 0);
        let t = f / 8;
        assert!(eisenstein_norm(t), "{t}");
        assert_eq!(v, 4 * t + 2);
    }
}

/// Whether t = a^2 + ab + b^2 for some integers a, b >= 0 (a geodesic polyhedron's class).
fn eisenstein_norm(t: usize) -> bool {
    (0..=t).any(|a| (0..=a).any(|b| a * a + a * b + b * b == t))
}

fn sphere_obj(mesh: &TriMesh) -> Vec<u8> {
    obj_bytes(&mesh.positions, &mesh.faces)
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The deployment check proved the design: converged, stable, within 0.001 of the diagonal
/// after a rigid alignment, started from the deployed state shrunk, with no anchors.
fn assert_verified_closed(report: &Value) {
    let sim = &report["simulation"];
    assert_eq!(sim["converged"], true, "{sim}");
    assert_eq!(sim["stability"]["stable"], true, "{sim}");
    assert_eq!(sim["verified"], true, "{sim}");
    assert_eq!(sim["aligned_rigidly"], true, "{sim}");
    assert!(number(&sim["deviation_max"]) <= 1e-3, "{sim}");
    assert!(sim["start"].as_str().unwrap().contains("shrunk"), "{sim}");
    assert!(number(&sim["start_deviation_max"]) >= 1e-2, "{sim}");
    assert_eq!(report["quality"]["anchors"], 0);
}

/// T7: twelve 300 degree cones at the icosahedron's vertices give a geodesic icosahedron,
/// a closed seamless linkage with no anchors whose deployment check converges.
#[test]
fn an_icosahedral_sphere_designs_a_closed_linkage_that_deploys() {
    let obj = sphere_obj(&geodesic_sphere(50.0, Solid::Icosahedron, 12));
    let params = DesignParams {
        triangles_target: 500,
        cones: solid_cones(Solid::Icosahedron, 50.0),
        ..DesignParams::default()
    };
    let d = design(&obj, Some("sphere.obj"), &params, &Monitor::silent()).unwrap();
    let report = json_artifact(&d.artifacts, "report.json");
    let quality = &report["quality"];
    let triangles = quality["triangles"].as_u64().unwrap() as usize;
    assert_eq!(triangles % 20, 0);
    let t = triangles / 20;
    assert!(eisenstein_norm(t));
    // Kagome: one triangle per lattice face, one vertex per lattice edge, one opening per
    // lattice vertex (12 pentagons, the rest hexagons).
    assert_eq!(quality["vertices"].as_u64().unwrap() as usize, 30 * t);
    assert_eq!(quality["openings"].as_u64().unwrap() as usize, 10 * t + 2);
    let lattice = &report["cone_lattice"];
    assert_eq!(lattice["cone_degrees"], Value::from(vec![5; 12]));
    assert!(number(&lattice["snap"]["cone_shift_max_spacings"]) <= 0.02);
    assert_eq!(lattice["seam_gap_deployed_max_mm"], 0.0);
    assert_eq!(report["cones"]["automatic"], false);
    assert_eq!(report["input"]["kind"], "closed");
    assert_eq!(report["input"]["boundary_loops"], 0);
    assert_verified_closed(&report);
    // The sheet: every seam pair is two corners of one triangle each, apart at rest.
    let linkage = json_artifact(&d.artifacts, "linkage.json");
    let seams = linkage["seams"].as_array().unwrap();
    assert_eq!(seams.len(), number(&lattice["seam_pairs"]) as usize);
    assert!(!seams.is_empty());
    // One seam path per branch of the cut tree (eleven, between two cones each), together
    // covering every pair once.
    let paths = linkage["seam_paths"].as_array().unwrap();
    assert_eq!(paths.len(), 11, "{paths:?}");
    assert!(
        paths
            .iter()
            .all(|p| p["cones"].as_array().unwrap().len() == 2)
    );
    let mut covered: Vec<u64> = paths
        .iter()
        .flat_map(|p| {
            p["pairs"]
                .as_array()
                .unwrap()
                .iter()
                .map(|k| k.as_u64().unwrap())
        })
        .collect();
    covered.sort_unstable();
    assert_eq!(covered, (0..seams.len() as u64).collect::<Vec<_>>());
    gltf_validator::assert_valid(artifact(&d.artifacts, "deployed.glb"), "closed sphere");
    let again = design(&obj, Some("sphere.obj"), &params, &Monitor::silent()).unwrap();
    assert_same_artifacts(&d.artifacts, &again.artifacts);
}

/// T10 and the default: a sphere and an ellipsoid (1 : 1 : 1.3), turned off the mesh's
/// symmetry, get twelve automatic cones; the snapping solve makes every transition a lattice
/// symmetry (the quotient lattice is built from them exactly) with no flipped triangle, and
/// the designs deploy.
#[test]
fn automatic_cones_design_a_sphere_and_an_ellipsoid() {
    for stretch in [1.0, 1.3] {
        let mut mesh = geodesic_sphere(50.0, Solid::Icosahedron, 14);
        let turn = DQuat::from_euler(EulerRot::XYZ, 0.3, 0.7, 0.2);
        for p in &mut mesh.positions {
            *p = turn * DVec3::new(p.x, p.y, p.z * stretch);
        }
        let params = DesignParams {
            triangles_target: 1000,
            ..DesignParams::default()
        };
        let obj = sphere_obj(&mesh);
        let a = analyze(&obj, Some("s.obj"), &params, &Monitor::silent()).unwrap();
        assert!(a.report.feasible, "{stretch}: {:?}", a.report.warnings);
        let d = design(&obj, Some("s.obj"), &params, &Monitor::silent()).unwrap();
        let report = json_artifact(&d.artifacts, "report.json");
        assert_eq!(report["cones"]["automatic"], true);
        assert_eq!(report["cones"]["cones"].as_array().unwrap().len(), 12);
        assert_eq!(
            report["cone_lattice"]["cone_degrees"],
            Value::from(vec![5; 12])
        );
        // The snap rounds side vectors one after another, each time relaxing the others so
        // that the corners move least; the side solved last from the closure takes what is
        // left, chosen among the candidates to move the corners least: under a spacing here
        // (0.96 measured on the sphere, 0.47 on the ellipsoid), which the solve spreads over
        // the map without a flip.
        let shift = number(&report["cone_lattice"]["snap"]["cone_shift_max_spacings"]);
        eprintln!(
            "stretch {stretch}: cone shift {shift} spacings, ratio {} (lattice {}), deviation {}, triangles {}, equilateral {}",
            report["scale"]["ratio"],
            report["cone_lattice"]["scale_ratio_lattice"],
            report["simulation"]["deviation_max"],
            report["quality"]["triangles"],
            report["quality"]["equilateral_error"]
        );
        assert!(shift < 1.0, "{stretch}: {shift}");
        assert_eq!(
            report["flattening"]["flipped_triangles"], 0,
            "{}",
            report["flattening"]
        );
        assert_verified_closed(&report);
    }
}

/// A sphere triangulated as CAD tools export it (latitude-longitude, fans of 48 triangles at
/// the poles, slivers beside them) designs with its automatic cones and deploys.
#[test]
fn a_cad_like_uv_sphere_designs_with_automatic_cones() {
    let obj = sphere_obj(&solver::corpus::uv_sphere(40.0, 48, 24));
    let params = DesignParams {
        triangles_target: 800,
        ..DesignParams::default()
    };
    let d = design(&obj, Some("uv.obj"), &params, &Monitor::silent()).unwrap();
    let report = json_artifact(&d.artifacts, "report.json");
    assert_eq!(report["cones"]["cones"].as_array().unwrap().len(), 12);
    assert_eq!(
        report["cone_lattice"]["cone_degrees"],
        Value::from(vec![5; 12])
    );
    assert!(
        number(&report["scale"]["ratio"]) < 1.8,
        "{}",
        report["scale"]
    );
    assert_verified_closed(&report);
}

/// T9: on a closed surface the defects must sum to 720 degrees; the error names the sum, at
/// submission already. A tube and a disk keep their own rules.
#[test]
fn cones_that_do_not_sum_to_720_degrees_are_refused_on_a_closed_surface() {
    let mesh = geodesic_sphere(50.0, Solid::Icosahedron, 8);
    let obj = sphere_obj(&mesh);
    for cones in [
        solid_cones(Solid::Icosahedron, 50.0)[..11].to_vec(),
        solid_cones(Solid::Octahedron, 50.0)[..5].to_vec(),
    ] {
        let params = DesignParams {
            cones,
            ..DesignParams::default()
        };
        let e = check_input(&obj, Some("sphere.obj"), &params).unwrap_err();
        assert_eq!(e.code(), "invalid_parameters", "{e}");
        assert!(
            e.to_string().contains("`cones`") && e.to_string().contains("720"),
            "{e}"
        );
        let e = design(&obj, Some("sphere.obj"), &params, &Monitor::silent()).unwrap_err();
        assert!(matches!(e, DesignError::Params(_)), "{e}");
    }
    // A closed surface has no support to hang from.
    let gravity = DesignParams {
        deployment: solver::params::Deployment::Gravity,
        ..DesignParams::default()
    };
    let e = check_input(&obj, Some("sphere.obj"), &gravity).unwrap_err();
    assert!(matches!(e, DesignError::Gravity(_)), "{e}");
}

/// T6: round a 240 degree cone the scale grows like r^(-1/3), so the octahedral sphere's
/// ratio (away from the cones, half a spacing round each left out) grows as the lattice
/// refines: at twice the lattice frequency (four times the faces) by more than 15%.
#[test]
fn an_octahedral_spheres_ratio_grows_with_resolution() {
    let obj = sphere_obj(&geodesic_sphere(50.0, Solid::Octahedron, 24));
    let ratio = |triangles_target: usize| {
        let params = DesignParams {
            triangles_target,
            cones: solid_cones(Solid::Octahedron, 50.0),
            ..DesignParams::default()
        };
        let a = analyze(&obj, Some("octa.obj"), &params, &Monitor::silent()).unwrap();
        a.report.surface.scale.ratio.unwrap()
    };
    let (coarse, fine) = (ratio(72), ratio(288));
    assert!(fine > 1.15 * coarse, "{coarse} {fine}");
}
