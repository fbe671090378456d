//! The cut pattern of a tube for a rotary tube laser: unrolled, x round the rolled tube and y along it, every opening cut once and each rim once round, with no seam in the material.
//!
//! The linkage of a tube is laid flat with a seam: each seam pair is one hinge of the
//! periodic linkage, split into two sheet vertices one rest period apart. Cut as a flat sheet,
//! the seam hinges would be free corners and the rolled stent would fall apart along the
//! seam. So the pattern is built on three periods of the sheet side by side, with the seam
//! pairs between neighbouring periods joined into hinges: the middle period then has a bridge
//! at every hinge and every opening is whole. From that wide pattern one period is kept:
//! each opening whose centre lies in the middle period's window, and each rim's cut from a
//! point to the same point one circumference further, which closes on the tube. The window's
//! edges are the seam lines, where x wraps round; they are drawn on their own layer.
//!
//! The flat-sheet variant (`tube_flat_pattern`) is for a stent cut from sheet and rolled:
//! the sheet as it lies, cut open along the seam, with a joint hole in each triangle at
//! both copies of every seam hinge (a pin, ring or weld joins them once rolled) and the pair's
//! tag engraved beside each hole, so the assembler joins S7 to S7.

use super::ExportError;
use super::pattern::{
    Circle, ClosedPath, Label, OpenPath, Pattern, Seam, cut_pattern, label_height,
    ring_hole_radius_largest, ring_holes, sheet_placement,
};
use crate::linkage::Linkage;
use crate::params::{FabricationParams, JointStyle};
use glam::DVec2;
use std::collections::{BTreeMap, BTreeSet};

/// Two path vertices are the same point one circumference apart when they differ from that
/// by less than this fraction of the circumference (they are computed from the same rest
/// positions shifted by whole periods, so they agree to rounding).
const WRAP_TOLERANCE: f64 = 1e-7;

fn malformed(reason: String) -> ExportError {
    ExportError::MalformedLinkage { reason }
}

/// The sheet linkage repeated at -1, 0 and +1 periods with the seam pairs between the copies
/// joined; triangle `c * n + t` is triangle t of copy c (0, 1, 2 for -1, 0, +1 periods).
fn three_periods(linkage: &Linkage, period: DVec2) -> Result<Linkage, ExportError> {
    let rest = &linkage.vertices_rest;
    let length2 = period.length_squared();
    // Each sheet vertex as (its home vertex, whole periods from it).
    let mut home: Vec<(usize, i64)> = (0..rest.len()).map(|v| (v, 0)).collect();
    for &[a, b] in &linkage.seams {
        home[b] = (
            a,
            ((rest[b] - rest[a]).dot(period) / length2).round() as i64,
        );
    }
    let mut index: BTreeMap<(usize, i64), usize> = BTreeMap::new();
    let (mut wide_rest, mut wide_deployed) = (Vec::new(), Vec::new());
    let mut wide_triangles = Vec::with_capacity(3 * linkage.triangles.len());
    for copy in -1..=1i64 {
        for tri in &linkage.triangles {
            let t = tri.map(|v| {
                let (h, m) = home[v];
                *index.entry((h, m + copy)).or_insert_with(|| {
                    wide_rest.push(rest[h] + period * (m + copy) as f64);
                    wide_deployed.push(linkage.vertices_deployed[h]);
                    wide_rest.len() - 1
                })
            });
            wide_triangles.push(t);
        }
    }
    let edges = edge_set(&wide_triangles);
    let mut wide_openings = Vec::new();
    // An opening is kept in a copy when all its edges are there (at the two far ends some
    // are not, and those edges are part of the wide sheet's outline).
    for copy in -1..=1i64 {
        for opening in &linkage.openings {
            let cycle: Option<Vec<usize>> = opening
                .iter()
                .map(|&v| {
                    let (h, m) = home[v];
                    index.get(&(h, m + copy)).copied()
                })
                .collect();
            let Some(cycle) = cycle else { continue };
            if is_whole(&cycle, &edges) {
                wide_openings.push(cycle);
            }
        }
    }
    // The copies share the sheet's hinges and join its seam pairs into hinges, so the wide
    // sheet is a linkage whenever the sheet is; `Linkage::new` checks it once more all the same.
    Linkage::new(
        linkage.deployment,
        wide_deployed,
        wide_rest,
        wide_triangles,
        wide_openings,
        Vec::new(),
        Vec::new(),
    )
    .map_err(|e| {
        malformed(format!(
            "its three periods side by side are not a linkage: {e}"
        ))
    })
}

