//! Discrete differential operators on triangle meshes: cotan Laplacian, mixed-area mass, normals and curvatures.

use crate::mesh::TriMesh;
use crate::mesh::topology::Topology;
use faer::Mat;
use faer::sparse::{SparseColMat, Triplet};
use glam::DVec3;
use std::f64::consts::PI;

/// Marks a vertex that is not part of a Laplacian block (see `cotan_laplacian_block`).
pub const NOT_IN_BLOCK: usize = usize::MAX;

/// The interior angle at each corner of each face, in radians: `angles[f][i]` is the angle at
/// vertex `faces[f][i]`. Computed with `atan2(|a x b|, a . b)`, which stays accurate for
/// angles near 0 and pi where `acos` loses precision.
pub fn corner_angles(mesh: &TriMesh) -> Vec<[f64; 3]> {
    (0..mesh.n_faces())
        .map(|f| {
            let p = mesh.face_corners(f);
            std::array::from_fn(|i| {
                let (a, b) = (p[(i + 1) % 3] - p[i], p[(i + 2) % 3] - p[i]);
                a.cross(b).length().atan2(a.dot(b))
            })
        })
        .collect()
}

/// The cotangent of each corner angle, `cot[f][i]` at vertex `faces[f][i]`. A degenerate face
/// (zero area) contributes zero instead of an infinite weight.
pub fn corner_cotangents(mesh: &TriMesh) -> Vec<[f64; 3]> {
    (0..mesh.n_faces())
        .map(|f| {
            let p = mesh.face_corners(f);
            std::array::from_fn(|i| {
                let (a, b) = (p[(i + 1) % 3] - p[i], p[(i + 2) % 3] - p[i]);
                let sin_scaled = a.cross(b).length();
                if sin_scaled > 0.0 {
                    a.dot(b) / sin_scaled
                } else {
                    0.0
                }
            })
        })
        .collect()
}

/// The cotan Laplacian in the positive semi-definite convention of Boundary First Flattening:
/// `L[i][j] = -(cot a + cot b) / 2` for an edge (i, j) with opposite angles a and b (one angle on
/// the boundary), and `L[i][i] = -sum_j L[i][j]`. Integrated: `(L f)_i` approximates
/// `-integral of (Laplace-Beltrami f)` over the dual cell of vertex i.
///
/// The sparsity pattern holds every edge and every diagonal entry, even where a weight happens
/// to be zero, so the number of stored entries is `n_vertices + 2 n_edges`.
pub fn cotan_laplacian(mesh: &TriMesh) -> SparseColMat<usize, f64> {
    let n = mesh.n_vertices();
    let identity: Vec<usize> = (0..n).collect();
    cotan_laplacian_block(mesh, &identity, n, 1.0, &[])
}

/// A principal block of `diag(diagonal_add) + scale * L`, with `L` the cotan Laplacian.
///
/// `local_index[v]` is the row of vertex `v` in the block, or `NOT_IN_BLOCK`; `n_local` is the
/// block size; `diagonal_add` is indexed by block row and may be empty. Entries coupling a
/// block vertex to a vertex outside the block are dropped, but they still count in the block's
/// diagonal, which is what a Dirichlet problem with the outside vertices fixed needs.
pub fn cotan_laplacian_block(
    mesh: &TriMesh,
    local_index: &[usize],
    n_local: usize,
    scale: f64,
    diagonal_add: &[f64],
) -> SparseColMat<usize, f64> {
    let cot = corner_cotangents(mesh);
    let local = |v: usize| local_index.get(v).copied().unwrap_or(NOT_IN_BLOCK);
    // The diagonal is summed here so that the triplet sort only sees the off-diagonal entries.
    let mut diagonal = vec![0.0; n_local];
    for (k, &d) in diagonal_add.iter().enumerate().take(n_local) {
        diagonal[k] = d;
    }
    let mut triplets = Vec::with_capacity(6 * mesh.n_faces() + n_local);
    for (face, cots) in mesh.faces.iter().zip(&cot) {
        for i in 0..3 {
            let (a, b) = (face[(i + 1) % 3], face[(i + 2) % 3]);
            let w = 0.5 * scale * cots[i];
            let (la, lb) = (local(a), local(b));
            for l in [la, lb] {
                if let Some(d) = diagonal.get_mut(l) {
                    *d += w;
                }
            }
            if la != NOT_IN_BLOCK && lb != NOT_IN_BLOCK {
                triplets.push(Triplet::new(la, lb, -w));
                triplets.push(Triplet::new(lb, la, -w));
            }
        }
    }
    triplets.extend(
        diagonal
            .iter()
            .enumerate()
            .map(|(k, &d)| Triplet::new(k, k, d)),
    );
    // Every index pushed above comes from `local_index` or the diagonal loop, both below
    // `n_local` by the caller's contract, so only allocation failure could make this fail.
    SparseColMat::try_new_from_triplets(n_local, n_local, &triplets)
        .expect("cotan Laplacian block: indices are below n_local by construction")
}

