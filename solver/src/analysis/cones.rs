//! Conformal flattening of a disk with cone singularities: the scale with prescribed cone curvature, the cut from each cone to the boundary, and the flat map of the cut disk whose two sides of every cut differ by a rotation about the cone.
//!
//! Conventions as in `flatten`: u is the log conformal scale (flat length = e^u surface
//! length), L the positive semi-definite cotan Laplacian, K the angle defect inside and k the
//! turning angle on the boundary, so that the flat metric's curvature is K~ = K + L u.
//!
//! 1. Each cone snaps to the interior vertex nearest to the asked position. A cone of flat
//!    angle theta keeps the curvature 2 pi - theta there (60 degrees for 300): the Poisson
//!    problem (L u)_I = K~_I - K_I with K~ = 0 inside except at the cones and u = 0 on the
//!    boundary (the same factorisation as a disk's).
//! 2. The cut: the shortest edge path (3D lengths) from each cone to the boundary that keeps
//!    off the earlier cuts and the other cones. The mesh is split along it: a vertex on the cut gets one copy per wedge of
//!    faces between cut edges, so the cut mesh is a disk whose boundary runs along the
//!    surface's boundary and down and up each cut.
//! 3. The boundary curve of the cut disk (as in BFF's `flattenWithCones`): turning angles
//!    k~ = k + (L_cut u) with the cut mesh's own Laplacian and angles, lengths e^u l. On the
//!    two copies of a cut vertex the turning angles sum to K~ = 0, and the two copies of a cut
//!    edge have the same length, so the two sides of a cut are congruent; at a cone the flat
//!    angle is exactly theta. The curve is closed by the least change of lengths, one change
//!    per pair of cut edges (BFF's `closeLengths`), which keeps the sides congruent.
//! 4. The interior is the harmonic extension of that curve on the cut mesh.
//!
//! Across each cut the flat map then jumps by a rotation about the cone's image by a multiple
//! of 60 degrees, which the lattice maps onto itself when the cone is a lattice node
//! (`linkage::cones`).

use crate::analysis::annulus::shortest_path_between;
use crate::analysis::flatten::{
    FactorisationError, closed_boundary_curve_grouped, flat_area, laplacian_without,
};
use crate::mesh::TriMesh;
use crate::mesh::operators::{cotan_laplacian, gaussian_curvature, laplacian_times};
use crate::mesh::topology::{DisjointSets, NO_FACE, Topology, topology};
use crate::params::{CONES_MAX, CONES_MAX_CLOSED, ConeSpec, ParamError};
use crate::progress::{Monitor, Stage, StageError, Stop};
use faer::Mat;
use glam::{DVec2, DVec3};
use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_3, TAU};

/// A cone as it sits on the surface after snapping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnappedCone {
    /// The vertex of the analysed surface it snapped to.
    pub vertex: usize,
    pub asked_mm: DVec3,
    pub position_mm: DVec3,
    /// Distance from the asked position to the vertex, in mm.
    pub snap_distance_mm: f64,
    pub angle_deg: f64,
    /// The curvature the cone keeps, in multiples of 60 degrees (1 for 300, 2 for 240).
    pub defect_sixths: u8,
}

/// A disk with cones, cut open and flattened.
#[derive(Clone, Debug, PartialEq)]
pub struct ConeFlattening {
    pub cones: Vec<SnappedCone>,
    /// The disk split along the cuts: the input vertices first, then one copy per extra
    /// wedge of every cut vertex.
    pub cut_mesh: TriMesh,
    /// The input vertex of each cut-mesh vertex.
    pub cut_original: Vec<usize>,
    /// Flat position of each cut-mesh vertex.
    pub positions: Vec<DVec2>,
    /// Log conformal scale per input vertex.
    pub log_scale: Vec<f64>,
    /// The cuts as input vertices: on a disk per cone from the cone to the boundary; on a
    /// closed surface per cone after the first the path that joined it to the cut tree.
    pub cut_paths: Vec<Vec<usize>>,
    /// The surface is closed: its cut disk's boundary is all cut.
    pub closed: bool,
    /// The flat image of each cone.
    pub cone_images: Vec<DVec2>,
    /// The flat maps across the cuts, x -> R(turns pi / 3) x + translation, each taking one
    /// side of a cut edge onto the other (one per distinct map).
    pub transitions: Vec<(u8, DVec2)>,
    /// Edges of the cut mesh on the surface's own boundary (not on a cut), as vertex pairs.
    pub true_boundary: Vec<[usize; 2]>,
    /// Every boundary edge of the cut mesh on a cut (as a vertex pair) with the flat map
    /// (turns, translation) that carries the plane just beyond it into the disk, across the
    /// cut's other side.
    pub cut_sides: Vec<([usize; 2], u8, DVec2)>,
    /// Largest difference between a cut edge's two flat copies after the transition, in mm.
    pub seam_mismatch_flat_mm: f64,
}

