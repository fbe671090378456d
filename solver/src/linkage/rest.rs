//! The flat rest state of the linkage: rotating-triangle initial guess at constant lattice spacing, then rigid, non-overlapping projection.

use crate::linkage::kagome::Kagome;
use crate::linkage::lattice::Lattice;
use crate::linkage::quality::{mirrored_triangles, overlapping_pairs, rest_edge_error};
use crate::params::SolverParams;
use crate::progress::{Cancelled, Monitor, Stage};
use crate::projective::{
    ConstraintSet, Projection, ProjectiveSolver, SolveOptions, SolveReport, SolverError,
};
use crate::targets::REST_EDGE_ERROR_MAX;
use glam::{DVec2, DVec3};

/// Weights of the rest-state solve: rigidity dominates, hinge gaps must open, closeness to
/// the initial guess only keeps the free mechanism from drifting.
const WEIGHT_RIGID: f64 = 100.0;
const WEIGHT_HINGE: f64 = 100.0;
const WEIGHT_CLOSENESS: f64 = 1e-3;
/// Smallest admissible gap angle at a hinge (radians): a hair above zero so that two
/// triangles closed onto each other keep a numerically clean separation.
const HINGE_ANGLE_MIN: f64 = 1e-4;

#[derive(Clone, Debug, PartialEq)]
pub struct Rest2dReport {
    /// The constant lattice spacing H of the initial guess.
    pub spacing: f64,
    pub side_min: f64,
    pub side_max: f64,
    pub phases: Vec<SolveReport>,
    pub iterations: usize,
    pub converged: bool,
    pub edge_error: f64,
    pub overlapping_pairs: usize,
    pub mirrored: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum Rest2dError {
    #[error(
        "the deployed triangles range from side {side_min} to {side_max}, more than the factor 2 the linkage can expand; lower scale_ratio_max or add cones"
    )]
    ScaleRange { side_min: f64, side_max: f64 },
    #[error("the rest-state solver failed: {0}")]
    Solver(SolverError),
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    #[error("{got} deployed positions for {expected} linkage vertices")]
    Positions { expected: usize, got: usize },
}

/// Mean deployed side of every triangle.
fn triangle_sides(kagome: &Kagome, deployed: &[DVec3]) -> Vec<f64> {
    kagome
        .triangles
        .iter()
        .map(|t| {
            (0..3)
                .map(|k| (deployed[t[k]] - deployed[t[(k + 1) % 3]]).length())
                .sum::<f64>()
                / 3.0
        })
        .collect()
}

/// The rotating-triangle initial guess (design brief section 2 step 8) and its spacing H.
pub fn rest_initial_guess(
    kagome: &Kagome,
    lattice: &Lattice,
    deployed: &[DVec3],
    pre_open: f64,
) -> Result<(Vec<DVec2>, f64, f64, f64), Rest2dError> {
    let sides = triangle_sides(kagome, deployed);
    let side_min = sides.iter().copied().fold(f64::INFINITY, f64::min);
    let side_max = sides.iter().copied().fold(0.0, f64::max);
    if !(side_min > 0.0 && side_max <= 2.0 * side_min) {
        return Err(Rest2dError::ScaleRange { side_min, side_max });
    }
    let spacing = side_max + pre_open.clamp(0.0, 1.0) * (2.0 * side_min - side_max);
    let scale = spacing / lattice.spacing;
    let mut sum = vec![DVec2::ZERO; kagome.n_vertices()];
    let mut count = vec![0usize; kagome.n_vertices()];
    for (f, t) in kagome.triangles.iter().enumerate() {
        let corners = lattice.faces[f].map(|v| lattice.positions[v] * scale);
        let centre = (corners[0] + corners[1] + corners[2]) / 3.0;
        let s = sides[f];
        // Spacing = 2 s cos(angle): fully open at 0, fully closed at 60 degrees.
        let angle = (spacing / (2.0 * s)).clamp(0.5, 1.0).acos();
        let turn = DVec2::from_angle(if lattice.face_up[f] { angle } else { -angle });
        let grow = 2.0 * s / spacing;
        for (k, &v) in t.iter().enumerate() {
            // Linkage vertex k of face (a, b, c) is the midpoint of corner k and corner k + 1.
            let mid = 0.5 * (corners[k] + corners[(k + 1) % 3]);
            sum[v] += centre + turn.rotate(mid - centre) * grow;
            count[v] += 1;
        }
    }
    let guess = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { *s / c as f64 } else { *s })
        .collect();
    Ok((guess, spacing, side_min, side_max))
}

