//! The local commands (`auxetic analyze`, `auxetic design`) on bad input: exit status 2 with the
//! reason, never a failure inside the pipeline.

use std::process::Command;

use e2e::dome_obj;

/// Runs `auxetic analyze MESH --json [--params PARAMS]` in a fresh directory and answers the
/// exit status and the `error` line of its output.
fn analyze(mesh: &[u8], params: Option<&str>) -> (Option<i32>, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let mesh_path = dir.path().join("surface.obj");
    std::fs::write(&mesh_path, mesh).unwrap();
    let mut command = Command::new(e2e::auxetic_bin());
    command.arg("analyze").arg(&mesh_path).arg("--json");
    if let Some(params) = params {
        let params_path = dir.path().join("params.json");
        std::fs::write(&params_path, params).unwrap();
        command.arg("--params").arg(&params_path);
    }
    let out = command.output().unwrap();
    let error = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["type"] == "error")
        .unwrap_or(serde_json::Value::Null);
    (out.status.code(), error)
}

#[test]
fn a_scale_outside_the_millimetre_range_is_bad_input() {
    for scale in ["1e308", "1e-300"] {
        let (code, error) = analyze(&dome_obj(), Some(&format!(r#"{{"scale": {scale}}}"#)));
        assert_eq!(code, Some(2), "scale {scale}: {error}");
        assert_eq!(error["code"], "invalid_parameters", "{error}");
        let message = error["message"].as_str().unwrap_or("");
        assert!(
            message.contains("`scale`") && message.contains("mm"),
            "{message}"
        );
    }
}

#[test]
fn an_overflowing_coordinate_is_bad_input_naming_its_vertex() {
    let mut mesh = solver::corpus::paraboloid_dome(50.0, 15.0, 8);
    mesh.positions[4].y = -1e308;
    let obj = solver::input::formats::obj_bytes(&mesh.positions, &mesh.faces);
    let (code, error) = analyze(&obj, None);
    assert_eq!(code, Some(2), "{error}");
    assert_eq!(error["code"], "coordinate_overflow", "{error}");
    assert!(
        error["message"]
            .as_str()
            .is_some_and(|m| m.contains("vertex 4")),
        "{error}"
    );
}

/// Runs `auxetic design --tube TUBE --out DIR --json` with the stent description `tube` and
/// answers the exit status, the `error` line and the files written.
fn design_tube(tube: &str, triangles: usize) -> (Option<i32>, serde_json::Value, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let tube_path = dir.path().join("stent.json");
    std::fs::write(&tube_path, tube).unwrap();
    let out_dir = dir.path().join("out");
    let out = Command::new(e2e::auxetic_bin())
        .arg("design")
        .arg("--tube")
        .arg(&tube_path)
        .arg("--out")
        .arg(&out_dir)
        .arg("--triangles-target")
        .arg(triangles.to_string())
        .arg("--json")
        .output()
        .unwrap();
    let error = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["type"] == "error")
        .unwrap_or(serde_json::Value::Null);
    let mut files: Vec<String> = std::fs::read_dir(&out_dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    (out.status.code(), error, files)
}

#[test]
fn design_tube_writes_a_stent_and_refuses_a_kinked_centreline() {
    let stent =
        r#"{"centreline_mm": [[0, 0, 0], [0, 0.3, 4], [0, 1, 8]], "radius_mm": [1.5, 1.45, 1.4]}"#;
    let (code, error, files) = design_tube(stent, 600);
    assert_eq!(code, Some(0), "{error}");
    for name in ["pattern.dxf", "pattern.svg", "report.json", "linkage.json"] {
        assert!(files.iter().any(|f| f == name), "{name} not in {files:?}");
    }
    let kinked =
        r#"{"centreline_mm": [[0, 0, 0], [0, 0, 10], [10, 0, 10]], "radius_mm": [1.5, 1.5, 1.5]}"#;
    let (code, error, files) = design_tube(kinked, 600);
    assert_eq!(code, Some(2), "{error}");
    assert_eq!(error["code"], "tube_bend_too_sharp", "{error}");
    assert!(files.is_empty(), "{files:?}");
}
