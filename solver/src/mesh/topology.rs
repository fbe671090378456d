//! Edge topology of a triangle mesh: edges and their faces, manifoldness, boundary loops, components.

use crate::mesh::TriMesh;

/// Marks the missing second face of a boundary edge.
pub const NO_FACE: usize = usize::MAX;

/// Edge structure of a manifold, consistently oriented triangle mesh.
#[derive(Clone, Debug)]
pub struct Topology {
    /// Edges as `[lo, hi]` vertex pairs with `lo < hi`, sorted lexicographically.
    pub edges: Vec<[usize; 2]>,
    /// The faces on either side of each edge; the second is `NO_FACE` on the boundary.
    pub edge_faces: Vec<[usize; 2]>,
    /// `face_edges[f][i]` is the edge opposite corner `i` of face `f`.
    pub face_edges: Vec<[usize; 3]>,
    /// Boundary loops as vertex cycles, traversed with the interior on the left, each
    /// starting at its smallest vertex index; loops sorted by that vertex.
    pub boundary_loops: Vec<Vec<usize>>,
    /// Number of vertices referenced by at least one face.
    pub n_vertices_referenced: usize,
}

/// Why a face list is not an oriented 2-manifold.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    #[error("edge ({a}, {b}) is shared by {faces} faces; a manifold edge belongs to one or two")]
    NonManifoldEdge { a: usize, b: usize, faces: usize },
    #[error(
        "vertex {vertex} is non-manifold: its faces form {fans} fans that touch only at the vertex"
    )]
    NonManifoldVertex { vertex: usize, fans: usize },
    #[error("faces {face_a} and {face_b} are oriented inconsistently across edge ({a}, {b})")]
    InconsistentOrientation {
        a: usize,
        b: usize,
        face_a: usize,
        face_b: usize,
    },
    #[error(
        "the surface is not orientable (like a Moebius strip): no choice of face orientations is consistent at face {face}"
    )]
    NonOrientable { face: usize },
}

impl TopologyError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        "invalid_topology"
    }
}

impl Topology {
    pub fn n_edges(&self) -> usize {
        self.edges.len()
    }

    pub fn is_boundary_edge(&self, e: usize) -> bool {
        self.edge_faces[e][1] == NO_FACE
    }

    /// V - E + F over the referenced vertices.
    pub fn euler_characteristic(&self) -> i64 {
        self.n_vertices_referenced as i64 - self.edges.len() as i64 + self.face_edges.len() as i64
    }

    /// A flag per vertex of the mesh: true on a boundary loop.
    pub fn boundary_vertex_flags(&self, n_vertices: usize) -> Vec<bool> {
        let mut flags = vec![false; n_vertices];
        for lp in &self.boundary_loops {
            for &v in lp {
                flags[v] = true;
            }
        }
        flags
    }
}

/// Union-find with path halving; used for corner fans and connected components.
pub(crate) struct DisjointSets {
    parent: Vec<usize>,
}

impl DisjointSets {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    pub(crate) fn root(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    pub(crate) fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra != rb {
            // Attaching the larger root under the smaller keeps the result independent of call order.
            let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
            self.parent[hi] = lo;
        }
    }
}

/// One record per face corner: the undirected edge opposite it as `(lo, hi)`, the face and
/// the corner, sorted so that the records of one edge are adjacent.
fn sorted_face_edges(mesh: &TriMesh) -> Vec<(usize, usize, usize, usize)> {
    let mut half: Vec<(usize, usize, usize, usize)> = Vec::with_capacity(3 * mesh.faces.len());
    for (f, face) in mesh.faces.iter().enumerate() {
        for i in 0..3 {
            let (from, to) = (face[(i + 1) % 3], face[(i + 2) % 3]);
            half.push((from.min(to), from.max(to), f, i));
        }
    }
    half.sort_unstable();
    half
}