/// Every directed edge of `triangles`.
fn edge_set(triangles: &[[usize; 3]]) -> BTreeSet<(usize, usize)> {
    triangles
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .collect()
}

/// Whether each step of the opening `cycle` is an edge of a triangle in `edges`, one way or
/// the other: an opening across a tube's seam is not, in the sheet laid open.
fn is_whole(cycle: &[usize], edges: &BTreeSet<(usize, usize)>) -> bool {
    let k = cycle.len();
    (0..k).all(|i| {
        let (a, b) = (cycle[i], cycle[(i + 1) % k]);
        edges.contains(&(a, b)) || edges.contains(&(b, a))
    })
}

/// The sheet of a tube laid open along its seam: its openings across the seam are part of
/// the sheet's outline there, and the seam pairs are left to the joints.
fn open_sheet(linkage: &Linkage) -> Result<Linkage, ExportError> {
    let edges = edge_set(&linkage.triangles);
    Linkage::new(
        linkage.deployment,
        linkage.vertices_deployed.clone(),
        linkage.vertices_rest.clone(),
        linkage.triangles.clone(),
        linkage
            .openings
            .iter()
            .filter(|o| is_whole(o, &edges))
            .cloned()
            .collect(),
        linkage.anchors.clone(),
        Vec::new(),
    )
    .map_err(|e| {
        malformed(format!(
            "the sheet laid open along its seam is not a linkage: {e}"
        ))
    })
}

/// Centre of a path's vertices.
fn centre_of(vertices: &[super::pattern::PathVertex]) -> DVec2 {
    vertices.iter().fold(DVec2::ZERO, |s, v| s + v.point) / vertices.len().max(1) as f64
}

/// The part of the closed `outline` from its first vertex in `candidates` (by x) that has a
/// vertex `shift` further along the path, up to that vertex: one rim, once round the tube.
fn rim_cut(outline: &ClosedPath, candidates: &[usize], shift: DVec2) -> Option<OpenPath> {
    let v = &outline.vertices;
    let n = v.len();
    let tolerance = WRAP_TOLERANCE * shift.length();
    candidates.iter().find_map(|&i| {
        let target = v[i].point + shift;
        (1..n)
            .find(|&d| (v[(i + d) % n].point - target).length() <= tolerance)
            .map(|d| OpenPath {
                vertices: (0..=d).map(|k| v[(i + k) % n]).collect(),
            })
    })
}

