#!/usr/bin/env bash
# Builds the image claimnav:local FROM scratch: the release binary, the shared libraries `ldd`
# lists for it (glibc, libm, libgcc_s, the loader) and scenarios/, and the Zenoh router
# /zenohd (for deploy/docker-compose.router.yml) when zenohd is on the PATH or at
# $CLAIMNAV_ZENOHD (`cargo install zenohd --version 1.10.2 --locked`).
# Usage: deploy/build-image.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -p claimnav
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
cp target/release/claimnav "$root/claimnav"
bins=(target/release/claimnav)
zenohd=${CLAIMNAV_ZENOHD:-$(command -v zenohd || true)}
if [ -n "$zenohd" ]; then
  cp "$zenohd" "$root/zenohd"
  bins+=("$zenohd")
else
  echo "build-image: no zenohd on the PATH: the image has no router (docker-compose.router.yml needs it)"
fi
# Every absolute path ldd prints: the libraries and the dynamic loader.
for lib in $(ldd "${bins[@]}" | grep -oE '/[^ ]+' | grep -v ':$' | sort -u); do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
mkdir -p "$root/tmp"
cp -r scenarios "$root/scenarios"
cp deploy/Dockerfile "$root/Dockerfile"
docker build -q -t claimnav:local "$root"
