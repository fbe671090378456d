//! Feasibility repair (paper sections 3.4 and 5): mean curvature flow on the non-positive regions only, then a small smooth lift to H >= epsilon.
//!
//! Vertices outside the repaired region are never written, so they keep their input
//! coordinates bit for bit; boundary vertices of the mesh are never in the region.

use crate::mesh::TriMesh;
use crate::operators::{
    NOT_IN_BLOCK, cotan_laplacian, cotan_laplacian_block, laplacian_times, mean_curvature_signed,
    mixed_area_mass, vertex_normals,
};
use crate::params::RepairParams;
use crate::progress::{Cancelled, Monitor, Stage};
use crate::topology::Topology;
use faer::Mat;
use faer::Side;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use glam::DVec3;

/// Implicit flow step h relative to the squared bbox diagonal. The implicit step is stable at
/// any size; a large one reaches the minimal surface spanning the region's fixed rim in a few
/// steps (for h to infinity each step is a Pinkall-Polthier minimal-surface iteration).
const FLOW_STEP_REL: f64 = 0.1;
/// The smallest flow step tried before the flow gives up, relative to the squared bbox diagonal.
const STEP_MIN_REL: f64 = 1e-8;
/// The flow has reached a discrete minimal surface when no vertex moves more than this
/// (relative to the bbox diagonal) in one step.
const STATIONARY_REL: f64 = 1e-9;
/// A flow step that leaves a triangle with less than this fraction of its input area is rejected.
const PINCH_AREA_FRACTION: f64 = 0.05;
/// Rounds of the lift, each of which may grow the region by neighbours pushed below epsilon.
const LIFT_ROUNDS: usize = 8;
/// Largest lift height (maximum of the normal offset) relative to the bbox diagonal.
const LIFT_MAX_REL: f64 = 0.05;

/// Where the surface moved most.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DisplacementSite {
    pub vertex: usize,
    /// The vertex's position before the repair.
    pub position: DVec3,
}

/// How far the repair moved the surface and whether it reached H >= epsilon everywhere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RepairReport {
    pub vertices_moved: usize,
    /// Largest vertex displacement over the bbox diagonal.
    pub displacement_max_rel: f64,
    /// Mean displacement over the moved vertices, over the bbox diagonal (0 if none moved).
    pub displacement_mean_rel: f64,
    /// Mean curvature flow steps taken.
    pub iterations: usize,
    /// True when every interior vertex ends with H >= epsilon.
    pub converged: bool,
    pub max_at: Option<DisplacementSite>,
    /// The absolute mean curvature bound aimed for: `params.epsilon / bbox diagonal`.
    pub epsilon_abs: f64,
    /// Smallest interior mean curvature before and after.
    pub h_min_before: f64,
    pub h_min_after: f64,
}

/// The repaired surface (same connectivity as the input) and its report.
#[derive(Clone, Debug)]
pub struct Repaired {
    pub mesh: TriMesh,
    pub report: RepairReport,
}

/// Why the repair could not run.
#[derive(Debug, thiserror::Error)]
pub enum RepairError {
    #[error(
        "the mean curvature flow system could not be factored ({reason}); the mesh probably has degenerate triangles"
    )]
    Factorisation { reason: String },
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

fn factorisation_error(e: impl std::fmt::Debug) -> RepairError {
    RepairError::Factorisation {
        reason: format!("{e:?}"),
    }
}

fn mean_curvature(mesh: &TriMesh, topology: &Topology) -> Vec<f64> {
    mean_curvature_signed(
        mesh,
        topology,
        &cotan_laplacian(mesh),
        &mixed_area_mass(mesh),
    )
}

fn interior_min(values: &[f64], boundary: &[bool]) -> f64 {
    values
        .iter()
        .zip(boundary)
        .filter(|(_, b)| !**b)
        .map(|(h, _)| *h)
        .fold(f64::INFINITY, f64::min)
}

