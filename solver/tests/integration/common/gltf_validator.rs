//! The Khronos glTF validator (npm `gltf-validator`, run by `tools/gltf-validator/validate.mjs`) as a test assertion.

/// Asserts that the validator finds no errors in `bytes`. Without node or the npm package the
/// check is skipped with a note, except under CI, where it must run.
pub fn assert_valid(bytes: &[u8], name: &str) {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let script = repo.join("tools/gltf-validator/validate.mjs");
    let package = repo.join("tools/gltf-validator/node_modules/gltf-validator");
    let node_ok = std::process::Command::new("node")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !node_ok || !package.exists() {
        let why = format!(
            "node available: {node_ok}; {} exists: {}",
            package.display(),
            package.exists()
        );
        if std::env::var_os("CI").is_some() {
            panic!(
                "the glTF validator must run in CI ({why}); run `npm ci --prefix tools/gltf-validator`"
            );
        }
        eprintln!(
            "skipping the Khronos validator ({why}); run `npm ci --prefix tools/gltf-validator` to enable it"
        );
        return;
    }
    let file = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&file, bytes).unwrap();
    let out = std::process::Command::new("node")
        .arg(&script)
        .arg(&file)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "validator found errors in {name}:\n{report}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(json["issues"]["numErrors"], 0, "{report}");
}
