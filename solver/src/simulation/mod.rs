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
//! see `sheet::Curvature`, one more factorisation, whose step near equilibrium is refined
//! towards the exact Hessian's by `krylov`); both carry a damping shift
//! mu M (M the lumped areas) that shrinks after every full step and grows when the line
//! search has to cut one; a step solves (K + mu M) dx = -r, which is one backward-Euler step
//! of the sheet moving through a viscous medium with time step 1 / mu. The line search
//! measures each step with its second-order correction (`Sheet::second_order_correction`,
//! one more solve with the same factor), which takes out the edges' stretch that a step along
//! the mechanism makes to second order, so the stiff springs no longer cut the steps short.
//! So the iterates are the path of an overdamped deployment, which is what the `deploy` animation shows. Load
//! continuation would not give a path here: a rigid-triangle mechanism is in equilibrium
//! under no load in every rigid configuration, and the equilibrium's shape does not depend on
//! the load's size, so there is no family of equilibria to follow from the start.
//!
//! The start is the deployed state pulled halfway towards the best-fit plane of the anchors
//! (less, where that cannot be made rigid: `START_PULLS`), made rigid again by Newton on the
//! springs alone (the same matrix, no load). Stability is the definiteness of the exact
//! Hessian at the equilibrium (`stability`).
//!
//! A tube has no anchors: it is held by its balloon. Its seam pairs are one hinge each, and
//! the start is the rest state rolled onto a cylinder, as the stent is crimped onto the
//! balloon, placed in the design's frame. A free rim has no equilibrium under pressure (see
//! `rim_corners`), so the rims' free corners are carried open first, as a balloon's ends
//! inflate first, to where the design has them, the tube analogue of a sheet's anchors; then
//! the pressure alone deploys the rest, and the equilibrium is rigidly aligned with the
//! design before it is measured.

mod krylov;
mod sheet;
mod stability;

use crate::linkage::Linkage;
use crate::mesh::closest_point::SurfaceIndex;
use crate::params::Deployment;
use crate::progress::{Cancelled, Monitor, Stage, StageError, Stop};
use crate::targets::DEVIATION_MAX;
use glam::{DMat3, DVec2, DVec3};
use krylov::krylov_step;
pub use sheet::SheetError;
use sheet::{Curvature, Load, Sheet};
pub use stability::Stability;
use std::f64::consts::PI;

