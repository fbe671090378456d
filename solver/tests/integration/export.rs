//! Fabrication artifacts parsed back and compared with the linkage geometry they came from.

use crate::common::gltf_validator;
use crate::common::svg::{Seg, parse_svg};

use crate::common::pattern::{fabrication_summary, pattern_dxf_bytes, pattern_svg_bytes};
use glam::{DVec2, DVec3};
use solver::export::{ExportError, GapKind, cut_pattern, deployed_glb_bytes};
use solver::fixtures::{regular_kagome, sphere_lift};
use solver::linkage::{Linkage, LinkageError};
use solver::params::{FabricationParams, JointStyle};
use std::f64::consts::{FRAC_PI_3, PI, TAU};

const SIDE_MM: f64 = 20.0;
const TOL_MM: f64 = 2e-3;

fn partly_open() -> Linkage {
    regular_kagome(3, SIDE_MM, 30f64.to_radians(), sphere_lift(400.0))
}

/// Given sizes, so the geometry can be compared with them (`laser.rs` tests the chosen ones).
fn fab(joint: JointStyle) -> FabricationParams {
    FabricationParams {
        joint,
        hinge_width_mm: Some(1.0),
        kerf_mm: Some(0.1),
        hole_diameter_mm: Some(1.5),
        ..Default::default()
    }
}

/// No segment appears twice (in either direction) anywhere on the cut layer.
fn assert_no_duplicate_segments(paths: &[Vec<Seg>]) {
    let key = |p: DVec2| ((p.x * 1e3).round() as i64, (p.y * 1e3).round() as i64);
    let mut seen = std::collections::BTreeSet::new();
    for seg in paths.iter().flatten() {
        let (a, b) = (key(seg.a), key(seg.b));
        assert_ne!(a, b, "zero-length segment at {:?}", seg.a);
        let k = if a < b { (a, b) } else { (b, a) };
        assert!(
            seen.insert(k),
            "duplicate segment {:?} - {:?}",
            seg.a,
            seg.b
        );
    }
}

/// No two cut paths cross or touch, and no path crosses itself (arcs as fine polylines).
fn assert_paths_simple_and_disjoint(paths: &[Vec<Seg>]) {
    let polylines: Vec<Vec<DVec2>> = paths
        .iter()
        .map(|p| p.iter().flat_map(|s| s.sample()).collect())
        .collect();
    let cross = |a: DVec2, b: DVec2, c: DVec2, d: DVec2| {
        let o = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
        o(a, b, c) * o(a, b, d) < 0.0 && o(c, d, a) * o(c, d, b) < 0.0
    };
    let edges: Vec<(usize, usize, DVec2, DVec2)> = polylines
        .iter()
        .enumerate()
        .flat_map(|(i, pl)| (0..pl.len()).map(move |j| (i, j, pl[j], pl[(j + 1) % pl.len()])))
        .collect();
    for (x, &(pi, pj, a, b)) in edges.iter().enumerate() {
        let (lo, hi) = (a.min(b), a.max(b));
        for &(qi, qj, c, d) in &edges[x + 1..] {
            if c.max(d).cmplt(lo).any() || c.min(d).cmpgt(hi).any() {
                continue;
            }
            let n = polylines[pi].len();
            let adjacent = pi == qi && (pj + 1 == qj || (qj + 1) % n == pj);
            if !adjacent {
                assert!(!cross(a, b, c, d), "paths {pi} and {qi} cross near {a}");
            }
        }
    }
}

fn point_in_polygon(p: DVec2, poly: &[DVec2]) -> bool {
    let mut inside = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    inside
}

fn distance_to_segment(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
    (p - a - t * (b - a)).length()
}

fn hinge_count(l: &Linkage) -> Vec<usize> {
    let mut count = vec![0; l.n_vertices()];
    for tri in &l.triangles {
        for &v in tri {
            count[v] += 1;
        }
    }
    count
}