impl ConeFlattening {
    /// Whether cut-mesh vertex `w` is a copy of a cone: on a disk each cone has one, on a
    /// closed surface one per branch of the cut tree at it, each an image of the cone.
    pub fn is_cone_copy(&self, w: usize) -> bool {
        self.cones.iter().any(|c| c.vertex == self.cut_original[w])
    }

    /// The cut-mesh copies of cone `cone` (see `is_cone_copy`).
    pub fn cone_copies(&self, cone: usize) -> impl Iterator<Item = usize> + '_ {
        let v = self.cones[cone].vertex;
        (0..self.cut_original.len()).filter(move |&w| self.cut_original[w] == v)
    }

    /// Area of the flat cut disk.
    pub fn area_flat(&self) -> f64 {
        flat_area(&self.cut_mesh.faces, &self.positions)
    }

    /// Length of the cut on the surface `mesh` (the analysed one), in mm.
    pub fn seam_length_mm(&self, mesh: &TriMesh) -> f64 {
        self.cut_paths
            .iter()
            .flat_map(|p| p.windows(2))
            .map(|w| mesh.positions[w[0]].distance(mesh.positions[w[1]]))
            .sum()
    }

    /// The flat lattice spacing that gives about `triangles_target` triangles: a lattice face
    /// has area (sqrt 3 / 4) h^2.
    pub fn spacing_target(&self, triangles_target: usize) -> f64 {
        (4.0 * self.area_flat() / (3f64.sqrt() * triangles_target.max(1) as f64)).sqrt()
    }
}

/// Why cones could not be placed or the surface flattened with them.
#[derive(Debug, thiserror::Error)]
pub enum ConeError {
    #[error(
        "cone {index} at {asked:?} mm is nearest to vertex {vertex} on the surface's boundary; a cone must lie inside the surface"
    )]
    OnBoundary {
        index: usize,
        asked: [f64; 3],
        vertex: usize,
    },
    #[error("is for disks and closed surfaces: a tube's lattice closes around it without cones")]
    Tube,
    #[error("may hold at most {max} cones on a disk, got {count}")]
    TooManyOnDisk { count: usize, max: usize },
    #[error(
        "on a closed surface the cones' defects (360 minus the angle) must sum to 720 degrees (Gauss-Bonnet for a sphere), got {sum_deg} degrees from {count} cones"
    )]
    DefectSum { sum_deg: f64, count: usize },
    #[error("cones {first} and {second} snap to the same vertex {vertex}")]
    SameVertex {
        first: usize,
        second: usize,
        vertex: usize,
    },
    #[error(
        "no edge path leads from cone {index} to the boundary (or, on a closed surface, to the cut so far) clear of the other cones and their cuts"
    )]
    NoCut { index: usize },
    #[error(
        "the surface cut open along the cone cuts is not a disk (Euler characteristic {euler_characteristic}, {boundary_loops} boundary loops)"
    )]
    CutNotADisk {
        boundary_loops: usize,
        euler_characteristic: i64,
    },
    #[error(
        "the cotan Laplacian could not be factored ({reason}); the mesh probably has degenerate or badly shaped triangles"
    )]
    Factorisation { reason: String },
    #[error(
        "the flattening with cones produced non-finite coordinates; the mesh probably has degenerate triangles"
    )]
    NonFinite,
}

impl From<FactorisationError> for ConeError {
    fn from(e: FactorisationError) -> Self {
        ConeError::Factorisation { reason: e.reason }
    }
}

impl ConeError {
    /// Where the cones themselves are at fault: the parameter error naming `cones`.
    pub fn as_param_error(&self) -> Option<ParamError> {
        self.is_about_cones().then(|| ParamError {
            field: "cones",
            reason: self.to_string(),
        })
    }
}

impl ConeError {
    /// The cones asked for are at fault, not the surface or the numerics.
    fn is_about_cones(&self) -> bool {
        matches!(
            self,
            ConeError::OnBoundary { .. }
                | ConeError::SameVertex { .. }
                | ConeError::Tube
                | ConeError::TooManyOnDisk { .. }
                | ConeError::DefectSum { .. }
        )
    }
}

impl StageError for ConeError {
    fn code(&self) -> &'static str {
        if self.is_about_cones() {
            "invalid_parameters"
        } else {
            "flattening_failed"
        }
    }
}

