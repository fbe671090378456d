//! The regular equilateral triangle lattice sampling the flat domain: spacing from the wanted triangle count, rotation, manifold clean-up.

use crate::linkage::lift::FlatLocator;
use crate::mesh::TriMesh;
use crate::mesh::topology::{DisjointSets, Topology, TopologyError, topology};
use crate::progress::{Cancelled, Monitor, Stage, StageError, Stop};
use glam::DVec2;
use rstar::RTree;
use rstar::primitives::Line;

/// The kept part of the lattice: vertices in the flat domain and counter-clockwise faces.
#[derive(Clone, Debug, PartialEq)]
pub struct Lattice {
    pub positions: Vec<DVec2>,
    pub faces: Vec<[usize; 3]>,
    /// True for faces pointing "up" (corners (i, j), (i+1, j), (i, j+1)), false for "down".
    pub face_up: Vec<bool>,
    /// Edge length of the lattice in flat units.
    pub spacing: f64,
    pub rotation_deg: f64,
}

impl Lattice {
    /// The lattice's combinatorics as a surface (laid flat at z = 0): its edges, boundary
    /// loops and Euler characteristic.
    pub fn topology(&self) -> Result<Topology, TopologyError> {
        topology(&TriMesh::new(
            self.positions.iter().map(|p| p.extend(0.0)).collect(),
            self.faces.clone(),
        ))
    }
}

/// Why no lattice could be built in the domain.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LatticeError {
    #[error(
        "the flattening has {flat} positions but the target mesh has {target} vertices; they must correspond one to one"
    )]
    VertexCountMismatch { flat: usize, target: usize },
    #[error("the flat domain has zero area; the flattening must be a proper planar map")]
    EmptyDomain,
    #[error("the flat mesh is not a manifold: {0}")]
    Topology(#[from] crate::mesh::topology::TopologyError),
    #[error(
        "only {kept} lattice triangles fit inside the domain (at least {min} are needed); raise triangles_target"
    )]
    TooFew { kept: usize, min: usize },
}

impl StageError for LatticeError {
    fn code(&self) -> &'static str {
        "linkage_failed"
    }
}

/// Fewest triangles accepted: below this there are no interior openings to optimise.
const TRIANGLES_MIN: usize = 6;

