//! Cut patterns checked as a laser sees them, on the SVG as written: every cut path a simple closed curve, no two crossing, every web of material between two cuts at least the kerf plus its margin (the geo crate's validity, intersection and distance predicates).

use crate::common::artifact;
use crate::common::pattern::pattern_svg_bytes;
use crate::common::svg::{Svg, parse_svg};
use geo::{BoundingRect, Distance, Euclidean, Intersects, Line, LineString, Polygon, Validation};
use glam::DVec2;
use rstar::primitives::{GeomWithData, Rectangle};
use rstar::{AABB, RTree, RTreeObject};
use solver::corpus;
use solver::export::{ExportError, cut_pattern};
use solver::fixtures::{regular_kagome, sphere_lift};
use solver::input::formats::obj_bytes;
use solver::mesh::TriMesh;
use solver::params::{DesignParams, FabricationParams, JointStyle};
use solver::pipeline::design;
use solver::progress::Monitor;

/// Arcs become polylines of this many points per turn; their chords then stay within
/// 3e-4 of the radius of the arc, far below the tolerances below.
const PER_TURN: usize = 128;

/// Every cut of the SVG's cut layer as a closed ring: paths, then holes.
fn cut_rings(svg: &Svg) -> Vec<LineString<f64>> {
    let mut rings: Vec<Vec<DVec2>> = svg
        .cut
        .iter()
        .map(|path| path.iter().flat_map(|s| s.points(PER_TURN)).collect())
        .collect();
    for &(c, r) in &svg.holes {
        rings.push(
            (0..PER_TURN)
                .map(|i| {
                    c + r * DVec2::from_angle(std::f64::consts::TAU * i as f64 / PER_TURN as f64)
                })
                .collect(),
        );
    }
    rings
        .into_iter()
        .map(|points| {
            let mut coords: Vec<(f64, f64)> = points.iter().map(|p| (p.x, p.y)).collect();
            coords.push(coords[0]);
            LineString::from(coords)
        })
        .collect()
}

/// Asserts that a laser can cut the pattern: every cut ring is a valid (simple) polygon
/// boundary, no two rings intersect, and every two are at least `spacing_min_mm` apart
/// centre line to centre line. Returns the smallest spacing found and the number of rings.
fn assert_laser_cuttable(svg_bytes: &[u8], spacing_min_mm: f64, what: &str) -> (f64, usize) {
    assert_cuttable(svg_bytes, spacing_min_mm, None, what)
}

/// `assert_laser_cuttable`, and for a pattern cut on a tube of circumference `wrap`, with its
/// open rim cuts as lines and every cut also against the copies of the others one
/// circumference to either side, which is where they lie on the tube.
fn assert_cuttable(
    svg_bytes: &[u8],
    spacing_min_mm: f64,
    wrap: Option<f64>,
    what: &str,
) -> (f64, usize) {
    let svg = parse_svg(svg_bytes);
    let rings = cut_rings(&svg);
    for (i, ring) in rings.iter().enumerate() {
        if let Err(e) = Polygon::new(ring.clone(), vec![]).check_validation() {
            panic!("{what}: cut path {i} is not a simple closed curve: {e}");
        }
    }
    let closed = rings.len();
    let mut paths = rings;
    for rim in &svg.open {
        let mut points: Vec<DVec2> = rim.iter().flat_map(|s| s.points(PER_TURN)).collect();
        points.extend(rim.last().map(|s| s.b));
        paths.push(LineString::from(
            points.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>(),
        ));
    }
    let shifts: Vec<f64> = wrap.map_or(vec![0.0], |t| vec![0.0, -t, t]);
    // Pairs of segments of different paths near each other, through an R-tree of segments
    // (the outline ring is near every boundary opening, so whole rings would be too slow).
    // A path's identity is (path, copy); copy 0 is the one written. A rim meets its own
    // copies end to end, which is how it closes round the tube.
    let lines: Vec<((usize, usize), Line<f64>)> = paths
        .iter()
        .enumerate()
        .flat_map(|(i, r)| {
            shifts.iter().enumerate().flat_map(move |(c, &dx)| {
                r.lines().map(move |l| {
                    let moved = Line::new((l.start.x + dx, l.start.y), (l.end.x + dx, l.end.y));
                    ((i, c), moved)
                })
            })
        })
        .collect();
    let boxes: Vec<GeomWithData<Rectangle<[f64; 2]>, usize>> = lines
        .iter()
        .enumerate()
        .map(|(k, (_, l))| {
            let b = l.bounding_rect();
            GeomWithData::new(
                Rectangle::from_corners([b.min().x, b.min().y], [b.max().x, b.max().y]),
                k,
            )
        })
        .collect();
    let tree = RTree::bulk_load(boxes.clone());
    // SVG rounding (1e-6 mm) and arc chords (3e-4 of a radius) may bring two cuts closer.
    let tolerance = 1e-5 + 1e-3 * spacing_min_mm;
    let mut closest = f64::INFINITY;
    for b in &boxes {
        let env = b.geom().envelope();
        let (lo, hi) = (env.lower(), env.upper());
        let m = 2.0 * spacing_min_mm;
        let near = AABB::from_corners([lo[0] - m, lo[1] - m], [hi[0] + m, hi[1] + m]);
        let (i, line) = lines[b.data];
        for other in tree.locate_in_envelope_intersecting(near) {
            let (j, other_line) = lines[other.data];
            let same_rim = i.0 == j.0 && i.0 >= closed;
            if j <= i || (i.1 != 0 && j.1 != 0) || same_rim {
                continue;
            }
            assert!(
                !line.intersects(&other_line),
                "{what}: cut paths {i:?} and {j:?} cross near {:?}",
                line.start
            );
            let d = Euclidean.distance(&line, &other_line);
            assert!(
                d >= spacing_min_mm - tolerance,
                "{what}: cut paths {i:?} and {j:?} are {d} mm apart near {:?}, less than the kerf plus margin {spacing_min_mm} mm",
                line.start
            );
            closest = closest.min(d);
        }
    }
    (closest, paths.len())
}

