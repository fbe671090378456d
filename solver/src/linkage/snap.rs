//! Snapping a closed surface's cut flattening onto a lattice: every cone image is moved to a lattice node and the map follows by one sparse least-squares solve, so that every transition across the cut is a lattice symmetry.
//!
//! A closed surface has at least six cones, and their images cannot all be lattice nodes by
//! choosing the lattice alone (four degrees of freedom: origin, rotation, spacing). The cut
//! tree's branch points are cones (`analysis::cones`), so the cut disk's boundary is a polygon
//! whose corners are cone images and whose sides pair up: side s, from corner c_s to c_s+1,
//! is carried onto its twin t by x -> R x + tau, so the twin's vector is D_t = -R D_s. The
//! polygon closes: sum over pairs of (I - R) D_s = 0. Rounding, in the manner of Integer-Grid
//! Maps (Bommes et al. 2013) adapted to the triangular lattice as in HexCover:
//!
//! 1. The lattice: its origin at the first corner, its rotation and spacing such that the
//!    first side is a lattice vector (`periodic::periodic_frame`), near `triangles_target`.
//! 2. The side vectors are rounded to lattice vectors one at a time, the one nearest to a
//!    lattice vector first, the others relaxed after each (the least move of the corners that
//!    keeps the polygon closed). The last is solved exactly in integers from the closure, which holds
//!    for a side whose pair turns by 60 degrees, since I - R(60) is a unit of the Eisenstein
//!    integers. Every corner is then a node and every transition a lattice symmetry.
//! 3. The map: the least change of the flat positions in the cut Laplacian's energy,
//!    (x - x0)^T L (x - x0), with the corners on their nodes and each twin side's vertices
//!    the images of their partners. Substituting the twins leaves one sparse symmetric
//!    positive definite solve (faer's Cholesky).
//!
//! The solve moves triangles near a cone most; a flipped triangle is an error, not a warning,
//! since the lattice would fold there.

use crate::analysis::cones::{
    ConeFlattening, FlatMaps, boundary_edge_groups, flat_map_of, flat_maps,
};
use crate::analysis::flatten::map_distortion;
use crate::linkage::periodic::periodic_frame;
use crate::linkage::quotient::LatticeFrame;
use crate::mesh::operators::cotan_laplacian;
use crate::mesh::topology::topology;
use faer::Side;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, prelude::Solve};
use glam::{DMat2, DVec2};
use std::f64::consts::FRAC_PI_3;

/// What the snapping moved.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SnapFigures {
    /// Largest distance a cone image moved, in lattice spacings.
    pub cone_shift_max_spacings: f64,
    /// Largest distance any vertex of the flat map moved, in lattice spacings.
    pub shift_max_spacings: f64,
}

/// Why a cut flattening could not be snapped.
#[derive(Debug, thiserror::Error)]
pub enum SnapError {
    #[error("the cut flattening is not a disk whose boundary runs from cone to cone")]
    NotACutDisk,
    #[error(
        "the cone images cannot be rounded onto lattice nodes so that the cut closes (residual {residual:.3e} lattice units)"
    )]
    NotIntegral { residual: f64 },
    #[error(
        "moving the cone images onto lattice nodes flips {flipped} triangles of the flat map; use fewer triangles (a coarser lattice) or other cones"
    )]
    Flipped { flipped: usize },
    #[error("the snapping solve could not be factored: {reason}")]
    Factorisation { reason: String },
}

/// A lattice vector in integer coordinates (i, j) of the basis (e1, e2 = e1 turned by 60).
type Vector = [i64; 2];

/// Turns a lattice vector by `turns` times 60 degrees: (i, j) -> (-j, i + j) per turn.
fn turned(v: Vector, turns: u8) -> Vector {
    (0..turns % 6).fold(v, |[i, j], _| [-j, i + j])
}

/// (I - R(turns)) v: how far a side and its turned twin fall short of closing.
fn minus_turned(v: Vector, turns: u8) -> Vector {
    let r = turned(v, turns);
    [v[0] - r[0], v[1] - r[1]]
}

/// Lattice coordinates (i, j) as a point of the unit lattice in the plane, where distances
/// and rotations are Euclidean: i (1, 0) + j (1/2, sqrt 3 / 2).
fn cartesian(v: DVec2) -> DVec2 {
    DVec2::new(v.x + 0.5 * v.y, 0.75f64.sqrt() * v.y)
}

