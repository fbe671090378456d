#!/usr/bin/env bash
# Throughput of the jobs list and of one job's status at 16 connections (wrk), on a fresh SQLite
# data dir seeded with JOBS finished designs of a small dome. Not part of the test command.
#   tools/bench-jobs-list.sh [BIN] [JOBS]   (BIN defaults to target/release/auxetic, JOBS to 20)
# DATA_DIR=dir keeps the data dir (seeded once), so that two binaries can be compared on the
# same jobs. Needs wrk (Debian package `wrk`). Prints wrk's summary for each endpoint.
set -euo pipefail
bin=${1:-target/release/auxetic}
jobs=${2:-20}
dir=${DATA_DIR:-$(mktemp -d)}
mkdir -p "$dir"
log=$dir/server.log
AUXETIC_TENANT_ACTIVE_JOBS_MAX=1000 "$bin" serve --listen 127.0.0.1:0 --data-dir "$dir" --workers 2 2>"$log" &
pid=$!
trap 'kill $pid 2>/dev/null || true; wait $pid 2>/dev/null || true; [ -n "${DATA_DIR:-}" ] || rm -rf "$dir"' EXIT
for _ in $(seq 1 300); do
    grep -q 'auxetic: listening on' "$log" && break
    sleep 0.1
done
api=$(sed -n 's/^auxetic: listening on //p' "$log")
key=$(cat "$dir/initial-api-key")
# The small dome of the e2e tests (tests/browser/dome.py); the list's cost does not depend on it.
mesh=$dir/dome.obj
python3 "$(dirname "$0")/../tests/browser/dome.py" >"$mesh"
seeded=$(curl -fsS -H "Authorization: Bearer $key" "$api/v1/jobs?page_size=100" |
    python3 -c 'import json,sys; print(len(json.load(sys.stdin)["jobs"]))')
for _ in $(seq $((seeded + 1)) "$jobs"); do
    curl -fsS -o /dev/null -H "Authorization: Bearer $key" -F "mesh=@$mesh" \
        -F 'params={"triangles_target": 200};type=application/json' "$api/v1/jobs"
done
for _ in $(seq 1 600); do
    left=$(curl -fsS -H "Authorization: Bearer $key" "$api/v1/jobs?page_size=100" |
        python3 -c 'import json,sys; print(sum(j["status"] in ("queued","running") for j in json.load(sys.stdin)["jobs"]))')
    [ "$left" = 0 ] && break
    sleep 1
done
one=$(curl -fsS -H "Authorization: Bearer $key" "$api/v1/jobs?page_size=1" |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["jobs"][0]["id"])')
for path in "/v1/jobs?page_size=$jobs" "/v1/jobs/$one"; do
    echo "== GET $path"
    wrk -t 2 -c 16 -d 10s -H "Authorization: Bearer $key" "$api$path" | sed -n '/Latency/p;/Requests\/sec/p;/Non-2xx/p'
done
