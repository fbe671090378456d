//! Isotropic remeshing of the input at a resolution tied to the lattice, so that a design depends on the surface and not on how a design tool cut it into triangles.
//!
//! CAD exports cut a surface into slivers, fans and cells whose size varies tenfold. The
//! discrete operators every later stage uses (the cotangent Laplacian of the flattening, the
//! mean curvature of the repair) are accurate only on well-shaped triangles: on slivers the
//! cotangent weights turn negative and the mean curvature picks up noise of the order of one
//! over the sliver's width. So the input is remeshed first with Botsch and Kobbelt's incremental
//! isotropic remeshing (split long edges, collapse short ones, flip towards valence six,
//! tangential smoothing, every vertex projected back onto the input), through the `baby_shark`
//! crate. The boundary vertices stay where they are (the outline is the user's), and boundary
//! edges that are too long are split at their midpoints, so the outline is kept exactly.
//!
//! The remesher projects onto the input's flat facets. Where the remeshed surface is finer
//! than the input (a CAD export's coarse cells), its vertices would then sit on flat facets with
//! zero mean curvature and all the bending in creases along the input's edges, which the repair
//! would take for regions to lift. So every vertex is finally placed on the input's
//! Phong surface (Boubekeur and Alexa 2008): the facet point pulled towards the tangent planes
//! of the facet's corners with the input's angle-weighted vertex normals, a quadratic patch
//! that follows a smooth surface to third order in the facet size, against second order for
//! the facet itself.

use crate::mesh::TriMesh;
use crate::mesh::closest_point::SurfaceIndex;
use crate::mesh::operators::vertex_normals;
use baby_shark::exports::nalgebra::Vector3;
use baby_shark::mesh::corner_table::{CornerTable, VertexId};
use baby_shark::remeshing::incremental::IncrementalRemesher;
use glam::DVec3;
use std::collections::BTreeMap;

/// Faces of the remeshed surface per linkage triangle: a remeshed vertex per lattice node and
/// a little more (a linkage of N triangles has about 1.5 N nodes, a mesh of F faces F / 2
/// vertices), so that the map the lift interpolates is resolved below the lattice spacing.
pub const FACES_PER_TRIANGLE: f64 = 4.0;
/// Fewest faces remeshed: coarse linkages still get the surface's shape right to well within
/// the on-surface target (a 100 mm dome at 8000 faces has chords 0.02% of its diagonal off).
pub const FACES_MIN: f64 = 8000.0;
/// Most faces remeshed: beyond this the flattening's cost grows faster than the lift gains.
pub const FACES_MAX: f64 = 160_000.0;
/// A remeshed surface with a smaller angle than this, and smaller than the input's, is not
/// used. The remesher projects onto the closest input facet, and where two parts of the input
/// lie closer than an edge (the two sides of a slit cut to open a surface of revolution) it can
/// pull a vertex across to the other part and pinch a triangle there.
pub const ANGLE_MIN_DEG: f64 = 10.0;
/// Most faces per input face. The input's facets carry the only shape information there is,
/// and a remeshed vertex inside a facet gets its position from the facet's Phong patch, whose
/// creases along the input's edges show in the discrete mean curvature as noise that grows
/// with the refinement (about 40% of H on a sphere cap refined thirteenfold): a design on a
/// coarse input lifts its lattice onto a surface about as fine as the input.
pub const REFINEMENT_MAX: f64 = 2.0;
/// Remeshing passes; the mesh stops changing after a few, and ten is the usual choice.
pub const ITERATIONS: u16 = 10;
/// Phong tessellation's shape factor: 0 keeps the facet, 1 is the full quadratic. On an edge
/// of a circle of radius R subtending 2t, the full quadratic puts the midpoint t^2 R beyond the
/// chord where the circle is t^2 R / 2 beyond it, so 1/2 gives the circle's sagitta and its
/// curvature to leading order. Boubekeur and Alexa's 3/4 (chosen for looks) bulges: the patch
/// is then more curved inside the facet than the surface, and the input's edges become concave
/// creases, with negative mean curvature the repair would try to lift.
const PHONG_SHAPE: f64 = 0.5;

/// An input whose smallest angle is at least this and whose longest edge is at most
/// `EDGE_RATIO_MAX` times its shortest is used as it is: its triangles are as good as the
/// remesher's (which end at 10 to 40 degrees), and remeshing a clean mesh only trades its
/// vertices, which lie on the surface, for points of the Phong patches, which lie near it. The
/// corpus's clean meshes have angles of 15 degrees and more and ratios up to 4, its CAD-like
/// ones angles below 5 degrees and ratios above 13; the two clean shells at 15 and 17 degrees
/// still differ from their remeshed selves (a scale ratio 1.426 against 1.390 for the L), so
/// they are remeshed too.
pub const WELL_SHAPED_ANGLE_DEG: f64 = 20.0;
pub const EDGE_RATIO_MAX: f64 = 8.0;