/// `L * values` for a dense matrix of values (one row per vertex), with faer's sparse product.
pub fn laplacian_times(laplacian: &SparseColMat<usize, f64>, values: &Mat<f64>) -> Mat<f64> {
    let mut out = Mat::zeros(laplacian.nrows(), values.ncols());
    faer::sparse::linalg::matmul::sparse_dense_matmul(
        out.as_mut(),
        faer::Accum::Replace,
        laplacian.as_ref(),
        values.as_ref(),
        1.0,
        faer::Par::Seq,
    );
    out
}

/// Vertex positions as an n by 3 dense matrix.
pub fn positions_matrix(mesh: &TriMesh) -> Mat<f64> {
    Mat::from_fn(mesh.n_vertices(), 3, |i, j| mesh.positions[i][j])
}

/// The mixed Voronoi area of each vertex (Meyer, Desbrun, Schroeder and Barr 2003), the
/// diagonal of the lumped mass matrix. In a non-obtuse triangle each corner gets its Voronoi
/// share; in an obtuse triangle the obtuse corner gets half the area and the others a quarter,
/// so the areas are positive and sum to the total surface area.
pub fn mixed_area_mass(mesh: &TriMesh) -> Vec<f64> {
    let mut mass = vec![0.0; mesh.n_vertices()];
    let cot = corner_cotangents(mesh);
    for (f, face) in mesh.faces.iter().enumerate() {
        let p = mesh.face_corners(f);
        let area = mesh.face_area(f);
        let obtuse = (0..3).find(|&i| (p[(i + 1) % 3] - p[i]).dot(p[(i + 2) % 3] - p[i]) < 0.0);
        for i in 0..3 {
            let share = match obtuse {
                None => {
                    // Corner i is bounded by the edges to j and k; each edge's Voronoi part is
                    // |e|^2 cot(opposite angle) / 8.
                    let (j, k) = ((i + 1) % 3, (i + 2) % 3);
                    ((p[j] - p[i]).length_squared() * cot[f][k]
                        + (p[k] - p[i]).length_squared() * cot[f][j])
                        / 8.0
                }
                Some(o) if o == i => area / 2.0,
                Some(_) => area / 4.0,
            };
            mass[face[i]] += share;
        }
    }
    mass
}

/// Unit vertex normals weighted by the corner angle of each incident face (Thürmer and Wüthrich
/// 1998), which does not depend on how a fan is split into triangles. Zero for a vertex without
/// faces.
pub fn vertex_normals(mesh: &TriMesh) -> Vec<DVec3> {
    let angles = corner_angles(mesh);
    let mut normals = vec![DVec3::ZERO; mesh.n_vertices()];
    for (f, face) in mesh.faces.iter().enumerate() {
        let n = mesh.face_normal_scaled(f).normalize_or_zero();
        for i in 0..3 {
            normals[face[i]] += angles[f][i] * n;
        }
    }
    normals.iter().map(|n| n.normalize_or_zero()).collect()
}

/// Signed mean curvature per vertex, `H = (L x) . n / (2 A)` with the cotan Laplacian `L`, the
/// mixed area `A` and the angle-weighted normal `n`: the mean curvature normal projected on the
/// normal, so a sphere with outward normals has `H = +1/r`.
///
/// At a boundary vertex the cotan formula sees only part of the one-ring and does not
/// approximate H. There the value is defined as the mean of H over the vertex's interior
/// neighbours (0 if it has none), a smooth extrapolation that keeps boundary values out of the
/// way of the curvature sign tests; statistics and the repair use interior vertices only.
pub fn mean_curvature_signed(
    mesh: &TriMesh,
    topology: &Topology,
    laplacian: &SparseColMat<usize, f64>,
    mass: &[f64],
) -> Vec<f64> {
    let n = mesh.n_vertices();
    let lx = laplacian_times(laplacian, &positions_matrix(mesh));
    let normals = vertex_normals(mesh);
    let boundary = topology.boundary_vertex_flags(n);
    let mut h: Vec<f64> = (0..n)
        .map(|i| {
            let mean_curvature_normal = DVec3::new(lx[(i, 0)], lx[(i, 1)], lx[(i, 2)]);
            let area = mass.get(i).copied().unwrap_or(0.0);
            if boundary[i] || area <= 0.0 {
                0.0
            } else {
                mean_curvature_normal.dot(normals[i]) / (2.0 * area)
            }
        })
        .collect();
    let mut sum = vec![0.0; n];
    let mut count = vec![0usize; n];
    for &[a, b] in &topology.edges {
        for (from, to) in [(a, b), (b, a)] {
            if boundary[to] && !boundary[from] {
                sum[to] += h[from];
                count[to] += 1;
            }
        }
    }
    for v in 0..n {
        if boundary[v] && count[v] > 0 {
            h[v] = sum[v] / count[v] as f64;
        }
    }
    h
}

