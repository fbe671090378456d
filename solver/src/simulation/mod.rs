//! Deployment check: the static equilibrium of the rigid rest-state triangles under inflation or gravity, solved by damped Newton from a start away from the design, with its stability.
//!
//! Following the paper's "Verification by Simulation", each triangle keeps its rest edge
//! lengths, hinges are the shared vertices, and the anchors are held at their deployed
//! positions (the support frame). The triangles are rigid through stiff edge springs
//! (`sheet`); the load is the pressure on every triangle (p times its vector area, a third to
//! each corner) or the weight of its area. The deployed state under load is where the spring
//! forces balance the load: the force residual, not a kinetic energy, decides convergence.
//!
//! Each Newton step is one numeric Cholesky factorisation on the symbolic analysis made once:
//! of the exact Hessian where that is positive definite, else of a Newton matrix without what
//! makes it indefinite (compressed edges' geometric stiffness and the pressure's derivative,
//! see `sheet::Curvature`, one more factorisation); both carry a damping shift
//! mu M (M the lumped areas) that shrinks after every full step and grows when the line
//! search has to cut one; a step solves (K + mu M) dx = -r, which is one backward-Euler step
//! of the sheet moving through a viscous medium with time step 1 / mu. So the iterates are
//! the path of an overdamped deployment, which is what the `deploy` animation shows. Load
//! continuation would not give a path here: a rigid-triangle mechanism is in equilibrium
//! under no load in every rigid configuration, and the equilibrium's shape does not depend on
//! the load's size, so there is no family of equilibria to follow from the start.
//!
//! The start is the deployed state pulled halfway towards the best-fit plane of the anchors,
//! made rigid again by Newton on the springs alone (the same matrix, no load). Stability is
//! the definiteness of the exact Hessian at the equilibrium (`stability`).

mod sheet;
mod stability;

use crate::linkage::Linkage;
use crate::mesh::closest_point::SurfaceIndex;
use crate::params::Deployment;
use crate::progress::{Cancelled, Monitor, Stage, StageError, Stop};
use crate::targets::DEVIATION_MAX;
use glam::DVec3;
pub use sheet::SheetError;
use sheet::{Curvature, Load, Sheet};
pub use stability::Stability;

/// The load is sized by the edge strain it causes at equilibrium: the membrane tension of a
/// cap of radius R under pressure p is about p R / 2, which an edge of length h carries as a
/// force of about p R h / 2, and with unit axial stiffness the force is the strain. So
/// p = 2 strain / (R h), with R the bbox diagonal. The shape of a rigid-triangle equilibrium
/// does not depend on the load's size; a small strain keeps the springs' own give (the sheet
/// stretching by about this strain) well below the figures measured.
const LOAD_STRAIN: f64 = 1e-6;
/// Load continuation, downwards: the sheet first deploys under a load that strains it by
/// 1e-3, then the load shrinks by tenfold stages to `LOAD_STRAIN`, each stage starting next
/// to its answer (they differ by the springs' give). A Newton step along the mechanism leaves
/// the rigid configurations to second order, and the springs then cut the step to where the
/// stretch costs no more than the load gains, a length that grows with the square root of
/// the load's strain: under the final load alone the deployment creeps over hundreds of
/// steps (measured: 425 on the 60 degree cap at 600 triangles).
const CONTINUATION_STRAINS: [f64; 4] = [1e-3, 1e-4, 1e-5, LOAD_STRAIN];
/// Residual of the intermediate stages, relative to their load: near enough for the next
/// stage to start next to its answer.
const STAGE_TOLERANCE: f64 = 1e-3;
/// Converged when the force residual on the free vertices is below this fraction of the load
/// on them (Euclidean norms over all free coordinates).
const RESIDUAL_TOLERANCE: f64 = 1e-6;
/// The start is rigid again when no edge is strained more than this (a tenth of the strain
/// the load causes).
const START_STRAIN_MAX: f64 = 0.1 * LOAD_STRAIN;
/// The start is the deployed state moved this fraction of the way to the anchors' plane.
const START_PULL: f64 = 0.5;
/// The damping shift starts at the geometric stiffness scale of the load (strain over edge
/// length), may shrink to this fraction of it, and grows by `SHIFT_FACTOR` after a cut step.
const SHIFT_MIN_RATIO: f64 = 1e-8;
const SHIFT_FACTOR: f64 = 4.0;
/// Step halvings in the line search before the step is taken as it is, and factorisations
/// with a growing shift before the matrix is given up as indefinite.
const HALVINGS_MAX: usize = 30;
const REFACTOR_MAX: usize = 20;
/// Frames kept for the animation (evenly spaced over the run, first and last included).
const FRAMES_MAX: usize = 48;

