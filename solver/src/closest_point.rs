//! Closest points on a triangle mesh through an R-tree of its triangles (the surface term of the linkage optimisation).

use crate::mesh::TriMesh;
use glam::DVec3;
use rstar::{AABB, PointDistance, RTree, RTreeObject};

/// One mesh triangle as an R-tree entry: its corners and its face index.
#[derive(Clone, Debug)]
struct IndexedTriangle {
    corners: [DVec3; 3],
    face: usize,
}

impl RTreeObject for IndexedTriangle {
    type Envelope = AABB<[f64; 3]>;

    fn envelope(&self) -> Self::Envelope {
        let [a, b, c] = self.corners;
        let (lo, hi) = (a.min(b).min(c), a.max(b).max(c));
        AABB::from_corners(lo.to_array(), hi.to_array())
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
}

impl SurfaceIndex {
    /// Indexes every face whose corner indices are in range (others cannot be located and are skipped).
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.positions.len();
        let triangles = mesh
            .faces
            .iter()
            .enumerate()
            .filter(|(_, face)| face.iter().all(|&v| v < n))
            .map(|(face, &[a, b, c])| IndexedTriangle {
                corners: [mesh.positions[a], mesh.positions[b], mesh.positions[c]],
                face,
            })
            .collect();
        Self {
            tree: RTree::bulk_load(triangles),
        }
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
    use crate::surfaces;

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
        let mesh = surfaces::sphere_cap(1.0, 0.8, 24);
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
}