/// Integrated Gaussian curvature per vertex: the angle defect `2 pi - sum of angles` at an
/// interior vertex and the geodesic turning angle `pi - sum of angles` at a boundary vertex, so
/// that the total is exactly `2 pi chi` (discrete Gauss-Bonnet). Divide by the vertex area for a
/// pointwise value.
pub fn gaussian_curvature(mesh: &TriMesh, topology: &Topology) -> Vec<f64> {
    let n = mesh.n_vertices();
    let boundary = topology.boundary_vertex_flags(n);
    let mut angle_sum = vec![0.0; n];
    for (face, angles) in mesh.faces.iter().zip(corner_angles(mesh)) {
        for i in 0..3 {
            angle_sum[face[i]] += angles[i];
        }
    }
    (0..n)
        .map(|v| {
            if boundary[v] {
                PI - angle_sum[v]
            } else {
                2.0 * PI - angle_sum[v]
            }
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::corpus;
    use crate::mesh::topology::topology;

    /// A small deterministic generator for test vectors (xorshift), so tests need no extra crate.
    pub(crate) fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            })
            .collect()
    }

    /// Reads the `v` and `f` lines of an OBJ file (test only; the real reader lives in `io`).
    pub(crate) fn test_obj(name: &str) -> TriMesh {
        let path = format!("{}/tests/data/meshes/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(path).unwrap();
        let mut mesh = TriMesh::default();
        for line in text.lines() {
            let mut it = line.split_whitespace();
            match it.next() {
                Some("v") => {
                    let c: Vec<f64> = it.take(3).map(|s| s.parse().unwrap()).collect();
                    mesh.positions.push(DVec3::new(c[0], c[1], c[2]));
                }
                Some("f") => {
                    let c: Vec<usize> = it
                        .map(|s| s.split('/').next().unwrap().parse::<usize>().unwrap() - 1)
                        .collect();
                    mesh.faces.push([c[0], c[1], c[2]]);
                }
                _ => {}
            }
        }
        mesh
    }

    pub(crate) fn fixture_meshes() -> Vec<(String, TriMesh)> {
        let mut meshes = vec![
            ("flat_disk".to_string(), corpus::flat_disk(1.0, 6)),
            ("sphere_cap".to_string(), corpus::sphere_cap(1.0, 1.0, 8)),
            (
                "paraboloid".to_string(),
                corpus::paraboloid_dome(1.0, 0.5, 8),
            ),
            ("saddle".to_string(), corpus::saddle(1.0, 1.0, 8)),
            ("two_bump".to_string(), corpus::two_bump_dome(2.0, 10)),
            (
                "cylinder".to_string(),
                corpus::cylinder_patch(1.0, 1.5, 2.0, 10),
            ),
            ("enneper".to_string(), corpus::enneper_patch(0.8, 8)),
        ];
        for name in ["hemisphere.obj", "spothead.obj"] {
            meshes.push((name.to_string(), test_obj(name)));
        }
        meshes
    }

    fn interior_max_error(mesh: &TriMesh, exact: f64) -> f64 {
        let topo = topology(mesh).unwrap();
        let h = mean_curvature_signed(mesh, &topo, &cotan_laplacian(mesh), &mixed_area_mass(mesh));
        let boundary = topo.boundary_vertex_flags(mesh.n_vertices());
        (0..mesh.n_vertices())
            .filter(|&v| !boundary[v])
            .map(|v| (h[v] - exact).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn laplacian_is_symmetric_with_zero_row_sums_and_positive_semidefinite() {
        for (name, mesh) in fixture_meshes() {
            let topo = topology(&mesh).unwrap();
            let l = cotan_laplacian(&mesh);
            assert_eq!(
                l.compute_nnz(),
                mesh.n_vertices() + 2 * topo.n_edges(),
                "{name}"
            );
            let scale = l.val().iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let n = mesh.n_vertices();
            let mut row_sums = vec![0.0; n];
            let (col_ptr, row_idx, val) = (l.symbolic().col_ptr(), l.symbolic().row_idx(), l.val());
            for j in 0..n {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    let i = row_idx[k];
                    row_sums[i] += val[k];
                    let transposed = *l.get(j, i).unwrap();
                    assert!(
                        (transposed - val[k]).abs() <= 1e-14 * scale,
                        "{name}: not symmetric at ({i}, {j})"
                    );
                }
            }
            assert!(
                row_sums.iter().all(|s| s.abs() < 1e-12 * scale),
                "{name}: row sums"
            );
            for seed in 0..5 {
                let random = pseudo_random(n, seed);
                let x = Mat::from_fn(n, 1, |i, _| random[i]);
                let lx = laplacian_times(&l, &x);
                let energy: f64 = (0..n).map(|i| x[(i, 0)] * lx[(i, 0)]).sum();
                assert!(energy >= 0.0, "{name}: x^T L x = {energy}");
            }
        }
    }

    #[test]
    fn mixed_areas_are_positive_and_sum_to_the_area() {
        for (name, mesh) in fixture_meshes() {
            let mass = mixed_area_mass(&mesh);
            assert!(mass.iter().all(|&a| a > 0.0), "{name}");
            let total: f64 = mass.iter().sum();
            assert!(
                (total - mesh.total_area()).abs() < 1e-12 * mesh.total_area(),
                "{name}"
            );
        }
    }

    #[test]
    fn gauss_bonnet_holds_exactly() {
        for (name, mesh) in fixture_meshes() {
            let topo = topology(&mesh).unwrap();
            let total: f64 = gaussian_curvature(&mesh, &topo).iter().sum();
            let expected = 2.0 * PI * topo.euler_characteristic() as f64;
            assert!(
                (total - expected).abs() < 1e-9,
                "{name}: {total} vs {expected}"
            );
        }
    }

    #[test]
    fn normals_point_outward_on_a_sphere_cap() {
        let mesh = corpus::sphere_cap(2.0, 1.0, 6);
        for (p, n) in mesh.positions.iter().zip(vertex_normals(&mesh)) {
            assert!((n.length() - 1.0).abs() < 1e-12);
            assert!(n.dot(p.normalize()) > 0.99);
        }
    }

    #[test]
    fn sphere_cap_mean_curvature_converges_to_one_over_radius() {
        let radius = 2.0;
        let errors: Vec<f64> = [6, 12, 24]
            .iter()
            .map(|&r| interior_max_error(&corpus::sphere_cap(radius, 1.2, r), 1.0 / radius))
            .collect();
        assert!(errors[0] < 0.1 / radius, "{errors:?}");
        assert!(errors[1] < errors[0] && errors[2] < errors[1], "{errors:?}");
        // Flipping the faces flips the sign.
        let mesh = corpus::sphere_cap(radius, 1.2, 6).flipped();
        assert!(interior_max_error(&mesh, -1.0 / radius) < errors[0] * 1.0001);
    }

    #[test]
    fn cylinder_mean_curvature_is_one_over_twice_the_radius() {
        // The grid is uniform in angle and length with alternating diagonals, and on it the
        // cotan formula is exact up to rounding at every resolution.
        let radius = 1.5;
        for n in [6, 12, 24] {
            let error =
                interior_max_error(&corpus::cylinder_patch(radius, 1.5, 2.0, n), 0.5 / radius);
            assert!(error < 1e-9 / radius, "n = {n}: {error}");
        }
    }

    #[test]
    fn enneper_mean_curvature_vanishes_under_refinement() {
        // The cotan mean curvature is not pointwise convergent on irregular meshes (a few
        // vertices where the rings are stitched keep an O(1) error), so this measures the
        // area-weighted root mean square over the interior.
        let rms: Vec<f64> = [6, 12, 24]
            .iter()
            .map(|&rings| {
                let mesh = corpus::enneper_patch(0.8, rings);
                let topo = topology(&mesh).unwrap();
                let mass = mixed_area_mass(&mesh);
                let h = mean_curvature_signed(&mesh, &topo, &cotan_laplacian(&mesh), &mass);
                let boundary = topo.boundary_vertex_flags(mesh.n_vertices());
                let interior = (0..mesh.n_vertices()).filter(|&v| !boundary[v]);
                let (sum, area) = interior.fold((0.0, 0.0), |(s, a), v| {
                    (s + h[v] * h[v] * mass[v], a + mass[v])
                });
                (sum / area).sqrt()
            })
            .collect();
        assert!(rms[1] < rms[0] && rms[2] < rms[1], "{rms:?}");
        // Enneper's principal curvatures at parameter radius 0.8 are about 1; H must be small next to that.
        assert!(rms[2] < 0.05, "{rms:?}");
    }
}