/// The lattice with spacing chosen so that the number of kept faces is within about one
/// percent of `triangles_target` (a few secant steps on count ~ 1 / spacing^2).
/// `locator` indexes the faces of `target` at their `flat` positions.
pub fn triangle_lattice(
    target: &TriMesh,
    flat: &[DVec2],
    locator: &FlatLocator,
    triangles_target: usize,
    rotation_deg: f64,
    monitor: &Monitor,
) -> Result<Lattice, Stop<LatticeError>> {
    if flat.len() != target.n_vertices() || flat.is_empty() {
        return Err(LatticeError::VertexCountMismatch {
            flat: flat.len(),
            target: target.n_vertices(),
        }
        .into());
    }
    let boundary = boundary_segments(target, flat)?;
    let area: f64 = target
        .faces
        .iter()
        .map(|&[a, b, c]| 0.5 * (flat[b] - flat[a]).perp_dot(flat[c] - flat[a]))
        .sum::<f64>()
        .abs();
    if !(area.is_finite() && area > 0.0) {
        return Err(LatticeError::EmptyDomain.into());
    }
    let (lo, hi) = flat
        .iter()
        .fold((flat[0], flat[0]), |(lo, hi), &p| (lo.min(p), hi.max(p)));
    let domain = Domain {
        locator,
        boundary: &boundary,
        lo,
        hi,
    };
    let wanted = triangles_target.max(1) as f64;
    let mut spacing = (4.0 * area / (3f64.sqrt() * wanted)).sqrt();
    let mut best: Option<Lattice> = None;
    for step in 0..12 {
        monitor.check()?;
        let lattice = lattice_at(&domain, spacing, rotation_deg, DVec2::ZERO, monitor)?;
        let kept = lattice.faces.len();
        monitor.report(
            Stage::Lattice,
            0.1 + 0.07 * step as f64,
            Some(step),
            Some(kept as f64),
        );
        let error = (kept as f64 - wanted).abs() / wanted;
        let better = best
            .as_ref()
            .is_none_or(|b| error < (b.faces.len() as f64 - wanted).abs() / wanted);
        if better {
            best = Some(lattice);
        }
        if error < 0.01 || kept == 0 {
            if kept == 0 {
                spacing *= 0.5;
                continue;
            }
            break;
        }
        spacing *= (kept as f64 / wanted).sqrt();
    }
    let mut lattice = best.ok_or(LatticeError::TooFew {
        kept: 0,
        min: TRIANGLES_MIN,
    })?;
    // The count jumps as rows of triangles enter the domain, so the secant can circle the
    // target; a short scan around the best spacing then picks the closest count.
    let error_of = |l: &Lattice| (l.faces.len() as f64 - wanted).abs() / wanted;
    // Symmetric domains make whole symmetric rows enter together, so the scan also shifts
    // the lattice origin by a fraction of a cell. Only small lattices need it: large ones
    // land within one percent by the secant alone.
    if error_of(&lattice) >= 0.01 {
        let centre = lattice.spacing;
        'scan: for offset in [
            DVec2::ZERO,
            DVec2::new(0.5, 0.0),
            DVec2::new(0.0, 0.5),
            DVec2::splat(1.0 / 3.0),
        ] {
            for k in 0..=16 {
                monitor.check()?;
                let candidate = lattice_at(
                    &domain,
                    centre * (0.97 + 0.06 * k as f64 / 16.0),
                    rotation_deg,
                    offset,
                    monitor,
                )?;
                if error_of(&candidate) < error_of(&lattice) {
                    lattice = candidate;
                    if error_of(&lattice) < 0.01 {
                        break 'scan;
                    }
                }
            }
        }
    }
    if lattice.faces.len() < TRIANGLES_MIN {
        return Err(LatticeError::TooFew {
            kept: lattice.faces.len(),
            min: TRIANGLES_MIN,
        }
        .into());
    }
    Ok(lattice)
}

struct Domain<'a> {
    locator: &'a FlatLocator,
    boundary: &'a RTree<Line<[f64; 2]>>,
    lo: DVec2,
    hi: DVec2,
}

/// Boundary edges of the flat domain as segments in an R-tree.
fn boundary_segments(
    target: &TriMesh,
    flat: &[DVec2],
) -> Result<RTree<Line<[f64; 2]>>, LatticeError> {
    let topo = topology(target)?;
    let lines = (0..topo.n_edges())
        .filter(|&e| topo.is_boundary_edge(e))
        .map(|e| {
            let [a, b] = topo.edges[e];
            Line::new(flat[a].to_array(), flat[b].to_array())
        })
        .collect();
    Ok(RTree::bulk_load(lines))
}

/// True when the closed segments pq and ab share a point.
pub(crate) fn segments_touch(p: DVec2, q: DVec2, a: DVec2, b: DVec2) -> bool {
    let d1 = (q - p).perp_dot(a - p);
    let d2 = (q - p).perp_dot(b - p);
    let d3 = (b - a).perp_dot(p - a);
    let d4 = (b - a).perp_dot(q - a);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |s: DVec2, t: DVec2, r: DVec2, d: f64| {
        d == 0.0 && r.cmpge(s.min(t)).all() && r.cmple(s.max(t)).all()
    };
    on(p, q, a, d1) || on(p, q, b, d2) || on(a, b, p, d3) || on(a, b, q, d4)
}

