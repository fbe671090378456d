//! The quotient lattice: a triangle lattice on a flat cut domain whose nodes are identified across the cuts by lattice symmetries, so that it closes into one seamless mesh on the surface.
//!
//! A surface that is not a disk (a tube, a surface with cones, a closed surface) is cut open
//! into a disk D and flattened; across each cut the two sides of D are related by a map
//! x -> R(k pi / 3) x + t (a transition). When every transition maps the lattice onto itself,
//! a lattice node outside D is the same point of the surface as its image inside D, and the
//! lattice faces with their centroid in D, their corners identified through the transitions,
//! form one mesh with no seam: a tube's lattice closes into a cylinder, a closed surface's into
//! a sphere. Only the flat rest state has seams (see `linkage.json`'s `seams`).
//!
//! Transitions are kept in integer lattice coordinates, so identifications are exact: node
//! (i, j) is the point `origin + spacing R(rotation) (i e1 + j e2)` with e1 = (1, 0) and
//! e2 = (1/2, sqrt 3 / 2), and the rotation by 60 degrees about the origin node is the integer
//! map (i, j) -> (-j, i + j).

use crate::linkage::lattice::{Lattice, segments_touch};
use crate::linkage::lift::FlatLocator;
use crate::mesh::topology::DisjointSets;
use crate::progress::{Monitor, StageError, Stop};
use glam::DVec2;
use rstar::RTree;
use rstar::primitives::Line;
use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_3;

/// A lattice node in integer coordinates.
pub type Node = [i64; 2];

/// The equilateral triangle lattice {origin + spacing R(rotation) (i e1 + j e2)}.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatticeFrame {
    pub origin: DVec2,
    pub spacing: f64,
    /// Direction of e1 in radians.
    pub rotation: f64,
}

impl LatticeFrame {
    /// The two lattice vectors.
    pub fn basis(&self) -> [DVec2; 2] {
        [
            DVec2::from_angle(self.rotation) * self.spacing,
            DVec2::from_angle(self.rotation + FRAC_PI_3) * self.spacing,
        ]
    }

    pub fn position(&self, node: Node) -> DVec2 {
        let [e1, e2] = self.basis();
        self.origin + e1 * node[0] as f64 + e2 * node[1] as f64
    }

    /// Real lattice coordinates of a point.
    pub fn coordinates(&self, p: DVec2) -> DVec2 {
        let [e1, e2] = self.basis();
        let d = p - self.origin;
        let det = e1.perp_dot(e2);
        DVec2::new(d.perp_dot(e2) / det, e1.perp_dot(d) / det)
    }

    /// A flat displacement in lattice coordinates (the origin plays no part).
    pub fn vector_coordinates(&self, d: DVec2) -> DVec2 {
        self.coordinates(self.origin + d)
    }
}

/// A symmetry of the lattice in integer coordinates: n -> rot^turns(n) + shift, with rot the
/// rotation by 60 degrees about node (0, 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct LatticeTransition {
    /// Multiples of 60 degrees, 0 to 5.
    pub turns: u8,
    pub shift: Node,
}

/// Node n turned by 60 degrees `turns` times about node (0, 0).
pub fn rotated(n: Node, turns: u8) -> Node {
    let mut m = n;
    for _ in 0..turns % 6 {
        m = [-m[1], m[0] + m[1]];
    }
    m
}

impl LatticeTransition {
    pub const IDENTITY: Self = Self {
        turns: 0,
        shift: [0, 0],
    };

    /// A pure translation by a lattice vector.
    pub fn translation(shift: Node) -> Self {
        Self { turns: 0, shift }
    }

    pub fn apply(&self, n: Node) -> Node {
        let r = rotated(n, self.turns);
        [r[0] + self.shift[0], r[1] + self.shift[1]]
    }

    pub fn inverse(&self) -> Self {
        let back = (6 - self.turns % 6) % 6;
        let s = rotated(self.shift, back);
        Self {
            turns: back,
            shift: [-s[0], -s[1]],
        }
    }

