//! Deployment simulation: projective dynamics of the rigid rest-state triangles under inflation or gravity, from a perturbed start to equilibrium.
//!
//! Following the paper's "Verification by Simulation", each triangle keeps its rest edge
//! lengths (three distance constraints), hinges are the shared vertices, and the anchors are
//! held at their deployed positions (the support frame). Projective dynamics (Bouaziz et al.
//! 2014) adds the momentum term m / h^2 |x - s|^2 with the inertial prediction
//! s = q + (1 - damping)(q - q_prev) + h^2 M^-1 f as one closeness constraint per vertex, so
//! the same local/global solver and its once-factored matrix serve every time step.
//!
//! The run starts away from the answer (the deployed state pulled halfway towards the best-fit
//! plane of the anchors, then made rigid again by one zero-load step), deploys under a larger
//! load for speed, then settles under a small measuring load until the kinetic energy is below
//! a tolerance. The figures compare that equilibrium with the optimised deployed state.

use crate::linkage::Linkage;
use crate::mesh::closest_point::SurfaceIndex;
use crate::params::Deployment;
use crate::progress::{Monitor, Stage, StageError, Stop};
use crate::projective::{
    ConstraintSet, Projection, ProjectiveSolver, SolveOptions, SolverError, WrapsSolverError,
};
use glam::DVec3;

/// Weight of every edge-length constraint; the other weights are relative to it.
const EDGE_WEIGHT: f64 = 1.0;
/// Momentum weight m / h^2 of a vertex of average mass, relative to `EDGE_WEIGHT`. Smaller is
/// a longer time step: fewer steps to equilibrium but harder inner solves. Measured on a 60
/// degree cap (600 triangles): 1e-2 needs thousands of steps, 1e-4 and 1e-5 about a hundred,
/// with the same equilibrium. Shrinking it in proportion to the vertex count was worse on
/// the same cap at 2k and 8k triangles: 215 and 814 steps instead of 109 and 505, and two
/// to five times the deviation, from runs that stopped in a slow creep.
const INERTIA_RATIO: f64 = 1e-4;
/// Anchors are the support frame; their closeness weight makes them practically immovable
/// while keeping the matrix well conditioned.
const ANCHOR_WEIGHT: f64 = 1e4;
/// Fraction of the velocity lost per step.
const DAMPING: f64 = 0.3;
/// The load is expressed as the edge strain it causes at equilibrium (pressure p gives the
/// membrane tension T ~ p R / 2, so strain ~ p R / (2 w) with R the bbox diagonal): the
/// deploy phase moves quickly, the settle phase measures with a nearly inextensible sheet.
const LOAD_STRAIN_DEPLOY: f64 = 1e-3;
const LOAD_STRAIN_SETTLE: f64 = 1e-5;
/// The kinetic energy is measured against the load: the sum of m |v|^2 over the sum of
/// m |f / m|^2 (the energy of one free step under the load), so it is scale free and its
/// square root estimates the force imbalance over the load (divided by the damping). The
/// deploy phase ends below `SETTLE_KINETIC_ENERGY`; equilibrium is below the tolerance,
/// where the remaining imbalance is about 0.03% of the load. On the 60 degree cap at 8k
/// triangles a tolerance of 1e-7 moved the deviation from 3.50e-5 to 3.55e-5 of the bbox
/// diagonal, for 65% more steps (831 instead of 505).
const SETTLE_KINETIC_ENERGY: f64 = 1e-4;
const KINETIC_ENERGY_TOLERANCE: f64 = 1e-6;
/// Local/global iterations per time step, and their stopping tolerance. Too few (5) let the
/// kinetic energy fall below its tolerance while the state still creeps, and the reported
/// equilibrium is then off by several times the true deviation.
const INNER_ITERATIONS_MAX: usize = 20;
const INNER_TOLERANCE: f64 = 1e-11;
/// Work cap in vertex-iterations (vertices times local/global iterations, 0.3 to 0.7
/// microseconds each on one core in the benchmark): the 60 degree cap needed 318 steps at 2k
/// triangles and 242 at 8k (at most 6.3e7 vertex-iterations there, start-up solve included),
/// but larger linkages need more than the cap allows; they stop here, deterministically
/// (about 46 s at 100k triangles), and report that they did not reach equilibrium.
/// `solver.iterations_max_simulation` = 0 skips the simulation.
const VERTEX_ITERATIONS_MAX: f64 = 7e7;
/// Frames kept for the animation (evenly spaced over the run, first and last included).
const FRAMES_MAX: usize = 48;