/// What the deployment check found. Not reaching equilibrium, or an unstable one, is a
/// finding reported through `converged`, `stopped` and `stability`, not an error.
#[derive(Clone, Debug, PartialEq)]
pub struct Simulation {
    pub load: Deployment,
    pub converged: bool,
    /// Why the run ended.
    pub stopped: SimulationStop,
    /// Newton steps under load, and those that made the start rigid; each is one
    /// factorisation unless the shift had to grow (`factorisations` counts all).
    pub steps: usize,
    pub start_steps: usize,
    pub factorisations: usize,
    /// Force residual on the free vertices over the load on them, and its tolerance.
    pub residual_relative: f64,
    pub residual_tolerance: f64,
    /// Stability of the equilibrium; `None` when the run did not converge.
    pub stability: Option<Stability>,
    /// Largest and mean vertex distance between equilibrium and optimised deployed state,
    /// over the bbox diagonal of the target (the paper's figure; its worst case is 0.0018).
    pub deviation_max: f64,
    pub deviation_mean: f64,
    /// The vertex with the largest deviation, its designed position and its equilibrium.
    pub worst_vertex: usize,
    pub worst_designed: DVec3,
    pub worst_equilibrium: DVec3,
    /// Distance of the equilibrium's vertices to the target surface, over the bbox diagonal.
    pub target_distance_max: f64,
    pub target_distance_mean: f64,
    /// Largest relative edge-length change at equilibrium (the springs' give under load).
    pub edge_strain_max: f64,
    /// Largest distance of the start from the deployed state, over the bbox diagonal: how far
    /// from the answer the run began.
    pub start_deviation_max: f64,
    pub equilibrium: Vec<DVec3>,
    /// Vertex positions along the run, start and equilibrium included.
    pub frames: Vec<Vec<DVec3>>,
}

impl Simulation {
    /// The check proved the design: an equilibrium was found, it is stable, and it lies
    /// within `DEVIATION_MAX` of the designed shape.
    pub fn verified(&self) -> bool {
        self.converged
            && self.stability.as_ref().is_some_and(|s| s.stable)
            && self.deviation_max <= DEVIATION_MAX
    }
}

/// Why a deployment check ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SimulationStop {
    /// The force residual fell below its tolerance.
    Equilibrium,
    /// The `steps_max` safety net ran out.
    StepCap,
    /// No step lowered the energy: no equilibrium near the path.
    NoDescent,
}

impl SimulationStop {
    /// Words for a warning: "equilibrium", "step cap", "no descent".
    pub fn words(self) -> &'static str {
        match self {
            SimulationStop::Equilibrium => "equilibrium",
            SimulationStop::StepCap => "step cap",
            SimulationStop::NoDescent => "no descent",
        }
    }
}

/// How the check solves, and where it starts, in words for `report.json`.
pub const METHOD: &str = "static equilibrium: damped Newton on stiff edge springs";

/// Where the check starts, in words for `report.json`.
pub fn start_words() -> String {
    format!(
        "the deployed state pulled {START_PULL} of the way to the anchors' best-fit plane, made rigid"
    )
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error("the linkage has no anchors, so nothing holds it to the support frame")]
    NoAnchors,
    #[error("the bounding-box diagonal {0} is not a positive finite length")]
    Scale(f64),
    #[error("deployment simulation: {0}")]
    Sheet(#[from] SheetError),
}

impl StageError for SimulationError {
    fn code(&self) -> &'static str {
        "simulation_failed"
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

    fn offer(&mut self, step: usize, x: &[DVec3]) {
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
        self.frames.push((step, x.to_vec()));
    }