/// Faces turned for a consistent orientation, and how many were turned.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Orientation {
    pub faces: Vec<[usize; 3]>,
    pub flipped: usize,
}

/// Turns faces so that the two faces at every interior edge traverse it in opposite
/// directions. In each connected component the orientation shared by the majority of faces
/// wins (on a tie, that of the component's first face), so a mesh that is already consistent
/// comes back unchanged. Fails on an edge with more than two faces, or if a component is not
/// orientable (a Moebius strip, for example).
pub fn consistently_oriented(mesh: &TriMesh) -> Result<Orientation, TopologyError> {
    let n_faces = mesh.faces.len();
    let half = sorted_face_edges(mesh);
    // Neighbours across interior edges, with whether the two faces run the edge the same way
    // (then exactly one of them must turn).
    let mut links: Vec<(usize, usize, bool)> = Vec::with_capacity(half.len());
    for group in half.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
        let (lo, hi, _, _) = group[0];
        if group.len() > 2 {
            return Err(TopologyError::NonManifoldEdge {
                a: lo,
                b: hi,
                faces: group.len(),
            });
        }
        if let &[(_, _, fa, ia), (_, _, fb, ib)] = group {
            let same = mesh.faces[fa][(ia + 1) % 3] == mesh.faces[fb][(ib + 1) % 3];
            links.push((fa, fb, same));
            links.push((fb, fa, same));
        }
    }
    links.sort_unstable();
    let mut first_link = vec![0usize; n_faces + 1];
    for &(f, _, _) in &links {
        first_link[f + 1] += 1;
    }
    for f in 0..n_faces {
        first_link[f + 1] += first_link[f];
    }

    let mut turn: Vec<Option<bool>> = vec![None; n_faces];
    let mut faces = mesh.faces.clone();
    let mut flipped = 0;
    let mut queue = std::collections::VecDeque::new();
    for seed in 0..n_faces {
        if turn[seed].is_some() {
            continue;
        }
        turn[seed] = Some(false);
        queue.push_back(seed);
        let mut component = Vec::new();
        while let Some(f) = queue.pop_front() {
            component.push(f);
            let turned = turn[f] == Some(true);
            for &(_, g, same) in &links[first_link[f]..first_link[f + 1]] {
                let wanted = turned ^ same;
                match turn[g] {
                    None => {
                        turn[g] = Some(wanted);
                        queue.push_back(g);
                    }
                    Some(t) if t != wanted => return Err(TopologyError::NonOrientable { face: g }),
                    Some(_) => {}
                }
            }
        }
        let n_turned = component.iter().filter(|&&f| turn[f] == Some(true)).count();
        let keep_turned = 2 * n_turned <= component.len();
        for &f in &component {
            if (turn[f] == Some(true)) == keep_turned {
                let [a, b, c] = faces[f];
                faces[f] = [a, c, b];
                flipped += 1;
            }
        }
    }
    Ok(Orientation { faces, flipped })
}

