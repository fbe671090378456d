//! The deployed (maximally expanded) linkage on the target surface: paper equation 2 solved by the projective solver.

use crate::linkage::kagome::Kagome;
use crate::linkage::quality::{
    cocircularity_error, equilateral_error, mean_edge_length, surface_distance_relative,
};
use crate::mesh::closest_point::SurfaceIndex;
use crate::params::SolverParams;
use crate::progress::{Monitor, Stage, StageError, Stop};
use crate::projective::{
    ConstraintSet, Projection, ProjectiveSolver, SolveOptions, SolveReport, SolverError,
    WrapsSolverError,
};
use crate::targets::{COCIRCULARITY_ERROR_MAX, SURFACE_DISTANCE_MAX};
use glam::DVec3;

/// Anderson history used by the linkage solves (Peng et al. use 5 to 10).
pub const ANDERSON_HISTORY: usize = 6;

/// How the deployed-state optimisation went.
#[derive(Clone, Debug, PartialEq)]
pub struct Optimize3dReport {
    /// One report per phase: the paper's weights first, then (when needed) the phase with a
    /// strengthened surface term.
    pub phases: Vec<SolveReport>,
    pub iterations: usize,
    pub converged: bool,
    pub equilateral_error: f64,
    pub cocircularity_error: f64,
    pub surface_distance: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum Optimize3dError {
    #[error("the deployed-state solver failed: {0}")]
    Solver(SolverError),
    #[error("{got} initial positions for {expected} linkage vertices")]
    Positions { expected: usize, got: usize },
    #[error("{got} conformal sides for {expected} linkage triangles")]
    Sides { expected: usize, got: usize },
}

/// Runs equation 2 (co-circular, coplanar openings; equilateral triangles; vertices on the
/// surface) with a size term (each triangle's side near `conformal_sides`, one per triangle)
/// from `initial` and returns the deployed positions.
///
/// With the paper's weights 100 / 100 / 1 the surface term is soft: the solution sits off the
/// surface by the discretisation error of the other two terms. When that exceeds
/// `SURFACE_DISTANCE_MAX / 2` of the bounding-box diagonal, a second phase multiplies the
/// surface weight by 100 (one more numeric factorisation on the same symbolic analysis) and
/// continues from the first phase's result.
pub fn deployed_positions(
    kagome: &Kagome,
    initial: &[DVec3],
    conformal_sides: &[f64],
    surface: &SurfaceIndex,
    bbox_diagonal: f64,
    params: &SolverParams,
    monitor: &Monitor,
) -> Result<(Vec<DVec3>, Optimize3dReport), Stop<Optimize3dError>> {
    let n = kagome.n_vertices();
    if initial.len() != n {
        return Err(Optimize3dError::Positions {
            expected: n,
            got: initial.len(),
        }
        .into());
    }
    if conformal_sides.len() != kagome.triangles.len() {
        return Err(Optimize3dError::Sides {
            expected: kagome.triangles.len(),
            got: conformal_sides.len(),
        }
        .into());
    }
    let mut cs = ConstraintSet::new();
    for o in &kagome.openings {
        cs.push(Projection::Circle, params.weight_expand, o);
    }
    for t in &kagome.triangles {
        let [a, b, c] = t.map(|v| initial[v]);
        cs.push(
            Projection::Equilateral {
                normal: (b - a).cross(c - a),
            },
            params.weight_equilateral,
            t,
        );
    }
    // Equation 2 leaves two families of motions free. Every triangle may scale, and the
    // "breathing" mode that grows the up triangles and shrinks the down ones keeps every
    // opening co-circular (an equiangular hexagon with alternating sides is cyclic); near the
    // rim, triangles whose corners no opening holds scale freely too. Where the other terms
    // cannot all be met (coarse lattices on curved or repaired regions) their residual flows
    // into these motions and sizes run away, up triangles and down triangles in opposite
    // directions. The size term holds each triangle to the side the conformal map gives it,
    // which the paper's terms agree with up to the discretisation error, so it chooses among
    // the free motions without fighting the others.
    for (t, &side) in kagome.triangles.iter().zip(conformal_sides) {
        cs.push(
            Projection::Spread {
                radius: side / 3f64.sqrt(),
            },
            params.weight_equilateral,
            t,
        );
    }
    for v in 0..n {
        cs.push(Projection::ClosestOnSurface, params.weight_surface, &[v]);
    }
    let mut solver = ProjectiveSolver::new(3, n, cs, Some(surface))?;
    let mut x: Vec<f64> = initial.iter().flat_map(|p| p.to_array()).collect();
    let options = SolveOptions {
        iterations_max: params.iterations_max_3d,
        tolerance: params.tolerance,
        anderson_history: ANDERSON_HISTORY,
        stage: Stage::Optimize3d,
    };
    let mut phases = vec![solver.solve(&mut x, &options, monitor)?];
    let positions = |x: &[f64]| -> Vec<DVec3> {
        x.chunks_exact(3)
            .map(|c| DVec3::new(c[0], c[1], c[2]))
            .collect()
    };
    let mut p = positions(&x);
    let mut surface_distance = surface_distance_relative(&p, surface, bbox_diagonal);
    if surface_distance > 0.5 * SURFACE_DISTANCE_MAX {
        let boosted = |proj: &Projection| matches!(proj, Projection::ClosestOnSurface);
        phases.push(boosted_phase(
            &mut solver,
            &mut x,
            boosted,
            100.0,
            &options,
            monitor,
        )?);
        p = positions(&x);
        surface_distance = surface_distance_relative(&p, surface, bbox_diagonal);
    }
    let mut mean_edge = mean_edge_length(&p, &kagome.triangles);
    // Where the surface has negative Gaussian curvature the openings trade circularity for
    // closeness to the surface; a last phase with the expansion term ten times stronger
    // restores the co-circularity target when needed.
    if cocircularity_error(&p, &kagome.openings, mean_edge) > 0.5 * COCIRCULARITY_ERROR_MAX {
        let boosted = |proj: &Projection| matches!(proj, Projection::Circle);
        phases.push(boosted_phase(
            &mut solver,
            &mut x,
            boosted,
            10.0,
            &options,
            monitor,
        )?);
        p = positions(&x);
        surface_distance = surface_distance_relative(&p, surface, bbox_diagonal);
        mean_edge = mean_edge_length(&p, &kagome.triangles);
    }
    monitor.report(Stage::Optimize3d, 1.0, None, None);
    let report = Optimize3dReport {
        iterations: phases.iter().map(|r| r.iterations).sum(),
        converged: phases.last().is_some_and(|r| r.converged),
        phases,
        equilateral_error: equilateral_error(&p, &kagome.triangles),
        cocircularity_error: cocircularity_error(&p, &kagome.openings, mean_edge),
        surface_distance,
    };
    Ok((p, report))
}

/// One more solve from `x` with the weights of the constraints `boosted` selects multiplied by
/// `factor` (a numeric refactorisation; the symbolic analysis is kept).
fn boosted_phase(
    solver: &mut ProjectiveSolver,
    x: &mut [f64],
    boosted: impl Fn(&Projection) -> bool,
    factor: f64,
    options: &SolveOptions,
    monitor: &Monitor,
) -> Result<SolveReport, Stop<SolverError>> {
    solver.reweight(|proj| if boosted(proj) { factor } else { 1.0 })?;
    solver.solve(x, options, monitor)
}

impl StageError for Optimize3dError {
    fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

impl WrapsSolverError for Optimize3dError {
    fn solver_failed(e: SolverError) -> Self {
        Optimize3dError::Solver(e)
    }
}