/// Whether the remeshed surface was used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RemeshOutcome {
    /// The input had slivers or uneven edges and every later stage works on the remeshed surface.
    Remeshed,
    /// The input's triangles are well shaped already (`WELL_SHAPED_ANGLE_DEG`,
    /// `EDGE_RATIO_MAX`) and were kept.
    WellShaped,
    /// The remeshed surface was worse than the input or changed its topology, and the input was
    /// kept; a warning says why and where.
    Rejected,
}

/// What the remeshing did to the input, for `report.json`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct RemeshReport {
    /// Unless `remeshed`, the figures after are the input's.
    pub outcome: RemeshOutcome,
    /// The edge length aimed at, in mm.
    pub edge_length_mm: f64,
    pub vertices_before: usize,
    pub faces_before: usize,
    pub vertices_after: usize,
    pub faces_after: usize,
    /// The smallest triangle angle of the input and of the remeshed surface, in degrees.
    pub angle_min_before_deg: f64,
    pub angle_min_after_deg: f64,
    /// The largest ratio of longest to shortest edge length over the whole mesh, before and after.
    pub edge_ratio_before: f64,
    pub edge_ratio_after: f64,
}

/// The edge length that gives about `FACES_PER_TRIANGLE` faces per linkage triangle on `mesh`
/// (clamped to [`FACES_MIN`, `FACES_MAX`] faces, and to `REFINEMENT_MAX` times the input's
/// faces): an equilateral triangle of side L covers sqrt(3) / 4 L^2.
pub fn edge_length_for(mesh: &TriMesh, triangles_target: usize) -> f64 {
    let area_mm2 = mesh.total_area();
    let faces = (FACES_PER_TRIANGLE * triangles_target as f64)
        .clamp(FACES_MIN, FACES_MAX)
        .min(REFINEMENT_MAX * mesh.n_faces() as f64);
    (4.0 * area_mm2 / (3f64.sqrt() * faces)).sqrt()
}

/// `mesh` remeshed isotropically to edges of about `edge_length_mm`, with its boundary kept.
/// The faces keep their orientation.
pub fn remeshed(mesh: &TriMesh, edge_length_mm: f64) -> TriMesh {
    let positions: Vec<Vector3<f64>> = mesh
        .positions
        .iter()
        .map(|p| Vector3::new(p.x, p.y, p.z))
        .collect();
    let indices: Vec<usize> = mesh.faces.iter().flatten().copied().collect();
    let mut table = CornerTable::<f64>::from_vertex_and_face_slices(&positions, &indices);
    IncrementalRemesher::new()
        .with_iterations_count(ITERATIONS)
        .with_keep_boundary(true)
        .remesh(&mut table, edge_length_mm);
    let mut result = compacted(&table);
    phong_projected(&mut result, mesh);
    result
}

/// Moves every vertex of `out` (each lies on a facet or a boundary edge of `input`, where the
/// remesher put it) onto the Phong surface of `input` over that facet. The input's own vertices
/// stay where they are (the patch interpolates its corners), and a vertex the remesher added on
/// a boundary edge moves onto the surface along the edge's normals, so the outline keeps its
/// corners and stays on the surface.
fn phong_projected(out: &mut TriMesh, input: &TriMesh) {
    let index = SurfaceIndex::new(input);
    let normals = vertex_normals(input);
    for p in out.positions.iter_mut() {
        let Some(hit) = index.closest_point(*p) else {
            continue;
        };
        let face = input.faces[hit.face];
        let corners = input.face_corners(hit.face);
        let Some(b) = barycentric(hit.point, corners) else {
            continue;
        };
        let q = hit.point;
        let curved: DVec3 = (0..3)
            .map(|i| {
                let n = normals[face[i]];
                b[i] * (q - (q - corners[i]).dot(n) * n)
            })
            .sum();
        *p = (1.0 - PHONG_SHAPE) * q + PHONG_SHAPE * curved;
    }
}

/// Barycentric coordinates of `p` (a point of the triangle's plane) in the triangle, or `None`
/// for a degenerate triangle.
fn barycentric(p: DVec3, [a, b, c]: [DVec3; 3]) -> Option<[f64; 3]> {
    let n = (b - a).cross(c - a);
    let area2 = n.length_squared();
    if area2.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let wa = (c - b).cross(p - b).dot(n) / area2;
    let wb = (a - c).cross(p - c).dot(n) / area2;
    Some([wa, wb, 1.0 - wa - wb])
}

