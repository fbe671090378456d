//! `pattern.svg`: the cut pattern at 1:1 in millimetres, one group per laser operation.
//!
//! Written by hand: the format needed is a handful of fixed elements, and writing it
//! directly keeps the output byte-identical and free of a dependency.

use super::format_mm;
use super::pattern::{ClosedPath, PathVertex, Pattern, Segment};
use crate::params::OperationColours;
use std::fmt::Write;

/// Stroke width of every cut and score path: a hairline, which laser drivers read as "vector cut".
pub const HAIRLINE_MM: f64 = 0.01;

/// Colour of the seam lines of a tube pattern: a guide colour no operation is mapped to.
pub const SEAM_COLOUR: &str = "#00a0a0";

/// The SVG text of an already computed pattern. SVG's y axis points down, so y is flipped
/// (never mirrored: the pattern reads as in the rest state).
pub fn svg_of_pattern(pattern: &Pattern, colours: &OperationColours) -> String {
    let (w, h) = (format_mm(pattern.width_mm), format_mm(pattern.height_mm));
    let mut out = String::new();
    let flip = |p: glam::DVec2| (format_mm(p.x), format_mm(pattern.height_mm - p.y));
    // Writing to a String cannot fail, so the fmt::Results below are discarded deliberately.
    let _ = writeln!(out, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}mm" height="{h}mm" viewBox="0 0 {w} {h}">"#
    );
    let stroke = |id: &str, colour: &str| {
        format!(
            r#"<g id="{id}" fill="none" stroke="{colour}" stroke-width="{HAIRLINE_MM}" stroke-linejoin="round">"#
        )
    };
    // A closed path's last segment ends where it began: a straight one is the `Z` itself.
    let write_path = |out: &mut String,
                      first: Option<&PathVertex>,
                      segments: &mut dyn Iterator<Item = Segment>,
                      n: usize,
                      closed: bool| {
        {
            let mut d = String::new();
            let Some(first) = first else {
                return;
            };
            let (x, y) = flip(first.point);
            let _ = write!(d, "M {x} {y}");
            for (i, seg) in segments.enumerate() {
                let closing = closed && i + 1 == n;
                match seg.arc_centre_radius() {
                    Some((_, r)) => {
                        let (x, y) = flip(seg.end);
                        let large = u8::from(seg.sweep().abs() > std::f64::consts::PI);
                        // Flipping y reverses the turning sense: a counter-clockwise arc
                        // (positive bulge) runs towards decreasing SVG angles, sweep-flag 0.
                        let sweep = u8::from(seg.bulge < 0.0);
                        let r = format_mm(r);
                        let _ = write!(d, " A {r} {r} 0 {large} {sweep} {x} {y}");
                    }
                    None if !closing => {
                        let (x, y) = flip(seg.end);
                        let _ = write!(d, " L {x} {y}");
                    }
                    None => {}
                }
            }
            let end = if closed { " Z" } else { "" };
            let _ = writeln!(out, r#"<path d="{d}{end}"/>"#);
        }
    };
    let write_paths = |out: &mut String, paths: &[ClosedPath]| {
        for path in paths {
            let n = path.vertices.len();
            write_path(out, path.vertices.first(), &mut path.segments(), n, true);
        }
    };
    let _ = writeln!(out, "{}", stroke("cut", &colours.cut));
    write_paths(&mut out, &pattern.cut);
    for rim in &pattern.rims {
        let n = rim.vertices.len();
        write_path(
            &mut out,
            rim.vertices.first(),
            &mut rim.segments(),
            n,
            false,
        );
    }
    for hole in &pattern.holes {
        let (x, y) = flip(hole.centre);
        let _ = writeln!(
            out,
            r#"<circle cx="{x}" cy="{y}" r="{}"/>"#,
            format_mm(hole.radius_mm)
        );
    }
    let _ = writeln!(out, "</g>");
    let _ = writeln!(out, "{}", stroke("score", &colours.score));
    write_paths(&mut out, &pattern.score);
    let _ = writeln!(out, "</g>");
    let _ = writeln!(
        out,
        r#"<g id="engrave" fill="{}" stroke="none" font-family="sans-serif" text-anchor="middle" dominant-baseline="central">"#,
        colours.engrave
    );
    for label in &pattern.engrave {
        let (x, y) = flip(label.centre);
        // Labels are decimal numbers, so they need no XML escaping.
        let _ = writeln!(
            out,
            r#"<text x="{x}" y="{y}" font-size="{}">{}</text>"#,
            format_mm(label.height_mm),
            label.text
        );
    }
    let _ = writeln!(out, "</g>");
    if let Some(seam) = &pattern.seam {
        // A guide, not an operation: where the rotary laser's x wraps round the tube.
        let _ = writeln!(
            out,
            r#"<g id="seam" fill="none" stroke="{SEAM_COLOUR}" stroke-width="{HAIRLINE_MM}" stroke-dasharray="{dash} {dash}">"#,
            dash = format_mm(0.02 * seam.circumference_mm)
        );
        for x in [seam.x_mm, seam.x_mm + seam.circumference_mm] {
            let (x1, y1) = flip(glam::DVec2::new(x, seam.y_min_mm));
            let (x2, y2) = flip(glam::DVec2::new(x, seam.y_max_mm));
            let _ = writeln!(out, r#"<line x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}"/>"#);
        }
        let _ = writeln!(out, "</g>");
    }
    let _ = writeln!(out, "</svg>");
    out
}
