//! Generated target surfaces with an exactly or nearly conformal flat map, for tests of the linkage stages.

#![allow(dead_code)]

use glam::DVec2;
use solver::corpus;
use solver::mesh::TriMesh;
use std::f64::consts::PI;

/// A shallow paraboloid dome (radius 100 mm, height 15 mm) flattened by its xy projection,
/// which is close to conformal for a shallow dome.
pub fn shallow_dome() -> (TriMesh, Vec<DVec2>) {
    let mesh = corpus::paraboloid_dome(100.0, 15.0, 20);
    let flat = mesh.positions.iter().map(|p| p.truncate()).collect();
    (mesh, flat)
}

/// A spherical cap of radius 100 mm reaching 60 degrees from the pole, flattened by the
/// stereographic projection from the opposite pole, which is exactly conformal.
pub fn sphere_cap_60() -> (TriMesh, Vec<DVec2>) {
    let r = 100.0;
    let mesh = corpus::sphere_cap(r, PI / 3.0, 20);
    let flat = mesh
        .positions
        .iter()
        .map(|p| p.truncate() * (r / (r + p.z)))
        .collect();
    (mesh, flat)
}

/// `mesh` turned upside down by a half turn about the x axis (a rotation, so faces keep their
/// orientation and the outward side of a dome now faces down); the flat map is unchanged.
pub fn upside_down((mesh, flat): (TriMesh, Vec<DVec2>)) -> (TriMesh, Vec<DVec2>) {
    let positions = mesh
        .positions
        .iter()
        .map(|p| glam::DVec3::new(p.x, -p.y, -p.z))
        .collect();
    (TriMesh::new(positions, mesh.faces), flat)
}
