//! Part one of the pipeline after validation: orientation, curvature summary, feasibility repair, flattening (a disk by BFF, a tube to a periodic strip) and the scale verdict.

pub mod annulus;
pub mod cones;
pub mod feasibility;
pub mod flatten;
pub mod orientation;
pub mod remesh;
pub mod repair;

use crate::analysis::annulus::{PeriodicFlattening, periodic_flattening};
use crate::analysis::cones::{
    ConeError, ConeFlattening, automatic_cones, away_from_cones, closed_automatic_cones,
    cone_flattening,
};
use crate::analysis::feasibility::{ScaleVerdict, scale_verdict};
use crate::analysis::flatten::{
    Flattening, MapDistortion, boundary_first_flattening, map_distortion,
};
use crate::analysis::orientation::{Oriented, hanging_check, oriented_mesh};
use crate::analysis::remesh::{
    ANGLE_MIN_DEG, RemeshOutcome, RemeshReport, TriangleShape, edge_length_for, remeshed,
};
use crate::analysis::repair::{RepairReport, repaired_surface};
use crate::error::DesignError;
use crate::mesh::TriMesh;
use crate::mesh::operators::{
    cotan_laplacian, gaussian_curvature, mean_curvature_signed, mixed_area_mass,
};
use crate::mesh::topology::{Topology, topology};
use crate::params::{Deployment, DesignParams};
use crate::progress::{Monitor, Stage};
use std::time::Instant;

/// Curvature figures of a surface over its interior vertices (boundary values of the discrete
/// operators are not curvatures of the surface), per mm and per mm^2.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct CurvatureSummary {
    pub mean_min: f64,
    pub mean_max: f64,
    /// Area-weighted mean of H.
    pub mean_mean: f64,
    /// Pointwise Gaussian curvature (angle defect over the mixed area).
    pub gaussian_min: f64,
    pub gaussian_max: f64,
    /// Total interior angle defect over the interior vertex area.
    pub gaussian_mean: f64,
    /// Surface area in mm^2.
    pub area: f64,
    /// Interior vertices with H <= 0 (the ones inflation cannot realise).
    pub vertices_nonpositive_mean: usize,
}

/// Wall-clock seconds spent in each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimings {
    pub orient_s: f64,
    pub remesh_s: f64,
    pub curvature_s: f64,
    pub repair_s: f64,
    pub flatten_s: f64,
    pub scale_s: f64,
}

/// Everything part one learns about a surface, and the surfaces it produces.
#[derive(Clone, Debug)]
pub struct AnalysisResult {
    /// Scale verdict feasible and H >= epsilon reached (or, with repair off, H > 0 already).
    pub feasible: bool,
    pub flipped: bool,
    pub total_mean_curvature: f64,
    /// Present when the remeshing is enabled and the surface is a disk.
    pub remesh: Option<RemeshReport>,
    /// Curvature of the oriented (and remeshed) input, before repair.
    pub curvature: CurvatureSummary,
    /// Present when repair is enabled.
    pub repair: Option<RepairReport>,
    /// True when every interior vertex of `mesh` has positive mean curvature.
    pub curvature_feasible: bool,
    /// The oriented, remeshed and repaired target surface (`target.obj`).
    pub mesh: TriMesh,
    /// The vertex positions of `mesh` before the repair (the repair keeps the connectivity, so
    /// vertex i here is vertex i of `mesh`).
    pub unrepaired_positions: Vec<glam::DVec3>,
    pub topology: Topology,
    /// The flat map of `mesh` with its log conformal scale; for a tube, each vertex's position
    /// in the periodic strip before the cut (the strip itself is `periodic`).
    pub flattening: Flattening,
    /// A tube's periodic strip; None for a disk.
    pub periodic: Option<PeriodicFlattening>,
    /// A disk with cones, cut open and flattened; None without cones.
    pub cones: Option<ConeFlattening>,
    /// The cones were placed automatically (`cones: "auto"`).
    pub cones_automatic: bool,
    /// The scale verdict left out vertices this close to a cone's image (flat mm; 0 without
    /// cones).
    pub scale_excluded_radius_mm: f64,
    pub distortion: MapDistortion,
    pub scale: ScaleVerdict,
    pub timings: StageTimings,
    pub warnings: Vec<String>,
}

