//! The periodic linkage of a tube: a lattice with the period as a lattice vector, closed into a seamless cylinder by the quotient lattice, and its Kagome linkage placed on the surface.
//!
//! The period T of the flat strip must be a lattice vector, T = a e1 + b e2 for integers
//! (a, b), the chirality (as for a carbon nanotube): (n, 0) puts lattice edges around the
//! tube, (n, n) along it, anything else winds helically. That fixes the spacing to
//! |T| / sqrt(a^2 + ab + b^2) and the rotation to arg T minus the angle of (a, b), so the
//! triangle count can only approach `triangles_target` in steps of about 1 / n; the report
//! says so.

use crate::analysis::annulus::PeriodicFlattening;
use crate::linkage::kagome::{Kagome, KagomeError, TriangleOfPair, kagome_linkage};
use crate::linkage::lift::FlatLocator;
use crate::linkage::quotient::{
    LatticeFrame, LatticeTransition, QuotientDomain, QuotientError, QuotientLattice,
    quotient_lattice,
};
use crate::linkage::rest::RestPlacement;
use crate::progress::{Monitor, Stop};
use glam::DVec2;
use std::f64::consts::FRAC_PI_3;

/// The period in lattice coordinates: T = a e1 + b e2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Chirality {
    pub a: i64,
    pub b: i64,
}

impl Chirality {
    /// |a + b omega|^2 = a^2 + ab + b^2: the period's length squared in lattice spacings.
    pub fn norm_squared(self) -> i64 {
        self.a * self.a + self.a * self.b + self.b * self.b
    }

    /// Angle of a e1 + b e2 against e1, in radians (0 to 60 degrees for a > 0, b >= 0).
    pub fn angle(self) -> f64 {
        let (a, b) = (self.a as f64, self.b as f64);
        (b * 3f64.sqrt() / 2.0).atan2(a + b / 2.0)
    }
}

/// The lattice of a tube and how it was chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct PeriodicLattice {
    pub quotient: QuotientLattice,
    pub chirality: Chirality,
    /// The spacing `triangles_target` asked for, before quantisation.
    pub spacing_target: f64,
    /// Area of the flat strip.
    pub area_flat: f64,
}

/// The frame whose lattice has `period` as the vector (a, b): among the chiralities whose
/// spacing is within the quantisation step of `spacing_target` (half a step of their
/// direction's multiples, at least 1%), the one whose edge direction is closest to
/// `rotation_deg` (modulo 60 degrees), then the closest spacing; so rotation 0 gives (n, 0)
/// and 30 gives (n, n). The origin sits at the centre of the first up
/// triangle next to the start of the first rim, so no node lies on the rim.
pub fn periodic_frame(
    period: DVec2,
    spacing_target: f64,
    rotation_deg: f64,
) -> (LatticeFrame, Chirality) {
    let length = period.length();
    let cells = (length / spacing_target).max(1.0);
    // A direction (a, b) / gcd with a short primitive vector p comes in multiples whose
    // spacings are |p| / cells apart, so half of that is the best it can do; directions of
    // long primitive vectors are single lattice points, held to half a cell around.
    let tolerance = |c: Chirality| {
        let g = gcd(c.a, c.b).max(1);
        let primitive = Chirality {
            a: c.a / g,
            b: c.b / g,
        };
        let step = (primitive.norm_squared() as f64).sqrt();
        let family = if step <= 0.1 * cells { step } else { 1.0 };
        (0.5 * family / cells).max(0.01)
    };
    // The chirality angle the user's rotation asks for, in [0, 60) degrees.
    let wanted = (period.to_angle() - rotation_deg.to_radians()).rem_euclid(FRAC_PI_3);
    let angular = |c: Chirality| {
        let d = (c.angle() - wanted).rem_euclid(FRAC_PI_3);
        d.min(FRAC_PI_3 - d)
    };
    let spacing_error =
        |c: Chirality| (length / (c.norm_squared() as f64).sqrt() / spacing_target - 1.0).abs();
    let a_max = (2.0 * cells).ceil() as i64 + 1;
    // Ordered by: within the step first; then (within) the angle, to a nanoradian so that
    // multiples of one direction tie exactly; then the spacing error.
    let mut best: Option<((bool, i64, f64), Chirality)> = None;
    for a in 1..=a_max {
        for b in 0..=a_max {
            let c = Chirality { a, b };
            let e = spacing_error(c);
            if e > 1.0 {
                continue;
            }
            let within = e <= tolerance(c);
            let angle = if within {
                (angular(c) * 1e9).round() as i64
            } else {
                0
            };
            let key = (!within, angle, e);
            if best.as_ref().is_none_or(|(k, _)| key < *k) {
                best = Some((key, c));
            }
        }
    }
    let chirality = best.map_or(Chirality { a: 1, b: 0 }, |b| b.1);
    let spacing = length / (chirality.norm_squared() as f64).sqrt();
    let rotation = period.to_angle() - chirality.angle();
    let mut frame = LatticeFrame {
        origin: DVec2::ZERO,
        spacing,
        rotation,
    };
    let [e1, e2] = frame.basis();
    frame.origin = (e1 + e2) / 3.0;
    (frame, chirality)
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 { a.abs() } else { gcd(b, a % b) }
}

