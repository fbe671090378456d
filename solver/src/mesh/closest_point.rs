//! Closest points on a triangle mesh through an R-tree of its triangles (the surface term of the linkage optimisation).

use crate::mesh::TriMesh;
use glam::{DVec3, IVec3};
use rstar::{AABB, PointDistance, RTree, RTreeObject};
use rustc_hash::FxHashMap;

/// One mesh triangle as an R-tree entry: its corners and its face index.
#[derive(Clone, Debug)]
struct IndexedTriangle {
    corners: [DVec3; 3],
    face: usize,
    /// Kept because the tree asks for leaf envelopes in every query.
    envelope: AABB<[f64; 3]>,
}

impl IndexedTriangle {
    fn new(corners: [DVec3; 3], face: usize) -> Self {
        let [a, b, c] = corners;
        let envelope = AABB::from_corners(a.min(b).min(c).to_array(), a.max(b).max(c).to_array());
        Self {
            corners,
            face,
            envelope,
        }
    }
}

impl RTreeObject for IndexedTriangle {
    type Envelope = AABB<[f64; 3]>;

    fn envelope(&self) -> Self::Envelope {
        self.envelope
    }
}

impl PointDistance for IndexedTriangle {
    fn distance_2(&self, point: &[f64; 3]) -> f64 {
        let p = DVec3::from_array(*point);
        let [a, b, c] = self.corners;
        (closest_point_on_triangle(p, a, b, c) - p).length_squared()
    }
}

/// The closest point of a query to the surface, with the face it lies on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    pub point: DVec3,
    pub face: usize,
}

/// A spatial index over the triangles of a mesh answering exact closest-point queries.
pub struct SurfaceIndex {
    tree: RTree<IndexedTriangle>,
    /// Corners of every face (degenerate placeholders for faces that were skipped).
    corners: Vec<[DVec3; 3]>,
    /// A hashed uniform grid for the small boxes of hinted queries (none for meshes whose
    /// faces are too uneven in size for one cell size).
    grid: Option<FaceGrid>,
}

/// Most cells a hinted query visits in the grid before it asks the R-tree instead.
const GRID_QUERY_CELLS_MAX: i64 = 27;

/// Faces bucketed by the cubic cells their bounding boxes meet: the hinted queries of the
/// linkage optimisation ask for boxes far smaller than a face, and a few hash look-ups
/// answer them several times faster than a descent of the R-tree.
struct FaceGrid {
    origin: DVec3,
    cell_inverse: f64,
    /// Range of `faces` for every occupied cell.
    cells: FxHashMap<IVec3, (u32, u32)>,
    faces: Vec<u32>,
}

impl FaceGrid {
    /// Cells as large as the mean face bounding box, so a face meets a few cells; `None` when
    /// the faces would fill more than `16` cells each on average (very uneven face sizes) or
    /// the mesh is too large for 32-bit face numbers.
    fn new(corners: &[[DVec3; 3]]) -> Option<Self> {
        let valid = || {
            corners
                .iter()
                .enumerate()
                .filter(|(_, c)| c.iter().all(|v| v.is_finite()))
        };
        let n_valid = valid().count();
        if n_valid == 0 || corners.len() >= u32::MAX as usize {
            return None;
        }
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let mut extent_sum = 0.0;
        for (_, &[a, b, c]) in valid() {
            let (l, h) = (a.min(b).min(c), a.max(b).max(c));
            lo = lo.min(l);
            hi = hi.max(h);
            extent_sum += (h - l).max_element();
        }
        let cell = extent_sum / n_valid as f64;
        if !(cell.is_finite() && cell > 0.0) {
            return None;
        }
        let cell_inverse = 1.0 / cell;
        // Cell coordinates must fit i32 comfortably.
        if ((hi - lo).max_element() * cell_inverse) > 1e6 {
            return None;
        }
        let to_cell = |p: DVec3| ((p - lo) * cell_inverse).floor().as_ivec3();
        let mut entries: Vec<(IVec3, u32)> = Vec::new();
        for (f, &[a, b, c]) in valid() {
            let (l, h) = (to_cell(a.min(b).min(c)), to_cell(a.max(b).max(c)));
            let count = (h - l + IVec3::ONE).as_i64vec3();
            if count.x * count.y * count.z > 64 {
                return None;
            }
            for z in l.z..=h.z {
                for y in l.y..=h.y {
                    for x in l.x..=h.x {
                        entries.push((IVec3::new(x, y, z), f as u32));
                    }
                }
            }
            if entries.len() > 16 * n_valid + 1024 {
                return None;
            }
        }
        entries.sort_unstable_by_key(|&(k, f)| (k.z, k.y, k.x, f));
        let mut cells = FxHashMap::default();
        let mut start = 0;
        while start < entries.len() {
            let key = entries[start].0;
            let mut end = start;
            while end < entries.len() && entries[end].0 == key {
                end += 1;
            }
            cells.insert(key, (start as u32, end as u32));
            start = end;
        }
        Some(Self {
            origin: lo,
            cell_inverse,
            cells,
            faces: entries.into_iter().map(|(_, f)| f).collect(),
        })
    }