/// The inverse of `cartesian`.
fn lattice_coordinates(p: DVec2) -> DVec2 {
    let j = p.y / 0.75f64.sqrt();
    DVec2::new(p.x - 0.5 * j, j)
}

/// A side of the cut polygon: where it starts in the boundary loop, its length in edges, its
/// twin side and the turn that carries it onto the twin.
struct PolygonSide {
    start: usize,
    len: usize,
    twin: usize,
    turns: u8,
}

/// A cut-mesh vertex after the substitution: fixed, or a turned variable plus an offset.
#[derive(Clone, Copy)]
enum Role {
    Fixed(DVec2),
    Var {
        index: usize,
        turns: u8,
        offset: DVec2,
    },
}

/// The flattening `flat` of a closed surface with its cone images on the nodes of a lattice
/// of about `spacing_target` (see the module documentation), the lattice, and what moved.
pub fn snapped_flattening(
    flat: &ConeFlattening,
    spacing_target: f64,
    rotation_deg: f64,
) -> Result<(ConeFlattening, LatticeFrame, SnapFigures), SnapError> {
    let topo = topology(&flat.cut_mesh).map_err(|_| SnapError::NotACutDisk)?;
    let [lp] = topo.boundary_loops.as_slice() else {
        return Err(SnapError::NotACutDisk);
    };
    let groups = boundary_edge_groups(lp, &flat.cut_original);
    let constraints = if flat.closed {
        closed_constraints(flat, lp, &groups, spacing_target, rotation_deg)?
    } else {
        disk_constraints(flat, lp, &groups, spacing_target, rotation_deg)?
    };
    solved_map(flat, lp, &groups, constraints)
}

/// What the map must keep: cut-mesh vertices fixed at lattice nodes, and pairs of copies
/// (free, dependent, turns, translation) with x_dependent = R(turns) x_free + translation.
struct Constraints {
    frame: LatticeFrame,
    fixed: Vec<(usize, DVec2)>,
    partners: Vec<(usize, usize, u8, DVec2)>,
}

/// A disk's cones are leaves of their own cuts, so each cut's two sides turn about its cone's
/// image: rounding each image to its nearest node (the first two stay where `cone_frame` put
/// them, nodes already) makes every transition a lattice symmetry, with no closure to keep
/// (the disk's own boundary is free).
fn disk_constraints(
    flat: &ConeFlattening,
    lp: &[usize],
    groups: &[usize],
    spacing_target: f64,
    rotation_deg: f64,
) -> Result<Constraints, SnapError> {
    let b = lp.len();
    let x0 = &flat.positions;
    let frame = crate::linkage::cones::cone_frame(&flat.cone_images, spacing_target, rotation_deg);
    let mut fixed = Vec::new();
    let mut partners = Vec::new();
    for cone in &flat.cones {
        let i = (0..b)
            .find(|&i| flat.cut_original[lp[i]] == cone.vertex)
            .ok_or(SnapError::NotACutDisk)?;
        let c = frame.coordinates(x0[lp[i]]);
        let node = nearest_node(c);
        let z = frame.position(node);
        fixed.push((lp[i], z));
        // Walk down both sides of the cut from the cone while their edges are copies.
        let mut q = 1;
        // The rotation about the cone taking one side's first edge onto the other's.
        let z0 = x0[lp[i]];
        let (turns, _) = flat_map_of(z0, x0[lp[(i + 1) % b]], z0, x0[lp[(i + b - 1) % b]]);
        let r = DMat2::from_angle(f64::from(turns) * FRAC_PI_3);
        let tau = z - r * z;
        while q < b / 2 && groups[(i + q - 1) % b] == groups[(i + b - q) % b] {
            partners.push((lp[(i + q) % b], lp[(i + b - q) % b], turns, tau));
            q += 1;
        }
    }
    Ok(Constraints {
        frame,
        fixed,
        partners,
    })
}

/// The nearest lattice node to real lattice coordinates `c`.
fn nearest_node(c: DVec2) -> Vector {
    let mut best = ([0i64, 0i64], f64::INFINITY);
    for i in [c.x.floor(), c.x.ceil()] {
        for j in [c.y.floor(), c.y.ceil()] {
            let d = cartesian(DVec2::new(i, j) - c).length();
            if d < best.1 {
                best = ([i as i64, j as i64], d);
            }
        }
    }
    best.0
}

