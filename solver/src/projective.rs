//! Projective local/global constraint solver (Bouaziz et al. 2012, ShapeOp-style) over 2D or 3D points, with Anderson acceleration.
//!
//! Every constraint c has a vertex set, a weight w and a projection P onto its feasible set.
//! Shape constraints use mean-centred rows (they are translation invariant); point constraints
//! use identity rows. The energy is E(x) = sum_c w_c |A_c x_c - P_c(x)|^2. The global matrix
//! sum_c w_c A_c^T A_c (plus a tiny proximal term that makes it definite) is constant, so it is
//! factored once with faer's sparse Cholesky (symbolic analysis kept apart so a re-weighting
//! only repeats the numeric step) and every iteration is a parallel local step plus one
//! back-substitution for all coordinates.

use crate::closest_point::SurfaceIndex;
use crate::progress::{Cancelled, Monitor, Stage};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Conj, Mat, MatMut, Par, Side};
use glam::{DMat3, DVec2, DVec3};
use rayon::prelude::*;
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The feasible set of one constraint.
#[derive(Clone, Debug, PartialEq)]
pub enum Projection {
    /// The vertices (a polygon in cyclic order) lie on one circle, and so in one plane.
    Circle,
    /// Three vertices form an equilateral triangle of any size that is counter-clockwise seen
    /// from the side `normal` points to (in 2D the normal is ignored and +z is used), so a
    /// triangle is never mirrored relative to the surface it sits on.
    Equilateral { normal: DVec3 },
    /// Three vertices form a rotated and translated copy of `reference`, never mirrored (2D only).
    RigidTriangle { reference: [DVec2; 3] },
    /// Two vertices at distance `length` (2D or 3D): the edge constraint of a rigid triangle
    /// in the deployment simulation.
    Distance { length: f64 },
    /// One vertex at a fixed point.
    Closeness { target: DVec3 },
    /// One vertex at its closest point on the solver's surface.
    ClosestOnSurface,
    /// Three vertices (hinge, next, previous) where the counter-clockwise angle at the hinge
    /// from the edge to `next` to the edge to `previous` is at least `min_angle` (2D only):
    /// the gap between two triangles meeting at a hinge stays open, so they do not overlap.
    HingeAngle { min_angle: f64 },
}

impl Projection {
    fn name(&self) -> &'static str {
        match self {
            Projection::Circle => "circle",
            Projection::Equilateral { .. } => "equilateral",
            Projection::RigidTriangle { .. } => "rigid_triangle",
            Projection::Closeness { .. } => "closeness",
            Projection::ClosestOnSurface => "closest_on_surface",
            Projection::HingeAngle { .. } => "hinge_angle",
            Projection::Distance { .. } => "distance",
        }
    }

    /// Shape constraints act on mean-centred vertices; point constraints on absolute positions.
    fn is_centred(&self) -> bool {
        !matches!(
            self,
            Projection::Closeness { .. } | Projection::ClosestOnSurface
        )
    }

    fn arity_ok(&self, k: usize) -> bool {
        match self {
            Projection::Circle => k >= 3,
            Projection::Distance { .. } => k == 2,
            Projection::Equilateral { .. }
            | Projection::RigidTriangle { .. }
            | Projection::HingeAngle { .. } => k == 3,
            Projection::Closeness { .. } | Projection::ClosestOnSurface => k == 1,
        }
    }
}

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
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

/// A list of constraints over points of one dimension, stored flat (vertex indices by offsets).
#[derive(Clone, Debug, Default)]
pub struct ConstraintSet {
    projections: Vec<Projection>,
    weights: Vec<f64>,
    offsets: Vec<usize>,
    indices: Vec<usize>,
}

impl ConstraintSet {
    pub fn new() -> Self {
        Self {
            projections: Vec::new(),
            weights: Vec::new(),
            offsets: vec![0],
            indices: Vec::new(),
        }
    }

