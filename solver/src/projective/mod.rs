//! Projective local/global constraint solver (Bouaziz et al. 2012, ShapeOp-style) over 2D or 3D points, with Anderson acceleration.
//!
//! Every constraint c has a vertex set, a weight w and a projection P onto its feasible set.
//! Shape constraints use mean-centred rows (they are translation invariant); point constraints
//! use identity rows. The energy is E(x) = sum_c w_c |A_c x_c - P_c(x)|^2. The global matrix
//! sum_c w_c A_c^T A_c (plus a tiny proximal term that makes it definite) is constant, so it is
//! factored once with faer's sparse Cholesky (symbolic analysis kept apart so a re-weighting
//! only repeats the numeric step) and every iteration is a parallel local step plus one
//! back-substitution for all coordinates.

use crate::mesh::closest_point::SurfaceIndex;
use crate::progress::{Monitor, Stage, StageError, Stop};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Conj, MatMut, Par, Side};
use glam::DVec3;
use rayon::prelude::*;
use std::sync::atomic::AtomicUsize;

mod anderson;
mod projections;

use anderson::AndersonHistory;
pub use projections::{Projection, circle_projection, equilateral_projection, hinge_angle};
use projections::{point, project};

/// Why a constraint system cannot be solved as given.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SolverError {
    #[error("points have dimension {dim}; the solver handles 2 or 3")]
    Dimension { dim: usize },
    #[error(
        "constraint {constraint} refers to vertex {vertex}, but there are only {n_points} points"
    )]
    VertexOutOfRange {
        constraint: usize,
        vertex: usize,
        n_points: usize,
    },
    #[error("constraint {constraint} ({kind}) cannot take {got} vertices")]
    Arity {
        constraint: usize,
        kind: &'static str,
        got: usize,
    },
    #[error("constraint {constraint} has weight {weight}; weights must be positive and finite")]
    Weight { constraint: usize, weight: f64 },
    #[error("constraint {constraint} asks for distance {length}; it must be finite and >= 0")]
    Length { constraint: usize, length: f64 },
    #[error("constraint {constraint} ({kind}) is only defined for 2D points")]
    NeedsPlane {
        constraint: usize,
        kind: &'static str,
    },
    #[error("constraint {constraint} needs a surface, but the solver was given none")]
    NoSurface { constraint: usize },
    #[error("expected {expected} coordinates ({n_points} points), got {got}")]
    PositionsLength {
        expected: usize,
        got: usize,
        n_points: usize,
    },
    #[error("coordinate {index} of the initial positions is not a finite number")]
    NonFinite { index: usize },
    #[error("the global matrix could not be factored ({reason}); some points may be unconstrained")]
    Factorization { reason: String },
}

impl StageError for SolverError {
    /// The projective solver runs the linkage's optimisations, so its failures are theirs.
    fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

/// A stage whose own error carries a failure of the projective solver it runs, so that `?`
/// lifts the solver's stop into the stage's (a cancellation stays a cancellation).
pub trait WrapsSolverError: StageError {
    fn solver_failed(e: SolverError) -> Self;
}

impl<E: WrapsSolverError> From<SolverError> for Stop<E> {
    fn from(e: SolverError) -> Self {
        Stop::Failed(E::solver_failed(e))
    }
}

impl<E: WrapsSolverError> From<Stop<SolverError>> for Stop<E> {
    fn from(stop: Stop<SolverError>) -> Self {
        stop.map(E::solver_failed)
    }
}

/// A list of constraints over points of one dimension, stored flat (vertex indices by offsets).
///
/// A constraint may see its vertices shifted by constant vectors (`push_shifted`): a periodic
/// sheet keeps one position per vertex, and a triangle that straddles the period's seam sees
/// its far corners one period away.
#[derive(Clone, Debug, Default)]
pub struct ConstraintSet {
    projections: Vec<Projection>,
    weights: Vec<f64>,
    offsets: Vec<usize>,
    indices: Vec<usize>,
    /// One shift per entry of `indices`, or empty while no constraint has a shift.
    shifts: Vec<DVec3>,
}

impl ConstraintSet {
    pub fn new() -> Self {
        Self {
            projections: Vec::new(),
            weights: Vec::new(),
            offsets: vec![0],
            indices: Vec::new(),
            shifts: Vec::new(),
        }
    }

