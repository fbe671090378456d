//! Conformal flattening of an annulus (a tube) to a periodic strip: the flat metric's rotation once around the tube is removed, so going around is a pure translation, the period.
//!
//! Conventions as in `flatten`: u is the log conformal scale (flat length = e^u surface
//! length), L the positive semi-definite cotan Laplacian, K the angle defect inside and k the
//! turning angle on the rims. The rims are the two boundary loops, B1 (through the lowest
//! vertex index) and B2.
//!
//! 1. The log scale. `TubeEnds::KeepLength` (the default): u = u_D + c phi, with
//!    (L u_D)_I = -K_I and u_D = 0 on both rims, phi harmonic with phi = 0 on B1 and 1 on B2,
//!    and c chosen so that the flat rim B1 turns by exactly 0 once around (the rotation of the
//!    flat metric around the tube is the sum of k~ = k + (L u) over B1, linear in c).
//!    `TubeEnds::Straight`: k~ = 0 on both rims, the Neumann problem (L u) = -K inside and
//!    -k on the rims with one vertex pinned; it is solvable because the angle defects and
//!    turning angles sum to 2 pi chi = 0.
//! 2. The rims. B1 is developed from the start of the cut with turning k~ and lengths e^u l;
//!    its end minus its start is the period T. B2 is developed the same way, turned so that
//!    its own period is parallel to T (both are the one holonomy translation), and its lengths
//!    changed by the least amount that makes its period exactly T.
//! 3. The interior. The annulus is cut along the shortest edge path from B1 to B2; the faces
//!    on one side of the cut see the cut vertices shifted by T. The coordinates then solve a
//!    Dirichlet problem on the uncut mesh (the same factorisation as u) whose right-hand side
//!    carries the jump, so the cut vertices are free like any interior vertex. The one free
//!    placement left, B2's translation relative to B1, minimises the conformal energy
//!    (Dirichlet energy minus area), which is quadratic in it and zero for a conformal map:
//!    a 2 by 2 solve on one more harmonic function (phi again).
//!
//! On an exactly developable tube (a straight cylinder of congruent triangles) every step is
//! exact: u = 0, the rims are straight, and the map is an isometry to rounding.

use crate::analysis::flatten::{
    FactorisationError, InteriorCholesky, InteriorLaplacian, interior_laplacian,
};
use crate::input::tube::TubeEnds;
use crate::mesh::TriMesh;
use crate::mesh::operators::{
    NOT_IN_BLOCK, corner_cotangents, cotan_laplacian, cotan_laplacian_block, gaussian_curvature,
    laplacian_times,
};
use crate::mesh::topology::{DisjointSets, NO_FACE, Topology};
use crate::progress::{Monitor, Stage, StageError, Stop};
use faer::Mat;
use faer::sparse::SparseColMat;
use glam::{DVec2, DVec3};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// The flat periodic strip of an annulus.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriodicFlattening {
    pub ends: TubeEnds,
    /// The annulus cut open along `cut_path` into a disk: the input vertices first, then one
    /// copy of each cut-path vertex, used by the faces on the side where the cut vertices are
    /// shifted by the period.
    pub cut_mesh: TriMesh,
    /// The input vertex of each cut-mesh vertex.
    pub cut_original: Vec<usize>,
    /// Flat position of each cut-mesh vertex; the period points along +x and the first rim
    /// starts at the origin, with the strip above it.
    pub positions: Vec<DVec2>,
    /// Log conformal scale per input vertex.
    pub log_scale: Vec<f64>,
    /// The translation once around the tube: a cut-mesh copy sits at its vertex plus this.
    pub period: DVec2,
    /// Input vertices of the cut, from the first rim to the second.
    pub cut_path: Vec<usize>,
    /// The two rims as vertex loops (interior on the left), the first through vertex
    /// `cut_path[0]`.
    pub rims: [Vec<usize>; 2],
    /// Turning of the flat first rim once around after the solve (0 up to rounding).
    pub rotation_around: f64,
    /// The constant c of `KeepLength` (the log scale on the second rim), 0 for `Straight`.
    pub second_rim_log_scale: f64,
}

