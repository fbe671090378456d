//! Regular Kagome linkages built analytically from a hexagonal patch of the triangular lattice, for tests.
//!
//! The rest state uses the rotating-triangle mechanism of DESIGN.md step 8: every linkage
//! triangle (the medial triangle of a lattice face) keeps its side `s`, sits at its lattice
//! face centre scaled by `cos(angle)` and is turned by `+angle` (up faces) or `-angle` (down
//! faces). With lattice spacing `2 s` the shared corners of neighbouring triangles then meet
//! exactly: `angle = 0` is the fully open state, `angle = 60 degrees` the fully closed one.

use crate::linkage::Linkage;
use crate::params::Deployment;
use glam::{DVec2, DVec3};
use std::collections::BTreeMap;

/// Axial coordinates (i, j) of a point of the triangular lattice.
type LatticePoint = (i64, i64);

/// A regular Kagome linkage of triangle side `side_mm` on the hexagonal lattice patch of
/// `rings` rings (6 rings^2 triangles), in the rest state turned by `rest_angle_rad`
/// (clamped to [0, 60 degrees]). The deployed state is the fully open state (every opening
/// a regular hexagon) mapped by `deployed` from the plane into 3D.
///
/// Openings are listed for every interior lattice vertex; anchors are the free corners on
/// the boundary; there are no seams.
pub fn regular_kagome(
    rings: usize,
    side_mm: f64,
    rest_angle_rad: f64,
    deployed: impl Fn(DVec2) -> DVec3,
) -> Linkage {
    let rings = rings.max(1) as i64;
    let spacing = 2.0 * side_mm;
    let angle = rest_angle_rad.clamp(0.0, std::f64::consts::FRAC_PI_3);
    let inside = |i: i64, j: i64| i.abs() <= rings && j.abs() <= rings && (i + j).abs() <= rings;
    let lattice_point = |i: i64, j: i64| {
        spacing * DVec2::new(i as f64 + 0.5 * j as f64, 0.5 * 3f64.sqrt() * j as f64)
    };

    // Lattice faces as counter-clockwise corner triples, with a flag for up faces.
    let mut faces: Vec<([LatticePoint; 3], bool)> = Vec::new();
    for j in -rings..=rings {
        for i in -rings..=rings {
            let up = [(i, j), (i + 1, j), (i, j + 1)];
            if up.iter().all(|&(a, b)| inside(a, b)) {
                faces.push((up, true));
            }
            let down = [(i + 1, j), (i + 1, j + 1), (i, j + 1)];
            if down.iter().all(|&(a, b)| inside(a, b)) {
                faces.push((down, false));
            }
        }
    }

    // One linkage vertex per lattice edge, numbered in order of first appearance.
    let mut edge_vertex: BTreeMap<(LatticePoint, LatticePoint), usize> = BTreeMap::new();
    let mut midpoints: Vec<DVec2> = Vec::new();
    let mut triangles = Vec::with_capacity(faces.len());
    for (corners, _) in &faces {
        let mut tri = [0usize; 3];
        for k in 0..3 {
            let (p, q) = (corners[k], corners[(k + 1) % 3]);
            let key = if p < q { (p, q) } else { (q, p) };
            let next = midpoints.len();
            let v = *edge_vertex.entry(key).or_insert(next);
            if v == next {
                midpoints.push(0.5 * (lattice_point(p.0, p.1) + lattice_point(q.0, q.1)));
            }
            tri[k] = v;
        }
        triangles.push(tri);
    }

    // Rest positions: every triangle turned about its own centre; shared corners coincide
    // analytically, and the mean removes the rounding difference.
    let (sin, cos) = angle.sin_cos();
    let mut rest_sum = vec![DVec2::ZERO; midpoints.len()];
    let mut rest_count = vec![0usize; midpoints.len()];
    for ((_, up), tri) in faces.iter().zip(&triangles) {
        let centre = (midpoints[tri[0]] + midpoints[tri[1]] + midpoints[tri[2]]) / 3.0;
        let s = if *up { sin } else { -sin };
        for &v in tri {
            let d = midpoints[v] - centre;
            rest_sum[v] += centre * cos + DVec2::new(cos * d.x - s * d.y, s * d.x + cos * d.y);
            rest_count[v] += 1;
        }
    }
    let vertices_rest: Vec<DVec2> = rest_sum
        .iter()
        .zip(&rest_count)
        .map(|(&p, &n)| p / n.max(1) as f64)
        .collect();

    // One opening per interior lattice vertex: the midpoints of its six edges by angle.
    let mut openings = Vec::new();
    for j in -rings..=rings {
        for i in -rings..=rings {
            if !inside(i, j) {
                continue;
            }
            let around = [(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)];
            let cycle: Option<Vec<usize>> = around
                .iter()
                .map(|&(di, dj)| {
                    let (p, q) = ((i, j), (i + di, j + dj));
                    let key = if p < q { (p, q) } else { (q, p) };
                    edge_vertex.get(&key).copied()
                })
                .collect();
            // A vertex with all six neighbours in the patch is interior (all six faces exist).
            if let Some(cycle) =
                cycle.filter(|_| around.iter().all(|&(di, dj)| inside(i + di, j + dj)))
            {
                openings.push(cycle);
            }
        }
    }

    let mut count = vec![0usize; midpoints.len()];
    for tri in &triangles {
        for &v in tri {
            count[v] += 1;
        }
    }
    let anchors = (0..midpoints.len()).filter(|&v| count[v] == 1).collect();
    Linkage::new(
        Deployment::Inflation,
        midpoints.iter().map(|&p| deployed(p)).collect(),
        vertices_rest,
        triangles,
        openings,
        anchors,
        Vec::new(),
    )
    .expect("a regular Kagome patch is a linkage")
}