/// Each cone snapped to its nearest interior vertex of `mesh`.
pub fn snapped_cones(
    mesh: &TriMesh,
    topology: &Topology,
    cones: &[ConeSpec],
) -> Result<Vec<SnappedCone>, ConeError> {
    let closed = topology.boundary_loops.is_empty();
    if !closed && cones.len() > CONES_MAX {
        return Err(ConeError::TooManyOnDisk {
            count: cones.len(),
            max: CONES_MAX,
        });
    }
    if closed {
        let sum_deg: f64 = cones.iter().map(|c| 360.0 - c.angle_deg).sum();
        if (sum_deg - 720.0).abs() > 1e-9 {
            return Err(ConeError::DefectSum {
                sum_deg,
                count: cones.len(),
            });
        }
    }
    let boundary = topology.boundary_vertex_flags(mesh.n_vertices());
    let mut snapped: Vec<SnappedCone> = Vec::with_capacity(cones.len());
    for (index, c) in cones.iter().enumerate() {
        let asked = DVec3::from_array(c.position_mm);
        let vertex = mesh.nearest_vertex(asked).unwrap_or(0);
        if boundary[vertex] {
            return Err(ConeError::OnBoundary {
                index,
                asked: c.position_mm,
                vertex,
            });
        }
        if let Some(first) = snapped.iter().position(|s| s.vertex == vertex) {
            return Err(ConeError::SameVertex {
                first,
                second: index,
                vertex,
            });
        }
        let position = mesh.positions[vertex];
        snapped.push(SnappedCone {
            vertex,
            asked_mm: asked,
            position_mm: position,
            snap_distance_mm: asked.distance(position),
            angle_deg: c.angle_deg,
            defect_sixths: ((360.0 - c.angle_deg) / 60.0).round().clamp(0.0, 6.0) as u8,
        });
    }
    Ok(snapped)
}

/// The mesh split along `is_cut` (per topology edge): every vertex gets one copy per wedge of
/// faces around it between cut edges (a vertex off the cut has one wedge and keeps its index;
/// the wedge with the lowest face keeps it on the cut). Returns the cut mesh and the input
/// vertex of each of its vertices.
pub fn cut_open(mesh: &TriMesh, topology: &Topology, is_cut: &[bool]) -> (TriMesh, Vec<usize>) {
    let n = mesh.n_vertices();
    let mut on_cut = vec![false; n];
    for (e, &[a, b]) in topology.edges.iter().enumerate() {
        if is_cut[e] {
            on_cut[a] = true;
            on_cut[b] = true;
        }
    }
    let mut vertex_faces: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (f, face) in mesh.faces.iter().enumerate() {
        for &v in face {
            if on_cut[v] {
                vertex_faces[v].push(f);
            }
        }
    }
    let mut faces = mesh.faces.clone();
    let mut original: Vec<usize> = (0..n).collect();
    let mut positions = mesh.positions.clone();
    for (v, around) in vertex_faces.iter().enumerate() {
        if around.is_empty() {
            continue;
        }
        let mut sets = DisjointSets::new(around.len());
        let local = |f: usize| around.binary_search(&f).ok();
        for (i, &f) in around.iter().enumerate() {
            for &w in &mesh.faces[f] {
                if w == v {
                    continue;
                }
                let Ok(e) = topology.edges.binary_search(&[v.min(w), v.max(w)]) else {
                    continue;
                };
                let [f1, f2] = topology.edge_faces[e];
                if is_cut[e] || f2 == NO_FACE {
                    continue;
                }
                let other = if f1 == f { f2 } else { f1 };
                if let Some(j) = local(other) {
                    sets.union(i, j);
                }
            }
        }
        // Wedges in order of their lowest face; the first keeps the vertex.
        let mut copy_of_root: BTreeMap<usize, usize> = BTreeMap::new();
        for (i, &f) in around.iter().enumerate() {
            let root = sets.root(i);
            let next = copy_of_root.len();
            let copy = *copy_of_root.entry(root).or_insert_with(|| {
                if next == 0 {
                    v
                } else {
                    original.push(v);
                    positions.push(mesh.positions[v]);
                    original.len() - 1
                }
            });
            for w in faces[f].iter_mut() {
                if *w == v {
                    *w = copy;
                }
            }
        }
    }
    (TriMesh::new(positions, faces), original)
}

/// An angle (radians, any sign) rounded to the nearest multiple of 60 degrees, in turns 0 to 5.
pub(crate) fn turns_of_angle(angle: f64) -> u8 {
    ((angle.rem_euclid(TAU) / FRAC_PI_3).round() as i64).rem_euclid(6) as u8
}

/// The flat map of two corresponding point pairs, a -> a2 and b -> b2, rounded to a rotation
/// by a multiple of 60 degrees: (turns, translation).
pub(crate) fn flat_map_of(a: DVec2, b: DVec2, a2: DVec2, b2: DVec2) -> (u8, DVec2) {
    let turns = turns_of_angle((b2 - a2).to_angle() - (b - a).to_angle());
    let r = DVec2::from_angle(f64::from(turns) * FRAC_PI_3);
    (turns, a2 - r.rotate(a))
}