/// Block rows for the vertices flagged in `members`, in increasing vertex order.
fn block_index(members: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let mut local = vec![NOT_IN_BLOCK; members.len()];
    let mut list = Vec::new();
    for (v, _) in members.iter().enumerate().filter(|(_, m)| **m) {
        local[v] = list.len();
        list.push(v);
    }
    (list, local)
}

/// Solves a symmetric positive definite block system with faer's sparse Cholesky.
fn cholesky_solve(
    matrix: &faer::sparse::SparseColMat<usize, f64>,
    symbolic: &mut Option<SymbolicLlt<usize>>,
    mut rhs: Mat<f64>,
) -> Result<Mat<f64>, RepairError> {
    if matrix.nrows() == 0 {
        return Ok(rhs);
    }
    let sym = match symbolic {
        Some(s) => s.clone(),
        None => {
            let s = SymbolicLlt::try_new(matrix.symbolic(), Side::Lower)
                .map_err(factorisation_error)?;
            *symbolic = Some(s.clone());
            s
        }
    };
    let llt = Llt::try_new_with_symbolic(sym, matrix.as_ref(), Side::Lower)
        .map_err(factorisation_error)?;
    llt.solve_in_place(rhs.as_mut());
    Ok(rhs)
}

/// One implicit mean curvature flow step `(M + hL) x' = M x` on the free vertices, the others
/// held fixed (their coupling moved to the right-hand side). Returns the largest move.
fn flow_step(
    mesh: &mut TriMesh,
    free: &[usize],
    local: &[usize],
    step: f64,
    symbolic: &mut Option<SymbolicLlt<usize>>,
) -> Result<f64, RepairError> {
    let mass = mixed_area_mass(mesh);
    let free_mass: Vec<f64> = free.iter().map(|&v| mass[v]).collect();
    let system = cotan_laplacian_block(mesh, local, free.len(), step, &free_mass);
    let mut fixed = crate::operators::positions_matrix(mesh);
    for &v in free {
        for c in 0..3 {
            fixed[(v, c)] = 0.0;
        }
    }
    let coupling = laplacian_times(&cotan_laplacian(mesh), &fixed);
    let rhs = Mat::from_fn(free.len(), 3, |k, c| {
        let v = free[k];
        mass[v] * mesh.positions[v][c] - step * coupling[(v, c)]
    });
    let solution = cholesky_solve(&system, symbolic, rhs)?;
    let mut moved = 0.0f64;
    for (k, &v) in free.iter().enumerate() {
        let p = DVec3::new(solution[(k, 0)], solution[(k, 1)], solution[(k, 2)]);
        moved = moved.max((p - mesh.positions[v]).length());
        mesh.positions[v] = p;
    }
    Ok(moved)
}

