//! The linkage as an elastic system: rigid triangles as stiff edge springs, fixed anchors, the load, and its sparse Newton matrix on one symbolic analysis.
//!
//! The unknowns are the positions of the free (non-fixed) vertices, three per vertex. The
//! energy is the spring energy sum_e k_e / 2 (l_e - L_e)^2 with k_e = 1 / L_e (an axial
//! stiffness of one force unit, so the edge force is the strain), minus the work of the
//! load. The matrix has the sparsity of the triangles' edges whatever the positions are,
//! so its symbolic Cholesky analysis is done once and every Newton step repeats only the
//! numeric factorisation.
//!
//! The two vertices of a seam pair (a tube's cut) are one hinge: every edge and triangle
//! refers to the pair's representative (its smaller index), whose position the other copies
//! take. Each triangle keeps the rest lengths of its own corners, so merging changes no
//! length.

use crate::linkage::Linkage;
use crate::params::Deployment;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMat, SparseColMatRef, Triplet};
use faer::{Conj, MatMut, Par, Side};
use glam::{DMat3, DVec3};

/// Marks an anchor in `block_of`: its position is fixed, so it has no unknowns.
const FIXED: usize = usize::MAX;

/// Which second derivatives go into the matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Curvature {
    /// The Newton matrix where the exact one is not definite: compressed edges lose their
    /// (negative) geometric stiffness and the load's derivative is left out, so the matrix is
    /// positive semi-definite and a positive shift makes it definite. The load's derivative
    /// is of relative size h / R (edge length over radius) against the tension's geometric
    /// stiffness, so leaving it out costs little; compressed edges cost more (linear
    /// convergence where they matter, which `krylov` refines near equilibrium).
    Newton,
    /// The whole symmetric Hessian: every geometric term and the symmetric part of the load's
    /// derivative. Its definiteness is the stability of an equilibrium.
    Exact,
}

/// The load: the design's deployment and its size per unit area (force over mm^2).
#[derive(Clone, Copy, Debug)]
pub(super) struct Load {
    pub deployment: Deployment,
    pub per_area: f64,
}

#[derive(Clone, Copy, Debug)]
struct Edge {
    a: usize,
    b: usize,
    length: f64,
    stiffness: f64,
}

/// The elastic system of one linkage with its matrix and factor.
pub(super) struct Sheet {
    pub n_vertices: usize,
    /// Free block of every vertex, or `FIXED` (held, or a merged copy of its representative).
    block_of: Vec<usize>,
    /// The vertex whose position each vertex takes: itself, or its seam pair's representative.
    representative: Vec<usize>,
    n_free: usize,
    triangles: Vec<[usize; 3]>,
    /// The openings that carry pressure (a closed linkage's, oriented like the triangles, in
    /// representatives; empty otherwise).
    loaded_openings: Vec<Vec<usize>>,
    rest_areas: Vec<f64>,
    /// Three per triangle: edge 3t + k joins corners k and k + 1.
    edges: Vec<Edge>,
    /// Lumped rest area per free block over the mean: the metric of the damping shift.
    mass: Vec<f64>,
    matrix: SparseColMat<usize, f64>,
    /// Per free block and column c: where (3i + c, 3i + c) is stored; the entries below it in
    /// the same column follow.
    diag_slots: Vec<[usize; 3]>,
    /// Per edge between two free blocks (hi > lo): where (3 hi, 3 lo + c) is stored, for c.
    edge_slots: Vec<Option<[usize; 3]>>,
    symbolic: SymbolicCholesky<usize>,
    /// The values of a matrix kept by `keep_operator` for `operator_product` (the exact
    /// Hessian while the Newton matrix is what factors).
    operator: Vec<f64>,
    factor: Vec<f64>,
    factor_scratch: MemBuffer,
    solve_scratch: MemBuffer,
}

/// Why the sheet's matrix cannot be set up.
#[derive(Debug, thiserror::Error)]
#[error("the simulation matrix could not be analysed: {0}")]
pub struct SheetError(String);