    /// Appends a constraint; its index is the number of constraints before it.
    pub fn push(&mut self, projection: Projection, weight: f64, vertices: &[usize]) -> usize {
        self.projections.push(projection);
        self.weights.push(weight);
        self.indices.extend_from_slice(vertices);
        self.offsets.push(self.indices.len());
        self.projections.len() - 1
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
                let v = self.constraints.indices[self.constraints.offsets[c]];
                *target = point(x, dim, v);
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
                for c in first..end {
                    let (o0, o1) = (cs.offsets[c], cs.offsets[c + 1]);
                    let slot = &mut out[(o0 - base) * dim..(o1 - base) * dim];
                    energy += cs.weights[c]
                        * project(
                            &cs.projections[c],
                            &cs.indices[o0..o1],
                            x,
                            dim,
                            surface,
                            &hints[c],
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
    ) -> Result<SolveReport, SolverError> {
        let expected = self.n_points * self.dim;
        if x.len() != expected {
            return Err(SolverError::PositionsLength {
                expected,
                got: x.len(),
                n_points: self.n_points,
            });
        }
        if let Some(index) = x.iter().position(|v| !v.is_finite()) {
            return Err(SolverError::NonFinite { index });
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

/// Anderson acceleration's memory: the last `m` differences of residuals f = G(x) - x and of
/// images G(x), in buffers reused across iterations, with the Gram matrix of the residual
/// differences kept up to date (one new row per iteration instead of all of it).
struct AndersonHistory {
    m: usize,
    /// Oldest first.
    d_f: Vec<Vec<f64>>,
    d_g: Vec<Vec<f64>>,
    /// gram[i][j] = d_f[i] . d_f[j] for j <= i.
    gram: Vec<Vec<f64>>,
    f_prev: Vec<f64>,
    g_prev: Vec<f64>,
    has_prev: bool,
    /// Buffers of dropped columns, reused for new ones.
    spare: Vec<Vec<f64>>,
}

impl AndersonHistory {
    fn new(m: usize, len: usize) -> Self {
        Self {
            m,
            d_f: Vec::with_capacity(m + 1),
            d_g: Vec::with_capacity(m + 1),
            gram: Vec::with_capacity(m + 1),
            f_prev: vec![0.0; len],
            g_prev: vec![0.0; len],
            has_prev: false,
            spare: Vec::new(),
        }
    }

    /// Forgets every difference (after a rejected step); the current iterate starts anew.
    fn clear(&mut self) {
        self.spare.append(&mut self.d_f);
        self.spare.append(&mut self.d_g);
        self.gram.clear();
    }

    fn buffer(&mut self, len: usize) -> Vec<f64> {
        self.spare.pop().unwrap_or_else(|| vec![0.0; len])
    }

    /// Records the image `g` and residual `f` of this iteration and writes the accelerated
    /// iterate g - dG gamma into `out`; false (and `out` untouched) when there is no history
    /// yet or the least-squares problem is degenerate.
    fn accelerated(&mut self, g: &[f64], f: &[f64], out: &mut [f64]) -> bool {
        if self.has_prev {
            let (mut df, mut dg) = (self.buffer(f.len()), self.buffer(g.len()));
            for ((d, a), b) in df.iter_mut().zip(f).zip(&self.f_prev) {
                *d = a - b;
            }
            for ((d, a), b) in dg.iter_mut().zip(g).zip(&self.g_prev) {
                *d = a - b;
            }
            if self.d_f.len() == self.m {
                self.spare.push(self.d_f.remove(0));
                self.spare.push(self.d_g.remove(0));
                self.gram.remove(0);
                for row in &mut self.gram {
                    row.remove(0);
                }
            }
            let mut row: Vec<f64> = self.d_f.iter().map(|c| dot(c, &df)).collect();
            row.push(dot(&df, &df));
            self.gram.push(row);
            self.d_f.push(df);
            self.d_g.push(dg);
        }
        self.has_prev = true;
        self.f_prev.copy_from_slice(f);
        self.g_prev.copy_from_slice(g);
        let Some(gamma) = self.coefficients(f) else {
            return false;
        };
        out.copy_from_slice(g);
        for (col, &gj) in self.d_g.iter().zip(&gamma) {
            for (c, d) in out.iter_mut().zip(col) {
                *c -= gj * d;
            }
        }
        out.iter().all(|v| v.is_finite())
    }

    /// The least-squares coefficients gamma minimising |f - dF gamma| (normal equations with
    /// a relative Tikhonov term; the systems are at most a few columns, so faer's dense
    /// solver is not worth its setup here).
    fn coefficients(&self, f: &[f64]) -> Option<Vec<f64>> {
        let k = self.d_f.len();
        if k == 0 {
            return None;
        }
        let mut gram = Mat::<f64>::zeros(k, k);
        let mut rhs = Mat::<f64>::zeros(k, 1);
        for i in 0..k {
            for j in 0..=i {
                gram[(i, j)] = self.gram[i][j];
                gram[(j, i)] = self.gram[i][j];
            }
            rhs[(i, 0)] = dot(&self.d_f[i], f);
        }
        let trace: f64 = (0..k).map(|i| gram[(i, i)]).sum();
        if !(trace.is_finite() && trace > 0.0) {
            return None;
        }
        for i in 0..k {
            gram[(i, i)] += 1e-10 * trace;
        }
        let llt = gram.llt(Side::Lower).ok()?;
        let sol = faer::linalg::solvers::Solve::solve(&llt, &rhs);
        let gamma: Vec<f64> = (0..k).map(|i| sol[(i, 0)]).collect();
        gamma.iter().all(|g| g.is_finite()).then_some(gamma)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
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

fn point(x: &[f64], dim: usize, v: usize) -> DVec3 {
    if dim == 2 {
        DVec3::new(x[2 * v], x[2 * v + 1], 0.0)
    } else {
        DVec3::new(x[3 * v], x[3 * v + 1], x[3 * v + 2])
    }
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

/// Writes the projection of one constraint into `out` (`dim` numbers per vertex) and returns
/// its unweighted squared distance |A x_c - P(x_c)|^2.
fn project(
    p: &Projection,
    verts: &[usize],
    x: &[f64],
    dim: usize,
    surface: Option<&SurfaceIndex>,
    hint: &AtomicUsize,
    out: &mut [f64],
) -> f64 {
    let k = verts.len();
    let write = |out: &mut [f64], j: usize, q: DVec3| {
        out[j * dim] = q.x;
        out[j * dim + 1] = q.y;
        if dim == 3 {
            out[j * dim + 2] = q.z;
        }
    };
    if !p.is_centred() {
        let xv = point(x, dim, verts[0]);
        let q = match p {
            Projection::Closeness { target } => {
                if dim == 2 {
                    DVec3::new(target.x, target.y, 0.0)
                } else {
                    *target
                }
            }
            _ => surface
                .and_then(|s| s.closest_point_near(xv, hint.load(Ordering::Relaxed)))
                .inspect(|s| hint.store(s.face, Ordering::Relaxed))
                .map_or(xv, |s| s.point),
        };
        write(out, 0, q);
        return (xv - q).length_squared();
    }
    let mean = verts.iter().map(|&v| point(x, dim, v)).sum::<DVec3>() / k as f64;
    let centred = |j: usize| point(x, dim, verts[j]) - mean;
    let mut residual = 0.0;
    match p {
        Projection::Circle => {
            // Openings are hexagons (longer polygons at cones), so a stack buffer usually
            // holds them and the local step allocates nothing.
            const STACK: usize = 8;
            let (mut pts_stack, mut proj_stack) = ([DVec3::ZERO; STACK], [DVec3::ZERO; STACK]);
            let (mut pts_heap, mut proj_heap) = (Vec::new(), Vec::new());
            let (pts, projected): (&mut [DVec3], &mut [DVec3]) = if k <= STACK {
                (&mut pts_stack[..k], &mut proj_stack[..k])
            } else {
                pts_heap.resize(k, DVec3::ZERO);
                proj_heap.resize(k, DVec3::ZERO);
                (&mut pts_heap, &mut proj_heap)
            };
            for (j, p) in pts.iter_mut().enumerate() {
                *p = centred(j);
            }
            circle_projection_into(pts, dim, projected);
            let pm = projected.iter().sum::<DVec3>() / k as f64;
            for (j, q) in projected.iter().enumerate() {
                let q = *q - pm;
                residual += (pts[j] - q).length_squared();
                write(out, j, q);
            }
        }
        Projection::Equilateral { normal } => {
            let pts = [centred(0), centred(1), centred(2)];
            let n_ref = if dim == 2 { DVec3::Z } else { *normal };
            let q = equilateral_projection(pts, n_ref);
            for j in 0..3 {
                residual += (pts[j] - q[j]).length_squared();
                write(out, j, q[j]);
            }
        }
        Projection::RigidTriangle { reference } => {
            let pts = [centred(0), centred(1), centred(2)];
            let rc = (reference[0] + reference[1] + reference[2]) / 3.0;
            let r = [reference[0] - rc, reference[1] - rc, reference[2] - rc];
            let (mut s, mut c) = (0.0, 0.0);
            for j in 0..3 {
                c += r[j].x * pts[j].x + r[j].y * pts[j].y;
                s += r[j].x * pts[j].y - r[j].y * pts[j].x;
            }
            let rot = if s == 0.0 && c == 0.0 {
                DVec2::X
            } else {
                DVec2::new(c, s).normalize()
            };
            for j in 0..3 {
                let q = rot.rotate(r[j]);
                let q = DVec3::new(q.x, q.y, 0.0);
                residual += (pts[j] - q).length_squared();
                write(out, j, q);
            }
        }
        Projection::HingeAngle { min_angle } => {
            let pts = [centred(0), centred(1), centred(2)];
            let q = hinge_projection(pts, *min_angle);
            for j in 0..3 {
                residual += (pts[j] - q[j]).length_squared();
                write(out, j, q[j]);
            }
        }
        Projection::Distance { length } => {
            // Centred endpoints are c and -c; the closest pair at distance `length` keeps the
            // direction (any direction if the endpoints coincide).
            let (p0, p1) = (centred(0), centred(1));
            let d = p1 - p0;
            let dir = if d.length_squared() > 0.0 {
                d.normalize()
            } else {
                DVec3::X
            };
            let q = [-dir * (0.5 * length), dir * (0.5 * length)];
            residual = (p0 - q[0]).length_squared() + (p1 - q[1]).length_squared();
            write(out, 0, q[0]);
            write(out, 1, q[1]);
        }
        Projection::Closeness { .. } | Projection::ClosestOnSurface => {}
    }
    residual
}

/// Orthonormal e1, e2 with (e1, e2, n) right-handed, for a unit n.
fn plane_basis(n: DVec3) -> (DVec3, DVec3) {
    let helper = if n.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = (helper - n * n.dot(helper)).normalize();
    (e1, n.cross(e1))
}

/// Circle fit (ShapeOp): the plane by Newell's normal of the polygon, an algebraic (Kasa)
/// circle in that plane, and every point moved to its closest point on that circle.
/// Input and output are centred.
pub fn circle_projection(pts: &[DVec3], dim: usize) -> Vec<DVec3> {
    let mut out = vec![DVec3::ZERO; pts.len()];
    circle_projection_into(pts, dim, &mut out);
    out
}

/// `circle_projection` written into `out` (as long as `pts`), so the local step needs no
/// allocation per opening.
fn circle_projection_into(pts: &[DVec3], dim: usize, out: &mut [DVec3]) {
    let k = pts.len();
    let flattened = |out: &mut [DVec3], n: DVec3| {
        for (o, p) in out.iter_mut().zip(pts) {
            *o = *p - n * p.dot(n);
        }
    };
    let n = if dim == 2 {
        DVec3::Z
    } else {
        let newell: DVec3 = (0..k).map(|i| pts[i].cross(pts[(i + 1) % k])).sum();
        if newell.length_squared() <= 0.0 {
            out.copy_from_slice(pts);
            return;
        }
        newell.normalize()
    };
    let (e1, e2) = plane_basis(n);
    let uv = |p: &DVec3| DVec2::new(p.dot(e1), p.dot(e2));
    // Kasa: minimise sum (u^2 + v^2 + D u + E v + F)^2 over D, E, F.
    let mut m = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for q in pts.iter().map(uv) {
        let row = DVec3::new(q.x, q.y, 1.0);
        m += DMat3::from_cols(row * row.x, row * row.y, row * row.z);
        b -= row * q.length_squared();
    }
    if m.determinant().abs() <= 1e-300 {
        flattened(out, n);
        return;
    }
    let sol = m.inverse() * b;
    let centre = DVec2::new(-0.5 * sol.x, -0.5 * sol.y);
    let r2 = centre.length_squared() - sol.z;
    if !(r2.is_finite() && r2 > 0.0) {
        flattened(out, n);
        return;
    }
    let r = r2.sqrt();
    for (o, q) in out.iter_mut().zip(pts.iter().map(uv)) {
        let d = q - centre;
        let on = if d.length_squared() > 0.0 {
            centre + d.normalize() * r
        } else {
            centre + DVec2::X * r
        };
        *o = e1 * on.x + e2 * on.y;
    }
}

/// The closest counter-clockwise (about `n_ref`) equilateral triangle to the centred triangle
/// `pts`, in the triangle's own plane: writing the corners as complex numbers z_k, the
/// centred triangle splits orthogonally into a ccw part alpha w^k and a cw part beta w^-k
/// (w = exp(2 pi i / 3)); the ccw part is the projection.
pub fn equilateral_projection(pts: [DVec3; 3], n_ref: DVec3) -> [DVec3; 3] {
    let n_ref = if n_ref.length_squared() > 0.0 {
        n_ref.normalize()
    } else {
        DVec3::Z
    };
    let own = (pts[1] - pts[0]).cross(pts[2] - pts[0]);
    let n = if own.length_squared() > 1e-24 * (pts[1] - pts[0]).length_squared().powi(2) {
        let own = own.normalize();
        if own.dot(n_ref) < 0.0 { -own } else { own }
    } else {
        n_ref
    };
    let (e1, e2) = plane_basis(n);
    // The cube roots of unity w^j, j = 0, 1, 2.
    let h = 0.75f64.sqrt();
    let roots = [DVec2::X, DVec2::new(-0.5, h), DVec2::new(-0.5, -h)];
    let mut alpha = DVec2::ZERO;
    for (p, w) in pts.iter().zip(roots) {
        let z = DVec2::new(p.dot(e1), p.dot(e2));
        alpha += DVec2::new(w.x, -w.y).rotate(z);
    }
    alpha /= 3.0;
    roots.map(|w| {
        let z = w.rotate(alpha);
        e1 * z.x + e2 * z.y
    })
}

/// The counter-clockwise angle at `hinge` from the edge to `next` to the edge to `previous`,
/// in (-pi/3, 5 pi/3]: two rigid equilateral triangles leave gaps summing to 4 pi/3 at a
/// hinge, so a feasible gap is in [0, 4 pi/3] and anything below -pi/3 is a wrap-around.
pub fn hinge_angle(hinge: DVec2, next: DVec2, previous: DVec2) -> f64 {
    let (u, w) = (next - hinge, previous - hinge);
    let a = u.perp_dot(w).atan2(u.dot(w));
    if a <= -PI / 3.0 { a + 2.0 * PI } else { a }
}

/// Opens a too-small hinge gap to `min_angle` by turning both arms by half the deficit.
fn hinge_projection(pts: [DVec3; 3], min_angle: f64) -> [DVec3; 3] {
    let h = pts[0].truncate();
    let (a, b) = (pts[1].truncate(), pts[2].truncate());
    let angle = hinge_angle(h, a, b);
    if angle >= min_angle {
        return pts;
    }
    let half = 0.5 * (min_angle - angle);
    let a2 = h + DVec2::from_angle(-half).rotate(a - h);
    let b2 = h + DVec2::from_angle(half).rotate(b - h);
    let mut q = [pts[0], a2.extend(0.0), b2.extend(0.0)];
    let m = (q[0] + q[1] + q[2]) / 3.0;
    for v in &mut q {
        *v -= m;
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equilateral_projection_is_exact_on_equilateral_and_unmirrors() {
        let tri = [
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(-0.5, 0.75f64.sqrt(), 0.0),
            DVec3::new(-0.5, -0.75f64.sqrt(), 0.0),
        ];
        let q = equilateral_projection(tri, DVec3::Z);
        for j in 0..3 {
            assert!((q[j] - tri[j]).length() < 1e-14);
        }
        // A mirrored (clockwise) triangle projects to a counter-clockwise one.
        let mirrored = [tri[0], tri[2], tri[1]];
        let q = equilateral_projection(mirrored, DVec3::Z);
        let n = (q[1] - q[0]).cross(q[2] - q[0]);
        assert!(n.z >= 0.0);
        // A tilted, distorted triangle projects to an equilateral triangle.
        let t = [
            DVec3::new(0.9, 0.1, 0.3),
            DVec3::new(-0.4, 0.8, -0.1),
            DVec3::new(-0.5, -0.9, -0.2),
        ];
        let mean = (t[0] + t[1] + t[2]) / 3.0;
        let t = [t[0] - mean, t[1] - mean, t[2] - mean];
        let q = equilateral_projection(t, DVec3::Z);
        let sides = [
            (q[0] - q[1]).length(),
            (q[1] - q[2]).length(),
            (q[2] - q[0]).length(),
        ];
        assert!((sides[0] - sides[1]).abs() < 1e-12 && (sides[1] - sides[2]).abs() < 1e-12);
    }

    #[test]
    fn circle_projection_keeps_points_on_a_circle() {
        let pts: Vec<DVec3> = (0..6)
            .map(|j| {
                let a = j as f64 * PI / 3.0 + 0.1 * (j % 2) as f64;
                DVec3::new(2.0 * a.cos(), 2.0 * a.sin(), 0.0)
            })
            .collect();
        let mean = pts.iter().sum::<DVec3>() / 6.0;
        let pts: Vec<DVec3> = pts.iter().map(|p| *p - mean).collect();
        let q = circle_projection(&pts, 3);
        for (a, b) in pts.iter().zip(&q) {
            assert!((*a - *b).length() < 1e-12);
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