/// Moves the surface only where its mean curvature is non-positive until H >= epsilon there
/// (paper section 3.4): implicit mean curvature flow on the vertices with H <= 0 (a vertex whose
/// H drops to 0 or below while its neighbours move joins them), then a smooth outward normal
/// offset solving `L phi = M 1` on the region with phi = 0 outside, scaled so that H >= epsilon.
/// Not reaching the bound within `params.iterations_max` flow steps is reported, not an error.
pub fn repaired_surface(
    mesh: &TriMesh,
    topology: &Topology,
    params: &RepairParams,
    monitor: &Monitor,
) -> Result<Repaired, RepairError> {
    let n = mesh.n_vertices();
    let diagonal = mesh.bbox_diagonal();
    let epsilon_abs = if diagonal > 0.0 {
        params.epsilon / diagonal
    } else {
        0.0
    };
    let boundary = topology.boundary_vertex_flags(n);
    let h_before = mean_curvature(mesh, topology);
    let h_min_before = interior_min(&h_before, &boundary);
    let mut surface = mesh.clone();
    let mut h = h_before;
    let mut free: Vec<bool> = (0..n).map(|v| !boundary[v] && h[v] <= 0.0).collect();
    let mut iterations = 0;
    monitor.report(Stage::Repair, 0.0, None, Some(h_min_before));

    // Mean curvature flow on the non-positive region.
    let mut symbolic = None;
    let (mut list, mut local) = block_index(&free);
    let mut step = FLOW_STEP_REL * diagonal * diagonal;
    while !list.is_empty() && iterations < params.iterations_max {
        monitor.check()?;
        // A failed factorisation means the flow has made triangles nearly degenerate: stop with
        // the last good surface and let the report say the bound was not reached.
        let mut trial = surface.clone();
        let Ok(moved) = flow_step(&mut trial, &list, &local, step, &mut symbolic) else {
            break;
        };
        // The implicit flow with the current cotan weights can pinch triangles into spikes
        // (Kazhdan, Solomon and Ben-Chen 2012); a step that shrinks some triangle to a small
        // fraction of its input area is such a singularity forming, so the flow stops before it.
        // The step is then cut until the flow passes without pinching, or given up on.
        if (0..mesh.n_faces()).any(|f| trial.face_area(f) < PINCH_AREA_FRACTION * mesh.face_area(f))
        {
            step *= 0.25;
            if step < STEP_MIN_REL * diagonal * diagonal {
                break;
            }
            continue;
        }
        let h_trial = mean_curvature(&trial, topology);
        surface = trial;
        iterations += 1;
        h = h_trial;
        let mut grew = false;
        for v in 0..n {
            if !boundary[v] && !free[v] && h[v] <= 0.0 {
                free[v] = true;
                grew = true;
            }
        }
        if grew {
            (list, local) = block_index(&free);
            symbolic = None;
        }
        let h_min = interior_min(&h, &boundary);
        monitor.report(
            Stage::Repair,
            0.8 * iterations as f64 / params.iterations_max as f64,
            Some(iterations),
            Some(h_min),
        );
        if h_min >= 0.0 || (!grew && moved <= STATIONARY_REL * diagonal) {
            break;
        }
    }

    // Lift: a smooth bump along the normal on every vertex still below epsilon.
    let mut region: Vec<bool> = (0..n)
        .map(|v| free[v] || (!boundary[v] && h[v] < epsilon_abs))
        .collect();
    if region.iter().any(|&r| r) {
        let flowed = surface.clone();
        for round in 0..LIFT_ROUNDS {
            monitor.check()?;
            monitor.report(
                Stage::Repair,
                0.8 + 0.2 * round as f64 / LIFT_ROUNDS as f64,
                Some(iterations),
                None,
            );
            let (outside_violators, lifted) = match lift(
                &flowed,
                topology,
                &region,
                &boundary,
                epsilon_abs,
                diagonal,
                monitor,
            ) {
                Ok(result) => result,
                Err(RepairError::Cancelled(c)) => return Err(c.into()),
                // As in the flow, a failed factorisation leaves the flowed surface unlifted.
                Err(RepairError::Factorisation { .. }) => break,
            };
            surface = lifted;
            if outside_violators.is_empty() {
                break;
            }
            for v in outside_violators {
                region[v] = true;
            }
        }
    }

    let h_after = mean_curvature(&surface, topology);
    let h_min_after = interior_min(&h_after, &boundary);
    let report = displacement_report(
        mesh,
        &surface,
        diagonal,
        iterations,
        h_min_after >= epsilon_abs,
        epsilon_abs,
        h_min_before,
        h_min_after,
    );
    monitor.report(Stage::Repair, 1.0, Some(iterations), Some(h_min_after));
    Ok(Repaired {
        mesh: surface,
        report,
    })
}