/// The load is sized by the edge strain it causes at equilibrium: the membrane tension of a
/// cap of radius R under pressure p is about p R / 2, which an edge of length h carries as a
/// force of about p R h / 2, and with unit axial stiffness the force is the strain. So
/// p = 2 strain / (R h), with R the bbox diagonal. The shape of a rigid-triangle equilibrium
/// does not depend on the load's size; a small strain keeps the springs' own give (the sheet
/// stretching by about this strain) well below the figures measured, here a hundred times
/// below the deviation's limit. It must not be smaller: the load on a vertex shrinks with
/// h / R while the rounding of its spring forces does not (`Sheet::residual_floor`), and under
/// a strain of 1e-6 the floor on the 100,000-triangle cap was 1.6e-4 of the load, so its
/// residual was rounding noise and Newton stopped at the step cap (measured: under 1e-5 and
/// with `krylov`'s refinement, converged and stable in 171 steps; under 1e-5 without it, still
/// the step cap).
const LOAD_STRAIN: f64 = 1e-5;
/// Load continuation, downwards: the sheet first deploys under a load that strains it by
/// 1e-2, then the load shrinks by tenfold stages to `LOAD_STRAIN`, each stage starting next
/// to its answer (they differ by the springs' give). A Newton step along the mechanism leaves
/// the rigid configurations to second order, and the springs then cut the step to where the
/// stretch costs no more than the load gains, a length that grows with the square root of
/// the load's strain: under the final load alone the deployment creeps over hundreds of
/// steps (measured: 425 on the 60 degree cap at 600 triangles). Deploying first under 1e-2
/// rather than 1e-3 takes the 8000-triangle cap's deployment from 41 steps to 30, and the
/// 100,000-triangle cap's first stage to equilibrium in 36 steps, where under 1e-3 it was
/// still wandering after 90.
const CONTINUATION_STRAINS: [f64; 4] = [1e-2, 1e-3, 1e-4, LOAD_STRAIN];
/// Residual of the intermediate stages, relative to their load: near enough for the next
/// stage to start next to its answer.
const STAGE_TOLERANCE: f64 = 1e-3;
/// Converged when the force residual on the free vertices is below this fraction of the load
/// on them (Euclidean norms over all free coordinates), or below the rounding floor of the
/// spring forces where that is higher (`Sheet::residual_floor`, reported as the tolerance).
const RESIDUAL_TOLERANCE: f64 = 1e-6;
/// The start is rigid again when no edge is strained more than this (a tenth of the strain
/// the load causes).
const START_STRAIN_MAX: f64 = 0.1 * LOAD_STRAIN;
/// A sheet's start is the deployed state moved the first of these fractions of the way to the
/// anchors' plane, and the next ones in turn when it cannot be made rigid again. A tall sheet
/// (a vase cut open along a seam, its anchors on both rims and the seam) pulled halfway to its
/// anchors' plane is squashed through itself, and Newton on the springs alone finds no way back
/// out (measured: the 2000-triangle corpus vase ends "no descent" after 222 steps); a smaller
/// pull starts it closer, still many tolerances away.
const START_PULLS: [f64; 3] = [0.5, 0.2, 0.05];
/// Near equilibrium (a residual below this fraction of the load), a step with the Newton
/// matrix is refined towards the exact Hessian's (`krylov`). Farther out the path runs along
/// the mechanism, where the exact model is worth less than the damped step: refining every
/// Newton-matrix step took the 8000-triangle cap's deployment from 41 steps to 52.
const KRYLOV_RESIDUAL_MAX: f64 = 1.0;
/// After the exact Hessian failed to factor, this many steps use the Newton matrix before the
/// exact one is tried again: far from equilibrium it fails step after step (measured: every
/// step of the 8000-triangle cap's start), and each failure costs a factorisation.
const EXACT_RETRY_STEPS: usize = 4;
/// Each start but the last may use this fraction (one over it) of the run's step cap: a rigid
/// start normally takes 10 to 40 steps.
const START_SHARE_DIVISOR: usize = 4;
/// A tube's rims are carried from the crimped start to the design in this many stages, each
/// an equilibrium, so that no stage asks the springs for more than a small step.
const CARRY_STAGES: usize = 8;
/// Residual of the carry stages before the last, relative to their load: they are a path to
/// the last, not answers.
const CARRY_TOLERANCE: f64 = 0.3;
/// The load of the carry stages strains the sheet this much. A Newton step along the
/// mechanism is cut by the springs to a length that grows with the load's strain, and the
/// carry moves the sheet from the crimped radius to the design's: measured on the 4000-triangle
/// stent, the carry stages take 5660 steps under a strain of 1e-3, 1173 under 3e-2 and 657
/// under 1e-1, and reach the same equilibrium. The load continuation then starts from 1e-3.
const CARRY_STRAIN: f64 = 1e-1;
/// The damping shift starts at the geometric stiffness scale of the load (strain over edge
/// length), may shrink to this fraction of it, and grows by `SHIFT_FACTOR` after a cut step.
/// A continuation stage after the first starts next to its answer, so it starts with the shift
/// the stage before ended with (times `SHIFT_FACTOR`): from the unit again, each stage spent
/// its first four steps shrinking the shift (measured on the 8000-triangle cap: 17 steps for
/// the three later stages, 7 now).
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
    /// Where the run started (`Start::words` for the report).
    pub start: Start,
    /// The equilibrium was rigidly aligned with the design before it was measured (a tube,
    /// whose position is its balloon's), and the seam pairs merged into one hinge each.
    pub aligned: bool,
    pub seams_merged: usize,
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
    /// The check ended at an equilibrium, and a stable one.
    pub fn at_stable_equilibrium(&self) -> bool {
        self.converged && self.stability.as_ref().is_some_and(|s| s.stable)
    }

    /// The check proved the design: an equilibrium was found, it is stable, and it lies
    /// within `DEVIATION_MAX` of the designed shape.
    pub fn verified(&self) -> bool {
        self.at_stable_equilibrium() && self.deviation_max <= DEVIATION_MAX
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

/// Where a deployment check starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// The deployed state pulled this fraction of the way towards the anchors' best-fit plane
    /// (a sheet on its frame).
    Pulled(f64),
    /// The rest state rolled onto a cylinder whose circumference is the period, its rims then
    /// carried open (a tube on its balloon).
    Rolled,
    /// The deployed state shrunk by this factor about its centroid (a closed linkage on its
    /// balloon, before inflation).
    Shrunk(f64),
}