/// A closed surface's cut polygon, rounded so that it still closes (module documentation).
fn closed_constraints(
    flat: &ConeFlattening,
    lp: &[usize],
    groups: &[usize],
    spacing_target: f64,
    rotation_deg: f64,
) -> Result<Constraints, SnapError> {
    let b = lp.len();
    let x0 = &flat.positions;
    let corners: Vec<usize> = (0..b).filter(|&i| flat.is_cone_copy(lp[i])).collect();
    let k = corners.len();
    if k < 2 {
        return Err(SnapError::NotACutDisk);
    }
    let mut side_of_edge = vec![0usize; b];
    for s in 0..k {
        let (from, to) = (corners[s], corners[(s + 1) % k]);
        let len = (to + b - from) % b;
        for q in 0..len {
            side_of_edge[(from + q) % b] = s;
        }
    }
    let mut sides = Vec::with_capacity(k);
    for s in 0..k {
        let start = corners[s];
        let len = (corners[(s + 1) % k] + b - start) % b;
        let twin_edge = (0..b)
            .find(|&j| j != start && groups[j] == groups[start])
            .ok_or(SnapError::NotACutDisk)?;
        sides.push(PolygonSide {
            start,
            len,
            twin: side_of_edge[twin_edge],
            turns: 0,
        });
    }
    let at = |i: usize| x0[lp[i % b]];
    for s in 0..k {
        let t = sides[s].twin;
        if sides[t].twin != s || sides[t].len != sides[s].len {
            return Err(SnapError::NotACutDisk);
        }
        // T(c_s) = c_t+1 and T(c_s+1) = c_t.
        let (a, bb) = (at(sides[s].start), at(sides[s].start + sides[s].len));
        let (a2, b2) = (at(sides[t].start + sides[t].len), at(sides[t].start));
        sides[s].turns = flat_map_of(a, bb, a2, b2).0;
    }

    // 1. The lattice.
    let first = at(sides[0].start + sides[0].len) - at(sides[0].start);
    let (frame, _) = periodic_frame(first, spacing_target, rotation_deg);
    let frame = LatticeFrame {
        origin: at(corners[0]),
        ..frame
    };

    // 2. The side vectors, rounded. Free: the first side of each pair.
    let free: Vec<usize> = (0..k).filter(|&s| s < sides[s].twin).collect();
    // Per side in loop order its pair (numbered as `free`) and whether it is the free one;
    // the corners in lattice coordinates.
    let layout: Vec<(usize, bool)> = (0..k)
        .map(|s| {
            let first = s.min(sides[s].twin);
            (
                free.iter().position(|&f| f == first).unwrap_or(0),
                s == first,
            )
        })
        .collect();
    let corners_lattice: Vec<DVec2> = corners.iter().map(|&c| frame.coordinates(at(c))).collect();
    let vectors = rounded_sides(
        &free.iter().map(|&s| sides[s].turns).collect::<Vec<_>>(),
        &layout,
        &corners_lattice,
    )?;
    let mut side_vector = vec![[0i64; 2]; k];
    for (p, &s) in free.iter().enumerate() {
        side_vector[s] = vectors[p];
        let [i, j] = turned(vectors[p], sides[s].turns);
        side_vector[sides[s].twin] = [-i, -j];
    }
    let mut corner_node = vec![[0i64; 2]; k];
    for s in 1..k {
        let [i, j] = corner_node[s - 1];
        let [di, dj] = side_vector[s - 1];
        corner_node[s] = [i + di, j + dj];
    }

    let mut fixed = Vec::new();
    let mut partners = Vec::new();
    for (s, &c) in corners.iter().enumerate() {
        fixed.push((lp[c], frame.position(corner_node[s])));
    }
    for &s in &free {
        let side = &sides[s];
        let twin = &sides[side.twin];
        // The transition x -> R x + tau with tau = c_t+1 - R c_s.
        let r = DMat2::from_angle(f64::from(side.turns) * FRAC_PI_3);
        let c_s = frame.position(corner_node[s]);
        let c_t1 = frame.position(corner_node[(side.twin + 1) % k]);
        let tau = c_t1 - r * c_s;
        for q in 1..side.len {
            partners.push((
                lp[(side.start + q) % b],
                lp[(twin.start + side.len - q) % b],
                side.turns,
                tau,
            ));
        }
    }
    Ok(Constraints {
        frame,
        fixed,
        partners,
    })
}

