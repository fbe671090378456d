#!/usr/bin/env bash
# Runs every test of the project on this machine: the Rust test suites (SQLite, PostgreSQL,
# S3 via a local moto server, glTF validation), schemathesis against the running API and the
# workbench page in headless chromium (selenium with chromedriver).
# It installs the few tools the tests need from the package registries and starts the
# services that are not already running.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

log() { printf '\n== %s\n' "$*" >&2; }

# --- tools -------------------------------------------------------------------------------
log "tools"
python3 -m pip install --quiet --disable-pip-version-check 'moto[server]>=5' 'schemathesis>=4' \
  'selenium==4.40.0' 'pytest>=8' 'pillow==12.0.0' >&2
# Debian's chromium and its driver for the workbench's browser test.
if ! command -v chromium >/dev/null || ! command -v chromedriver >/dev/null; then
  apt-get update -qq >&2
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >&2
fi
if [ -f tools/gltf-validator/package.json ]; then
  (cd tools/gltf-validator && npm ci --silent --no-audit --no-fund >&2)
fi
command -v cargo-nextest >/dev/null || cargo install --locked cargo-nextest >&2

# --- services (moto for S3 is started by with-test-services.sh) -----------------------------
log "services"
if ! pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null; then
  pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -n1)" main start || true
  for _ in $(seq 1 30); do pg_isready -q -h 127.0.0.1 -p 5432 && break; sleep 1; done
fi

# --- style: formatting and lints are part of the tests ------------------------------------
log "cargo fmt --check, cargo clippy"
status=0
cargo fmt --all --check || status=$?
cargo clippy --workspace --all-targets --quiet -- -D warnings || status=$?

# --- tests -------------------------------------------------------------------------------
log "cargo nextest"
tools/with-test-services.sh cargo nextest run --workspace --no-fail-fast --profile ci || status=$?

log "schemathesis"
bin="${CARGO_TARGET_DIR:-$root/target}/debug/auxetic"
[ -x "$bin" ] || cargo build -p server --bin auxetic
AUXETIC_BIN="$bin" tools/schemathesis.sh || status=$?

log "workbench: event-stream reader (node), the page in chromium"
node --test tests/browser/ || status=$?
AUXETIC_BIN="$bin" python3 -m pytest -q -p no:cacheprovider tests/browser || status=$?
exit $status
