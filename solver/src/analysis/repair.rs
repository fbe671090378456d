//! Feasibility repair (paper sections 3.4 and 5): mean curvature flow on the non-positive regions only, then a normal correction to H >= epsilon.
//!
//! Vertices outside the repaired region are never written, so they keep their input
//! coordinates bit for bit; boundary vertices of the mesh are never in the region.
//!
//! The flow alone does not finish the job on scanned meshes. Its fixed point (for a large step
//! each step is a Pinkall-Polthier minimal-surface iteration) is approached only linearly, because
//! the vertices drift tangentially and the cotan weights keep changing with them: on
//! `spothead.obj` the smallest H creeps from -0.1 to -0.04 over 200 steps. Slivers make it worse:
//! on `face.obj` (angles up to 176 degrees, scan noise with H down to -1.5e4 on a 0.2 diagonal)
//! the flow folds triangles at every step size tried, so it cannot start at all.
//! A normal offset along the paper's equation 1 (`L phi = M 1`) cannot lift such a region either:
//! the region is large, so the Gaussian curvature term dominates, and the kink at the fixed rim
//! pushes the first ring outside below epsilon. So once the flow has settled, a damped
//! Gauss-Newton (Levenberg-Marquardt) correction moves the region vertices along their normals
//! until the discrete mean curvature itself reaches a target just above epsilon: normal
//! offsets have no tangential drift, and the Jacobian of the discrete H is exact up to finite
//! differences (taken a colour class at a time, so a handful of evaluations gives all of it).
//! This repairs `spothead.obj` in 16 steps; `face.obj` is not repaired (the correction lowers
//! the misfit only slowly there, and the report says so with `RepairStop`): it needs remeshing
//! or an intrinsic Delaunay Laplacian first, neither of which exists here yet.

use crate::mesh::TriMesh;
use crate::mesh::operators::{
    NOT_IN_BLOCK, cotan_laplacian, cotan_laplacian_block, laplacian_times, mean_curvature_signed,
    mixed_area_mass, vertex_normals,
};
use crate::mesh::topology::Topology;
use crate::params::RepairParams;
use crate::progress::{Monitor, Stage, StageError, Stop};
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
/// A step that leaves a triangle with less than this fraction of the mean input triangle area
/// (and less than it had) is rejected.
const PINCH_AREA_FRACTION: f64 = 1e-3;
/// The flow has settled when a step moves no vertex more than this fraction of the largest move
/// of the first step; the correction is faster from there than the creeping flow.
const FLOW_SETTLED_FRACTION: f64 = 1e-2;
/// The correction aims at this multiple of epsilon, so that the rim vertices it cannot control
/// exactly and the linearisation error do not leave vertices just below epsilon.
const TARGET_FACTOR: f64 = 2.0;
/// Finite-difference offset of the curvature Jacobian, relative to the bbox diagonal. Moving a
/// vertex changes H only in its closed one-ring, where H is of order 1/edge, so the truncation
/// and rounding errors are both far below the entries at this offset.
const JACOBIAN_OFFSET_REL: f64 = 1e-7;
/// Levenberg-Marquardt damping: the start, and the value above which the correction gives up.
const DAMPING_START: f64 = 1e-4;
const DAMPING_MAX: f64 = 1e8;
/// A correction step that moves some vertex further than this (relative to the bbox diagonal)
/// is rejected like one that raises the misfit: the linearisation is not trusted that far, and
/// on meshes that cannot be repaired it keeps the result close to the input.
const CORRECTION_MOVE_MAX_REL: f64 = 0.01;

/// Where the surface moved most.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct DisplacementSite {
    pub vertex: usize,
    /// The vertex's position before the repair, in mm.
    #[serde(serialize_with = "crate::report::xyz")]
    #[schema(value_type = [f64; 3])]
    pub position: DVec3,
}

/// Why the repair ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RepairStop {
    /// Every interior vertex has H >= epsilon (also when there was nothing to repair).
    Converged,
    /// The flow and correction steps allowed by `iterations_max` ran out.
    IterationLimit,
    /// No correction step, however damped, lowers the misfit without folding a triangle or
    /// shrinking one to nothing: on slivers and scan noise far below the triangle size of the
    /// rest of the mesh the discrete H cannot be controlled by moving vertices alone, and the
    /// mesh needs remeshing (not done here, since the repair keeps the connectivity).
    Stalled,
}

impl RepairStop {
    /// The stable snake_case name used in reports.
    pub fn code(self) -> &'static str {
        match self {
            RepairStop::Converged => "converged",
            RepairStop::IterationLimit => "iteration_limit",
            RepairStop::Stalled => "stalled",
        }
    }
}

