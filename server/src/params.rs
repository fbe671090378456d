//! The one conversion from wire parameters (`api::DesignParams`) to solver parameters.

use solver::params as sp;

/// A parameter the wire form cannot express for the solver (or that the solver rejects).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("parameter `{field}` {reason}")]
pub struct ParamError {
    pub field: String,
    pub reason: String,
}

impl From<sp::ParamError> for ParamError {
    fn from(e: sp::ParamError) -> Self {
        ParamError {
            field: e.field.to_string(),
            reason: e.reason,
        }
    }
}

fn count(value: u64, field: &str) -> Result<usize, ParamError> {
    usize::try_from(value).map_err(|_| ParamError {
        field: field.into(),
        reason: format!("is too large: {value}"),
    })
}

/// Solver parameters: the defaults with every field the wire form sets, then validated.
/// `faces_max` is the server's mesh limit, not a client setting.
pub fn solver_params(
    wire: &api::DesignParams,
    faces_max: usize,
) -> Result<sp::DesignParams, ParamError> {
    let mut p = sp::DesignParams {
        faces_max,
        ..sp::DesignParams::default()
    };
    if let Some(d) = wire.deployment {
        p.deployment = match d {
            api::Deployment::Inflation => sp::Deployment::Inflation,
            api::Deployment::Gravity => sp::Deployment::Gravity,
        };
    }
    if let Some(o) = wire.orientation {
        p.orientation = match o {
            api::Orientation::Auto => sp::OrientationChoice::Auto,
            api::Orientation::AsGiven => sp::OrientationChoice::AsGiven,
            api::Orientation::Flipped => sp::OrientationChoice::Flipped,
        };
    }
    if let Some(n) = wire.triangles_target {
        p.triangles_target = count(n, "triangles_target")?;
    }
    if let Some(v) = wire.lattice_rotation_deg {
        p.lattice_rotation_deg = v;
    }
    if let Some(u) = wire.input_units {
        p.input_units = match u {
            api::InputUnits::Millimetres => sp::InputUnits::Millimetres,
            api::InputUnits::Centimetres => sp::InputUnits::Centimetres,
            api::InputUnits::Metres => sp::InputUnits::Metres,
            api::InputUnits::Inches => sp::InputUnits::Inches,
        };
    }
    if let Some(v) = wire.scale {
        p.scale = v;
    }
    if let Some(v) = wire.scale_ratio_max {
        p.scale_ratio_max = v;
    }
    if let Some(e) = wire.tube_ends {
        p.tube_ends = match e {
            api::TubeEnds::KeepLength => solver::input::tube::TubeEnds::KeepLength,
            api::TubeEnds::Straight => solver::input::tube::TubeEnds::Straight,
        };
    }
    if let Some(v) = wire.remesh {
        p.remesh = v;
    }
    match &wire.cones {
        None => {}
        Some(api::Cones::Automatic(api::AutomaticCones::Auto)) => p.cones_auto = true,
        Some(api::Cones::Listed(cones)) => {
            p.cones = cones
                .iter()
                .enumerate()
                .map(|(i, c)| match c.position_mm[..] {
                    [x, y, z] => Ok(sp::ConeSpec {
                        position_mm: [x, y, z],
                        angle_deg: c.angle_deg,
                    }),
                    _ => Err(ParamError {
                        field: "cones".into(),
                        reason: format!(
                            "[{i}].position_mm must be three numbers, got {}",
                            c.position_mm.len()
                        ),
                    }),
                })
                .collect::<Result<_, _>>()?;
        }
    }
    if let Some(r) = &wire.repair {
        if let Some(v) = r.enabled {
            p.repair.enabled = v;
        }
        if let Some(v) = r.epsilon {
            p.repair.epsilon = v;
        }
        if let Some(v) = r.iterations_max {
            p.repair.iterations_max = count(v, "repair.iterations_max")?;
        }
    }
    if let Some(v) = wire.pre_open {
        p.pre_open = v;
    }
    if let Some(s) = &wire.solver {
        if let Some(v) = s.iterations_max_3d {
            p.solver.iterations_max_3d = count(v, "solver.iterations_max_3d")?;
        }
        if let Some(v) = s.iterations_max_2d {
            p.solver.iterations_max_2d = count(v, "solver.iterations_max_2d")?;
        }
        if let Some(v) = s.iterations_max_simulation {
            p.solver.iterations_max_simulation = count(v, "solver.iterations_max_simulation")?;
        }
        if let Some(v) = s.refine_rounds_max {
            p.solver.refine_rounds_max = count(v, "solver.refine_rounds_max")?;
        }
        if let Some(v) = s.tolerance {
            p.solver.tolerance = v;
        }
        if let Some(v) = s.weight_expand {
            p.solver.weight_expand = v;
        }
        if let Some(v) = s.weight_equilateral {
            p.solver.weight_equilateral = v;
        }
        if let Some(v) = s.weight_surface {
            p.solver.weight_surface = v;
        }
    }
    if let Some(f) = &wire.fabrication {
        if let Some(j) = f.joint {
            p.fabrication.joint = match j {
                api::JointStyle::Bridge => sp::JointStyle::Bridge,
                api::JointStyle::Ring => sp::JointStyle::Ring,
            };
        }
        if let Some(v) = f.hinge_width_mm {
            p.fabrication.hinge_width_mm = Some(v);
        }
        if let Some(v) = f.kerf_mm {
            p.fabrication.kerf_mm = Some(v);
        }
        if let Some(v) = f.hole_diameter_mm {
            p.fabrication.hole_diameter_mm = Some(v);
        }
        if let Some(v) = f.sheet_size_mm {
            p.fabrication.sheet_size_mm = v;
        }
        if let Some(c) = &f.colours {
            if let Some(v) = &c.cut {
                p.fabrication.colours.cut = v.clone();
            }
            if let Some(v) = &c.score {
                p.fabrication.colours.score = v.clone();
            }
            if let Some(v) = &c.engrave {
                p.fabrication.colours.engrave = v.clone();
            }
        }
        if let Some(v) = f.engrave_labels {
            p.fabrication.engrave_labels = v;
        }
    }
    p.validate()?;
    Ok(p)
}