/// How well shaped a mesh's triangles are: the figures that decide whether it is remeshed and
/// whether the remeshed surface is used.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleShape {
    /// The smallest interior angle of any face, in degrees, and the corner where it is.
    pub angle_min_deg: f64,
    pub angle_min_at: DVec3,
    /// The longest edge over the shortest.
    pub edge_ratio: f64,
}

impl TriangleShape {
    pub fn of(mesh: &TriMesh) -> Self {
        let (angle_min_deg, angle_min_at) = angle_min(mesh);
        TriangleShape {
            angle_min_deg,
            angle_min_at,
            edge_ratio: edge_ratio(mesh),
        }
    }

    /// True when the triangles are good enough as they are (`WELL_SHAPED_ANGLE_DEG`).
    pub fn well_shaped(&self) -> bool {
        self.angle_min_deg >= WELL_SHAPED_ANGLE_DEG && self.edge_ratio <= EDGE_RATIO_MAX
    }
}

impl RemeshReport {
    /// The report of `outcome` for the input `before` and the surface used, `after` (the
    /// input again unless `outcome` is `Remeshed`), with their shapes.
    pub fn new(
        outcome: RemeshOutcome,
        edge_length_mm: f64,
        (before, shape_before): (&TriMesh, &TriangleShape),
        (after, shape_after): (&TriMesh, &TriangleShape),
    ) -> Self {
        RemeshReport {
            outcome,
            edge_length_mm,
            vertices_before: before.n_vertices(),
            faces_before: before.n_faces(),
            vertices_after: after.n_vertices(),
            faces_after: after.n_faces(),
            angle_min_before_deg: shape_before.angle_min_deg,
            angle_min_after_deg: shape_after.angle_min_deg,
            edge_ratio_before: shape_before.edge_ratio,
            edge_ratio_after: shape_after.edge_ratio,
        }
    }
}

/// The live vertices and faces of `table`, numbered in the table's order (which is
/// deterministic: the remesher visits edges and vertices by index).
fn compacted(table: &CornerTable<f64>) -> TriMesh {
    let mut index: BTreeMap<VertexId, usize> = BTreeMap::new();
    let mut positions = Vec::new();
    for v in table.vertices() {
        let p = table.vertex_position(v);
        index.insert(v, positions.len());
        positions.push(DVec3::new(p.x, p.y, p.z));
    }
    let faces = table
        .faces()
        .map(|f| {
            let (a, b, c) = table.face_vertices(f);
            [index[&a], index[&b], index[&c]]
        })
        .collect();
    TriMesh::new(positions, faces)
}

/// The smallest interior angle of any face of `mesh` in degrees, and the corner where it is.
fn angle_min(mesh: &TriMesh) -> (f64, DVec3) {
    (0..mesh.n_faces())
        .flat_map(|f| {
            let p = mesh.face_corners(f);
            (0..3).map(move |i| {
                let (a, b, c) = (p[i], p[(i + 1) % 3], p[(i + 2) % 3]);
                ((b - a).angle_between(c - a).to_degrees(), a)
            })
        })
        .filter(|(a, _)| a.is_finite())
        .fold(
            (180.0, DVec3::ZERO),
            |best, x| if x.0 < best.0 { x } else { best },
        )
}