/// Builds the edge topology, failing on the first non-manifold edge or vertex, or on
/// inconsistent orientation. Face indices must be in range (validation checks that first).
pub fn topology(mesh: &TriMesh) -> Result<Topology, TopologyError> {
    let n_faces = mesh.faces.len();
    let half = sorted_face_edges(mesh);
    let mut edges = Vec::with_capacity(3 * n_faces / 2 + 1);
    let mut edge_faces = Vec::with_capacity(edges.capacity());
    let mut face_edges = vec![[0usize; 3]; n_faces];
    for group in half.chunk_by(|x, y| (x.0, x.1) == (y.0, y.1)) {
        let (lo, hi, _, _) = group[0];
        if group.len() > 2 {
            return Err(TopologyError::NonManifoldEdge {
                a: lo,
                b: hi,
                faces: group.len(),
            });
        }
        let e = edges.len();
        edges.push([lo, hi]);
        let mut sides = [NO_FACE; 2];
        for (k, &(_, _, f, i)) in group.iter().enumerate() {
            sides[k] = f;
            face_edges[f][i] = e;
        }
        if let &[(_, _, fa, ia), (_, _, fb, ib)] = group {
            let from_a = mesh.faces[fa][(ia + 1) % 3];
            let from_b = mesh.faces[fb][(ib + 1) % 3];
            if from_a == from_b {
                return Err(TopologyError::InconsistentOrientation {
                    a: lo,
                    b: hi,
                    face_a: fa,
                    face_b: fb,
                });
            }
        }
        edge_faces.push(sides);
    }

    // Corners around a vertex that are joined through interior edges form one fan; a
    // manifold vertex has exactly one fan.
    let corner = |f: usize, v: usize| -> usize {
        let face = mesh.faces[f];
        3 * f + face.iter().position(|&x| x == v).unwrap_or(0)
    };
    let mut fans = DisjointSets::new(3 * n_faces);
    for (e, &[a, b]) in edges.iter().enumerate() {
        let [f0, f1] = edge_faces[e];
        if f1 != NO_FACE {
            fans.union(corner(f0, a), corner(f1, a));
            fans.union(corner(f0, b), corner(f1, b));
        }
    }
    let n_vertices = mesh.positions.len().max(
        mesh.faces
            .iter()
            .flatten()
            .map(|&v| v + 1)
            .max()
            .unwrap_or(0),
    );
    let mut vertex_fans: Vec<(usize, usize)> = (0..3 * n_faces)
        .map(|c| (mesh.faces[c / 3][c % 3], fans.root(c)))
        .collect();
    vertex_fans.sort_unstable();
    vertex_fans.dedup();
    let mut n_vertices_referenced = 0;
    let mut i = 0;
    while i < vertex_fans.len() {
        let v = vertex_fans[i].0;
        let mut j = i + 1;
        while j < vertex_fans.len() && vertex_fans[j].0 == v {
            j += 1;
        }
        if j - i > 1 {
            return Err(TopologyError::NonManifoldVertex {
                vertex: v,
                fans: j - i,
            });
        }
        n_vertices_referenced += 1;
        i = j;
    }

    // With manifold vertices every boundary vertex has exactly one outgoing boundary edge.
    let mut next = vec![NO_FACE; n_vertices];
    for (e, sides) in edge_faces.iter().enumerate() {
        if sides[1] == NO_FACE {
            let f = sides[0];
            let i = face_edges[f].iter().position(|&x| x == e).unwrap_or(0);
            let face = mesh.faces[f];
            next[face[(i + 1) % 3]] = face[(i + 2) % 3];
        }
    }
    let mut boundary_loops = Vec::new();
    let mut visited = vec![false; n_vertices];
    for s in 0..n_vertices {
        if next[s] == NO_FACE || visited[s] {
            continue;
        }
        let mut lp = vec![s];
        visited[s] = true;
        let mut v = next[s];
        while v != s && v != NO_FACE && !visited[v] {
            visited[v] = true;
            lp.push(v);
            v = next[v];
        }
        boundary_loops.push(lp);
    }

    Ok(Topology {
        edges,
        edge_faces,
        face_edges,
        boundary_loops,
        n_vertices_referenced,
    })
}