impl Start {
    /// Where the check starts, in words for `report.json`.
    pub fn words(self) -> String {
        match self {
            Start::Pulled(pull) => format!(
                "the deployed state pulled {pull} of the way to the anchors' best-fit plane, \
                 made rigid"
            ),
            Start::Rolled => format!(
                "the flat rest state rolled onto a cylinder of the period's circumference (the \
                 crimped stent), made rigid; the rims' free corners carried to the design in \
                 {CARRY_STAGES} stages, as the balloon's ends open first"
            ),
            Start::Shrunk(factor) => format!(
                "the deployed state shrunk to {factor} of its size about its centroid, made \
                 rigid; no anchors, the pressure on every triangle and opening"
            ),
        }
    }
}

/// Why a simulation could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    #[error("the linkage has no anchors and no seams, so nothing holds it to the support frame")]
    NoAnchors,
    #[error("a linkage held by nothing can only be inflated: gravity needs a support frame")]
    GravityUnsupported,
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
            // The start is kept whatever its step: the animation begins where the run did.
            let first = self.frames.first().map(|(s, _)| *s);
            self.frames
                .retain(|(s, _)| Some(*s) == first || s.is_multiple_of(stride));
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

/// One stage of the deployment after the start: the load's strain, the residual it must reach,
/// and for a tube's carry the fraction of the way its rims are carried to the design.
struct Phase {
    strain: f64,
    tolerance: f64,
    carried: Option<f64>,
    /// The stage follows the one before it next to its answer, so it starts with the damping
    /// shift that one ended with.
    follows: bool,
}