impl Sheet {
    /// Sets up the springs of `linkage`'s rest triangles and the matrix pattern, with its
    /// seam pairs merged and the vertices `held` fixed where they are. The linkage's indices
    /// must already be checked. With `load_openings` (a closed linkage) the pressure also acts
    /// on the openings, as the balloon's skin spans them: the triangles and openings then
    /// close, and the load is the gradient of p times the enclosed volume, with no net force
    /// or torque, so a free body is in equilibrium where its shape is.
    pub fn new(linkage: &Linkage, held: &[usize], load_openings: bool) -> Result<Self, SheetError> {
        let n = linkage.n_vertices();
        let rest = &linkage.vertices_rest;
        let representative = representatives(n, &linkage.seams);
        let mut block_of = vec![0; n];
        for &a in held {
            block_of[representative[a]] = FIXED;
        }
        for (v, &r) in representative.iter().enumerate() {
            if r != v {
                block_of[v] = FIXED;
            }
        }
        let mut n_free = 0;
        for b in block_of.iter_mut() {
            if *b != FIXED {
                *b = n_free;
                n_free += 1;
            }
        }
        let rest_areas: Vec<f64> = linkage
            .triangles
            .iter()
            .map(|t| {
                0.5 * (rest[t[1]] - rest[t[0]])
                    .perp_dot(rest[t[2]] - rest[t[0]])
                    .abs()
            })
            .collect();
        let mut edges = Vec::with_capacity(3 * linkage.triangles.len());
        for tri in &linkage.triangles {
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let length = (rest[a] - rest[b]).length();
                edges.push(Edge {
                    a: representative[a],
                    b: representative[b],
                    length,
                    stiffness: 1.0 / length.max(f64::MIN_POSITIVE),
                });
            }
        }
        let triangles: Vec<[usize; 3]> = linkage
            .triangles
            .iter()
            .map(|t| t.map(|v| representative[v]))
            .collect();
        let loaded_openings = if load_openings {
            oriented_openings(&triangles, &linkage.openings, &representative)
        } else {
            Vec::new()
        };
        let mut mass = vec![0.0; n_free];
        for (t, tri) in triangles.iter().enumerate() {
            for &v in tri {
                if block_of[v] != FIXED {
                    mass[block_of[v]] += rest_areas[t] / 3.0;
                }
            }
        }
        let mass_mean = mass.iter().sum::<f64>() / n_free.max(1) as f64;
        for m in &mut mass {
            *m = (*m / mass_mean.max(f64::MIN_POSITIVE)).max(1e-6);
        }