#[test]
fn ring_svg_paths_are_the_rest_triangles_offset_by_the_kerf() {
    let l = partly_open();
    let fab = fab(JointStyle::Ring);
    let pattern = cut_pattern(&l, &fab).unwrap();
    let svg = parse_svg(&pattern_svg_bytes(&l, &fab).unwrap());
    assert!(svg.score_group);
    assert!(
        (svg.width - pattern.width_mm).abs() < 1e-3
            && (svg.height - pattern.height_mm).abs() < 1e-3
    );
    assert!(svg.width <= fab.sheet_size_mm[0] && svg.height <= fab.sheet_size_mm[1]);
    assert_eq!(svg.cut.len(), l.triangles.len());
    let k = 0.5 * fab.kerf_mm.unwrap();
    // Every part is its rest triangle moved as a whole (a translation, no rotation).
    let centre = l
        .triangles
        .iter()
        .map(|t| t.map(|v| l.vertices_rest[v]))
        .fold(DVec2::ZERO, |s, c| s + (c[0] + c[1] + c[2]) / 3.0)
        / l.triangles.len() as f64;
    for (t, shift) in pattern.part_shift_mm.iter().enumerate() {
        let c = l.triangles[t].map(|v| l.vertices_rest[v]);
        let towards = (c[0] + c[1] + c[2]) / 3.0 - centre;
        assert!(
            shift.perp_dot(towards).abs() < 1e-9 * (1.0 + towards.length())
                && shift.dot(towards) >= 0.0,
            "triangle {t} moves radially"
        );
    }
    for (t, (tri, path)) in l.triangles.iter().zip(&svg.cut).enumerate() {
        let on_sheet = |v: usize| l.vertices_rest[v] + pattern.part_shift_mm[t] + pattern.offset_mm;
        // Three straight edges on the edge lines pushed out by k, three corner arcs of radius k.
        let arcs: Vec<_> = path.iter().filter_map(|s| s.arc).collect();
        assert_eq!(arcs.len(), 3);
        for (k_corner, &(centre, r, ccw)) in arcs.iter().enumerate() {
            assert!(ccw);
            assert!((r - k).abs() < 1e-3, "arc radius {r}");
            // Corner k+1 of the triangle comes after edge k.
            assert!(
                (centre - on_sheet(tri[(k_corner + 1) % 3])).length() < TOL_MM,
                "{centre} vs corner"
            );
        }
        for seg in path.iter().filter(|s| s.arc.is_none()) {
            let nearest = (0..3)
                .map(|e| {
                    let (a, b) = (on_sheet(tri[e]), on_sheet(tri[(e + 1) % 3]));
                    (distance_to_segment(seg.a, a, b) - k).abs()
                        + (distance_to_segment(seg.b, a, b) - k).abs()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < TOL_MM);
        }
    }
    assert_no_duplicate_segments(&svg.cut);
    assert_paths_simple_and_disjoint(&svg.cut);
    // One hole per hinge corner, inside its triangle with the material margin.
    let hinges = hinge_count(&l).iter().filter(|&&c| c == 2).count();
    assert_eq!(svg.holes.len(), 2 * hinges);
    for &(_, r) in &svg.holes {
        assert!((r - (0.5 * fab.hole_diameter_mm.unwrap() - k)).abs() < 1e-3);
    }
    let part_corner = |t: usize, e: usize| {
        l.vertices_rest[l.triangles[t][e % 3]] + pattern.part_shift_mm[t] + pattern.offset_mm
    };
    for &(c, _) in &svg.holes {
        let inside = (0..l.triangles.len()).any(|t| {
            (0..3).all(|e| {
                let (a, b) = (part_corner(t, e), part_corner(t, e + 1));
                (b - a).normalize().perp_dot(c - a)
                    >= 0.5 * fab.hole_diameter_mm.unwrap() + fab.hinge_width_mm.unwrap() - TOL_MM
            })
        });
        assert!(inside, "hole at {c} is not inside a triangle with margin");
    }
    // One label per triangle, its number, at its centre.
    assert_eq!(svg.labels.len(), l.triangles.len());
    for (t, (text, at)) in svg.labels.iter().enumerate() {
        assert_eq!(text, &t.to_string());
        let centre = (part_corner(t, 0) + part_corner(t, 1) + part_corner(t, 2)) / 3.0;
        assert!((*at - centre).length() < TOL_MM);
    }
}

#[test]
fn bridge_svg_keeps_a_bridge_at_every_hinge_and_cuts_only_gaps() {
    let l = partly_open();
    let fab = fab(JointStyle::Bridge);
    let pattern = cut_pattern(&l, &fab).unwrap();
    let svg = parse_svg(&pattern_svg_bytes(&l, &fab).unwrap());
    assert_eq!(
        svg.cut.len(),
        l.openings.len() + 1,
        "one path per opening plus the outline"
    );
    assert!(svg.holes.is_empty());
    assert_no_duplicate_segments(&svg.cut);
    assert_paths_simple_and_disjoint(&svg.cut);
    let (k, r) = (
        0.5 * fab.kerf_mm.unwrap(),
        0.5 * fab.hinge_width_mm.unwrap(),
    );
    let on_sheet: Vec<DVec2> = l
        .vertices_rest
        .iter()
        .map(|&p| p + pattern.offset_mm)
        .collect();
    let count = hinge_count(&l);
    let samples: Vec<DVec2> = svg.cut.iter().flatten().flat_map(|s| s.sample()).collect();
    // Bridges: nothing is cut within the kept disc around any hinge.
    for (v, &c) in count.iter().enumerate() {
        if c == 2 {
            let nearest = samples
                .iter()
                .map(|p| (*p - on_sheet[v]).length())
                .fold(f64::INFINITY, f64::min);
            assert!(
                nearest >= r + k - TOL_MM,
                "hinge {v}: cut passes {nearest} mm from it"
            );
        }
    }
    // Kerf: every cut point is at least k outside every triangle, and straight cuts run at k from a triangle edge.
    for tri in &l.triangles {
        let corners = tri.map(|v| on_sheet[v]);
        for p in &samples {
            let inside_by = (0..3)
                .map(|e| {
                    (corners[(e + 1) % 3] - corners[e])
                        .normalize()
                        .perp_dot(*p - corners[e])
                })
                .fold(f64::INFINITY, f64::min);
            let distance = (0..3)
                .map(|e| distance_to_segment(*p, corners[e], corners[(e + 1) % 3]))
                .fold(f64::INFINITY, f64::min);
            assert!(
                inside_by < 0.0 && distance >= k - TOL_MM,
                "cut point {p} is {distance} mm from a triangle"
            );
        }
    }
    for seg in svg.cut.iter().flatten().filter(|s| s.arc.is_none()) {
        let nearest = l
            .triangles
            .iter()
            .flat_map(|tri| (0..3).map(move |e| (tri[e], tri[(e + 1) % 3])))
            .map(|(a, b)| {
                (distance_to_segment(seg.a, on_sheet[a], on_sheet[b]) - k).abs()
                    + (distance_to_segment(seg.b, on_sheet[a], on_sheet[b]) - k).abs()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            nearest < TOL_MM,
            "segment {:?} is not along a triangle edge",
            seg
        );
    }
    // Arcs are hinge discs (radius r + k) or free corners (radius k), centred on rest vertices.
    for &(centre, radius, _) in svg.cut.iter().flatten().filter_map(|s| s.arc.as_ref()) {
        let v = (0..l.n_vertices())
            .min_by(|&a, &b| {
                (on_sheet[a] - centre)
                    .length()
                    .total_cmp(&(on_sheet[b] - centre).length())
            })
            .unwrap();
        assert!((on_sheet[v] - centre).length() < TOL_MM);
        let expected = if count[v] == 2 { r + k } else { k };
        assert!(
            (radius - expected).abs() < 1e-3,
            "arc at vertex {v} has radius {radius}"
        );
    }
    // Every opening's path lies inside its rest opening polygon; the outline encloses every vertex.
    for (path, opening) in svg.cut.iter().zip(&l.openings) {
        let polygon: Vec<DVec2> = opening.iter().map(|&v| on_sheet[v]).collect();
        assert!(path.iter().all(|s| point_in_polygon(s.a, &polygon)));
    }
    let outline: Vec<DVec2> = svg
        .cut
        .last()
        .unwrap()
        .iter()
        .flat_map(|s| s.sample())
        .collect();
    assert!(on_sheet.iter().all(|&p| point_in_polygon(p, &outline)));
    assert_eq!(svg.labels.len(), l.triangles.len());
}

fn triangle_area_and_perimeter(l: &Linkage) -> (f64, f64) {
    l.triangles
        .iter()
        .fold((0.0, 0.0), |(area, perimeter), tri| {
            let [a, b, c] = tri.map(|v| l.vertices_rest[v]);
            (
                area + 0.5 * (b - a).perp_dot(c - a),
                perimeter + (b - a).length() + (c - b).length() + (a - c).length(),
            )
        })
}

#[test]
fn ring_summary_is_the_minkowski_sum_of_triangles_and_kerf() {
    let l = partly_open();
    let fab = fab(JointStyle::Ring);
    let s = fabrication_summary(&l, &fab).unwrap();
    let (area, perimeter) = triangle_area_and_perimeter(&l);
    let (k, n) = (0.5 * fab.kerf_mm.unwrap(), l.triangles.len() as f64);
    let holes = 2.0 * hinge_count(&l).iter().filter(|&&c| c == 2).count() as f64;
    let hole_r = 0.5 * fab.hole_diameter_mm.unwrap() - k;
    assert_eq!(s.sheets, 1);
    assert_eq!(s.parts, l.triangles.len());
    approx::assert_relative_eq!(
        s.cut_length_mm,
        perimeter + n * TAU * k + holes * TAU * hole_r,
        max_relative = 1e-9
    );
    approx::assert_relative_eq!(
        s.material_area_mm2,
        area + perimeter * k + n * PI * k * k - holes * PI * hole_r * hole_r,
        max_relative = 1e-9
    );
}

#[test]
fn bridge_summary_is_bounded_by_the_triangles_and_bridges() {
    let l = partly_open();
    let fab = fab(JointStyle::Bridge);
    let s = fabrication_summary(&l, &fab).unwrap();
    let (area, perimeter) = triangle_area_and_perimeter(&l);
    let hinges = hinge_count(&l).iter().filter(|&&c| c == 2).count() as f64;
    let (k, r) = (
        0.5 * fab.kerf_mm.unwrap(),
        0.5 * fab.hinge_width_mm.unwrap(),
    );
    assert_eq!((s.sheets, s.parts), (1, 1));
    assert!(
        s.material_area_mm2 > area,
        "{} <= {area}",
        s.material_area_mm2
    );
    assert!(s.material_area_mm2 < area + perimeter * k + hinges * PI * (r + k).powi(2));
    // Every triangle edge is cut once, minus the bridge ends.
    assert!(
        s.cut_length_mm < perimeter + hinges * TAU * (r + k) && s.cut_length_mm > 0.5 * perimeter
    );
}

#[test]
fn closed_rest_state_has_no_gap_for_bridges_but_rings_work() {
    let l = regular_kagome(3, SIDE_MM, FRAC_PI_3, sphere_lift(400.0));
    match cut_pattern(&l, &fab(JointStyle::Bridge)) {
        Err(ExportError::GapTooNarrow {
            gap: GapKind::Opening(_),
            ..
        }) => {}
        other => panic!("expected a narrow gap error, got {other:?}"),
    }
    // Nearly closed: the gaps exist but are narrower than the kerf near the hinges; the
    // offset edges meet before the hinge discs and the material there is the bridge.
    let nearly = regular_kagome(3, SIDE_MM, 58f64.to_radians(), sphere_lift(400.0));
    let fab_bridge = FabricationParams {
        kerf_mm: Some(0.2),
        ..fab(JointStyle::Bridge)
    };
    let svg = parse_svg(&pattern_svg_bytes(&nearly, &fab_bridge).unwrap());
    assert_no_duplicate_segments(&svg.cut);
    assert_paths_simple_and_disjoint(&svg.cut);
    let svg = parse_svg(&pattern_svg_bytes(&l, &fab(JointStyle::Ring)).unwrap());
    assert_eq!(svg.cut.len(), l.triangles.len());
    assert_no_duplicate_segments(&svg.cut);
    assert_paths_simple_and_disjoint(&svg.cut);
}

#[test]
fn errors_name_the_problem() {
    let l = partly_open();
    let small = FabricationParams {
        sheet_size_mm: [100.0, 600.0],
        ..fab(JointStyle::Bridge)
    };
    match cut_pattern(&l, &small) {
        Err(e @ ExportError::PatternTooLarge { .. }) => {
            let ExportError::PatternTooLarge {
                width_mm,
                sheet_width_mm,
                ..
            } = e
            else {
                unreachable!()
            };
            assert!(width_mm > sheet_width_mm);
            assert!(e.to_string().contains("100 x 600 mm"), "{e}");
        }
        other => panic!("expected a too-large error, got {other:?}"),
    }
    let tiny = regular_kagome(2, 3.0, 0.5, sphere_lift(100.0));
    match cut_pattern(&tiny, &fab(JointStyle::Ring)) {
        Err(ExportError::TriangleTooSmallForHoles {
            at,
            required_side_mm,
            hole_diameter_mm,
            hole_diameter_largest_mm,
            ..
        }) => {
            assert!(at.side_mm < required_side_mm);
            assert!(at.triangle < tiny.triangles.len());
            assert!(hole_diameter_largest_mm < hole_diameter_mm);
            // The largest hole named fits.
            let fits = FabricationParams {
                hole_diameter_mm: Some(hole_diameter_largest_mm * (1.0 - 1e-9)),
                ..fab(JointStyle::Ring)
            };
            if hole_diameter_largest_mm > 0.1 {
                cut_pattern(&tiny, &fits).unwrap();
            }
        }
        other => panic!("expected a too-small error, got {other:?}"),
    }
    let mut flipped = l.clone();
    flipped.triangles[4].swap(0, 1);
    assert!(matches!(
        cut_pattern(&flipped, &fab(JointStyle::Bridge)),
        Err(ExportError::MalformedLinkage { .. })
    ));
    // An index out of range never reaches the pattern: it is not a linkage.
    let mut openings = l.openings.clone();
    openings[0][2] = 10_000;
    assert_eq!(
        Linkage::new(
            l.deployment,
            l.vertices_deployed.clone(),
            l.vertices_rest.clone(),
            l.triangles.clone(),
            openings,
            l.anchors.clone(),
            l.seams.clone(),
        ),
        Err(LinkageError::VertexOutOfRange {
            what: "opening",
            index: 0,
            vertex: 10_000,
            n: l.n_vertices(),
        })
    );
    let bad_colour = FabricationParams {
        colours: solver::params::OperationColours {
            cut: "\"red".into(),
            ..Default::default()
        },
        ..fab(JointStyle::Ring)
    };
    assert!(matches!(
        pattern_svg_bytes(&l, &bad_colour),
        Err(ExportError::InvalidParameter {
            field: "fabrication.colours.cut",
            ..
        })
    ));
}

#[test]
fn dxf_reads_back_with_layers_units_and_the_svg_geometry() {
    for joint in [JointStyle::Bridge, JointStyle::Ring] {
        let l = partly_open();
        let fab = fab(joint);
        let pattern = cut_pattern(&l, &fab).unwrap();
        let bytes = pattern_dxf_bytes(&l, &fab).unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert!(text.contains("AC1015"), "R2000 file expected");
        let drawing = dxf::Drawing::load(&mut bytes.as_slice()).unwrap();
        assert_eq!(
            drawing.header.default_drawing_units,
            dxf::enums::Units::Millimeters
        );
        let mut layers: Vec<&str> = drawing.layers().map(|la| la.name.as_str()).collect();
        layers.sort();
        for name in ["CUT", "ENGRAVE", "SCORE"] {
            assert!(layers.contains(&name), "layer {name} missing: {layers:?}");
        }
        let svg = parse_svg(&pattern_svg_bytes(&l, &fab).unwrap());
        let mut polylines = Vec::new();
        let (mut circles, mut texts) = (Vec::new(), Vec::new());
        for e in drawing.entities() {
            match &e.specific {
                dxf::entities::EntityType::LwPolyline(p) => {
                    assert_eq!(e.common.layer, "CUT");
                    assert!(p.is_closed());
                    polylines.push(p.vertices.clone());
                }
                dxf::entities::EntityType::Circle(c) => {
                    assert_eq!(e.common.layer, "CUT");
                    circles.push((DVec2::new(c.center.x, c.center.y), c.radius));
                }
                dxf::entities::EntityType::Text(t) => {
                    assert_eq!(e.common.layer, "ENGRAVE");
                    texts.push((
                        t.value.clone(),
                        DVec2::new(t.second_alignment_point.x, t.second_alignment_point.y),
                    ));
                }
                other => panic!("unexpected entity {other:?}"),
            }
        }
        assert_eq!(polylines.len(), svg.cut.len());
        for (poly, path) in polylines.iter().zip(&svg.cut) {
            assert_eq!(poly.len(), path.len());
            for (i, (v, seg)) in poly.iter().zip(path).enumerate() {
                assert!((DVec2::new(v.x, v.y) - seg.a).length() < 1e-3);
                assert_eq!(v.bulge != 0.0, seg.arc.is_some());
                if let Some((centre, radius, ccw)) = seg.arc {
                    // The DXF bulge (tan of a quarter of the signed sweep) gives the same arc.
                    let next = &poly[(i + 1) % poly.len()];
                    let (a, b) = (DVec2::new(v.x, v.y), DVec2::new(next.x, next.y));
                    let sweep = 4.0 * v.bulge.atan();
                    let chord = (b - a).length();
                    let r = chord / (2.0 * (0.5 * sweep).sin().abs());
                    let to_centre =
                        r * (0.5 * sweep).cos() * (b - a).normalize().perp() * sweep.signum();
                    assert_eq!(ccw, v.bulge > 0.0);
                    assert!((r - radius).abs() < 1e-3, "radius {r} vs {radius}");
                    assert!(
                        (0.5 * (a + b) + to_centre - centre).length() < TOL_MM,
                        "arc centres differ"
                    );
                }
            }
        }
        assert_eq!(circles.len(), svg.holes.len());
        for (c, h) in circles.iter().zip(&svg.holes) {
            assert!((c.0 - h.0).length() < 1e-3 && (c.1 - h.1).abs() < 1e-3);
        }
        assert_eq!(texts.len(), svg.labels.len());
        for (t, s) in texts.iter().zip(&svg.labels) {
            assert_eq!(t.0, s.0);
            assert!((t.1 - s.1).length() < 1e-3);
        }
        assert!(pattern.cut.len() == polylines.len());
    }
}

fn glb_inputs() -> (Linkage, solver::mesh::TriMesh, Vec<f64>, Vec<Vec<DVec3>>) {
    let radius = 400.0;
    let l = partly_open();
    let target = solver::corpus::sphere_cap(radius, 0.3, 8);
    let distances: Vec<f64> = l
        .vertices_deployed
        .iter()
        .map(|p| (p.length() - radius).abs())
        .collect();
    // Frames of a fake simulation: the deployed state squashed towards the support plane.
    let frames = (1..5)
        .map(|i| {
            l.vertices_deployed
                .iter()
                .map(|p| DVec3::new(p.x, p.y, p.z * (0.2 * i as f64)))
                .collect()
        })
        .collect();
    (l, target, distances, frames)
}

#[test]
fn glb_reads_back_with_meshes_colours_and_the_deploy_animation() {
    let (l, target, distances, frames) = glb_inputs();
    let bytes = deployed_glb_bytes(&l, &target, &distances, &frames).unwrap();
    assert_eq!(bytes.len() % 4, 0);
    let (doc, buffers, _) = gltf::import_slice(&bytes).unwrap();
    assert_eq!(doc.meshes().count(), 3);
    let linkage_mesh = doc
        .meshes()
        .find(|m| m.name() == Some("linkage_deployed"))
        .unwrap();
    let prim = linkage_mesh.primitives().next().unwrap();
    assert_eq!(
        prim.get(&gltf::Semantic::Positions).unwrap().count(),
        l.n_vertices()
    );
    assert_eq!(
        prim.get(&gltf::Semantic::Colors(0)).unwrap().count(),
        l.n_vertices()
    );
    assert_eq!(
        prim.get(&gltf::Semantic::Normals).unwrap().count(),
        l.n_vertices()
    );
    assert_eq!(prim.indices().unwrap().count(), 3 * l.triangles.len());
    assert_eq!(prim.morph_targets().count(), frames.len() + 1);
    // The scalar fields: the distances as given, and the deviation of the last frame (the
    // deployed state with z scaled by 0.8) from the deployed state, 0.2 |z|.
    let scalar = |name: &str| -> Vec<f32> {
        let accessor = prim
            .get(&gltf::Semantic::Extras(name.into()))
            .unwrap_or_else(|| panic!("no _{name}"));
        gltf::accessor::Iter::<f32>::new(accessor, |b: gltf::Buffer| Some(&buffers[b.index()][..]))
            .unwrap()
            .collect()
    };
    let target_distance = scalar(solver::export::glb::TARGET_DISTANCE_ATTRIBUTE);
    for (got, want) in target_distance.iter().zip(&distances) {
        assert!((*got as f64 - want).abs() < 1e-3, "{got} {want}");
    }
    let deviation = scalar(solver::export::glb::DEVIATION_ATTRIBUTE);
    assert_eq!(deviation.len(), l.n_vertices());
    for (got, p) in deviation.iter().zip(&l.vertices_deployed) {
        assert!((*got as f64 - 0.2 * p.z.abs()).abs() < 1e-3, "{got} {p}");
    }
    assert!(doc.materials().all(|m| m.double_sided()));
    let reader = prim.reader(|b| Some(&buffers[b.index()]));
    for (p, q) in reader.read_positions().unwrap().zip(&l.vertices_deployed) {
        assert!((DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) - *q).length() < 1e-3);
    }
    // Target 0 moves the deployed state onto the flat rest state on the support plane.
    let lowest = l
        .vertices_deployed
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    let (Some(first), _, _) = reader.read_morph_targets().next().unwrap() else {
        panic!("no positions in target 0")
    };
    for (d, q) in first.zip(&l.vertices_deployed) {
        assert!((q.z + d[2] as f64 - lowest).abs() < 1e-3);
    }
    let target_mesh = doc
        .meshes()
        .find(|m| m.name() == Some("target_surface"))
        .unwrap();
    assert_eq!(
        target_mesh
            .primitives()
            .next()
            .unwrap()
            .get(&gltf::Semantic::Positions)
            .unwrap()
            .count(),
        target.n_vertices()
    );
    let animation = doc.animations().next().unwrap();
    assert_eq!(animation.name(), Some("deploy"));
    let channel = animation.channels().next().unwrap();
    assert_eq!(
        channel.target().property(),
        gltf::animation::Property::MorphTargetWeights
    );
    assert_eq!(channel.sampler().input().count(), frames.len() + 2);
    // Deterministic output.
    assert_eq!(
        bytes,
        deployed_glb_bytes(&l, &target, &distances, &frames).unwrap()
    );
    let short = &distances[1..];
    assert!(matches!(
        deployed_glb_bytes(&l, &target, short, &frames),
        Err(ExportError::LengthMismatch {
            what: "distances_mm",
            ..
        })
    ));
}

#[test]
fn glb_passes_the_khronos_validator() {
    let (l, target, distances, frames) = glb_inputs();
    let bytes = deployed_glb_bytes(&l, &target, &distances, &frames).unwrap();
    gltf_validator::assert_valid(&bytes, "deployed.glb");
}

#[test]
fn outputs_are_byte_identical_and_written_for_inspection() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    for (name, joint, angle) in [
        ("bridge", JointStyle::Bridge, 30.0f64),
        ("ring", JointStyle::Ring, 30.0),
        ("ring_closed", JointStyle::Ring, 60.0),
    ] {
        let l = regular_kagome(3, SIDE_MM, angle.to_radians(), sphere_lift(400.0));
        let fab = fab(joint);
        let svg = pattern_svg_bytes(&l, &fab).unwrap();
        let dxf = pattern_dxf_bytes(&l, &fab).unwrap();
        assert_eq!(svg, pattern_svg_bytes(&l, &fab).unwrap());
        assert_eq!(dxf, pattern_dxf_bytes(&l, &fab).unwrap());
        std::fs::write(dir.join(format!("pattern_{name}.svg")), &svg).unwrap();
        std::fs::write(dir.join(format!("pattern_{name}.dxf")), &dxf).unwrap();
    }
}

#[test]
fn long_simulations_are_subsampled_to_the_keyframe_limit() {
    let (l, target, distances, _) = glb_inputs();
    let frames: Vec<Vec<DVec3>> = (0..100)
        .map(|i| {
            l.vertices_deployed
                .iter()
                .map(|p| DVec3::new(p.x, p.y, p.z * i as f64 / 100.0))
                .collect()
        })
        .collect();
    let bytes = deployed_glb_bytes(&l, &target, &distances, &frames).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let mesh = gltf
        .meshes()
        .find(|m| m.name() == Some("linkage_deployed"))
        .unwrap();
    let targets = mesh.primitives().next().unwrap().morph_targets().count();
    assert_eq!(targets, solver::export::glb::KEYFRAMES_MAX - 1);
    let sampler = gltf.animations().next().unwrap().samplers().next().unwrap();
    assert_eq!(sampler.input().count(), solver::export::glb::KEYFRAMES_MAX);
    assert_eq!(
        sampler.output().count(),
        solver::export::glb::KEYFRAMES_MAX * targets
    );
}
