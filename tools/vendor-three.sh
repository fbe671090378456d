#!/usr/bin/env bash
# Vendors three.js from the npm registry, at the pinned version below, into
# server/web/vendor/three/: the ES module build, the addons the workbench imports (GLTFLoader,
# OrbitControls and the two utilities GLTFLoader imports) and the licence. The tarball is
# checked against the registry's integrity recorded here; VENDOR.txt records the version and
# that integrity, SHA256SUMS the sha256 of every vendored file (the server's tests check the
# files embedded in the binary against it). Run it again after changing VERSION and INTEGRITY
# (`npm view three@VERSION dist.integrity`).
set -euo pipefail
cd "$(dirname "$0")/.."

VERSION=0.187.0
INTEGRITY=sha512-Qiu7R+Cmh8CstZsY1uJOSWnVlfo7ZtNLV7mF8Jltk3LB3AtDu9cRZlcnRKkAk8Y4z6KKw35z7Y7Urd7jWY8etA==

# Source path in the package -> path under the vendor folder. The addons keep their relative
# layout so that GLTFLoader's `../utils/...` imports resolve unchanged.
FILES=(
  "LICENSE LICENSE"
  "build/three.module.js three.module.js"
  "build/three.core.js three.core.js"
  "examples/jsm/loaders/GLTFLoader.js addons/loaders/GLTFLoader.js"
  "examples/jsm/controls/OrbitControls.js addons/controls/OrbitControls.js"
  "examples/jsm/utils/BufferGeometryUtils.js addons/utils/BufferGeometryUtils.js"
  "examples/jsm/utils/SkeletonUtils.js addons/utils/SkeletonUtils.js"
)

dest=server/web/vendor/three
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

(cd "$tmp" && npm pack --silent "three@$VERSION" >/dev/null)
tarball="$tmp/three-$VERSION.tgz"
got="sha512-$(openssl dgst -sha512 -binary "$tarball" | base64 -w0)"
if [ "$got" != "$INTEGRITY" ]; then
  echo "three@$VERSION: the tarball's integrity is $got, expected $INTEGRITY" >&2
  exit 1
fi
tar xzf "$tarball" -C "$tmp"

rm -rf "$dest"
mkdir -p "$dest"
for pair in "${FILES[@]}"; do
  read -r from to <<<"$pair"
  mkdir -p "$dest/$(dirname "$to")"
  cp "$tmp/package/$from" "$dest/$to"
done

cat >"$dest/VENDOR.txt" <<EOF
three.js, vendored by tools/vendor-three.sh from the npm registry; do not edit these files.
package: three
version: $VERSION
integrity: $INTEGRITY
licence: MIT (LICENSE)
files: see SHA256SUMS (sha256sum -c SHA256SUMS in this folder checks them)
EOF
(cd "$dest" && for pair in "${FILES[@]}"; do
  read -r _ to <<<"$pair"
  sha256sum "$to"
done) >"$dest/SHA256SUMS"
echo "vendored three@$VERSION into $dest" >&2