        // The lower triangle of the pattern: every free block's diagonal block and the block
        // of every edge between two free vertices.
        let mut triplets = Vec::with_capacity(6 * n_free + 9 * edges.len());
        for i in 0..n_free {
            for c in 0..3 {
                for r in c..3 {
                    triplets.push(Triplet::new(3 * i + r, 3 * i + c, 0.0));
                }
            }
        }
        let pair = |e: &Edge| {
            let (i, j) = (block_of[e.a], block_of[e.b]);
            (i != FIXED && j != FIXED && i != j).then(|| (i.max(j), i.min(j)))
        };
        for e in &edges {
            if let Some((hi, lo)) = pair(e) {
                for c in 0..3 {
                    for r in 0..3 {
                        triplets.push(Triplet::new(3 * hi + r, 3 * lo + c, 0.0));
                    }
                }
            }
        }
        let dim = 3 * n_free;
        let matrix = SparseColMat::try_new_from_triplets(dim, dim, &triplets)
            .map_err(|e| SheetError(format!("{e:?}")))?;
        let slot = |row: usize, col: usize| -> usize {
            let s = matrix.symbolic();
            let start = s.col_ptr()[col];
            let rows = &s.row_idx()[start..s.col_ptr()[col + 1]];
            // Present by construction: the pattern was built from these very entries.
            start + rows.binary_search(&row).unwrap_or(0)
        };
        let diag_slots = (0..n_free)
            .map(|i| [0, 1, 2].map(|c| slot(3 * i + c, 3 * i + c)))
            .collect();
        let edge_slots = edges
            .iter()
            .map(|e| pair(e).map(|(hi, lo)| [0, 1, 2].map(|c| slot(3 * hi, 3 * lo + c))))
            .collect();
        let symbolic = factorize_symbolic_cholesky(
            matrix.symbolic(),
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| SheetError(format!("{e:?}")))?;
        let factor_scratch = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let solve_scratch = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        Ok(Self {
            n_vertices: n,
            block_of,
            representative,
            n_free,
            triangles,
            loaded_openings,
            rest_areas,
            edges,
            mass,
            factor: vec![0.0; symbolic.len_val()],
            operator: vec![0.0; matrix.val().len()],
            matrix,
            diag_slots,
            edge_slots,
            symbolic,
            factor_scratch,
            solve_scratch,
        })
    }

    /// The rigid motions of the free vertices as unknown vectors, not normalised: per axis
    /// its translation, then the rotation about it through the centroid. They span the null
    /// space of a free body's matrix.
    pub fn rigid_modes(&self, x: &[DVec3]) -> Vec<Vec<f64>> {
        let n = self.n_unknowns();
        let blocks: Vec<DVec3> = {
            let mut p = vec![DVec3::ZERO; self.n_free];
            for (v, &i) in self.block_of.iter().enumerate() {
                if i != FIXED {
                    p[i] = x[v];
                }
            }
            p
        };
        let centre = blocks.iter().sum::<DVec3>() / blocks.len().max(1) as f64;
        let mut modes: Vec<Vec<f64>> = Vec::with_capacity(6);
        for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
            for rotation in [false, true] {
                let mut m = vec![0.0; n];
                for (i, p) in blocks.iter().enumerate() {
                    let d = if rotation {
                        axis.cross(*p - centre)
                    } else {
                        axis
                    };
                    m[3 * i..3 * i + 3].copy_from_slice(&d.to_array());
                }
                modes.push(m);
            }
        }
        modes
    }

    /// Number of unknowns (three per free vertex).
    pub fn n_unknowns(&self) -> usize {
        3 * self.n_free
    }

    /// The mean rest edge length.
    pub fn edge_length_mean(&self) -> f64 {
        self.edges.iter().map(|e| e.length).sum::<f64>() / self.edges.len().max(1) as f64
    }

    /// The load on every vertex at positions `x`: pressure on a triangle is p times its
    /// vector area, a third to each corner (the current area, which a rigid triangle keeps);
    /// gravity is the weight of its rest area along -z, a third to each corner.
    pub fn load_forces(&self, x: &[DVec3], load: &Load, forces: &mut [DVec3]) {
        forces.iter_mut().for_each(|f| *f = DVec3::ZERO);
        for (t, tri) in self.triangles.iter().enumerate() {
            let f = match load.deployment {
                Deployment::Inflation => {
                    (x[tri[1]] - x[tri[0]]).cross(x[tri[2]] - x[tri[0]]) * (load.per_area / 6.0)
                }
                Deployment::Gravity => {
                    DVec3::new(0.0, 0.0, -load.per_area * self.rest_areas[t] / 3.0)
                }
            };
            for &v in tri {
                forces[v] += f;
            }
        }
        // An opening is loaded as the fan of triangles round its vertices' mean c: each fan
        // triangle's force goes a third to each corner, c's third shared by all the vertices
        // (c moves with their mean), which is the gradient of the fan's volume.
        if load.deployment == Deployment::Inflation {
            for opening in &self.loaded_openings {
                let k = opening.len();
                let c = opening.iter().map(|&v| x[v]).sum::<DVec3>() / k as f64;
                let mut centre_share = DVec3::ZERO;
                for i in 0..k {
                    let (a, b) = (opening[i], opening[(i + 1) % k]);
                    let f = (x[a] - c).cross(x[b] - c) * (load.per_area / 6.0);
                    forces[a] += f;
                    forces[b] += f;
                    centre_share += f;
                }
                for &v in opening {
                    forces[v] += centre_share / k as f64;
                }
            }
        }
    }

    /// The gradient of the spring energy minus `forces` over the free unknowns: the force
    /// residual, zero at equilibrium (anchors take their reactions and are left out).
    pub fn residual(&self, x: &[DVec3], forces: &[DVec3], out: &mut [f64]) {
        out.iter_mut().for_each(|g| *g = 0.0);
        for e in &self.edges {
            let d = x[e.a] - x[e.b];
            let l = d.length();
            if l <= 0.0 {
                continue;
            }
            let g = d * (e.stiffness * (l - e.length) / l);
            self.add(out, e.a, g);
            self.add(out, e.b, -g);
        }
        for (v, f) in forces.iter().enumerate() {
            self.add(out, v, -*f);
        }
    }

    /// The load's components on the free unknowns (the reactions at the anchors excluded).
    pub fn free_part(&self, forces: &[DVec3], out: &mut [f64]) {
        out.iter_mut().for_each(|g| *g = 0.0);
        for (v, f) in forces.iter().enumerate() {
            self.add(out, v, *f);
        }
    }

    fn add(&self, out: &mut [f64], v: usize, g: DVec3) {
        let i = self.block_of[v];
        if i != FIXED {
            out[3 * i] += g.x;
            out[3 * i + 1] += g.y;
            out[3 * i + 2] += g.z;
        }
    }

    /// Moves the free vertices of `x` by `step` times `alpha` into `out`; merged copies follow
    /// their representatives.
    pub fn moved(&self, x: &[DVec3], step: &[f64], alpha: f64, out: &mut [DVec3]) {
        for (v, p) in x.iter().enumerate() {
            let i = self.block_of[v];
            out[v] = if i == FIXED {
                *p
            } else {
                *p + DVec3::new(step[3 * i], step[3 * i + 1], step[3 * i + 2]) * alpha
            };
        }
        self.merge(out);
    }

    /// The second-order correction of a Newton step from `x` by `alpha` times `step` to
    /// `moved`: a step along the mechanism stretches the edges to second order in its length,
    /// which the linear model does not see. This solves the last factored matrix for the move
    /// that takes that stretch out, into `out` (the unknowns to add): the right-hand side is
    /// the spring force of each edge's stretch beyond its linear prediction, along the edge's
    /// direction at `x`, so it lies in the range of the edge lengths' Jacobian and the stiff
    /// springs turn it into the smallest move (in the matrix's soft metric) that undoes it,
    /// not into a move along the mechanism.
    pub fn second_order_correction(
        &mut self,
        x: &[DVec3],
        moved: &[DVec3],
        step: &[f64],
        alpha: f64,
        out: &mut [f64],
    ) {
        out.iter_mut().for_each(|g| *g = 0.0);
        let displacement = |v: usize| match self.block_of[v] {
            FIXED => DVec3::ZERO,
            i => DVec3::new(step[3 * i], step[3 * i + 1], step[3 * i + 2]) * alpha,
        };
        for e in &self.edges {
            let d = x[e.a] - x[e.b];
            let l = d.length();
            if l <= 0.0 {
                continue;
            }
            let u = d / l;
            let predicted = l + u.dot(displacement(e.a) - displacement(e.b));
            let stretch = (moved[e.a] - moved[e.b]).length() - predicted;
            let g = u * (e.stiffness * stretch);
            self.add(out, e.a, -g);
            self.add(out, e.b, g);
        }
        self.solve(out);
    }

    /// Puts every merged copy at its representative's position.
    pub fn merge(&self, x: &mut [DVec3]) {
        for (v, &r) in self.representative.iter().enumerate() {
            if r != v {
                x[v] = x[r];
            }
        }
    }

    /// Number of seam pairs merged into one hinge.
    pub fn merged(&self) -> usize {
        self.representative
            .iter()
            .enumerate()
            .filter(|(v, r)| *v != **r)
            .count()
    }

    /// The change of the spring energy from `x` to `y`, summed per edge as
    /// k / 2 (l' - l)(l' + l - 2 L) so that small changes do not cancel against the total.
    pub fn spring_energy_change(&self, x: &[DVec3], y: &[DVec3]) -> f64 {
        self.edges
            .iter()
            .map(|e| {
                let l0 = (x[e.a] - x[e.b]).length();
                let l1 = (y[e.a] - y[e.b]).length();
                0.5 * e.stiffness * (l1 - l0) * (l1 + l0 - 2.0 * e.length)
            })
            .sum()
    }

    /// An upper estimate of the force residual that rounding alone leaves at `x` (Euclidean
    /// norm over the free unknowns). An edge's length is a difference of coordinates of size
    /// |x|, so it is known to about EPSILON (|x_a| + |x_b| + L) and its force to that times its
    /// stiffness; the errors of the edges at a vertex are added as independent ones. Measured:
    /// Newton stalls a few times below it (the 4000-triangle stent at 1.9e-6 of the load under
    /// an estimate of 1.4e-5), so no residual below it can be asked for.
    pub fn residual_floor(&self, x: &[DVec3]) -> f64 {
        let mut squares = vec![0.0; self.n_vertices];
        for e in &self.edges {
            let error = e.stiffness * f64::EPSILON * (x[e.a].length() + x[e.b].length() + e.length);
            squares[e.a] += error * error;
            squares[e.b] += error * error;
        }
        (0..self.n_vertices)
            .filter(|&v| self.block_of[v] != FIXED)
            .map(|v| squares[v])
            .sum::<f64>()
            .sqrt()
    }

    /// Largest relative edge-length change at `x`.
    pub fn strain_max(&self, x: &[DVec3]) -> f64 {
        self.edges
            .iter()
            .filter(|e| e.length > 0.0)
            .map(|e| ((x[e.a] - x[e.b]).length() - e.length).abs() / e.length)
            .fold(0.0, f64::max)
    }

    /// Mean edge force (tension positive) over the mean rest length at `x`: the size of the
    /// geometric stiffness the load's pre-stress gives, the natural unit of the stability
    /// eigenvalue.
    pub fn geometric_stiffness_scale(&self, x: &[DVec3]) -> f64 {
        let tension = self
            .edges
            .iter()
            .map(|e| e.stiffness * ((x[e.a] - x[e.b]).length() - e.length).abs())
            .sum::<f64>()
            / self.edges.len().max(1) as f64;
        tension / self.edge_length_mean().max(f64::MIN_POSITIVE)
    }

    /// Fills the matrix at `x`: the springs' second derivatives as `curvature` says, the
    /// symmetric part of the load's derivative for `Curvature::Exact`, and `shift` times the
    /// lumped mass on the diagonal.
    pub fn assemble(&mut self, x: &[DVec3], load: &Load, curvature: Curvature, shift: f64) {
        let Self {
            block_of,
            triangles,
            edges,
            mass,
            matrix,
            diag_slots,
            edge_slots,
            ..
        } = self;
        let values = matrix.val_mut();
        values.iter_mut().for_each(|v| *v = 0.0);
        let add_diagonal_block = |values: &mut [f64], v: usize, block: &DMat3| {
            let i = block_of[v];
            if i == FIXED {
                return;
            }
            for (c, &s) in diag_slots[i].iter().enumerate() {
                for r in c..3 {
                    values[s + r - c] += block.col(c)[r];
                }
            }
        };
        for (e, slots) in edges.iter().zip(edge_slots.iter()) {
            let d = x[e.a] - x[e.b];
            let l = d.length();
            if l <= 0.0 {
                continue;
            }
            let u = d / l;
            let uu = DMat3::from_cols(u * u.x, u * u.y, u * u.z);
            let mut geometric = e.stiffness * (l - e.length) / l;
            if curvature == Curvature::Newton {
                geometric = geometric.max(0.0);
            }
            let block = uu * e.stiffness + (DMat3::IDENTITY - uu) * geometric;
            add_diagonal_block(values, e.a, &block);
            add_diagonal_block(values, e.b, &block);
            if let Some(s) = slots {
                add_block(values, s, &(-block));
            }
        }
        // A closed linkage's load also acts on its openings, whose fans couple vertices that
        // share no triangle, outside the pattern; its derivative is left out whole (relative
        // size h / R), since the triangles' share alone would not vanish on rigid motions.
        if curvature == Curvature::Exact
            && load.deployment == Deployment::Inflation
            && self.loaded_openings.is_empty()
        {
            // The corner force (p / 6) (x1 - x0) x (x2 - x0) has the derivative
            // -(p / 6) [e_j]x in corner j, with e_j = x_(j+1) - x_(j+2) the edge opposite j,
            // so the Hessian of the load's potential has the symmetric blocks
            // (p / 12) [e_j - e_i]x between corners i and j, and none on the diagonal.
            for (t, tri) in triangles.iter().enumerate() {
                let opposite = |j: usize| x[tri[(j + 1) % 3]] - x[tri[(j + 2) % 3]];
                for k in 0..3 {
                    let (i, j) = (k, (k + 1) % 3);
                    let Some(s) = &edge_slots[3 * t + k] else {
                        continue;
                    };
                    // The stored block has the rows of the higher free block.
                    let (row, col) = if block_of[tri[i]] > block_of[tri[j]] {
                        (i, j)
                    } else {
                        (j, i)
                    };
                    let w = (opposite(col) - opposite(row)) * (load.per_area / 12.0);
                    add_block(values, s, &skew(w));
                }
            }
        }
        if shift > 0.0 {
            for (i, slots) in diag_slots.iter().enumerate() {
                for &s in slots {
                    values[s] += shift * mass[i];
                }
            }
        }
    }

    /// Keeps the assembled matrix for `operator_product`, so that another one can be assembled
    /// and factored while this one is still applied.
    pub fn keep_operator(&mut self) {
        self.operator.copy_from_slice(self.matrix.val());
    }

    /// `out = A v` for the matrix `keep_operator` kept, from its stored lower triangle.
    pub fn operator_product(&self, v: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        let s = self.matrix.symbolic();
        let (col_ptr, row_idx) = (s.col_ptr(), s.row_idx());
        for c in 0..v.len() {
            let column = col_ptr[c]..col_ptr[c + 1];
            for (&r, &a) in row_idx[column.clone()].iter().zip(&self.operator[column]) {
                out[r] += a * v[c];
                if r != c {
                    out[c] += a * v[r];
                }
            }
        }
    }

    /// Factors the assembled matrix; `false` if it is not positive definite.
    pub fn factor(&mut self) -> bool {
        let a = SparseColMatRef::new(self.matrix.symbolic(), self.matrix.val());
        self.symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                a,
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.factor_scratch),
                Default::default(),
            )
            .is_ok()
    }

    /// Solves with the last successful factorisation, in place.
    pub fn solve(&mut self, rhs: &mut [f64]) {
        let n = rhs.len();
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
            MemStack::new(&mut self.solve_scratch),
        );
    }
}

