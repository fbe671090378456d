//! Fuzz target: the Gltf reader and validation must return Ok or a typed error on any bytes.

#![no_main]

use libfuzzer_sys::fuzz_target;
use solver::input::formats::{MeshFormat, read_mesh};
use solver::input::validate::{ValidationLimits, validated_mesh};

fuzz_target!(|bytes: &[u8]| {
    if let Ok(raw) = read_mesh(bytes, MeshFormat::Gltf) {
        let _ = validated_mesh(raw, &ValidationLimits { faces_max: 100_000 });
    }
});