/// Flattens a disk with the given cones (see the module documentation).
pub fn cone_flattening(
    mesh: &TriMesh,
    topology: &Topology,
    cones: &[ConeSpec],
    monitor: &Monitor,
) -> Result<ConeFlattening, Stop<ConeError>> {
    let closed = topology.boundary_loops.is_empty();
    let genus_zero = if closed {
        topology.euler_characteristic() == 2
    } else {
        topology.boundary_loops.len() == 1 && topology.euler_characteristic() == 1
    };
    if !genus_zero {
        return Err(ConeError::CutNotADisk {
            boundary_loops: topology.boundary_loops.len(),
            euler_characteristic: topology.euler_characteristic(),
        }
        .into());
    }
    monitor.report(Stage::Flatten, 0.0, None, None);
    let n = mesh.n_vertices();
    let snapped = snapped_cones(mesh, topology, cones)?;
    let (is_cut, cut_paths) = if closed {
        cut_tree(mesh, topology, &snapped)?
    } else {
        cut_forest(mesh, topology, &snapped)?
    };
    let (cut_mesh, cut_original) = cut_open(mesh, topology, &is_cut);
    let cut_topology = topology_of_cut(&cut_mesh)?;
    monitor.check()?;

    // The scale: (L u)_I = K~_I - K_I, u = 0 on the boundary. A closed surface has none: its
    // right-hand side sums to zero when the defects sum to 720 degrees (Gauss-Bonnet), so u is
    // fixed up to a constant, which one pinned vertex (the first that is not a cone) settles
    // exactly; the constant does not matter, since the spacing follows `triangles_target`.
    let laplacian = cotan_laplacian(mesh);
    let fixed = if closed {
        let mut fixed = vec![false; n];
        if let Some(p) = (0..n).find(|&v| snapped.iter().all(|c| c.vertex != v)) {
            fixed[p] = true;
        }
        fixed
    } else {
        topology.boundary_vertex_flags(n)
    };
    let system = laplacian_without(mesh, &fixed);
    let cholesky = system
        .numeric_cholesky(system.symbolic_cholesky().map_err(ConeError::from)?)
        .map_err(ConeError::from)?;
    let curvature = gaussian_curvature(mesh, topology);
    let mut source = Mat::from_fn(n, 1, |v, _| -curvature[v]);
    for c in &snapped {
        source[(c.vertex, 0)] += f64::from(c.defect_sixths) * FRAC_PI_3;
    }
    let mut u = Mat::<f64>::zeros(n, 1);
    cholesky.solve_dirichlet(&laplacian, &mut u, &source);
    monitor.check()?;
    monitor.report(Stage::Flatten, 0.4, None, None);

    // The boundary curve of the cut disk.
    let m = cut_mesh.n_vertices();
    let cut_u = Mat::from_fn(m, 1, |w, _| u[(cut_original[w], 0)]);
    let cut_laplacian = cotan_laplacian(&cut_mesh);
    let cut_lu = laplacian_times(&cut_laplacian, &cut_u);
    let cut_curvature = gaussian_curvature(&cut_mesh, &cut_topology);
    let boundary_loop = cut_topology.boundary_loops[0].clone();
    let b = boundary_loop.len();
    let turning: Vec<f64> = boundary_loop
        .iter()
        .map(|&w| cut_curvature[w] + cut_lu[(w, 0)])
        .collect();
    let groups = boundary_edge_groups(&boundary_loop, &cut_original);
    let lengths: Vec<f64> = (0..b)
        .map(|i| {
            let (a, c) = (
                cut_original[boundary_loop[i]],
                cut_original[boundary_loop[(i + 1) % b]],
            );
            ((u[(a, 0)] + u[(c, 0)]) / 2.0).exp() * mesh.positions[a].distance(mesh.positions[c])
        })
        .collect();
    let curve = closed_boundary_curve_grouped(&turning, &lengths, &groups);
    monitor.report(Stage::Flatten, 0.6, None, None);

    // The interior: harmonic extension on the cut mesh.
    let cut_system = laplacian_without(&cut_mesh, &cut_topology.boundary_vertex_flags(m));
    let cut_cholesky = cut_system
        .numeric_cholesky(cut_system.symbolic_cholesky().map_err(ConeError::from)?)
        .map_err(ConeError::from)?;
    monitor.check()?;
    let mut xy = Mat::<f64>::zeros(m, 2);
    for (&w, p) in boundary_loop.iter().zip(&curve) {
        xy[(w, 0)] = p.x;
        xy[(w, 1)] = p.y;
    }
    cut_cholesky.solve_dirichlet(&cut_laplacian, &mut xy, &Mat::zeros(m, 2));
    let positions: Vec<DVec2> = (0..m).map(|w| DVec2::new(xy[(w, 0)], xy[(w, 1)])).collect();
    let log_scale: Vec<f64> = (0..n).map(|v| u[(v, 0)]).collect();
    if positions.iter().any(|p| !p.is_finite()) || log_scale.iter().any(|x| !x.is_finite()) {
        return Err(ConeError::NonFinite.into());
    }

    let FlatMaps {
        transitions,
        true_boundary,
        cut_sides,
        mismatch,
    } = flat_maps(&boundary_loop, &groups, &positions);
    let cone_images = snapped.iter().map(|c| positions[c.vertex]).collect();
    monitor.report(Stage::Flatten, 1.0, None, None);
    Ok(ConeFlattening {
        cones: snapped,
        cut_mesh,
        cut_original,
        positions,
        log_scale,
        cut_paths,
        closed,
        cone_images,
        transitions,
        true_boundary,
        cut_sides,
        seam_mismatch_flat_mm: mismatch,
    })
}

