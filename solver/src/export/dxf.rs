//! `pattern.dxf`: the cut pattern as AutoCAD 2000 (AC1015) ASCII DXF in millimetres, layers CUT, SCORE and ENGRAVE (and SEAM for a tube).
//!
//! Written with the `dxf` crate, which emits the full header, tables, blocks and objects
//! sections that CAD and laser software expect of an R2000 file. Closed paths become closed
//! LWPOLYLINEs with bulges for the arcs, a tube's rim cuts open ones, holes CIRCLEs, labels
//! centred TEXT entities and a tube's seam lines LINEs.

use super::ExportError;
use super::pattern::{ClosedPath, PathVertex, Pattern};
use super::svg::SEAM_COLOUR;
use crate::params::FabricationParams;
use ::dxf::entities::{Circle, Entity, EntityType, Line, LwPolyline, Text};
use ::dxf::enums::{AcadVersion, HorizontalTextJustification, Units, VerticalTextJustification};
use ::dxf::tables::Layer;
use ::dxf::{Color, Drawing, LwPolylineVertex, Point};

pub const LAYER_CUT: &str = "CUT";
pub const LAYER_SCORE: &str = "SCORE";
pub const LAYER_ENGRAVE: &str = "ENGRAVE";
/// Tube patterns only: the seam lines where x wraps round the tube, a guide, never cut.
pub const LAYER_SEAM: &str = "SEAM";

/// The nearest of the seven basic AutoCAD colour indices to a `#rrggbb` colour; DXF layers
/// carry an index colour, and laser software maps layers by name or by these basic colours.
fn aci_of_hex(hex: &str) -> u8 {
    let channel = |i: usize| {
        hex.get(i..i + 2)
            .and_then(|s| u8::from_str_radix(s, 16).ok())
            .unwrap_or(0) as i32
    };
    let (r, g, b) = (channel(1), channel(3), channel(5));
    let basic: [(u8, [i32; 3]); 7] = [
        (1, [255, 0, 0]),
        (2, [255, 255, 0]),
        (3, [0, 255, 0]),
        (4, [0, 255, 255]),
        (5, [0, 0, 255]),
        (6, [255, 0, 255]),
        // Index 7 is drawn black on white paper and white on a dark screen.
        (7, [0, 0, 0]),
    ];
    basic
        .iter()
        .min_by_key(|(_, c)| (c[0] - r).pow(2) + (c[1] - g).pow(2) + (c[2] - b).pow(2))
        .map_or(7, |(i, _)| *i)
}

fn polyline_entity(path: &ClosedPath, layer: &str) -> Entity {
    polyline_of(&path.vertices, true, layer)
}

fn polyline_of(vertices: &[PathVertex], closed: bool, layer: &str) -> Entity {
    let mut poly = LwPolyline::default();
    poly.set_is_closed(closed);
    poly.vertices = vertices
        .iter()
        .map(|v| LwPolylineVertex {
            x: v.point.x,
            y: v.point.y,
            bulge: v.bulge,
            ..Default::default()
        })
        .collect();
    let mut entity = Entity::new(EntityType::LwPolyline(poly));
    entity.common.layer = layer.into();
    entity
}

/// The DXF bytes of an already computed pattern.
pub fn dxf_of_pattern(pattern: &Pattern, fab: &FabricationParams) -> Result<Vec<u8>, ExportError> {
    let mut drawing = Drawing::new();
    drawing.header.version = AcadVersion::R2000;
    drawing.header.default_drawing_units = Units::Millimeters;
    // The crate stamps the current time and random GUIDs by default; fixed values keep the
    // file byte-identical for identical input.
    let fixed = chrono::NaiveDate::from_ymd_opt(2000, 1, 1)
        .and_then(|d| d.and_hms_opt(0, 0, 0))
        .unwrap_or_default();
    let local = fixed
        .and_local_timezone(chrono::Local)
        .earliest()
        .unwrap_or_else(|| fixed.and_utc().with_timezone(&chrono::Local));
    drawing.header.creation_date = local;
    drawing.header.update_date = local;
    drawing.header.creation_date_universal = fixed.and_utc();
    drawing.header.update_date_universal = fixed.and_utc();
    drawing.header.fingerprint_guid = uuid::Uuid::nil();
    drawing.header.version_guid = uuid::Uuid::nil();
    drawing.header.minimum_drawing_extents = Point::new(0.0, 0.0, 0.0);
    drawing.header.maximum_drawing_extents = Point::new(pattern.width_mm, pattern.height_mm, 0.0);

    for (name, colour) in [
        (LAYER_CUT, &fab.colours.cut),
        (LAYER_SCORE, &fab.colours.score),
        (LAYER_ENGRAVE, &fab.colours.engrave),
    ] {
        drawing.add_layer(Layer {
            name: name.into(),
            color: Color::from_index(aci_of_hex(colour)),
            ..Default::default()
        });
    }
    for path in &pattern.cut {
        drawing.add_entity(polyline_entity(path, LAYER_CUT));
    }
    for rim in &pattern.rims {
        drawing.add_entity(polyline_of(&rim.vertices, false, LAYER_CUT));
    }
    for hole in &pattern.holes {
        let circle = Circle {
            center: Point::new(hole.centre.x, hole.centre.y, 0.0),
            radius: hole.radius_mm,
            ..Default::default()
        };
        let mut entity = Entity::new(EntityType::Circle(circle));
        entity.common.layer = LAYER_CUT.into();
        drawing.add_entity(entity);
    }
    for path in &pattern.score {
        drawing.add_entity(polyline_entity(path, LAYER_SCORE));
    }
    for label in &pattern.engrave {
        let at = Point::new(label.centre.x, label.centre.y, 0.0);
        let text = Text {
            location: at.clone(),
            second_alignment_point: at,
            text_height: label.height_mm,
            value: label.text.clone(),
            horizontal_text_justification: HorizontalTextJustification::Center,
            vertical_text_justification: VerticalTextJustification::Middle,
            ..Default::default()
        };
        let mut entity = Entity::new(EntityType::Text(text));
        entity.common.layer = LAYER_ENGRAVE.into();
        drawing.add_entity(entity);
    }
    if let Some(seam) = &pattern.seam {
        drawing.add_layer(Layer {
            name: LAYER_SEAM.into(),
            color: Color::from_index(aci_of_hex(SEAM_COLOUR)),
            ..Default::default()
        });
        for x in [seam.x_mm, seam.x_mm + seam.circumference_mm] {
            let line = Line::new(
                Point::new(x, seam.y_min_mm, 0.0),
                Point::new(x, seam.y_max_mm, 0.0),
            );
            let mut entity = Entity::new(EntityType::Line(line));
            entity.common.layer = LAYER_SEAM.into();
            drawing.add_entity(entity);
        }
    }
    let mut bytes = Vec::new();
    drawing.save(&mut bytes).map_err(|e| ExportError::Dxf {
        reason: e.to_string(),
    })?;
    Ok(bytes)
}
