//! Quality figures of a linkage: equilateral error, co-circularity, distance to the surface, coverage, rest-state rigidity and overlaps.

use crate::mesh::closest_point::SurfaceIndex;
use crate::projective::circle_projection;
use glam::{DVec2, DVec3};
use rstar::{AABB, RTree, RTreeObject};

/// Mean edge length over all triangles (0 without triangles).
pub fn mean_edge_length(positions: &[DVec3], triangles: &[[usize; 3]]) -> f64 {
    let mut sum = 0.0;
    for t in triangles {
        for k in 0..3 {
            sum += (positions[t[k]] - positions[t[(k + 1) % 3]]).length();
        }
    }
    if triangles.is_empty() {
        0.0
    } else {
        sum / (3 * triangles.len()) as f64
    }
}

/// (longest - shortest side) / mean side of every triangle, infinite for a degenerate one.
pub fn equilateral_errors(positions: &[DVec3], triangles: &[[usize; 3]]) -> Vec<f64> {
    triangles
        .iter()
        .map(|t| {
            let s = [0, 1, 2].map(|k| (positions[t[k]] - positions[t[(k + 1) % 3]]).length());
            let (lo, hi) = (s[0].min(s[1]).min(s[2]), s[0].max(s[1]).max(s[2]));
            let mean = (s[0] + s[1] + s[2]) / 3.0;
            if mean > 0.0 {
                (hi - lo) / mean
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// Max over triangles of `equilateral_errors`.
pub fn equilateral_error(positions: &[DVec3], triangles: &[[usize; 3]]) -> f64 {
    equilateral_errors(positions, triangles)
        .into_iter()
        .fold(0.0, f64::max)
}

/// Max over openings of the largest distance of a vertex from the opening's fitted circle
/// (in its fitted plane), relative to the mean edge length of the linkage.
pub fn cocircularity_error(positions: &[DVec3], openings: &[Vec<usize>], mean_edge: f64) -> f64 {
    let worst = openings
        .iter()
        .map(|o| {
            let mean = o.iter().map(|&v| positions[v]).sum::<DVec3>() / o.len() as f64;
            let pts: Vec<DVec3> = o.iter().map(|&v| positions[v] - mean).collect();
            let q = circle_projection(&pts, 3);
            pts.iter()
                .zip(&q)
                .map(|(a, b)| (*a - *b).length())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    if mean_edge > 0.0 {
        worst / mean_edge
    } else {
        f64::INFINITY
    }
}

/// Max distance of a vertex from the surface over the surface's bounding-box diagonal.
pub fn surface_distance_relative(
    positions: &[DVec3],
    surface: &SurfaceIndex,
    bbox_diagonal: f64,
) -> f64 {
    let worst = positions
        .iter()
        .map(|&p| surface.distance(p))
        .fold(0.0, f64::max);
    if bbox_diagonal > 0.0 {
        worst / bbox_diagonal
    } else {
        f64::INFINITY
    }
}

#[derive(Clone, Copy)]
struct IndexedPoint(DVec3);

impl RTreeObject for IndexedPoint {
    type Envelope = AABB<[f64; 3]>;
    fn envelope(&self) -> Self::Envelope {
        AABB::from_point(self.0.to_array())
    }
}

impl rstar::PointDistance for IndexedPoint {
    fn distance_2(&self, point: &[f64; 3]) -> f64 {
        (self.0 - DVec3::from_array(*point)).length_squared()
    }
}

/// Max over target vertices of the distance to the nearest linkage vertex, in units of `spacing`.
pub fn coverage_spacings(target_points: &[DVec3], linkage_points: &[DVec3], spacing: f64) -> f64 {
    let tree = RTree::bulk_load(linkage_points.iter().map(|&p| IndexedPoint(p)).collect());
    let worst = target_points
        .iter()
        .map(|p| {
            tree.nearest_neighbor(p.to_array())
                .map_or(f64::INFINITY, |q| (q.0 - *p).length())
        })
        .fold(0.0, f64::max);
    if spacing > 0.0 {
        worst / spacing
    } else {
        f64::INFINITY
    }
}

/// Max over triangle edges of |rest length - deployed length| / deployed length.
pub fn rest_edge_error(rest: &[DVec2], deployed: &[DVec3], triangles: &[[usize; 3]]) -> f64 {
    let mut worst: f64 = 0.0;
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let d = (deployed[a] - deployed[b]).length();
            let r = (rest[a] - rest[b]).length();
            worst = worst.max(if d > 0.0 {
                (r - d).abs() / d
            } else {
                f64::INFINITY
            });
        }
    }
    worst
}

/// Rest triangles that are mirrored (clockwise or degenerate).
pub fn mirrored_triangles(rest: &[DVec2], triangles: &[[usize; 3]]) -> usize {
    triangles
        .iter()
        .filter(|t| {
            let [a, b, c] = t.map(|v| rest[v]);
            (b - a).perp_dot(c - a) <= 0.0
        })
        .count()
}

#[derive(Clone, Copy)]
struct FlatTriangle {
    corners: [DVec2; 3],
    index: usize,
}

impl RTreeObject for FlatTriangle {
    type Envelope = AABB<[f64; 2]>;
    fn envelope(&self) -> Self::Envelope {
        let [a, b, c] = self.corners;
        AABB::from_corners(a.min(b).min(c).to_array(), a.max(b).max(c).to_array())
    }
}

/// True when the interiors of two counter-clockwise triangles intersect by more than
/// `tolerance` (a length): no edge normal separates them (separating axis theorem).
pub fn interiors_overlap(p: [DVec2; 3], q: [DVec2; 3], tolerance: f64) -> bool {
    for (tri, other) in [(p, q), (q, p)] {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            let edge = b - a;
            let len = edge.length();
            if len == 0.0 {
                continue;
            }
            // Outward normal of a ccw triangle; the triangle lies at signed distance <= 0.
            let n = DVec2::new(edge.y, -edge.x) / len;
            let min_other = other
                .iter()
                .map(|&v| n.dot(v - a))
                .fold(f64::INFINITY, f64::min);
            if min_other >= -tolerance {
                return false;
            }
        }
    }
    true
}

/// Number of pairs of rest triangles whose interiors overlap, over all pairs (an R-tree over
/// all triangles finds the candidates, not only the linkage neighbours).
pub fn overlapping_pairs(rest: &[DVec2], triangles: &[[usize; 3]], tolerance: f64) -> usize {
    let items: Vec<FlatTriangle> = triangles
        .iter()
        .enumerate()
        .map(|(index, t)| FlatTriangle {
            corners: t.map(|v| rest[v]),
            index,
        })
        .collect();
    let tree = RTree::bulk_load(items.clone());
    let mut count = 0;
    for t in &items {
        for o in tree.locate_in_envelope_intersecting(t.envelope()) {
            if o.index > t.index && interiors_overlap(t.corners, o.corners, tolerance) {
                count += 1;
            }
        }
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_detects_interpenetration_but_not_touching() {
        let a = [DVec2::ZERO, DVec2::X, DVec2::Y];
        let touching = [DVec2::X, DVec2::new(1.0, 1.0), DVec2::Y];
        let shared_corner = [DVec2::X, DVec2::new(2.0, 0.0), DVec2::new(1.5, 1.0)];
        let through = [
            DVec2::new(0.2, 0.2),
            DVec2::new(2.0, 0.2),
            DVec2::new(0.2, 2.0),
        ];
        assert!(!interiors_overlap(a, touching, 1e-12));
        assert!(!interiors_overlap(a, shared_corner, 1e-12));
        assert!(interiors_overlap(a, through, 1e-12));
        let rest = [a, touching, through].concat();
        let tris = [[0, 1, 2], [3, 4, 5], [6, 7, 8]];
        assert_eq!(overlapping_pairs(&rest, &tris, 1e-12), 2);
        assert_eq!(mirrored_triangles(&rest, &[[0, 2, 1], [0, 1, 2]]), 1);
    }
}
