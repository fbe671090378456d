//! Surfaces generated in code: analytic ones where exact answers are known (disks, sphere caps, paraboloids, saddles, cylinders, bumps) and the realistic named corpus (`realistic`).

mod domain;
mod membrane;
pub mod realistic;

use crate::mesh::TriMesh;
pub use domain::Triangulation;
use glam::{DVec2, DVec3};
pub use realistic::{Surface, Verdict, surface, surfaces};
use std::f64::consts::PI;

/// A triangulated unit disk of `rings` concentric rings (ring k has 6k vertices), so the
/// triangles are nearly equilateral; about 3 rings^2 vertices and 6 rings^2 faces.
/// Faces are counter-clockwise seen from +z.
pub fn unit_disk(rings: usize) -> (Vec<DVec2>, Vec<[usize; 3]>) {
    let rings = rings.max(1);
    let mut points = vec![DVec2::ZERO];
    let mut ring_start = vec![0usize];
    for k in 1..=rings {
        ring_start.push(points.len());
        let r = k as f64 / rings as f64;
        let n = 6 * k;
        for j in 0..n {
            let t = 2.0 * PI * j as f64 / n as f64;
            points.push(DVec2::new(r * t.cos(), r * t.sin()));
        }
    }
    let mut faces = Vec::new();
    for k in 1..=rings {
        // Stitch ring k-1 (inner, n_in vertices) to ring k (outer, n_out) by walking both by angle.
        let (n_in, n_out) = (if k == 1 { 1 } else { 6 * (k - 1) }, 6 * k);
        let (s_in, s_out) = (ring_start[k - 1], ring_start[k]);
        let (mut i, mut o) = (0usize, 0usize);
        while i < n_in || o < n_out {
            let angle_in = if n_in == 1 {
                f64::INFINITY
            } else {
                (i as f64 + 0.5) / n_in as f64
            };
            let angle_out = (o as f64 + 0.5) / n_out as f64;
            let inner = s_in + i % n_in;
            let outer = s_out + o % n_out;
            if o < n_out && (angle_out <= angle_in || i >= n_in) {
                faces.push([inner, outer, s_out + (o + 1) % n_out]);
                o += 1;
            } else {
                faces.push([inner, outer, s_in + (i + 1) % n_in]);
                i += 1;
            }
            if n_in == 1 && o == n_out {
                break;
            }
        }
    }
    (points, faces)
}

/// The graph of `height` over a disk of `radius` (mm), triangulated with `rings` rings.
pub fn height_field(rings: usize, radius: f64, height: impl Fn(f64, f64) -> f64) -> TriMesh {
    let (points, faces) = unit_disk(rings);
    let positions = points
        .iter()
        .map(|p| {
            let (x, y) = (p.x * radius, p.y * radius);
            DVec3::new(x, y, height(x, y))
        })
        .collect();
    TriMesh::new(positions, faces)
}

/// A flat disk of the given radius in the z = 0 plane.
pub fn flat_disk(radius: f64, rings: usize) -> TriMesh {
    height_field(rings, radius, |_, _| 0.0)
}

/// A spherical cap of sphere radius `radius` spanning `half_angle` (radians) from the pole
/// at +z, with outward normals (mean curvature 1 / radius). Vertices lie exactly on the sphere.
pub fn sphere_cap(radius: f64, half_angle: f64, rings: usize) -> TriMesh {
    let (points, faces) = unit_disk(rings);
    // Equal steps in polar angle keep the triangles well shaped on the sphere.
    let positions = points
        .iter()
        .map(|p| {
            let rho = p.length();
            let theta = rho * half_angle;
            let phi = p.y.atan2(p.x);
            radius
                * DVec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                )
        })
        .collect();
    TriMesh::new(positions, faces)
}

/// The paraboloid dome z = height (1 - (r / radius)^2) over a disk of `radius`.
pub fn paraboloid_dome(radius: f64, height: f64, rings: usize) -> TriMesh {
    height_field(rings, radius, |x, y| {
        height * (1.0 - (x * x + y * y) / (radius * radius))
    })
}

