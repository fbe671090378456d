//! The linkage of a disk with cones: a lattice with a node at every cone's image, closed across the cuts by the quotient lattice, deployed on the uncut surface, and laid flat as a sheet split where a lattice edge's two faces lie on either side of a cut.
//!
//! A rotation by 60 degrees about a lattice node maps the lattice onto itself, so with the
//! lattice origin at the cone's image every transition of `analysis::cones` is a lattice
//! symmetry, and the quotient lattice has one vertex of degree 6 - d at the cone (a pentagon
//! opening for 300 degrees, a square for 240). Two cones are both nodes when their images
//! differ by a lattice vector, which fixes the spacing to |z2 - z1| / |a + b omega| for
//! integers (a, b), chosen as for a tube's period (`periodic::periodic_frame`).
//!
//! The rest state is flat and cannot close around a cone: each linkage vertex whose two
//! triangles lie on either side of a cut becomes two sheet vertices, a seam pair (`seams` in
//! `linkage.json`) that the deployed state joins. A seam across a 300 degree cone turns by
//! 60 degrees, which takes up triangles to down triangles, so its pairs cannot be joined
//! while the sheet is closed; across a 240 degree cone it turns by 120 degrees and they can.

use crate::analysis::cones::{ConeFlattening, turns_of_angle};
use crate::error::DesignError;
use crate::linkage::design::{LinkageDesign, LinkageTimings, lifted_and_deployed, linkage_quality};
use crate::linkage::kagome::{Kagome, TriangleOfPair};
use crate::linkage::lift::FlatLocator;
use crate::linkage::periodic::{periodic_frame, quotient_kagome};
use crate::linkage::quotient::{
    CutSide, LatticeFrame, LatticeTransition, Node, QuotientDomain, QuotientError, QuotientLattice,
    quotient_lattice,
};
use crate::linkage::rest::{RestPlacement, placed_rest_positions};
use crate::linkage::sizes::conformal_sides;
use crate::linkage::snap::{SnapFigures, snapped_flattening};
use crate::linkage::{Linkage, SeamKind, SeamPath};
use crate::mesh::TriMesh;
use crate::params::DesignParams;
use crate::progress::{Monitor, Stage, Stop};
use glam::{DVec2, DVec3};
use std::collections::BTreeMap;
use std::time::Instant;

/// How the lattice sits on the cones and what the seams measure.
#[derive(Clone, Debug, PartialEq)]
pub struct ConeFigures {
    /// The lattice vertex at each cone and its degree (6 - d).
    pub cone_degrees: Vec<usize>,
    /// Lattice spacing in the flat domain, and what `triangles_target` asked for.
    pub spacing_flat: f64,
    pub spacing_target_flat: f64,
    /// The seamless linkage's vertex count (the sheet has one more per seam pair).
    pub vertices_seamless: usize,
    /// Per seam pair, the rotation across it in turns of 60 degrees.
    pub seam_turns: Vec<u8>,
    /// Largest over smallest conformal side of the lattice's faces.
    pub scale_ratio_lattice: f64,
    /// What moving a closed surface's cone images onto lattice nodes moved (None on a disk).
    pub snap: Option<SnapFigures>,
}

impl ConeFigures {
    /// The rotations across the seams, each once, ascending.
    pub fn seam_turns_distinct_deg(&self) -> Vec<f64> {
        let mut turns = self.seam_turns.clone();
        turns.sort_unstable();
        turns.dedup();
        turns.into_iter().map(|t| f64::from(t) * 60.0).collect()
    }

    /// Whether every seam pair can be joined while the sheet is closed (`joins_closed`).
    pub fn joinable_closed(&self) -> bool {
        self.seam_turns.iter().all(|&t| joins_closed(t))
    }

    /// The seam pairs that cannot be joined while the sheet is closed.
    pub fn pairs_not_joinable_closed(&self) -> usize {
        self.seam_turns
            .iter()
            .filter(|&&t| !joins_closed(t))
            .count()
    }
}