    /// Appends a constraint; its index is the number of constraints before it.
    pub fn push(&mut self, projection: Projection, weight: f64, vertices: &[usize]) -> usize {
        self.projections.push(projection);
        self.weights.push(weight);
        self.indices.extend_from_slice(vertices);
        if !self.shifts.is_empty() {
            self.shifts.resize(self.indices.len(), DVec3::ZERO);
        }
        self.offsets.push(self.indices.len());
        self.projections.len() - 1
    }

    /// Appends a constraint that sees vertex `vertices[j]` at its position plus `shifts[j]`
    /// (missing shifts are zero; in 2D the z component is ignored).
    pub fn push_shifted(
        &mut self,
        projection: Projection,
        weight: f64,
        vertices: &[usize],
        shifts: &[DVec3],
    ) -> usize {
        let c = self.push(projection, weight, vertices);
        self.shifts.resize(self.indices.len(), DVec3::ZERO);
        let start = self.offsets[c];
        for (j, s) in shifts.iter().take(vertices.len()).enumerate() {
            self.shifts[start + j] = *s;
        }
        c
    }

    /// The shift of each vertex of constraint c (empty when the set has no shifts).
    pub fn shifts(&self, c: usize) -> &[DVec3] {
        if self.shifts.is_empty() {
            &[]
        } else {
            &self.shifts[self.offsets[c]..self.offsets[c + 1]]
        }
    }

    pub fn len(&self) -> usize {
        self.projections.len()
    }

    pub fn is_empty(&self) -> bool {
        self.projections.is_empty()
    }

    pub fn vertices(&self, c: usize) -> &[usize] {
        &self.indices[self.offsets[c]..self.offsets[c + 1]]
    }

    pub fn projection(&self, c: usize) -> &Projection {
        &self.projections[c]
    }

    pub fn weight(&self, c: usize) -> f64 {
        self.weights[c]
    }
}

/// Iteration control of one solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SolveOptions {
    pub iterations_max: usize,
    /// Stop when the largest vertex move of an iteration, relative to the bounding-box
    /// diagonal of the initial points, falls below this.
    pub tolerance: f64,
    /// Number of previous iterates Anderson acceleration combines; 0 runs plain local/global.
    pub anderson_history: usize,
    /// The stage named in progress reports.
    pub stage: Stage,
}

/// What one solve did. Not converging within the cap is a result, not an error.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveReport {
    pub iterations: usize,
    pub converged: bool,
    pub energy_initial: f64,
    pub energy_final: f64,
    /// The largest vertex move of the last iteration over the bounding-box diagonal.
    pub relative_change: f64,
    /// Energy after every iteration (at the accepted iterate).
    pub energies: Vec<f64>,
    /// Accelerated steps that raised the energy and were replaced by the plain step.
    pub accelerations_rejected: usize,
}

/// Constraints are projected in fixed blocks so that the energy sum (and every result) does
/// not depend on how rayon schedules them.
const BLOCK: usize = 256;

/// The solver: a constraint system with its factored global matrix.
pub struct ProjectiveSolver<'s> {
    dim: usize,
    n_points: usize,
    constraints: ConstraintSet,
    surface: Option<&'s SurfaceIndex>,
    /// Weight of the proximal term eps |x - x_k|^2 that makes the matrix definite.
    proximal: f64,
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    solve_scratch: MemBuffer,
    /// Projections of every constraint, `dim` numbers per constraint vertex.
    projected: Vec<f64>,
    /// Last closest face of every `ClosestOnSurface` constraint (usize::MAX: none yet). Each
    /// constraint only touches its own slot, and the hint changes the speed, not the answer.
    surface_hints: Vec<AtomicUsize>,
    /// Right-hand side of the global step, column-major (`n_points` rows, `dim` columns).
    rhs: Vec<f64>,
}