/// The saddle z = (x^2 - y^2) / (2 curvature_radius) over a disk of `radius`; H = 0 at the centre.
pub fn saddle(radius: f64, curvature_radius: f64, rings: usize) -> TriMesh {
    height_field(rings, radius, |x, y| {
        (x * x - y * y) / (2.0 * curvature_radius)
    })
}

/// Two Gaussian bumps on an elongated dome: positive mean curvature everywhere for the
/// default proportions, but negative Gaussian curvature in the valley between the bumps.
pub fn two_bump_dome(length: f64, rings: usize) -> TriMesh {
    let (points, faces) = unit_disk(rings);
    let (a, b) = (0.5 * length, 0.25 * length);
    let positions = points
        .iter()
        .map(|p| {
            let (x, y) = (p.x * a, p.y * b);
            let base = 1.0 - (p.x * p.x + p.y * p.y);
            let bump = |cx: f64| (-((x - cx).powi(2) + y * y) / (0.08 * length * length)).exp();
            let z = 0.18 * length * base
                + 0.08 * length * (bump(-0.22 * length) + bump(0.22 * length)) * base;
            DVec3::new(x, y, z)
        })
        .collect();
    TriMesh::new(positions, faces)
}

/// A patch of a cylinder of `radius` around the y axis, spanning `angle` radians and
/// `length` along y, outward normals (H = 1 / (2 radius)), as an n by n grid split into triangles.
pub fn cylinder_patch(radius: f64, angle: f64, length: f64, n: usize) -> TriMesh {
    let n = n.max(1);
    let mut positions = Vec::with_capacity((n + 1) * (n + 1));
    for j in 0..=n {
        for i in 0..=n {
            let t = angle * (i as f64 / n as f64 - 0.5);
            let y = length * (j as f64 / n as f64 - 0.5);
            positions.push(DVec3::new(radius * t.sin(), y, radius * t.cos()));
        }
    }
    let id = |i: usize, j: usize| j * (n + 1) + i;
    let mut faces = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            // Alternate the diagonal so the mesh has no preferred direction.
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            // Counter-clockwise seen from outside: (b - a) x (d - a) points away from the axis.
            if (i + j) % 2 == 0 {
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            } else {
                faces.push([a, b, d]);
                faces.push([b, c, d]);
            }
        }
    }
    TriMesh::new(positions, faces)
}

/// A disk-shaped patch of Enneper's minimal surface (H = 0 everywhere) with parameter radius `r`.
pub fn enneper_patch(r: f64, rings: usize) -> TriMesh {
    let (points, faces) = unit_disk(rings);
    let positions = points
        .iter()
        .map(|p| {
            let (u, v) = (p.x * r, p.y * r);
            DVec3::new(
                u - u * u * u / 3.0 + u * v * v,
                v - v * v * v / 3.0 + u * u * v,
                u * u - v * v,
            )
        })
        .collect();
    TriMesh::new(positions, faces)
}

/// The regular solid a geodesic sphere is built on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Solid {
    /// Six vertices of degree four (the cones of 240 degrees, T6 of the cones memo).
    Octahedron,
    /// Twelve vertices of degree five (the cones of 300 degrees, T7).
    Icosahedron,
}