/// Why an annulus could not be flattened.
#[derive(Debug, thiserror::Error)]
pub enum PeriodicFlattenError {
    #[error(
        "the surface is not a tube: it has {boundary_loops} boundary loops and Euler characteristic {euler_characteristic} (a tube has 2 and 0)"
    )]
    NotAnAnnulus {
        boundary_loops: usize,
        euler_characteristic: i64,
    },
    #[error("no edge path joins the two rims of the tube")]
    NoCut,
    #[error(
        "the cut from rim to rim does not split the faces around vertex {vertex} into two sides; the mesh is not a clean annulus there"
    )]
    CutSides { vertex: usize },
    #[error(
        "the flat metric cannot be closed around the tube: the harmonic function between the rims has no flux through the first rim"
    )]
    NoFlux,
    #[error(
        "the cotan Laplacian of the tube could not be factored ({reason}); the mesh probably has degenerate or badly shaped triangles"
    )]
    Factorisation { reason: String },
    #[error(
        "the flattening of the tube produced non-finite coordinates; the mesh probably has degenerate triangles"
    )]
    NonFinite,
}

impl From<FactorisationError> for PeriodicFlattenError {
    fn from(e: FactorisationError) -> Self {
        PeriodicFlattenError::Factorisation { reason: e.reason }
    }
}

impl StageError for PeriodicFlattenError {
    fn code(&self) -> &'static str {
        "flattening_failed"
    }
}

/// Fails unless the surface is a topological annulus.
pub fn require_annulus(topology: &Topology) -> Result<(), PeriodicFlattenError> {
    let (loops, chi) = (
        topology.boundary_loops.len(),
        topology.euler_characteristic(),
    );
    if loops == 2 && chi == 0 {
        Ok(())
    } else {
        Err(PeriodicFlattenError::NotAnAnnulus {
            boundary_loops: loops,
            euler_characteristic: chi,
        })
    }
}

#[derive(Clone, Copy, PartialEq)]
struct Queued(f64, usize);

impl Eq for Queued {}