/// The flat maps across a cut disk's boundary: per pair of boundary edges that are copies
/// of one cut edge (`groups` numbers the loop's edges by their input edge), the rotation by a
/// multiple of 60 degrees and translation taking one onto the other.
pub(crate) struct FlatMaps {
    pub transitions: Vec<(u8, DVec2)>,
    pub true_boundary: Vec<[usize; 2]>,
    pub cut_sides: Vec<([usize; 2], u8, DVec2)>,
    pub mismatch: f64,
}

/// The boundary edge groups of a cut disk: loop edge i gets the number of its input edge,
/// so the two copies of a cut edge share one.
pub(crate) fn boundary_edge_groups(boundary_loop: &[usize], cut_original: &[usize]) -> Vec<usize> {
    let b = boundary_loop.len();
    let mut group_of_edge: BTreeMap<[usize; 2], usize> = BTreeMap::new();
    (0..b)
        .map(|i| {
            let (a, c) = (
                cut_original[boundary_loop[i]],
                cut_original[boundary_loop[(i + 1) % b]],
            );
            let next = group_of_edge.len();
            *group_of_edge.entry([a.min(c), a.max(c)]).or_insert(next)
        })
        .collect()
}

pub(crate) fn flat_maps(
    boundary_loop: &[usize],
    groups: &[usize],
    positions: &[DVec2],
) -> FlatMaps {
    let b = boundary_loop.len();
    let mut first_copy: BTreeMap<usize, usize> = BTreeMap::new();
    let mut transitions: Vec<(u8, DVec2)> = Vec::new();
    let mut true_boundary = Vec::new();
    let mut pairs = Vec::new();
    for (i, &g) in groups.iter().enumerate() {
        match first_copy.get(&g) {
            Some(&j) => pairs.push((j, i)),
            None => {
                first_copy.insert(g, i);
            }
        }
    }
    let is_paired: Vec<bool> = {
        let mut paired = vec![false; b];
        for &(j, i) in &pairs {
            paired[i] = true;
            paired[j] = true;
        }
        paired
    };
    for i in 0..b {
        if !is_paired[i] {
            true_boundary.push([boundary_loop[i], boundary_loop[(i + 1) % b]]);
        }
    }
    let mut mismatch: f64 = 0.0;
    let mut cut_sides = Vec::with_capacity(2 * pairs.len());
    for &(j, i) in &pairs {
        // Edge j runs p -> q, its copy i runs the other way round the boundary: q' -> p'.
        let (p, q) = (boundary_loop[j], boundary_loop[(j + 1) % b]);
        let (q2, p2) = (boundary_loop[i], boundary_loop[(i + 1) % b]);
        let (pj, qj, pi, qi) = (positions[p], positions[q], positions[p2], positions[q2]);
        let map = flat_map_of(pj, qj, pi, qi);
        let r = DVec2::from_angle(f64::from(map.0) * FRAC_PI_3);
        mismatch = mismatch
            .max((r.rotate(pj) + map.1 - pi).length())
            .max((r.rotate(qj) + map.1 - qi).length());
        // The map takes side j onto side i, so it carries the plane beyond j into the disk
        // beside i; its inverse does the same from beyond i.
        let inverse_turns = (6 - map.0) % 6;
        let inverse = (
            inverse_turns,
            -DVec2::from_angle(f64::from(inverse_turns) * FRAC_PI_3).rotate(map.1),
        );
        cut_sides.push(([p, q], map.0, map.1));
        cut_sides.push(([q2, p2], inverse.0, inverse.1));
        let known = transitions
            .iter()
            .any(|t| t.0 == map.0 && (t.1 - map.1).length() <= 1e-6 * (1.0 + map.1.length()));
        if !known {
            transitions.push(map);
        }
    }
    FlatMaps {
        transitions,
        true_boundary,
        cut_sides,
        mismatch,
    }
}