    /// `self` after `other`: n -> self(other(n)).
    pub fn after(&self, other: &Self) -> Self {
        let s = self.apply(other.shift);
        Self {
            turns: (self.turns + other.turns) % 6,
            shift: s,
        }
    }

    /// The transition of the flat map x -> R(turns pi / 3) x + translation, if it maps the
    /// lattice of `frame` onto itself to within `tolerance` lattice spacings.
    pub fn of_flat_map(
        frame: &LatticeFrame,
        turns: u8,
        translation: DVec2,
        tolerance: f64,
    ) -> Option<Self> {
        // R o + t = o + spacing R(rotation) s for the integer s the map adds.
        let turned = DVec2::from_angle(f64::from(turns % 6) * FRAC_PI_3).rotate(frame.origin);
        let s = frame.coordinates(turned + translation);
        let rounded = [s.x.round() as i64, s.y.round() as i64];
        let error = frame.position(rounded) - (turned + translation);
        (error.length() <= tolerance * frame.spacing).then_some(Self {
            turns: turns % 6,
            shift: rounded,
        })
    }

    /// The transition as a flat map: (turns, translation) with x -> R(turns pi / 3) x + translation.
    pub fn flat_map(&self, frame: &LatticeFrame) -> (u8, DVec2) {
        let r = DVec2::from_angle(f64::from(self.turns) * FRAC_PI_3);
        let translation = frame.position(self.shift) - r.rotate(frame.origin);
        (self.turns, translation)
    }

    /// Applies the flat map to a point.
    pub fn apply_flat(&self, frame: &LatticeFrame, p: DVec2) -> DVec2 {
        let (turns, t) = self.flat_map(frame);
        DVec2::from_angle(f64::from(turns) * FRAC_PI_3).rotate(p) + t
    }
}

/// One side of a cut in the flat domain, with the transition that carries the plane just
/// beyond it back into the domain (across the cut's other side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CutSide {
    pub segment: [DVec2; 2],
    pub transition: LatticeTransition,
}

/// The flat cut domain the quotient lattice lives on.
pub struct QuotientDomain<'a> {
    /// Point location in the flat cut mesh.
    pub locator: &'a FlatLocator,
    /// The true boundary of the surface in the flat domain (for a tube its two rims), not the
    /// cut edges, as segments.
    pub boundary: Vec<[DVec2; 2]>,
    /// The transitions across the cuts (each cut pair once; inverses are added here).
    pub transitions: Vec<LatticeTransition>,
    /// The sides of the cuts with their transitions, for a domain whose transitions rotate
    /// (a disk with cones); empty for a tube. A rotation group maps points of the domain onto
    /// other points of the domain (around a cone of 300 degrees the 60 degree gap is covered
    /// from both sides), so a node outside is not identified by its orbit but through the
    /// cut side that the face holding it crosses to reach it.
    pub cuts: Vec<CutSide>,
    /// Bounding box of the flat domain.
    pub lo: DVec2,
    pub hi: DVec2,
}

/// A lattice whose nodes are classes of lattice points identified by the transitions.
#[derive(Clone, Debug, PartialEq)]
pub struct QuotientLattice {
    pub frame: LatticeFrame,
    /// The canonical copy of each node class: of its images located in the domain, the
    /// smallest (i, j) (compared as (j, i)).
    pub nodes: Vec<Node>,
    /// Faces over node classes, counter-clockwise.
    pub faces: Vec<[usize; 3]>,
    /// The integer corners of the copy of each face whose centroid lies in the domain: one
    /// connected placement of the face in the plane.
    pub face_corners: Vec<[Node; 3]>,
    /// Up faces have corners (i, j), (i + 1, j), (i, j + 1) in their placed copy.
    pub face_up: Vec<bool>,
    /// The transitions the lattice was built with, inverses included.
    pub transitions: Vec<LatticeTransition>,
}

/// Why no quotient lattice could be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum QuotientError {
    #[error(
        "transition {index} does not map the lattice onto itself, so the lattice cannot close across that cut"
    )]
    NotASymmetry { index: usize },
    #[error(
        "the lattice edge between node classes {a} and {b} is shared by {faces} faces after identification; the transitions do not match the cut domain"
    )]
    NonManifold { a: usize, b: usize, faces: usize },
    #[error("no lattice triangle fits inside the domain; raise triangles_target")]
    Empty,
}

