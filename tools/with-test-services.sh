#!/usr/bin/env bash
# Runs a command with the services the server's tests need: moto (S3) on a free port, and the
# PostgreSQL URL of the machine's test server. For .ci/run, for example:
#   tools/with-test-services.sh cargo test -p server
# Env set for the command: AUXETIC_TEST_S3_ENDPOINT, AUXETIC_TEST_POSTGRES_URL (kept if already set).
set -euo pipefail
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
log=$(mktemp)
python3 -m moto.server -H 127.0.0.1 -p "$port" >"$log" 2>&1 &
moto_pid=$!
trap 'kill $moto_pid 2>/dev/null || true; wait $moto_pid 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 1 200); do
    curl -fsS "http://127.0.0.1:$port/" >/dev/null 2>&1 && break
    kill -0 "$moto_pid" 2>/dev/null || { cat "$log" >&2; exit 1; }
    sleep 0.1
done
export AUXETIC_TEST_S3_ENDPOINT=http://127.0.0.1:$port
export AUXETIC_TEST_POSTGRES_URL=${AUXETIC_TEST_POSTGRES_URL:-postgres://postgres@127.0.0.1:5432/test}
"$@"