fn edge_crosses_boundary(domain: &Domain, p: DVec2, q: DVec2) -> bool {
    let env = rstar::AABB::from_corners(p.min(q).to_array(), p.max(q).to_array());
    domain
        .boundary
        .locate_in_envelope_intersecting(env)
        .any(|line| {
            segments_touch(
                p,
                q,
                DVec2::from_array(line.from),
                DVec2::from_array(line.to),
            )
        })
}

/// The cleaned lattice at one spacing, its origin at the domain's box centre shifted by
/// `offset` (in lattice coordinates).
fn lattice_at(
    domain: &Domain,
    spacing: f64,
    rotation_deg: f64,
    offset: DVec2,
    monitor: &Monitor,
) -> Result<Lattice, Cancelled> {
    let r = rotation_deg.to_radians();
    let e1 = DVec2::new(r.cos(), r.sin()) * spacing;
    let e2 = DVec2::new(
        (r + std::f64::consts::FRAC_PI_3).cos(),
        (r + std::f64::consts::FRAC_PI_3).sin(),
    ) * spacing;
    let origin = 0.5 * (domain.lo + domain.hi) + e1 * offset.x + e2 * offset.y;
    // Lattice coordinates (i, j) of a point: solve origin + i e1 + j e2 = p.
    let det = e1.perp_dot(e2);
    let coords = |p: DVec2| {
        let d = p - origin;
        DVec2::new(d.perp_dot(e2) / det, e1.perp_dot(d) / det)
    };
    let corners = [
        domain.lo,
        domain.hi,
        DVec2::new(domain.lo.x, domain.hi.y),
        DVec2::new(domain.hi.x, domain.lo.y),
    ];
    let (mut cmin, mut cmax) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for c in corners {
        let l = coords(c);
        cmin = cmin.min(l);
        cmax = cmax.max(l);
    }
    let (i0, j0) = (cmin.x.floor() as i64 - 1, cmin.y.floor() as i64 - 1);
    let (ni, nj) = (
        (cmax.x.ceil() as i64 + 1 - i0 + 1) as usize,
        (cmax.y.ceil() as i64 + 1 - j0 + 1) as usize,
    );
    let grid = Grid { ni, nj };
    let position =
        |i: usize, j: usize| origin + e1 * (i as i64 + i0) as f64 + e2 * (j as i64 + j0) as f64;

    let mut inside = vec![false; ni * nj];
    for j in 0..nj {
        if j % 64 == 0 {
            monitor.check()?;
        }
        for i in 0..ni {
            inside[grid.vertex(i, j)] = domain.locator.locate(position(i, j)).is_some();
        }
    }
    // Faces: id 2 * (cell) + 0 for up, + 1 for down, cell = (i, j) with i < ni - 1, j < nj - 1.
    let mut keep = vec![false; 2 * ni * nj];
    for j in 0..nj.saturating_sub(1) {
        if j % 64 == 0 {
            monitor.check()?;
        }
        for i in 0..ni.saturating_sub(1) {
            for up in [true, false] {
                let vs = grid.face_vertices(i, j, up);
                if vs.iter().all(|&(a, b)| inside[grid.vertex(a, b)]) {
                    let p = vs.map(|(a, b)| position(a, b));
                    let crosses =
                        (0..3).any(|k| edge_crosses_boundary(domain, p[k], p[(k + 1) % 3]));
                    keep[grid.face(i, j, up)] = !crosses;
                }
            }
        }
    }
    clean_manifold(&grid, &mut keep);

    // Compact: vertices in grid order, faces in id order.
    let mut index = vec![usize::MAX; ni * nj];
    let mut positions = Vec::new();
    let mut faces = Vec::new();
    let mut face_up = Vec::new();
    for (id, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        let (i, j, up) = grid.face_cell(id);
        let vs = grid.face_vertices(i, j, up);
        let mut face = [0usize; 3];
        for (k, &(a, b)) in vs.iter().enumerate() {
            let v = grid.vertex(a, b);
            if index[v] == usize::MAX {
                index[v] = usize::MAX - 1;
            }
            face[k] = v;
        }
        faces.push(face);
        face_up.push(up);
    }
    for j in 0..nj {
        for i in 0..ni {
            let v = grid.vertex(i, j);
            if index[v] != usize::MAX {
                index[v] = positions.len();
                positions.push(position(i, j));
            }
        }
    }
    for face in &mut faces {
        *face = face.map(|v| index[v]);
    }
    Ok(Lattice {
        positions,
        faces,
        face_up,
        spacing,
        rotation_deg,
    })
}