impl StageError for QuotientError {
    fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

/// How many transitions, composed, may be needed to bring a node outside the domain back in:
/// one for a tube (across its one cut), more near a cone where several cuts meet.
const ORBIT_DEPTH: usize = 3;

struct Builder<'a> {
    domain: &'a QuotientDomain<'a>,
    frame: LatticeFrame,
    group: Vec<LatticeTransition>,
    boundary: RTree<Line<[f64; 2]>>,
    canonical: BTreeMap<Node, Option<Node>>,
}

impl Builder<'_> {
    fn inside(&self, n: Node) -> bool {
        self.domain.locator.locate(self.frame.position(n)).is_some()
    }

    /// The canonical copy of the class of `n`, or None when no image lies in the domain.
    fn canonical(&mut self, n: Node) -> Option<Node> {
        if let Some(&c) = self.canonical.get(&n) {
            return c;
        }
        let mut orbit = vec![n];
        let mut frontier = vec![n];
        for _ in 0..ORBIT_DEPTH {
            let mut next = Vec::new();
            for m in &frontier {
                for g in &self.group {
                    let image = g.apply(*m);
                    if !orbit.contains(&image) {
                        orbit.push(image);
                        next.push(image);
                    }
                }
            }
            frontier = next;
        }
        let best = orbit
            .iter()
            .filter(|&&m| self.inside(m))
            .min_by_key(|m| (m[1], m[0]))
            .copied();
        self.canonical.insert(n, best);
        best
    }

    /// The class of corner `n` of a face whose centroid `centroid` lies in a domain with cut
    /// sides: itself inside (or its class on a cut side), else its image through the first
    /// cut side that the segment from the centroid crosses, if that lies inside. Returns the
    /// class and the transition used.
    fn across(&self, centroid: DVec2, n: Node) -> Option<(Node, LatticeTransition)> {
        if let Some(class) = self.on_cut_class(n) {
            return Some((class, LatticeTransition::IDENTITY));
        }
        if self.inside(n) {
            return Some((n, LatticeTransition::IDENTITY));
        }
        let p = self.frame.position(n);
        let side = self
            .domain
            .cuts
            .iter()
            .filter(|c| segments_touch(centroid, p, c.segment[0], c.segment[1]))
            .min_by(|a, b| {
                let d = |c: &CutSide| distance_to_segment(centroid, c.segment);
                d(a).total_cmp(&d(b))
            })?;
        let image = side.transition.apply(n);
        let class = match self.on_cut_class(image) {
            Some(class) => class,
            None => self.inside(image).then_some(image)?,
        };
        Some((class, side.transition))
    }

    /// The point of a face that decides whether it is in the domain: its centroid, or, for a
    /// centroid on a cut side (a cut along a lattice line of centroids, as on a symmetric
    /// surface, puts it on both sides or neither to rounding), a point just inside the face
    /// towards a corner that lies in the domain.
    fn reference_point(&self, centroid: DVec2, corners: &[DVec2; 3]) -> Option<DVec2> {
        if self.domain.locator.locate(centroid).is_some() {
            return Some(centroid);
        }
        let tolerance = 1e-6 * self.frame.spacing;
        let on_cut = self
            .domain
            .cuts
            .iter()
            .any(|c| distance_to_segment(centroid, c.segment) <= tolerance);
        if !on_cut {
            return None;
        }
        corners
            .iter()
            .map(|&q| centroid + 0.01 * (q - centroid))
            .find(|&r| self.domain.locator.locate(r).is_some())
    }

    /// For a node on a cut side (to rounding; a cut along a lattice line runs through nodes,
    /// which point location may put on either side), the smaller by (j, i) of itself and its
    /// images across the sides it lies on: its two copies are one node of the surface.
    fn on_cut_class(&self, n: Node) -> Option<Node> {
        let p = self.frame.position(n);
        let tolerance = 1e-6 * self.frame.spacing;
        let mut best: Option<Node> = None;
        for c in &self.domain.cuts {
            if distance_to_segment(p, c.segment) <= tolerance {
                for m in [n, c.transition.apply(n)] {
                    if best.is_none_or(|b| (m[1], m[0]) < (b[1], b[0])) {
                        best = Some(m);
                    }
                }
            }
        }
        best
    }

    /// Whether the lattice edge `ends` of a face, whose corners were
    /// brought into the domain by `through`, crosses the true boundary where it lies on the
    /// surface: a corner beyond a cut splits the edge where it crosses that cut, the far part
    /// tested at its image.
    fn edge_crosses_boundary(&self, ends: [DVec2; 2], through: [LatticeTransition; 2]) -> bool {
        let identity = LatticeTransition::IDENTITY;
        let image = |g: &LatticeTransition, p: DVec2| g.apply_flat(&self.frame, p);
        let [g0, g1] = through;
        if g0 == g1 {
            self.crosses_boundary(image(&g0, ends[0]), image(&g0, ends[1]))
        } else if g0 == identity || g1 == identity {
            let (inside, outside, g) = if g0 == identity {
                (ends[0], ends[1], g1)
            } else {
                (ends[1], ends[0], g0)
            };
            match self.cut_crossing(inside, outside) {
                Some(x) => {
                    self.crosses_boundary(inside, x)
                        || self.crosses_boundary(image(&g, x), image(&g, outside))
                }
                None => self.crosses_boundary(inside, outside),
            }
        } else {
            // Corners beyond two different cuts (near where cuts meet): each image whole.
            through
                .iter()
                .any(|g| self.crosses_boundary(image(g, ends[0]), image(g, ends[1])))
        }
    }

    /// Where the segment from `p` to `q` first crosses a cut side.
    fn cut_crossing(&self, p: DVec2, q: DVec2) -> Option<DVec2> {
        self.domain
            .cuts
            .iter()
            .filter_map(|c| {
                let [a, b] = c.segment;
                let (d, e) = (q - p, b - a);
                let denominator = d.perp_dot(e);
                if denominator == 0.0 {
                    return None;
                }
                let t = (a - p).perp_dot(e) / denominator;
                let u = (a - p).perp_dot(d) / denominator;
                ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u)).then_some(t)
            })
            .min_by(f64::total_cmp)
            .map(|t| p + (q - p) * t)
    }

    fn crosses_boundary(&self, p: DVec2, q: DVec2) -> bool {
        let env = rstar::AABB::from_corners(p.min(q).to_array(), p.max(q).to_array());
        self.boundary
            .locate_in_envelope_intersecting(env)
            .any(|l| segments_touch(p, q, DVec2::from_array(l.from), DVec2::from_array(l.to)))
    }
}