/// What a simulation run found. Not reaching equilibrium within the step cap is reported
/// through `converged`, not as an error.
#[derive(Clone, Debug, PartialEq)]
pub struct Simulation {
    pub load: Deployment,
    pub converged: bool,
    /// Why the run ended: "equilibrium", "step_cap" or "work_cap".
    pub stopped: &'static str,
    /// Time steps run, and local/global iterations over all of them.
    pub steps: usize,
    pub iterations: usize,
    /// Kinetic energy of the last step over the energy of one free step under the load.
    pub kinetic_energy_relative: f64,
    pub kinetic_energy_tolerance: f64,
    /// Largest and mean vertex distance between equilibrium and optimised deployed state,
    /// over the bbox diagonal of the target (the paper's figure; its worst case is 0.0018).
    pub deviation_max: f64,
    pub deviation_mean: f64,
    /// Distance of the equilibrium's vertices to the target surface, over the bbox diagonal.
    pub target_distance_max: f64,
    pub target_distance_mean: f64,
    /// Largest relative edge-length change at equilibrium (the sheet's stretch under load).
    pub edge_strain_max: f64,
    /// Largest distance of the start from the deployed state, over the bbox diagonal: how far
    /// from the answer the run began.
    pub start_deviation_max: f64,
    pub equilibrium: Vec<DVec3>,
    /// Vertex positions at evenly spaced steps, start and equilibrium included.
    pub frames: Vec<Vec<DVec3>>,
}

impl Simulation {
    /// The figures for `report.json` (positions are not part of the report).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "run": true,
            "load": self.load.name(),
            "converged": self.converged,
            "stopped": self.stopped,
            "steps": self.steps,
            "iterations": self.iterations,
            "kinetic_energy_relative": self.kinetic_energy_relative,
            "kinetic_energy_tolerance": self.kinetic_energy_tolerance,
            "deviation_max": self.deviation_max,
            "deviation_mean": self.deviation_mean,
            "target_distance_max": self.target_distance_max,
            "target_distance_mean": self.target_distance_mean,
            "edge_strain_max": self.edge_strain_max,
            "start_deviation_max": self.start_deviation_max,
            "frames": self.frames.len(),
        })
    }
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error("the linkage has no anchors, so nothing holds it to the support frame")]
    NoAnchors,
    #[error("the linkage has {rest} rest positions for {deployed} deployed vertices")]
    Mismatch { rest: usize, deployed: usize },
    #[error("triangle {triangle} refers to vertex {vertex}, but the linkage has {n} vertices")]
    VertexOutOfRange {
        triangle: usize,
        vertex: usize,
        n: usize,
    },
    #[error("the bounding-box diagonal {0} is not a positive finite length")]
    Scale(f64),
    #[error("deployment simulation: {0}")]
    Solver(SolverError),
}

impl StageError for SimulationError {}

impl WrapsSolverError for SimulationError {
    fn solver_failed(e: SolverError) -> Self {
        SimulationError::Solver(e)
    }
}

/// Keeps at most `FRAMES_MAX` evenly spaced frames without knowing the run's length: when
/// full, every other frame is dropped and the stride doubles.
struct FrameLog {
    stride: usize,
    frames: Vec<(usize, Vec<DVec3>)>,
}

impl FrameLog {
    fn new() -> Self {
        Self {
            stride: 1,
            frames: Vec::new(),
        }
    }