/// Designs `mesh` with default fabrication settings (simulation skipped: it is not what is
/// tested here) and checks the pattern as written; returns the report's fabrication section.
fn designed_pattern_is_cuttable(
    what: &str,
    mesh: &TriMesh,
    triangles_target: usize,
    joint: JointStyle,
) -> serde_json::Value {
    let params = DesignParams {
        triangles_target,
        ..DesignParams::default()
    };
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    designed_obj_is_cuttable(what, &bytes, params, joint)
}

/// `designed_pattern_is_cuttable` for the OBJ `bytes` and the parameters `params` (with the
/// simulation skipped, the joint style `joint` and a sheet large enough for one part).
fn designed_obj_is_cuttable(
    what: &str,
    bytes: &[u8],
    mut params: DesignParams,
    joint: JointStyle,
) -> serde_json::Value {
    params.solver.iterations_max_simulation = 0;
    params.fabrication.joint = joint;
    params.fabrication.sheet_size_mm = [5000.0, 5000.0];
    let d = design(bytes, Some("surface.obj"), &params, &Monitor::silent())
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    let report: serde_json::Value =
        serde_json::from_slice(artifact(&d.artifacts, "report.json")).unwrap();
    let fab = report["fabrication"].clone();
    let value = |key: &str| {
        fab[key]["value_mm"]
            .as_f64()
            .unwrap_or_else(|| panic!("{what}: no {key} in {fab}"))
    };
    let (kerf, hinge) = (value("kerf_mm"), value("hinge_width_mm"));
    for key in ["kerf_mm", "hinge_width_mm"] {
        assert_eq!(fab[key]["chosen"], true, "{what}: {fab}");
        assert!(!fab[key]["why"].as_str().unwrap().is_empty());
    }
    assert!(
        kerf > 0.0 && kerf <= solver::export::fit::KERF_DEFAULT_MM,
        "{what}: {fab}"
    );
    assert!(
        hinge >= solver::export::fit::HINGE_WIDTH_MIN_KERFS * kerf * (1.0 - 1e-12),
        "{what}: {fab}"
    );
    let spacing = fab["cut_spacing_min_mm"].as_f64().unwrap();
    assert!(spacing >= kerf * (1.0 + solver::export::fit::WEB_MARGIN_OF_KERF) * (1.0 - 1e-12));
    let svg = artifact(&d.artifacts, "pattern.svg");
    // Written for a look (rsvg-convert to PNG) next to the other test outputs.
    let file = format!("laser_{}_{:?}.svg", what.replace(' ', "_"), joint).to_lowercase();
    std::fs::write(
        std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(file),
        svg,
    )
    .unwrap();
    let wrap = report["tube"]["period_mm"].as_f64();
    let (closest, rings) = assert_cuttable(svg, spacing, wrap, what);
    // A tube's flat-sheet variant is cut as a plain sheet, joint holes and all.
    if let Some(flat) = d.artifacts.iter().find(|a| a.name == "pattern_flat.svg") {
        let file = format!("laser_{}_{:?}_flat.svg", what.replace(' ', "_"), joint).to_lowercase();
        std::fs::write(
            std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(file),
            &flat.bytes,
        )
        .unwrap();
        assert_cuttable(&flat.bytes, spacing, None, &format!("{what}, flat sheet"));
    }
    println!(
        "{what}: {} triangles, {rings} cuts, kerf {kerf:.5} mm, hinge {hinge:.5} mm, closest cuts {closest:.5} mm (at least {spacing:.5})",
        report["triangles"]
    );
    fab
}