/// Marks the edges of `path` (vertices) in `is_cut`.
fn mark_cut(topology: &Topology, path: &[usize], is_cut: &mut [bool]) {
    for w in path.windows(2) {
        if let Ok(e) = topology
            .edges
            .binary_search(&[w[0].min(w[1]), w[0].max(w[1])])
        {
            is_cut[e] = true;
        }
    }
}

/// A disk's cut: each cone to the boundary, through no vertex of an earlier cut nor another
/// cone, so that every branch turns about its own cone only. (A cut that ran into an earlier
/// one would make a tree whose trunk turns about both, and a cone on it would be split in
/// two; a forest keeps every cone whole.) Returns the cut edges and each cone's path.
fn cut_forest(
    mesh: &TriMesh,
    topology: &Topology,
    snapped: &[SnappedCone],
) -> Result<(Vec<bool>, Vec<Vec<usize>>), ConeError> {
    let boundary_loop = &topology.boundary_loops[0];
    let mut blocked = vec![false; mesh.n_vertices()];
    for c in snapped {
        blocked[c.vertex] = true;
    }
    let mut is_cut = vec![false; topology.n_edges()];
    let mut cut_paths = Vec::with_capacity(snapped.len());
    for (index, c) in snapped.iter().enumerate() {
        let path = shortest_path_between(mesh, topology, &[c.vertex], boundary_loop, &blocked)
            .ok_or(ConeError::NoCut { index })?;
        mark_cut(topology, &path, &mut is_cut);
        // Later cuts keep off this one, its end on the boundary included.
        for &v in &path {
            blocked[v] = true;
        }
        cut_paths.push(path);
    }
    Ok((is_cut, cut_paths))
}

/// A closed surface's cut: a tree through all cones whose branch points are cones (Prim's
/// order: the cone nearest to the tree joins it next, by the shortest edge path from a cone of
/// the tree that touches the tree nowhere else). With every branch point a cone, every side of
/// the cut disk runs from one cone image to another, so the images fix every transition once
/// they are lattice nodes (`linkage::snap`). Returns the cut edges and the path that joined
/// each cone after the first, from the tree's end.
fn cut_tree(
    mesh: &TriMesh,
    topology: &Topology,
    snapped: &[SnappedCone],
) -> Result<(Vec<bool>, Vec<Vec<usize>>), ConeError> {
    let n = mesh.n_vertices();
    let mut is_cone = vec![false; n];
    for c in snapped {
        is_cone[c.vertex] = true;
    }
    let mut on_tree = vec![false; n];
    let mut joined = vec![false; snapped.len()];
    if let Some(first) = snapped.first() {
        on_tree[first.vertex] = true;
        joined[0] = true;
    }
    let mut is_cut = vec![false; topology.n_edges()];
    let mut cut_paths = Vec::with_capacity(snapped.len().saturating_sub(1));
    while let Some(index) = joined.iter().position(|j| !j) {
        let from: Vec<usize> = (0..snapped.len())
            .filter(|&k| joined[k])
            .map(|k| snapped[k].vertex)
            .collect();
        let to: Vec<usize> = (0..snapped.len())
            .filter(|&k| !joined[k])
            .map(|k| snapped[k].vertex)
            .collect();
        let blocked: Vec<bool> = (0..n).map(|v| on_tree[v] && !is_cone[v]).collect();
        let path = shortest_path_between(mesh, topology, &from, &to, &blocked)
            .ok_or(ConeError::NoCut { index })?;
        let end = *path.last().unwrap_or(&snapped[index].vertex);
        if let Some(k) = snapped.iter().position(|c| c.vertex == end) {
            joined[k] = true;
        }
        mark_cut(topology, &path, &mut is_cut);
        for &v in &path {
            on_tree[v] = true;
        }
        cut_paths.push(path);
    }
    Ok((is_cut, cut_paths))
}

fn topology_of_cut(cut_mesh: &TriMesh) -> Result<Topology, ConeError> {
    let t = topology(cut_mesh).map_err(|_| ConeError::CutNotADisk {
        boundary_loops: 0,
        euler_characteristic: 0,
    })?;
    if t.boundary_loops.len() != 1 || t.euler_characteristic() != 1 {
        return Err(ConeError::CutNotADisk {
            boundary_loops: t.boundary_loops.len(),
            euler_characteristic: t.euler_characteristic(),
        });
    }
    Ok(t)
}

