//! Choice of the outward side of the target surface: the face orientation with positive total mean curvature.

use crate::mesh::TriMesh;
use crate::mesh::operators::{cotan_laplacian, mean_curvature_signed, mixed_area_mass};
use crate::mesh::topology::{Topology, TopologyError, topology};
use crate::params::OrientationChoice;

/// The surface with its chosen orientation and the figures the choice was based on.
#[derive(Clone, Debug)]
pub struct Oriented {
    pub mesh: TriMesh,
    /// The topology of `mesh` (boundary loops run the other way round after a flip).
    pub topology: Topology,
    /// True when the faces were turned around relative to the input.
    pub flipped: bool,
    /// Area-weighted total mean curvature `sum_i H_i A_i` over interior vertices, in the chosen orientation.
    pub total_mean_curvature: f64,
}

/// Orients `mesh` as `choice` says; `Auto` picks the orientation whose area-weighted total mean
/// curvature over the interior vertices is positive (the input orientation on a tie).
pub fn oriented_mesh(
    mesh: &TriMesh,
    topo: &Topology,
    choice: OrientationChoice,
) -> Result<Oriented, TopologyError> {
    let mass = mixed_area_mass(mesh);
    let h = mean_curvature_signed(mesh, topo, &cotan_laplacian(mesh), &mass);
    let boundary = topo.boundary_vertex_flags(mesh.n_vertices());
    let total: f64 = (0..mesh.n_vertices())
        .filter(|&v| !boundary[v])
        .map(|v| h[v] * mass[v])
        .sum();
    let flip = match choice {
        OrientationChoice::Auto => total < 0.0,
        OrientationChoice::AsGiven => false,
        OrientationChoice::Flipped => true,
    };
    if !flip {
        return Ok(Oriented {
            mesh: mesh.clone(),
            topology: topo.clone(),
            flipped: false,
            total_mean_curvature: total,
        });
    }
    // Turning every face around negates the normals and keeps L and the mass, so H changes sign exactly.
    let mesh = mesh.flipped();
    let topology = topology(&mesh)?;
    Ok(Oriented {
        mesh,
        topology,
        flipped: true,
        total_mean_curvature: -total,
    })
}

/// Why an oriented surface cannot be deployed by gravity: the load pulls along -z, so the
/// outward side must face down everywhere (a height field over the xy plane, bulging down).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GravityError {
    #[error(
        "gravity deployment needs a surface that hangs below its support, but its outward \
         (positive mean curvature) side faces up on {up_area_percent:.0}% of its area: turn the mesh \
         upside down (z -> -z) or use `deployment` = \"inflation\""
    )]
    FacesUp { up_area_percent: f64 },
    #[error(
        "gravity deployment needs a height field over the xy plane whose outward side faces down \
         everywhere, but face {face} faces sideways or up (unit normal z = {normal_z:.3})"
    )]
    NotHeightField { face: usize, normal_z: f64 },
}

impl GravityError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            GravityError::FacesUp { .. } => "not_hanging",
            GravityError::NotHeightField { .. } => "not_a_height_field",
        }
    }
}

/// Checks that the oriented surface can hang: every face's outward normal points down.
pub fn hanging_check(oriented: &TriMesh) -> Result<(), GravityError> {
    let (mut up, mut total) = (0.0, 0.0);
    let mut first_bad = None;
    for f in 0..oriented.n_faces() {
        let n = oriented.face_normal_scaled(f);
        let area = 0.5 * n.length();
        total += area;
        let normal_z = n.normalize_or_zero().z;
        if normal_z > 0.0 {
            up += area;
        }
        // A face at most a micro-radian off vertical still projects injectively.
        if normal_z > -1e-6 && first_bad.is_none() {
            first_bad = Some((f, normal_z));
        }
    }
    if up > 0.5 * total {
        return Err(GravityError::FacesUp {
            up_area_percent: 100.0 * up / total.max(f64::MIN_POSITIVE),
        });
    }
    match first_bad {
        Some((face, normal_z)) => Err(GravityError::NotHeightField { face, normal_z }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;

    #[test]
    fn auto_orientation_makes_a_dome_convex_outward() {
        let dome = corpus::paraboloid_dome(1.0, 0.5, 6);
        let topo = topology(&dome).unwrap();
        let kept = oriented_mesh(&dome, &topo, OrientationChoice::Auto).unwrap();
        assert!(!kept.flipped && kept.total_mean_curvature > 0.0);
        assert_eq!(kept.mesh, dome);

        let inverted = dome.flipped();
        let topo = topology(&inverted).unwrap();
        let turned = oriented_mesh(&inverted, &topo, OrientationChoice::Auto).unwrap();
        assert!(turned.flipped && turned.total_mean_curvature > 0.0);
        assert_eq!(turned.mesh, dome);
        assert_eq!(
            turned.topology.boundary_loops,
            topology(&dome).unwrap().boundary_loops
        );
    }

    #[test]
    fn only_a_surface_hanging_down_passes_the_gravity_check() {
        let dome = corpus::sphere_cap(1.0, 1.0, 5);
        assert!(matches!(
            hanging_check(&dome),
            Err(GravityError::FacesUp { up_area_percent }) if up_area_percent > 99.0
        ));
        // Turned upside down by a rotation about x, its outward side faces down.
        let hanging = TriMesh::new(
            dome.positions
                .iter()
                .map(|p| glam::DVec3::new(p.x, -p.y, -p.z))
                .collect(),
            dome.faces.clone(),
        );
        assert_eq!(hanging_check(&hanging), Ok(()));
        // A cap past the equator overhangs: not a height field.
        let deep = corpus::sphere_cap(1.0, 2.0, 8);
        let deep = TriMesh::new(
            deep.positions
                .iter()
                .map(|p| glam::DVec3::new(p.x, -p.y, -p.z))
                .collect(),
            deep.faces.clone(),
        );
        assert!(matches!(
            hanging_check(&deep),
            Err(GravityError::NotHeightField { .. })
        ));
    }

    #[test]
    fn a_fixed_choice_is_respected() {
        let dome = corpus::sphere_cap(1.0, 1.0, 5);
        let topo = topology(&dome).unwrap();
        let flipped = oriented_mesh(&dome, &topo, OrientationChoice::Flipped).unwrap();
        assert!(flipped.flipped && flipped.total_mean_curvature < 0.0);
        let inverted = dome.flipped();
        let given = oriented_mesh(
            &inverted,
            &topology(&inverted).unwrap(),
            OrientationChoice::AsGiven,
        )
        .unwrap();
        assert!(!given.flipped && given.total_mean_curvature < 0.0);
    }
}