#[test]
fn a_hemisphere_with_a_pole_cone_cuts_cleanly_open_along_its_seam() {
    // The sheet is open along the lattice cut from the pole: both copies of every seam hinge
    // carry a joint hole and a tag, and nothing may cross across the gap.
    let mesh = solver::corpus::sphere_cap(50.0, std::f64::consts::FRAC_PI_2, 48);
    let params = DesignParams {
        triangles_target: 2000,
        cones: vec![solver::params::ConeSpec {
            position_mm: [0.0, 0.0, 52.0],
            angle_deg: 300.0,
        }],
        ..DesignParams::default()
    };
    let bytes = obj_bytes(&mesh.positions, &mesh.faces);
    designed_obj_is_cuttable("hemisphere with a cone", &bytes, params, JointStyle::Bridge);
}

#[test]
fn a_tapered_stent_cuts_cleanly_round_its_tube() {
    // 3.0 mm tapering to 2.7 mm over 10 mm: cut unrolled on a rotary laser, its openings and
    // rims are checked against each other across the seam too.
    let mesh = solver::input::tube::frustum(1.5, 1.35, 10.0, 64);
    let fab = designed_pattern_is_cuttable("tapered stent", &mesh, 500, JointStyle::Bridge);
    assert!(fab["kerf_mm"]["value_mm"].as_f64().unwrap() < 0.05, "{fab}");
}

#[test]
fn default_bridge_patterns_of_domes_cut_cleanly_at_every_scale() {
    // The README's session (2000 triangles, bridge joints) on a dome 100 mm across, where every
    // opening's cut used to cross itself at the opening's centre.
    designed_pattern_is_cuttable(
        "paraboloid dome 100 mm",
        &corpus::paraboloid_dome(50.0, 20.0, 16),
        2000,
        JointStyle::Bridge,
    );
    designed_pattern_is_cuttable(
        "sphere cap r 100 mm",
        &corpus::sphere_cap(100.0, 1.0, 16),
        2000,
        JointStyle::Bridge,
    );
    // A stent-sized cap 3 mm across: micrometre bridges, a fine laser's kerf.
    let fab = designed_pattern_is_cuttable(
        "sphere cap 3 mm",
        &corpus::sphere_cap(2.0, 0.8, 12),
        500,
        JointStyle::Bridge,
    );
    assert!(fab["kerf_mm"]["value_mm"].as_f64().unwrap() < 0.01, "{fab}");
}

/// The corpus as design tools export it: every surface's CAD-like triangulation designs at 500
/// triangles with default parameters (its own load), and its bridge pattern cuts cleanly. (The
/// corpus bench runs the rest: both triangulations, more sizes and the deployment check.)
#[test]
fn every_corpus_surface_cuts_cleanly_with_default_parameters() {
    for s in corpus::surfaces() {
        let params = DesignParams {
            triangles_target: 500,
            deployment: s.deployment,
            ..DesignParams::default()
        };
        let bytes = s.obj_bytes(corpus::Triangulation::CadLike);
        designed_obj_is_cuttable(s.name, &bytes, params, JointStyle::Bridge);
    }
}

#[test]
fn default_ring_patterns_of_domes_cut_cleanly() {
    for (what, mesh) in [
        ("sphere cap r 100 mm", corpus::sphere_cap(100.0, 1.0, 12)),
        ("sphere cap 3 mm", corpus::sphere_cap(2.0, 0.8, 12)),
    ] {
        let fab = designed_pattern_is_cuttable(what, &mesh, 500, JointStyle::Ring);
        assert_eq!(fab["hole_diameter_mm"]["chosen"], true, "{fab}");
    }
}

/// A graded-looking corner case: a regular linkage nearly closed (55 degrees of 60), where
/// the three hinges at every opening's centre crowd together.
fn nearly_closed(side_mm: f64) -> solver::linkage::Linkage {
    regular_kagome(3, side_mm, 55f64.to_radians(), sphere_lift(40.0 * side_mm))
}