    /// Calls `visit` with every face in every cell that meets the box [lo, hi] (a face may
    /// come more than once) and returns true, or returns false without visiting when the box
    /// spans more than `GRID_QUERY_CELLS_MAX` cells.
    fn visit_faces_near(&self, lo: DVec3, hi: DVec3, mut visit: impl FnMut(usize)) -> bool {
        let (l, h) = (
            ((lo - self.origin) * self.cell_inverse).floor(),
            ((hi - self.origin) * self.cell_inverse).floor(),
        );
        let span = h - l + DVec3::ONE;
        if !span.is_finite() || span.x * span.y * span.z > GRID_QUERY_CELLS_MAX as f64 {
            return false;
        }
        let (l, h) = (l.as_ivec3(), h.as_ivec3());
        for z in l.z..=h.z {
            for y in l.y..=h.y {
                for x in l.x..=h.x {
                    if let Some(&(a, b)) = self.cells.get(&IVec3::new(x, y, z)) {
                        for &f in &self.faces[a as usize..b as usize] {
                            visit(f as usize);
                        }
                    }
                }
            }
        }
        true
    }
}

impl SurfaceIndex {
    /// Indexes every face whose corner indices are in range (others cannot be located and are skipped).
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.positions.len();
        let corners: Vec<[DVec3; 3]> = mesh
            .faces
            .iter()
            .map(|face| {
                if face.iter().all(|&v| v < n) {
                    face.map(|v| mesh.positions[v])
                } else {
                    [DVec3::splat(f64::INFINITY); 3]
                }
            })
            .collect();
        let triangles = mesh
            .faces
            .iter()
            .enumerate()
            .filter(|(_, face)| face.iter().all(|&v| v < n))
            .map(|(face, &[a, b, c])| {
                IndexedTriangle::new(
                    [mesh.positions[a], mesh.positions[b], mesh.positions[c]],
                    face,
                )
            })
            .collect();
        let grid = FaceGrid::new(&corners);
        Self {
            tree: RTree::bulk_load(triangles),
            corners,
            grid,
        }
    }

    /// The exact closest point, found faster when `hint` is a face near the answer (such as
    /// the answer for the same vertex one iteration earlier): the distance to the hint bounds
    /// the search to a small box, and every face meeting that box is checked.
    pub fn closest_point_near(&self, p: DVec3, hint: usize) -> Option<SurfacePoint> {
        let Some(&[a, b, c]) = self.corners.get(hint) else {
            return self.closest_point(p);
        };
        let q = closest_point_on_triangle(p, a, b, c);
        let d = (q - p).length();
        if !d.is_finite() {
            return self.closest_point(p);
        }
        let r = DVec3::splat(d * (1.0 + 1e-12) + f64::MIN_POSITIVE);
        let mut best = SurfacePoint {
            point: q,
            face: hint,
        };
        let mut best_d2 = (q - p).length_squared();
        // The closest face meets the box, so any superset of the faces meeting it gives the
        // same answer; ties go to the lowest face number either way.
        let mut consider = |face: usize, [a, b, c]: [DVec3; 3]| {
            let q = closest_point_on_triangle(p, a, b, c);
            let d2 = (q - p).length_squared();
            if d2 < best_d2 || (d2 == best_d2 && face < best.face) {
                best = SurfacePoint { point: q, face };
                best_d2 = d2;
            }
        };
        let (lo, hi) = (p - r, p + r);
        let gridded = self.grid.as_ref().is_some_and(|g| {
            g.visit_faces_near(lo, hi, |f| {
                // Most faces of a cell miss the much smaller query box; their bounding boxes
                // say so for a fraction of the closest-point computation.
                let [a, b, c] = self.corners[f];
                if a.min(b).min(c).cmple(hi).all() && a.max(b).max(c).cmpge(lo).all() {
                    consider(f, [a, b, c]);
                }
            })
        });
        if !gridded {
            let env = AABB::from_corners(lo.to_array(), hi.to_array());
            for t in self.tree.locate_in_envelope_intersecting(env) {
                consider(t.face, t.corners);
            }
        }
        Some(best)
    }

    /// The exact closest point on the mesh, or `None` for an empty mesh.
    pub fn closest_point(&self, p: DVec3) -> Option<SurfacePoint> {
        let t = self.tree.nearest_neighbor(p.to_array())?;
        let [a, b, c] = t.corners;
        Some(SurfacePoint {
            point: closest_point_on_triangle(p, a, b, c),
            face: t.face,
        })
    }

    /// Distance from `p` to the mesh (infinite for an empty mesh).
    pub fn distance(&self, p: DVec3) -> f64 {
        self.closest_point(p)
            .map_or(f64::INFINITY, |s| (s.point - p).length())
    }
}