/// Curvature figures of `mesh` over its interior vertices.
pub fn curvature_summary(mesh: &TriMesh, topology: &Topology) -> CurvatureSummary {
    let mass = mixed_area_mass(mesh);
    let h = mean_curvature_signed(mesh, topology, &cotan_laplacian(mesh), &mass);
    let k = gaussian_curvature(mesh, topology);
    let boundary = topology.boundary_vertex_flags(mesh.n_vertices());
    let interior: Vec<usize> = (0..mesh.n_vertices())
        .filter(|&v| !boundary[v] && mass[v] > 0.0)
        .collect();
    let fold = |values: &mut dyn Iterator<Item = f64>| {
        values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
    };
    let (mean_min, mean_max) = fold(&mut interior.iter().map(|&v| h[v]));
    let (gaussian_min, gaussian_max) = fold(&mut interior.iter().map(|&v| k[v] / mass[v]));
    let interior_area: f64 = interior.iter().map(|&v| mass[v]).sum();
    let ratio = |x: f64| {
        if interior_area > 0.0 {
            x / interior_area
        } else {
            0.0
        }
    };
    CurvatureSummary {
        mean_min,
        mean_max,
        mean_mean: ratio(interior.iter().map(|&v| h[v] * mass[v]).sum()),
        gaussian_min,
        gaussian_max,
        gaussian_mean: ratio(interior.iter().map(|&v| k[v]).sum()),
        area: mesh.total_area(),
        vertices_nonpositive_mean: interior.iter().filter(|&&v| h[v] <= 0.0).count(),
    }
}

