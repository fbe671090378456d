//! A Newton step refined towards the exact Hessian's by conjugate gradients, preconditioned with the factored Newton matrix, where the exact Hessian does not factor.
//!
//! Where compressed edges make the exact Hessian indefinite, the check factors the Newton
//! matrix instead (compressed edges without their negative geometric stiffness), and its steps
//! converge only linearly: on the 100,000-triangle cap by 0.2% a step, so the check stopped at
//! its step cap. Those steps do not need the exact Hessian factored, only applied: conjugate
//! gradients on H d = -r with the Newton matrix's factor as the preconditioner start from that
//! matrix's own step and correct it towards the exact one, at one solve and one product per
//! iteration against one factorisation per Newton step (the same cap, under the same final load
//! of 1e-5, then converged to a stable equilibrium in 171 steps). Where the exact Hessian has negative curvature the
//! iteration stops before it, as in Steihaug's truncated conjugate gradients, so the step is
//! always a descent direction of the quadratic model.

use super::sheet::Sheet;
use super::{dot, norm};

/// Iterations per step at most: each costs one solve with the factor (at 8000 triangles a
/// quarter of a factorisation).
const ITERATIONS_MAX: usize = 10;
/// The refinement stops when the exact system's residual is this fraction of the right-hand
/// side: an inexact Newton step with a fixed forcing term.
const TOLERANCE: f64 = 0.1;

/// Writes into `step` the refined solution of H d = -`residual`, with H the matrix
/// `Sheet::keep_operator` kept and the Newton matrix factored in `sheet`. The first iterate is
/// the Newton matrix's step scaled to the exact model's minimum along it; negative curvature
/// at the first iteration leaves the Newton matrix's step as it is. Returns the iterations.
pub(super) fn krylov_step(sheet: &mut Sheet, residual: &[f64], step: &mut [f64]) -> usize {
    let mut r: Vec<f64> = residual.iter().map(|v| -v).collect();
    let mut z = r.clone();
    sheet.solve(&mut z);
    let b_norm = norm(&r);
    let mut p = z.clone();
    let mut q = vec![0.0; r.len()];
    let mut rz = dot(&r, &z);
    step.iter_mut().for_each(|s| *s = 0.0);
    for k in 0..ITERATIONS_MAX {
        sheet.operator_product(&p, &mut q);
        let curvature = dot(&p, &q);
        if !(curvature > 0.0 && curvature.is_finite()) {
            if k == 0 {
                step.copy_from_slice(&z);
            }
            return k;
        }
        let a = rz / curvature;
        step.iter_mut().zip(&p).for_each(|(s, p)| *s += a * p);
        r.iter_mut().zip(&q).for_each(|(r, q)| *r -= a * q);
        if norm(&r) <= TOLERANCE * b_norm {
            return k + 1;
        }
        z.copy_from_slice(&r);
        sheet.solve(&mut z);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        p.iter_mut().zip(&z).for_each(|(p, z)| *p = z + beta * *p);
    }
    ITERATIONS_MAX
}

#[cfg(test)]
mod tests {
    use super::super::sheet::{Curvature, Load, Sheet};
    use super::*;
    use crate::linkage::Linkage;
    use crate::params::Deployment;
    use glam::{DVec2, DVec3};

    /// A strip of four unit triangles joined at their corners, held at its first two and its
    /// last vertex, with the other six free.
    fn strip() -> (Linkage, Vec<usize>) {
        let rest: Vec<DVec2> = (0..9)
            .map(|v| DVec2::new(0.5 * v as f64, if v % 2 == 1 { 0.8 } else { 0.0 }))
            .collect();
        let linkage = Linkage {
            deployment: Deployment::Inflation,
            vertices_deployed: rest.iter().map(|p| p.extend(0.0)).collect(),
            vertices_rest: rest,
            triangles: (0..4).map(|k| [2 * k, 2 * k + 1, 2 * k + 2]).collect(),
            openings: Vec::new(),
            anchors: vec![0, 1, 8],
            seams: Vec::new(),
            seam_paths: Vec::new(),
        };
        (linkage, vec![0, 1, 8])
    }

    /// The strip scaled by `scale` in its plane and waved out of it: stretched edges above 1,
    /// compressed ones below.
    fn positions(linkage: &Linkage, scale: f64) -> Vec<DVec3> {
        linkage
            .vertices_rest
            .iter()
            .enumerate()
            .map(|(v, p)| (*p * scale).extend(0.05 * (v as f64).sin()))
            .collect()
    }

    /// The strip's sheet at `positions(scale)`, its unloaded residual there, and the exact
    /// Hessian with `shift` assembled and kept as the operator.
    fn sheet_with_exact_operator(scale: f64, shift: f64) -> (Sheet, Vec<DVec3>, Vec<f64>) {
        let (linkage, held) = strip();
        let mut sheet = Sheet::new(&linkage, &held, false).unwrap();
        let x = positions(&linkage, scale);
        let forces = vec![DVec3::ZERO; sheet.n_vertices];
        let mut r = vec![0.0; sheet.n_unknowns()];
        sheet.residual(&x, &forces, &mut r);
        sheet.assemble(&x, &NO_LOAD, Curvature::Exact, shift);
        sheet.keep_operator();
        (sheet, x, r)
    }

    /// r . d + d . H d / 2 with H the kept operator.
    fn model(sheet: &Sheet, r: &[f64], d: &[f64]) -> f64 {
        let mut hd = vec![0.0; d.len()];
        sheet.operator_product(d, &mut hd);
        dot(r, d) + 0.5 * dot(d, &hd)
    }

    const NO_LOAD: Load = Load {
        deployment: Deployment::Inflation,
        per_area: 0.0,
    };

    #[test]
    fn with_the_exact_hessian_factored_the_step_is_its_newton_step() {
        let (mut sheet, _, r) = sheet_with_exact_operator(1.01, 1e-3);
        assert!(sheet.factor(), "a stretched strip with a shift is definite");
        let mut direct: Vec<f64> = r.iter().map(|v| -v).collect();
        sheet.solve(&mut direct);
        let mut step = vec![0.0; r.len()];
        let iterations = krylov_step(&mut sheet, &r, &mut step);
        assert_eq!(
            iterations, 1,
            "the preconditioner is the operator's inverse"
        );
        let error = step
            .iter()
            .zip(&direct)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(error <= 1e-9 * norm(&direct), "{error}");
    }

    #[test]
    fn with_compressed_edges_the_step_descends_and_improves_on_the_newton_matrix() {
        let shift = 1e-2;
        let (mut sheet, x, r) = sheet_with_exact_operator(0.99, shift);
        sheet.assemble(&x, &NO_LOAD, Curvature::Newton, shift);
        assert!(sheet.factor());
        let mut newton: Vec<f64> = r.iter().map(|v| -v).collect();
        sheet.solve(&mut newton);
        let mut step = vec![0.0; r.len()];
        let iterations = krylov_step(&mut sheet, &r, &mut step);
        assert!(iterations >= 1);
        assert!(dot(&r, &step) < 0.0, "a descent direction");
        let (refined, plain) = (model(&sheet, &r, &step), model(&sheet, &r, &newton));
        assert!(
            refined <= plain + 1e-12 * plain.abs(),
            "the exact model at the refined step {refined} against the Newton matrix's {plain}"
        );
    }
}
