//! Lattice, lift, Kagome linkage, deployed-state and rest-state optimisation as one function, with timings and quality figures.

use crate::analysis::annulus::PeriodicFlattening;
use crate::error::DesignError;
use crate::linkage::cones::ConeFigures;
use crate::linkage::deployed::{Optimize3dReport, deployed_positions};
use crate::linkage::kagome::{Kagome, kagome_linkage};
use crate::linkage::lattice::{Lattice, triangle_lattice};
use crate::linkage::lift::{FlatLocator, lifted_points};
use crate::linkage::periodic::{
    Chirality, periodic_lattice, periodic_placement, quotient_kagome, unfolded_sheet,
};
use crate::linkage::quality::{coverage_spacings, equilateral_errors, mean_edge_length};
use crate::linkage::rest::{Rest2dReport, placed_rest_positions, rest_positions};
use crate::linkage::sizes::{SizeRatios, conformal_sides, lattice_face_corners, size_ratios};
use crate::linkage::{Linkage, SeamKind, SeamPath};
use crate::mesh::TriMesh;
use crate::mesh::closest_point::SurfaceIndex;
use crate::mesh::topology::topology;
use crate::params::DesignParams;
use crate::progress::{Monitor, Stage};
use crate::targets::EQUILATERAL_ERROR_MAX;
use glam::{DVec2, DVec3};
use std::time::Instant;

/// Wall time of each stage in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkageTimings {
    pub lattice_s: f64,
    pub lift_s: f64,
    pub optimize_3d_s: f64,
    pub optimize_2d_s: f64,
}

/// Every quality figure of the linkage stages, for tests and `report.json`'s `quality`
/// (serde_json writes a figure that is not finite as `null`, so the schema lets each real
/// figure be `null`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct LinkageQuality {
    pub triangles: usize,
    pub openings: usize,
    pub vertices: usize,
    pub anchors: usize,
    /// Lattice edge length in the flat domain.
    #[schema(nullable)]
    pub lattice_spacing_flat: f64,
    /// Max (longest - shortest) / mean side over deployed triangles.
    #[schema(nullable)]
    pub equilateral_error: f64,
    /// Where that maximum is.
    pub equilateral_worst: EquilateralSite,
    /// Max distance of an opening vertex from its fitted circle over the mean edge length.
    #[schema(nullable)]
    pub cocircularity_error: f64,
    /// Max distance of a deployed vertex from the target over the bbox diagonal.
    #[schema(nullable)]
    pub surface_distance: f64,
    /// Max distance of a target vertex from the nearest linkage vertex, in deployed lattice
    /// spacings (twice the mean deployed triangle side).
    #[schema(nullable)]
    pub coverage_spacings: f64,
    pub iterations_3d: usize,
    pub converged_3d: bool,
    #[schema(nullable)]
    pub energy_3d: f64,
    pub accelerations_rejected_3d: usize,
    /// Constant lattice spacing H of the rest state's initial guess, in mm.
    #[serde(rename = "rest_spacing_mm")]
    #[schema(nullable)]
    pub rest_spacing: f64,
    /// Shortest and longest mean side of a deployed triangle, in mm.
    #[serde(rename = "side_min_mm")]
    #[schema(nullable)]
    pub side_min: f64,
    #[serde(rename = "side_max_mm")]
    #[schema(nullable)]
    pub side_max: f64,
    /// Max |rest - deployed| / deployed over triangle edges.
    #[schema(nullable)]
    pub rest_edge_error: f64,
    pub overlapping_pairs: usize,
    pub mirrored: usize,
    pub iterations_2d: usize,
    pub converged_2d: bool,
    #[schema(nullable)]
    pub energy_2d: f64,
    /// Deployed side of every triangle over its conformal side (`linkage::sizes`).
    #[serde(rename = "size_ratio")]
    pub sizes: SizeRatios,
}

/// The triangle with the largest equilateral error, and how it sits on the target.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct EquilateralSite {
    pub triangle: usize,
    /// The triangle's deployed centroid, in mm.
    pub position_mm: [f64; 3],
    /// Distance from the centroid to the target's boundary, in mm (infinite, written `null`,
    /// for a surface without one).
    #[schema(nullable)]
    pub boundary_distance_mm: f64,
    /// The triangle's mean deployed side, in mm.
    pub side_mm: f64,
    /// Triangles whose error exceeds the target (`targets::EQUILATERAL_ERROR_MAX`).
    pub triangles_over_target: usize,
}