/// The least change of the flat map in the cut Laplacian's energy under `constraints`, the
/// flattening it gives, its lattice and what moved.
fn solved_map(
    flat: &ConeFlattening,
    lp: &[usize],
    groups: &[usize],
    constraints: Constraints,
) -> Result<(ConeFlattening, LatticeFrame, SnapFigures), SnapError> {
    let Constraints {
        frame,
        fixed,
        partners,
    } = constraints;
    let x0 = &flat.positions;
    let m = flat.cut_mesh.n_vertices();
    let mut role: Vec<Option<Role>> = vec![None; m];
    for &(w, p) in &fixed {
        role[w] = Some(Role::Fixed(p));
    }
    let mut n_vars = 0;
    let var = |n_vars: &mut usize| {
        *n_vars += 1;
        *n_vars - 1
    };
    for &(w, w2, turns, offset) in &partners {
        if role[w].is_some() || role[w2].is_some() {
            continue;
        }
        let index = var(&mut n_vars);
        role[w] = Some(Role::Var {
            index,
            turns: 0,
            offset: DVec2::ZERO,
        });
        role[w2] = Some(Role::Var {
            index,
            turns,
            offset,
        });
    }
    for r in role.iter_mut() {
        if r.is_none() {
            *r = Some(Role::Var {
                index: var(&mut n_vars),
                turns: 0,
                offset: DVec2::ZERO,
            });
        }
    }
    let role: Vec<Role> = role
        .into_iter()
        .map(|r| r.unwrap_or(Role::Fixed(DVec2::ZERO)))
        .collect();

    let laplacian = cotan_laplacian(&flat.cut_mesh);
    let mut triplets = Vec::new();
    let mut rhs = Mat::<f64>::zeros(2 * n_vars, 1);
    let parts = |w: usize| match role[w] {
        Role::Fixed(p) => (None, p),
        Role::Var {
            index,
            turns,
            offset,
        } => (
            Some((index, DMat2::from_angle(f64::from(turns) * FRAC_PI_3))),
            offset,
        ),
    };
    let add_block =
        |triplets: &mut Vec<Triplet<usize, usize, f64>>, i: usize, j: usize, block: DMat2| {
            for r in 0..2 {
                for c in 0..2 {
                    triplets.push(Triplet::new(2 * i + r, 2 * j + c, block.col(c)[r]));
                }
            }
        };
    let symbolic = laplacian.symbolic();
    for col in 0..m {
        let range = symbolic.col_ptr()[col]..symbolic.col_ptr()[col + 1];
        for (slot, &row) in symbolic.row_idx()[range.clone()].iter().enumerate() {
            if row <= col {
                continue;
            }
            let w = -laplacian.val()[range.start + slot];
            let (a, bb) = (row, col);
            let (va, oa) = parts(a);
            let (vb, ob) = (parts(bb).0, parts(bb).1);
            let c = oa - ob - (x0[a] - x0[bb]);
            // The term w |M_a y_A - M_b y_B + c|^2.
            match (va, vb) {
                (Some((ia, ma)), Some((ib, mb))) if ia == ib => {
                    let d = ma - mb;
                    add_block(&mut triplets, ia, ia, d.transpose() * d * w);
                    let g = d.transpose() * c * w;
                    rhs[(2 * ia, 0)] -= g.x;
                    rhs[(2 * ia + 1, 0)] -= g.y;
                }
                (va, vb) => {
                    if let Some((ia, ma)) = va {
                        add_block(&mut triplets, ia, ia, DMat2::IDENTITY * w);
                        let g = ma.transpose() * c * w;
                        rhs[(2 * ia, 0)] -= g.x;
                        rhs[(2 * ia + 1, 0)] -= g.y;
                    }
                    if let Some((ib, mb)) = vb {
                        add_block(&mut triplets, ib, ib, DMat2::IDENTITY * w);
                        let g = mb.transpose() * c * w;
                        rhs[(2 * ib, 0)] += g.x;
                        rhs[(2 * ib + 1, 0)] += g.y;
                    }
                    if let (Some((ia, ma)), Some((ib, mb))) = (va, vb) {
                        add_block(&mut triplets, ia, ib, ma.transpose() * mb * -w);
                        add_block(&mut triplets, ib, ia, mb.transpose() * ma * -w);
                    }
                }
            }
        }
    }
    let matrix =
        SparseColMat::try_new_from_triplets(2 * n_vars, 2 * n_vars, &triplets).map_err(|e| {
            SnapError::Factorisation {
                reason: format!("{e:?}"),
            }
        })?;
    let factorisation = |e: faer::sparse::FaerError| SnapError::Factorisation {
        reason: format!("{e:?}"),
    };
    let symbolic = SymbolicLlt::try_new(matrix.symbolic(), Side::Lower).map_err(factorisation)?;
    let llt = Llt::try_new_with_symbolic(symbolic, matrix.as_ref(), Side::Lower).map_err(|e| {
        SnapError::Factorisation {
            reason: format!("{e:?}"),
        }
    })?;
    let y = llt.solve(&rhs);
    let positions: Vec<DVec2> = (0..m)
        .map(|w| match role[w] {
            Role::Fixed(p) => p,
            Role::Var {
                index,
                turns,
                offset,
            } => {
                DMat2::from_angle(f64::from(turns) * FRAC_PI_3)
                    * DVec2::new(y[(2 * index, 0)], y[(2 * index + 1, 0)])
                    + offset
            }
        })
        .collect();
    let flipped = map_distortion(&flat.cut_mesh, &positions).flipped_triangles;
    if flipped > 0 || positions.iter().any(|p| !p.is_finite()) {
        return Err(SnapError::Flipped { flipped });
    }
    let spacing = frame.spacing;
    let shift = |w: usize| positions[w].distance(x0[w]) / spacing;
    let figures = SnapFigures {
        cone_shift_max_spacings: fixed.iter().map(|&(w, _)| shift(w)).fold(0.0, f64::max),
        shift_max_spacings: (0..m).map(shift).fold(0.0, f64::max),
    };
    let FlatMaps {
        transitions,
        true_boundary,
        cut_sides,
        mismatch,
    } = flat_maps(lp, groups, &positions);
    let snapped = ConeFlattening {
        cone_images: flat.cones.iter().map(|c| positions[c.vertex]).collect(),
        positions,
        transitions,
        true_boundary,
        cut_sides,
        seam_mismatch_flat_mm: mismatch,
        ..flat.clone()
    };
    Ok((snapped, frame, figures))
}