/// The flat locator, rims and transition of a periodic strip, for the quotient lattice.
pub fn periodic_domain<'a>(
    flat: &PeriodicFlattening,
    locator: &'a FlatLocator,
    frame: &LatticeFrame,
    chirality: Chirality,
) -> Result<QuotientDomain<'a>, QuotientError> {
    let transition = LatticeTransition::translation([chirality.a, chirality.b]);
    let (_, t) = transition.flat_map(frame);
    if (t - flat.period).length() > 1e-9 * flat.period.length() {
        return Err(QuotientError::NotASymmetry { index: 0 });
    }
    // The rims in cut-mesh numbering: the boundary edges of the cut mesh that are not cut edges.
    let m = &flat.cut_mesh;
    let mut count = std::collections::BTreeMap::<[usize; 2], usize>::new();
    for face in &m.faces {
        for k in 0..3 {
            let (a, b) = (face[k], face[(k + 1) % 3]);
            *count.entry([a.min(b), a.max(b)]).or_default() += 1;
        }
    }
    let on_cut = |v: usize| {
        flat.cut_path
            .iter()
            .position(|&w| w == flat.cut_original[v])
    };
    let boundary = count
        .iter()
        .filter(|(_, c)| **c == 1)
        .filter(|([a, b], _)| match (on_cut(*a), on_cut(*b)) {
            (Some(i), Some(j)) => i.abs_diff(j) != 1,
            _ => true,
        })
        .map(|([a, b], _)| [flat.positions[*a], flat.positions[*b]])
        .collect();
    let (lo, hi) = flat.positions.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    Ok(QuotientDomain {
        cuts: Vec::new(),
        locator,
        boundary,
        transitions: vec![transition],
        lo,
        hi,
    })
}

/// Area of the flat strip (the cut mesh's flat faces).
pub fn flat_area(flat: &PeriodicFlattening) -> f64 {
    crate::analysis::flatten::flat_area(&flat.cut_mesh.faces, &flat.positions)
}

/// The quotient lattice of a tube for about `triangles_target` triangles.
pub fn periodic_lattice(
    flat: &PeriodicFlattening,
    locator: &FlatLocator,
    triangles_target: usize,
    rotation_deg: f64,
    monitor: &Monitor,
) -> Result<PeriodicLattice, Stop<QuotientError>> {
    let area_flat = flat_area(flat);
    // A lattice face has area (sqrt 3 / 4) h^2.
    let spacing_target = (4.0 * area_flat / (3f64.sqrt() * triangles_target.max(1) as f64)).sqrt();
    let (frame, chirality) = periodic_frame(flat.period, spacing_target, rotation_deg);
    let domain = periodic_domain(flat, locator, &frame, chirality)?;
    let quotient = quotient_lattice(&domain, frame, monitor)?;
    Ok(PeriodicLattice {
        quotient,
        chirality,
        spacing_target,
        area_flat,
    })
}

/// The Kagome linkage of a quotient lattice: its combinatorics from the face list, and the
/// flat position of each linkage vertex (its lattice edge's midpoint) from a placed face
/// copy, brought into the flat domain through a transition where the copy lies across a cut.
pub fn quotient_kagome(
    lattice: &QuotientLattice,
    locator: &FlatLocator,
) -> Result<Kagome, KagomeError> {
    let mut kagome = kagome_linkage(&lattice.as_lattice())?;
    // Per linkage vertex, its midpoint in the placed copy of each face that holds it; one
    // that lies in the domain is used as it is. Only where none does is a transition asked
    // for: around a cone two transitions may both bring a point into the domain, and only
    // the placement of a face says which side of the cut the point belongs to.
    let mut placed: Vec<Vec<DVec2>> = vec![Vec::new(); kagome.n_vertices()];
    for (f, face) in lattice.faces.iter().enumerate() {
        let p = lattice.face_positions(f);
        for k in 0..3 {
            let (a, b) = (face[k], face[(k + 1) % 3]);
            if let Ok(e) = kagome.vertex_edge.binary_search(&[a.min(b), a.max(b)]) {
                placed[e].push(0.5 * (p[k] + p[(k + 1) % 3]));
            }
        }
    }
    for (e, mids) in placed.into_iter().enumerate() {
        let inside = mids.iter().copied().find(|m| locator.locate(*m).is_some());
        if let Some(mid) =
            inside.or_else(|| mids.first().map(|m| lattice.point_in_domain(locator, *m)))
        {
            kagome.vertex_flat[e] = mid;
        }
    }
    Ok(kagome)
}