/// The linkage and everything measured while making it.
#[derive(Clone, Debug)]
pub struct LinkageDesign {
    pub linkage: Linkage,
    pub lattice: Lattice,
    pub timings: LinkageTimings,
    pub optimize_3d: Optimize3dReport,
    pub rest_2d: Rest2dReport,
    pub quality: LinkageQuality,
    /// The side the conformal map gives each triangle, in mm (`linkage::sizes`).
    pub conformal_sides: Vec<f64>,
    /// How the lattice closes around a tube; None for a disk.
    pub periodic: Option<PeriodicFigures>,
    /// How the lattice sits on a disk's cones; None without cones.
    pub cones: Option<ConeFigures>,
    /// The lattice edge (its two lattice vertices) each linkage vertex sits on, for a disk;
    /// empty for a tube, whose sheet repeats the seam's vertices.
    pub vertex_lattice_edge: Vec<[usize; 2]>,
}

/// The lattice of a tube: its chirality, spacing and period, flat and at rest.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriodicFigures {
    pub chirality: Chirality,
    /// Lattice spacing in the flat strip, and what `triangles_target` asked for.
    pub spacing_flat: f64,
    pub spacing_target_flat: f64,
    /// The period in the flat strip and in the rest state (along +x), in mm.
    pub period_flat: DVec2,
    pub period_rest: DVec2,
    /// The periodic linkage's vertex count (the sheet has one more per seam pair).
    pub vertices_periodic: usize,
    /// Largest distance between the two vertices of a seam pair in the deployed state and
    /// largest deviation of a rest pair from one period apart, both in mm.
    pub seam_gap_deployed_max: f64,
    pub seam_gap_rest_max: f64,
}

/// Designs the linkage for `target` (in mm) given its flattening `flat` (one flat position
/// per target vertex, same faces) and the flattening's log conformal scale per vertex (flat
/// length = e^u surface length).
pub fn linkage_design(
    target: &TriMesh,
    flat: &[DVec2],
    log_scale: &[f64],
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<LinkageDesign, DesignError> {
    let mut timings = LinkageTimings::default();
    monitor.check()?;
    monitor.report(Stage::Lattice, 0.0, None, None);
    let start = Instant::now();
    let locator = FlatLocator::new(target, flat)?;
    let lattice = triangle_lattice(
        target,
        flat,
        &locator,
        params.triangles_target,
        params.lattice_rotation_deg,
        monitor,
    )?;
    let kagome = kagome_linkage(&lattice)?;
    let conformal = conformal_sides(
        target,
        &locator,
        &lattice_face_corners(&lattice),
        lattice.spacing,
        log_scale,
    );
    timings.lattice_s = start.elapsed().as_secs_f64();

    let (deployed, report_3d) = lifted_and_deployed(
        target,
        target,
        &locator,
        &kagome,
        &conformal,
        params,
        monitor,
        &mut timings,
    )?;

    let start = Instant::now();
    let (rest, report_2d) = rest_positions(
        &kagome,
        &lattice,
        &deployed,
        params.pre_open,
        &params.solver,
        monitor,
    )?;
    timings.optimize_2d_s = start.elapsed().as_secs_f64();

    let quality = linkage_quality(
        target,
        &kagome,
        lattice.spacing,
        &deployed,
        &conformal,
        &report_3d,
        &report_2d,
    );
    let linkage = Linkage::new(
        params.deployment,
        deployed,
        rest,
        kagome.triangles,
        kagome.openings,
        kagome.anchors,
        Vec::new(),
    )?;
    Ok(LinkageDesign {
        linkage,
        lattice,
        timings,
        optimize_3d: report_3d,
        rest_2d: report_2d,
        quality,
        conformal_sides: conformal,
        periodic: None,
        cones: None,
        vertex_lattice_edge: kagome.vertex_edge,
    })
}

/// The linkage lifted from the flat domain through `flat_mesh` (the target itself, or its cut
/// open copy), then optimised to its deployed state on `target` (paper equation 2), timed.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lifted_and_deployed(
    target: &TriMesh,
    flat_mesh: &TriMesh,
    locator: &FlatLocator,
    kagome: &Kagome,
    conformal: &[f64],
    params: &DesignParams,
    monitor: &Monitor,
    timings: &mut LinkageTimings,
) -> Result<(Vec<DVec3>, Optimize3dReport), DesignError> {
    monitor.check()?;
    let start = Instant::now();
    let initial = lifted_points(flat_mesh, locator, &kagome.vertex_flat)?;
    let surface = SurfaceIndex::new(target);
    timings.lift_s = start.elapsed().as_secs_f64();
    monitor.report(Stage::Lattice, 1.0, None, None);

    let start = Instant::now();
    let deployed = deployed_positions(
        kagome,
        &initial,
        conformal,
        &surface,
        target.bbox_diagonal(),
        &params.solver,
        monitor,
    )?;
    timings.optimize_3d_s = start.elapsed().as_secs_f64();
    Ok(deployed)
}