/// Rounds the free side vectors `real` (lattice coordinates, pair p turning by `turns[p]`) to
/// lattice vectors that keep the polygon closed, sum over p of (I - R_p) D_p = 0.
fn rounded_sides(
    turns: &[u8],
    layout: &[(usize, bool)],
    corners: &[DVec2],
) -> Result<Vec<Vector>, SnapError> {
    let n = turns.len();
    let norm = |t: u8| 2.0 - 2.0 * (f64::from(t) * FRAC_PI_3).cos();
    // The side solved last takes what the closure leaves, so each candidate (the pairs of the
    // smallest non-zero |1 - w|^2, units at 60 degrees) is tried and the rounding that moves
    // the corners least is kept.
    let smallest = (0..n)
        .filter(|&p| !turns[p].is_multiple_of(6))
        .map(|p| norm(turns[p]))
        .fold(f64::INFINITY, f64::min);
    let candidates: Vec<Option<usize>> = if smallest.is_finite() {
        (0..n)
            .filter(|&p| !turns[p].is_multiple_of(6) && norm(turns[p]) <= smallest + 1e-9)
            .map(Some)
            .collect()
    } else {
        vec![None]
    };
    let mut best: Option<(f64, Vec<Vector>)> = None;
    let mut failure = None;
    for last in candidates {
        match rounded_with_last(turns, layout, corners, last) {
            Ok(d) => {
                let shift = corner_shift_max(turns, layout, corners, &d);
                if best.as_ref().is_none_or(|(b, _)| shift < *b) {
                    best = Some((shift, d));
                }
            }
            Err(e) => failure = Some(e),
        }
    }
    match (best, failure) {
        (Some((_, d)), _) => Ok(d),
        (None, Some(e)) => Err(e),
        (None, None) => Err(SnapError::NotIntegral { residual: f64::NAN }),
    }
}

