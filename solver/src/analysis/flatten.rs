//! Conformal flattening of a disk by Boundary First Flattening (Sawhney and Crane 2017) on one prefactored cotan Laplacian.
//!
//! Conventions: `log_scale` u is the log conformal factor of the flat map, so a short edge of
//! length l on the surface has length `e^u l` in the plane. With the default boundary condition
//! u = 0 the boundary keeps its lengths and the interior of a positively curved surface shrinks
//! (u < 0 there). The scale ratio `exp(max u - min u)` does not depend on this sign choice.
//!
//! The steps: solve the Cherrier problem `L u = -K` on the interior with u fixed on the boundary
//! (Dirichlet problem on the interior block `L_II`), read the new boundary curvature off the
//! Dirichlet-to-Neumann map `k~ = k + (L u)_B`, build a boundary curve with turning angles k~ and
//! lengths `e^u l`, close it by the least change of lengths in the norm weighted by inverse
//! lengths, and extend the boundary curve harmonically into the interior (both coordinates, with
//! the same factorisation of `L_II`). The harmonic extension is near-conformal when the boundary
//! comes from a conformal map, and it needs no second (Neumann) factorisation that the
//! conjugate-harmonic extension of the BFF paper would.

use crate::mesh::TriMesh;
use crate::mesh::operators::{
    NOT_IN_BLOCK, cotan_laplacian, cotan_laplacian_block, gaussian_curvature, laplacian_times,
};
use crate::mesh::topology::Topology;
use crate::progress::{Monitor, Stage, StageError, Stop};
use faer::Mat;
use faer::Side;
use faer::linalg::solvers::Solve;
use faer::sparse::SparseColMat;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use glam::DVec2;

/// A flat map of a disk: one planar position and one log conformal scale per vertex.
#[derive(Clone, Debug, PartialEq)]
pub struct Flattening {
    pub positions: Vec<DVec2>,
    /// Log conformal scale factor u per vertex: flat length = e^u * surface length.
    pub log_scale: Vec<f64>,
}

/// Why a surface could not be flattened.
#[derive(Debug, thiserror::Error)]
pub enum FlattenError {
    #[error(
        "the surface is not a disk: it has {boundary_loops} boundary loops and Euler characteristic {euler_characteristic} (a disk has 1 and 1); tubes and closed surfaces need cuts"
    )]
    NotADisk {
        boundary_loops: usize,
        euler_characteristic: i64,
    },
    #[error(
        "the cotan Laplacian of the interior could not be factored ({reason}); the mesh probably has degenerate or badly shaped triangles"
    )]
    Factorisation { reason: String },
    #[error(
        "the flattening produced non-finite coordinates; the mesh probably has degenerate triangles"
    )]
    NonFinite,
}

impl StageError for FlattenError {
    fn code(&self) -> &'static str {
        match self {
            FlattenError::NotADisk { .. } => "unsupported_topology",
            _ => "flattening_failed",
        }
    }
}

/// The cotan Laplacian restricted to the interior vertices, the matrix of every Dirichlet
/// problem on the disk, before factorisation.
pub struct InteriorLaplacian {
    /// Interior vertex indices in increasing order.
    pub interior: Vec<usize>,
    /// Row of each mesh vertex in the block, or `NOT_IN_BLOCK` for a boundary vertex.
    pub local_index: Vec<usize>,
    pub block: SparseColMat<usize, f64>,
}

/// The factored interior Laplacian: symbolic and numeric Cholesky factorisations kept apart so
/// a caller can reuse the symbolic one for a new mesh with the same connectivity.
pub struct InteriorCholesky {
    pub interior: Vec<usize>,
    pub local_index: Vec<usize>,
    llt: Option<Llt<usize, f64>>,
}

/// The interior block `L_II` of the cotan Laplacian of a disk.
pub fn interior_laplacian(mesh: &TriMesh, topology: &Topology) -> InteriorLaplacian {
    laplacian_without(mesh, &topology.boundary_vertex_flags(mesh.n_vertices()))
}

/// The cotan Laplacian restricted to the vertices that `fixed` does not mark: the matrix of
/// the Dirichlet problems with data on the marked ones (a disk's boundary, a closed
/// surface's pinned vertex or cones).
pub fn laplacian_without(mesh: &TriMesh, fixed: &[bool]) -> InteriorLaplacian {
    let boundary = fixed;
    let interior: Vec<usize> = (0..mesh.n_vertices()).filter(|&v| !boundary[v]).collect();
    let mut local_index = vec![NOT_IN_BLOCK; mesh.n_vertices()];
    for (k, &v) in interior.iter().enumerate() {
        local_index[v] = k;
    }
    let block = cotan_laplacian_block(mesh, &local_index, interior.len(), 1.0, &[]);
    InteriorLaplacian {
        interior,
        local_index,
        block,
    }
}

