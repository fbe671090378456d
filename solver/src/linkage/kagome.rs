//! The Kagome linkage of a triangle lattice: a vertex per lattice edge, a medial triangle per face, an opening per interior vertex.

use crate::linkage::lattice::Lattice;
use crate::mesh::topology::{NO_FACE, Topology, TopologyError};
use glam::DVec2;

/// The combinatorics of the linkage and how it sits on the lattice.
///
/// Linkage vertex e is the midpoint of lattice edge e (edges sorted as in `Topology`), so a
/// vertex on an interior lattice edge is a hinge of two triangles and a vertex on a boundary
/// lattice edge is a free corner of one triangle. Triangle f is the medial triangle of lattice
/// face f, counter-clockwise like the face. Opening k surrounds interior lattice vertex
/// `opening_centre[k]`, its vertices counter-clockwise around it.
///
/// Anchors (the vertices fixed to the support frame when deployed) are the free corners: they
/// are exactly the linkage vertices on the rim of the sheet, one per boundary lattice edge.
/// Hinges whose lattice edge merely touches the boundary at one end stay free, since fixing
/// them would also pin the boundary openings, which must still open.
#[derive(Clone, Debug, PartialEq)]
pub struct Kagome {
    /// Lattice edge (its two lattice vertices) of each linkage vertex.
    pub vertex_edge: Vec<[usize; 2]>,
    /// Flat position of each linkage vertex: the midpoint of its lattice edge.
    pub vertex_flat: Vec<DVec2>,
    pub triangles: Vec<[usize; 3]>,
    pub openings: Vec<Vec<usize>>,
    pub opening_centre: Vec<usize>,
    /// Free corners (one per boundary lattice edge), ascending.
    pub anchors: Vec<usize>,
    /// Every gap between the two triangles of a hinge, as (hinge, next, previous): walking
    /// counter-clockwise around the lattice vertex the gap faces, `next` and `previous` are
    /// the neighbouring vertices of the hinge. Two gaps per hinge, one towards each end of its
    /// lattice edge, including gaps on the rim that belong to no opening.
    pub hinge_gaps: Vec<[usize; 3]>,
}

impl Kagome {
    pub fn n_vertices(&self) -> usize {
        self.vertex_edge.len()
    }
}

/// The lattice faces are not an oriented manifold (the lattice stage guarantees they are).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum KagomeError {
    #[error("the lattice is not a manifold: {0}")]
    Topology(#[from] TopologyError),
    #[error("the lattice has no interior vertex, so the linkage would have no opening")]
    NoOpening,
}

impl KagomeError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

/// Builds the Kagome linkage of a lattice.
pub fn kagome_linkage(lattice: &Lattice) -> Result<Kagome, KagomeError> {
    let topo = lattice.topology()?;
    let vertex_edge = topo.edges.clone();
    let vertex_flat = vertex_edge
        .iter()
        .map(|&[a, b]| 0.5 * (lattice.positions[a] + lattice.positions[b]))
        .collect();
    // Medial triangle of face (a, b, c): midpoints of ab, bc, ca (edge opposite c, a, b).
    let triangles = topo
        .face_edges
        .iter()
        .map(|fe| [fe[2], fe[0], fe[1]])
        .collect();
    let anchors = (0..topo.n_edges())
        .filter(|&e| topo.is_boundary_edge(e))
        .collect();

    let n_lattice = lattice.positions.len();
    let on_boundary = topo.boundary_vertex_flags(n_lattice);
    // next_around[(p, q)] = r for each face (p, q, r): q comes right before r around p.
    let mut wedges: Vec<(usize, usize, usize)> = Vec::with_capacity(3 * lattice.faces.len());
    for &[a, b, c] in &lattice.faces {
        wedges.push((a, b, c));
        wedges.push((b, c, a));
        wedges.push((c, a, b));
    }
    wedges.sort_unstable();
    let next_around = |p: usize, q: usize| -> Option<usize> {
        wedges
            .binary_search_by(|w| (w.0, w.1).cmp(&(p, q)))
            .ok()
            .map(|i| wedges[i].2)
    };

    // The wedges of p are contiguous in the sorted list; at most six of them.
    let prev_around = |p: usize, r: usize| -> Option<usize> {
        let lo = wedges.partition_point(|w| w.0 < p);
        wedges[lo..]
            .iter()
            .take_while(|w| w.0 == p)
            .find(|w| w.2 == r)
            .map(|w| w.1)
    };
    let mut openings = Vec::new();
    let mut opening_centre = Vec::new();
    let mut first_neighbour = vec![usize::MAX; n_lattice];
    for &(p, q, _) in &wedges {
        first_neighbour[p] = first_neighbour[p].min(q);
    }
    for p in 0..n_lattice {
        if on_boundary[p] || first_neighbour[p] == usize::MAX {
            continue;
        }
        let start = first_neighbour[p];
        let mut cycle = Vec::with_capacity(6);
        let mut q = start;
        loop {
            cycle.push(edge_index(&topo, p, q));
            match next_around(p, q) {
                Some(r) if r != start && cycle.len() <= 12 => q = r,
                _ => break,
            }
        }
        openings.push(cycle.into_iter().flatten().collect());
        opening_centre.push(p);
    }
    if openings.is_empty() {
        return Err(KagomeError::NoOpening);
    }

    let mut hinge_gaps = Vec::new();
    for (e, &[p, q]) in topo.edges.iter().enumerate() {
        if topo.edge_faces[e][1] == NO_FACE {
            continue;
        }
        for (a, b) in [(p, q), (q, p)] {
            // Around a: face (a, b, r) follows the edge, face (a, s, b) precedes it.
            let r = next_around(a, b);
            let s = prev_around(a, b);
            if let (Some(r), Some(s)) = (r, s)
                && let (Some(next), Some(prev)) = (edge_index(&topo, a, r), edge_index(&topo, a, s))
            {
                hinge_gaps.push([e, next, prev]);
            }
        }
    }
    Ok(Kagome {
        vertex_edge,
        vertex_flat,
        triangles,
        openings,
        opening_centre,
        anchors,
        hinge_gaps,
    })
}

/// The triangle holding each pair of linkage vertices (two vertices share at most one).
pub struct TriangleOfPair {
    /// (pair sorted, triangle, slot of the smaller vertex, slot of the larger), sorted.
    entries: Vec<([usize; 2], usize, usize, usize)>,
}

impl TriangleOfPair {
    pub fn new(triangles: &[[usize; 3]]) -> Self {
        let mut entries = Vec::with_capacity(3 * triangles.len());
        for (f, t) in triangles.iter().enumerate() {
            for k in 0..3 {
                let l = (k + 1) % 3;
                let (a, b) = (t[k], t[l]);
                entries.push(if a < b {
                    ([a, b], f, k, l)
                } else {
                    ([b, a], f, l, k)
                });
            }
        }
        entries.sort_unstable();
        Self { entries }
    }

    /// The triangle holding a and b, with the slot of a and the slot of b in it.
    pub fn get(&self, a: usize, b: usize) -> Option<(usize, usize, usize)> {
        let i = self
            .entries
            .binary_search_by(|e| e.0.cmp(&[a.min(b), a.max(b)]))
            .ok()?;
        let (_, f, lo, hi) = self.entries[i];
        Some(if a < b { (f, lo, hi) } else { (f, hi, lo) })
    }
}

fn edge_index(topo: &Topology, a: usize, b: usize) -> Option<usize> {
    topo.edges.binary_search(&[a.min(b), a.max(b)]).ok()
}