/// Distance from `p` to the segment `s`.
fn distance_to_segment(p: DVec2, s: [DVec2; 2]) -> f64 {
    let d = s[1] - s[0];
    let t = ((p - s[0]).dot(d) / d.length_squared().max(f64::MIN_POSITIVE)).clamp(0.0, 1.0);
    p.distance(s[0] + t * d)
}

/// The corners of lattice face (i, j, up), counter-clockwise.
fn face_nodes(i: i64, j: i64, up: bool) -> [Node; 3] {
    if up {
        [[i, j], [i + 1, j], [i, j + 1]]
    } else {
        [[i + 1, j], [i + 1, j + 1], [i, j + 1]]
    }
}

/// The quotient lattice of `frame` on `domain`: the faces whose centroid lies in the domain,
/// whose corners all have an image in the domain and whose edges do not cross the true
/// boundary, identified through the transitions, then cleaned to a manifold (no ears, no
/// pinched vertices, one component).
pub fn quotient_lattice(
    domain: &QuotientDomain,
    frame: LatticeFrame,
    monitor: &Monitor,
) -> Result<QuotientLattice, Stop<QuotientError>> {
    let mut group: Vec<LatticeTransition> = Vec::new();
    for g in &domain.transitions {
        for h in [*g, g.inverse()] {
            if h != LatticeTransition::IDENTITY && !group.contains(&h) {
                group.push(h);
            }
        }
    }
    // The boundary and its images across the cuts: a face placed across a cut is tested
    // against the boundary where its far part really lies.
    let mut lines = Vec::new();
    for [a, b] in &domain.boundary {
        lines.push(Line::new(a.to_array(), b.to_array()));
        // A domain with cut sides tests each edge where its corners really lie instead.
        if !domain.cuts.is_empty() {
            continue;
        }
        for g in &group {
            lines.push(Line::new(
                g.apply_flat(&frame, *a).to_array(),
                g.apply_flat(&frame, *b).to_array(),
            ));
        }
    }
    let mut builder = Builder {
        domain,
        frame,
        group: group.clone(),
        boundary: RTree::bulk_load(lines),
        canonical: BTreeMap::new(),
    };

    let corners = [
        domain.lo,
        domain.hi,
        DVec2::new(domain.lo.x, domain.hi.y),
        DVec2::new(domain.hi.x, domain.lo.y),
    ];
    let (mut cmin, mut cmax) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for c in corners {
        let l = frame.coordinates(c);
        cmin = cmin.min(l);
        cmax = cmax.max(l);
    }
    let (i0, i1) = (cmin.x.floor() as i64 - 1, cmax.x.ceil() as i64 + 1);
    let (j0, j1) = (cmin.y.floor() as i64 - 1, cmax.y.ceil() as i64 + 1);

    // Candidate faces keyed by their canonical corners (rotated to start at the smallest
    // class so that a face found twice, on both sides of a cut, is kept once).
    let mut found: BTreeMap<[Node; 3], ([Node; 3], bool, usize)> = BTreeMap::new();
    for j in j0..j1 {
        if (j - j0) % 32 == 0 {
            monitor.check()?;
        }
        for i in i0..i1 {
            for up in [true, false] {
                let nodes = face_nodes(i, j, up);
                let p = nodes.map(|n| frame.position(n));
                let centroid = (p[0] + p[1] + p[2]) / 3.0;
                let Some(reference) = builder.reference_point(centroid, &p) else {
                    continue;
                };
                let classes: Vec<Node> = if domain.cuts.is_empty() {
                    let Some(classes) = nodes
                        .iter()
                        .map(|&n| builder.canonical(n))
                        .collect::<Option<Vec<Node>>>()
                    else {
                        continue;
                    };
                    if (0..3).any(|k| builder.crosses_boundary(p[k], p[(k + 1) % 3])) {
                        continue;
                    }
                    classes
                } else {
                    let Some(across) = nodes
                        .iter()
                        .map(|&n| builder.across(reference, n))
                        .collect::<Option<Vec<(Node, LatticeTransition)>>>()
                    else {
                        continue;
                    };
                    // Each edge where it really lies: the part in the domain where it is, the
                    // part beyond a cut where that cut's transition takes it.
                    let crosses = (0..3).any(|k| {
                        let l = (k + 1) % 3;
                        builder.edge_crosses_boundary([p[k], p[l]], [across[k].1, across[l].1])
                    });
                    if crosses {
                        continue;
                    }
                    across.into_iter().map(|(c, _)| c).collect()
                };
                let start = (0..3)
                    .min_by_key(|&k| (classes[k][1], classes[k][0]))
                    .unwrap_or(0);
                let key = [0, 1, 2].map(|k| classes[(start + k) % 3]);
                found.entry(key).or_insert((nodes, up, start));
            }
        }
    }

    // Node classes in (j, i) order, faces in the order of their keys.
    let mut classes: Vec<Node> = found.keys().flatten().copied().collect();
    classes.sort_unstable_by_key(|n| (n[1], n[0]));
    classes.dedup();
    let index_of = |n: &Node| {
        classes
            .binary_search_by_key(&(n[1], n[0]), |m| (m[1], m[0]))
            .unwrap_or(usize::MAX)
    };
    let mut faces = Vec::with_capacity(found.len());
    let mut face_corners = Vec::with_capacity(found.len());
    let mut face_up = Vec::with_capacity(found.len());
    for (key, (nodes, up, start)) in &found {
        faces.push(key.map(|n| index_of(&n)));
        // The placed copy's corners in the order of the key.
        let start = *start;
        face_corners.push([0, 1, 2].map(|k| nodes[(start + k) % 3]));
        face_up.push(*up);
    }
    let mut keep = vec![true; faces.len()];
    clean_manifold_faces(&faces, classes.len(), &mut keep)?;

    // Compact to the kept faces and the classes they use.
    let mut used = vec![usize::MAX; classes.len()];
    let mut nodes = Vec::new();
    for (f, face) in faces.iter().enumerate() {
        if keep[f] {
            for &c in face {
                used[c] = 0;
            }
        }
    }
    for (c, slot) in used.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = nodes.len();
            nodes.push(classes[c]);
        }
    }
    let mut out = QuotientLattice {
        frame,
        nodes,
        faces: Vec::new(),
        face_corners: Vec::new(),
        face_up: Vec::new(),
        transitions: group,
    };
    for f in (0..faces.len()).filter(|&f| keep[f]) {
        out.faces.push(faces[f].map(|c| used[c]));
        out.face_corners.push(face_corners[f]);
        out.face_up.push(face_up[f]);
    }
    if out.faces.is_empty() {
        return Err(QuotientError::Empty.into());
    }
    Ok(out)
}