    fn offer(&mut self, step: usize, x: &[f64]) {
        if !step.is_multiple_of(self.stride) {
            return;
        }
        if self.frames.len() == FRAMES_MAX - 1 {
            self.stride *= 2;
            let stride = self.stride;
            self.frames.retain(|(s, _)| s.is_multiple_of(stride));
            if !step.is_multiple_of(stride) {
                return;
            }
        }
        self.frames.push((step, points(x)));
    }

    fn finish(mut self, step: usize, x: &[f64]) -> Vec<Vec<DVec3>> {
        if self.frames.last().is_none_or(|(s, _)| *s != step) {
            self.frames.push((step, points(x)));
        }
        self.frames.into_iter().map(|(_, f)| f).collect()
    }
}

fn points(x: &[f64]) -> Vec<DVec3> {
    x.chunks_exact(3)
        .map(|c| DVec3::new(c[0], c[1], c[2]))
        .collect()
}

fn flat(points: &[DVec3]) -> Vec<f64> {
    points.iter().flat_map(|p| p.to_array()).collect()
}

/// The centroid of `pts` and the unit normal of the plane that fits them best in the least
/// squares sense: the eigenvector of their covariance with the smallest eigenvalue. The
/// normal's sign is arbitrary; degenerate input (fewer than three distinct points) gives +z.
fn best_fit_plane(pts: &[DVec3]) -> (DVec3, DVec3) {
    let c = pts.iter().sum::<DVec3>() / pts.len().max(1) as f64;
    let mut cov = faer::Mat::<f64>::zeros(3, 3);
    for p in pts {
        let d = (*p - c).to_array();
        for r in 0..3 {
            for k in 0..3 {
                cov[(r, k)] += d[r] * d[k];
            }
        }
    }
    let normal = cov
        .self_adjoint_eigen(faer::Side::Lower)
        .ok()
        .map(|eig| {
            let u = eig.U();
            DVec3::new(u[(0, 0)], u[(1, 0)], u[(2, 0)])
        })
        .filter(|n| n.is_finite() && n.length_squared() > 0.5)
        .unwrap_or(DVec3::Z);
    (c, normal.normalize())
}

/// Unit load direction per vertex times the load per unit area, accumulated from the faces:
/// pressure along each triangle's normal (its counter-clockwise side, the outward side of the
/// design) or gravity along -z, a third of each triangle's area to each corner.
fn load_forces(
    load: Deployment,
    triangles: &[[usize; 3]],
    rest_areas: &[f64],
    x: &[f64],
    per_area: f64,
    forces: &mut [DVec3],
) {
    forces.iter_mut().for_each(|f| *f = DVec3::ZERO);
    let p = |v: usize| DVec3::new(x[3 * v], x[3 * v + 1], x[3 * v + 2]);
    for (t, tri) in triangles.iter().enumerate() {
        let f = match load {
            Deployment::Inflation => {
                let n = (p(tri[1]) - p(tri[0])).cross(p(tri[2]) - p(tri[0]));
                // |n| / 2 is the current area; a rigid triangle keeps its rest area.
                n.normalize_or_zero() * (per_area * rest_areas[t] / 3.0)
            }
            Deployment::Gravity => DVec3::new(0.0, 0.0, -per_area * rest_areas[t] / 3.0),
        };
        for &v in tri {
            forces[v] += f;
        }
    }
}

