//! Choice of the outward side of the target surface: the face orientation with positive total mean curvature.

use crate::mesh::TriMesh;
use crate::operators::{cotan_laplacian, mean_curvature_signed, mixed_area_mass};
use crate::params::OrientationChoice;
use crate::topology::{Topology, TopologyError, topology};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surfaces;

    #[test]
    fn auto_orientation_makes_a_dome_convex_outward() {
        let dome = surfaces::paraboloid_dome(1.0, 0.5, 6);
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
    fn a_fixed_choice_is_respected() {
        let dome = surfaces::sphere_cap(1.0, 1.0, 5);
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