impl<'s> ProjectiveSolver<'s> {
    /// Checks the constraints, assembles the global matrix, and factors it (symbolic then numeric).
    pub fn new(
        dim: usize,
        n_points: usize,
        constraints: ConstraintSet,
        surface: Option<&'s SurfaceIndex>,
    ) -> Result<Self, SolverError> {
        if dim != 2 && dim != 3 {
            return Err(SolverError::Dimension { dim });
        }
        for c in 0..constraints.len() {
            let p = constraints.projection(c);
            let verts = constraints.vertices(c);
            if !p.arity_ok(verts.len()) {
                return Err(SolverError::Arity {
                    constraint: c,
                    kind: p.name(),
                    got: verts.len(),
                });
            }
            if let Some(&vertex) = verts.iter().find(|&&v| v >= n_points) {
                return Err(SolverError::VertexOutOfRange {
                    constraint: c,
                    vertex,
                    n_points,
                });
            }
            let w = constraints.weight(c);
            if !(w.is_finite() && w > 0.0) {
                return Err(SolverError::Weight {
                    constraint: c,
                    weight: w,
                });
            }
            if dim != 2
                && matches!(
                    p,
                    Projection::RigidTriangle { .. } | Projection::HingeAngle { .. }
                )
            {
                return Err(SolverError::NeedsPlane {
                    constraint: c,
                    kind: p.name(),
                });
            }
            if let Projection::Distance { length } = *p
                && !(length.is_finite() && length >= 0.0)
            {
                return Err(SolverError::Length {
                    constraint: c,
                    length,
                });
            }
            if let Projection::Spread { radius } = *p
                && !(radius.is_finite() && radius >= 0.0)
            {
                return Err(SolverError::Length {
                    constraint: c,
                    length: radius,
                });
            }
            if surface.is_none() && matches!(p, Projection::ClosestOnSurface) {
                return Err(SolverError::NoSurface { constraint: c });
            }
        }
        let (_, max_diag) = global_matrix(n_points, &constraints, 0.0)?;
        let proximal = 1e-9 * max_diag.max(1e-300);
        let (a, _) = global_matrix(n_points, &constraints, proximal)?;
        let symbolic = factorize_symbolic_cholesky(
            a.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| SolverError::Factorization {
            reason: format!("{e:?}"),
        })?;
        let solve_scratch = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(dim, Par::Seq));
        let projected = vec![0.0; constraints.indices.len() * dim];
        let n_constraints = constraints.len();
        let mut solver = Self {
            dim,
            n_points,
            constraints,
            surface,
            proximal,
            symbolic,
            factor: Vec::new(),
            solve_scratch,
            projected,
            surface_hints: (0..n_constraints)
                .map(|_| AtomicUsize::new(usize::MAX))
                .collect(),
            rhs: vec![0.0; n_points * dim],
        };
        solver.factor_numeric(&a)?;
        Ok(solver)
    }

    fn factor_numeric(&mut self, a: &SparseColMat<usize, f64>) -> Result<(), SolverError> {
        self.factor = vec![0.0; self.symbolic.len_val()];
        let mut scratch = MemBuffer::new(
            self.symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                a.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut scratch),
                Default::default(),
            )
            .map_err(|e| SolverError::Factorization {
                reason: format!("{e:?}"),
            })?;
        Ok(())
    }

    /// Multiplies the weight of every constraint by `factor(projection)` and refactors the
    /// matrix numerically; the sparsity pattern, and so the symbolic analysis, is unchanged.
    pub fn reweight(&mut self, factor: impl Fn(&Projection) -> f64) -> Result<(), SolverError> {
        for c in 0..self.constraints.len() {
            let f = factor(&self.constraints.projections[c]);
            let w = self.constraints.weights[c] * f;
            if !(w.is_finite() && w > 0.0) {
                return Err(SolverError::Weight {
                    constraint: c,
                    weight: w,
                });
            }
            self.constraints.weights[c] = w;
        }
        let (a, _) = global_matrix(self.n_points, &self.constraints, self.proximal)?;
        self.factor_numeric(&a)
    }

    /// Replaces the target of every `Closeness` constraint with the position of its vertex in
    /// `x`: the current positions make closeness a damping term without pulling towards an old
    /// guess; the inertial prediction makes it the momentum term of projective dynamics.
    pub fn retarget_closeness(&mut self, x: &[f64]) {
        let dim = self.dim;
        for c in 0..self.constraints.len() {
            if let Projection::Closeness { target } = &mut self.constraints.projections[c] {
                let o = self.constraints.offsets[c];
                let v = self.constraints.indices[o];
                let shift = self
                    .constraints
                    .shifts
                    .get(o)
                    .copied()
                    .unwrap_or(DVec3::ZERO);
                *target = point(x, dim, v) + shift;
            }
        }
    }

    pub fn constraints(&self) -> &ConstraintSet {
        &self.constraints
    }

    /// Local step: projects every constraint at `x` and returns the energy E(x, P(x)).
    fn local_step(&mut self, x: &[f64]) -> f64 {
        let dim = self.dim;
        let cs = &self.constraints;
        let surface = self.surface;
        let hints = &self.surface_hints;
        let n = cs.len();
        let mut blocks: Vec<(usize, &mut [f64])> = Vec::with_capacity(n / BLOCK + 1);
        let mut rest: &mut [f64] = &mut self.projected;
        let mut start = 0;
        while start < n {
            let end = (start + BLOCK).min(n);
            let len = (cs.offsets[end] - cs.offsets[start]) * dim;
            let (head, tail) = rest.split_at_mut(len);
            blocks.push((start, head));
            rest = tail;
            start = end;
        }
        let energies: Vec<f64> = blocks
            .into_par_iter()
            .map(|(first, out)| {
                let end = (first + BLOCK).min(n);
                let base = cs.offsets[first];
                let mut energy = 0.0;
                for (c, hint) in hints.iter().enumerate().take(end).skip(first) {
                    let (o0, o1) = (cs.offsets[c], cs.offsets[c + 1]);
                    let slot = &mut out[(o0 - base) * dim..(o1 - base) * dim];
                    energy += cs.weights[c]
                        * project(
                            &cs.projections[c],
                            &cs.indices[o0..o1],
                            cs.shifts(c),
                            x,
                            dim,
                            surface,
                            hint,
                            slot,
                        );
                }
                energy
            })
            .collect();
        energies.iter().sum()
    }

    /// Global step: solves for the positions that best fit the current projections.
    fn global_step(&mut self, x: &[f64], out: &mut [f64]) {
        let (dim, n) = (self.dim, self.n_points);
        let cs = &self.constraints;
        // Column-major right-hand side, one column per coordinate, filled through plain
        // slices (indexing a faer matrix entry by entry costs more than the sums themselves).
        let rhs = &mut self.rhs;
        for (v, p) in x.chunks_exact(dim).enumerate() {
            for k in 0..dim {
                rhs[k * n + v] = self.proximal * p[k];
            }
        }
        for c in 0..cs.len() {
            let w = cs.weights[c];
            let (o0, o1) = (cs.offsets[c], cs.offsets[c + 1]);
            let projected = &self.projected[o0 * dim..o1 * dim];
            for (&v, q) in cs.indices[o0..o1].iter().zip(projected.chunks_exact(dim)) {
                for k in 0..dim {
                    rhs[k * n + v] += w * q[k];
                }
            }
        }
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, dim),
            Par::Seq,
            MemStack::new(&mut self.solve_scratch),
        );
        for (v, p) in out.chunks_exact_mut(dim).enumerate() {
            for k in 0..dim {
                p[k] = rhs[k * n + v];
            }
        }
    }

    /// The energy at `x` (projections recomputed).
    pub fn energy(&mut self, x: &[f64]) -> f64 {
        self.local_step(x)
    }

    /// Runs local/global iterations from `x` (updated in place, `dim` numbers per point).
    pub fn solve(
        &mut self,
        x: &mut [f64],
        options: &SolveOptions,
        monitor: &Monitor,
    ) -> Result<SolveReport, Stop<SolverError>> {
        let expected = self.n_points * self.dim;
        if x.len() != expected {
            return Err(SolverError::PositionsLength {
                expected,
                got: x.len(),
                n_points: self.n_points,
            }
            .into());
        }
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            return Err(SolverError::NonFinite { index }.into());
        }
        let scale = bbox_diagonal(x, self.dim).max(f64::MIN_POSITIVE);
        let m = options.anderson_history;
        let len = x.len();
        let mut energy = self.local_step(x);
        let energy_initial = energy;
        let mut g = vec![0.0; len];
        let mut candidate = vec![0.0; len];
        let mut f = vec![0.0; len];
        let mut history = AndersonHistory::new(m, len);
        let mut report = SolveReport {
            iterations: 0,
            converged: false,
            energy_initial,
            energy_final: energy,
            relative_change: f64::INFINITY,
            energies: Vec::new(),
            accelerations_rejected: 0,
        };
        for it in 1..=options.iterations_max {
            monitor.check()?;
            self.global_step(x, &mut g);
            for ((r, a), b) in f.iter_mut().zip(&g).zip(x.iter()) {
                *r = a - b;
            }
            let accelerated = m > 0 && history.accelerated(&g, &f, &mut candidate);
            let mut new_energy;
            if accelerated {
                new_energy = self.local_step(&candidate);
                if !(new_energy.is_finite() && new_energy <= energy) {
                    // The safeguard of Peng et al.: the plain step never raises the energy.
                    report.accelerations_rejected += 1;
                    history.clear();
                    candidate.copy_from_slice(&g);
                    new_energy = self.local_step(&candidate);
                }
            } else {
                candidate.copy_from_slice(&g);
                new_energy = self.local_step(&candidate);
            }
            let change = candidate
                .iter()
                .zip(x.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
                / scale;
            x.copy_from_slice(&candidate);
            energy = new_energy;
            report.iterations = it;
            report.relative_change = change;
            report.energies.push(energy);
            monitor.report(
                options.stage,
                it as f64 / options.iterations_max as f64,
                Some(it),
                Some(energy),
            );
            if change < options.tolerance {
                report.converged = true;
                break;
            }
        }
        report.energy_final = energy;
        Ok(report)
    }
}