/// How far the repair moved the surface and whether it reached H >= epsilon everywhere
/// (`repair` in `analysis.json` and `report.json`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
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
    /// Why the repair ended.
    pub stop: RepairStop,
    /// Interior vertices that end with H < epsilon (0 when converged).
    pub vertices_below_epsilon: usize,
    /// The vertex that moved most; `null` if none moved.
    #[serde(rename = "where")]
    pub max_at: Option<DisplacementSite>,
    /// The absolute mean curvature bound aimed for: `params.epsilon / bbox diagonal`.
    pub epsilon_abs: f64,
    /// Smallest interior mean curvature before and after.
    #[serde(rename = "mean_curvature_min_before")]
    pub h_min_before: f64,
    #[serde(rename = "mean_curvature_min_after")]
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
}

impl StageError for RepairError {
    fn code(&self) -> &'static str {
        "repair_failed"
    }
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
    let mut fixed = crate::mesh::operators::positions_matrix(mesh);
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

/// True when a step has folded a triangle over (its normal turned by more than a right angle
/// from the surface before the step) or shrunk it to a small fraction of the mean input
/// triangle: the flow with the current cotan weights pinches triangles into spikes (Kazhdan,
/// Solomon and Ben-Chen 2012), and a correction step that does so has overshot. The bound is
/// on the mean area and not on each triangle's own, because smoothing a scanned spike rightly
/// shrinks the steep triangles on its flanks to a sliver of their input area.
fn pinched(trial: &TriMesh, before: &TriMesh, area_min: f64) -> bool {
    (0..before.n_faces()).any(|f| {
        let (a, b) = (trial.face_normal_scaled(f), before.face_normal_scaled(f));
        let area = 0.5 * a.length();
        a.dot(b) < 0.0 || (area < area_min && area < 0.25 * b.length())
    })
}

/// The vertices adjacent to each vertex, in increasing order.
fn vertex_neighbours(n: usize, topology: &Topology) -> Vec<Vec<usize>> {
    let mut neighbours = vec![Vec::new(); n];
    for &[a, b] in &topology.edges {
        neighbours[a].push(b);
        neighbours[b].push(a);
    }
    for list in &mut neighbours {
        list.sort_unstable();
    }
    neighbours
}

/// Moves the surface only where its mean curvature is non-positive until H >= epsilon there
/// (paper section 3.4): implicit mean curvature flow on the vertices with H <= 0 (a vertex whose
/// H drops to 0 or below while its neighbours move joins them) until it settles, then a
/// correction along the normals of the region (grown by every interior vertex still below
/// epsilon) that drives the discrete H there to just above epsilon.
/// Not reaching the bound within `params.iterations_max` flow steps and as many correction
/// steps is reported, not an error.
pub fn repaired_surface(
    mesh: &TriMesh,
    topology: &Topology,
    params: &RepairParams,
    monitor: &Monitor,
) -> Result<Repaired, Stop<RepairError>> {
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
    let mut first_move = None;
    let area_min = if mesh.n_faces() > 0 {
        PINCH_AREA_FRACTION * mesh.total_area() / mesh.n_faces() as f64
    } else {
        0.0
    };
    while !list.is_empty() && iterations < params.iterations_max {
        monitor.check()?;
        // A failed factorisation means the flow has made triangles nearly degenerate: stop with
        // the last good surface and let the correction take over.
        let mut trial = surface.clone();
        let Ok(moved) = flow_step(&mut trial, &list, &local, step, &mut symbolic) else {
            break;
        };
        // A step that pinches a triangle is cut until the flow passes, or given up on.
        if pinched(&trial, &surface, area_min) {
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
            0.5 * iterations as f64 / params.iterations_max as f64,
            Some(iterations),
            Some(h_min),
        );
        let first = *first_move.get_or_insert(moved);
        let settled = moved <= (FLOW_SETTLED_FRACTION * first).max(STATIONARY_REL * diagonal);
        if h_min >= 0.0 || (!grew && settled) {
            break;
        }
    }

    // Correction along the normals on the flowed region and every vertex still below epsilon.
    let mut stop = RepairStop::Converged;
    let mut region: Vec<bool> = (0..n)
        .map(|v| free[v] || (!boundary[v] && h[v] < epsilon_abs))
        .collect();
    if region.iter().any(|&r| r) {
        let correction = Correction {
            area_min,
            topology,
            boundary: &boundary,
            neighbours: vertex_neighbours(n, topology),
            epsilon_abs,
            target: TARGET_FACTOR * epsilon_abs,
            offset: JACOBIAN_OFFSET_REL * diagonal,
            move_max: CORRECTION_MOVE_MAX_REL * diagonal,
        };
        let (steps, why) = correction.run(
            &mut surface,
            &mut h,
            &mut region,
            params.iterations_max,
            monitor,
        )?;
        iterations += steps;
        stop = why;
    }

    let h_min_after = interior_min(&h, &boundary);
    let mut report = displacement_report(
        mesh,
        &surface,
        diagonal,
        iterations,
        h_min_after >= epsilon_abs,
        epsilon_abs,
        h_min_before,
        h_min_after,
    );
    report.stop = stop;
    report.vertices_below_epsilon = (0..n)
        .filter(|&v| !boundary[v] && h[v] < epsilon_abs)
        .count();
    monitor.report(Stage::Repair, 1.0, Some(iterations), Some(h_min_after));
    Ok(Repaired {
        mesh: surface,
        report,
    })
}