/// The pattern of a tube's sheet linkage (`linkage.seams` joins it round, the rest period
/// `period` along +x) for a rotary tube laser; see the module documentation. Ring joints cut
/// every triangle apart anyway, so they get the flat-sheet pattern, as does a linkage without
/// seams.
pub fn tube_cut_pattern(
    linkage: &Linkage,
    period: DVec2,
    fab: &FabricationParams,
) -> Result<Pattern, ExportError> {
    if fab.joint != JointStyle::Bridge || linkage.seams.is_empty() {
        return cut_pattern(linkage, fab);
    }
    let circumference = period.length();
    if !(circumference.is_finite() && circumference > 0.0)
        || period.y.abs() > WRAP_TOLERANCE * circumference
    {
        return Err(malformed(format!(
            "the rest period {period:?} does not point along +x"
        )));
    }
    let wide = three_periods(linkage, period)?;
    let unbounded = FabricationParams {
        sheet_size_mm: [f64::INFINITY; 2],
        ..fab.clone()
    };
    let full = cut_pattern(&wide, &unbounded)?;

    // The window: one period in the middle of the wide pattern.
    let (lo, hi) = full.cut.iter().flat_map(|p| p.vertices.iter()).fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), v| (lo.min(v.point), hi.max(v.point)),
    );
    let x_seam = 0.5 * (lo.x + hi.x) - 0.5 * circumference;
    let in_window = |x: f64| x >= x_seam && x < x_seam + circumference;
    let mut openings = Vec::new();
    let mut outlines = Vec::new();
    for path in &full.cut {
        if path.signed_area() < 0.0 {
            if in_window(centre_of(&path.vertices).x) {
                openings.push(path.clone());
            }
        } else {
            outlines.push(path);
        }
    }
    let [outline] = outlines[..] else {
        return Err(malformed(format!(
            "its sheet has {} outlines round three periods; a tube has one",
            outlines.len()
        )));
    };
    // The outline runs counter-clockwise: along the first rim (below) towards +x and along
    // the second (above) towards -x. Each rim starts in a half of the window far enough from
    // the wide sheet's ends that it reaches the same point one circumference on.
    let y_mid = 0.5 * (lo.y + hi.y);
    let candidates = |below: bool, from: f64| -> Vec<usize> {
        let mut c: Vec<usize> = (0..outline.vertices.len())
            .filter(|&i| {
                let p = outline.vertices[i].point;
                (p.y < y_mid) == below && p.x >= from && p.x < from + 0.5 * circumference
            })
            .collect();
        c.sort_by(|&a, &b| {
            let (pa, pb) = (outline.vertices[a].point, outline.vertices[b].point);
            pa.x.total_cmp(&pb.x).then(a.cmp(&b))
        });
        c
    };
    // The first rim starts near the left seam line and runs right; the second starts near
    // the right one and runs left, so both stay between the seam lines.
    let below = candidates(true, x_seam);
    let mut above = candidates(false, x_seam + 0.5 * circumference);
    above.reverse();
    let rims: Vec<OpenPath> = [(below, period), (above, -period)]
        .into_iter()
        .map(|(c, shift)| rim_cut(outline, &c, shift))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            malformed(
                "a rim of its sheet does not repeat one rest period on, so it cannot be cut round \
                 the tube"
                    .into(),
            )
        })?;

    // Labels of the middle period, named by their triangle in the sheet linkage.
    let n_triangles = linkage.triangles.len();
    let engrave: Vec<Label> = full
        .engrave
        .iter()
        .enumerate()
        .filter(|(_, l)| in_window(l.centre.x))
        .map(|(i, l)| Label {
            text: (i % n_triangles).to_string(),
            ..l.clone()
        })
        .collect();

    let (offset, size) = sheet_placement(&openings, &rims, &[], fab.sheet_size_mm)?;
    Ok(Pattern {
        width_mm: size.x,
        height_mm: size.y,
        offset_mm: full.offset_mm + offset,
        cut: openings.iter().map(|p| p.translated(offset)).collect(),
        holes: Vec::new(),
        rims: rims.iter().map(|r| r.translated(offset)).collect(),
        score: Vec::new(),
        engrave: engrave
            .into_iter()
            .map(|l| Label {
                centre: l.centre + offset,
                ..l
            })
            .collect(),
        parts: 1,
        part_shift_mm: vec![DVec2::ZERO; n_triangles],
        settings: full.settings,
        seam: Some(Seam {
            x_mm: x_seam + offset.x,
            circumference_mm: circumference,
            y_min_mm: 0.0,
            y_max_mm: size.y,
        }),
    })
}

/// With no `hole_diameter_mm` given, a seam's joint hole is this fraction of the largest that
/// fits every seam triangle with the hinge width of material round it.
const SEAM_HOLE_FRACTION: f64 = 0.5;
/// A seam tag is at most this fraction of the largest label its triangle would hold at its
/// centre; off centre, between the centroid and its hole, it is smaller where it must be.
const SEAM_TAG_FRACTION: f64 = 0.8;

/// The joint holes and tags of a flat tube sheet: how many pairs were tagged and the holes'
/// diameter (the cut path lies half a kerf inside it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamJoints {
    pub pairs: usize,
    pub hole_diameter_mm: f64,
}