/// The faces around each edge (sorted vertex pair), in face order.
fn edge_faces(faces: &[[usize; 3]], keep: &[bool]) -> BTreeMap<[usize; 2], Vec<usize>> {
    let mut map: BTreeMap<[usize; 2], Vec<usize>> = BTreeMap::new();
    for (f, face) in faces.iter().enumerate() {
        if !keep[f] {
            continue;
        }
        for k in 0..3 {
            let (a, b) = (face[k], face[(k + 1) % 3]);
            map.entry([a.min(b), a.max(b)]).or_default().push(f);
        }
    }
    map
}

/// Removes ears (faces with two or three boundary edges, whose linkage triangle would dangle
/// from one hinge), splits pinched vertices by keeping their largest fan, and keeps the
/// largest edge-connected component, until nothing changes. The abstract-mesh counterpart of
/// the grid clean-up in `lattice`, for faces whose corners are identified across cuts.
pub fn clean_manifold_faces(
    faces: &[[usize; 3]],
    n_vertices: usize,
    keep: &mut [bool],
) -> Result<(), QuotientError> {
    loop {
        let mut changed = false;
        let edges = edge_faces(faces, keep);
        if let Some((&[a, b], fs)) = edges.iter().find(|(_, fs)| fs.len() > 2) {
            return Err(QuotientError::NonManifold {
                a,
                b,
                faces: fs.len(),
            });
        }
        let neighbours =
            |f: usize, edges: &BTreeMap<[usize; 2], Vec<usize>>| -> Vec<Option<usize>> {
                let face = faces[f];
                (0..3)
                    .map(|k| {
                        let (a, b) = (face[k], face[(k + 1) % 3]);
                        edges
                            .get(&[a.min(b), a.max(b)])
                            .and_then(|fs| fs.iter().copied().find(|&g| g != f))
                    })
                    .collect()
            };
        let ears: Vec<usize> = (0..faces.len())
            .filter(|&f| {
                keep[f] && neighbours(f, &edges).iter().filter(|n| n.is_none()).count() >= 2
            })
            .collect();
        for f in ears {
            keep[f] = false;
            changed = true;
        }
        if changed {
            continue;
        }
        // Fans around each vertex: faces joined through an edge that contains the vertex.
        let mut sets = DisjointSets::new(faces.len());
        let mut vertex_faces: Vec<Vec<usize>> = vec![Vec::new(); n_vertices];
        for (f, face) in faces.iter().enumerate() {
            if keep[f] {
                for &v in face {
                    vertex_faces[v].push(f);
                }
            }
        }
        for fs in &vertex_faces {
            let mut local = DisjointSets::new(fs.len());
            for (x, &f) in fs.iter().enumerate() {
                for (y, &g) in fs.iter().enumerate().skip(x + 1) {
                    let shared = faces[f].iter().filter(|v| faces[g].contains(v)).count();
                    if shared >= 2 {
                        local.union(x, y);
                    }
                }
            }
            let mut size: BTreeMap<usize, usize> = BTreeMap::new();
            for x in 0..fs.len() {
                *size.entry(local.root(x)).or_default() += 1;
            }
            if size.len() > 1 {
                let largest = size
                    .iter()
                    .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
                    .map(|(&r, _)| r)
                    .unwrap_or(0);
                for (x, &f) in fs.iter().enumerate() {
                    if local.root(x) != largest {
                        keep[f] = false;
                        changed = true;
                    }
                }
            }
        }
        if changed {
            continue;
        }
        for f in (0..faces.len()).filter(|&f| keep[f]) {
            for g in neighbours(f, &edges).into_iter().flatten() {
                sets.union(f, g);
            }
        }
        let mut size = vec![0usize; faces.len()];
        for f in (0..faces.len()).filter(|&f| keep[f]) {
            let r = sets.root(f);
            size[r] += 1;
        }
        let largest = (0..faces.len()).fold(0, |b, r| if size[r] > size[b] { r } else { b });
        for (f, kept) in keep.iter_mut().enumerate() {
            if *kept && sets.root(f) != largest {
                *kept = false;
                changed = true;
            }
        }
        if !changed {
            return Ok(());
        }
    }
}