/// faer could not factor the interior Laplacian; `reason` is its error.
#[derive(Clone, Debug, PartialEq)]
pub struct FactorisationError {
    pub reason: String,
}

fn factorisation_error(e: impl std::fmt::Debug) -> FactorisationError {
    FactorisationError {
        reason: format!("{e:?}"),
    }
}

impl From<FactorisationError> for FlattenError {
    fn from(e: FactorisationError) -> Self {
        FlattenError::Factorisation { reason: e.reason }
    }
}

impl InteriorLaplacian {
    /// The symbolic Cholesky factorisation (fill-reducing ordering and elimination tree): depends
    /// only on the connectivity.
    pub fn symbolic_cholesky(&self) -> Result<SymbolicLlt<usize>, FactorisationError> {
        SymbolicLlt::try_new(self.block.symbolic(), Side::Lower).map_err(factorisation_error)
    }

    /// The numeric Cholesky factorisation on a symbolic one of the same pattern.
    pub fn numeric_cholesky(
        &self,
        symbolic: SymbolicLlt<usize>,
    ) -> Result<InteriorCholesky, FactorisationError> {
        let llt = if self.interior.is_empty() {
            None
        } else {
            Some(
                Llt::try_new_with_symbolic(symbolic, self.block.as_ref(), Side::Lower)
                    .map_err(factorisation_error)?,
            )
        };
        Ok(InteriorCholesky {
            interior: self.interior.clone(),
            local_index: self.local_index.clone(),
            llt,
        })
    }
}

impl InteriorCholesky {
    /// Solves `L_II x_I = rhs_I` column by column for right-hand sides given per interior vertex.
    pub fn solve(&self, mut rhs: Mat<f64>) -> Mat<f64> {
        if let Some(llt) = &self.llt {
            llt.solve_in_place(rhs.as_mut());
        }
        rhs
    }

    /// The Dirichlet problem `(L x)_I = source_I` with `x` given on the boundary: `values` holds
    /// one row per mesh vertex (boundary rows are the data, interior rows are overwritten).
    pub fn solve_dirichlet(
        &self,
        laplacian: &SparseColMat<usize, f64>,
        values: &mut Mat<f64>,
        source: &Mat<f64>,
    ) {
        for &v in &self.interior {
            for c in 0..values.ncols() {
                values[(v, c)] = 0.0;
            }
        }
        let coupling = laplacian_times(laplacian, values);
        let rhs = Mat::from_fn(self.interior.len(), values.ncols(), |k, c| {
            let v = self.interior[k];
            source[(v, c)] - coupling[(v, c)]
        });
        let solution = self.solve(rhs);
        for (k, &v) in self.interior.iter().enumerate() {
            for c in 0..values.ncols() {
                values[(v, c)] = solution[(k, c)];
            }
        }
    }
}

/// Fails unless the surface is a topological disk.
pub fn require_disk(topology: &Topology) -> Result<(), FlattenError> {
    let (loops, chi) = (
        topology.boundary_loops.len(),
        topology.euler_characteristic(),
    );
    if loops == 1 && chi == 1 {
        Ok(())
    } else {
        Err(FlattenError::NotADisk {
            boundary_loops: loops,
            euler_characteristic: chi,
        })
    }
}

/// Flattens a disk with u = 0 on the boundary (boundary lengths kept, least area distortion in
/// BFF's sense), factoring the interior Laplacian once.
pub fn boundary_first_flattening(
    mesh: &TriMesh,
    topology: &Topology,
    monitor: &Monitor,
) -> Result<Flattening, Stop<FlattenError>> {
    require_disk(topology)?;
    monitor.report(Stage::Flatten, 0.0, None, None);
    let laplacian = cotan_laplacian(mesh);
    let system = interior_laplacian(mesh, topology);
    monitor.check()?;
    let symbolic = system.symbolic_cholesky().map_err(FlattenError::from)?;
    monitor.report(Stage::Flatten, 0.2, None, None);
    monitor.check()?;
    let cholesky = system
        .numeric_cholesky(symbolic)
        .map_err(FlattenError::from)?;
    monitor.report(Stage::Flatten, 0.5, None, None);
    flattening_with_factor(mesh, topology, &laplacian, &cholesky, monitor)
}