/// Runs part one on a validated disk or tube: orientation, curvature summary, repair (if
/// enabled), the flattening (Boundary First Flattening for a disk, the periodic strip of
/// `annulus` for a tube, whose rims develop as `params.tube_ends` says) and the scale verdict,
/// timing each stage.
pub fn analysis(
    mesh: &TriMesh,
    topology: &Topology,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<AnalysisResult, DesignError> {
    let mut timings = StageTimings::default();
    let mut warnings = Vec::new();

    let clock = Instant::now();
    monitor.check()?;
    monitor.report(Stage::Orient, 0.0, None, None);
    let oriented = oriented_mesh(mesh, topology, params.orientation)?;
    if params.deployment == Deployment::Gravity {
        hanging_check(&oriented.mesh)?;
    }
    timings.orient_s = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    monitor.check()?;
    // A tube keeps its own triangles: its rims and period are measured on them (a stent
    // description's mesh is generated clean), and remeshing along two rims is not yet tested.
    let (oriented, remesh) = if params.remesh && oriented.topology.boundary_loops.len() == 1 {
        let (mesh, report) = input_remeshed(oriented, params.triangles_target, &mut warnings);
        (mesh, Some(report))
    } else {
        (oriented, None)
    };
    monitor.report(Stage::Orient, 1.0, None, None);
    timings.remesh_s = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    monitor.check()?;
    let curvature = curvature_summary(&oriented.mesh, &oriented.topology);
    timings.curvature_s = clock.elapsed().as_secs_f64();

    let unrepaired_positions = oriented.mesh.positions.clone();
    let clock = Instant::now();
    let (target, repair) = if params.repair.enabled {
        let repaired =
            repaired_surface(&oriented.mesh, &oriented.topology, &params.repair, monitor)?;
        if !repaired.report.converged {
            warnings.push(format!(
                "the repair did not reach mean curvature >= epsilon everywhere ({}: {} vertices below, smallest H {:.3e}, wanted {:.3e}); inflation may not reach the target there",
                repaired.report.stop.code(),
                repaired.report.vertices_below_epsilon,
                repaired.report.h_min_after,
                repaired.report.epsilon_abs
            ));
        }
        (repaired.mesh, Some(repaired.report))
    } else {
        (oriented.mesh, None)
    };
    timings.repair_s = clock.elapsed().as_secs_f64();
    let curvature_feasible = match &repair {
        Some(r) => r.converged,
        None => {
            let ok = curvature.vertices_nonpositive_mean == 0;
            if !ok {
                warnings.push(format!(
                    "{} interior vertices have mean curvature <= 0 and repair is off; inflation cannot realise those regions",
                    curvature.vertices_nonpositive_mean
                ));
            }
            ok
        }
    };

    let clock = Instant::now();
    monitor.check()?;
    let is_tube = oriented.topology.boundary_loops.len() == 2;
    if is_tube && (!params.cones.is_empty() || params.cones_auto) {
        return Err(ConeError::Tube.into());
    }
    let is_closed = oriented.topology.boundary_loops.is_empty();
    // A closed surface always has cones (Gauss-Bonnet): the user's, else automatic ones. On a
    // disk automatic cones go only where the surface needs them: none when the plain
    // flattening is feasible already, which is then the one used.
    let (plain, with_cones) = if is_tube {
        (None, None)
    } else if is_closed {
        let listed = if params.cones.is_empty() {
            closed_automatic_cones(&target, &oriented.topology, monitor)?
        } else {
            params.cones.clone()
        };
        let cut = cone_flattening(&target, &oriented.topology, &listed, monitor)?;
        (None, Some(cut))
    } else if params.cones_auto {
        let plain = boundary_first_flattening(&target, &oriented.topology, monitor)?;
        let (with_cones, _) = automatic_cones(
            &target,
            &oriented.topology,
            &plain.log_scale,
            params.scale_ratio_max,
            params.triangles_target,
            monitor,
        )?;
        (Some(plain), with_cones)
    } else if !params.cones.is_empty() {
        let cut = cone_flattening(&target, &oriented.topology, &params.cones, monitor)?;
        (None, Some(cut))
    } else {
        (None, None)
    };
    let (flattening, periodic, cones, distortion) = if is_tube {
        let strip = periodic_flattening(&target, &oriented.topology, params.tube_ends, monitor)?;
        let distortion = map_distortion(&strip.cut_mesh, &strip.positions);
        let flattening = Flattening {
            positions: strip.positions[..target.n_vertices()].to_vec(),
            log_scale: strip.log_scale.clone(),
        };
        (flattening, Some(strip), None, distortion)
    } else if let Some(cut) = with_cones {
        let distortion = map_distortion(&cut.cut_mesh, &cut.positions);
        let flattening = Flattening {
            positions: cut.positions[..target.n_vertices()].to_vec(),
            log_scale: cut.log_scale.clone(),
        };
        (flattening, None, Some(cut), distortion)
    } else {
        let flattening = match plain {
            Some(plain) => plain,
            None => boundary_first_flattening(&target, &oriented.topology, monitor)?,
        };
        let distortion = map_distortion(&target, &flattening.positions);
        (flattening, None, None, distortion)
    };
    if distortion.flipped_triangles > 0 {
        warnings.push(format!(
            "{} triangles are flipped in the flat map",
            distortion.flipped_triangles
        ));
    }
    timings.flatten_s = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    // Around a cone the scale follows the mesh's resolution, not the surface; the lattice's
    // first ring sits a spacing away, so the verdict leaves out half a spacing round each.
    let scale_excluded_radius_mm = cones
        .as_ref()
        .map_or(0.0, |c| 0.5 * c.spacing_target(params.triangles_target));
    let counted = cones
        .as_ref()
        .map_or_else(Vec::new, |c| away_from_cones(c, scale_excluded_radius_mm));
    let scale = scale_verdict(
        &target,
        &flattening.log_scale,
        &counted,
        params.scale_ratio_max,
    );
    if !scale.feasible {
        let remedy = if cones.is_none() && !is_tube {
            // Whether automatic cones would help, and how many: the question a user asks next.
            // With `"auto"` asked for and no cone kept, the answer is known already.
            let (auto, ratio) = if params.cones_auto {
                (None, scale.ratio)
            } else {
                automatic_cones(
                    &target,
                    &oriented.topology,
                    &flattening.log_scale,
                    params.scale_ratio_max,
                    params.triangles_target,
                    monitor,
                )?
            };
            let placed = auto.map_or(0, |c| c.cones.len());
            let automatic = if placed == 0 {
                "automatic cones would not lower it".to_string()
            } else if ratio <= params.scale_ratio_max {
                format!(
                    "automatic cones (`\"cones\": \"auto\"`) make it feasible with {placed} cone{} (ratio {ratio:.3})",
                    if placed == 1 { "" } else { "s" }
                )
            } else {
                format!(
                    "automatic cones (`\"cones\": \"auto\"`) lower it to {ratio:.3} with {placed} cones, still above the limit"
                )
            };
            format!(
                "a cone (parameter `cones`, 300 degrees) where the scale is smallest, near vertex {}, or a smaller surface would reduce it; {automatic}",
                scale.u_min_at.vertex
            )
        } else {
            // Near a cone of defect d sixths the scale goes like r^(-d/6), so the ratio grows
            // as the lattice refines, fastest round a square (d = 2).
            "near a cone the scale grows as the lattice refines (like r^(-1/6) round a 300 \
             degree cone, r^(-1/3) round a 240 degree cone): a 240 degree cone fits only \
             coarse lattices, so use a 300 degree cone, fewer triangles, or move the cones"
                .to_string()
        };
        warnings.push(format!(
            "the conformal scale ratio {:.3} exceeds the limit {:.3}: lengths must grow from vertex {} to vertex {}; {remedy}",
            scale.ratio, scale.ratio_max, scale.u_max_at.vertex, scale.u_min_at.vertex
        ));
    }
    timings.scale_s = clock.elapsed().as_secs_f64();

    Ok(AnalysisResult {
        feasible: scale.feasible && curvature_feasible && distortion.flipped_triangles == 0,
        flipped: oriented.flipped,
        total_mean_curvature: oriented.total_mean_curvature,
        remesh,
        curvature,
        repair,
        curvature_feasible,
        mesh: target,
        unrepaired_positions,
        topology: oriented.topology,
        flattening,
        periodic,
        cones,
        cones_automatic: params.cones_auto || (is_closed && params.cones.is_empty()),
        scale_excluded_radius_mm,
        distortion,
        scale,
        timings,
        warnings,
    })
}

/// The oriented input remeshed for `triangles_target` linkage triangles, with the report. An
/// input that is well shaped already is kept (`TriangleShape::well_shaped`). A remeshing that
/// changed the surface's topology (which the remesher's safety checks should prevent) or
/// pinched a triangle (`ANGLE_MIN_DEG`) is not used: the input is kept as it was, and a warning
/// says why and where.
fn input_remeshed(
    oriented: Oriented,
    triangles_target: usize,
    warnings: &mut Vec<String>,
) -> (Oriented, RemeshReport) {
    let length = edge_length_for(&oriented.mesh, triangles_target);
    let shape = TriangleShape::of(&oriented.mesh);
    let kept = |oriented: Oriented, outcome| {
        let report = RemeshReport::new(
            outcome,
            length,
            (&oriented.mesh, &shape),
            (&oriented.mesh, &shape),
        );
        (oriented, report)
    };
    if shape.well_shaped() {
        return kept(oriented, RemeshOutcome::WellShaped);
    }
    let mesh = remeshed(&oriented.mesh, length);
    let shape_after = TriangleShape::of(&mesh);
    let before = &oriented.topology;
    let same = topology(&mesh).ok().filter(|t| {
        t.boundary_loops.len() == before.boundary_loops.len()
            && t.euler_characteristic() == before.euler_characteristic()
            && t.n_vertices_referenced == mesh.n_vertices()
    });
    let (angle, at) = (shape_after.angle_min_deg, shape_after.angle_min_at);
    let refusal = match same {
        None => "changed the surface's topology".to_string(),
        Some(_) if angle < ANGLE_MIN_DEG && angle < shape.angle_min_deg => format!(
            "left a triangle with a {angle:.2} degree angle at [{:.3}, {:.3}, {:.3}] mm, smaller than the input's smallest ({:.2} degrees)",
            at.x, at.y, at.z, shape.angle_min_deg
        ),
        Some(topology) => {
            let report = RemeshReport::new(
                RemeshOutcome::Remeshed,
                length,
                (&oriented.mesh, &shape),
                (&mesh, &shape_after),
            );
            let remeshed = Oriented {
                mesh,
                topology,
                ..oriented
            };
            return (remeshed, report);
        }
    };
    warnings.push(format!(
        "the isotropic remeshing {refusal}, so the input's own {} triangles were used; the design may depend on how they were cut",
        oriented.mesh.n_faces()
    ));
    kept(oriented, RemeshOutcome::Rejected)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;
    use crate::mesh::operators::tests::test_obj;
    use crate::mesh::topology::topology;
    use crate::report::AnalysisReport;
    use serde_json::Value;

    #[test]
    fn a_shallow_cap_is_feasible_and_the_report_has_the_fixed_keys() {
        let mesh = corpus::sphere_cap(1.0, 0.7, 10).flipped();
        let result = analysis(
            &mesh,
            &topology(&mesh).unwrap(),
            &DesignParams::default(),
            &Monitor::silent(),
        )
        .unwrap();
        let report = serde_json::to_value(AnalysisReport::of(&result, Vec::new())).unwrap();
        assert!(result.flipped && result.feasible, "{report}");
        assert_eq!(result.repair.unwrap().vertices_moved, 0);
        for key in [
            "feasible",
            "scale_ratio",
            "timings_s",
            "curvature",
            "repair",
            "scale",
        ] {
            assert!(report.get(key).is_some(), "{key}");
        }
        for key in ["repair", "flatten"] {
            assert!(
                report["timings_s"][key].as_f64().is_some_and(|t| t >= 0.0),
                "{key}"
            );
        }
        assert_eq!(report["feasible"], Value::Bool(true));
        assert_eq!(result.flattening.positions.len(), result.mesh.n_vertices());
        // Its rings of triangles are well shaped already.
        assert_eq!(result.remesh.unwrap().outcome, RemeshOutcome::WellShaped);
    }

    #[test]
    fn the_hemisphere_is_infeasible_at_the_default_limit() {
        let mesh = test_obj("hemisphere.obj");
        let result = analysis(
            &mesh,
            &topology(&mesh).unwrap(),
            &DesignParams::default(),
            &Monitor::silent(),
        )
        .unwrap();
        assert!(!result.feasible);
        assert!(
            (result.scale.ratio - 2.0).abs() < 0.05,
            "{}",
            result.scale.ratio
        );
        assert!(!result.warnings.is_empty());
    }

    #[test]
    fn a_cancelled_run_reports_cancelled() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let monitor = Monitor::new(&|_| {}, &flag);
        let mesh = corpus::paraboloid_dome(1.0, 0.5, 4);
        let err = analysis(
            &mesh,
            &topology(&mesh).unwrap(),
            &DesignParams::default(),
            &monitor,
        )
        .unwrap_err();
        assert_eq!(err.code(), "cancelled");
    }
}