/// How a Newton phase ended.
#[derive(Clone, Copy)]
struct PhaseEnd {
    reached: bool,
    stopped: SimulationStop,
    steps: usize,
    residual_relative: f64,
    /// The damping shift at the end, over its unit: where a stage that follows starts.
    shift_ratio: f64,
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
        shift_ratio: f64,
        frames: &mut Option<&mut FrameLog>,
    ) -> Result<PhaseEnd, Cancelled> {
        let n = self.sheet.n_vertices;
        let dim = self.sheet.n_unknowns();
        let mut forces = vec![DVec3::ZERO; n];
        let mut residual = vec![0.0; dim];
        let mut free_load = vec![0.0; dim];
        let mut trial = x.clone();
        let mut moved = x.clone();
        let mut trial_forces = vec![DVec3::ZERO; n];
        let mut trial_residual = vec![0.0; dim];
        let mut correction = vec![0.0; dim];
        let mut step = vec![0.0; dim];
        let mut shift = self.stiffness_unit * shift_ratio;
        let mut exact_after = 0;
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
                Goal::Equilibrium(tolerance) => {
                    residual_relative <= tolerance_at(&self.sheet, x, load_norm, tolerance)
                }
            };
            let shift_ratio = shift / self.stiffness_unit;
            let end = |stopped, steps| PhaseEnd {
                reached,
                stopped,
                steps,
                residual_relative,
                shift_ratio,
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
            // Near equilibrium a Newton-matrix step is refined with the exact Hessian, which
            // is then assembled and kept even where it is not tried.
            let refine = residual_relative <= KRYLOV_RESIDUAL_MAX;
            let mut factored = None;
            'shifts: for _ in 0..REFACTOR_MAX {
                if refine || steps >= exact_after {
                    self.sheet.assemble(x, load, Curvature::Exact, shift);
                }
                if steps >= exact_after {
                    self.factorisations += 1;
                    if self.sheet.factor() {
                        factored = Some(Curvature::Exact);
                        break 'shifts;
                    }
                    exact_after = steps + EXACT_RETRY_STEPS;
                }
                if refine {
                    self.sheet.keep_operator();
                }
                self.sheet.assemble(x, load, Curvature::Newton, shift);
                self.factorisations += 1;
                if self.sheet.factor() {
                    factored = Some(Curvature::Newton);
                    break 'shifts;
                }
                shift *= 10.0 * SHIFT_FACTOR;
            }
            match factored {
                None => return Ok(end(SimulationStop::NoDescent, steps)),
                Some(Curvature::Newton) if refine => {
                    krylov_step(&mut self.sheet, &residual, &mut step);
                }
                Some(_) => {
                    step.iter_mut().zip(&residual).for_each(|(s, r)| *s = -r);
                    self.sheet.solve(&mut step);
                }
            }
            let slope: f64 = dot(&residual, &step);
            let load_along = dot(&free_load, &step);
            steps += 1;
            self.steps_total += 1;

            // Armijo on the frozen-load energy, at the step with its second-order correction:
            // a step along the mechanism stretches the edges to second order in its length, and
            // without the correction the stiff springs cut every step to where that stretch
            // costs no more than the load gains (measured on the 8000-triangle cap: 71 steps
            // deploying under the first load, the shift swinging between two values). Making a
            // start rigid gains from it too: the square hanging sheet's halfway and 0.2 pulls
            // could not be made rigid within their share of the cap, and with it its start takes
            // 25 steps (230 before, on its 8000-triangle clean mesh). A full
            // step that lowers the force residual is taken too, because near equilibrium the
            // energy change is below rounding.
            let mut alpha = 1.0;
            let mut accepted = false;
            for halving in 0..=HALVINGS_MAX {
                self.sheet.moved(x, &step, alpha, &mut moved);
                self.sheet
                    .second_order_correction(x, &moved, &step, alpha, &mut correction);
                self.sheet.moved(&moved, &correction, 1.0, &mut trial);
                let work = alpha * load_along + dot(&free_load, &correction);
                let change = self.sheet.spring_energy_change(x, &trial) - work;
                if change <= 1e-4 * alpha * slope {
                    accepted = true;
                    break;
                }
                if halving == 0 {
                    self.sheet.load_forces(&trial, load, &mut trial_forces);
                    self.sheet
                        .residual(&trial, &trial_forces, &mut trial_residual);
                    if norm(&trial_residual) < residual_norm {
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

/// Shrink factors of a closed linkage's start, tried in turn until one is made rigid: half
/// its size, as the memo on closed surfaces has it, then less far from the design.
const SHRINK_FACTORS: [f64; 2] = [0.5, 0.8];

/// The deployed state scaled by `factor` about its centroid.
fn shrunk(deployed: &[DVec3], factor: f64) -> Vec<DVec3> {
    let centre = deployed.iter().sum::<DVec3>() / deployed.len().max(1) as f64;
    deployed
        .iter()
        .map(|&p| centre + (p - centre) * factor)
        .collect()
}

/// The volume of the cones from the deployed state's centroid to its triangles, signed by
/// their orientation: positive when they face outwards. The openings would add to it with the
/// same sign, so for the sign of the load the triangles alone are enough.
fn triangles_volume(linkage: &Linkage) -> f64 {
    let x = &linkage.vertices_deployed;
    let centre = x.iter().sum::<DVec3>() / x.len().max(1) as f64;
    linkage
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| x[v] - centre);
            a.dot(b.cross(c)) / 6.0
        })
        .sum()
}