/// The largest distance (in spacings) between the corners of the polygon with side vectors
/// `d` and `corners`.
fn corner_shift_max(
    turns: &[u8],
    layout: &[(usize, bool)],
    corners: &[DVec2],
    d: &[Vector],
) -> f64 {
    let mut at = [0i64; 2];
    let mut worst: f64 = 0.0;
    for (s, &(p, free)) in layout
        .iter()
        .enumerate()
        .take(corners.len().saturating_sub(1))
    {
        let v = if free {
            d[p]
        } else {
            let [i, j] = turned(d[p], turns[p]);
            [-i, -j]
        };
        at = [at[0] + v[0], at[1] + v[1]];
        worst = worst.max(cartesian(int_f(at) - corners[s + 1]).length());
    }
    worst
}

/// The rounding with side `last` solved from the closure.
fn rounded_with_last(
    turns: &[u8],
    layout: &[(usize, bool)],
    corners: &[DVec2],
    last: Option<usize>,
) -> Result<Vec<Vector>, SnapError> {
    let n = turns.len();
    let mut fixed: Vec<Option<Vector>> = vec![None; n];
    loop {
        let open: Vec<usize> = (0..n).filter(|&p| fixed[p].is_none()).collect();
        let relaxed = relaxed_sides(turns, layout, corners, &fixed, &open).ok_or_else(|| {
            SnapError::Factorisation {
                reason: "the rounding's least-squares system is singular".into(),
            }
        })?;
        let distance = |q: usize| {
            let v = relaxed[q];
            cartesian(v - int_f(nearest_node(v))).length()
        };
        let Some(q) = (0..open.len())
            .filter(|&q| Some(open[q]) != last)
            .min_by(|&a, &b| distance(a).total_cmp(&distance(b)).then(a.cmp(&b)))
        else {
            break;
        };
        fixed[open[q]] = Some(nearest_node(relaxed[q]));
    }
    if let Some(l) = last {
        // (I - R_l) D_l = -sum of the others, solved in integers.
        let mut rest = [0i64; 2];
        for p in (0..n).filter(|&p| p != l) {
            let [i, j] = minus_turned(fixed[p].unwrap_or([0, 0]), turns[p]);
            rest = [rest[0] + i, rest[1] + j];
        }
        // The matrix of I - R^t on integer coordinates, by its columns' images.
        let (c1, c2) = (
            minus_turned([1, 0], turns[l]),
            minus_turned([0, 1], turns[l]),
        );
        let det = (c1[0] * c2[1] - c2[0] * c1[1]) as f64;
        let (bx, by) = (-rest[0] as f64, -rest[1] as f64);
        let real_solution = DVec2::new(
            (bx * c2[1] as f64 - c2[0] as f64 * by) / det,
            (c1[0] as f64 * by - bx * c1[1] as f64) / det,
        );
        let d = [
            real_solution.x.round() as i64,
            real_solution.y.round() as i64,
        ];
        let check = col_apply(c1, c2, d);
        if check != [-rest[0], -rest[1]] {
            return Err(SnapError::NotIntegral {
                residual: (real_solution - int_f(d)).length(),
            });
        }
        fixed[l] = Some(d);
    }
    Ok(fixed.into_iter().map(|v| v.unwrap_or([0, 0])).collect())
}