/// Cones for a closed surface, placed as CETM places them (Springborn, Schroeder and Pinkall
/// 2008, as the BFF code does): the first at the vertex of largest Gaussian curvature, each
/// next one where the scale of the flattening with all curvature on the cones so far (u = 0
/// there, (L u) = -K elsewhere) is largest in magnitude, until twelve. All are 300 degree
/// cones, whose defects sum to the 720 degrees a sphere needs: round a 240 degree cone the
/// scale grows like r^(-1/3), which only coarse lattices tolerate.
pub fn closed_automatic_cones(
    mesh: &TriMesh,
    topology: &Topology,
    monitor: &Monitor,
) -> Result<Vec<ConeSpec>, Stop<ConeError>> {
    let n = mesh.n_vertices();
    let count = CONES_MAX_CLOSED;
    let curvature = gaussian_curvature(mesh, topology);
    let laplacian = cotan_laplacian(mesh);
    let source = Mat::from_fn(n, 1, |v, _| -curvature[v]);
    let Some(first) = (0..n).max_by(|&a, &b| curvature[a].total_cmp(&curvature[b]).then(b.cmp(&a)))
    else {
        return Ok(Vec::new());
    };
    let mut fixed = vec![false; n];
    fixed[first] = true;
    let mut chosen = vec![first];
    while chosen.len() < count.min(n) {
        monitor.check()?;
        let system = laplacian_without(mesh, &fixed);
        let cholesky = system
            .numeric_cholesky(system.symbolic_cholesky().map_err(ConeError::from)?)
            .map_err(ConeError::from)?;
        let mut u = Mat::<f64>::zeros(n, 1);
        cholesky.solve_dirichlet(&laplacian, &mut u, &source);
        let Some(next) = (0..n)
            .filter(|&v| !fixed[v])
            .max_by(|&a, &b| u[(a, 0)].abs().total_cmp(&u[(b, 0)].abs()).then(b.cmp(&a)))
        else {
            break;
        };
        fixed[next] = true;
        chosen.push(next);
    }
    Ok(chosen
        .into_iter()
        .map(|v| ConeSpec {
            position_mm: mesh.positions[v].to_array(),
            angle_deg: 300.0,
        })
        .collect())
}

/// Cones placed greedily where the scale is smallest (where the deployed triangles are
/// largest), in the manner of CETM's placement in the BFF code: each round puts a 300 degree
/// cone at the interior vertex of least log scale with positive Gaussian curvature, away from
/// the cones so far, flattens again and keeps the cone only if the scale ratio (away from
/// the cones, as the verdict measures it) fell. It stops at `ratio_max` or at `CONES_MAX`
/// cones. Only 300 degree cones are placed: round a 240 degree cone the scale grows like
/// r^(-1/3), which only coarse lattices tolerate. Returns the flattening with the cones kept
/// (none when the first did not help) and the ratio they reach.
pub fn automatic_cones(
    mesh: &TriMesh,
    topology: &Topology,
    plain_log_scale: &[f64],
    ratio_max: f64,
    triangles_target: usize,
    monitor: &Monitor,
) -> Result<(Option<ConeFlattening>, f64), Stop<ConeError>> {
    let curvature = gaussian_curvature(mesh, topology);
    let boundary = topology.boundary_vertex_flags(mesh.n_vertices());
    let mut cones: Vec<ConeSpec> = Vec::new();
    let mut kept: Option<ConeFlattening> = None;
    let mut log_scale = plain_log_scale.to_vec();
    let mut counted = vec![true; mesh.n_vertices()];
    let mut best =
        crate::analysis::feasibility::scale_verdict(mesh, &log_scale, &[], ratio_max).ratio;
    while cones.len() < crate::params::CONES_MAX && best > ratio_max {
        let candidate = (0..mesh.n_vertices())
            .filter(|&v| !boundary[v] && counted[v] && curvature[v] > 0.0)
            .min_by(|&a, &b| log_scale[a].total_cmp(&log_scale[b]).then(a.cmp(&b)));
        let Some(v) = candidate else {
            break;
        };
        let mut trial = cones.clone();
        trial.push(ConeSpec {
            position_mm: mesh.positions[v].to_array(),
            angle_deg: 300.0,
        });
        let flat = match cone_flattening(mesh, topology, &trial, monitor) {
            Ok(flat) => flat,
            Err(Stop::Cancelled(c)) => return Err(Stop::Cancelled(c)),
            Err(Stop::Failed(_)) => break,
        };
        let away = away_from_cones(&flat, 0.5 * flat.spacing_target(triangles_target));
        let ratio =
            crate::analysis::feasibility::scale_verdict(mesh, &flat.log_scale, &away, ratio_max)
                .ratio;
        if ratio.is_nan() || ratio >= best {
            break;
        }
        best = ratio;
        cones = trial;
        // The next cone goes elsewhere: not within a lattice spacing of one placed.
        counted = away_from_cones(&flat, flat.spacing_target(triangles_target));
        log_scale = flat.log_scale.clone();
        kept = Some(flat);
    }
    Ok((kept, best))
}

