#!/usr/bin/env bash
# Builds the seed corpora of the cargo-fuzz targets in fuzz/corpus/<target>/: the valid files of
# every format that the property tests mutate (written by a test in
# solver/tests/integration/never_panics.rs), the small shared OBJ meshes whole and the large ones cut to
# their first lines, so that the fuzzer starts from real files without megabytes of corpus.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
corpus="$root/fuzz/corpus"
meshes="$root/solver/tests/data/meshes"
mkdir -p "$corpus"/{read_obj,read_stl,read_ply,read_gltf,read_glb}
SEED_DIR="$corpus" cargo test --manifest-path "$root/Cargo.toml" -p solver --test integration \
    never_panics::write_fuzz_seed_corpora -- --exact
for mesh in "$meshes"/*.obj; do
    name="$(basename "$mesh" .obj)"
    if [ "$(wc -c <"$mesh")" -le 8000 ]; then
        cp "$mesh" "$corpus/read_obj/$name.obj"
    else
        # The first vertex lines and, from the end of the vertex block, some faces: faces that
        # point past the cut vertices exercise the index checks.
        { head -n 60 "$mesh"; grep -m 60 '^f ' "$mesh"; } >"$corpus/read_obj/${name}_cut.obj"
    fi
done
du -sh "$corpus"