#[derive(Clone, Copy)]
struct Grid {
    ni: usize,
    nj: usize,
}

impl Grid {
    fn vertex(&self, i: usize, j: usize) -> usize {
        j * self.ni + i
    }

    fn face(&self, i: usize, j: usize, up: bool) -> usize {
        2 * (j * self.ni + i) + usize::from(!up)
    }

    fn face_cell(&self, id: usize) -> (usize, usize, bool) {
        let cell = id / 2;
        (cell % self.ni, cell / self.ni, id.is_multiple_of(2))
    }

    /// Counter-clockwise corners of a face.
    fn face_vertices(&self, i: usize, j: usize, up: bool) -> [(usize, usize); 3] {
        if up {
            [(i, j), (i + 1, j), (i, j + 1)]
        } else {
            [(i + 1, j), (i + 1, j + 1), (i, j + 1)]
        }
    }

    /// The six faces around vertex (i, j) in counter-clockwise order (None off the grid).
    fn vertex_faces(&self, i: usize, j: usize) -> [Option<usize>; 6] {
        let cell = |di: i64, dj: i64, up: bool| {
            let (a, b) = (i as i64 + di, j as i64 + dj);
            (a >= 0 && b >= 0 && (a as usize) + 1 < self.ni && (b as usize) + 1 < self.nj)
                .then(|| self.face(a as usize, b as usize, up))
        };
        [
            cell(0, 0, true),
            cell(-1, 0, false),
            cell(-1, 0, true),
            cell(-1, -1, false),
            cell(0, -1, true),
            cell(0, -1, false),
        ]
    }

    /// The three faces across the edges of a face (None off the grid).
    fn face_neighbours(&self, i: usize, j: usize, up: bool) -> [Option<usize>; 3] {
        let cell = |di: i64, dj: i64, up: bool| {
            let (a, b) = (i as i64 + di, j as i64 + dj);
            (a >= 0 && b >= 0 && (a as usize) + 1 < self.ni && (b as usize) + 1 < self.nj)
                .then(|| self.face(a as usize, b as usize, up))
        };
        if up {
            [cell(0, -1, false), cell(0, 0, false), cell(-1, 0, false)]
        } else {
            [cell(1, 0, true), cell(0, 1, true), cell(0, 0, true)]
        }
    }
}