/// Offsets the region of `surface` along the normal by `t * phi / max phi` with the smallest
/// tried height `t` that lifts every region vertex to H >= epsilon. Returns the interior
/// vertices outside the region that the offset pushed below epsilon, and the lifted surface.
fn lift(
    surface: &TriMesh,
    topology: &Topology,
    region: &[bool],
    boundary: &[bool],
    epsilon_abs: f64,
    diagonal: f64,
    monitor: &Monitor,
) -> Result<(Vec<usize>, TriMesh), RepairError> {
    let (list, local) = block_index(region);
    let mass = mixed_area_mass(surface);
    let system = cotan_laplacian_block(surface, &local, list.len(), 1.0, &[]);
    let rhs = Mat::from_fn(list.len(), 1, |k, _| mass[list[k]]);
    let phi = cholesky_solve(&system, &mut None, rhs)?;
    let phi_max = (0..list.len()).map(|k| phi[(k, 0)]).fold(0.0f64, f64::max);
    if phi_max <= 0.0 {
        return Ok((Vec::new(), surface.clone()));
    }
    let normals = vertex_normals(surface);
    let offset = |height: f64| {
        let mut lifted = surface.clone();
        for (k, &v) in list.iter().enumerate() {
            lifted.positions[v] += height * phi[(k, 0)] / phi_max * normals[v];
        }
        lifted
    };
    // H is nearly linear in the height for small offsets: estimate the height each vertex
    // needs from one probe, aim a little above epsilon, then verify and raise if needed.
    let target = 1.1 * epsilon_abs;
    let h0 = mean_curvature(surface, topology);
    let probe = 1e-4 * diagonal;
    let h_probe = mean_curvature(&offset(probe), topology);
    let mut height = list
        .iter()
        .filter(|&&v| h0[v] < target)
        .map(|&v| {
            let slope = (h_probe[v] - h0[v]) / probe;
            if slope > 0.0 {
                (target - h0[v]) / slope
            } else {
                probe
            }
        })
        .fold(probe, f64::max);
    let height_max = LIFT_MAX_REL * diagonal;
    // Where the region is large, the Gaussian curvature term of the linearised H (paper eq. 1)
    // can outweigh the bump's Laplacian and no height works; then the best attempt (possibly no
    // lift at all) is kept, so the lift never makes the surface worse.
    let interior_min_h = |h: &[f64]| interior_min(h, boundary);
    let mut best = (interior_min_h(&h0), surface.clone(), h0);
    loop {
        monitor.check()?;
        let lifted = offset(height.min(height_max));
        let h = mean_curvature(&lifted, topology);
        let below = |v: usize| !boundary[v] && h[v] < epsilon_abs;
        if list.iter().all(|&v| !below(v)) {
            let outside: Vec<usize> = (0..region.len())
                .filter(|&v| !region[v] && below(v))
                .collect();
            return Ok((outside, lifted));
        }
        let score = interior_min_h(&h);
        if score > best.0 {
            best = (score, lifted, h);
        }
        if height >= height_max {
            break;
        }
        height *= 1.5;
    }
    let (_, lifted, h) = best;
    let outside: Vec<usize> = (0..region.len())
        .filter(|&v| !region[v] && !boundary[v] && h[v] < epsilon_abs)
        .collect();
    Ok((outside, lifted))
}