/// Whether a seam that turns by `turns` steps of 60 degrees can be joined while the sheet is
/// closed: an even number of steps (120 degrees at a 240 degree cone) keeps up and down
/// triangles apart, an odd number (60 at a 300 degree cone) takes one to the other.
pub fn joins_closed(turns: u8) -> bool {
    turns.is_multiple_of(2)
}

/// The lattice frame with a node at every cone image: the origin at the first, and for two
/// cones the second a lattice vector away.
pub fn cone_frame(images: &[DVec2], spacing_target: f64, rotation_deg: f64) -> LatticeFrame {
    match images {
        [first, second, ..] => {
            let (frame, _) = periodic_frame(*second - *first, spacing_target, rotation_deg);
            LatticeFrame {
                origin: *first,
                ..frame
            }
        }
        [first] => LatticeFrame {
            origin: *first,
            spacing: spacing_target,
            rotation: rotation_deg.to_radians(),
        },
        [] => LatticeFrame {
            origin: DVec2::ZERO,
            spacing: spacing_target,
            rotation: rotation_deg.to_radians(),
        },
    }
}

/// The quotient lattice of a disk with cones for about `triangles_target` triangles, and the
/// spacing asked for.
pub fn cone_lattice(
    flat: &ConeFlattening,
    locator: &FlatLocator,
    triangles_target: usize,
    rotation_deg: f64,
    monitor: &Monitor,
) -> Result<(QuotientLattice, f64), Stop<QuotientError>> {
    let spacing_target = flat.spacing_target(triangles_target);
    let frame = cone_frame(&flat.cone_images, spacing_target, rotation_deg);
    Ok((
        cone_quotient(flat, locator, frame, monitor)?,
        spacing_target,
    ))
}