/// A triangle with the given side lengths laid out counter-clockwise: corner 0 at the
/// origin, corner 1 on the x axis.
fn flat_reference(l01: f64, l12: f64, l20: f64) -> [DVec2; 3] {
    let x = (l01 * l01 + l20 * l20 - l12 * l12) / (2.0 * l01);
    let y = (l20 * l20 - x * x).max(0.0).sqrt();
    [DVec2::ZERO, DVec2::new(l01, 0.0), DVec2::new(x, y)]
}

/// The rest state: from the initial guess, every triangle a rigid copy of its deployed
/// triangle, every hinge gap open, weak closeness to the guess; a second phase re-centres the
/// closeness on the first phase's result so it no longer biases the lengths. Then checked
/// globally for overlaps and mirrored triangles.
pub fn rest_positions(
    kagome: &Kagome,
    lattice: &Lattice,
    deployed: &[DVec3],
    pre_open: f64,
    params: &SolverParams,
    monitor: &Monitor,
) -> Result<(Vec<DVec2>, Rest2dReport), Rest2dError> {
    let n = kagome.n_vertices();
    if deployed.len() != n {
        return Err(Rest2dError::Positions {
            expected: n,
            got: deployed.len(),
        });
    }
    let (guess, spacing, side_min, side_max) =
        rest_initial_guess(kagome, lattice, deployed, pre_open)?;
    let mut cs = ConstraintSet::new();
    for t in &kagome.triangles {
        let l = |a: usize, b: usize| (deployed[t[a]] - deployed[t[b]]).length();
        cs.push(
            Projection::RigidTriangle {
                reference: flat_reference(l(0, 1), l(1, 2), l(2, 0)),
            },
            WEIGHT_RIGID,
            t,
        );
    }
    for g in &kagome.hinge_gaps {
        cs.push(
            Projection::HingeAngle {
                min_angle: HINGE_ANGLE_MIN,
            },
            WEIGHT_HINGE,
            g,
        );
    }
    for (v, p) in guess.iter().enumerate() {
        cs.push(
            Projection::Closeness {
                target: p.extend(0.0),
            },
            WEIGHT_CLOSENESS,
            &[v],
        );
    }
    let mut solver = ProjectiveSolver::new(2, n, cs, None)?;
    let mut x: Vec<f64> = guess.iter().flat_map(|p| p.to_array()).collect();
    let options = SolveOptions {
        iterations_max: params.iterations_max_2d,
        tolerance: params.tolerance,
        anderson_history: crate::linkage::deployed::ANDERSON_HISTORY,
        stage: Stage::Optimize2d,
    };
    let mut phases = vec![solver.solve(&mut x, &options, monitor)?];
    let to_points =
        |x: &[f64]| -> Vec<DVec2> { x.chunks_exact(2).map(|c| DVec2::new(c[0], c[1])).collect() };
    let mut rest = to_points(&x);
    if rest_edge_error(&rest, deployed, &kagome.triangles) > 0.5 * REST_EDGE_ERROR_MAX {
        solver.retarget_closeness(&x);
        phases.push(solver.solve(&mut x, &options, monitor)?);
        rest = to_points(&x);
    }
    let tolerance = 1e-7 * side_min;
    let report = Rest2dReport {
        spacing,
        side_min,
        side_max,
        iterations: phases.iter().map(|r| r.iterations).sum(),
        converged: phases.last().is_some_and(|r| r.converged),
        phases,
        edge_error: rest_edge_error(&rest, deployed, &kagome.triangles),
        overlapping_pairs: overlapping_pairs(&rest, &kagome.triangles, tolerance),
        mirrored: mirrored_triangles(&rest, &kagome.triangles),
    };
    monitor.report(Stage::Optimize2d, 1.0, None, None);
    Ok((rest, report))
}

impl From<SolverError> for Rest2dError {
    fn from(e: SolverError) -> Self {
        match e {
            SolverError::Cancelled(c) => Rest2dError::Cancelled(c),
            other => Rest2dError::Solver(other),
        }
    }
}