#[allow(clippy::too_many_arguments)]
fn displacement_report(
    before: &TriMesh,
    after: &TriMesh,
    diagonal: f64,
    iterations: usize,
    converged: bool,
    epsilon_abs: f64,
    h_min_before: f64,
    h_min_after: f64,
) -> RepairReport {
    let (mut moved, mut sum, mut max, mut max_at) = (0usize, 0.0, 0.0f64, None);
    for (v, (p, q)) in before.positions.iter().zip(&after.positions).enumerate() {
        if p != q {
            let d = (q - p).length();
            moved += 1;
            sum += d;
            if d > max {
                max = d;
                max_at = Some(DisplacementSite {
                    vertex: v,
                    position: *p,
                });
            }
        }
    }
    let scale = if diagonal > 0.0 { diagonal } else { 1.0 };
    RepairReport {
        vertices_moved: moved,
        displacement_max_rel: max / scale,
        displacement_mean_rel: if moved > 0 {
            sum / moved as f64 / scale
        } else {
            0.0
        },
        iterations,
        converged,
        max_at,
        epsilon_abs,
        h_min_before,
        h_min_after,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::tests::test_obj;
    use crate::orientation::oriented_mesh;
    use crate::params::OrientationChoice;
    use crate::surfaces;
    use crate::topology::topology;

    fn repair(mesh: &TriMesh) -> Repaired {
        let topo = topology(mesh).unwrap();
        repaired_surface(mesh, &topo, &RepairParams::default(), &Monitor::silent()).unwrap()
    }

    #[test]
    fn domes_are_left_untouched() {
        for mesh in [
            surfaces::paraboloid_dome(1.0, 0.5, 10),
            surfaces::sphere_cap(1.0, 1.2, 10),
        ] {
            let repaired = repair(&mesh);
            assert_eq!(repaired.report.vertices_moved, 0);
            assert_eq!(repaired.mesh, mesh);
            assert!(repaired.report.converged);
        }
    }

    #[test]
    fn a_saddle_gets_positive_mean_curvature_and_only_the_region_moves() {
        let mesh = surfaces::saddle(1.0, 1.0, 10);
        let topo = topology(&mesh).unwrap();
        let before = mean_curvature(&mesh, &topo);
        let repaired = repair(&mesh);
        let report = repaired.report;
        assert!(report.converged, "{report:?}");
        let boundary = topo.boundary_vertex_flags(mesh.n_vertices());
        let after = mean_curvature(&repaired.mesh, &topo);
        for v in 0..mesh.n_vertices() {
            if !boundary[v] {
                assert!(
                    after[v] >= report.epsilon_abs,
                    "vertex {v}: H = {}",
                    after[v]
                );
            } else {
                assert_eq!(
                    repaired.mesh.positions[v], mesh.positions[v],
                    "boundary vertex {v} moved"
                );
            }
        }
        assert!(
            report.vertices_moved > 0 && report.displacement_max_rel < 0.2,
            "{report:?}"
        );
        assert!(before.iter().any(|&h| h < 0.0));
    }

    #[test]
    fn vertices_outside_the_region_keep_their_exact_coordinates() {
        // A dome with a dent: only the dent and its rim may move.
        let mut mesh = surfaces::paraboloid_dome(1.0, 0.6, 12);
        for p in &mut mesh.positions {
            let r2 = (p.x - 0.3).powi(2) + p.y * p.y;
            p.z -= 0.08 * (-r2 / 0.01).exp();
        }
        let topo = topology(&mesh).unwrap();
        let h = mean_curvature(&mesh, &topo);
        let repaired = repair(&mesh);
        assert!(repaired.report.converged, "{:?}", repaired.report);
        let far: Vec<usize> = (0..mesh.n_vertices())
            .filter(|&v| (mesh.positions[v].x - 0.3).hypot(mesh.positions[v].y) > 0.5)
            .collect();
        assert!(!far.is_empty());
        for v in far {
            assert!(h[v] > 0.0);
            assert_eq!(
                repaired.mesh.positions[v].to_array(),
                mesh.positions[v].to_array(),
                "vertex {v}"
            );
        }
        assert!(repaired.report.vertices_moved > 0);
    }

    #[test]
    fn shared_meshes_are_repaired_with_small_displacements() {
        for name in ["spothead.obj", "face.obj"] {
            let mesh = test_obj(name);
            let topo = topology(&mesh).unwrap();
            let oriented = oriented_mesh(&mesh, &topo, OrientationChoice::Auto).unwrap();
            let repaired = repaired_surface(
                &oriented.mesh,
                &oriented.topology,
                &RepairParams::default(),
                &Monitor::silent(),
            )
            .unwrap();
            let r = repaired.report;
            eprintln!("{name}: {r:?}");
            assert!(r.h_min_before < 0.0, "{name}");
            assert!(
                r.vertices_moved > 0 && r.vertices_moved < mesh.n_vertices(),
                "{name}: {r:?}"
            );
            assert!(
                r.displacement_max_rel < 0.2 && r.displacement_mean_rel <= r.displacement_max_rel,
                "{name}: {r:?}"
            );
            assert!(r.h_min_after > r.h_min_before, "{name}: {r:?}");
        }
    }
}
