//! Cone singularities on disks: a developable cone flattens with u = 0 and one pentagon; a hemisphere, refused without a cone for its scale ratio of 2, designs with one 300 degree cone at its pole; a 240 degree cone fits only coarse lattices; cone parameters out of range are refused.

use crate::common::{assert_same_artifacts, json_artifact, warnings_of};
use glam::{DVec2, DVec3};
use serde_json::Value;
use solver::analysis::analysis;
use solver::error::DesignError;
use solver::input::formats::obj_bytes;
use solver::linkage::cones::cone_lattice;
use solver::linkage::lift::FlatLocator;
use solver::mesh::TriMesh;
use solver::mesh::topology::topology;
use solver::params::{ConeSpec, DesignParams};
use solver::pipeline::{analyze, design};
use solver::progress::Monitor;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

fn hemisphere() -> Vec<u8> {
    let mesh = solver::corpus::sphere_cap(50.0, FRAC_PI_2, 48);
    obj_bytes(&mesh.positions, &mesh.faces)
}

fn cone_at(position_mm: [f64; 3], angle_deg: f64) -> ConeSpec {
    ConeSpec {
        position_mm,
        angle_deg,
    }
}

fn pole_cone(angle_deg: f64, triangles_target: usize) -> DesignParams {
    DesignParams {
        triangles_target,
        cones: vec![cone_at([0.0, 0.0, 52.0], angle_deg)],
        ..DesignParams::default()
    }
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// A pyramid of `sectors` planar faces per ring whose apex angles sum to exactly
/// `apex_angle`: every vertex but the apex is flat (its angles sum to 2 pi), the apex has
/// the angle defect 2 pi - apex_angle, so the surface is exactly a developable cone.
fn developable_cone(apex_angle: f64, sectors: usize, rings: usize, slant: f64) -> TriMesh {
    let alpha = apex_angle / sectors as f64;
    // A chord of the base subtends alpha at the apex and 2 pi / sectors about the axis.
    let radius = slant * (alpha / 2.0).sin() / (PI / sectors as f64).sin();
    let height = (slant * slant - radius * radius).sqrt();
    let mut positions = vec![DVec3::new(0.0, 0.0, height)];
    for k in 1..=rings {
        let t = k as f64 / rings as f64;
        for j in 0..sectors {
            let phi = TAU * j as f64 / sectors as f64;
            positions.push(DVec3::new(
                t * radius * phi.cos(),
                t * radius * phi.sin(),
                height * (1.0 - t),
            ));
        }
    }
    let at = |k: usize, j: usize| 1 + (k - 1) * sectors + j % sectors;
    let mut faces = Vec::new();
    for j in 0..sectors {
        faces.push([0, at(1, j), at(1, j + 1)]);
    }
    for k in 1..rings {
        for j in 0..sectors {
            faces.push([at(k, j), at(k + 1, j), at(k + 1, j + 1)]);
            faces.push([at(k, j), at(k + 1, j + 1), at(k, j + 1)]);
        }
    }
    TriMesh::new(positions, faces)
}

/// Memo test T4: a developable cone with a 300 degree cone at its apex is flat everywhere
/// else, so its log scale is 0 to rounding, the flat angle at the apex is 300 degrees, and the
/// quotient lattice closes around it with one vertex of degree 5 and all other interior
/// vertices of degree 6, a disk (Euler characteristic 1).
#[test]
fn a_developable_cone_flattens_isometrically_with_one_pentagon_at_its_apex() {
    let mesh = developable_cone(300f64.to_radians(), 60, 20, 40.0);
    let topo = topology(&mesh).unwrap();
    let apex = mesh.positions[0];
    let params = DesignParams {
        remesh: false,
        cones: vec![cone_at((apex + DVec3::Z).to_array(), 300.0)],
        ..DesignParams::default()
    };
    params.validate().unwrap();
    let a = analysis(&mesh, &topo, &params, &Monitor::silent()).unwrap();
    let cut = a.cones.as_ref().unwrap();
    assert_eq!(cut.cones[0].vertex, 0);
    let u_max = a
        .flattening
        .log_scale
        .iter()
        .fold(0.0f64, |m, u| m.max(u.abs()));
    assert!(u_max < 1e-9, "max |u| = {u_max}");
    assert!((a.scale.ratio - 1.0).abs() < 1e-9, "{}", a.scale.ratio);
    assert_eq!(a.distortion.flipped_triangles, 0);
    // Every flat edge has its surface length: the map is an isometry.
    for f in &cut.cut_mesh.faces {
        for k in 0..3 {
            let (p, q) = (f[k], f[(k + 1) % 3]);
            let flat = cut.positions[p].distance(cut.positions[q]);
            let surface =
                mesh.positions[cut.cut_original[p]].distance(mesh.positions[cut.cut_original[q]]);
            assert!((flat - surface).abs() < 1e-9 * surface, "{flat} {surface}");
        }
    }
    // The two sides of the cut differ by a rotation of 60 degrees about the apex's image.
    assert_eq!(cut.transitions.len(), 1);
    let (turns, t) = cut.transitions[0];
    assert!(turns == 1 || turns == 5, "{turns}");
    let z = cut.cone_images[0];
    let r = DVec2::from_angle(f64::from(turns) * PI / 3.0);
    assert!((r.rotate(z) + t - z).length() < 1e-9);

    let locator = FlatLocator::new(&cut.cut_mesh, &cut.positions).unwrap();
    for (triangles, rotation) in [(400, 0.0), (2000, 17.0)] {
        let (q, _) = cone_lattice(cut, &locator, triangles, rotation, &Monitor::silent()).unwrap();
        let qt = q.as_lattice().topology().unwrap();
        assert_eq!(qt.euler_characteristic(), 1, "{triangles}");
        assert_eq!(qt.boundary_loops.len(), 1);
        let boundary = qt.boundary_vertex_flags(q.nodes.len());
        let mut degree = vec![0usize; q.nodes.len()];
        for f in &q.faces {
            for &c in f {
                degree[c] += 1;
            }
        }
        let interior: Vec<usize> = (0..q.nodes.len())
            .filter(|&c| !boundary[c])
            .map(|c| degree[c])
            .collect();
        assert_eq!(
            interior.iter().filter(|&&d| d == 5).count(),
            1,
            "{triangles}"
        );
        assert!(interior.iter().all(|&d| d == 5 || d == 6), "{triangles}");
        // The degree-5 vertex is the cone's node.
        let five = (0..q.nodes.len())
            .find(|&c| !boundary[c] && degree[c] == 5)
            .unwrap();
        assert!(q.node_position(five).distance(z) < 1e-9 * (1.0 + z.length()));
    }
}

/// Memo test T5: a hemisphere's conformal scale ratio is 2, beyond the linkage; one 300
/// degree cone at the pole brings it to 1.5 (e^u ~ r^(-1/6) (1 + r^2) in the stereographic
/// radius r, extreme at r^2 = 1/11 and at the rim), and the design deploys within the
/// limit. The lattice has a pentagon at the pole, the sheet is split along one lattice cut
/// whose pairs coincide when deployed, and the seams turn by 60 degrees, so the report warns
/// that they cannot be joined closed.
#[test]
fn a_hemisphere_designs_with_one_pentagon_cone_at_its_pole() {
    let obj = hemisphere();
    let plain = DesignParams {
        triangles_target: 2000,
        ..DesignParams::default()
    };
    let Err(DesignError::Infeasible(analysis)) =
        design(&obj, Some("hemisphere.obj"), &plain, &Monitor::silent())
    else {
        panic!("a hemisphere without cones must be infeasible");
    };
    let ratio_plain = analysis.report.surface.scale.ratio.unwrap();
    assert!((ratio_plain - 2.0).abs() < 0.02, "{ratio_plain}");
    assert!(
        analysis
            .report
            .warnings
            .iter()
            .any(|w| w.contains("`cones`")),
        "{:?}",
        analysis.report.warnings
    );

    let params = pole_cone(300.0, 2000);
    let d = design(&obj, Some("hemisphere.obj"), &params, &Monitor::silent()).unwrap();
    let report = json_artifact(&d.artifacts, "report.json");
    let ratio = number(&report["scale"]["ratio"]);
    let expected = {
        // e^u / e^u(rim) = (r / 1)^(-1/6) (1 + r^2) / 2 on the unit stereographic disk.
        let at = |r2: f64| r2.powf(-1.0 / 12.0) * (1.0 + r2) / 2.0;
        1.0 / at(1.0 / 11.0)
    };
    assert!(
        (ratio - expected).abs() < 0.03,
        "{ratio} against {expected}"
    );
    let lattice = &report["cone_lattice"];
    assert!(
        (number(&lattice["scale_ratio_lattice"]) / ratio - 1.0).abs() < 0.03,
        "{lattice}"
    );
    assert_eq!(report["flattening"]["method"], "boundary_first_with_cones");
    assert_eq!(report["input"]["kind"], "disk");
    let cone = &report["cones"]["cones"][0];
    assert_eq!(cone["angle_deg"], 300.0);
    assert!(
        (number(&cone["position_mm"][2]) - 50.0).abs() < 1e-9,
        "{cone}"
    );
    assert!((number(&cone["snap_distance_mm"]) - 2.0).abs() < 1e-9);
    // The cut runs from the pole down a meridian: a quarter of a great circle.
    let seam = number(&report["cones"]["seam_length_mm"]);
    assert!((seam / (PI * 25.0) - 1.0).abs() < 0.01, "{seam}");
    assert_eq!(lattice["cone_degrees"], serde_json::json!([5]));
    assert_eq!(lattice["seam_turns_deg"], serde_json::json!([60.0]));
    assert_eq!(lattice["joinable_closed"], false);
    assert_eq!(number(&lattice["seam_gap_deployed_max_mm"]), 0.0);
    let seam_figures = &lattice["seams"][0];
    assert_eq!(
        number(&seam_figures["deployed_gap_max_mm"]),
        0.0,
        "{seam_figures}"
    );
    assert!(
        number(&seam_figures["rest_gap_min_mm"]) > 0.1,
        "{seam_figures}"
    );
    assert!(
        warnings_of(&report)
            .iter()
            .any(|w| w.contains("cannot be joined while the sheet is closed")),
        "{:?}",
        warnings_of(&report)
    );
    assert_eq!(report["verified"], true, "{}", report["simulation"]);
    assert!(d.verification.verified);
    assert_eq!(report["refinement"]["stopped"], "not_needed");

    // The sheet: every seam vertex in exactly one triangle, its partner deployed at the same
    // point and apart at rest; the pattern tags both copies and drills both.
    let linkage = json_artifact(&d.artifacts, "linkage.json");
    let seams = linkage["seams"].as_array().unwrap();
    let pairs = number(&lattice["seam_pairs"]) as usize;
    assert!(
        pairs >= 10 && seams.len() == pairs,
        "{pairs} {}",
        seams.len()
    );
    let triangles = linkage["triangles"].as_array().unwrap();
    let deployed = linkage["vertices_deployed"].as_array().unwrap();
    let rest = linkage["vertices_rest"].as_array().unwrap();
    let mut uses = vec![0usize; deployed.len()];
    for t in triangles {
        for v in t.as_array().unwrap() {
            uses[v.as_u64().unwrap() as usize] += 1;
        }
    }
    let point = |list: &[Value], v: usize| -> Vec<f64> {
        list[v].as_array().unwrap().iter().map(number).collect()
    };
    for s in seams {
        let [a, b] = [0, 1].map(|k| s[k].as_u64().unwrap() as usize);
        assert_eq!((uses[a], uses[b]), (1, 1), "{s}");
        assert_eq!(point(deployed, a), point(deployed, b), "{s}");
        let (ra, rb) = (point(rest, a), point(rest, b));
        let apart = ((ra[0] - rb[0]).powi(2) + (ra[1] - rb[1]).powi(2)).sqrt();
        assert!(apart > 0.1, "seam {s} at rest {apart} mm apart");
    }
    // One seam path, from the cone, with every pair in joining order.
    let paths = linkage["seam_paths"].as_array().unwrap();
    assert_eq!(paths.len(), 1, "{paths:?}");
    assert_eq!(paths[0]["kind"], "cone");
    assert_eq!(paths[0]["cones"], serde_json::json!([0]));
    assert_eq!(
        paths[0]["pairs"],
        serde_json::json!((0..pairs).collect::<Vec<_>>())
    );
    let rotation = number(&paths[0]["rotation_deg"]);
    assert!(rotation == 60.0 || rotation == 300.0, "{rotation}");
    assert_eq!(paths[0]["joinable_closed"], false);
    assert!(paths[0]["rest_period_mm"].is_null());
    // Ordered along the seam from the cone: each pair farther from the pole than the last.
    let pole = [0.0, 0.0, 50.0];
    let from_pole: Vec<f64> = seams
        .iter()
        .map(|s| {
            let p = point(deployed, s[0].as_u64().unwrap() as usize);
            (0..3).map(|k| (p[k] - pole[k]).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    assert!(from_pole.windows(2).all(|w| w[0] <= w[1]), "{from_pole:?}");
    let svg = std::str::from_utf8(crate::common::artifact(&d.artifacts, "pattern.svg")).unwrap();
    let dxf = String::from_utf8_lossy(crate::common::artifact(&d.artifacts, "pattern.dxf"));
    for k in [0, pairs - 1] {
        assert_eq!(svg.matches(&format!(">S{k}<")).count(), 2, "tag S{k}");
        let tag = format!("S{k}");
        assert_eq!(
            dxf.lines().filter(|l| l.trim() == tag).count(),
            2,
            "DXF tag {tag}"
        );
    }
    crate::common::gltf_validator::assert_valid(
        crate::common::artifact(&d.artifacts, "deployed.glb"),
        "hemisphere with a cone",
    );

    let again = design(&obj, Some("hemisphere.obj"), &params, &Monitor::silent()).unwrap();
    assert_same_artifacts(&d.artifacts, &again.artifacts);
}

/// A 240 degree cone opens a square, and near it the scale grows like r^(-1/3), so its
/// ratio grows as the lattice refines (memo 2.5): the hemisphere with a square cone at its
/// pole is infeasible at 2000 triangles and has a lower ratio at 100.
#[test]
fn a_square_cone_fits_only_coarse_lattices() {
    let obj = hemisphere();
    let ratio_at = |triangles: usize| {
        let a = analyze(
            &obj,
            Some("hemisphere.obj"),
            &pole_cone(240.0, triangles),
            &Monitor::silent(),
        )
        .unwrap();
        (
            a.report.surface.scale.ratio.unwrap(),
            a.report.feasible,
            a.report.warnings,
        )
    };
    let (coarse, _, _) = ratio_at(100);
    let (fine, feasible, warnings) = ratio_at(2000);
    assert!(fine > 1.2 * coarse, "{coarse} {fine}");
    assert!(!feasible);
    assert!(
        warnings.iter().any(|w| w.contains("240 degree cone")),
        "{warnings:?}"
    );
}

#[test]
fn cone_parameters_out_of_range_are_refused() {
    for (cones, says) in [
        (
            vec![cone_at([0.0; 3], 180.0)],
            "angle_deg must be 240 or 300",
        ),
        (
            vec![cone_at([0.0; 3], 270.0)],
            "angle_deg must be 240 or 300",
        ),
        (
            vec![cone_at([0.0; 3], 360.0)],
            "angle_deg must be 240 or 300",
        ),
        (
            vec![cone_at([f64::NAN, 0.0, 0.0], 300.0)],
            "three finite numbers",
        ),
        (vec![cone_at([0.0; 3], 300.0); 13], "at most 12"),
    ] {
        let params = DesignParams {
            cones,
            ..DesignParams::default()
        };
        let e = params.validate().unwrap_err();
        assert_eq!(e.field, "cones");
        assert!(e.reason.contains(says), "{e}");
        let Err(DesignError::Params(_)) = design(&hemisphere(), None, &params, &Monitor::silent())
        else {
            panic!("{says}: not refused as a parameter");
        };
    }
    // On the rim, two cones on one vertex, or five on a disk: refused naming `cones`.
    for cones in [
        vec![
            cone_at([0.0, 0.0, 50.0], 300.0),
            cone_at([20.0, 0.0, 45.0], 300.0),
            cone_at([-20.0, 0.0, 45.0], 300.0),
            cone_at([0.0, 20.0, 45.0], 300.0),
            cone_at([0.0, -20.0, 45.0], 300.0),
        ],
        vec![cone_at([50.0, 0.0, 0.0], 300.0)],
        vec![
            cone_at([0.0, 0.0, 50.0], 300.0),
            cone_at([0.0, 0.0, 51.0], 240.0),
        ],
    ] {
        let params = DesignParams {
            cones,
            ..DesignParams::default()
        };
        let e = analyze(&hemisphere(), None, &params, &Monitor::silent()).unwrap_err();
        assert_eq!(e.code(), "invalid_parameters", "{e}");
        assert!(e.to_string().contains("`cones`"), "{e}");
    }
    // A tube closes without cones.
    let tube = solver::input::tube::cylinder(1.5, 6.0, 48);
    let params = DesignParams {
        cones: vec![cone_at([1.5, 0.0, 3.0], 300.0)],
        ..DesignParams::default()
    };
    let e = analyze(
        &obj_bytes(&tube.positions, &tube.faces),
        None,
        &params,
        &Monitor::silent(),
    )
    .unwrap_err();
    assert_eq!(e.code(), "invalid_parameters", "{e}");
}

/// The hemisphere designed at 2000 triangles with `cones`: its report and linkage.json.
fn hemisphere_design_with(cones: Vec<ConeSpec>) -> (Value, Value) {
    let params = DesignParams {
        triangles_target: 2000,
        cones,
        ..DesignParams::default()
    };
    let d = design(
        &hemisphere(),
        Some("hemisphere.obj"),
        &params,
        &Monitor::silent(),
    )
    .unwrap();
    (
        json_artifact(&d.artifacts, "report.json"),
        json_artifact(&d.artifacts, "linkage.json"),
    )
}

/// The rest state has no overlapping and no mirrored triangle.
fn assert_no_overlaps(report: &Value) {
    let q = &report["quality"];
    assert_eq!(
        (q["overlapping_pairs"].as_u64(), q["mirrored"].as_u64()),
        (Some(0), Some(0))
    );
}

/// Two 300 degree cones 35 degrees either side of the hemisphere's pole: the lattice's
/// spacing is chosen so that both cone images are nodes (the second a lattice vector from
/// the first), each cut to the rim is a seam of its own, turning one way at one cone and the
/// other way at the other, and the quotient lattice is a disk with exactly two pentagons
/// (the two cuts run along a symmetry line of the mesh, through lattice nodes and face
/// centroids, which the identification must take as on the cut).
#[test]
fn two_cones_are_both_lattice_nodes_and_each_cut_is_a_seam() {
    let (s, c) = (
        50.0 * 35f64.to_radians().sin(),
        50.0 * 35f64.to_radians().cos(),
    );
    let (report, linkage) = hemisphere_design_with(vec![
        cone_at([s, 0.0, c], 300.0),
        cone_at([-s, 0.0, c], 300.0),
    ]);
    let lattice = &report["cone_lattice"];
    assert_eq!(
        lattice["cone_degrees"],
        serde_json::json!([5, 5]),
        "{lattice}"
    );
    assert_eq!(
        lattice["seam_turns_deg"],
        serde_json::json!([60.0, 300.0]),
        "{lattice}"
    );
    assert_eq!(number(&lattice["seam_gap_deployed_max_mm"]), 0.0);
    // The spacing is quantised to make the second cone a node: within half a step of the
    // target's.
    let ratio = number(&report["scale"]["ratio"]);
    assert!(ratio < 1.8, "{ratio}");
    // Two cuts from 35 degrees off the pole to the rim, each 55 degrees of a great circle
    // (as edge paths along the mesh's chords, a little shorter).
    let seam = number(&report["cones"]["seam_length_mm"]);
    let expected = 2.0 * 50.0 * 55f64.to_radians();
    assert!((seam / expected - 1.0).abs() < 0.02, "{seam} {expected}");
    let paths = linkage["seam_paths"].as_array().unwrap();
    assert_eq!(paths.len(), 2, "{paths:?}");
    let covered: usize = paths
        .iter()
        .map(|p| p["pairs"].as_array().unwrap().len())
        .sum();
    assert_eq!(covered, linkage["seams"].as_array().unwrap().len());
    // The check runs to an equilibrium; how close it comes is the README's finding.
    assert_eq!(
        report["simulation"]["converged"], true,
        "{}",
        report["simulation"]
    );
    assert_no_overlaps(&report);
}

/// Three 300 degree cones on the hemisphere, 28 to 35 degrees off its pole: the lattice
/// makes the first two nodes, and the third is snapped to its nearest node (at most
/// a spacing over sqrt 3 away) with the map bent to follow, so every cut is still a lattice
/// symmetry and the quotient lattice has three pentagons.
#[test]
fn a_third_cone_on_a_disk_is_snapped_to_a_lattice_node() {
    // Placed off any symmetry, so that the third image is not a node already.
    let cones = [(0.0, 35.0), (120.0, 35.0), (230.0, 28.0)]
        .into_iter()
        .map(|(azimuth, polar): (f64, f64)| {
            let (phi, theta) = (azimuth.to_radians(), polar.to_radians());
            cone_at(
                [
                    50.0 * theta.sin() * phi.cos(),
                    50.0 * theta.sin() * phi.sin(),
                    50.0 * theta.cos(),
                ],
                300.0,
            )
        })
        .collect();
    let (report, _) = hemisphere_design_with(cones);
    let lattice = &report["cone_lattice"];
    assert_eq!(
        lattice["cone_degrees"],
        serde_json::json!([5, 5, 5]),
        "{lattice}"
    );
    let shift = number(&lattice["snap"]["cone_shift_max_spacings"]);
    assert!(shift > 1e-3 && shift <= 1.0 / 3f64.sqrt() + 1e-9, "{shift}");
    assert_eq!(number(&lattice["seam_gap_deployed_max_mm"]), 0.0);
    assert_eq!(
        report["simulation"]["converged"], true,
        "{}",
        report["simulation"]
    );
    assert_no_overlaps(&report);
}

/// `"cones": "auto"` places a 300 degree cone where the scale is smallest, which on a
/// hemisphere is its pole: the same design as the user's pole cone. On a surface that is
/// feasible already it places none.
#[test]
fn automatic_cones_find_the_hemispheres_pole_and_leave_a_feasible_dome_alone() {
    let auto = DesignParams {
        triangles_target: 2000,
        cones_auto: true,
        ..DesignParams::default()
    };
    let a = analyze(
        &hemisphere(),
        Some("hemisphere.obj"),
        &auto,
        &Monitor::silent(),
    )
    .unwrap();
    let report = serde_json::to_value(&a.report).unwrap();
    assert!(a.report.feasible, "{:?}", a.report.warnings);
    let cones = &report["cones"];
    assert_eq!(cones["automatic"], true);
    assert_eq!(cones["cones"].as_array().unwrap().len(), 1, "{cones}");
    let p: Vec<f64> = cones["cones"][0]["position_mm"]
        .as_array()
        .unwrap()
        .iter()
        .map(number)
        .collect();
    // Within a few mesh edges of the pole: the least scale of the plain map is there.
    let off_axis = (p[0] * p[0] + p[1] * p[1]).sqrt();
    assert!(off_axis < 3.0 && p[2] > 49.0, "{p:?}");
    let ratio = number(&report["scale"]["ratio"]);
    assert!(ratio < 1.55, "{ratio}");

    let dome = solver::corpus::sphere_cap(50.0, std::f64::consts::FRAC_PI_3, 24);
    let a = analyze(
        &obj_bytes(&dome.positions, &dome.faces),
        Some("dome.obj"),
        &auto,
        &Monitor::silent(),
    )
    .unwrap();
    assert!(a.report.feasible);
    assert!(a.report.surface.cones.is_none());
    // Both at once is refused.
    let both = DesignParams {
        cones: vec![cone_at([0.0, 0.0, 50.0], 300.0)],
        ..auto
    };
    assert_eq!(both.validate().unwrap_err().field, "cones");
}

/// A semi-spheroid 70 mm tall on a 50 mm disk has a scale ratio of 3; automatic cones make
/// it feasible with two, one at the pole and one near it, each cut to the rim on its own
/// (a cut that ran into the pole cone's would split that cone in two), and the design
/// deploys within the limit.
#[test]
fn a_tall_dome_designs_with_two_automatic_cones() {
    let mut mesh = solver::corpus::sphere_cap(50.0, FRAC_PI_2, 40);
    for p in &mut mesh.positions {
        p.z *= 1.4;
    }
    let obj = obj_bytes(&mesh.positions, &mesh.faces);
    let plain = DesignParams {
        triangles_target: 2000,
        ..DesignParams::default()
    };
    let a = analyze(&obj, Some("tall.obj"), &plain, &Monitor::silent()).unwrap();
    assert!(!a.report.feasible);
    assert!(a.report.surface.scale.ratio.unwrap() > 2.5);
    let auto = DesignParams {
        cones_auto: true,
        ..plain
    };
    let d = design(&obj, Some("tall.obj"), &auto, &Monitor::silent()).unwrap();
    let report = json_artifact(&d.artifacts, "report.json");
    assert!(number(&report["scale"]["ratio"]) < 1.8);
    assert_eq!(report["cones"]["cones"].as_array().unwrap().len(), 2);
    assert_eq!(
        report["cone_lattice"]["cone_degrees"],
        serde_json::json!([5, 5]),
        "{}",
        report["cone_lattice"]
    );
    assert_eq!(report["verified"], true, "{}", report["simulation"]);
}