/// The flat-sheet pattern of a tube's sheet linkage (see the module documentation): the
/// sheet's own pattern with a joint hole at both copies of every seam hinge and the tag
/// `S<k>` (k the pair's index in `linkage.json` `seams`) beside each. A triangle's number is
/// not engraved where a seam tag is. Without seams it is the sheet's pattern.
pub fn tube_flat_pattern(
    linkage: &Linkage,
    fab: &FabricationParams,
) -> Result<(Pattern, SeamJoints), ExportError> {
    let mut pattern = cut_pattern(&open_sheet(linkage)?, fab)?;
    let rest = &linkage.vertices_rest;
    let mut pair_of: Vec<Option<usize>> = vec![None; rest.len()];
    for (k, &[a, b]) in linkage.seams.iter().enumerate() {
        pair_of[a] = Some(k);
        pair_of[b] = Some(k);
    }
    // Every triangle at a seam copy, in the pattern's frame, with its seam corners.
    let corners_of = |t: usize| {
        linkage.triangles[t].map(|v| rest[v] + pattern.part_shift_mm[t] + pattern.offset_mm)
    };
    let seam_triangles: Vec<usize> = (0..linkage.triangles.len())
        .filter(|&t| linkage.triangles[t].iter().any(|&v| pair_of[v].is_some()))
        .collect();
    if seam_triangles.is_empty() {
        return Ok((
            pattern,
            SeamJoints {
                pairs: 0,
                hole_diameter_mm: 0.0,
            },
        ));
    }
    let parts: Vec<([DVec2; 3], [bool; 3])> = seam_triangles
        .iter()
        .map(|&t| {
            (
                corners_of(t),
                linkage.triangles[t].map(|v| pair_of[v].is_some()),
            )
        })
        .collect();
    let material_mm = pattern.settings.hinge_width_mm.value_mm;
    let kerf_half = 0.5 * pattern.settings.kerf_mm.value_mm;
    let side_max = parts
        .iter()
        .flat_map(|(c, _)| (0..3).map(move |k| (c[(k + 1) % 3] - c[k]).length()))
        .fold(0.0, f64::max);
    let hole_radius = match fab.hole_diameter_mm {
        Some(d) => 0.5 * d,
        None => SEAM_HOLE_FRACTION * ring_hole_radius_largest(&parts, material_mm, side_max),
    };
    if !(hole_radius.is_finite() && hole_radius > kerf_half) {
        return Err(ExportError::HoleSmallerThanKerf {
            hole_diameter_mm: 2.0 * hole_radius,
            kerf_mm: 2.0 * kerf_half,
        });
    }
    // A seam triangle carries its tags instead of its number (the sheet's only labels so far
    // are the triangles' numbers).
    let numbers: BTreeSet<String> = seam_triangles.iter().map(|t| t.to_string()).collect();
    pattern.engrave.retain(|l| !numbers.contains(&l.text));
    let mut tagged = BTreeSet::new();
    for (&t, &(corners, is_seam)) in seam_triangles.iter().zip(&parts) {
        let Some(centres) = ring_holes(corners, is_seam, hole_radius, material_mm) else {
            let largest = ring_hole_radius_largest(&parts, material_mm, side_max);
            return Err(ExportError::TriangleTooSmallForHoles {
                at: super::fit::tightest(linkage, t),
                hole_diameter_mm: 2.0 * hole_radius,
                material_mm,
                required_side_mm: super::fit::ring_side_required(hole_radius, material_mm),
                hole_diameter_largest_mm: 2.0 * largest,
            });
        };
        let centroid = (corners[0] + corners[1] + corners[2]) / 3.0;
        let seam_corners: Vec<usize> = linkage.triangles[t]
            .iter()
            .filter_map(|&v| pair_of[v])
            .collect();
        let at: Vec<DVec2> = centres.iter().map(|&c| 0.5 * (c + centroid)).collect();
        for ((&centre, &k), &tag_centre) in centres.iter().zip(&seam_corners).zip(&at) {
            pattern.holes.push(Circle {
                centre,
                radius_mm: hole_radius - kerf_half,
            });
            let text = format!("S{k}");
            // The tag's box stays inside a disc clear of the triangle's sides, of its holes and
            // of the disc of the other tag in the same triangle.
            let room = (0..3)
                .map(|i| {
                    super::fit::distance_to_segment(tag_centre, corners[i], corners[(i + 1) % 3])
                })
                .chain(
                    centres
                        .iter()
                        .map(|&h| (tag_centre - h).length() - hole_radius),
                )
                .chain(
                    at.iter()
                        .filter(|&&o| o != tag_centre)
                        .map(|&o| 0.5 * (o - tag_centre).length()),
                )
                .fold(f64::INFINITY, f64::min);
            let box_diagonal_per_height = (1.0 + (0.6 * text.len() as f64).powi(2)).sqrt();
            let height_mm = (SEAM_TAG_FRACTION * label_height(corners, text.len()))
                .min(2.0 * room.max(0.0) / box_diagonal_per_height);
            pattern.engrave.push(Label {
                text,
                centre: tag_centre,
                height_mm,
            });
            tagged.insert(k);
        }
    }
    Ok((
        pattern,
        SeamJoints {
            pairs: tagged.len(),
            hole_diameter_mm: 2.0 * hole_radius,
        },
    ))
}
