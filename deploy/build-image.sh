#!/usr/bin/env bash
# Builds the image claimnav:local FROM scratch: the release binary, the shared libraries `ldd`
# lists for it (glibc, libm, libgcc_s, the loader) and scenarios/. Usage: deploy/build-image.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p claimnav
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
cp target/release/claimnav "$root/claimnav"
# Every absolute path ldd prints: the libraries and the dynamic loader.
for lib in $(ldd target/release/claimnav | grep -oE '/[^ ]+'); do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
mkdir -p "$root/tmp"
cp -r scenarios "$root/scenarios"
cp deploy/Dockerfile "$root/Dockerfile"
docker build -q -t claimnav:local "$root"