/// Connected components of the faces (through shared vertices), as a component index per
/// face numbered in order of first appearance.
pub fn face_components(mesh: &TriMesh) -> (usize, Vec<usize>) {
    let n_vertices = mesh.positions.len().max(
        mesh.faces
            .iter()
            .flatten()
            .map(|&v| v + 1)
            .max()
            .unwrap_or(0),
    );
    let mut sets = DisjointSets::new(n_vertices);
    for &[a, b, c] in &mesh.faces {
        sets.union(a, b);
        sets.union(a, c);
    }
    let mut label = vec![NO_FACE; n_vertices];
    let mut count = 0;
    let labels = mesh
        .faces
        .iter()
        .map(|face| {
            let r = sets.root(face[0]);
            if label[r] == NO_FACE {
                label[r] = count;
                count += 1;
            }
            label[r]
        })
        .collect();
    (count, labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;

    #[test]
    fn disk_has_one_boundary_loop_and_euler_one() {
        for rings in [1, 2, 5, 12] {
            let mesh = corpus::flat_disk(1.0, rings);
            let topo = topology(&mesh).unwrap();
            assert_eq!(topo.boundary_loops.len(), 1);
            assert_eq!(topo.boundary_loops[0].len(), 6 * rings);
            assert_eq!(topo.euler_characteristic(), 1);
            assert_eq!(face_components(&mesh).0, 1);
        }
    }

    #[test]
    fn boundary_loop_runs_counter_clockwise_on_an_upward_disk() {
        let mesh = corpus::flat_disk(1.0, 4);
        let topo = topology(&mesh).unwrap();
        let lp = &topo.boundary_loops[0];
        let signed_area: f64 = (0..lp.len())
            .map(|i| {
                let (p, q) = (
                    mesh.positions[lp[i]],
                    mesh.positions[lp[(i + 1) % lp.len()]],
                );
                p.x * q.y - q.x * p.y
            })
            .sum();
        assert!(signed_area > 0.0);
    }

    #[test]
    fn rejects_non_manifold_and_misoriented_input() {
        let mut mesh = corpus::flat_disk(1.0, 2);
        mesh.faces[3] = [mesh.faces[3][0], mesh.faces[3][2], mesh.faces[3][1]];
        assert!(matches!(
            topology(&mesh),
            Err(TopologyError::InconsistentOrientation { .. })
        ));

        // Two triangles touching at one vertex only.
        let pinched = TriMesh::new(
            vec![
                glam::DVec3::ZERO,
                glam::DVec3::X,
                glam::DVec3::Y,
                -glam::DVec3::X,
                -glam::DVec3::Y,
            ],
            vec![[0, 1, 2], [0, 3, 4]],
        );
        assert!(matches!(
            topology(&pinched),
            Err(TopologyError::NonManifoldVertex { vertex: 0, fans: 2 })
        ));

        let fin = TriMesh::new(
            vec![
                glam::DVec3::ZERO,
                glam::DVec3::X,
                glam::DVec3::Y,
                -glam::DVec3::Y,
                glam::DVec3::Z,
            ],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        );
        assert!(matches!(
            topology(&fin),
            Err(TopologyError::NonManifoldEdge { faces: 3, .. })
        ));
    }

    #[test]
    fn orientation_is_repaired_towards_the_majority_of_each_component() {
        let mesh = corpus::flat_disk(1.0, 3);
        assert_eq!(
            consistently_oriented(&mesh).unwrap(),
            Orientation {
                faces: mesh.faces.clone(),
                flipped: 0
            }
        );
        let turn = |m: &TriMesh, which: &dyn Fn(usize) -> bool| {
            TriMesh::new(
                m.positions.clone(),
                m.faces
                    .iter()
                    .enumerate()
                    .map(|(f, &[a, b, c])| if which(f) { [a, c, b] } else { [a, b, c] })
                    .collect(),
            )
        };
        let few = turn(&mesh, &|f| f % 5 == 2);
        let fixed = consistently_oriented(&few).unwrap();
        assert_eq!(fixed.faces, mesh.faces);
        assert_eq!(
            fixed.flipped,
            (0..mesh.n_faces()).filter(|f| f % 5 == 2).count()
        );
        // With most faces turned, the turned orientation is the majority and wins.
        let most = turn(&mesh, &|f| f % 5 != 2);
        assert_eq!(
            consistently_oriented(&most).unwrap().faces,
            mesh.flipped().faces
        );
        assert!(
            topology(&TriMesh::new(
                mesh.positions.clone(),
                consistently_oriented(&most).unwrap().faces
            ))
            .is_ok()
        );
    }
}
