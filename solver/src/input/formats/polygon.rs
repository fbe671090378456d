//! Triangulation of polygon faces (quads, n-gons): fans for convex planar ones, ear clipping otherwise.

use super::ReadError;
use glam::{DVec2, DVec3};

/// Ear clipping here is the simple quadratic-per-ear kind, so very large non-convex polygons
/// are rejected rather than allowed to take minutes; real meshes have small faces.
const EAR_CLIPPING_CORNERS_MAX: usize = 256;

/// Relative tolerance for planarity and convexity tests, scaled by the polygon size.
const RELATIVE_TOLERANCE: f64 = 1e-9;

/// How many polygons were split, and how.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct TriangulationStats {
    pub polygons: usize,
    pub fans: usize,
    pub ear_clipped: usize,
}

/// Appends the triangles of polygon `face` (vertex indices `corners`, all in range) to `out`,
/// keeping the polygon's orientation.
pub(crate) fn triangulate_polygon(
    positions: &[DVec3],
    corners: &[usize],
    face: usize,
    stats: &mut TriangulationStats,
    out: &mut Vec<[usize; 3]>,
) -> Result<(), ReadError> {
    match corners {
        [] | [_] | [_, _] => {
            return Err(ReadError::TooFewCorners {
                face,
                corners: corners.len(),
            });
        }
        &[a, b, c] => {
            out.push([a, b, c]);
            return Ok(());
        }
        _ => {}
    }
    let point = |i: usize| positions.get(corners[i]).copied().unwrap_or(DVec3::ZERO);
    let n = corners.len();
    let centre = (0..n).map(point).sum::<DVec3>() / n as f64;
    // Newell's normal: robust for non-convex and slightly non-planar polygons.
    let normal: DVec3 = (0..n)
        .map(|i| (point(i) - centre).cross(point((i + 1) % n) - centre))
        .sum();
    let size = (0..n)
        .map(|i| (point(i) - centre).length())
        .fold(0.0, f64::max);
    if normal.length().is_nan() || normal.length() <= 0.0 || !size.is_finite() {
        return Err(ReadError::BadPolygon {
            face,
            reason: "its corners are collinear or not finite".into(),
        });
    }
    let unit = normal.normalize();
    let tolerance = RELATIVE_TOLERANCE * size;
    stats.polygons += 1;
    let planar = (0..n).all(|i| (point(i) - centre).dot(unit).abs() <= tolerance);
    let convex = (0..n).all(|i| {
        let (p, q, r) = (point((i + n - 1) % n), point(i), point((i + 1) % n));
        (q - p).cross(r - q).dot(unit) > -tolerance * size
    });
    if planar && convex {
        stats.fans += 1;
        out.extend((1..n - 1).map(|i| [corners[0], corners[i], corners[i + 1]]));
        return Ok(());
    }
    if n > EAR_CLIPPING_CORNERS_MAX {
        return Err(ReadError::BadPolygon {
            face,
            reason: format!(
                "it has {n} corners and is not convex and planar; split it into polygons of at most {EAR_CLIPPING_CORNERS_MAX} corners"
            ),
        });
    }
    // Project onto the polygon's plane, in a frame where the polygon runs counter-clockwise.
    let u = unit.any_orthonormal_vector();
    let v = unit.cross(u);
    let flat: Vec<DVec2> = (0..n)
        .map(|i| DVec2::new((point(i) - centre).dot(u), (point(i) - centre).dot(v)))
        .collect();
    let mut remaining: Vec<usize> = (0..n).collect();
    let mut triangles = Vec::with_capacity(n - 2);
    while remaining.len() > 3 {
        let m = remaining.len();
        let ear = (0..m).find(|&k| {
            let (ia, ib, ic) = (
                remaining[(k + m - 1) % m],
                remaining[k],
                remaining[(k + 1) % m],
            );
            let (a, b, c) = (flat[ia], flat[ib], flat[ic]);
            (b - a).perp_dot(c - b) > 0.0
                && remaining
                    .iter()
                    .filter(|&&j| j != ia && j != ib && j != ic)
                    .all(|&j| !inside_or_on_triangle(flat[j], a, b, c))
        });
        let Some(k) = ear else {
            return Err(ReadError::BadPolygon {
                face,
                reason: "it is self-intersecting (no ear to clip)".into(),
            });
        };
        triangles.push([
            remaining[(k + m - 1) % m],
            remaining[k],
            remaining[(k + 1) % m],
        ]);
        remaining.remove(k);
    }
    triangles.push([remaining[0], remaining[1], remaining[2]]);
    stats.ear_clipped += 1;
    out.extend(triangles.iter().map(|t| t.map(|i| corners[i])));
    Ok(())
}