/// The BFF solve proper on a prefactored interior Laplacian of `mesh`.
pub fn flattening_with_factor(
    mesh: &TriMesh,
    topology: &Topology,
    laplacian: &SparseColMat<usize, f64>,
    cholesky: &InteriorCholesky,
    monitor: &Monitor,
) -> Result<Flattening, Stop<FlattenError>> {
    require_disk(topology)?;
    let n = mesh.n_vertices();
    let boundary_loop = topology.boundary_loops.first().cloned().unwrap_or_default();
    let curvature = gaussian_curvature(mesh, topology);

    // Cherrier problem with target curvature 0 inside: (L u)_I = -K_I, u_B = 0.
    let mut u = Mat::<f64>::zeros(n, 1);
    let source = Mat::from_fn(n, 1, |v, _| -curvature[v]);
    cholesky.solve_dirichlet(laplacian, &mut u, &source);
    monitor.check()?;
    monitor.report(Stage::Flatten, 0.65, None, None);

    // Dirichlet-to-Neumann: the flat boundary turns by k~ = k + (L u)_B.
    let lu = laplacian_times(laplacian, &u);
    let turning: Vec<f64> = boundary_loop
        .iter()
        .map(|&v| curvature[v] + lu[(v, 0)])
        .collect();
    let m = boundary_loop.len();
    let target_lengths: Vec<f64> = (0..m)
        .map(|i| {
            let (a, b) = (boundary_loop[i], boundary_loop[(i + 1) % m]);
            ((u[(a, 0)] + u[(b, 0)]) / 2.0).exp() * (mesh.positions[b] - mesh.positions[a]).length()
        })
        .collect();
    let curve = closed_boundary_curve(&turning, &target_lengths);
    monitor.check()?;
    monitor.report(Stage::Flatten, 0.75, None, None);

    // Harmonic extension of both coordinates from the boundary curve.
    let mut xy = Mat::<f64>::zeros(n, 2);
    for (&v, p) in boundary_loop.iter().zip(&curve) {
        xy[(v, 0)] = p.x;
        xy[(v, 1)] = p.y;
    }
    cholesky.solve_dirichlet(laplacian, &mut xy, &Mat::zeros(n, 2));
    monitor.report(Stage::Flatten, 1.0, None, None);

    let positions: Vec<DVec2> = (0..n).map(|v| DVec2::new(xy[(v, 0)], xy[(v, 1)])).collect();
    let log_scale: Vec<f64> = (0..n).map(|v| u[(v, 0)]).collect();
    if positions.iter().any(|p| !p.is_finite()) || log_scale.iter().any(|x| !x.is_finite()) {
        return Err(FlattenError::NonFinite.into());
    }
    Ok(Flattening {
        positions,
        log_scale,
    })
}

/// The closed polygon with turning angle `turning[i]` at vertex i and edge lengths as close as
/// possible to `lengths` (edge i runs from vertex i to i + 1), starting at the origin.
///
/// The tangent directions follow from the turning angles; the lengths are changed by the least
/// amount in the norm `sum (l*_i - l_i)^2 / l_i` that closes the polygon (`sum l*_i T_i = 0`), a
/// 2 by 2 linear system for the Lagrange multipliers. Weighting by inverse length lets long
/// edges absorb most of the change, as in BFF.
pub fn closed_boundary_curve(turning: &[f64], lengths: &[f64]) -> Vec<DVec2> {
    let groups: Vec<usize> = (0..lengths.len()).collect();
    closed_boundary_curve_grouped(turning, lengths, &groups)
}

