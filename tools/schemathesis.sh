#!/usr/bin/env bash
# Fuzzes the OpenAPI document of a freshly started `auxetic serve` with schemathesis.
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

# positive_data_acceptance is excluded: it expects every schema-valid request to succeed, but
# a schema cannot say "a page token this server issued", "a reachable webhook URL" or "bytes
# that form a valid mesh"; those are rejected with 422 problem documents on purpose. Every
# other check (server errors, schema conformance of responses, status codes, content types,
# negative data rejection, auth) runs.
status=0
schemathesis run "http://127.0.0.1:$port/openapi.json" \
    --url "http://127.0.0.1:$port" \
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
