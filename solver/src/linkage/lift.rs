//! Point location in the flattened target mesh and barycentric lifting of flat points to the 3D surface.

use crate::mesh::TriMesh;
use glam::{DVec2, DVec3};
use rstar::{AABB, Envelope, PointDistance, RTree, RTreeObject};

/// Why the flat domain cannot be indexed or a point cannot be lifted.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LiftError {
    #[error(
        "the flattening has {flat} positions but the target mesh has {target} vertices; they must correspond one to one"
    )]
    VertexCountMismatch { flat: usize, target: usize },
    #[error("face {face} refers to vertex {vertex}, which does not exist")]
    FaceOutOfRange { face: usize, vertex: usize },
    #[error("flat position {vertex} is not a finite number")]
    NonFinite { vertex: usize },
    #[error("point ({x}, {y}) lies outside the flat domain and cannot be lifted to the surface")]
    Outside { x: f64, y: f64 },
}

impl LiftError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

/// A flat triangle of the domain as an R-tree entry.
#[derive(Clone, Debug)]
struct FlatTriangle {
    corners: [DVec2; 3],
    face: usize,
}

impl RTreeObject for FlatTriangle {
    type Envelope = AABB<[f64; 2]>;

    fn envelope(&self) -> Self::Envelope {
        let [a, b, c] = self.corners;
        AABB::from_corners(a.min(b).min(c).to_array(), a.max(b).max(c).to_array())
    }
}

impl PointDistance for FlatTriangle {
    fn distance_2(&self, point: &[f64; 2]) -> f64 {
        let p = DVec2::from_array(*point);
        let [a, b, c] = self.corners;
        let q = crate::mesh::closest_point::closest_point_on_triangle(
            p.extend(0.0),
            a.extend(0.0),
            b.extend(0.0),
            c.extend(0.0),
        );
        (q.truncate() - p).length_squared()
    }

    /// Containment by the bounding box only: `locate` applies the exact barycentric test with
    /// slack, which the exact distance (zero only up to rounding) could not.
    fn contains_point(&self, point: &[f64; 2]) -> bool {
        self.envelope().contains_point(point)
    }
}

/// Where a flat point lies: a face of the flat mesh and barycentric coordinates in it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlatLocation {
    pub face: usize,
    pub barycentric: [f64; 3],
}

/// An R-tree over the faces of the flattened mesh for point location.
pub struct FlatLocator {
    tree: RTree<FlatTriangle>,
    /// Barycentric slack for points on shared edges, relative (coordinates are unit-free).
    slack: f64,
}

impl FlatLocator {
    /// Indexes the flat faces; `flat[v]` is the flat position of target vertex v.
    pub fn new(target: &TriMesh, flat: &[DVec2]) -> Result<Self, LiftError> {
        if flat.len() != target.n_vertices() {
            return Err(LiftError::VertexCountMismatch {
                flat: flat.len(),
                target: target.n_vertices(),
            });
        }
        if let Some(vertex) = flat.iter().position(|p| !p.is_finite()) {
            return Err(LiftError::NonFinite { vertex });
        }
        let mut triangles = Vec::with_capacity(target.n_faces());
        for (face, f) in target.faces.iter().enumerate() {
            if let Some(&vertex) = f.iter().find(|&&v| v >= flat.len()) {
                return Err(LiftError::FaceOutOfRange { face, vertex });
            }
            triangles.push(FlatTriangle {
                corners: [flat[f[0]], flat[f[1]], flat[f[2]]],
                face,
            });
        }
        Ok(Self {
            tree: RTree::bulk_load(triangles),
            slack: 1e-10,
        })
    }

    /// The face containing `p` (on a shared edge, the face where `p` is deepest inside, then
    /// the lowest face index), or `None` outside the domain.
    pub fn locate(&self, p: DVec2) -> Option<FlatLocation> {
        let mut best: Option<(f64, FlatLocation)> = None;
        for t in self.tree.locate_all_at_point(p.to_array()) {
            let Some(bary) = barycentric(p, t.corners) else {
                continue;
            };
            let depth = bary[0].min(bary[1]).min(bary[2]);
            if depth < -self.slack {
                continue;
            }
            let better = match best {
                None => true,
                Some((d, loc)) => depth > d || (depth == d && t.face < loc.face),
            };
            if better {
                best = Some((
                    depth,
                    FlatLocation {
                        face: t.face,
                        barycentric: bary,
                    },
                ));
            }
        }
        best.map(|(_, loc)| loc)
    }