fn inside_or_on_triangle(p: DVec2, a: DVec2, b: DVec2, c: DVec2) -> bool {
    let d1 = (b - a).perp_dot(p - a);
    let d2 = (c - b).perp_dot(p - b);
    let d3 = (a - c).perp_dot(p - c);
    d1 >= 0.0 && d2 >= 0.0 && d3 >= 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn area_sum(positions: &[DVec3], tris: &[[usize; 3]]) -> DVec3 {
        tris.iter()
            .map(|&[a, b, c]| {
                0.5 * (positions[b] - positions[a]).cross(positions[c] - positions[a])
            })
            .sum()
    }

    #[test]
    fn square_is_fanned_keeping_orientation() {
        let p = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        let mut out = Vec::new();
        let mut stats = TriangulationStats::default();
        triangulate_polygon(&p, &[0, 1, 2, 3], 0, &mut stats, &mut out).unwrap();
        assert_eq!(out.len(), 2);
        assert_eq!(
            stats,
            TriangulationStats {
                polygons: 1,
                fans: 1,
                ear_clipped: 0
            }
        );
        assert!((area_sum(&p, &out) - DVec3::new(0.0, 0.0, 1.0)).length() < 1e-12);
    }

    #[test]
    fn non_convex_polygon_is_ear_clipped_with_exact_area() {
        // An L shape of area 3 whose fan from corner 0 would overlap itself.
        let p: Vec<DVec3> = [
            (0.0, 0.0),
            (2.0, 0.0),
            (2.0, 1.0),
            (1.0, 1.0),
            (1.0, 2.0),
            (0.0, 2.0),
        ]
        .iter()
        .map(|&(x, y)| DVec3::new(x, y, 0.0))
        .collect();
        let corners = [3, 4, 5, 0, 1, 2];
        let mut out = Vec::new();
        let mut stats = TriangulationStats::default();
        triangulate_polygon(&p, &corners, 0, &mut stats, &mut out).unwrap();
        assert_eq!(stats.ear_clipped, 1);
        assert_eq!(out.len(), 4);
        let total: f64 = out
            .iter()
            .map(|&[a, b, c]| 0.5 * (p[b] - p[a]).cross(p[c] - p[a]).z)
            .sum();
        assert!((total - 3.0).abs() < 1e-12);
        assert!(
            out.iter()
                .all(|&[a, b, c]| (p[b] - p[a]).cross(p[c] - p[a]).z > 0.0)
        );
    }

    #[test]
    fn collinear_and_tiny_polygons_are_rejected() {
        let p = vec![DVec3::ZERO, DVec3::X, 2.0 * DVec3::X, 3.0 * DVec3::X];
        let mut out = Vec::new();
        let mut stats = TriangulationStats::default();
        assert!(matches!(
            triangulate_polygon(&p, &[0, 1, 2, 3], 7, &mut stats, &mut out),
            Err(ReadError::BadPolygon { face: 7, .. })
        ));
        assert!(matches!(
            triangulate_polygon(&p, &[0, 1], 2, &mut stats, &mut out),
            Err(ReadError::TooFewCorners {
                face: 2,
                corners: 2
            })
        ));
    }
}
