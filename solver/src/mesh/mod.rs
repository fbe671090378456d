//! Indexed triangle meshes, the common currency of every solver stage.

pub mod closest_point;
pub mod operators;
pub mod topology;

use glam::DVec3;

/// A triangle mesh: vertex positions and faces as counter-clockwise vertex index triples.
///
/// A `TriMesh` carries no guarantees by itself; `input::validate::validated_mesh` turns raw
/// input into a mesh that is known to be a clean manifold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    pub positions: Vec<DVec3>,
    pub faces: Vec<[usize; 3]>,
}

impl TriMesh {
    pub fn new(positions: Vec<DVec3>, faces: Vec<[usize; 3]>) -> Self {
        Self { positions, faces }
    }

    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }

    /// The three corner positions of face `f`.
    pub fn face_corners(&self, f: usize) -> [DVec3; 3] {
        let [a, b, c] = self.faces[f];
        [self.positions[a], self.positions[b], self.positions[c]]
    }

    /// Area-weighted (unnormalised) normal of face `f`: its length is twice the face area.
    pub fn face_normal_scaled(&self, f: usize) -> DVec3 {
        let [a, b, c] = self.face_corners(f);
        (b - a).cross(c - a)
    }

    pub fn face_area(&self, f: usize) -> f64 {
        0.5 * self.face_normal_scaled(f).length()
    }

    pub fn total_area(&self) -> f64 {
        (0..self.n_faces()).map(|f| self.face_area(f)).sum()
    }

    /// Axis-aligned bounding box as (min, max); both zero for an empty mesh.
    pub fn bounding_box(&self) -> (DVec3, DVec3) {
        let mut it = self.positions.iter();
        let Some(&first) = it.next() else {
            return (DVec3::ZERO, DVec3::ZERO);
        };
        it.fold((first, first), |(lo, hi), &p| (lo.min(p), hi.max(p)))
    }

    /// Index of the vertex nearest to `p` (the first of equals); None for no vertices.
    pub fn nearest_vertex(&self, p: DVec3) -> Option<usize> {
        self.positions
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.distance_squared(p).total_cmp(&b.1.distance_squared(p)))
            .map(|(v, _)| v)
    }

    pub fn bbox_diagonal(&self) -> f64 {
        let (lo, hi) = self.bounding_box();
        (hi - lo).length()
    }

    /// The same surface with every face turned around (normals flipped).
    pub fn flipped(&self) -> Self {
        Self {
            positions: self.positions.clone(),
            faces: self.faces.iter().map(|&[a, b, c]| [a, c, b]).collect(),
        }
    }
}