/// The placement of a quotient linkage's triangles for the periodic rest state: each face at
/// its placed copy, each linkage vertex at home in the first triangle that holds it, and the
/// other triangle's copy of it a whole number of periods away.
pub fn periodic_placement(
    lattice: &QuotientLattice,
    kagome: &Kagome,
    period: DVec2,
) -> RestPlacement {
    let n = kagome.n_vertices();
    let mut home: Vec<Option<DVec2>> = vec![None; n];
    let face_corners: Vec<[DVec2; 3]> = (0..lattice.faces.len())
        .map(|f| lattice.face_positions(f))
        .collect();
    let mut slot_shifts = Vec::with_capacity(kagome.triangles.len());
    for (f, t) in kagome.triangles.iter().enumerate() {
        let c = face_corners[f];
        let mut shifts = [DVec2::ZERO; 3];
        for (k, &v) in t.iter().enumerate() {
            let mid = 0.5 * (c[k] + c[(k + 1) % 3]);
            let h = *home[v].get_or_insert(mid);
            // Snap to a whole number of periods: the copies differ by a lattice translation.
            let periods = ((mid - h).dot(period) / period.length_squared()).round();
            shifts[k] = periods * period;
        }
        slot_shifts.push(shifts);
    }
    RestPlacement {
        face_corners,
        face_up: lattice.face_up.clone(),
        slot_shifts,
        period,
        lattice_spacing: lattice.frame.spacing,
    }
}

/// A periodic linkage laid flat: each linkage vertex once per copy its triangles use, the
/// pairs of copies that join across the seam, and the openings with the copies that close
/// them in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct UnfoldedSheet {
    /// The periodic linkage vertex of each sheet vertex, and how many periods it is shifted
    /// from that vertex's home.
    pub origin: Vec<usize>,
    pub periods: Vec<i64>,
    pub triangles: Vec<[usize; 3]>,
    pub openings: Vec<Vec<usize>>,
    /// [home copy, shifted copy]: the shifted copy lies `periods` periods from the home one.
    pub seams: Vec<[usize; 2]>,
}