fn bridge(hinge_width_mm: Option<f64>, kerf_mm: Option<f64>) -> FabricationParams {
    FabricationParams {
        joint: JointStyle::Bridge,
        hinge_width_mm,
        kerf_mm,
        ..Default::default()
    }
}

#[test]
fn a_given_hinge_width_that_cannot_fit_names_the_triangle_and_the_largest_that_fits() {
    let l = nearly_closed(2.0);
    let Err(ExportError::HingeTooWide { largest_mm, at, .. }) =
        cut_pattern(&l, &bridge(Some(5.0), Some(0.05)))
    else {
        panic!("a 5 mm bridge fits 2 mm triangles")
    };
    assert!(largest_mm > 0.0 && largest_mm < 5.0);
    let centroid = l.triangles[at.triangle]
        .iter()
        .fold(glam::DVec3::ZERO, |s, &v| s + l.vertices_deployed[v])
        / 3.0;
    assert!((glam::DVec3::from_array(at.position_mm) - centroid).length() < 1e-9);
    // The largest width named fits, and its pattern cuts cleanly.
    let fits = bridge(Some(largest_mm * (1.0 - 1e-9)), Some(0.05));
    let pattern = cut_pattern(&l, &fits).unwrap();
    assert_laser_cuttable(
        &pattern_svg_bytes(&l, &fits).unwrap(),
        pattern.settings.cut_spacing_min_mm,
        "largest hinge width",
    );
    // So does the chosen width, which keeps its bridges centred where the openings allow.
    let chosen = cut_pattern(&l, &bridge(None, Some(0.05))).unwrap();
    assert!(chosen.settings.hinge_width_mm.chosen);
    assert!(chosen.settings.hinge_width_mm.value_mm <= largest_mm);
}

#[test]
fn a_given_kerf_that_cannot_fit_names_the_triangle_and_the_largest_that_fits() {
    let l = nearly_closed(2.0);
    let Err(ExportError::KerfTooWide { largest_mm, at, .. }) =
        cut_pattern(&l, &bridge(None, Some(1.0)))
    else {
        panic!("a 1 mm kerf fits nearly closed 2 mm triangles")
    };
    assert!(at.triangle < l.triangles.len());
    assert!(largest_mm > 0.0 && largest_mm < 1.0);
    let fits = bridge(None, Some(largest_mm * (1.0 - 1e-9)));
    let p = cut_pattern(&l, &fits)
        .unwrap_or_else(|e| panic!("the largest kerf named does not fit: {e}"));
    assert_laser_cuttable(
        &pattern_svg_bytes(&l, &fits).unwrap(),
        p.settings.cut_spacing_min_mm,
        "largest kerf",
    );
    // A hinge narrower than three kerfs would leave corner webs thinner than kerf plus margin.
    assert!(matches!(
        cut_pattern(&l, &bridge(Some(0.1), Some(0.05))),
        Err(ExportError::HingeNarrowerThanKerfs { .. })
    ));
}

#[test]
fn micrometre_patterns_keep_their_arcs_in_the_svg() {
    // Triangles of 0.1 mm (a stent's struts): the kerf and bridges are micrometres.
    let l = nearly_closed(0.1);
    let fab = bridge(None, None);
    let pattern = cut_pattern(&l, &fab).unwrap();
    let kerf = pattern.settings.kerf_mm.value_mm;
    assert!(kerf < 0.01 && pattern.settings.kerf_mm.chosen);
    let svg_bytes = pattern_svg_bytes(&l, &fab).unwrap();
    assert_laser_cuttable(
        &svg_bytes,
        pattern.settings.cut_spacing_min_mm,
        "0.1 mm triangles",
    );
    // Free-corner arcs have radius half the kerf in the file, to a nanometre.
    let svg = parse_svg(&svg_bytes);
    let radii: Vec<f64> = svg
        .cut
        .iter()
        .flatten()
        .filter_map(|s| s.arc.map(|a| a.1))
        .collect();
    assert!(
        radii.iter().any(|r| (r - 0.5 * kerf).abs() < 2e-6),
        "{radii:?}"
    );
    for l in [
        nearly_closed(2.0),
        regular_kagome(3, 2.0, 0.5, sphere_lift(80.0)),
    ] {
        for joint in [JointStyle::Bridge, JointStyle::Ring] {
            let fab = FabricationParams {
                joint,
                ..Default::default()
            };
            let p = cut_pattern(&l, &fab).unwrap();
            assert_laser_cuttable(
                &pattern_svg_bytes(&l, &fab).unwrap(),
                p.settings.cut_spacing_min_mm,
                "regular linkage",
            );
        }
    }
}