/// Parses a JSON parameter document strictly: unknown fields and wrong types name the field; a
/// document that is not JSON, or not a JSON object, is blamed on `params` as a whole.
pub fn parse_wire_params(json: &[u8]) -> Result<api::DesignParams, ParamError> {
    let whole = |reason: String| ParamError {
        field: "params".into(),
        reason,
    };
    // serde would read a JSON array as the struct's fields in order, and blame "[0]".
    if json.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
        return Err(whole(
            match serde_json::from_slice::<serde_json::Value>(json) {
                Ok(value) => format!("is not a JSON object (it is {})", json_kind(&value)),
                Err(e) => format!("is not valid JSON: {e}"),
            },
        ));
    }
    let mut de = serde_json::Deserializer::from_slice(json);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let message = inner.to_string();
        if inner.is_syntax() || inner.is_eof() {
            return whole(format!("is not valid JSON: {message}"));
        }
        // serde names an unknown field in its message; serde_path_to_error may or may not
        // have put it at the end of the path already.
        let field = match (
            message
                .strip_prefix("unknown field `")
                .and_then(|m| m.split('`').next()),
            path.as_str(),
        ) {
            (Some(name), ".") => name.to_string(),
            (Some(name), prefix) if prefix == name || prefix.ends_with(&format!(".{name}")) => {
                prefix.to_string()
            }
            (Some(name), prefix) => format!("{prefix}.{name}"),
            (None, "." | "?") => "params".to_string(),
            (None, prefix) => prefix.to_string(),
        };
        ParamError {
            field,
            reason: message,
        }
    })
}

/// What a JSON value is, for messages: "an array", "a string", ...
fn json_kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_wire_params_give_solver_defaults() {
        let p = solver_params(
            &api::DesignParams::default(),
            sp::DesignParams::default().faces_max,
        )
        .unwrap();
        assert_eq!(p, sp::DesignParams::default());
    }

    #[test]
    fn every_set_field_reaches_the_solver() {
        let wire = parse_wire_params(br##"{"deployment":"gravity","triangles_target":300,"pre_open":0.25,
            "repair":{"enabled":false},"solver":{"tolerance":0.001},
            "fabrication":{"joint":"ring","sheet_size_mm":[300,200],"colours":{"cut":"#00ff00"}}}"##)
        .unwrap();
        let p = solver_params(&wire, 10).unwrap();
        assert_eq!(p.deployment, sp::Deployment::Gravity);
        assert_eq!(p.triangles_target, 300);
        assert_eq!(p.pre_open, 0.25);
        assert!(!p.repair.enabled);
        assert_eq!(p.solver.tolerance, 0.001);
        assert_eq!(p.fabrication.joint, sp::JointStyle::Ring);
        assert_eq!(p.fabrication.sheet_size_mm, [300.0, 200.0]);
        assert_eq!(p.fabrication.colours.cut, "#00ff00");
        assert_eq!(p.faces_max, 10);
    }

    #[test]
    fn unknown_and_out_of_range_fields_are_named() {
        assert_eq!(
            parse_wire_params(br#"{"triangle_target":3}"#)
                .unwrap_err()
                .field,
            "triangle_target"
        );
        assert_eq!(
            parse_wire_params(br#"{"repair":{"epsilonn":3}}"#)
                .unwrap_err()
                .field,
            "repair.epsilonn"
        );
        assert_eq!(
            parse_wire_params(br#"{"pre_open":"half"}"#)
                .unwrap_err()
                .field,
            "pre_open"
        );
        let wire = parse_wire_params(br#"{"scale":1e308}"#).unwrap();
        assert_eq!(solver_params(&wire, 10).unwrap_err().field, "scale");
        let wire = parse_wire_params(br#"{"scale_ratio_max":2.5}"#).unwrap();
        assert_eq!(
            solver_params(&wire, 10).unwrap_err().field,
            "scale_ratio_max"
        );
    }

    #[test]
    fn documents_that_are_not_json_objects_blame_params() {
        for (doc, says) in [
            (&br#"{"triangles_target": 3"#[..], "is not valid JSON"),
            (b"{nope}", "is not valid JSON"),
            (b"not json", "is not valid JSON"),
            (b"[1, 2]", "is not a JSON object (it is an array)"),
            (b"  \"dome\"", "is not a JSON object (it is a string)"),
            (b"42", "is not a JSON object (it is a number)"),
        ] {
            let e = parse_wire_params(doc).unwrap_err();
            assert_eq!(e.field, "params", "{e}");
            assert!(e.reason.starts_with(says), "{e}");
            assert_eq!(e.to_string(), format!("parameter `params` {}", e.reason));
        }
        // A type error inside a valid object still names its field.
        assert_eq!(
            parse_wire_params(br#"{"solver": {"tolerance": []}}"#)
                .unwrap_err()
                .field,
            "solver.tolerance"
        );
    }
}