/// `closed_boundary_curve` where the edges of one group (`groups[i]` for edge i) share their
/// change of length: the two copies of a cut edge of a cut disk keep equal lengths, as BFF's
/// `closeLengths` does by summing a pair's tangents. Edges of one group have the same
/// target length.
pub fn closed_boundary_curve_grouped(
    turning: &[f64],
    lengths: &[f64],
    groups: &[usize],
) -> Vec<DVec2> {
    let m = turning.len().min(lengths.len()).min(groups.len());
    let mut angle = 0.0;
    let tangents: Vec<DVec2> = (0..m)
        .map(|i| {
            if i > 0 {
                angle += turning[i];
            }
            DVec2::new(angle.cos(), angle.sin())
        })
        .collect();
    let group_count = groups[..m].iter().max().map_or(0, |g| g + 1);
    let mut tangent_sum = vec![DVec2::ZERO; group_count];
    let mut length = vec![0.0; group_count];
    for i in 0..m {
        tangent_sum[groups[i]] += tangents[i];
        length[groups[i]] = lengths[i];
    }
    // Normal equations of the constrained least squares over groups:
    // (S^T D S) lambda = -S^T l with D = diag(l) and S the groups' tangent sums.
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (t, &l) in tangent_sum.iter().zip(&length) {
        a11 += l * t.x * t.x;
        a12 += l * t.x * t.y;
        a22 += l * t.y * t.y;
        b1 -= l * t.x;
        b2 -= l * t.y;
    }
    let det = a11 * a22 - a12 * a12;
    let lambda = if det.abs() > 0.0 {
        DVec2::new((a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det)
    } else {
        DVec2::ZERO
    };
    let mut p = DVec2::ZERO;
    let mut curve = Vec::with_capacity(m);
    for i in 0..m {
        curve.push(p);
        let g = groups[i];
        p += (length[g] + length[g] * tangent_sum[g].dot(lambda)) * tangents[i];
    }
    curve
}

/// Area of a flat map: the absolute sum of its triangles' signed areas.
pub fn flat_area(faces: &[[usize; 3]], positions: &[DVec2]) -> f64 {
    faces
        .iter()
        .map(|&[a, b, c]| {
            let p = positions;
            0.5 * (p[b] - p[a]).perp_dot(p[c] - p[a])
        })
        .sum::<f64>()
        .abs()
}

/// Quality of a flat map measured per triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapDistortion {
    /// Area-weighted mean of the quasi-conformal error (ratio of the singular values of the
    /// map's Jacobian, 1 for a conformal triangle).
    pub quasi_conformal_mean: f64,
    pub quasi_conformal_max: f64,
    /// Triangles whose flat image has non-positive signed area.
    pub flipped_triangles: usize,
}

/// Quasi-conformal error and flipped triangles of a flat map of `mesh`.
pub fn map_distortion(mesh: &TriMesh, flat: &[DVec2]) -> MapDistortion {
    let (mut weighted, mut area_total, mut worst, mut flipped) = (0.0, 0.0, 1.0f64, 0usize);
    for (f, face) in mesh.faces.iter().enumerate() {
        let [p0, p1, p2] = mesh.face_corners(f);
        let (Some(&q0), Some(&q1), Some(&q2)) =
            (flat.get(face[0]), flat.get(face[1]), flat.get(face[2]))
        else {
            continue;
        };
        let (d1, d2) = (q1 - q0, q2 - q0);
        let signed = d1.perp_dot(d2);
        if signed <= 0.0 {
            flipped += 1;
            continue;
        }
        // The surface triangle in its own orthonormal frame.
        let e1 = (p1 - p0).normalize_or_zero();
        let normal = (p1 - p0).cross(p2 - p0);
        let e2 = normal.cross(p1 - p0).normalize_or_zero();
        let s1 = DVec2::new((p1 - p0).dot(e1), 0.0);
        let s2 = DVec2::new((p2 - p0).dot(e1), (p2 - p0).dot(e2));
        let area = 0.5 * normal.length();
        let qc = quasi_conformal_ratio(s1, s2, d1, d2);
        weighted += qc * area;
        area_total += area;
        worst = worst.max(qc);
    }
    MapDistortion {
        quasi_conformal_mean: if area_total > 0.0 {
            weighted / area_total
        } else {
            1.0
        },
        quasi_conformal_max: worst,
        flipped_triangles: flipped,
    }
}

