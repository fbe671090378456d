#!/usr/bin/env bash
# Runs every test of the project on this machine: the Rust test suites (SQLite, PostgreSQL,
# S3 via a local moto server, glTF validation) and schemathesis against the running API.
# It installs the few tools the tests need from the package registries and starts the
# services that are not already running.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

log() { printf '\n== %s\n' "$*" >&2; }

# --- tools -------------------------------------------------------------------------------
log "tools"
python3 -m pip install --quiet --disable-pip-version-check 'moto[server]>=5' 'schemathesis>=4' >&2
if [ -f tools/gltf-validator/package.json ]; then
  (cd tools/gltf-validator && npm ci --silent --no-audit --no-fund >&2)
fi
command -v cargo-nextest >/dev/null || cargo install --locked cargo-nextest >&2

# --- services ----------------------------------------------------------------------------
log "services"
export AUXETIC_TEST_POSTGRES_URL=${AUXETIC_TEST_POSTGRES_URL:-postgres://postgres@127.0.0.1:5432/test}
if ! pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null; then
  pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -n1)" main start || true
  for _ in $(seq 1 30); do pg_isready -q -h 127.0.0.1 -p 5432 && break; sleep 1; done
fi

moto_port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
python3 -m moto.server -H 127.0.0.1 -p "$moto_port" >"${TMPDIR:-/tmp}/auxetic-moto.log" 2>&1 &
moto_pid=$!
trap 'kill $moto_pid 2>/dev/null || true' EXIT
for _ in $(seq 1 50); do
  curl -fsS "http://127.0.0.1:$moto_port/" >/dev/null 2>&1 && break
  sleep 0.2
done
export AUXETIC_TEST_S3_ENDPOINT="http://127.0.0.1:$moto_port"

# --- tests -------------------------------------------------------------------------------
log "cargo nextest"
cargo nextest run --workspace --no-fail-fast --profile ci

if [ -x tools/schemathesis.sh ]; then
  log "schemathesis"
  tools/schemathesis.sh
fi