/// The lower triangle of sum_c w_c A_c^T A_c + proximal I, and its largest diagonal entry.
fn global_matrix(
    n_points: usize,
    cs: &ConstraintSet,
    proximal: f64,
) -> Result<(SparseColMat<usize, f64>, f64), SolverError> {
    let mut triplets = Vec::with_capacity(cs.indices.len() * 4 + n_points);
    let mut diag = vec![proximal; n_points];
    for c in 0..cs.len() {
        let w = cs.weights[c];
        let verts = cs.vertices(c);
        if cs.projections[c].is_centred() {
            let k = verts.len() as f64;
            for (i, &vi) in verts.iter().enumerate() {
                diag[vi] += w * (1.0 - 1.0 / k);
                for &vj in &verts[..i] {
                    let (r, col) = if vi > vj { (vi, vj) } else { (vj, vi) };
                    triplets.push(Triplet::new(r, col, -w / k));
                }
            }
        } else {
            diag[verts[0]] += w;
        }
    }
    let max_diag = diag.iter().copied().fold(0.0, f64::max);
    triplets.extend(diag.iter().enumerate().map(|(v, &d)| Triplet::new(v, v, d)));
    let a = SparseColMat::try_new_from_triplets(n_points, n_points, &triplets).map_err(|e| {
        SolverError::Factorization {
            reason: format!("{e:?}"),
        }
    })?;
    Ok((a, max_diag))
}