    fn finish(mut self, step: usize, x: &[DVec3]) -> Vec<Vec<DVec3>> {
        if self.frames.last().is_none_or(|(s, _)| *s != step) {
            self.frames.push((step, x.to_vec()));
        }
        self.frames.into_iter().map(|(_, f)| f).collect()
    }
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

/// What one Newton phase is after.
#[derive(Clone, Copy)]
enum Goal {
    /// No edge strained more than `START_STRAIN_MAX` (no load).
    Rigid,
    /// Force residual below this fraction of the load.
    Equilibrium(f64),
}

/// How a Newton phase ended.
#[derive(Clone, Copy)]
struct PhaseEnd {
    reached: bool,
    stopped: SimulationStop,
    steps: usize,
    residual_relative: f64,
}

/// State shared by the phases of one run.
struct Run<'m, 'a> {
    sheet: Sheet,
    monitor: &'m Monitor<'a>,
    steps_max: usize,
    steps_total: usize,
    factorisations: usize,
    /// The geometric stiffness scale of the load (strain over edge length): the damping
    /// shift's unit.
    stiffness_unit: f64,
}

impl Run<'_, '_> {
    /// Damped Newton with an Armijo line search on the energy with the load frozen at the
    /// step's start, from `x` (updated in place) until `goal` or a cap. Every iterate is
    /// offered to `frames`.
    fn newton(
        &mut self,
        x: &mut Vec<DVec3>,
        load: &Load,
        goal: Goal,
        frames: &mut Option<&mut FrameLog>,
    ) -> Result<PhaseEnd, Cancelled> {
        let n = self.sheet.n_vertices;
        let dim = self.sheet.n_unknowns();
        let mut forces = vec![DVec3::ZERO; n];
        let mut residual = vec![0.0; dim];
        let mut free_load = vec![0.0; dim];
        let mut trial = x.clone();
        let mut step = vec![0.0; dim];
        let mut shift = self.stiffness_unit;
        let shift_min = SHIFT_MIN_RATIO * self.stiffness_unit;
        let mut steps = 0;
        loop {
            self.monitor.check()?;
            self.sheet.load_forces(x, load, &mut forces);
            self.sheet.residual(x, &forces, &mut residual);
            self.sheet.free_part(&forces, &mut free_load);
            let residual_norm = norm(&residual);
            let load_norm = norm(&free_load);
            let residual_relative = residual_norm / load_norm.max(f64::MIN_POSITIVE);
            let reached = match goal {
                Goal::Rigid => self.sheet.strain_max(x) <= START_STRAIN_MAX,
                Goal::Equilibrium(tolerance) => residual_relative <= tolerance,
            };
            let end = |stopped, steps| PhaseEnd {
                reached,
                stopped,
                steps,
                residual_relative,
            };
            if reached {
                return Ok(end(SimulationStop::Equilibrium, steps));
            }
            if self.steps_total >= self.steps_max {
                return Ok(end(SimulationStop::StepCap, steps));
            }
            self.monitor.report(
                Stage::Simulate,
                self.steps_total as f64 / self.steps_max as f64,
                Some(self.steps_total),
                Some(residual_relative),
            );

            // The exact Hessian where it is definite (quadratic convergence), else the Newton
            // matrix without its indefinite parts, with the shift grown until it factors.
            let mut factored = false;
            'shifts: for _ in 0..REFACTOR_MAX {
                for curvature in [Curvature::Exact, Curvature::Newton] {
                    self.sheet.assemble(x, load, curvature, shift);
                    self.factorisations += 1;
                    if self.sheet.factor() {
                        factored = true;
                        break 'shifts;
                    }
                }
                shift *= 10.0 * SHIFT_FACTOR;
            }
            if !factored {
                return Ok(end(SimulationStop::NoDescent, steps));
            }
            step.iter_mut().zip(&residual).for_each(|(s, r)| *s = -r);
            self.sheet.solve(&mut step);
            let slope: f64 = dot(&residual, &step);
            let load_along = dot(&free_load, &step);
            steps += 1;
            self.steps_total += 1;

            // Armijo on the frozen-load energy; a full step that lowers the force residual is
            // taken too, because near equilibrium the energy change is below rounding.
            let mut alpha = 1.0;
            let mut accepted = false;
            for halving in 0..=HALVINGS_MAX {
                self.sheet.moved(x, &step, alpha, &mut trial);
                let change = self.sheet.spring_energy_change(x, &trial) - alpha * load_along;
                if change <= 1e-4 * alpha * slope {
                    accepted = true;
                    break;
                }
                if halving == 0 {
                    self.sheet.load_forces(&trial, load, &mut forces);
                    let mut r = vec![0.0; dim];
                    self.sheet.residual(&trial, &forces, &mut r);
                    if norm(&r) < residual_norm {
                        accepted = true;
                        break;
                    }
                }
                alpha *= 0.5;
            }
            if !accepted {
                return Ok(end(SimulationStop::NoDescent, steps));
            }
            std::mem::swap(x, &mut trial);
            shift = if alpha == 1.0 {
                (shift / SHIFT_FACTOR).max(shift_min)
            } else {
                shift * SHIFT_FACTOR
            };
            if let Some(f) = frames.as_deref_mut() {
                f.offer(self.steps_total, x);
            }
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Finds the equilibrium of `linkage` under its own load (`linkage.deployment`) from a start
/// away from the design, and compares it with `linkage.vertices_deployed`. `target` is the
/// target surface and `diagonal` its bbox diagonal; `steps_max` caps the Newton steps of the
/// whole run (a safety net, reported as `SimulationStop::StepCap`).
pub fn simulation(
    linkage: &Linkage,
    target: &SurfaceIndex,
    diagonal: f64,
    steps_max: usize,
    monitor: &Monitor,
) -> Result<Simulation, Stop<SimulationError>> {
    let n = linkage.n_vertices();
    if linkage.anchors.is_empty() {
        return Err(SimulationError::NoAnchors.into());
    }
    if !(diagonal.is_finite() && diagonal > 0.0) {
        return Err(SimulationError::Scale(diagonal).into());
    }
    monitor.check()?;
    monitor.report(Stage::Simulate, 0.0, None, None);
    let deployed = &linkage.vertices_deployed;
    let sheet = Sheet::new(linkage).map_err(SimulationError::from)?;
    let edge_mean = sheet.edge_length_mean().max(f64::MIN_POSITIVE);
    let load = Load {
        deployment: linkage.deployment,
        per_area: 2.0 * LOAD_STRAIN / (diagonal * edge_mean),
    };
    let no_load = Load {
        per_area: 0.0,
        ..load
    };
    let mut run = Run {
        sheet,
        monitor,
        steps_max,
        steps_total: 0,
        factorisations: 0,
        stiffness_unit: LOAD_STRAIN / edge_mean,
    };

    // The start: pulled towards the anchors' plane, then made rigid again.
    let mut is_anchor = vec![false; n];
    for &a in &linkage.anchors {
        is_anchor[a] = true;
    }
    let anchor_points: Vec<DVec3> = linkage.anchors.iter().map(|&a| deployed[a]).collect();
    let (centre, normal) = best_fit_plane(&anchor_points);
    let mut x: Vec<DVec3> = deployed
        .iter()
        .enumerate()
        .map(|(v, &p)| {
            if is_anchor[v] {
                p
            } else {
                p - normal * (START_PULL * (p - centre).dot(normal))
            }
        })
        .collect();
    let start = run.newton(&mut x, &no_load, Goal::Rigid, &mut None)?;
    let start_deviation_max = x
        .iter()
        .zip(deployed)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max)
        / diagonal;

    let mut frames = FrameLog::new();
    frames.offer(run.steps_total, &x);
    let mut end = start;
    if start.reached {
        let mut steps = 0;
        for (k, strain) in CONTINUATION_STRAINS.into_iter().enumerate() {
            let last = k + 1 == CONTINUATION_STRAINS.len();
            let stage = Load {
                per_area: load.per_area * strain / LOAD_STRAIN,
                ..load
            };
            run.stiffness_unit = strain / edge_mean;
            let tolerance = if last {
                RESIDUAL_TOLERANCE
            } else {
                STAGE_TOLERANCE
            };
            end = run.newton(
                &mut x,
                &stage,
                Goal::Equilibrium(tolerance),
                &mut Some(&mut frames),
            )?;
            steps += end.steps;
            if !end.reached {
                break;
            }
        }
        end.steps = steps;
    }
    let converged = end.reached && start.reached;
    let stability = converged.then(|| stability::stability(&mut run.sheet, &x, &load));

    let deviations: Vec<f64> = x
        .iter()
        .zip(deployed)
        .map(|(a, b)| (*a - *b).length() / diagonal)
        .collect();
    let worst_vertex = (0..n)
        .max_by(|&a, &b| deviations[a].total_cmp(&deviations[b]))
        .unwrap_or(0);
    let distances: Vec<f64> = x.iter().map(|&p| target.distance(p) / diagonal).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    monitor.report(
        Stage::Simulate,
        1.0,
        Some(run.steps_total),
        Some(end.residual_relative),
    );
    Ok(Simulation {
        load: linkage.deployment,
        converged,
        stopped: end.stopped,
        steps: if start.reached { end.steps } else { 0 },
        start_steps: start.steps,
        factorisations: run.factorisations,
        residual_relative: end.residual_relative,
        residual_tolerance: RESIDUAL_TOLERANCE,
        stability,
        deviation_max: max(&deviations),
        deviation_mean: mean(&deviations),
        worst_vertex,
        worst_designed: deployed.get(worst_vertex).copied().unwrap_or_default(),
        worst_equilibrium: x.get(worst_vertex).copied().unwrap_or_default(),
        target_distance_max: max(&distances),
        target_distance_mean: mean(&distances),
        edge_strain_max: run.sheet.strain_max(&x),
        start_deviation_max,
        frames: frames.finish(run.steps_total, &x),
        equilibrium: x,
    })
}
