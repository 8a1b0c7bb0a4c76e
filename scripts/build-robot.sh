#!/usr/bin/env bash
# The robot's binary, as docs/DEPLOY.md option A builds it: omni for the RB5 (aarch64, glibc
# 2.27), with its glibc ceiling checked, copied with its checksum to target/robot/.
#
#   scripts/build-robot.sh               # then: scp target/robot/omni target/robot/omni.sha256 ...
#   scripts/build-robot.sh --check FILE  # only the glibc check, of any binary
#
# Needs the rustup target, cargo-zigbuild and zig (DEPLOY.md, section 1; `.ci/run` installs
# them). Fails if the binary needs a glibc symbol newer than the robot's, naming each one.
set -euo pipefail
cd "$(dirname "$0")/.."

target=aarch64-unknown-linux-gnu
glibc=2.27 # the RB5's Ubuntu 18.04
target_dir="${CARGO_TARGET_DIR:-$PWD/target}"
bin="$target_dir/$target/release/omni"
out="$target_dir/robot"

# Fails if $1 needs a glibc newer than $glibc, printing each symbol that does; else prints
# the newest version it needs (its version-needs section: what the loader checks).
check_glibc() {
  local file=$1 versions ceiling v too_new=()
  versions=$(readelf -W -V "$file" | grep -o 'GLIBC_[0-9][0-9.]*' | sed 's/^GLIBC_//' | sort -uV)
  if [ -z "$versions" ]; then
    echo "error: $file names no glibc version (not a dynamically linked glibc binary?)" >&2
    return 1
  fi
  ceiling=$(tail -n 1 <<<"$versions")
  for v in $versions; do
    if [ "$(printf '%s\n%s\n' "$v" "$glibc" | sort -V | tail -n 1)" != "$glibc" ]; then
      too_new+=("$v")
    fi
  done
  if [ "${#too_new[@]}" -gt 0 ]; then
    echo "error: $file needs glibc $ceiling; the robot has $glibc. Symbols above $glibc:" >&2
    for v in "${too_new[@]}"; do
      readelf -W --dyn-syms "$file" | grep -oE "[^ ]+@GLIBC_${v//./\\.}( |$)" \
        | sed 's/ *$//; s/^/  /' >&2 || true
    done
    return 1
  fi
  echo "$ceiling"
}

if [ "${1:-}" = "--check" ]; then
  ceiling=$(check_glibc "${2:?usage: $0 --check FILE}")
  echo "$2: glibc ceiling $ceiling (robot: $glibc)"
  exit 0
fi

start=$(date +%s)
# With V4L2 (`omni tags --device`): bindgen runs on this host (libclang) against zig's headers.
cargo zigbuild --release -p omni --features v4l2 --target "$target.$glibc"
build_s=$(($(date +%s) - start))

# The machine it is for: an x86 binary here would be a wrong build, not a robot's binary.
machine=$(readelf -h "$bin" | sed -n 's/^ *Machine: *//p')
if [ "$machine" != "AArch64" ]; then
  echo "error: $bin is for '$machine', not AArch64" >&2
  exit 1
fi
ceiling=$(check_glibc "$bin")

mkdir -p "$out"
cp "$bin" "$out/omni.tmp"
mv "$out/omni.tmp" "$out/omni"
(cd "$out" && sha256sum omni > omni.sha256)
size=$(stat -c %s "$out/omni")
echo "robot binary: $out/omni ($machine, $size bytes, $((size / 1000 / 1000)) MB)"
echo "  glibc ceiling: $ceiling (robot: $glibc); built in ${build_s} s"
echo "  sha256: $(cut -d' ' -f1 "$out/omni.sha256") ($out/omni.sha256)"
