//! `pattern.svg` read back independently of the writer: paths (M, L, A, Z) in y-up sheet millimetres, holes and labels.

use glam::DVec2;
use std::f64::consts::TAU;

/// One segment of a parsed SVG path in y-up sheet coordinates; arcs carry centre and radius.
#[derive(Clone, Copy, Debug)]
pub struct Seg {
    pub a: DVec2,
    pub b: DVec2,
    pub arc: Option<(DVec2, f64, bool)>, // centre, radius, counter-clockwise
}

impl Seg {
    /// Points along the segment (start included, end excluded), arcs at `per_turn` points per
    /// full turn, at least 4 per arc.
    pub fn points(&self, per_turn: usize) -> Vec<DVec2> {
        match self.arc {
            None => vec![self.a],
            Some((c, r, ccw)) => {
                let (t0, mut t1) = ((self.a - c).to_angle(), (self.b - c).to_angle());
                if ccw && t1 < t0 {
                    t1 += TAU;
                }
                if !ccw && t1 > t0 {
                    t1 -= TAU;
                }
                let n = (((t1 - t0).abs() / TAU) * per_turn as f64).ceil().max(4.0) as usize;
                (0..n)
                    .map(|i| c + r * DVec2::from_angle(t0 + (t1 - t0) * i as f64 / n as f64))
                    .collect()
            }
        }
    }

    pub fn sample(&self) -> Vec<DVec2> {
        match self.arc {
            None => (0..8)
                .map(|i| self.a.lerp(self.b, i as f64 / 8.0))
                .collect(),
            Some((c, r, ccw)) => {
                let (t0, mut t1) = ((self.a - c).to_angle(), (self.b - c).to_angle());
                if ccw && t1 < t0 {
                    t1 += TAU;
                }
                if !ccw && t1 > t0 {
                    t1 -= TAU;
                }
                (0..16)
                    .map(|i| c + r * DVec2::from_angle(t0 + (t1 - t0) * i as f64 / 16.0))
                    .collect()
            }
        }
    }
}

pub struct Svg {
    pub width: f64,
    pub height: f64,
    pub cut: Vec<Vec<Seg>>,
    /// A tube pattern's rim cuts, which close round the tube, not on the sheet.
    pub open: Vec<Vec<Seg>>,
    pub holes: Vec<(DVec2, f64)>,
    pub score_group: bool,
    pub labels: Vec<(String, DVec2)>,
}

fn mm(s: &str) -> f64 {
    s.trim_end_matches("mm").parse().unwrap()
}

/// Parses the path syntax the writer emits (M, L, A, Z), independently of the library, and
/// converts to y-up coordinates; with whether it was closed by Z.
fn parse_path(d: &str, height: f64) -> (Vec<Seg>, bool) {
    let tokens: Vec<&str> = d.split_whitespace().collect();
    let mut i = 0;
    let num = |i: &mut usize| -> f64 {
        *i += 1;
        tokens[*i - 1].parse().unwrap()
    };
    let up = |x: f64, y: f64| DVec2::new(x, height - y);
    let mut segs = Vec::new();
    let (mut start, mut at) = (DVec2::ZERO, DVec2::ZERO);
    let mut closed = false;
    while i < tokens.len() {
        let cmd = tokens[i];
        i += 1;
        match cmd {
            "M" => {
                let (x, y) = (num(&mut i), num(&mut i));
                start = up(x, y);
                at = start;
            }
            "L" => {
                let (x, y) = (num(&mut i), num(&mut i));
                let b = up(x, y);
                segs.push(Seg {
                    a: at,
                    b,
                    arc: None,
                });
                at = b;
            }
            "A" => {
                let (r, _, _, large, sweep, x, y) = (
                    num(&mut i),
                    num(&mut i),
                    num(&mut i),
                    num(&mut i),
                    num(&mut i),
                    num(&mut i),
                    num(&mut i),
                );
                let b = up(x, y);
                // SVG's sweep-flag 1 turns towards increasing angles in its y-down frame,
                // which is clockwise once y points up.
                let ccw = sweep == 0.0;
                let half = 0.5 * (b - at).length();
                let mid = 0.5 * (at + b);
                let left = (b - at).normalize().perp();
                let h = (r * r - half * half).max(0.0).sqrt();
                let centre = if ccw != (large == 1.0) {
                    mid + left * h
                } else {
                    mid - left * h
                };
                segs.push(Seg {
                    a: at,
                    b,
                    arc: Some((centre, r, ccw)),
                });
                at = b;
            }
            "Z" => {
                if (at - start).length() > 1e-9 {
                    segs.push(Seg {
                        a: at,
                        b: start,
                        arc: None,
                    });
                }
                closed = true;
                at = start;
            }
            other => panic!("unexpected path command {other}"),
        }
    }
    assert!(!closed || (at - start).length() < 1e-9);
    (segs, closed)
}

pub fn parse_svg(bytes: &[u8]) -> Svg {
    let text = std::str::from_utf8(bytes).unwrap();
    let doc = roxmltree::Document::parse(text).unwrap();
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let (width, height) = (
        mm(root.attribute("width").unwrap()),
        mm(root.attribute("height").unwrap()),
    );
    assert!(
        root.attribute("width").unwrap().ends_with("mm")
            && root.attribute("height").unwrap().ends_with("mm")
    );
    let view: Vec<f64> = root
        .attribute("viewBox")
        .unwrap()
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(view, vec![0.0, 0.0, width, height]);
    let group = |id: &str| {
        root.children()
            .find(|n| n.attribute("id") == Some(id))
            .unwrap_or_else(|| panic!("no group {id}"))
    };
    let (cut_g, score_g, engrave_g) = (group("cut"), group("score"), group("engrave"));
    for (g, colour) in [(cut_g, "#ff0000"), (score_g, "#0000ff")] {
        assert_eq!(g.attribute("fill"), Some("none"));
        assert_eq!(g.attribute("stroke"), Some(colour));
        assert!(g.attribute("stroke-width").unwrap().parse::<f64>().unwrap() <= 0.01);
    }
    assert_eq!(engrave_g.attribute("fill"), Some("#000000"));
    let (cut, open): (Vec<_>, Vec<_>) = cut_g
        .children()
        .filter(|n| n.has_tag_name("path"))
        .map(|n| parse_path(n.attribute("d").unwrap(), height))
        .partition(|(_, closed)| *closed);
    let cut = cut.into_iter().map(|(segs, _)| segs).collect();
    let open = open.into_iter().map(|(segs, _)| segs).collect();
    let holes = cut_g
        .children()
        .filter(|n| n.has_tag_name("circle"))
        .map(|n| {
            let f = |a: &str| n.attribute(a).unwrap().parse::<f64>().unwrap();
            (DVec2::new(f("cx"), height - f("cy")), f("r"))
        })
        .collect();
    let labels = engrave_g
        .children()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| {
            let f = |a: &str| n.attribute(a).unwrap().parse::<f64>().unwrap();
            (
                n.text().unwrap().to_string(),
                DVec2::new(f("x"), height - f("y")),
            )
        })
        .collect();
    Svg {
        width,
        height,
        cut,
        open,
        holes,
        score_group: true,
        labels,
    }
}