/// The quotient lattice of a cut flattening on `frame`, whose nodes must include every cone
/// image (so that every transition is a lattice symmetry).
pub fn cone_quotient(
    flat: &ConeFlattening,
    locator: &FlatLocator,
    frame: LatticeFrame,
    monitor: &Monitor,
) -> Result<QuotientLattice, Stop<QuotientError>> {
    let mut transitions = Vec::with_capacity(flat.transitions.len());
    for (index, &(turns, translation)) in flat.transitions.iter().enumerate() {
        let g = LatticeTransition::of_flat_map(&frame, turns, translation, 1e-6)
            .ok_or(QuotientError::NotASymmetry { index })?;
        transitions.push(g);
    }
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in &flat.positions {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let mut cuts = Vec::with_capacity(flat.cut_sides.len());
    for &([a, b], turns, translation) in &flat.cut_sides {
        let index = flat
            .transitions
            .iter()
            .position(|t| t.0 == turns || (6 - t.0) % 6 == turns)
            .unwrap_or(0);
        let transition = LatticeTransition::of_flat_map(&frame, turns, translation, 1e-6)
            .ok_or(QuotientError::NotASymmetry { index })?;
        cuts.push(CutSide {
            segment: [flat.positions[a], flat.positions[b]],
            transition,
        });
    }
    let domain = QuotientDomain {
        cuts,
        locator,
        boundary: flat
            .true_boundary
            .iter()
            .map(|&[a, b]| [flat.positions[a], flat.positions[b]])
            .collect(),
        transitions,
        lo,
        hi,
    };
    quotient_lattice(&domain, frame, monitor)
}

/// A seamless linkage laid flat: each linkage vertex once per distinct placement its two
/// triangles give it.
struct SplitSheet {
    kagome: Kagome,
    /// The seamless vertex of each sheet vertex (home copies keep their index).
    origin: Vec<usize>,
    /// [home copy, other copy], and the rotation between their faces in turns of 60 degrees.
    seams: Vec<[usize; 2]>,
    seam_turns: Vec<u8>,
}

/// Twice the midpoint of slot k of a placed face, in integer lattice coordinates.
fn slot_key(corners: &[Node; 3], k: usize) -> Node {
    let (a, b) = (corners[k], corners[(k + 1) % 3]);
    [a[0] + b[0], a[1] + b[1]]
}

/// Splits the seamless Kagome linkage of `lattice` where a vertex's two triangles place it
/// at different points of the plane (on either side of a cut).
fn split_sheet(lattice: &QuotientLattice, kagome: &Kagome) -> SplitSheet {
    let n = kagome.n_vertices();
    let mut home: Vec<Option<Node>> = vec![None; n];
    let mut copies: BTreeMap<(usize, Node), usize> = BTreeMap::new();
    let mut origin: Vec<usize> = (0..n).collect();
    let mut seams = Vec::new();
    let mut seam_turns = Vec::new();
    let mut home_face = vec![0usize; n];
    let mut triangles = Vec::with_capacity(kagome.triangles.len());
    for (f, t) in kagome.triangles.iter().enumerate() {
        let corners = &lattice.face_corners[f];
        let mut sheet = [0usize; 3];
        for (k, &v) in t.iter().enumerate() {
            let key = slot_key(corners, k);
            let h = *home[v].get_or_insert_with(|| {
                home_face[v] = f;
                key
            });
            sheet[k] = if h == key {
                v
            } else {
                *copies.entry((v, key)).or_insert_with(|| {
                    origin.push(v);
                    let copy = origin.len() - 1;
                    seams.push([v, copy]);
                    // The two faces' placed copies differ by the rotation that carries one
                    // orientation of the shared edge onto the other.
                    let turns = turns_between(lattice, home_face[v], f);
                    seam_turns.push(turns);
                    copy
                })
            };
        }
        triangles.push(sheet);
    }
    let pairs = TriangleOfPair::new(&kagome.triangles);
    // A gap survives where both its triangles use the same copy of the hinge.
    let copy_in = |f: usize, slot: usize| triangles[f][slot];
    let mut hinge_gaps = Vec::new();
    for &[hinge, next, previous] in &kagome.hinge_gaps {
        if let (Some((f1, h1, n1)), Some((f2, h2, p2))) =
            (pairs.get(hinge, next), pairs.get(hinge, previous))
            && copy_in(f1, h1) == copy_in(f2, h2)
        {
            hinge_gaps.push([copy_in(f1, h1), copy_in(f1, n1), copy_in(f2, p2)]);
        }
    }
    // An opening's vertices as its triangles place them; one cut by a seam is no longer a
    // cycle of triangle edges, and the pattern treats it as part of the outline.
    let openings = kagome
        .openings
        .iter()
        .map(|cycle| {
            let k = cycle.len();
            (0..k)
                .map(|i| match pairs.get(cycle[i], cycle[(i + 1) % k]) {
                    Some((f, slot, _)) => copy_in(f, slot),
                    None => cycle[i],
                })
                .collect()
        })
        .collect();
    let sheet = Kagome {
        vertex_edge: origin.iter().map(|&v| kagome.vertex_edge[v]).collect(),
        vertex_flat: origin.iter().map(|&v| kagome.vertex_flat[v]).collect(),
        triangles,
        openings,
        opening_centre: kagome.opening_centre.clone(),
        anchors: kagome.anchors.clone(),
        hinge_gaps,
    };
    SplitSheet {
        kagome: sheet,
        origin,
        seams,
        seam_turns,
    }
}

/// Orders the seam pairs along the cuts: each pair goes with the cut path that passes nearest
/// to it (deployed, against the paths' vertices on `surface`), and along that path by its
/// nearest vertex, from the path's start, which is a cone. So the pattern's tags `S<k>` count
/// outwards from each cone, the order in which the seam is joined, and on a closed surface
/// each branch of the cut tree (between two cones) is a seam of its own.
/// Returns the cut path of each pair in the new order.
fn order_seams_along_cuts(
    sheet: &mut SplitSheet,
    deployed: &[DVec3],
    flat: &ConeFlattening,
    surface: &TriMesh,
) -> Vec<usize> {
    let key = |pair: &[usize; 2]| -> (usize, usize) {
        let p = deployed[pair[0]];
        flat.cut_paths
            .iter()
            .enumerate()
            .flat_map(|(i, path)| path.iter().enumerate().map(move |(k, &v)| (i, k, v)))
            .map(|(i, k, v)| {
                let q = surface.positions.get(v).copied();
                ((i, k), q.map_or(f64::INFINITY, |q| p.distance(q)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map_or((0, 0), |(key, _)| key)
    };
    let keys: Vec<(usize, usize)> = sheet.seams.iter().map(key).collect();
    let mut order: Vec<usize> = (0..sheet.seams.len()).collect();
    order.sort_by(|&a, &b| keys[a].cmp(&keys[b]).then(a.cmp(&b)));
    let path_of = order.iter().map(|&i| keys[i].0).collect();
    sheet.seams = order.iter().map(|&i| sheet.seams[i]).collect();
    sheet.seam_turns = order.iter().map(|&i| sheet.seam_turns[i]).collect();
    path_of
}

/// One seam path per cut path that has pairs: its pairs in joining order, the cones it runs
/// between (one on a disk, whose cuts end on the boundary; two on a closed surface), and the
/// rotation across it.
fn seam_paths(path_of: &[usize], seam_turns: &[u8], flat: &ConeFlattening) -> Vec<SeamPath> {
    let cone_at = |v: usize| flat.cones.iter().position(|c| c.vertex == v);
    flat.cut_paths
        .iter()
        .enumerate()
        .filter_map(|(i, path)| {
            let pairs: Vec<usize> = (0..path_of.len()).filter(|&k| path_of[k] == i).collect();
            let turns = seam_turns.get(*pairs.first()?).copied().unwrap_or(0);
            let mut cones: Vec<usize> = [path.first(), path.last()]
                .into_iter()
                .flatten()
                .filter_map(|&v| cone_at(v))
                .collect();
            cones.dedup();
            Some(SeamPath {
                kind: SeamKind::Cone,
                cones,
                rotation_deg: f64::from(turns) * 60.0,
                rest_period_mm: None,
                joinable_closed: pairs.iter().all(|&k| joins_closed(seam_turns[k])),
                pairs,
            })
        })
        .collect()
}

/// The rotation (turns of 60 degrees) between the placed copies of faces f and g, read off
/// the direction of a lattice edge they share: the same class edge, placed in each.
fn turns_between(lattice: &QuotientLattice, f: usize, g: usize) -> u8 {
    let (a, b) = (lattice.faces[f], lattice.faces[g]);
    for i in 0..3 {
        for j in 0..3 {
            // The shared edge runs a[i] -> a[i + 1] in f and the other way in g.
            if a[i] == b[(j + 1) % 3] && a[(i + 1) % 3] == b[j] {
                let pf = lattice.face_positions(f);
                let pg = lattice.face_positions(g);
                let df = pf[(i + 1) % 3] - pf[i];
                let dg = pg[j] - pg[(j + 1) % 3];
                return turns_of_angle(dg.to_angle() - df.to_angle());
            }
        }
    }
    0
}

/// Designs the linkage of a disk `target` (in mm) with cones from its cut flattening: the
/// quotient lattice with a node at each cone, lifted through the cut mesh, deployed on the
/// uncut surface, and laid flat as a sheet with a seam pair wherever a cut separates a
/// vertex's two triangles. The rim corners are anchors, as on any disk.
pub fn cone_linkage_design(
    target: &TriMesh,
    flat: &ConeFlattening,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<LinkageDesign, DesignError> {
    let mut timings = LinkageTimings::default();
    monitor.check()?;
    monitor.report(Stage::Lattice, 0.0, None, None);
    let start = Instant::now();
    // A closed surface's cones, and a disk's beyond two, are moved onto lattice nodes first
    // (`snap`); a disk's one or two are nodes by the choice of the lattice.
    let spacing_target = flat.spacing_target(params.triangles_target);
    let snapped;
    let (flat, frame, snap) = if flat.closed || flat.cones.len() > 2 {
        let (s, frame, figures) =
            snapped_flattening(flat, spacing_target, params.lattice_rotation_deg)?;
        snapped = s;
        (&snapped, frame, Some(figures))
    } else {
        let frame = cone_frame(
            &flat.cone_images,
            spacing_target,
            params.lattice_rotation_deg,
        );
        (flat, frame, None)
    };
    let locator = FlatLocator::new(&flat.cut_mesh, &flat.positions)?;
    let quotient = cone_quotient(flat, &locator, frame, monitor)?;
    let kagome = quotient_kagome(&quotient, &locator)?;
    let lattice = quotient.as_lattice();
    let face_corners: Vec<[DVec2; 3]> = (0..quotient.faces.len())
        .map(|f| quotient.face_positions(f))
        .collect();
    // Every placed face has its centroid in the cut disk (or on a cut), so its conformal
    // scale is read there; mapping its corners one by one would tear a face across a cut.
    let cut_log_scale: Vec<f64> = flat
        .cut_original
        .iter()
        .map(|&v| flat.log_scale[v])
        .collect();
    let conformal = conformal_sides(
        &flat.cut_mesh,
        &locator,
        &face_corners,
        quotient.frame.spacing,
        &cut_log_scale,
    );
    timings.lattice_s = start.elapsed().as_secs_f64();

    let (deployed, report_3d) = lifted_and_deployed(
        target,
        &flat.cut_mesh,
        &locator,
        &kagome,
        &conformal,
        params,
        monitor,
        &mut timings,
    )?;

    let start = Instant::now();
    let mut sheet = split_sheet(&quotient, &kagome);
    let sheet_deployed: Vec<DVec3> = sheet.origin.iter().map(|&v| deployed[v]).collect();
    let path_of = order_seams_along_cuts(&mut sheet, &sheet_deployed, flat, target);
    let paths = seam_paths(&path_of, &sheet.seam_turns, flat);
    let placement = RestPlacement {
        face_corners,
        face_up: quotient.face_up.clone(),
        slot_shifts: Vec::new(),
        period: DVec2::ZERO,
        lattice_spacing: quotient.frame.spacing,
    };
    let (rest, report_2d) = placed_rest_positions(
        &sheet.kagome,
        &placement,
        &sheet_deployed,
        params.pre_open,
        &params.solver,
        monitor,
    )?;
    timings.optimize_2d_s = start.elapsed().as_secs_f64();

    let quality = linkage_quality(
        target,
        &kagome,
        quotient.frame.spacing,
        &deployed,
        &conformal,
        &report_3d,
        &report_2d,
    );
    let mut degree = vec![0usize; quotient.nodes.len()];
    for f in &quotient.faces {
        for &c in f {
            degree[c] += 1;
        }
    }
    // Every image of a cone is a node of its class (on a disk the cone has one image; on a
    // closed surface one per cut branch at it), and the class's canonical copy is one of
    // them, since all lie on the cut disk.
    let cone_degrees = (0..flat.cones.len())
        .map(|cone| {
            flat.cone_copies(cone)
                .find_map(|w| {
                    let c = quotient.frame.coordinates(flat.positions[w]);
                    let node = [c.x.round() as i64, c.y.round() as i64];
                    quotient.nodes.iter().position(|k| *k == node)
                })
                .map_or(0, |c| degree[c])
        })
        .collect();
    let (lo, hi) = conformal
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    let figures = ConeFigures {
        cone_degrees,
        spacing_flat: quotient.frame.spacing,
        spacing_target_flat: spacing_target,
        vertices_seamless: kagome.n_vertices(),
        seam_turns: sheet.seam_turns.clone(),
        scale_ratio_lattice: hi / lo,
        snap,
    };
    let linkage = Linkage::new(
        params.deployment,
        sheet_deployed,
        rest,
        sheet.kagome.triangles,
        sheet.kagome.openings,
        sheet.kagome.anchors,
        sheet.seams,
    )?
    .with_seam_paths(paths)?;
    Ok(LinkageDesign {
        linkage,
        lattice,
        timings,
        optimize_3d: report_3d,
        rest_2d: report_2d,
        quality,
        conformal_sides: conformal,
        periodic: None,
        cones: Some(figures),
        vertex_lattice_edge: Vec::new(),
    })
}
