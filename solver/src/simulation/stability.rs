//! Stability of an equilibrium: whether the exact Hessian is positive definite, and its smallest eigenvalue from a few shift-invert Lanczos steps.
//!
//! A Cholesky factorisation that succeeds proves the matrix positive definite (Sylvester's
//! law of inertia), so `stable` comes from the factorisation itself; the eigenvalue is the
//! size of the margin. faer's Krylov-Schur solver (`matrix_free::eigen`) would serve for the
//! eigenvalue, but it builds a basis of at least 64 vectors before its first convergence
//! check, which is 64 solves with the factor: seconds at 100k triangles, for a figure that a
//! plain Lanczos recurrence on the inverse gives in about 20 solves, because the smallest
//! eigenvalue of the Hessian is the largest of its inverse and well separated from the rest.

use super::sheet::{Curvature, Load, Sheet};
use super::{dot, norm};
use glam::DVec3;

/// Lanczos steps on the inverse (each one solve with the factor).
const LANCZOS_STEPS: usize = 20;
/// Shifts tried, each ten times the last, when the Hessian is not positive definite: the
/// first shift that makes it definite bounds how negative its smallest eigenvalue is.
const SHIFTS_MAX: usize = 40;
/// A free body's shift, over the geometric stiffness scale: enough to factor the six rigid
/// modes, far below any eigenvalue of the shape that the margin reports.
const FREE_BODY_SHIFT: f64 = 1e-9;

/// What the stability check found.
#[derive(Clone, Debug, PartialEq)]
pub struct Stability {
    /// The exact Hessian at the equilibrium is positive definite.
    pub stable: bool,
    /// Its smallest eigenvalue (force per mm per mm of motion), estimated.
    pub eigenvalue_min: f64,
    /// The same over the geometric stiffness the load's pre-stress gives (mean edge force
    /// over mean edge length): scale free.
    pub eigenvalue_min_relative: f64,
    /// Solves with the factor the estimate took.
    pub lanczos_steps: usize,
}

/// Checks the equilibrium `x` under `load`: factors the exact Hessian (shifted until it is
/// definite if it is not) and runs Lanczos on the inverse of the factored matrix.
///
/// A free body (`free_body`: a closed linkage, held by nothing) can move rigidly at no cost,
/// so its Hessian is singular: it is factored with a shift far below the stiffness scale, and
/// Lanczos runs on the motions that are not rigid (its vectors kept orthogonal to the six
/// rigid modes). Its stability is then that of the shape. Its Hessian leaves out the load's
/// derivative (`Sheet::assemble`; of relative size h / R, edge length over radius), so the
/// margin is that of the springs' pre-stress, an estimate.
pub(super) fn stability(sheet: &mut Sheet, x: &[DVec3], load: &Load, free_body: bool) -> Stability {
    let scale = sheet.geometric_stiffness_scale(x).max(f64::MIN_POSITIVE);
    let floor = if free_body {
        FREE_BODY_SHIFT * scale
    } else {
        0.0
    };
    let rigid = if free_body {
        orthonormal_basis(sheet.rigid_modes(x))
    } else {
        Vec::new()
    };
    let mut shift = floor;
    let mut factored = false;
    for attempt in 0..=SHIFTS_MAX {
        sheet.assemble(x, load, Curvature::Exact, shift);
        if sheet.factor() {
            factored = true;
            break;
        }
        shift = if attempt == 0 {
            1e-6 * scale
        } else {
            10.0 * shift
        }
        .max(10.0 * floor);
    }
    if !factored || sheet.n_unknowns() == 0 {
        return Stability {
            stable: false,
            eigenvalue_min: f64::NAN,
            eigenvalue_min_relative: f64::NAN,
            lanczos_steps: 0,
        };
    }
    // The mass shift on the diagonal is in the metric of the lumped areas, so the estimate
    // is of the shifted matrix's eigenvalue; it is exact when no shift was needed, and when
    // one was, its sign is what matters.
    let (theta, steps) = largest_eigenvalue_of_inverse(sheet, &rigid);
    let eigenvalue_min = if theta > 0.0 {
        1.0 / theta - shift
    } else {
        -shift
    };
    Stability {
        stable: shift == floor && (!free_body || eigenvalue_min > 0.0),
        eigenvalue_min,
        eigenvalue_min_relative: eigenvalue_min / scale,
        lanczos_steps: steps,
    }
}

/// The largest eigenvalue of the inverse of the factored matrix by Lanczos with full
/// reorthogonalisation from a fixed start vector (deterministic), and the steps taken.
fn largest_eigenvalue_of_inverse(sheet: &mut Sheet, excluded: &[Vec<f64>]) -> (f64, usize) {
    let n = sheet.n_unknowns();
    let m = LANCZOS_STEPS.min(n);
    // A fixed, non-symmetric start so no eigenvector is missed by symmetry.
    let mut q: Vec<f64> = (0..n)
        .map(|i| 1.0 + ((i as f64 * 0.618_033_988_749_895).fract() - 0.5))
        .collect();
    orthogonalise(&mut q, excluded.iter());
    normalise(&mut q);
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(m);
    let (mut alpha, mut beta) = (Vec::with_capacity(m), Vec::with_capacity(m));
    for _ in 0..m {
        let mut w = q.clone();
        sheet.solve(&mut w);
        let a = dot(&w, &q);
        basis.push(q.clone());
        // Full reorthogonalisation: 20 vectors are cheap next to the solves.
        orthogonalise(&mut w, excluded.iter().chain(&basis));
        alpha.push(a);
        let length = norm(&w);
        // An invariant subspace (or a NaN) ends the recurrence: its eigenvalues are exact.
        if length.is_nan() || length <= 1e-14 * a.abs() {
            break;
        }
        beta.push(length);
        w.iter_mut().for_each(|wi| *wi /= length);
        q = w;
    }
    let k = alpha.len();
    let mut t = faer::Mat::<f64>::zeros(k, k);
    for (i, &a) in alpha.iter().enumerate() {
        t[(i, i)] = a;
        if i + 1 < k {
            t[(i + 1, i)] = beta[i];
            t[(i, i + 1)] = beta[i];
        }
    }
    let largest = t
        .self_adjoint_eigenvalues(faer::Side::Lower)
        .ok()
        .and_then(|v| v.into_iter().reduce(f64::max))
        .unwrap_or(0.0);
    (largest, k)
}

/// Takes out of `v` its components along each of `basis` (orthonormal), in turn.
fn orthogonalise<'a>(v: &mut [f64], basis: impl Iterator<Item = &'a Vec<f64>>) {
    for b in basis {
        let c = dot(v, b);
        v.iter_mut().zip(b).for_each(|(vi, bi)| *vi -= c * bi);
    }
}

/// An orthonormal basis of the span of `vectors` by Gram-Schmidt in their order, leaving out
/// those that depend on the ones before.
fn orthonormal_basis(vectors: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(vectors.len());
    for mut v in vectors {
        orthogonalise(&mut v, basis.iter());
        let length = norm(&v);
        if length > 1e-12 {
            v.iter_mut().for_each(|x| *x /= length);
            basis.push(v);
        }
    }
    basis
}

fn normalise(v: &mut [f64]) {
    let n = norm(v);
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}
