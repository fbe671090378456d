#!/usr/bin/env bash
# Fuzzes the OpenAPI document of a freshly started `auxetic serve` with schemathesis, with two
# finished fixture jobs as the `{id}` of the job endpoints.
#
# Usage: tools/schemathesis.sh            (builds the binary if AUXETIC_BIN is unset)
# Env:   AUXETIC_BIN        path of the auxetic binary (default: $CARGO_TARGET_DIR or target, debug)
#        SCHEMATHESIS_SEED  seed (default 20261212), SCHEMATHESIS_MAX_EXAMPLES (default 30)
# Needs: schemathesis 4.x (pip install schemathesis), python3.
# Exit status: schemathesis's (0 only with zero failures).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
target_dir=${CARGO_TARGET_DIR:-$root/target}
bin=${AUXETIC_BIN:-}
if [[ -z "$bin" ]]; then
    (cd "$root" && cargo build -p server --bin auxetic)
    bin=$target_dir/debug/auxetic
fi
seed=${SCHEMATHESIS_SEED:-20261212}
max_examples=${SCHEMATHESIS_MAX_EXAMPLES:-30}

data_dir=$(mktemp -d)
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$bin" serve --listen "127.0.0.1:$port" --data-dir "$data_dir" \
    --tenant-active-jobs-max 1000000 --mesh-bytes-max 1000000 --body-bytes-max 2000000 \
    >"$data_dir/server.log" 2>&1 &
server_pid=$!
cleanup() {
    kill "$server_pid" 2>/dev/null || true
    wait "$server_pid" 2>/dev/null || true
    rm -rf "$data_dir"
}
trap cleanup EXIT

for _ in $(seq 1 300); do
    if [[ -s "$data_dir/initial-api-key" ]] && curl -fsS "http://127.0.0.1:$port/livez" >/dev/null 2>&1; then
        break
    fi
    if ! kill -0 "$server_pid" 2>/dev/null; then
        echo "schemathesis.sh: the server exited:" >&2
        cat "$data_dir/server.log" >&2
        exit 1
    fi
    sleep 0.1
done
key=$(tr -d '\n' <"$data_dir/initial-api-key")
api="http://127.0.0.1:$port"

# Fixture jobs, so that the job endpoints are tested on real jobs and not only on 404s: one
# finished job for status, events, artifacts (every name it lists) and cancel, and another for
# DELETE, which would take the first one away from the operations that run after it.
python3 "$root/tests/browser/dome.py" >"$data_dir/dome.obj"
submit() {
    curl -fsS -H "Authorization: Bearer $key" -F "mesh=@$data_dir/dome.obj" \
        -F 'params={"triangles_target": 200};type=application/json' "$api/v1/jobs" |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["id"])'
}
wait_for_success() {
    for _ in $(seq 1 600); do
        status=$(curl -fsS -H "Authorization: Bearer $key" "$api/v1/jobs/$1" |
            python3 -c 'import json, sys; print(json.load(sys.stdin)["status"])')
        case "$status" in
            succeeded) return 0 ;;
            failed | cancelled) echo "schemathesis.sh: fixture job $1 $status" >&2; exit 1 ;;
        esac
        sleep 0.5
    done
    echo "schemathesis.sh: fixture job $1 did not finish in 300 s" >&2
    exit 1
}
job=$(submit)
doomed_job=$(submit)
wait_for_success "$job"
wait_for_success "$doomed_job"
artifacts=$(curl -fsS -H "Authorization: Bearer $key" "$api/v1/jobs/$job" |
    python3 -c 'import json, sys; print(", ".join(json.dumps(a["name"]) for a in json.load(sys.stdin)["artifacts"]))')
cat >"$data_dir/schemathesis.toml" <<TOML
[parameters]
"path.id" = "$job"
"path.name" = { dictionary = "artifacts" }

[dictionaries.artifacts]
values = [$artifacts]

[[operations]]
include-method = "DELETE"
include-path = "/v1/jobs/{id}"
parameters = { "path.id" = "$doomed_job" }
TOML

# positive_data_acceptance is excluded: it expects every schema-valid request to succeed, but
# a schema cannot say "a page token this server issued", "a reachable webhook URL" or "bytes
# that form a valid mesh"; those are rejected with 422 problem documents on purpose. Every
# other check (server errors, schema conformance of responses, status codes, content types,
# negative data rejection, auth) runs.
status=0
schemathesis --config-file "$data_dir/schemathesis.toml" run "$api/openapi.json" \
    --url "$api" \
    --checks all \
    --exclude-checks positive_data_acceptance \
    --seed "$seed" \
    --max-examples "$max_examples" \
    --generation-database none \
    --header "Authorization: Bearer $key" \
    --request-timeout 30 \
    --workers 1 \
    --no-color \
    --warnings off || status=$?
if [[ $status -ne 0 ]]; then
    echo "schemathesis.sh: failures; the server log follows" >&2
    tail -n 50 "$data_dir/server.log" >&2
fi
exit $status