    /// Like `locate`, but a point outside the domain snaps to the nearest face (barycentric
    /// coordinates clamped); also returns how far the point was from the domain.
    pub fn locate_nearest(&self, p: DVec2) -> Option<(FlatLocation, f64)> {
        if let Some(loc) = self.locate(p) {
            return Some((loc, 0.0));
        }
        let t = self.tree.nearest_neighbor(p.to_array())?;
        let [a, b, c] = t.corners.map(|q| q.extend(0.0));
        let q = crate::mesh::closest_point::closest_point_on_triangle(p.extend(0.0), a, b, c)
            .truncate();
        let bary = barycentric(q, t.corners)?.map(|b| b.max(0.0));
        let s: f64 = bary.iter().sum();
        Some((
            FlatLocation {
                face: t.face,
                barycentric: bary.map(|b| b / s),
            },
            (q - p).length(),
        ))
    }

    /// Size of the domain (its bounding-box diagonal), the scale for rounding tolerances.
    pub fn domain_size(&self) -> f64 {
        let env = self.tree.root().envelope();
        let (lo, hi) = (
            DVec2::from_array(env.lower()),
            DVec2::from_array(env.upper()),
        );
        (hi - lo).length()
    }
}

/// Barycentric coordinates of `p` in the triangle, or `None` for a degenerate triangle.
pub fn barycentric(p: DVec2, [a, b, c]: [DVec2; 3]) -> Option<[f64; 3]> {
    let area = (b - a).perp_dot(c - a);
    if area == 0.0 || !area.is_finite() {
        return None;
    }
    let wa = (b - p).perp_dot(c - p) / area;
    let wb = (c - p).perp_dot(a - p) / area;
    Some([wa, wb, 1.0 - wa - wb])
}

/// The point of the target surface at a flat location.
pub fn lifted_point(target: &TriMesh, loc: &FlatLocation) -> DVec3 {
    let [a, b, c] = target.faces[loc.face];
    let [u, v, w] = loc.barycentric;
    target.positions[a] * u + target.positions[b] * v + target.positions[c] * w
}

/// Interpolates a per-vertex field (such as the log scale) at a flat location.
pub fn interpolated(field: &[f64], target: &TriMesh, loc: &FlatLocation) -> f64 {
    let [a, b, c] = target.faces[loc.face];
    let [u, v, w] = loc.barycentric;
    let get = |i: usize| field.get(i).copied().unwrap_or(0.0);
    get(a) * u + get(b) * v + get(c) * w
}

/// Lifts every flat point to the surface; a point outside the domain beyond rounding
/// (1e-9 of the domain size) is an error.
pub fn lifted_points(
    target: &TriMesh,
    locator: &FlatLocator,
    points: &[DVec2],
) -> Result<Vec<DVec3>, LiftError> {
    let tolerance = 1e-9 * locator.domain_size();
    points
        .iter()
        .map(|&p| match locator.locate_nearest(p) {
            Some((loc, d)) if d <= tolerance => Ok(lifted_point(target, &loc)),
            _ => Err(LiftError::Outside { x: p.x, y: p.y }),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;

    #[test]
    fn lifting_a_height_field_by_its_projection_reproduces_the_surface() {
        let mesh = corpus::paraboloid_dome(1.0, 0.3, 10);
        let flat: Vec<DVec2> = mesh.positions.iter().map(|p| p.truncate()).collect();
        let locator = FlatLocator::new(&mesh, &flat).unwrap();
        // Every mesh vertex lifts to itself.
        let lifted = lifted_points(&mesh, &locator, &flat).unwrap();
        for (a, b) in lifted.iter().zip(&mesh.positions) {
            assert!((*a - *b).length() < 1e-12);
        }
        // Interior points land on the piecewise-linear surface: within the chord sag of the paraboloid.
        for k in 0..50 {
            let t = k as f64 * 0.37;
            let p = DVec2::new(
                0.8 * (k as f64 / 50.0) * t.cos(),
                0.8 * (k as f64 / 50.0) * t.sin(),
            );
            let q = lifted_points(&mesh, &locator, &[p]).unwrap()[0];
            assert!((q.z - 0.3 * (1.0 - p.length_squared())).abs() < 0.01);
        }
        assert!(matches!(
            lifted_points(&mesh, &locator, &[DVec2::new(2.0, 0.0)]),
            Err(LiftError::Outside { .. })
        ));
    }
}