/// The representative of every vertex once the seam pairs are joined: the smallest index of
/// its class (union-find with path halving).
fn representatives(n: usize, seams: &[[usize; 2]]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut v: usize) -> usize {
        while parent[v] != v {
            parent[v] = parent[parent[v]];
            v = parent[v];
        }
        v
    }
    for &[a, b] in seams {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        let (lo, hi) = (ra.min(rb), ra.max(rb));
        parent[hi] = lo;
    }
    (0..n).map(|v| root(&mut parent, v)).collect()
}

/// Adds `block` to the stored lower-triangle block whose columns start at `slots`.
fn add_block(values: &mut [f64], slots: &[usize; 3], block: &DMat3) {
    for (c, &s) in slots.iter().enumerate() {
        for r in 0..3 {
            values[s + r] += block.col(c)[r];
        }
    }
}

/// The matrix of w x (the cross product with w).
fn skew(w: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, w.z, -w.y),
        DVec3::new(-w.z, 0.0, w.x),
        DVec3::new(w.y, -w.x, 0.0),
    )
}

/// The openings as cycles of representatives, each turned to run against the triangles'
/// orientation on the edges it shares with them, so that triangles and openings form one
/// consistently oriented closed surface. An opening that is not a cycle of triangle edges
/// (after merging) is left out.
fn oriented_openings(
    triangles: &[[usize; 3]],
    openings: &[Vec<usize>],
    representative: &[usize],
) -> Vec<Vec<usize>> {
    let mut directed = std::collections::BTreeSet::new();
    for t in triangles {
        for k in 0..3 {
            directed.insert((t[k], t[(k + 1) % 3]));
        }
    }
    openings
        .iter()
        .filter_map(|cycle| {
            let mut cycle: Vec<usize> = cycle.iter().map(|&v| representative[v]).collect();
            let k = cycle.len();
            let along = (0..k).all(|i| directed.contains(&(cycle[i], cycle[(i + 1) % k])));
            let against = (0..k).all(|i| directed.contains(&(cycle[(i + 1) % k], cycle[i])));
            if along {
                cycle.reverse();
            }
            (k >= 3 && (along || against)).then_some(cycle)
        })
        .collect()
}