/// The deployed state pulled `pull` of the way towards the anchors' best-fit plane, the
/// anchors where they are.
fn pulled(linkage: &Linkage, pull: f64) -> Vec<DVec3> {
    let deployed = &linkage.vertices_deployed;
    let mut is_anchor = vec![false; deployed.len()];
    for &a in &linkage.anchors {
        is_anchor[a] = true;
    }
    let anchor_points: Vec<DVec3> = linkage.anchors.iter().map(|&a| deployed[a]).collect();
    let (centre, normal) = best_fit_plane(&anchor_points);
    deployed
        .iter()
        .enumerate()
        .map(|(v, &p)| {
            if is_anchor[v] {
                p
            } else {
                p - normal * (pull * (p - centre).dot(normal))
            }
        })
        .collect()
}

/// The flat frame of a tube's rest state: the period T (the rest offset across its first
/// seam pair, which is the same for every pair of a periodic rest state) as the unit `along`
/// the circumference and its length.
fn period_frame(linkage: &Linkage) -> Option<(DVec2, f64)> {
    let [a, b] = *linkage.seams.first()?;
    let t = linkage.vertices_rest[b] - linkage.vertices_rest[a];
    let length = t.length();
    (length > 0.0 && length.is_finite()).then(|| (t / length, length))
}

/// The rest state rolled onto a cylinder about the z axis whose circumference is the period:
/// the rest coordinate along T becomes the angle, the one across it the height. Rolled one
/// way or the other, the triangles face outwards or inwards; the roll is chosen so that they
/// face as they do in the design (`outward` is +1 where the design's normals point away from
/// the tube's axis), since a mirror image cannot deploy into the design.
fn rolled(linkage: &Linkage, outward: f64) -> Vec<DVec3> {
    let rest = &linkage.vertices_rest;
    let Some((along, period)) = period_frame(linkage) else {
        return linkage.vertices_deployed.clone();
    };
    let radius = period / (2.0 * PI);
    let origin = rest[0];
    let roll = |mirror: f64| -> Vec<DVec3> {
        rest.iter()
            .map(|&p| {
                let d = p - origin;
                let angle = mirror * 2.0 * PI * d.dot(along) / period;
                DVec3::new(
                    radius * angle.cos(),
                    radius * angle.sin(),
                    d.dot(along.perp()),
                )
            })
            .collect()
    };
    let facing = |x: &[DVec3]| -> f64 {
        linkage
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| x[v]);
                let centroid = (a + b + c) / 3.0;
                (b - a)
                    .cross(c - a)
                    .dot(DVec3::new(centroid.x, centroid.y, 0.0))
            })
            .sum()
    };
    let x = roll(1.0);
    if facing(&x) * outward >= 0.0 {
        x
    } else {
        roll(-1.0)
    }
}

/// Rings of the tube, across the period, for `outward_sign`.
const OUTWARD_RINGS: usize = 16;