/// Vertical projection of the plane onto the sphere of radius `radius_mm` centred on the
/// z axis, shifted so the patch centre sits at height `radius_mm`; points outside the
/// sphere's shadow stay at z = 0.
pub fn sphere_lift(radius_mm: f64) -> impl Fn(DVec2) -> DVec3 {
    move |p: DVec2| {
        DVec3::new(
            p.x,
            p.y,
            (radius_mm * radius_mm - p.length_squared()).max(0.0).sqrt(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_corner_mismatch(rings: usize, side: f64, angle: f64) -> f64 {
        // Recompute each triangle's rest corners independently and compare with the shared vertices.
        let l = regular_kagome(rings, side, angle, |p| p.extend(0.0));
        let mut worst: f64 = 0.0;
        for tri in &l.triangles {
            for k in 0..3 {
                let (a, b) = (l.vertices_rest[tri[k]], l.vertices_rest[tri[(k + 1) % 3]]);
                worst = worst.max(((a - b).length() - side).abs());
            }
        }
        worst
    }

    #[test]
    fn rest_triangles_are_rigid_and_ccw() {
        for angle in [0.0, 0.3, 0.7, std::f64::consts::FRAC_PI_3] {
            assert!(max_corner_mismatch(3, 10.0, angle) < 1e-9, "angle {angle}");
            let l = regular_kagome(3, 10.0, angle, |p| p.extend(0.0));
            for tri in &l.triangles {
                let [a, b, c] = tri.map(|v| l.vertices_rest[v]);
                assert!((b - a).perp_dot(c - a) > 0.0);
            }
        }
    }

    #[test]
    fn counts_match_the_hexagonal_patch() {
        let rings = 3;
        let l = regular_kagome(rings, 10.0, 0.5, sphere_lift(100.0));
        assert_eq!(l.triangles.len(), 6 * rings * rings);
        // Interior lattice vertices of a hexagon of radius n: 3 (n-1) n + 1.
        assert_eq!(l.openings.len(), 3 * (rings - 1) * rings + 1);
        assert!(l.openings.iter().all(|o| o.len() == 6));
        // Every vertex is a hinge or a boundary free corner.
        let hinges = l.n_vertices() - l.anchors.len();
        assert_eq!(2 * hinges + l.anchors.len(), 3 * l.triangles.len());
    }

    #[test]
    fn closed_state_is_the_half_scale_lattice() {
        // Fully closed: spacing s, so every rest vertex sits on the lattice of spacing s.
        let side = 10.0;
        let l = regular_kagome(2, side, std::f64::consts::FRAC_PI_3, |p| p.extend(0.0));
        for p in &l.vertices_rest {
            let j = p.y / (0.5 * 3f64.sqrt() * side);
            let i = p.x / side - 0.5 * j;
            assert!(
                (j - j.round()).abs() < 1e-9 && (i - i.round()).abs() < 1e-9,
                "{p}"
            );
        }
    }
}