/// The quality figures of a linkage from its stage reports.
pub(crate) fn linkage_quality(
    target: &TriMesh,
    kagome: &Kagome,
    lattice_spacing: f64,
    deployed: &[DVec3],
    conformal: &[f64],
    report_3d: &Optimize3dReport,
    report_2d: &Rest2dReport,
) -> LinkageQuality {
    let mean_edge = mean_edge_length(deployed, &kagome.triangles);
    let errors = equilateral_errors(deployed, &kagome.triangles);
    let worst = (0..errors.len())
        .reduce(|a, b| if errors[b] > errors[a] { b } else { a })
        .unwrap_or(0);
    let corners = kagome
        .triangles
        .get(worst)
        .map_or([DVec3::ZERO; 3], |t| t.map(|v| deployed[v]));
    let centroid = (corners[0] + corners[1] + corners[2]) / 3.0;
    let side = (0..3)
        .map(|k| corners[k].distance(corners[(k + 1) % 3]))
        .sum::<f64>()
        / 3.0;
    let equilateral_worst = EquilateralSite {
        triangle: worst,
        position_mm: centroid.to_array(),
        boundary_distance_mm: boundary_distance(target, centroid),
        side_mm: side,
        triangles_over_target: errors
            .iter()
            .filter(|&&e| e > EQUILATERAL_ERROR_MAX)
            .count(),
    };
    LinkageQuality {
        triangles: kagome.triangles.len(),
        openings: kagome.openings.len(),
        vertices: kagome.n_vertices(),
        anchors: kagome.anchors.len(),
        lattice_spacing_flat: lattice_spacing,
        equilateral_error: report_3d.equilateral_error,
        equilateral_worst,
        cocircularity_error: report_3d.cocircularity_error,
        surface_distance: report_3d.surface_distance,
        coverage_spacings: coverage_spacings(&target.positions, deployed, 2.0 * mean_edge),
        iterations_3d: report_3d.iterations,
        converged_3d: report_3d.converged,
        energy_3d: report_3d.phases.last().map_or(0.0, |r| r.energy_final),
        accelerations_rejected_3d: report_3d
            .phases
            .iter()
            .map(|r| r.accelerations_rejected)
            .sum(),
        rest_spacing: report_2d.spacing,
        side_min: report_2d.side_min,
        side_max: report_2d.side_max,
        rest_edge_error: report_2d.edge_error,
        overlapping_pairs: report_2d.overlapping_pairs,
        mirrored: report_2d.mirrored,
        iterations_2d: report_2d.iterations,
        converged_2d: report_2d.converged,
        energy_2d: report_2d.phases.last().map_or(0.0, |r| r.energy_final),
        sizes: size_ratios(deployed, &kagome.triangles, conformal),
    }
}