impl QuotientLattice {
    /// Flat position of node class c at its canonical copy.
    pub fn node_position(&self, c: usize) -> DVec2 {
        self.frame.position(self.nodes[c])
    }

    /// The placed copy of face f in the plane.
    pub fn face_positions(&self, f: usize) -> [DVec2; 3] {
        self.face_corners[f].map(|n| self.frame.position(n))
    }

    /// The lattice as a plain face list over the node classes (positions at the canonical
    /// copies), for the combinatorics of the Kagome linkage; positions of faces placed
    /// across a cut are not adjacent there, so geometry comes from `face_positions`.
    pub fn as_lattice(&self) -> Lattice {
        Lattice {
            positions: (0..self.nodes.len())
                .map(|c| self.node_position(c))
                .collect(),
            faces: self.faces.clone(),
            face_up: self.face_up.clone(),
            spacing: self.frame.spacing,
            rotation_deg: self.frame.rotation.to_degrees(),
        }
    }

    /// The flat point `p` (near the domain) or its image under a transition that lies in the
    /// domain of `locator`, for lifting a point of a face placed across a cut.
    pub fn point_in_domain(&self, locator: &FlatLocator, p: DVec2) -> DVec2 {
        if locator.locate(p).is_some() {
            return p;
        }
        self.transitions
            .iter()
            .map(|g| g.apply_flat(&self.frame, p))
            .find(|q| locator.locate(*q).is_some())
            .unwrap_or(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_compose_invert_and_match_their_flat_maps() {
        let frame = LatticeFrame {
            origin: DVec2::new(0.3, -1.2),
            spacing: 0.7,
            rotation: 0.4,
        };
        for turns in 0..6u8 {
            let g = LatticeTransition {
                turns,
                shift: [2, -3],
            };
            let h = LatticeTransition {
                turns: (turns + 2) % 6,
                shift: [-1, 4],
            };
            for n in [[0, 0], [3, 1], [-2, 5]] {
                assert_eq!(g.inverse().apply(g.apply(n)), n);
                assert_eq!(g.after(&h).apply(n), g.apply(h.apply(n)));
                // The integer map and the flat map agree.
                let p = g.apply_flat(&frame, frame.position(n));
                assert!((p - frame.position(g.apply(n))).length() < 1e-12);
            }
            let (t, translation) = g.flat_map(&frame);
            assert_eq!(
                LatticeTransition::of_flat_map(&frame, t, translation, 1e-9),
                Some(g)
            );
        }
        assert_eq!(rotated([1, 0], 6), [1, 0]);
        assert_eq!(rotated([1, 0], 1), [0, 1]);
        // A translation that is not a lattice vector is refused.
        assert_eq!(
            LatticeTransition::of_flat_map(&frame, 0, DVec2::new(0.35, 0.0), 1e-6),
            None
        );
    }
}