/// Simulates the deployment of `linkage` under its own load (`linkage.deployment`) and
/// compares the equilibrium with `linkage.vertices_deployed`. `target` is the target surface
/// and `diagonal` its bbox diagonal; `steps_max` caps the time steps.
pub fn simulation(
    linkage: &Linkage,
    target: &SurfaceIndex,
    diagonal: f64,
    steps_max: usize,
    monitor: &Monitor,
) -> Result<Simulation, Stop<SimulationError>> {
    let n = linkage.n_vertices();
    if linkage.vertices_rest.len() != n {
        return Err(SimulationError::Mismatch {
            rest: linkage.vertices_rest.len(),
            deployed: n,
        }
        .into());
    }
    if let Some((triangle, &vertex)) = linkage
        .triangles
        .iter()
        .enumerate()
        .find_map(|(t, tri)| tri.iter().find(|&&v| v >= n).map(|v| (t, v)))
    {
        return Err(SimulationError::VertexOutOfRange {
            triangle,
            vertex,
            n,
        }
        .into());
    }
    if linkage.anchors.is_empty() {
        return Err(SimulationError::NoAnchors.into());
    }
    if !(diagonal.is_finite() && diagonal > 0.0) {
        return Err(SimulationError::Scale(diagonal).into());
    }
    monitor.check()?;
    monitor.report(Stage::Simulate, 0.0, None, None);
    let deployed = &linkage.vertices_deployed;
    let rest = &linkage.vertices_rest;
    let mut is_anchor = vec![false; n];
    for &a in &linkage.anchors {
        is_anchor[a] = true;
    }

    // Lumped masses from the rest areas (a rigid triangle keeps its area).
    let rest_areas: Vec<f64> = linkage
        .triangles
        .iter()
        .map(|t| {
            0.5 * (rest[t[1]] - rest[t[0]])
                .perp_dot(rest[t[2]] - rest[t[0]])
                .abs()
        })
        .collect();
    let mut mass = vec![0.0; n];
    for (t, tri) in linkage.triangles.iter().enumerate() {
        for &v in tri {
            mass[v] += rest_areas[t] / 3.0;
        }
    }
    let mass_mean = mass.iter().sum::<f64>() / n.max(1) as f64;
    let momentum: Vec<f64> = mass
        .iter()
        .map(|m| INERTIA_RATIO * EDGE_WEIGHT * (m / mass_mean).max(1e-6))
        .collect();

    let mut cs = ConstraintSet::new();
    let mut edges = Vec::with_capacity(3 * linkage.triangles.len());
    for tri in &linkage.triangles {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let length = (rest[a] - rest[b]).length();
            cs.push(Projection::Distance { length }, EDGE_WEIGHT, &[a, b]);
            edges.push((a, b, length));
        }
    }
    for v in 0..n {
        let weight = if is_anchor[v] {
            ANCHOR_WEIGHT
        } else {
            momentum[v]
        };
        cs.push(
            Projection::Closeness {
                target: deployed[v],
            },
            weight,
            &[v],
        );
    }
    let mut solver = ProjectiveSolver::new(3, n, cs, None)?;
    let quiet = monitor.quiet();
    let inner = SolveOptions {
        iterations_max: INNER_ITERATIONS_MAX,
        tolerance: INNER_TOLERANCE,
        anderson_history: 5,
        stage: Stage::Simulate,
    };

    // The start: pulled halfway towards the anchors' plane, then one zero-load step with the
    // pulled state as the prediction makes it rigid again (the closest rigid configuration).
    let anchor_points: Vec<DVec3> = linkage.anchors.iter().map(|&a| deployed[a]).collect();
    let (centre, normal) = best_fit_plane(&anchor_points);
    let pulled: Vec<DVec3> = deployed
        .iter()
        .enumerate()
        .map(|(v, &p)| {
            if is_anchor[v] {
                p
            } else {
                p - normal * (0.5 * (p - centre).dot(normal))
            }
        })
        .collect();
    let mut q = flat(&pulled);
    solver.retarget_closeness(&q);
    let rigid_again = SolveOptions {
        iterations_max: 20 * INNER_ITERATIONS_MAX,
        ..inner
    };
    let report = solver.solve(&mut q, &rigid_again, &quiet)?;
    let mut iterations = report.iterations;
    let start_deviation_max = points(&q)
        .iter()
        .zip(deployed)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max)
        / diagonal;

    let ke_tolerance = KINETIC_ENERGY_TOLERANCE;
    let mut q_prev = q.clone();
    let mut s = vec![0.0; 3 * n];
    let mut x = vec![0.0; 3 * n];
    let mut forces = vec![DVec3::ZERO; n];
    let mut frames = FrameLog::new();
    frames.offer(0, &q);
    let mut settling = false;
    let mut converged = false;
    let mut ke_relative = f64::INFINITY;
    let mut steps = 0;
    let mut stopped = "step_cap";
    for step in 1..=steps_max {
        if (iterations * n) as f64 > VERTEX_ITERATIONS_MAX {
            stopped = "work_cap";
            break;
        }
        monitor.check()?;
        let strain = if settling {
            LOAD_STRAIN_SETTLE
        } else {
            LOAD_STRAIN_DEPLOY
        };
        let per_area = 2.0 * strain * EDGE_WEIGHT / diagonal;
        load_forces(
            linkage.deployment,
            &linkage.triangles,
            &rest_areas,
            &q,
            per_area,
            &mut forces,
        );
        for v in 0..n {
            for k in 0..3 {
                let i = 3 * v + k;
                s[i] = if is_anchor[v] {
                    deployed[v][k]
                } else {
                    q[i] + (1.0 - DAMPING) * (q[i] - q_prev[i]) + forces[v][k] / momentum[v]
                };
            }
        }
        solver.retarget_closeness(&s);
        // Start the inner solve from the force-free prediction: at equilibrium that is the
        // answer itself, so a solve that stops early cannot shift the equilibrium it finds.
        for i in 0..3 * n {
            x[i] = q[i] + (1.0 - DAMPING) * (q[i] - q_prev[i]);
        }
        let report = solver.solve(&mut x, &inner, &quiet)?;
        iterations += report.iterations;
        let mut ke = 0.0;
        let mut free = 0.0;
        for v in 0..n {
            if !is_anchor[v] {
                free += forces[v].length_squared() / momentum[v];
            }
            let d = DVec3::new(
                x[3 * v] - q[3 * v],
                x[3 * v + 1] - q[3 * v + 1],
                x[3 * v + 2] - q[3 * v + 2],
            );
            ke += momentum[v] * d.length_squared();
        }
        ke_relative = ke / free.max(f64::MIN_POSITIVE);
        std::mem::swap(&mut q_prev, &mut q);
        q.copy_from_slice(&x);
        steps = step;
        frames.offer(step, &q);
        monitor.report(
            Stage::Simulate,
            step as f64 / steps_max as f64,
            Some(step),
            Some(ke_relative),
        );
        if !settling && ke_relative < SETTLE_KINETIC_ENERGY && step > 1 {
            settling = true;
        } else if settling && ke_relative < ke_tolerance {
            converged = true;
            stopped = "equilibrium";
            break;
        }
    }

    let equilibrium = points(&q);
    let deviations: Vec<f64> = equilibrium
        .iter()
        .zip(deployed)
        .map(|(a, b)| (*a - *b).length() / diagonal)
        .collect();
    let distances: Vec<f64> = equilibrium
        .iter()
        .map(|&p| target.distance(p) / diagonal)
        .collect();
    let edge_strain_max = edges
        .iter()
        .filter(|(_, _, l)| *l > 0.0)
        .map(|&(a, b, l)| ((equilibrium[a] - equilibrium[b]).length() - l).abs() / l)
        .fold(0.0, f64::max);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    monitor.report(Stage::Simulate, 1.0, Some(steps), Some(ke_relative));
    Ok(Simulation {
        load: linkage.deployment,
        converged,
        stopped,
        steps,
        iterations,
        kinetic_energy_relative: ke_relative,
        kinetic_energy_tolerance: ke_tolerance,
        deviation_max: max(&deviations),
        deviation_mean: mean(&deviations),
        target_distance_max: max(&distances),
        target_distance_mean: mean(&distances),
        edge_strain_max,
        start_deviation_max,
        frames: frames.finish(steps, &q),
        equilibrium,
    })
}