/// Distance from `p` to the nearest boundary edge of `mesh`, in mm; infinite when it has none
/// (or is not a manifold, which a designed target always is).
fn boundary_distance(mesh: &TriMesh, p: DVec3) -> f64 {
    let Ok(t) = topology(mesh) else {
        return f64::INFINITY;
    };
    t.boundary_loops
        .iter()
        .flat_map(|lp| (0..lp.len()).map(move |i| (lp[i], lp[(i + 1) % lp.len()])))
        .map(|(a, b)| {
            let (a, b) = (mesh.positions[a], mesh.positions[b]);
            let d = b - a;
            let t = ((p - a).dot(d) / d.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
            p.distance(a + t * d)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Designs the seamless periodic linkage of a tube `target` (in mm) from its periodic strip:
/// the quotient lattice with the period as a lattice vector, lifted through the cut mesh,
/// deployed on the uncut surface (no seam exists there), and laid flat as a periodic rest
/// state whose seam pairs lie exactly one rest period apart. The rim corners are free: a tube
/// has no anchors.
pub fn periodic_linkage_design(
    target: &TriMesh,
    flat: &PeriodicFlattening,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<LinkageDesign, DesignError> {
    let mut timings = LinkageTimings::default();
    monitor.check()?;
    monitor.report(Stage::Lattice, 0.0, None, None);
    let start = Instant::now();
    let locator = FlatLocator::new(&flat.cut_mesh, &flat.positions)?;
    let periodic = periodic_lattice(
        flat,
        &locator,
        params.triangles_target,
        params.lattice_rotation_deg,
        monitor,
    )?;
    let mut kagome = quotient_kagome(&periodic.quotient, &locator)?;
    // A tube is held by nothing: its rim corners are free, not anchors.
    kagome.anchors.clear();
    let placement = periodic_placement(&periodic.quotient, &kagome, flat.period);
    let lattice = periodic.quotient.as_lattice();
    // A placed face may sit one or more periods beyond the strip; its conformal scale is the
    // one of its copy inside.
    let corners_in_strip: Vec<[DVec2; 3]> = placement
        .face_corners
        .iter()
        .map(|c| {
            let centroid = (c[0] + c[1] + c[2]) / 3.0;
            let k = [0.0, 1.0, -1.0, 2.0, -2.0]
                .into_iter()
                .find(|&k| locator.locate(centroid - flat.period * k).is_some())
                .unwrap_or(0.0);
            c.map(|p| p - flat.period * k)
        })
        .collect();
    let cut_log_scale: Vec<f64> = flat
        .cut_original
        .iter()
        .map(|&v| flat.log_scale[v])
        .collect();
    let conformal = conformal_sides(
        &flat.cut_mesh,
        &locator,
        &corners_in_strip,
        lattice.spacing,
        &cut_log_scale,
    );
    timings.lattice_s = start.elapsed().as_secs_f64();

    let (deployed, report_3d) = lifted_and_deployed(
        target,
        &flat.cut_mesh,
        &locator,
        &kagome,
        &conformal,
        params,
        monitor,
        &mut timings,
    )?;

    let start = Instant::now();
    let (rest, report_2d) = placed_rest_positions(
        &kagome,
        &placement,
        &deployed,
        params.pre_open,
        &params.solver,
        monitor,
    )?;
    timings.optimize_2d_s = start.elapsed().as_secs_f64();

    let quality = linkage_quality(
        target,
        &kagome,
        lattice.spacing,
        &deployed,
        &conformal,
        &report_3d,
        &report_2d,
    );
    let sheet = unfolded_sheet(&kagome, &placement);
    let period_rest = flat.period * (report_2d.spacing / lattice.spacing);
    let vertices_rest: Vec<DVec2> = sheet
        .origin
        .iter()
        .zip(&sheet.periods)
        .map(|(&v, &m)| rest[v] + period_rest * m as f64)
        .collect();
    let vertices_deployed: Vec<DVec3> = sheet.origin.iter().map(|&v| deployed[v]).collect();
    let (mut gap_deployed, mut gap_rest): (f64, f64) = (0.0, 0.0);
    for &[a, b] in &sheet.seams {
        gap_deployed = gap_deployed.max((vertices_deployed[a] - vertices_deployed[b]).length());
        let m = sheet.periods[b] - sheet.periods[a];
        gap_rest =
            gap_rest.max((vertices_rest[b] - vertices_rest[a] - period_rest * m as f64).length());
    }
    let figures = PeriodicFigures {
        chirality: periodic.chirality,
        spacing_flat: lattice.spacing,
        spacing_target_flat: periodic.spacing_target,
        period_flat: flat.period,
        period_rest,
        vertices_periodic: kagome.n_vertices(),
        seam_gap_deployed_max: gap_deployed,
        seam_gap_rest_max: gap_rest,
    };
    let linkage = Linkage::new(
        params.deployment,
        vertices_deployed,
        vertices_rest,
        sheet.triangles,
        sheet.openings,
        Vec::new(),
        sheet.seams,
    )?;
    // One seam, rim to rim: a pair's second copy lies whole rest periods from its first.
    let pairs = (0..linkage.seams.len()).collect();
    let linkage = linkage.with_seam_paths(vec![SeamPath {
        kind: SeamKind::Period,
        cones: Vec::new(),
        pairs,
        rotation_deg: 0.0,
        rest_period_mm: Some(period_rest),
        joinable_closed: true,
    }])?;
    Ok(LinkageDesign {
        linkage,
        lattice,
        timings,
        optimize_3d: report_3d,
        rest_2d: report_2d,
        quality,
        conformal_sides: conformal,
        periodic: Some(figures),
        cones: None,
        vertex_lattice_edge: Vec::new(),
    })
}