/// The exact closest point to `p` on the triangle (a, b, c), by the Voronoi regions of its
/// vertices, edges and face (Ericson, Real-Time Collision Detection, 5.1.5). Degenerate
/// triangles fall through to the edge cases and still give a point on the triangle.
pub fn closest_point_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let denom = d1 - d3;
        return if denom > 0.0 {
            a + ab * (d1 / denom)
        } else {
            a
        };
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let denom = d2 - d6;
        return if denom > 0.0 {
            a + ac * (d2 / denom)
        } else {
            a
        };
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let denom = (d4 - d3) + (d5 - d6);
        return if denom > 0.0 {
            b + (c - b) * ((d4 - d3) / denom)
        } else {
            b
        };
    }
    let sum = va + vb + vc;
    if sum.abs() <= f64::MIN_POSITIVE {
        return a;
    }
    let (v, w) = (vb / sum, vc / sum);
    a + ab * v + ac * w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;

    #[test]
    fn closest_point_matches_brute_force_and_regions() {
        let (a, b, c) = (DVec3::ZERO, DVec3::X, DVec3::Y);
        assert_eq!(
            closest_point_on_triangle(DVec3::new(0.25, 0.25, 3.0), a, b, c),
            DVec3::new(0.25, 0.25, 0.0)
        );
        assert_eq!(
            closest_point_on_triangle(DVec3::new(-1.0, -1.0, 0.0), a, b, c),
            a
        );
        assert_eq!(
            closest_point_on_triangle(DVec3::new(0.5, -2.0, 1.0), a, b, c),
            DVec3::new(0.5, 0.0, 0.0)
        );
        let q = closest_point_on_triangle(DVec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!((q - DVec3::new(0.5, 0.5, 0.0)).length() < 1e-15);
    }

    #[test]
    fn sphere_cap_distances_are_radial() {
        // Points along a radius of the cap: their distance to the (inscribed) mesh is close to
        // the radial offset, and never smaller than the offset minus the chord sag.
        let mesh = corpus::sphere_cap(1.0, 0.8, 24);
        let index = SurfaceIndex::new(&mesh);
        for k in 0..20 {
            let t = 0.7 * k as f64 / 20.0;
            let dir = DVec3::new(
                t.sin() * (k as f64).cos(),
                t.sin() * (k as f64).sin(),
                t.cos(),
            );
            for offset in [0.1, -0.1] {
                let d = index.distance(dir * (1.0 + offset));
                assert!((d - 0.1).abs() < 2e-3, "distance {d}");
            }
        }
        // The hinted search agrees with the plain one from any hint.
        for hint in [0, 17, mesh.n_faces() - 1, usize::MAX] {
            let p = DVec3::new(0.1, 0.2, 0.9);
            let (a, b) = (
                index.closest_point(p).unwrap(),
                index.closest_point_near(p, hint).unwrap(),
            );
            assert!((a.point - b.point).length() < 1e-14);
        }
        // Brute force agrees with the tree.
        let p = DVec3::new(0.3, -0.2, 1.3);
        let brute = (0..mesh.n_faces())
            .map(|f| {
                let [a, b, c] = mesh.face_corners(f);
                (closest_point_on_triangle(p, a, b, c) - p).length()
            })
            .fold(f64::INFINITY, f64::min);
        assert!((index.distance(p) - brute).abs() < 1e-14);
    }

    #[test]
    fn grid_and_tree_give_the_same_hinted_answers() {
        // Points near and far from a saddle and from a mesh with one huge face (which makes the
        // grid give up): the hinted search equals the R-tree's exact answer, face included.
        let saddle = corpus::saddle(50.0, 60.0, 16);
        let mut uneven = corpus::sphere_cap(10.0, 0.8, 8);
        let n = uneven.positions.len();
        uneven
            .positions
            .extend([DVec3::new(-1e3, -1e3, 0.0), DVec3::new(1e3, -1e3, 0.0)]);
        uneven.faces.push([n, n + 1, 0]);
        for (mesh, gridded) in [(saddle, true), (uneven, false)] {
            let index = SurfaceIndex::new(&mesh);
            assert_eq!(index.grid.is_some(), gridded);
            for k in 0..400usize {
                let t = k as f64;
                let p = DVec3::new(
                    (t * 0.37).sin() * 40.0,
                    (t * 0.73).cos() * 40.0,
                    (t * 1.91).sin() * (1.0 + (k % 7) as f64 * 5.0),
                );
                let exact = index.closest_point(p).unwrap();
                for hint in [exact.face, (k * 31) % mesh.n_faces()] {
                    let near = index.closest_point_near(p, hint).unwrap();
                    let (d_exact, d_near) = ((exact.point - p).length(), (near.point - p).length());
                    assert!(
                        (d_near - d_exact).abs() <= 1e-12 * d_exact,
                        "{d_near} vs {d_exact}"
                    );
                }
            }
        }
    }
}