impl Ord for Queued {
    // Smallest distance first, then the smallest vertex: a deterministic Dijkstra.
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The shortest edge path (3D lengths) from any vertex of `from` to any vertex of `to`
/// through no vertex that `blocked` marks (empty: none), as vertices from the `from` end.
pub fn shortest_path_between(
    mesh: &TriMesh,
    topology: &Topology,
    from: &[usize],
    to: &[usize],
    blocked: &[bool],
) -> Option<Vec<usize>> {
    let n = mesh.n_vertices();
    let mut neighbours: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for &[a, b] in &topology.edges {
        let l = (mesh.positions[a] - mesh.positions[b]).length();
        neighbours[a].push((b, l));
        neighbours[b].push((a, l));
    }
    let mut is_target = vec![false; n];
    for &v in to {
        is_target[v] = true;
    }
    let mut distance = vec![f64::INFINITY; n];
    let mut parent = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    for &v in from {
        distance[v] = 0.0;
        heap.push(Queued(0.0, v));
    }
    while let Some(Queued(d, v)) = heap.pop() {
        if d > distance[v] {
            continue;
        }
        if is_target[v] {
            let mut path = vec![v];
            let mut w = v;
            while parent[w] != usize::MAX {
                w = parent[w];
                path.push(w);
            }
            path.reverse();
            return Some(path);
        }
        for &(w, l) in &neighbours[v] {
            if blocked.get(w).copied().unwrap_or(false) {
                continue;
            }
            let dw = d + l;
            if dw < distance[w] {
                distance[w] = dw;
                parent[w] = v;
                heap.push(Queued(dw, w));
            }
        }
    }
    None
}

/// True when face `f` runs through a then b.
fn has_directed_edge(face: [usize; 3], a: usize, b: usize) -> bool {
    (0..3).any(|i| face[i] == a && face[(i + 1) % 3] == b)
}

fn edge_of(topology: &Topology, a: usize, b: usize) -> Option<usize> {
    topology.edges.binary_search(&[a.min(b), a.max(b)]).ok()
}

/// The face holding the directed edge a -> b, if any.
fn face_with_directed_edge(
    mesh: &TriMesh,
    topology: &Topology,
    a: usize,
    b: usize,
) -> Option<usize> {
    let e = edge_of(topology, a, b)?;
    topology.edge_faces[e]
        .into_iter()
        .filter(|&f| f != NO_FACE)
        .find(|&f| has_directed_edge(mesh.faces[f], a, b))
}

/// Per face and corner, 1 where the corner is a cut vertex seen from the side of the cut
/// where it is shifted by the period, else 0. The shifted side is the one holding the last
/// edge of the first rim into the cut's start, so that the first rim, developed from the
/// start of the cut, ends at the start plus the period.
fn cut_shifts(
    mesh: &TriMesh,
    topology: &Topology,
    path: &[usize],
    first_rim: &[usize],
) -> Result<Vec<[u8; 3]>, PeriodicFlattenError> {
    let n_faces = mesh.n_faces();
    let mut is_cut_edge = vec![false; topology.n_edges()];
    for w in path.windows(2) {
        if let Some(e) = edge_of(topology, w[0], w[1]) {
            is_cut_edge[e] = true;
        }
    }
    let mut vertex_faces: Vec<Vec<usize>> = vec![Vec::new(); mesh.n_vertices()];
    for (f, face) in mesh.faces.iter().enumerate() {
        for &v in face {
            vertex_faces[v].push(f);
        }
    }
    let mut sets = DisjointSets::new(n_faces);
    // The side of each (cut vertex, face): true on the left of the cut's direction.
    let mut left: Vec<Vec<(usize, bool)>> = vec![Vec::new(); path.len()];
    for (i, &v) in path.iter().enumerate() {
        for &f in &vertex_faces[v] {
            for &w in &mesh.faces[f] {
                if w == v {
                    continue;
                }
                let Some(e) = edge_of(topology, v, w) else {
                    continue;
                };
                let [f1, f2] = topology.edge_faces[e];
                if !is_cut_edge[e] && f2 != NO_FACE {
                    sets.union(f1, f2);
                }
            }
        }
        // The face left of the cut at v: left of the edge leaving v, or of the edge arriving.
        let reference = if i + 1 < path.len() {
            face_with_directed_edge(mesh, topology, v, path[i + 1])
        } else {
            face_with_directed_edge(mesh, topology, path[i - 1], v)
        }
        .ok_or(PeriodicFlattenError::CutSides { vertex: v })?;
        let root = sets.root(reference);
        let mut roots: Vec<usize> = vertex_faces[v].iter().map(|&f| sets.root(f)).collect();
        roots.sort_unstable();
        roots.dedup();
        if roots.len() != 2 {
            return Err(PeriodicFlattenError::CutSides { vertex: v });
        }
        for &f in &vertex_faces[v] {
            left[i].push((f, sets.root(f) == root));
        }
    }
    let start = path[0];
    let at = first_rim
        .iter()
        .position(|&v| v == start)
        .ok_or(PeriodicFlattenError::CutSides { vertex: start })?;
    let m = first_rim.len();
    let side_of = |f: usize| left[0].iter().find(|(g, _)| *g == f).map(|(_, l)| *l);
    let last_face = face_with_directed_edge(mesh, topology, first_rim[(at + m - 1) % m], start);
    let first_face = face_with_directed_edge(mesh, topology, start, first_rim[(at + 1) % m]);
    let (Some(shifted_is_left), Some(first_left)) =
        (last_face.and_then(side_of), first_face.and_then(side_of))
    else {
        return Err(PeriodicFlattenError::CutSides { vertex: start });
    };
    if shifted_is_left == first_left {
        return Err(PeriodicFlattenError::CutSides { vertex: start });
    }
    let mut shifts = vec![[0u8; 3]; n_faces];
    for (i, &v) in path.iter().enumerate() {
        for &(f, is_left) in &left[i] {
            if is_left == shifted_is_left {
                let k = mesh.faces[f].iter().position(|&w| w == v).unwrap_or(0);
                shifts[f][k] = 1;
            }
        }
    }
    Ok(shifts)
}

/// The polygonal line with turning angle `turning[i]` at vertex i (i >= 1) and edge lengths as
/// close as possible to `lengths` whose end minus start is `target`, starting at the origin
/// along `start_angle`; returns the `lengths.len() + 1` points.
///
/// The lengths change by the least amount in the norm `sum (l*_i - l_i)^2 / l_i`, the closure
/// of BFF generalised from a closed curve (target 0) to a period.
pub fn curve_with_displacement(
    turning: &[f64],
    lengths: &[f64],
    start_angle: f64,
    target: DVec2,
) -> Vec<DVec2> {
    let mut angle = start_angle;
    let tangents: Vec<DVec2> = (0..lengths.len())
        .map(|i| {
            if i > 0 {
                angle += turning[i];
            }
            DVec2::from_angle(angle)
        })
        .collect();
    let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
    let mut residual = target;
    for (t, &l) in tangents.iter().zip(lengths) {
        a11 += l * t.x * t.x;
        a12 += l * t.x * t.y;
        a22 += l * t.y * t.y;
        residual -= l * *t;
    }
    // A straight rim has all tangents parallel, so the normal matrix is singular across
    // them: a pseudo-inverse leaves that direction alone (no length change can move it).
    let lambda = symmetric_pseudo_inverse(a11, a12, a22, residual);
    let mut p = DVec2::ZERO;
    let mut points = Vec::with_capacity(lengths.len() + 1);
    points.push(p);
    for (t, &l) in tangents.iter().zip(lengths) {
        p += (l + l * t.dot(lambda)) * *t;
        points.push(p);
    }
    points
}

/// `A^+ b` for the symmetric positive semi-definite 2 by 2 matrix A = [[a11, a12], [a12, a22]],
/// with eigenvalues below 1e-9 of the largest treated as zero.
fn symmetric_pseudo_inverse(a11: f64, a12: f64, a22: f64, b: DVec2) -> DVec2 {
    let mean = 0.5 * (a11 + a22);
    let radius = (0.25 * (a11 - a22) * (a11 - a22) + a12 * a12).sqrt();
    let (big, small) = (mean + radius, mean - radius);
    if big.is_nan() || big <= 0.0 {
        return DVec2::ZERO;
    }
    // Eigenvector of the larger eigenvalue.
    let e = if radius > 0.0 {
        let angle = 0.5 * (2.0 * a12).atan2(a11 - a22);
        DVec2::from_angle(angle)
    } else {
        DVec2::X
    };
    let mut x = e * (e.dot(b) / big);
    if small > 1e-9 * big {
        let f = e.perp();
        x += f * (f.dot(b) / small);
    }
    x
}

/// The rim `rim` rotated to start at `start`.
fn rim_from(rim: &[usize], start: usize) -> Vec<usize> {
    let at = rim.iter().position(|&v| v == start).unwrap_or(0);
    rim[at..].iter().chain(&rim[..at]).copied().collect()
}

/// Turning angles and flat lengths of a rim walked from its first vertex.
fn rim_turning_and_lengths(
    mesh: &TriMesh,
    rim: &[usize],
    turning: &[f64],
    u: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let m = rim.len();
    let k = rim.iter().map(|&v| turning[v]).collect();
    let l = (0..m)
        .map(|i| {
            let (a, b) = (rim[i], rim[(i + 1) % m]);
            ((u[a] + u[b]) / 2.0).exp() * (mesh.positions[b] - mesh.positions[a]).length()
        })
        .collect();
    (k, l)
}

fn column(m: &Mat<f64>, c: usize) -> Vec<f64> {
    (0..m.nrows()).map(|r| m[(r, c)]).collect()
}

/// The log scale of `ends` and the rims' turning angles k + (L u) per vertex.
fn periodic_log_scale(
    mesh: &TriMesh,
    topology: &Topology,
    laplacian: &SparseColMat<usize, f64>,
    cholesky: &InteriorCholesky,
    phi: &Mat<f64>,
    ends: TubeEnds,
    pinned: usize,
) -> Result<(Vec<f64>, f64), PeriodicFlattenError> {
    let n = mesh.n_vertices();
    let curvature = gaussian_curvature(mesh, topology);
    let source = Mat::from_fn(n, 1, |v, _| -curvature[v]);
    match ends {
        TubeEnds::KeepLength => {
            let mut u = Mat::<f64>::zeros(n, 1);
            cholesky.solve_dirichlet(laplacian, &mut u, &source);
            let lu = laplacian_times(laplacian, &u);
            let lphi = laplacian_times(laplacian, phi);
            let first = &topology.boundary_loops[0];
            let rotation: f64 = first.iter().map(|&v| curvature[v] + lu[(v, 0)]).sum();
            let flux: f64 = first.iter().map(|&v| lphi[(v, 0)]).sum();
            if flux.is_nan() || flux == 0.0 {
                return Err(PeriodicFlattenError::NoFlux);
            }
            let c = -rotation / flux;
            Ok(((0..n).map(|v| u[(v, 0)] + c * phi[(v, 0)]).collect(), c))
        }
        TubeEnds::Straight => {
            // The full Laplacian less the pinned vertex's row and column is definite.
            let mut local_index = vec![NOT_IN_BLOCK; n];
            let mut unknowns = Vec::with_capacity(n - 1);
            for v in (0..n).filter(|&v| v != pinned) {
                local_index[v] = unknowns.len();
                unknowns.push(v);
            }
            let system = InteriorLaplacian {
                block: cotan_laplacian_block(mesh, &local_index, unknowns.len(), 1.0, &[]),
                interior: unknowns,
                local_index,
            };
            let symbolic = system.symbolic_cholesky()?;
            let pinned_cholesky = system.numeric_cholesky(symbolic)?;
            let mut u = Mat::<f64>::zeros(n, 1);
            pinned_cholesky.solve_dirichlet(laplacian, &mut u, &source);
            Ok(((0..n).map(|v| u[(v, 0)]).collect(), 0.0))
        }
    }
}

/// Flattens an annulus to a periodic strip (see the module documentation).
pub fn periodic_flattening(
    mesh: &TriMesh,
    topology: &Topology,
    ends: TubeEnds,
    monitor: &Monitor,
) -> Result<PeriodicFlattening, Stop<PeriodicFlattenError>> {
    require_annulus(topology)?;
    monitor.report(Stage::Flatten, 0.0, None, None);
    let n = mesh.n_vertices();
    let first_rim = topology.boundary_loops[0].clone();
    let second_rim = topology.boundary_loops[1].clone();
    let path = shortest_path_between(mesh, topology, &first_rim, &second_rim, &[])
        .ok_or(PeriodicFlattenError::NoCut)?;
    let shifts = cut_shifts(mesh, topology, &path, &first_rim)?;
    monitor.check()?;

    let laplacian = cotan_laplacian(mesh);
    let system = interior_laplacian(mesh, topology);
    let symbolic = system
        .symbolic_cholesky()
        .map_err(PeriodicFlattenError::from)?;
    monitor.check()?;
    let cholesky = system
        .numeric_cholesky(symbolic)
        .map_err(PeriodicFlattenError::from)?;
    monitor.report(Stage::Flatten, 0.4, None, None);

    // phi: harmonic, 0 on the first rim and 1 on the second.
    let mut phi = Mat::<f64>::zeros(n, 1);
    for &v in &second_rim {
        phi[(v, 0)] = 1.0;
    }
    cholesky.solve_dirichlet(&laplacian, &mut phi, &Mat::zeros(n, 1));
    let (u, second_rim_log_scale) =
        periodic_log_scale(mesh, topology, &laplacian, &cholesky, &phi, ends, path[0])?;
    monitor.check()?;
    monitor.report(Stage::Flatten, 0.6, None, None);

    let curvature = gaussian_curvature(mesh, topology);
    let u_mat = Mat::from_fn(n, 1, |v, _| u[v]);
    let lu = laplacian_times(&laplacian, &u_mat);
    let turning: Vec<f64> = (0..n).map(|v| curvature[v] + lu[(v, 0)]).collect();
    let rotation_around: f64 = first_rim.iter().map(|&v| turning[v]).sum();

    // The first rim from the start of the cut: its displacement is the period.
    let rim1 = rim_from(&first_rim, path[0]);
    let (k1, l1) = rim_turning_and_lengths(mesh, &rim1, &turning, &u);
    let mut walk1 = vec![DVec2::ZERO];
    let mut angle = 0.0;
    for i in 0..rim1.len() {
        if i > 0 {
            angle += k1[i];
        }
        let p = walk1[i] + l1[i] * DVec2::from_angle(angle);
        walk1.push(p);
    }
    let period = walk1[rim1.len()];

    // The second rim from the end of the cut, turned so that its period is parallel to the
    // first's and closed onto it exactly.
    let end = path[path.len() - 1];
    let rim2 = rim_from(&second_rim, end);
    let (k2, l2) = rim_turning_and_lengths(mesh, &rim2, &turning, &u);
    let m2 = rim2.len();
    let shift_at = |f: Option<usize>, v: usize| -> Option<f64> {
        let f = f?;
        let k = mesh.faces[f].iter().position(|&w| w == v)?;
        Some(f64::from(shifts[f][k]))
    };
    let first2 = shift_at(
        face_with_directed_edge(mesh, topology, end, rim2[1 % m2]),
        end,
    );
    let last2 = shift_at(
        face_with_directed_edge(mesh, topology, rim2[m2 - 1], end),
        end,
    );
    let (Some(sigma_first), Some(sigma_last)) = (first2, last2) else {
        return Err(PeriodicFlattenError::CutSides { vertex: end }.into());
    };
    if sigma_first == sigma_last {
        return Err(PeriodicFlattenError::CutSides { vertex: end }.into());
    }
    let target2 = (sigma_last - sigma_first) * period;
    let mut angle = 0.0;
    let mut own = DVec2::ZERO;
    for i in 0..m2 {
        if i > 0 {
            angle += k2[i];
        }
        own += l2[i] * DVec2::from_angle(angle);
    }
    let start_angle = target2.to_angle() - own.to_angle();
    let walk2 = curve_with_displacement(&k2, &l2, start_angle, target2);

    // Dirichlet data in the unshifted frame: a cut vertex's value is its walk point less
    // the shift of the wedge the walk starts from.
    let mut values = Mat::<f64>::zeros(n, 2);
    for (i, &v) in rim1.iter().enumerate() {
        values[(v, 0)] = walk1[i].x;
        values[(v, 1)] = walk1[i].y;
    }
    for (i, &v) in rim2.iter().enumerate() {
        let p = if i == 0 {
            walk2[0] - sigma_first * period
        } else {
            walk2[i]
        };
        values[(v, 0)] = p.x;
        values[(v, 1)] = p.y;
    }
    // The jump: (L X)_a = -sum over face edges (a, b) of w (sigma_a - sigma_b) T.
    let cot = corner_cotangents(mesh);
    let mut source = Mat::<f64>::zeros(n, 2);
    for (f, face) in mesh.faces.iter().enumerate() {
        for (i, &cot_i) in cot[f].iter().enumerate() {
            let (ia, ib) = ((i + 1) % 3, (i + 2) % 3);
            let ds = f64::from(shifts[f][ia]) - f64::from(shifts[f][ib]);
            if ds != 0.0 {
                let w = 0.5 * cot_i * ds;
                let (a, b) = (face[ia], face[ib]);
                source[(a, 0)] -= w * period.x;
                source[(a, 1)] -= w * period.y;
                source[(b, 0)] += w * period.x;
                source[(b, 1)] += w * period.y;
            }
        }
    }
    cholesky.solve_dirichlet(&laplacian, &mut values, &source);
    monitor.check()?;
    monitor.report(Stage::Flatten, 0.8, None, None);

    // B2's translation: the minimiser of Dirichlet energy minus area along X0 + phi t.
    let x0: Vec<DVec2> = (0..n)
        .map(|v| DVec2::new(values[(v, 0)], values[(v, 1)]))
        .collect();
    let phi_v = column(&phi, 0);
    let corner = |f: usize, k: usize| {
        let v = mesh.faces[f][k];
        x0[v] + f64::from(shifts[f][k]) * period
    };
    let (mut g_dirichlet, mut g_area, mut e) = (DVec2::ZERO, DVec2::ZERO, 0.0);
    for (f, face) in mesh.faces.iter().enumerate() {
        for (i, &cot_i) in cot[f].iter().enumerate() {
            let (ia, ib) = ((i + 1) % 3, (i + 2) % 3);
            let w = 0.5 * cot_i;
            let dphi = phi_v[face[ia]] - phi_v[face[ib]];
            g_dirichlet += w * dphi * (corner(f, ia) - corner(f, ib));
            e += w * dphi * dphi;
        }
        let (a, b) = (corner(f, 1) - corner(f, 0), corner(f, 2) - corner(f, 0));
        let (alpha, beta) = (
            phi_v[face[1]] - phi_v[face[0]],
            phi_v[face[2]] - phi_v[face[0]],
        );
        g_area += 0.5 * (beta * a.perp() - alpha * b.perp());
    }
    let offset = if e > 0.0 {
        (g_area - g_dirichlet) / e
    } else {
        DVec2::ZERO
    };
    let flat: Vec<DVec2> = (0..n).map(|v| x0[v] + phi_v[v] * offset).collect();

    // The cut mesh: copies of the cut vertices for the shifted side.
    let mut copy_of = vec![usize::MAX; n];
    let mut cut_original: Vec<usize> = (0..n).collect();
    for &v in &path {
        copy_of[v] = cut_original.len();
        cut_original.push(v);
    }
    let faces: Vec<[usize; 3]> = mesh
        .faces
        .iter()
        .enumerate()
        .map(|(f, face)| {
            std::array::from_fn(|k| {
                if shifts[f][k] == 1 {
                    copy_of[face[k]]
                } else {
                    face[k]
                }
            })
        })
        .collect();
    let positions3: Vec<DVec3> = cut_original.iter().map(|&v| mesh.positions[v]).collect();
    let turn = DVec2::from_angle(-period.to_angle());
    let positions: Vec<DVec2> = cut_original
        .iter()
        .enumerate()
        .map(|(c, &v)| {
            let p = if c >= n { flat[v] + period } else { flat[v] };
            turn.rotate(p)
        })
        .collect();
    let period = turn.rotate(period);
    if positions.iter().any(|p| !p.is_finite()) || u.iter().any(|x| !x.is_finite()) {
        return Err(PeriodicFlattenError::NonFinite.into());
    }
    monitor.report(Stage::Flatten, 1.0, None, None);
    Ok(PeriodicFlattening {
        ends,
        cut_mesh: TriMesh::new(positions3, faces),
        cut_original,
        positions,
        log_scale: u,
        period,
        cut_path: path,
        rims: [rim1, rim2],
        rotation_around,
        second_rim_log_scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::feasibility::scale_verdict;
    use crate::analysis::flatten::map_distortion;
    use crate::input::tube;
    use crate::mesh::topology::topology;
    use std::f64::consts::PI;

    fn flatten(mesh: &TriMesh, ends: TubeEnds) -> PeriodicFlattening {
        periodic_flattening(mesh, &topology(mesh).unwrap(), ends, &Monitor::silent()).unwrap()
    }

    fn edge_error(flat: &PeriodicFlattening) -> f64 {
        let m = &flat.cut_mesh;
        let mut worst: f64 = 0.0;
        for face in &m.faces {
            for k in 0..3 {
                let (a, b) = (face[k], face[(k + 1) % 3]);
                let l3 = (m.positions[a] - m.positions[b]).length();
                let l2 = (flat.positions[a] - flat.positions[b]).length();
                worst = worst.max((l3 - l2).abs());
            }
        }
        worst
    }

    #[test]
    fn a_straight_cylinder_is_an_isometry_with_the_ring_polygon_as_period() {
        let (r, n) = (1.5, 20);
        let mesh = tube::cylinder(r, 6.0, n);
        for ends in [TubeEnds::KeepLength, TubeEnds::Straight] {
            let flat = flatten(&mesh, ends);
            let u_max = flat.log_scale.iter().fold(0.0f64, |m, u| m.max(u.abs()));
            eprintln!(
                "{ends:?}: max|u| {u_max:e}, rotation {:e}, c {:e}, edge error {:e}, period {:?}",
                flat.rotation_around,
                flat.second_rim_log_scale,
                edge_error(&flat),
                flat.period
            );
            assert!(u_max < 1e-10);
            assert!(flat.rotation_around.abs() < 1e-9);
            assert!(flat.second_rim_log_scale.abs() < 1e-10);
            assert!(edge_error(&flat) < 1e-10);
            let polygon = 2.0 * n as f64 * r * (PI / n as f64).sin();
            assert!((flat.period.x - polygon).abs() < 1e-10 && flat.period.y.abs() < 1e-10);
            let d = map_distortion(&flat.cut_mesh, &flat.positions);
            assert_eq!(d.flipped_triangles, 0);
            // The singular-value ratio comes from a square root of a difference, which
            // resolves an isometry only to about the square root of the rounding error.
            assert!(d.quasi_conformal_max < 1.0 + 1e-6, "{d:?}");
            // Each copy of a cut vertex sits one period from its original.
            for (c, &v) in flat.cut_original.iter().enumerate().skip(mesh.n_vertices()) {
                assert!((flat.positions[c] - flat.positions[v] - flat.period).length() < 1e-12);
            }
        }
    }

    #[test]
    fn a_frustum_has_scale_ratio_r2_over_r1() {
        let (r1, r2) = (1.0, 1.5);
        let mesh = tube::frustum(r1, r2, 5.0, 48);
        for ends in [TubeEnds::KeepLength, TubeEnds::Straight] {
            let flat = flatten(&mesh, ends);
            let v = scale_verdict(&mesh, &flat.log_scale, &[], 1.8);
            let d = map_distortion(&flat.cut_mesh, &flat.positions);
            eprintln!(
                "{ends:?}: ratio {} c {} {d:?}",
                v.ratio, flat.second_rim_log_scale
            );
            assert!((v.ratio - r2 / r1).abs() < 0.01 * r2 / r1, "{v:?}");
            assert!(flat.rotation_around.abs() < 1e-9);
            assert_eq!(d.flipped_triangles, 0);
            assert!(d.quasi_conformal_mean < 1.01, "{d:?}");
        }
        let flat = flatten(&mesh, TubeEnds::KeepLength);
        let c = -(r2 / r1).ln();
        assert!((flat.second_rim_log_scale - c).abs() < 0.01 * c.abs());
        // u = -log(r / r1): the rim lengths are r1 / r times the surface's.
        assert!((flat.period.length() - 2.0 * 48.0 * r1 * (PI / 48.0).sin()).abs() < 1e-9);
    }

    #[test]
    fn a_torus_segment_has_scale_ratio_r_plus_over_r_minus() {
        let (bend, r) = (5.0, 1.0);
        let mesh = tube::torus_segment(bend, r, 2.0 * PI / 3.0, 48);
        let exact = (bend + r) / (bend - r);
        for ends in [TubeEnds::KeepLength, TubeEnds::Straight] {
            let flat = flatten(&mesh, ends);
            let v = scale_verdict(&mesh, &flat.log_scale, &[], 1.8);
            let d = map_distortion(&flat.cut_mesh, &flat.positions);
            eprintln!("{ends:?}: ratio {} (exact {exact}) {d:?}", v.ratio);
            assert!((v.ratio - exact).abs() < 0.05 * exact, "{v:?}");
            assert!(flat.rotation_around.abs() < 1e-9);
            assert_eq!(d.flipped_triangles, 0);
            assert!(d.quasi_conformal_mean < 1.05, "{d:?}");
        }
    }

    #[test]
    fn a_disk_is_not_an_annulus() {
        let mesh = crate::corpus::flat_disk(1.0, 4);
        let err = periodic_flattening(
            &mesh,
            &topology(&mesh).unwrap(),
            TubeEnds::KeepLength,
            &Monitor::silent(),
        )
        .unwrap_err();
        assert!(
            matches!(err, Stop::Failed(PeriodicFlattenError::NotAnAnnulus { .. })),
            "{err}"
        );
    }
}