/// +1 if the design's triangle normals point away from the tube's axis, -1 if towards it.
/// The axis is where each ring's centroid is: the triangles are grouped by their rest
/// coordinate across the period (a ring around the tube, bent or tapered as it may be), and
/// each triangle's normal is compared with its offset from its ring's centroid.
fn outward_sign(linkage: &Linkage) -> f64 {
    let Some((along, _)) = period_frame(linkage) else {
        return 1.0;
    };
    let across = along.perp();
    let deployed = &linkage.vertices_deployed;
    let height = |t: &[usize; 3]| {
        t.iter()
            .map(|&v| linkage.vertices_rest[v].dot(across))
            .sum::<f64>()
            / 3.0
    };
    let (lo, hi) = linkage
        .triangles
        .iter()
        .map(height)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), h| {
            (lo.min(h), hi.max(h))
        });
    let ring = |t: &[usize; 3]| {
        let f = (height(t) - lo) / (hi - lo).max(f64::MIN_POSITIVE);
        ((f * OUTWARD_RINGS as f64) as usize).min(OUTWARD_RINGS - 1)
    };
    let centroid = |t: &[usize; 3]| t.iter().map(|&v| deployed[v]).sum::<DVec3>() / 3.0;
    let mut sums = [(DVec3::ZERO, 0usize); OUTWARD_RINGS];
    for t in &linkage.triangles {
        let s = &mut sums[ring(t)];
        s.0 += centroid(t);
        s.1 += 1;
    }
    let facing: f64 = linkage
        .triangles
        .iter()
        .map(|t| {
            let (sum, count) = sums[ring(t)];
            let axis = sum / count.max(1) as f64;
            let [a, b, c] = t.map(|v| deployed[v]);
            (b - a).cross(c - a).dot(centroid(t) - axis)
        })
        .sum();
    if facing >= 0.0 { 1.0 } else { -1.0 }
}

/// The free corners of a tube's rims: the vertices in one triangle only that are not seam
/// copies (a seam copy is one side of a hinge). Each is the midpoint of a rim edge of the
/// lattice, so every rim triangle has one; held by its two hinges alone, a rim triangle could
/// turn about the line through them, and a pressure normal to it always has a moment about
/// that line, so a free rim has no equilibrium under pressure. The balloon's ends carry them.
fn rim_corners(linkage: &Linkage) -> Vec<usize> {
    let n = linkage.n_vertices();
    let mut triangles_at = vec![0usize; n];
    for t in &linkage.triangles {
        for &v in t {
            triangles_at[v] += 1;
        }
    }
    for &[a, b] in &linkage.seams {
        triangles_at[a] += 1;
        triangles_at[b] += 1;
    }
    (0..n).filter(|&v| triangles_at[v] == 1).collect()
}

/// The rigid motion that takes one set of points closest to another in the least squares
/// sense (Kabsch: the rotation from the SVD of their cross-covariance, no reflection).
struct Alignment {
    rotation: DMat3,
    from_centre: DVec3,
    to_centre: DVec3,
}

impl Alignment {
    fn of(from: &[DVec3], to: &[DVec3]) -> Self {
        let count = from.len().max(1) as f64;
        let from_centre = from.iter().sum::<DVec3>() / count;
        let to_centre = to.iter().sum::<DVec3>() / count;
        let mut h = faer::Mat::<f64>::zeros(3, 3);
        for (p, q) in from.iter().zip(to) {
            let (p, q) = ((*p - from_centre).to_array(), (*q - to_centre).to_array());
            for r in 0..3 {
                for c in 0..3 {
                    h[(r, c)] += p[r] * q[c];
                }
            }
        }
        let rotation = h
            .svd()
            .ok()
            .map(|svd| {
                let m = |a: faer::MatRef<f64>| {
                    DMat3::from_cols_array(&std::array::from_fn(|k| a[(k % 3, k / 3)]))
                };
                let (u, v) = (m(svd.U()), m(svd.V()));
                // H = U S V^T maps `from` onto `to` by R = V U^T, with the last axis turned
                // over if that would be a reflection.
                let d = (v * u.transpose()).determinant().signum();
                v * DMat3::from_diagonal(DVec3::new(1.0, 1.0, d)) * u.transpose()
            })
            .filter(|r| r.is_finite())
            .unwrap_or(DMat3::IDENTITY);
        Self {
            rotation,
            from_centre,
            to_centre,
        }
    }