fn bbox_diagonal(x: &[f64], dim: usize) -> f64 {
    let n = x.len() / dim;
    if n == 0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (point(x, dim, 0), point(x, dim, 0));
    for v in 1..n {
        let p = point(x, dim, v);
        lo = lo.min(p);
        hi = hi.max(p);
    }
    (hi - lo).length()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_constraints_close_a_periodic_chain() {
        // Six points on a periodic line of period 6: distance 1 between neighbours, the last
        // pair across the period. From an uneven start the chain spaces out evenly, and the
        // shifted constraint sees the first point one period on.
        let (n, period) = (6usize, 6.0);
        let mut cs = ConstraintSet::new();
        for i in 0..n - 1 {
            cs.push(Projection::Distance { length: 1.0 }, 1.0, &[i, i + 1]);
        }
        cs.push_shifted(
            Projection::Distance { length: 1.0 },
            1.0,
            &[n - 1, 0],
            &[DVec3::ZERO, DVec3::new(period, 0.0, 0.0)],
        );
        cs.push(
            Projection::Closeness {
                target: DVec3::ZERO,
            },
            1e-6,
            &[0],
        );
        assert_eq!(cs.shifts(0), &[DVec3::ZERO, DVec3::ZERO]);
        let mut solver = ProjectiveSolver::new(2, n, cs, None).unwrap();
        let mut x: Vec<f64> = [0.0, 0.7, 2.6, 2.9, 4.5, 4.8]
            .iter()
            .flat_map(|&v| [v, 0.0])
            .collect();
        let opts = SolveOptions {
            iterations_max: 5000,
            tolerance: 1e-14,
            anderson_history: 0,
            stage: Stage::Optimize2d,
        };
        solver.solve(&mut x, &opts, &Monitor::silent()).unwrap();
        for i in 0..n {
            let next = if i + 1 < n {
                x[2 * (i + 1)]
            } else {
                x[0] + period
            };
            assert!((next - x[2 * i] - 1.0).abs() < 1e-6, "{x:?}");
        }
    }

    #[test]
    fn global_matrix_sums_duplicates() {
        // Two closeness constraints on one point: the solve must find their weighted mean.
        let mut cs = ConstraintSet::new();
        cs.push(
            Projection::Closeness {
                target: DVec3::new(1.0, 0.0, 0.0),
            },
            1.0,
            &[0],
        );
        cs.push(
            Projection::Closeness {
                target: DVec3::new(4.0, 3.0, 0.0),
            },
            2.0,
            &[0],
        );
        cs.push(
            Projection::Equilateral { normal: DVec3::Z },
            1.0,
            &[0, 1, 2],
        );
        cs.push(
            Projection::Equilateral { normal: DVec3::Z },
            1.0,
            &[0, 1, 2],
        );
        cs.push(
            Projection::Closeness {
                target: DVec3::new(0.0, 2.0, 0.0),
            },
            1.0,
            &[1],
        );
        cs.push(
            Projection::Closeness {
                target: DVec3::new(0.0, -2.0, 0.0),
            },
            1.0,
            &[2],
        );
        let mut solver = ProjectiveSolver::new(2, 3, cs, None).unwrap();
        let mut x = vec![0.0, 0.0, 0.1, 1.0, -0.1, -1.0];
        let opts = SolveOptions {
            iterations_max: 2000,
            tolerance: 1e-13,
            anderson_history: 0,
            stage: Stage::Optimize2d,
        };
        let rep = solver.solve(&mut x, &opts, &Monitor::silent()).unwrap();
        assert!(rep.converged);
        // At the optimum the gradient of the point terms balances the shape terms.
        let e = solver.energy(&x);
        for d in [1e-4, -1e-4] {
            let mut y = x.clone();
            y[0] += d;
            assert!(solver.energy(&y) >= e - 1e-12);
        }
    }
}
