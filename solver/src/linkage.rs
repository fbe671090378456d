//! The triangular (Kagome) auxetic linkage: rigid triangles joined at hinges, in its deployed and rest states.

use crate::params::Deployment;
use glam::{DVec2, DVec3};

/// A linkage with one vertex list shared by the deployed (3D) and rest (flat) states.
///
/// Invariants (checked by the stages that produce it): every triangle is counter-clockwise
/// in the rest state; every vertex belongs to one triangle (a free corner) or two (a
/// hinge); openings are vertex cycles of interior lattice vertices; coordinates in mm.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Linkage {
    pub deployment: Deployment,
    pub vertices_deployed: Vec<DVec3>,
    pub vertices_rest: Vec<DVec2>,
    pub triangles: Vec<[usize; 3]>,
    pub openings: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    pub seams: Vec<[usize; 2]>,
}

impl Linkage {
    pub fn n_vertices(&self) -> usize {
        self.vertices_deployed.len()
    }
}