/// Removes ears (faces with two or three boundary edges, whose linkage triangle would dangle
/// from one hinge), splits pinched vertices by keeping their longest fan, and keeps the
/// largest edge-connected component, until nothing changes.
fn clean_manifold(grid: &Grid, keep: &mut [bool]) {
    loop {
        let mut changed = false;
        for id in 0..keep.len() {
            if !keep[id] {
                continue;
            }
            let (i, j, up) = grid.face_cell(id);
            let open = grid
                .face_neighbours(i, j, up)
                .iter()
                .filter(|n| !n.is_some_and(|n| keep[n]))
                .count();
            if open >= 2 {
                keep[id] = false;
                changed = true;
            }
        }
        for j in 0..grid.nj {
            for i in 0..grid.ni {
                let around = grid.vertex_faces(i, j);
                let kept: [bool; 6] = around.map(|f| f.is_some_and(|f| keep[f]));
                let n_kept = kept.iter().filter(|k| **k).count();
                if n_kept == 0 || n_kept == 6 {
                    continue;
                }
                // Runs of kept faces in cyclic order, starting after a gap.
                let start = (0..6).find(|&k| !kept[k]).unwrap_or(0);
                let mut runs: Vec<Vec<usize>> = Vec::new();
                let mut current: Vec<usize> = Vec::new();
                for s in 1..=6 {
                    let k = (start + s) % 6;
                    if kept[k] {
                        current.push(k);
                    } else if !current.is_empty() {
                        runs.push(std::mem::take(&mut current));
                    }
                }
                if !current.is_empty() {
                    runs.push(current);
                }
                if runs.len() > 1 {
                    let longest = (0..runs.len())
                        .fold(0, |b, r| if runs[r].len() > runs[b].len() { r } else { b });
                    for (r, run) in runs.iter().enumerate() {
                        if r != longest {
                            for &k in run {
                                if let Some(f) = around[k] {
                                    keep[f] = false;
                                }
                            }
                        }
                    }
                    changed = true;
                }
            }
        }
        // Largest edge-connected component (ties: the one containing the lowest face id).
        let mut sets = DisjointSets::new(keep.len());
        for id in 0..keep.len() {
            if keep[id] {
                let (i, j, up) = grid.face_cell(id);
                for n in grid.face_neighbours(i, j, up).into_iter().flatten() {
                    if keep[n] {
                        sets.union(id, n);
                    }
                }
            }
        }
        let mut size = vec![0usize; keep.len()];
        for (id, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            size[sets.root(id)] += 1;
        }
        let largest = (0..keep.len()).fold(0, |b, r| if size[r] > size[b] { r } else { b });
        for (id, k) in keep.iter_mut().enumerate() {
            if *k && sets.root(id) != largest {
                *k = false;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::corpus;
    use crate::mesh::topology::face_components;

    fn disk() -> (TriMesh, Vec<DVec2>) {
        let mesh = corpus::flat_disk(1.0, 16);
        let flat = mesh.positions.iter().map(|p| p.truncate()).collect();
        (mesh, flat)
    }

    #[test]
    fn lattice_hits_the_target_count_and_is_one_manifold_disk() {
        let (mesh, flat) = disk();
        for (target, rotation) in [(300, 0.0), (1000, 17.0), (2000, -40.0)] {
            let locator = FlatLocator::new(&mesh, &flat).unwrap();
            let lat =
                triangle_lattice(&mesh, &flat, &locator, target, rotation, &Monitor::silent())
                    .unwrap();
            let n = lat.faces.len() as f64;
            assert!(
                (n - target as f64).abs() / (target as f64) < 0.03,
                "{n} for {target}"
            );
            let tm = TriMesh::new(
                lat.positions.iter().map(|p| p.extend(0.0)).collect(),
                lat.faces.clone(),
            );
            let topo = topology(&tm).unwrap();
            assert_eq!(topo.boundary_loops.len(), 1);
            assert_eq!(topo.euler_characteristic(), 1);
            assert_eq!(face_components(&tm).0, 1);
            // Every face is equilateral, counter-clockwise, and inside the unit disk.
            for f in 0..tm.n_faces() {
                let [a, b, c] = lat.faces[f].map(|v| lat.positions[v]);
                assert!((b - a).perp_dot(c - a) > 0.0);
                for (p, q) in [(a, b), (b, c), (c, a)] {
                    assert!(((p - q).length() - lat.spacing).abs() < 1e-9 * lat.spacing);
                    assert!(p.length() <= 1.0 + 1e-12);
                }
            }
        }
    }

    #[test]
    fn lattice_is_deterministic() {
        let (mesh, flat) = disk();
        let locator = FlatLocator::new(&mesh, &flat).unwrap();
        let a = triangle_lattice(&mesh, &flat, &locator, 700, 5.0, &Monitor::silent()).unwrap();
        let b = triangle_lattice(&mesh, &flat, &locator, 700, 5.0, &Monitor::silent()).unwrap();
        assert_eq!(a, b);
    }
}