    fn apply(&self, x: &[DVec3]) -> Vec<DVec3> {
        x.iter()
            .map(|&p| self.rotation * (p - self.from_centre) + self.to_centre)
            .collect()
    }
}

fn distance_max(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f64::max)
}

/// The residual a phase must reach at `x`, relative to the load (of norm `load_norm` on the
/// free unknowns): `tolerance`, or the rounding floor of the spring forces where that is higher
/// (fine sheets with large coordinates under the small final load).
fn tolerance_at(sheet: &Sheet, x: &[DVec3], load_norm: f64, tolerance: f64) -> f64 {
    if load_norm > 0.0 {
        tolerance.max(sheet.residual_floor(x) / load_norm)
    } else {
        tolerance
    }
}

/// The final phase's tolerance at the equilibrium `x`, for the report.
fn residual_tolerance(sheet: &Sheet, x: &[DVec3], load: &Load) -> f64 {
    let mut forces = vec![DVec3::ZERO; sheet.n_vertices];
    sheet.load_forces(x, load, &mut forces);
    let mut free_load = vec![0.0; sheet.n_unknowns()];
    sheet.free_part(&forces, &mut free_load);
    tolerance_at(sheet, x, norm(&free_load), RESIDUAL_TOLERANCE)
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
    let free_body = linkage.anchors.is_empty();
    if free_body && linkage.seams.is_empty() {
        return Err(SimulationError::NoAnchors.into());
    }
    if free_body && linkage.deployment == Deployment::Gravity {
        return Err(SimulationError::GravityUnsupported.into());
    }
    if !(diagonal.is_finite() && diagonal > 0.0) {
        return Err(SimulationError::Scale(diagonal).into());
    }
    monitor.check()?;
    monitor.report(Stage::Simulate, 0.0, None, None);
    let deployed = &linkage.vertices_deployed;
    // A tube is carried by its balloon at its rims; a sheet by its anchors; a closed linkage
    // (no anchors and no rim: every corner is a hinge) by nothing but its balloon.
    let rim = if free_body {
        rim_corners(linkage)
    } else {
        Vec::new()
    };
    let closed = free_body && rim.is_empty();
    let held = if free_body {
        rim
    } else {
        linkage.anchors.clone()
    };
    let sheet = Sheet::new(linkage, &held, closed).map_err(SimulationError::from)?;
    let edge_mean = sheet.edge_length_mean().max(f64::MIN_POSITIVE);
    // Pressure pushes along each triangle's normal; a tube's triangles may face inwards, and
    // its balloon pushes outwards.
    let outward = if closed {
        triangles_volume(linkage).signum()
    } else if free_body {
        outward_sign(linkage)
    } else {
        1.0
    };
    let load = Load {
        deployment: linkage.deployment,
        per_area: outward * 2.0 * LOAD_STRAIN / (diagonal * edge_mean),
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

    // The start: pulled towards the anchors' plane, or rolled up (in the design's frame),
    // then made rigid again. A sheet's start that cannot be made rigid within its share of the
    // steps starts over, pulled less (the steps spent are counted with the start's): a halfway
    // pull that fails must not leave the smaller ones no steps (the 8000-triangle vase used
    // all 400). The last start tried may use the rest of the cap.
    let starts: Vec<Start> = if closed {
        SHRINK_FACTORS.into_iter().map(Start::Shrunk).collect()
    } else if free_body {
        vec![Start::Rolled]
    } else {
        START_PULLS.into_iter().map(Start::Pulled).collect()
    };
    let steps_max = run.steps_max;
    let mut spent = 0;
    let mut attempt = |run: &mut Run, k: usize| -> Result<_, Cancelled> {
        let kind = starts[k];
        let mut x = match kind {
            Start::Rolled => {
                let x = rolled(linkage, outward);
                Alignment::of(&x, deployed).apply(&x)
            }
            Start::Pulled(pull) => pulled(linkage, pull),
            Start::Shrunk(factor) => shrunk(deployed, factor),
        };
        run.sheet.merge(&mut x);
        run.steps_max = if k + 1 == starts.len() {
            steps_max
        } else {
            (run.steps_total + steps_max.div_ceil(START_SHARE_DIVISOR)).min(steps_max)
        };
        let mut end = run.newton(&mut x, &no_load, Goal::Rigid, 1.0, &mut None)?;
        spent += end.steps;
        end.steps = spent;
        Ok((kind, x, end))
    };
    let (mut start_kind, mut x, mut start) = attempt(&mut run, 0)?;
    for k in 1..starts.len() {
        if start.reached {
            break;
        }
        (start_kind, x, start) = attempt(&mut run, k)?;
    }
    run.steps_max = steps_max;
    let start_deviation_max = distance_max(&x, deployed) / diagonal;

    let mut frames = FrameLog::new();
    frames.offer(run.steps_total, &x);
    // The phases after the start. A tube's rims open first, as a balloon's ends do: their free
    // corners are carried from the rigid start to the design in stages, each an equilibrium
    // under the carry load. Then the load continuation deploys the rest (with a tube's rims
    // where the design has them). Only the last stage of each must be near its answer: the
    // others are a path to it.
    let carry = (1..=CARRY_STAGES)
        .filter(|_| free_body && !closed)
        .map(|k| Phase {
            strain: CARRY_STRAIN,
            tolerance: if k == CARRY_STAGES {
                STAGE_TOLERANCE
            } else {
                CARRY_TOLERANCE
            },
            carried: Some(k as f64 / CARRY_STAGES as f64),
            follows: false,
        });
    let continuation = CONTINUATION_STRAINS
        .into_iter()
        .enumerate()
        .map(|(k, strain)| Phase {
            strain,
            tolerance: if k + 1 == CONTINUATION_STRAINS.len() {
                RESIDUAL_TOLERANCE
            } else {
                STAGE_TOLERANCE
            },
            carried: None,
            follows: k > 0,
        });
    // The phases' steps are counted as the deployment's, not with the start's.
    let mut end = PhaseEnd { steps: 0, ..start };
    if start.reached {
        let from: Vec<DVec3> = held.iter().map(|&v| x[v]).collect();
        let mut steps = 0;
        for phase in carry.chain(continuation) {
            if let Some(f) = phase.carried {
                for (&v, p) in held.iter().zip(&from) {
                    x[v] = if f == 1.0 {
                        deployed[v]
                    } else {
                        p.lerp(deployed[v], f)
                    };
                }
                run.sheet.merge(&mut x);
            }
            let stage = Load {
                per_area: load.per_area * phase.strain / LOAD_STRAIN,
                ..load
            };
            run.stiffness_unit = phase.strain / edge_mean;
            let shift_ratio = if phase.follows {
                (end.shift_ratio * SHIFT_FACTOR).min(1.0)
            } else {
                1.0
            };
            end = run.newton(
                &mut x,
                &stage,
                Goal::Equilibrium(phase.tolerance),
                shift_ratio,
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
    let stability = converged.then(|| stability::stability(&mut run.sheet, &x, &load, closed));
    let mut frames = frames.finish(run.steps_total, &x);
    // A tube's position is the balloon's, so it is measured, and shown, after a rigid
    // alignment with the design (which moves it little: its rims end where the design has them).
    if free_body {
        let alignment = Alignment::of(&x, deployed);
        x = alignment.apply(&x);
        for f in &mut frames {
            *f = alignment.apply(f);
        }
    }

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
        residual_tolerance: residual_tolerance(&run.sheet, &x, &load),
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
        start: start_kind,
        aligned: free_body,
        seams_merged: run.sheet.merged(),
        frames,
        equilibrium: x,
    })
}