/// The longest edge of `mesh` over its shortest.
fn edge_ratio(mesh: &TriMesh) -> f64 {
    let (lo, hi) = mesh
        .faces
        .iter()
        .flat_map(|&[a, b, c]| [(a, b), (b, c), (c, a)])
        .map(|(a, b)| mesh.positions[a].distance(mesh.positions[b]))
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), l| {
            (lo.min(l), hi.max(l))
        });
    if lo > 0.0 { hi / lo } else { f64::INFINITY }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `remeshed` with the report of its outcome.
    fn remeshed_with_report(mesh: &TriMesh, length: f64) -> (TriMesh, RemeshReport) {
        let out = remeshed(mesh, length);
        let report = RemeshReport::new(
            RemeshOutcome::Remeshed,
            length,
            (mesh, &TriangleShape::of(mesh)),
            (&out, &TriangleShape::of(&out)),
        );
        (out, report)
    }
    use crate::corpus::sphere_cap;
    use crate::mesh::operators::{cotan_laplacian, mean_curvature_signed, mixed_area_mass};

    #[test]
    fn a_coarse_sphere_cap_remeshed_finer_keeps_the_sphere_mean_curvature() {
        // 10 rings: about 600 input faces remeshed to 8000 (beyond what `edge_length_for`
        // allows), so most new vertices fall inside input facets, where a projection onto the
        // facets alone would give H = 0.
        let radius = 50.0;
        let mesh = sphere_cap(radius, 0.7, 10).flipped();
        let length = (4.0 * mesh.total_area() / (3f64.sqrt() * 8000.0)).sqrt();
        let (out, report) = remeshed_with_report(&mesh, length);
        assert!(report.faces_after > 5 * report.faces_before, "{report:?}");
        let t = crate::mesh::topology::topology(&out).unwrap();
        let mass = mixed_area_mass(&out);
        let h = mean_curvature_signed(&out, &t, &cotan_laplacian(&out), &mass);
        let boundary = t.boundary_vertex_flags(out.n_vertices());
        let interior: Vec<f64> = (0..out.n_vertices())
            .filter(|&v| !boundary[v])
            .map(|v| h[v].abs() * radius)
            .collect();
        let lo = interior.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = interior.iter().copied().fold(0.0, f64::max);
        eprintln!(
            "H R over {} interior vertices: {lo:.3} .. {hi:.3}",
            interior.len()
        );
        let mut by: Vec<(f64, f64, bool)> = (0..out.n_vertices())
            .filter(|&v| !boundary[v])
            .map(|v| {
                (
                    (out.positions[v].z / radius).acos(),
                    h[v] * radius,
                    t.edges
                        .iter()
                        .any(|e| (e[0] == v || e[1] == v) && (boundary[e[0]] || boundary[e[1]])),
                )
            })
            .collect();
        by.sort_by(|a, b| b.1.total_cmp(&a.1));
        eprintln!("worst {:?}", &by[..10]);
        let far: Vec<f64> = by.iter().filter(|x| !x.2).map(|x| x.1).collect();
        eprintln!(
            "away from the rim: {:.3} .. {:.3}",
            far.iter().copied().fold(f64::INFINITY, f64::min),
            far.iter().copied().fold(0.0, f64::max)
        );
        assert!(lo > 0.5 && hi < 1.5, "{lo} {hi}");
        // Every vertex lies within the input's chord error of the sphere.
        let chord = radius * (1.0 - (0.7f64 / 20.0).cos());
        for p in &out.positions {
            assert!((p.length() - radius).abs() < 2.0 * chord, "{p}");
        }
    }
    use crate::corpus::{Triangulation, surface};
    use crate::mesh::topology::topology;

    #[test]
    fn the_same_input_remeshes_to_the_same_mesh() {
        // The remesher's spatial grid is a std HashMap with its own random seed per instance;
        // only lookups go through it, so the result does not depend on the seed.
        let mesh = surface("double_dome").unwrap().mesh(Triangulation::CadLike);
        let length = edge_length_for(&mesh, 2000);
        let a = remeshed(&mesh, length);
        let b = remeshed(&mesh, length);
        assert_eq!(a, b);
    }

    #[test]
    fn a_cad_like_mesh_comes_out_isotropic_with_its_outline_and_its_orientation() {
        let s = surface("shell_l_shaped").unwrap();
        let mesh = s.mesh(Triangulation::CadLike);
        let length = edge_length_for(&mesh, 2000);
        let (out, report) = remeshed_with_report(&mesh, length);
        eprintln!("{report:?}");
        let before = topology(&mesh).unwrap();
        let after = topology(&out).unwrap();
        assert_eq!(after.boundary_loops.len(), before.boundary_loops.len());
        // The input's 2.7 degree slivers are gone; what is left is the short boundary edges,
        // which stay (the outline is kept) and next to which the triangles are isosceles.
        assert!(report.angle_min_after_deg > ANGLE_MIN_DEG, "{report:?}");
        assert!(
            report.edge_ratio_after < report.edge_ratio_before / 3.0,
            "{report:?}"
        );
        // Every boundary vertex of the input is still a boundary vertex, at the same place.
        let outline: Vec<DVec3> = after.boundary_loops[0]
            .iter()
            .map(|&v| out.positions[v])
            .collect();
        for &v in &before.boundary_loops[0] {
            let p = mesh.positions[v];
            assert!(outline.iter().any(|q| q.distance(p) < 1e-12), "{p}");
        }
        // The same side faces up: the summed vector area keeps its direction.
        let normal =
            |m: &TriMesh| -> DVec3 { (0..m.n_faces()).map(|f| m.face_normal_scaled(f)).sum() };
        assert!(normal(&mesh).dot(normal(&out)) > 0.0);
        assert!((out.total_area() / mesh.total_area() - 1.0).abs() < 2e-3);
    }
}