/// sigma_max / sigma_min of the linear map taking the edge vectors (s1, s2) to (d1, d2).
fn quasi_conformal_ratio(s1: DVec2, s2: DVec2, d1: DVec2, d2: DVec2) -> f64 {
    let source = glam::DMat2::from_cols(s1, s2);
    let target = glam::DMat2::from_cols(d1, d2);
    let j = target * source.inverse();
    let frobenius_sq = j.x_axis.length_squared() + j.y_axis.length_squared();
    let det = j.determinant().abs();
    let disc = (frobenius_sq * frobenius_sq - 4.0 * det * det)
        .max(0.0)
        .sqrt();
    let (big, small) = (
        ((frobenius_sq + disc) / 2.0).sqrt(),
        ((frobenius_sq - disc) / 2.0).max(0.0).sqrt(),
    );
    if small > 0.0 {
        big / small
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;
    use crate::mesh::operators::tests::{fixture_meshes, test_obj};
    use crate::mesh::topology::topology;

    fn flatten(mesh: &TriMesh) -> Flattening {
        boundary_first_flattening(mesh, &topology(mesh).unwrap(), &Monitor::silent()).unwrap()
    }

    #[test]
    fn no_flipped_triangles_and_near_conformal_on_every_disk() {
        let mut meshes = fixture_meshes();
        for name in ["face.obj", "cowhead.obj"] {
            meshes.push((name.to_string(), test_obj(name)));
        }
        for (name, mesh) in meshes {
            let flat = flatten(&mesh);
            let d = map_distortion(&mesh, &flat.positions);
            eprintln!("{name}: {d:?}");
            assert_eq!(d.flipped_triangles, 0, "{name}");
            assert!(d.quasi_conformal_mean < 1.1, "{name}: {d:?}");
        }
    }

    #[test]
    fn flat_disk_maps_to_itself_with_zero_scale() {
        let mesh = corpus::flat_disk(1.0, 6);
        let flat = flatten(&mesh);
        assert!(flat.log_scale.iter().all(|u| u.abs() < 1e-10));
        // The map is a rigid motion: edge lengths are kept.
        for &[a, b, _] in &mesh.faces {
            let l3 = (mesh.positions[a] - mesh.positions[b]).length();
            let l2 = (flat.positions[a] - flat.positions[b]).length();
            assert!((l3 - l2).abs() < 1e-9, "{l3} vs {l2}");
        }
    }

    #[test]
    fn sphere_cap_scale_matches_stereographic_projection() {
        let (radius, half_angle) = (1.5, 1.2);
        // The stereographic projection scales lengths by 2 / (1 + cos theta) at polar angle theta.
        let errors: Vec<f64> = [6, 12, 24]
            .iter()
            .map(|&rings| {
                let mesh = corpus::sphere_cap(radius, half_angle, rings);
                let flat = flatten(&mesh);
                let analytic: Vec<f64> = mesh
                    .positions
                    .iter()
                    .map(|p| (2.0 / (1.0 + (p.z / radius).clamp(-1.0, 1.0))).ln())
                    .collect();
                let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
                let (mu, ma) = (mean(&flat.log_scale), mean(&analytic));
                flat.log_scale
                    .iter()
                    .zip(&analytic)
                    .map(|(u, a)| ((u - mu) - (a - ma)).abs())
                    .fold(0.0, f64::max)
            })
            .collect();
        let range = (2.0 / (1.0 + half_angle.cos())).ln();
        assert!(errors[0] < 0.05 * range, "{errors:?}");
        assert!(errors[1] < errors[0] && errors[2] < errors[1], "{errors:?}");
    }

    #[test]
    fn closed_boundary_curve_closes_a_square_with_one_long_edge() {
        // Edge 3 runs along -y back to the start; the polygon closes exactly when vertex 3 lies
        // on the positive y axis.
        let turning = [std::f64::consts::FRAC_PI_2; 4];
        let curve = closed_boundary_curve(&turning, &[1.0, 1.0, 1.0, 1.5]);
        assert!(curve[3].x.abs() < 1e-12 && curve[3].y > 0.0, "{curve:?}");
        // Already closed input is left alone.
        let curve = closed_boundary_curve(&turning, &[1.0, 2.0, 1.0, 2.0]);
        assert!(
            (curve[2] - DVec2::new(1.0, 2.0)).length() < 1e-12,
            "{curve:?}"
        );
    }

    #[test]
    fn cancellation_stops_the_flattening() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let monitor = Monitor::new(&|_| {}, &flag);
        let mesh = corpus::sphere_cap(1.0, 1.0, 4);
        let result = boundary_first_flattening(&mesh, &topology(&mesh).unwrap(), &monitor);
        assert!(matches!(result, Err(Stop::Cancelled(_))));
    }

    #[test]
    fn rejects_a_surface_that_is_not_a_disk() {
        let mesh = test_obj("punctured-torus.obj");
        let result =
            boundary_first_flattening(&mesh, &topology(&mesh).unwrap(), &Monitor::silent());
        assert!(
            matches!(result, Err(Stop::Failed(FlattenError::NotADisk { .. }))),
            "{result:?}"
        );
    }
}