impl Solid {
    /// Unit vertices and counter-clockwise (outward) faces.
    pub fn vertices_and_faces(self) -> (Vec<DVec3>, Vec<[usize; 3]>) {
        match self {
            Solid::Octahedron => (
                vec![
                    DVec3::X,
                    DVec3::NEG_X,
                    DVec3::Y,
                    DVec3::NEG_Y,
                    DVec3::Z,
                    DVec3::NEG_Z,
                ],
                vec![
                    [0, 2, 4],
                    [2, 1, 4],
                    [1, 3, 4],
                    [3, 0, 4],
                    [2, 0, 5],
                    [1, 2, 5],
                    [3, 1, 5],
                    [0, 3, 5],
                ],
            ),
            Solid::Icosahedron => {
                let t = (1.0 + 5f64.sqrt()) / 2.0;
                let v = [
                    [-1.0, t, 0.0],
                    [1.0, t, 0.0],
                    [-1.0, -t, 0.0],
                    [1.0, -t, 0.0],
                    [0.0, -1.0, t],
                    [0.0, 1.0, t],
                    [0.0, -1.0, -t],
                    [0.0, 1.0, -t],
                    [t, 0.0, -1.0],
                    [t, 0.0, 1.0],
                    [-t, 0.0, -1.0],
                    [-t, 0.0, 1.0],
                ];
                let faces = vec![
                    [0, 11, 5],
                    [0, 5, 1],
                    [0, 1, 7],
                    [0, 7, 10],
                    [0, 10, 11],
                    [1, 5, 9],
                    [5, 11, 4],
                    [11, 10, 2],
                    [10, 7, 6],
                    [7, 1, 8],
                    [3, 9, 4],
                    [3, 4, 2],
                    [3, 2, 6],
                    [3, 6, 8],
                    [3, 8, 9],
                    [4, 9, 5],
                    [2, 4, 11],
                    [6, 2, 10],
                    [8, 6, 7],
                    [9, 8, 1],
                ];
                (
                    v.iter()
                        .map(|p| DVec3::from_array(*p).normalize())
                        .collect(),
                    faces,
                )
            }
        }
    }
}

/// A closed sphere of `radius` triangulated as the geodesic sphere of `solid` at `frequency`:
/// each face of the solid split into frequency^2 triangles, projected onto the sphere. The
/// solid's vertices stay vertices (where its cones go), and the faces point outwards.
pub fn geodesic_sphere(radius: f64, solid: Solid, frequency: usize) -> TriMesh {
    let (corners, solid_faces) = solid.vertices_and_faces();
    let n = frequency.max(1);
    let mut index: std::collections::BTreeMap<[i64; 3], usize> = Default::default();
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    // Points on shared edges are computed from different faces; a quantised key merges them.
    let mut vertex = |p: DVec3| -> usize {
        let key = (p * 1e9).round().to_array().map(|c| c as i64);
        *index.entry(key).or_insert_with(|| {
            positions.push(p.normalize() * radius);
            positions.len() - 1
        })
    };
    for f in &solid_faces {
        let (a, b, c) = (corners[f[0]], corners[f[1]], corners[f[2]]);
        let point = |i: usize, j: usize| {
            a + (b - a) * (i as f64 / n as f64) + (c - a) * (j as f64 / n as f64)
        };
        let grid: Vec<Vec<usize>> = (0..=n)
            .map(|i| (0..=n - i).map(|j| vertex(point(i, j))).collect())
            .collect();
        for i in 0..n {
            for j in 0..n - i {
                faces.push([grid[i][j], grid[i + 1][j], grid[i][j + 1]]);
                if i + j + 1 < n {
                    faces.push([grid[i + 1][j], grid[i + 1][j + 1], grid[i][j + 1]]);
                }
            }
        }
    }
    TriMesh::new(positions, faces)
}

/// A latitude-longitude sphere as CAD tools export one: `segments` around, `rings` from pole
/// to pole, fans of `segments` triangles at the poles and slivers next to them. Faces point
/// outwards.
pub fn uv_sphere(radius: f64, segments: usize, rings: usize) -> TriMesh {
    let (nu, nv) = (segments.max(3), rings.max(2));
    let mut positions = vec![DVec3::new(0.0, 0.0, radius)];
    for i in 1..nv {
        let theta = PI * i as f64 / nv as f64;
        for j in 0..nu {
            let phi = 2.0 * PI * j as f64 / nu as f64;
            positions.push(
                radius
                    * DVec3::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ),
            );
        }
    }
    positions.push(DVec3::new(0.0, 0.0, -radius));
    let at = |i: usize, j: usize| 1 + (i - 1) * nu + j % nu;
    let south = positions.len() - 1;
    let mut faces = Vec::new();
    for j in 0..nu {
        faces.push([0, at(1, j), at(1, j + 1)]);
        faces.push([south, at(nv - 1, j + 1), at(nv - 1, j)]);
    }
    for i in 1..nv - 1 {
        for j in 0..nu {
            let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
            faces.push([a, c, d]);
            faces.push([a, d, b]);
        }
    }
    TriMesh::new(positions, faces)
}