/// The normal correction: damped Gauss-Newton on the discrete mean curvature of the region and
/// of the interior vertices around it, with the vertices outside the region fixed.
struct Correction<'a> {
    /// The pinch bound on triangle areas.
    area_min: f64,
    topology: &'a Topology,
    boundary: &'a [bool],
    neighbours: Vec<Vec<usize>>,
    epsilon_abs: f64,
    /// H aimed at on the region, and the floor aimed at around it.
    target: f64,
    /// The finite-difference offset of the Jacobian.
    offset: f64,
    /// The longest move of a vertex in one step.
    move_max: f64,
}

impl Correction<'_> {
    /// The least-squares misfit the correction decreases: region vertices away from the
    /// target, other interior vertices below it.
    fn misfit(&self, h: &[f64], region: &[bool]) -> f64 {
        (0..h.len())
            .filter(|&v| !self.boundary[v])
            .map(|v| {
                let d = if region[v] {
                    h[v] - self.target
                } else {
                    (h[v] - self.target).min(0.0)
                };
                d * d
            })
            .sum()
    }

    /// A colouring of the region in which two vertices of a colour are more than two edges apart,
    /// so their closed one-rings (where moving them changes H) are disjoint. Greedy, in vertex
    /// order, so deterministic; returns the colour classes.
    fn colour_classes(&self, list: &[usize]) -> Vec<Vec<usize>> {
        let mut colour = vec![usize::MAX; self.neighbours.len()];
        let mut classes: Vec<Vec<usize>> = Vec::new();
        let mut taken = Vec::new();
        for &v in list {
            taken.clear();
            taken.resize(classes.len() + 1, false);
            for &a in &self.neighbours[v] {
                for &b in std::iter::once(&a).chain(&self.neighbours[a]) {
                    if let Some(t) = taken.get_mut(colour[b]) {
                        *t = true;
                    }
                }
            }
            let c = taken.iter().position(|t| !t).unwrap_or(classes.len());
            if c == classes.len() {
                classes.push(Vec::new());
            }
            classes[c].push(v);
            colour[v] = c;
        }
        classes
    }

    /// For each region vertex (block row `local[v]`), the derivatives of H at the interior
    /// vertices of its closed one-ring with respect to an offset along its normal.
    fn jacobian(
        &self,
        surface: &TriMesh,
        h: &[f64],
        normals: &[DVec3],
        list: &[usize],
        monitor: &Monitor,
    ) -> Result<Vec<Vec<(usize, f64)>>, Stop<RepairError>> {
        let mut columns = vec![Vec::new(); list.len()];
        let mut position_in_list = vec![usize::MAX; surface.n_vertices()];
        for (k, &v) in list.iter().enumerate() {
            position_in_list[v] = k;
        }
        for class in self.colour_classes(list) {
            monitor.check()?;
            let mut trial = surface.clone();
            for &v in &class {
                trial.positions[v] += self.offset * normals[v];
            }
            let h_trial = mean_curvature(&trial, self.topology);
            for &v in &class {
                let column = &mut columns[position_in_list[v]];
                for &w in std::iter::once(&v).chain(&self.neighbours[v]) {
                    if !self.boundary[w] {
                        column.push((w, (h_trial[w] - h[w]) / self.offset));
                    }
                }
            }
        }
        Ok(columns)
    }

    /// Runs at most `steps_max` damped steps (accepted or not) and returns how many were taken
    /// and why it stopped.
    /// `surface`, `h` and `region` are updated in place; only region vertices are written.
    fn run(
        &self,
        surface: &mut TriMesh,
        h: &mut Vec<f64>,
        region: &mut [bool],
        steps_max: usize,
        monitor: &Monitor,
    ) -> Result<(usize, RepairStop), Stop<RepairError>> {
        let n = surface.n_vertices();
        let mut damping = DAMPING_START;
        let mut steps = 0;
        let mut stop = RepairStop::IterationLimit;
        'outer: while steps < steps_max {
            // Every interior vertex still below epsilon joins the region, so the correction can
            // move it; the vertices it starts from stay fixed as long as they stay above.
            for v in 0..n {
                if !self.boundary[v] && h[v] < self.epsilon_abs {
                    region[v] = true;
                }
            }
            if interior_min(h, self.boundary) >= self.epsilon_abs {
                stop = RepairStop::Converged;
                break;
            }
            let (list, _) = block_index(region);
            let normals = vertex_normals(surface);
            let columns = self.jacobian(surface, h, &normals, &list, monitor)?;
            // Rows: every region vertex, and the other interior vertices below the target.
            let wanted = |w: usize| region[w] || h[w] < self.target;
            let mut rows: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
            for (k, column) in columns.iter().enumerate() {
                for &(w, d) in column {
                    if wanted(w) {
                        rows[w].push((k, d));
                    }
                }
            }
            let mut gradient = vec![0.0; list.len()];
            let mut diagonal = vec![0.0; list.len()];
            let mut triplets = Vec::new();
            for (w, row) in rows.iter().enumerate() {
                let residual = self.target - h[w];
                for &(a, da) in row {
                    gradient[a] += da * residual;
                    diagonal[a] += da * da;
                    for &(b, db) in row {
                        if a != b {
                            triplets.push(faer::sparse::Triplet::new(a, b, da * db));
                        }
                    }
                }
            }
            let scale = diagonal.iter().fold(0.0f64, |m, &d| m.max(d));
            let misfit = self.misfit(h, region);
            let mut symbolic = None;
            loop {
                monitor.check()?;
                steps += 1;
                let mut entries = triplets.clone();
                entries.extend(diagonal.iter().enumerate().map(|(k, &d)| {
                    faer::sparse::Triplet::new(k, k, d * (1.0 + damping) + 1e-12 * scale)
                }));
                let matrix = faer::sparse::SparseColMat::try_new_from_triplets(
                    list.len(),
                    list.len(),
                    &entries,
                )
                .map_err(factorisation_error)?;
                let rhs = Mat::from_fn(list.len(), 1, |k, _| gradient[k]);
                let offsets = cholesky_solve(&matrix, &mut symbolic, rhs)?;
                let mut trial = surface.clone();
                for (k, &v) in list.iter().enumerate() {
                    trial.positions[v] += offsets[(k, 0)] * normals[v];
                }
                let reach = (0..list.len()).fold(0.0f64, |m, k| m.max(offsets[(k, 0)].abs()));
                let accepted =
                    reach <= self.move_max && !pinched(&trial, surface, self.area_min) && {
                        let h_trial = mean_curvature(&trial, self.topology);
                        let better = self.misfit(&h_trial, region) < misfit;
                        if better {
                            *surface = trial;
                            *h = h_trial;
                        }
                        better
                    };
                monitor.report(
                    Stage::Repair,
                    0.5 + 0.5 * steps as f64 / steps_max as f64,
                    Some(steps),
                    Some(interior_min(h, self.boundary)),
                );
                if accepted {
                    damping = (damping * 0.25).max(1e-9);
                    continue 'outer;
                }
                damping *= 8.0;
                if damping > DAMPING_MAX {
                    stop = RepairStop::Stalled;
                    break 'outer;
                }
                if steps >= steps_max {
                    break 'outer;
                }
            }
        }
        if interior_min(h, self.boundary) >= self.epsilon_abs {
            stop = RepairStop::Converged;
        }
        Ok((steps, stop))
    }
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
        stop: if converged {
            RepairStop::Converged
        } else {
            RepairStop::IterationLimit
        },
        vertices_below_epsilon: 0,
        max_at,
        epsilon_abs,
        h_min_before,
        h_min_after,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::orientation::oriented_mesh;
    use crate::corpus;
    use crate::mesh::operators::tests::test_obj;
    use crate::mesh::topology::topology;
    use crate::params::OrientationChoice;

    fn repair(mesh: &TriMesh) -> Repaired {
        let topo = topology(mesh).unwrap();
        repaired_surface(mesh, &topo, &RepairParams::default(), &Monitor::silent()).unwrap()
    }

    #[test]
    fn domes_are_left_untouched() {
        for mesh in [
            corpus::paraboloid_dome(1.0, 0.5, 10),
            corpus::sphere_cap(1.0, 1.2, 10),
        ] {
            let repaired = repair(&mesh);
            assert_eq!(repaired.report.vertices_moved, 0);
            assert_eq!(repaired.mesh, mesh);
            assert!(repaired.report.converged);
        }
    }

    #[test]
    fn a_saddle_gets_positive_mean_curvature_and_only_the_region_moves() {
        let mesh = corpus::saddle(1.0, 1.0, 10);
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
        let mut mesh = corpus::paraboloid_dome(1.0, 0.6, 12);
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
    fn spothead_is_repaired_to_h_above_epsilon() {
        for name in ["spothead.obj"] {
            let mesh = test_obj(name);
            let topo = topology(&mesh).unwrap();
            let oriented = oriented_mesh(&mesh, &topo, OrientationChoice::Auto).unwrap();
            let (input, topo) = (&oriented.mesh, &oriented.topology);
            let repaired =
                repaired_surface(input, topo, &RepairParams::default(), &Monitor::silent())
                    .unwrap();
            let r = repaired.report;
            eprintln!("{name}: {r:?}");
            assert!(r.converged && r.h_min_before < 0.0, "{name}: {r:?}");
            let n = input.n_vertices();
            let boundary = topo.boundary_vertex_flags(n);
            let before = mean_curvature(input, topo);
            let after = mean_curvature(&repaired.mesh, topo);
            // Vertices three edges or more from every vertex that started below epsilon: the
            // flow and the correction move a vertex only once its H is below epsilon, and
            // they change H only in the one-ring of what they move.
            let mut near: Vec<bool> = (0..n)
                .map(|v| !boundary[v] && before[v] < r.epsilon_abs)
                .collect();
            let neighbours = vertex_neighbours(n, topo);
            for _ in 0..2 {
                let grown: Vec<bool> = (0..n)
                    .map(|v| near[v] || neighbours[v].iter().any(|&w| near[w]))
                    .collect();
                near = grown;
            }
            let mut moved_far = 0;
            for v in 0..n {
                let (p, q) = (input.positions[v], repaired.mesh.positions[v]);
                if boundary[v] {
                    assert_eq!(
                        p.to_array(),
                        q.to_array(),
                        "{name}: boundary vertex {v} moved"
                    );
                } else {
                    assert!(
                        after[v] >= r.epsilon_abs,
                        "{name}: vertex {v}: H = {}",
                        after[v]
                    );
                }
                if !near[v] && p != q {
                    moved_far += 1;
                }
            }
            eprintln!("{name}: {moved_far} vertices moved beyond two rings of the start region");
            assert!(
                r.vertices_moved < n && r.displacement_max_rel < 0.2,
                "{name}: {r:?}"
            );
        }
    }

    #[test]
    fn face_stops_with_a_reported_reason_and_the_boundary_untouched() {
        // face.obj has scan noise far below its triangle size (H down to -1.5e4 with a bbox
        // diagonal of 0.2) and slivers up to 176 degrees; the flow folds triangles at every
        // step size and the correction cannot reach epsilon there (see `RepairStop::Stalled`).
        // A few steps suffice to check that the outcome is reported and nothing else breaks.
        let mesh = test_obj("face.obj");
        let topo = topology(&mesh).unwrap();
        let oriented = oriented_mesh(&mesh, &topo, OrientationChoice::Auto).unwrap();
        let (input, topo) = (&oriented.mesh, &oriented.topology);
        let params = RepairParams {
            iterations_max: 6,
            ..RepairParams::default()
        };
        let repaired = repaired_surface(input, topo, &params, &Monitor::silent()).unwrap();
        let r = repaired.report;
        assert!(!r.converged && r.stop != RepairStop::Converged, "{r:?}");
        let n = input.n_vertices();
        let boundary = topo.boundary_vertex_flags(n);
        let after = mean_curvature(&repaired.mesh, topo);
        let below = (0..n)
            .filter(|&v| !boundary[v] && after[v] < r.epsilon_abs)
            .count();
        assert_eq!(below, r.vertices_below_epsilon);
        assert!(r.h_min_after > r.h_min_before, "{r:?}");
        for v in (0..n).filter(|&v| boundary[v]) {
            assert_eq!(input.positions[v], repaired.mesh.positions[v], "vertex {v}");
        }
    }
}