/// Per input vertex, whether it is farther than `radius` (flat, mm) from every cone image:
/// the scale verdict leaves out the cones' neighbourhoods, where e^u ~ r^(-d/6) follows the
/// mesh's resolution rather than the surface (the lattice's first ring sits a spacing away).
pub fn away_from_cones(flat: &ConeFlattening, radius: f64) -> Vec<bool> {
    let n = flat.log_scale.len();
    // Every image of a cone: on a closed surface a cone has one per cut branch at it, and a
    // vertex next to it may lie (by its first copy) next to any of them.
    let images: Vec<DVec2> = (0..flat.positions.len())
        .filter(|&w| flat.is_cone_copy(w))
        .map(|w| flat.positions[w])
        .collect();
    (0..n)
        .map(|v| {
            images
                .iter()
                .all(|z| flat.positions[v].distance(*z) > radius)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;

    fn spec(p: DVec3, angle_deg: f64) -> ConeSpec {
        ConeSpec {
            position_mm: p.to_array(),
            angle_deg,
        }
    }

    #[test]
    fn a_hemisphere_with_a_pole_cone_is_cut_to_a_disk_whose_sides_differ_by_sixty_degrees() {
        let mesh = corpus::sphere_cap(50.0, std::f64::consts::FRAC_PI_2, 40);
        let topo = topology(&mesh).unwrap();
        let top = mesh
            .positions
            .iter()
            .copied()
            .fold(DVec3::splat(f64::NEG_INFINITY), DVec3::max);
        let flat = cone_flattening(
            &mesh,
            &topo,
            &[spec(DVec3::new(0.0, 0.0, top.z + 1.0), 300.0)],
            &Monitor::silent(),
        )
        .unwrap();
        assert_eq!(flat.cones.len(), 1);
        assert_eq!(flat.transitions.len(), 1, "{:?}", flat.transitions);
        let (turns, t) = flat.transitions[0];
        assert!(turns == 1 || turns == 5, "{turns}");
        // The rotation is about the cone's image.
        let z = flat.cone_images[0];
        let r = DVec2::from_angle(f64::from(turns) * FRAC_PI_3);
        assert!((r.rotate(z) + t - z).length() < 1e-9 * (1.0 + z.length()));
        assert!(
            flat.seam_mismatch_flat_mm < 1e-9,
            "{}",
            flat.seam_mismatch_flat_mm
        );
        let distortion = crate::analysis::flatten::map_distortion(&flat.cut_mesh, &flat.positions);
        assert_eq!(distortion.flipped_triangles, 0);
        // The flat angle at the cone is 300 degrees: the wedge angles of its faces sum to it.
        let c = flat.cones[0].vertex;
        let mut angle = 0.0;
        for f in &flat.cut_mesh.faces {
            if let Some(k) = f.iter().position(|&w| w == c) {
                let (a, b) = (
                    flat.positions[f[(k + 1) % 3]],
                    flat.positions[f[(k + 2) % 3]],
                );
                angle += ccw(a - flat.positions[c], b - flat.positions[c]);
            }
        }
        assert!(
            (angle.to_degrees() - 300.0).abs() < 1e-6,
            "{}",
            angle.to_degrees()
        );
    }

    fn ccw(a: DVec2, b: DVec2) -> f64 {
        a.perp_dot(b).atan2(a.dot(b))
    }

    #[test]
    fn a_cone_on_the_boundary_or_two_on_one_vertex_are_refused() {
        let mesh = corpus::sphere_cap(50.0, std::f64::consts::FRAC_PI_3, 20);
        let topo = topology(&mesh).unwrap();
        let rim = mesh.positions[topo.boundary_loops[0][0]];
        let e = snapped_cones(&mesh, &topo, &[spec(rim, 300.0)]).unwrap_err();
        assert!(matches!(e, ConeError::OnBoundary { index: 0, .. }), "{e}");
        assert_eq!(e.code(), "invalid_parameters");
        let pole = DVec3::new(0.0, 0.0, 50.0);
        let e = snapped_cones(&mesh, &topo, &[spec(pole, 300.0), spec(pole, 240.0)]).unwrap_err();
        assert!(
            matches!(
                e,
                ConeError::SameVertex {
                    first: 0,
                    second: 1,
                    ..
                }
            ),
            "{e}"
        );
    }
}
