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

/// The log scale u of a flat map per vertex (flat length = e^u surface length), from the
/// area ratio of the faces around each vertex: for a conformal map it is the conformal
/// factor up to the discretisation error, so the size figures of a design on these maps mean
/// what they mean after Boundary First Flattening.
pub fn log_scale_of_map(mesh: &TriMesh, flat: &[DVec2]) -> Vec<f64> {
    let (mut flat_area, mut surface_area) =
        (vec![0.0; mesh.n_vertices()], vec![0.0; mesh.n_vertices()]);
    for (f, face) in mesh.faces.iter().enumerate() {
        let [a, b, c] = face.map(|v| flat[v]);
        let area_flat = 0.5 * (b - a).perp_dot(c - a).abs();
        let area = mesh.face_area(f);
        for &v in face {
            flat_area[v] += area_flat;
            surface_area[v] += area;
        }
    }
    flat_area
        .iter()
        .zip(&surface_area)
        .map(|(a, s)| 0.5 * (a / s).ln())
        .collect()
}

/// The linkage design of `mesh` on its flat map `flat`, with the map's own log scale.
pub fn design_on_map(
    mesh: &TriMesh,
    flat: &[DVec2],
    params: &solver::params::DesignParams,
) -> solver::linkage::design::LinkageDesign {
    solver::linkage::design::linkage_design(
        mesh,
        flat,
        &log_scale_of_map(mesh, flat),
        params,
        &solver::progress::Monitor::silent(),
    )
    .expect("a linkage design on the flat map")
}