/// Unfolds a periodic linkage along its placement. Home copies keep the periodic vertex's
/// index; every other copy is appended, in vertex order.
pub fn unfolded_sheet(kagome: &Kagome, placement: &RestPlacement) -> UnfoldedSheet {
    let n = kagome.n_vertices();
    let periods_of = |f: usize, k: usize| -> i64 {
        let p = placement.period;
        if p.length_squared() > 0.0 {
            (placement.shift(f, k).dot(p) / p.length_squared()).round() as i64
        } else {
            0
        }
    };
    let mut extra: Vec<(usize, i64)> = Vec::new();
    for (f, t) in kagome.triangles.iter().enumerate() {
        for (k, &v) in t.iter().enumerate() {
            let m = periods_of(f, k);
            if m != 0 {
                extra.push((v, m));
            }
        }
    }
    extra.sort_unstable();
    extra.dedup();
    let mut origin: Vec<usize> = (0..n).collect();
    let mut periods = vec![0i64; n];
    let mut seams = Vec::with_capacity(extra.len());
    for &(v, m) in &extra {
        seams.push([v, origin.len()]);
        origin.push(v);
        periods.push(m);
    }
    let copy = |v: usize, m: i64| -> Option<usize> {
        if m == 0 {
            Some(v)
        } else {
            extra.binary_search(&(v, m)).ok().map(|i| n + i)
        }
    };
    let triangles: Vec<[usize; 3]> = kagome
        .triangles
        .iter()
        .enumerate()
        .map(|(f, t)| std::array::from_fn(|k| copy(t[k], periods_of(f, k)).unwrap_or(t[k])))
        .collect();
    // Openings: walk around from the first triangle's frame; a hinge whose copy in that frame
    // does not exist (both its triangles lie across the seam) keeps its home copy.
    let pairs = TriangleOfPair::new(&kagome.triangles);
    let openings = kagome
        .openings
        .iter()
        .map(|cycle| {
            let k = cycle.len();
            let mut offset = 0i64;
            let mut out = Vec::with_capacity(k);
            for i in 0..k {
                let (v, next) = (cycle[i], cycle[(i + 1) % k]);
                let Some((f, kv, kn)) = pairs.get(v, next) else {
                    out.push(v);
                    continue;
                };
                if i == 0 {
                    offset = -periods_of(f, kv);
                }
                let m = periods_of(f, kv) + offset;
                out.push(copy(v, m).unwrap_or(v));
                // The next triangle is placed so that it shares `next` with this one.
                if let Some((g, kg, _)) = pairs.get(next, cycle[(i + 2) % k]) {
                    offset += periods_of(f, kn) - periods_of(g, kg);
                }
            }
            out
        })
        .collect();
    UnfoldedSheet {
        origin,
        periods,
        triangles,
        openings,
        seams,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::annulus::periodic_flattening;
    use crate::input::tube::{self, TubeEnds};
    use crate::mesh::TriMesh;
    use crate::mesh::topology::topology;

    fn strip(mesh: &TriMesh, ends: TubeEnds) -> PeriodicFlattening {
        periodic_flattening(mesh, &topology(mesh).unwrap(), ends, &Monitor::silent()).unwrap()
    }

    #[test]
    fn the_frame_makes_the_period_a_lattice_vector_with_the_asked_chirality() {
        let period = DVec2::new(9.0, 0.0);
        let (frame, c) = periodic_frame(period, 0.75, 0.0);
        assert_eq!(c, Chirality { a: 12, b: 0 });
        assert!((frame.spacing - 0.75).abs() < 1e-12);
        // Edges along the axis: chirality (n, n).
        let (frame, c) = periodic_frame(period, 0.75, 30.0);
        assert_eq!(c.a, c.b, "{c:?}");
        let [e1, e2] = frame.basis();
        assert!((e1 * c.a as f64 + e2 * c.b as f64 - period).length() < 1e-12);
        // A helical choice keeps the spacing within the quantisation step.
        let (frame, c) = periodic_frame(period, 0.75, 10.0);
        let [e1, e2] = frame.basis();
        assert!((e1 * c.a as f64 + e2 * c.b as f64 - period).length() < 1e-12);
        assert!(
            (frame.spacing / 0.75 - 1.0).abs() <= 0.5 / 12.0,
            "{c:?} {frame:?}"
        );
    }

    #[test]
    fn a_cylinder_lattice_closes_into_a_seamless_tube_of_hexagons() {
        let (r, n) = (1.5, 48);
        let mesh = tube::cylinder(r, 6.0, n);
        for (ends, rotation) in [
            (TubeEnds::KeepLength, 0.0),
            (TubeEnds::Straight, 0.0),
            (TubeEnds::KeepLength, 30.0),
            (TubeEnds::Straight, 13.0),
        ] {
            let flat = strip(&mesh, ends);
            let locator = FlatLocator::new(&flat.cut_mesh, &flat.positions).unwrap();
            let lattice =
                periodic_lattice(&flat, &locator, 600, rotation, &Monitor::silent()).unwrap();
            let q = &lattice.quotient;
            let c = lattice.chirality;
            eprintln!("{ends:?} {rotation}: {c:?}, {} faces", q.faces.len());
            let topo = q.as_lattice().topology().unwrap();
            assert_eq!(topo.euler_characteristic(), 0, "{ends:?}");
            assert_eq!(topo.boundary_loops.len(), 2);
            if rotation == 0.0 {
                // Straight rims of an (n, 0) lattice: whole rows of 2n faces, n edges per rim.
                let cells = c.a as usize;
                assert_eq!(c.b, 0);
                assert_eq!(q.faces.len() % (2 * cells), 0, "{} faces", q.faces.len());
                for lp in &topo.boundary_loops {
                    assert_eq!(lp.len(), cells);
                }
            }
            let mut degree = vec![0usize; q.nodes.len()];
            for f in &q.faces {
                for &v in f {
                    degree[v] += 1;
                }
            }
            let boundary = topo.boundary_vertex_flags(q.nodes.len());
            assert!(
                (0..q.nodes.len())
                    .filter(|&v| !boundary[v])
                    .all(|v| degree[v] == 6)
            );
            // Every placed face copy is an equilateral lattice triangle.
            for f in 0..q.faces.len() {
                let [a, b, c] = q.face_positions(f);
                assert!((b - a).perp_dot(c - a) > 0.0);
                assert!(((b - a).length() - q.frame.spacing).abs() < 1e-12);
            }
            let kagome = quotient_kagome(q, &locator).unwrap();
            assert!(kagome.openings.iter().all(|o| o.len() == 6));
            assert_eq!(kagome.triangles.len(), q.faces.len());
            // Every linkage vertex lies in the flat domain, so it lifts to the tube.
            assert!(
                kagome
                    .vertex_flat
                    .iter()
                    .all(|p| locator.locate(*p).is_some())
            );
        }
    }

    #[test]
    fn a_cylinder_designs_to_a_seamless_periodic_linkage_within_every_target() {
        use crate::linkage::design::periodic_linkage_design;
        use crate::params::DesignParams;
        use crate::targets::*;
        // Four mesh segments per lattice cell around, as the stent generator makes them: a
        // coarser prism's creases bend the triangles that straddle them.
        let (r, n) = (1.5, 128);
        let mesh = tube::cylinder(r, 6.0, n);
        let flat = strip(&mesh, TubeEnds::KeepLength);
        let params = DesignParams {
            triangles_target: 2000,
            ..DesignParams::default()
        };
        let design = periodic_linkage_design(&mesh, &flat, &params, &Monitor::silent()).unwrap();
        let q = &design.quality;
        let p = design.periodic.as_ref().unwrap();
        eprintln!("{q:?}\n{p:?}");
        assert!(q.equilateral_error < EQUILATERAL_ERROR_MAX);
        assert!(q.cocircularity_error < COCIRCULARITY_ERROR_MAX);
        assert!(q.surface_distance < SURFACE_DISTANCE_MAX);
        assert!(q.rest_edge_error < REST_EDGE_ERROR_MAX);
        assert_eq!((q.overlapping_pairs, q.mirrored), (0, 0));
        let c = p.chirality;
        let h = flat.period.length() / (c.norm_squared() as f64).sqrt();
        // The map is an isometry, so the deployed sides are half the lattice spacing; the
        // free rims bend their triangles more than the middle third, which is uniform up to
        // the curvature of the openings (the hexagons cannot be planar on the cylinder).
        let l = &design.linkage;
        let (mut lo, mut hi, mut sum, mut count) = (f64::INFINITY, 0.0f64, 0.0, 0.0);
        for t in &l.triangles {
            let d = t.map(|v| l.vertices_deployed[v]);
            let side =
                ((d[1] - d[0]).length() + (d[2] - d[1]).length() + (d[0] - d[2]).length()) / 3.0;
            sum += side;
            count += 1.0;
            let z = (d[0].z + d[1].z + d[2].z) / 3.0;
            if (2.0..4.0).contains(&z) {
                lo = lo.min(side);
                hi = hi.max(side);
            }
        }
        eprintln!(
            "mean side {} (h / 2 = {}), middle spread {}",
            sum / count,
            h / 2.0,
            (hi - lo) / lo
        );
        assert!((sum / count - h / 2.0).abs() < 0.01 * h / 2.0);
        assert!((hi - lo) / lo < 0.03);
        assert!((p.spacing_flat - h).abs() < 1e-12);
        let rest_period = flat.period * (q.rest_spacing / h);
        assert!((p.period_rest - rest_period).length() < 1e-9 * rest_period.length());
        // Seams: the pairs coincide when deployed and lie one period apart at rest.
        assert!(!l.seams.is_empty() && l.anchors.is_empty());
        // One seam path holding every pair, one rest period across.
        let [path] = &l.seam_paths[..] else {
            panic!("{:?}", l.seam_paths);
        };
        assert_eq!(path.pairs.len(), l.seams.len());
        let t = path.rest_period_mm.expect("a tube's seam has its period");
        assert!((t.length() - rest_period.length()).abs() < 1e-9 * rest_period.length());
        assert_eq!(p.seam_gap_deployed_max, 0.0);
        assert!(p.seam_gap_rest_max < 1e-9 * rest_period.length(), "{p:?}");
        assert_eq!(
            l.vertices_deployed.len(),
            p.vertices_periodic + l.seams.len()
        );
        // Every sheet vertex is in one or two triangles; each seam vertex in exactly one.
        let mut uses = vec![0usize; l.vertices_rest.len()];
        for t in &l.triangles {
            for &v in t {
                uses[v] += 1;
            }
        }
        assert!(uses.iter().all(|&u| u == 1 || u == 2));
        for &[a, b] in &l.seams {
            assert_eq!((uses[a], uses[b]), (1, 1));
        }
        // Rest triangles counter-clockwise in the sheet.
        for t in &l.triangles {
            let [a, b, c] = t.map(|v| l.vertices_rest[v]);
            assert!((b - a).perp_dot(c - a) > 0.0);
        }
    }
}