/// The side vectors of the `open` pairs (lattice coordinates) that keep the cut polygon
/// closed and move its corners least from `corners` (lattice coordinates from the first
/// corner), the others `fixed`: a small least-squares problem with the closure as its one
/// (two-component) constraint, solved through its KKT system. `layout` gives per side, in loop
/// order, its pair and whether it is the pair's free side (the twin's vector is -R D).
fn relaxed_sides(
    turns: &[u8],
    layout: &[(usize, bool)],
    corners: &[DVec2],
    fixed: &[Option<Vector>],
    open: &[usize],
) -> Option<Vec<DVec2>> {
    let rotation = |p: usize| DMat2::from_angle(f64::from(turns[p]) * FRAC_PI_3);
    let k = layout.len();
    let column = |p: usize| open.iter().position(|&q| q == p);
    let unknowns = 2 * open.len();
    let rows = 2 * k.saturating_sub(1);
    let mut a = Mat::<f64>::zeros(rows, unknowns);
    let mut target = Mat::<f64>::zeros(rows, 1);
    let mut coefficient = vec![DMat2::ZERO; open.len()];
    let mut known = DVec2::ZERO;
    for s in 1..k {
        let (p, free) = layout[s - 1];
        let m = if free { DMat2::IDENTITY } else { -rotation(p) };
        match (column(p), fixed[p]) {
            (Some(q), _) => coefficient[q] += m,
            (None, Some(v)) => known += m * cartesian(int_f(v)),
            (None, None) => {}
        }
        let row = 2 * (s - 1);
        for (q, c) in coefficient.iter().enumerate() {
            for r in 0..2 {
                for col in 0..2 {
                    a[(row + r, 2 * q + col)] = c.col(col)[r];
                }
            }
        }
        let want = cartesian(corners[s]) - known;
        target[(row, 0)] = want.x;
        target[(row + 1, 0)] = want.y;
    }
    // KKT: [A^T A, C^T; C, 0] [D; lambda] = [A^T b; d].
    let size = unknowns + 2;
    let ata = a.transpose() * &a;
    let atb = a.transpose() * &target;
    let mut kkt = Mat::<f64>::zeros(size, size);
    let mut rhs = Mat::<f64>::zeros(size, 1);
    for i in 0..unknowns {
        for j in 0..unknowns {
            kkt[(i, j)] = ata[(i, j)];
        }
        rhs[(i, 0)] = atb[(i, 0)];
    }
    let mut closure = DVec2::ZERO;
    for (p, v) in fixed.iter().enumerate() {
        if let Some(v) = v {
            closure -= (DMat2::IDENTITY - rotation(p)) * cartesian(int_f(*v));
        }
    }
    for (q, &p) in open.iter().enumerate() {
        let c = DMat2::IDENTITY - rotation(p);
        for r in 0..2 {
            for col in 0..2 {
                kkt[(unknowns + r, 2 * q + col)] = c.col(col)[r];
                kkt[(2 * q + col, unknowns + r)] = c.col(col)[r];
            }
        }
    }
    rhs[(unknowns, 0)] = closure.x;
    rhs[(unknowns + 1, 0)] = closure.y;
    // With no open pair that turns, the closure is fixed already: keep the equations solvable.
    if open.iter().all(|&p| turns[p].is_multiple_of(6)) {
        kkt[(unknowns, unknowns)] = 1.0;
        kkt[(unknowns + 1, unknowns + 1)] = 1.0;
        rhs[(unknowns, 0)] = 0.0;
        rhs[(unknowns + 1, 0)] = 0.0;
    }
    let solution = kkt.partial_piv_lu().solve(&rhs);
    let values: Vec<DVec2> = (0..open.len())
        .map(|q| lattice_coordinates(DVec2::new(solution[(2 * q, 0)], solution[(2 * q + 1, 0)])))
        .collect();
    values.iter().all(|v| v.is_finite()).then_some(values)
}

fn int_f(v: Vector) -> DVec2 {
    DVec2::new(v[0] as f64, v[1] as f64)
}

fn col_apply(c1: Vector, c2: Vector, d: Vector) -> Vector {
    [c1[0] * d[0] + c2[0] * d[1], c1[1] * d[0] + c2[1] * d[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_turns_are_the_identity_and_rounded_sides_close_the_polygon() {
        for v in [[1, 0], [0, 1], [3, -2]] {
            assert_eq!(turned(v, 6), v);
            assert_eq!(turned(turned(v, 1), 5), v);
        }
        // A star of three cut branches from one cone to three leaves, each turning by 60
        // degrees, with corners off the lattice: the rounded sides close the polygon.
        let turns = [1u8, 1, 1];
        let layout = [
            (0, true),
            (0, false),
            (1, true),
            (1, false),
            (2, true),
            (2, false),
        ];
        let corners = [
            DVec2::ZERO,
            DVec2::new(2.1, 0.05),
            DVec2::new(0.1, -0.2),
            DVec2::new(-0.1, 1.9),
            DVec2::new(0.3, 0.1),
            DVec2::new(-1.2, -0.9),
        ];
        let d = rounded_sides(&turns, &layout, &corners).unwrap();
        let mut sum = [0i64; 2];
        for (v, &t) in d.iter().zip(&turns) {
            let [i, j] = minus_turned(*v, t);
            sum = [sum[0] + i, sum[1] + j];
        }
        assert_eq!(sum, [0, 0]);
    }
}
