#!/usr/bin/env bash
# The robot's binary, smoke-tested under emulation (`.ci/run` runs this after the tests):
# builds it with scripts/build-robot.sh, then under qemu-aarch64-static
#   1. `omni --version`;
#   2. `omni simulate` (text, JSON and every step's trajectory) byte for byte against the x86
#      build's, for the default and the seed's controller;
#   3. configs/launch/emulated.toml on a short course: the launcher and every process it starts
#      (router, MegaPi emulator, the real motor bridge on the emulator's pty, estimator,
#      controller, planner) aarch64 processes under qemu-user; the course must complete, the
#      bridge zero the motors on open and on exit, and the emulated plant end at the last
#      waypoint.
# Needs qemu-user-static and libc6-arm64-cross (Debian), besides what build-robot.sh needs.
set -euo pipefail
cd "$(dirname "$0")/.."

target_dir="${CARGO_TARGET_DIR:-$PWD/target}"
export QEMU_LD_PREFIX="${QEMU_LD_PREFIX:-/usr/aarch64-linux-gnu}"
command -v qemu-aarch64-static >/dev/null || { echo "error: no qemu-aarch64-static" >&2; exit 1; }
[ -e "$QEMU_LD_PREFIX/lib/ld-linux-aarch64.so.1" ] \
  || { echo "error: no aarch64 glibc in $QEMU_LD_PREFIX (libc6-arm64-cross)" >&2; exit 1; }

step_start=0
step() { step_start=$(date +%s); echo "== smoke-aarch64: $*"; }
passed() { echo "   ok ($(($(date +%s) - step_start)) s)"; }
fail() { echo "FAILED smoke-aarch64: $*" >&2; exit 1; }

step "build the robot's binary (scripts/build-robot.sh)"
scripts/build-robot.sh
arm="$target_dir/robot/omni"
passed

step "the x86 build (target/debug/omni; built by the tests already)"
# The selection the suite built it with (tests/src/lib.rs omni_bin): the same features, no rebuild.
cargo build -q --workspace --bins --tests --examples
x86="$target_dir/debug/omni"
work="$target_dir/omni-smoke"
rm -rf "$work" && mkdir -p "$work"
passed

step "the glibc check refuses a binary above 2.27 (this host's own build)"
host_glibc=$(getconf GNU_LIBC_VERSION | awk '{print $2}')
if [ "$(printf '%s\n2.34\n' "$host_glibc" | sort -V | head -n 1)" = 2.34 ]; then
  # Built against glibc >= 2.34, every binary needs __libc_start_main@GLIBC_2.34.
  if scripts/build-robot.sh --check "$x86" 2>"$work/check.err"; then
    fail "build-robot.sh --check passed $x86 (built against glibc $host_glibc)"
  fi
  grep -q '__libc_start_main@GLIBC_2.34' "$work/check.err" \
    || fail "the check did not name the offending symbols: $(cat "$work/check.err")"
  passed
else
  echo "   (this host's glibc $host_glibc is not above 2.34: nothing to refuse)"
fi

step "omni --version under qemu"
version=$(qemu-aarch64-static "$arm" --version) || fail "omni --version under qemu"
[ "$version" = "$("$x86" --version)" ] || fail "version '$version' is not the x86 build's"
echo "   $version"
passed

step "omni simulate under qemu, byte for byte against the x86 build"
for case in default seed; do
  args=(simulate)
  [ "$case" = seed ] && args+=(--controller configs/controller/seed.toml)
  for arch in x86 arm; do
    if [ "$arch" = arm ]; then bin=(qemu-aarch64-static "$arm"); else bin=("$x86"); fi
    "${bin[@]}" "${args[@]}" >"$work/sim-$case-$arch.txt"
    "${bin[@]}" "${args[@]}" --json --trajectory "$work/sim-$case-$arch.csv" \
      >"$work/sim-$case-$arch.json"
  done
  # Everything but the wall-clock time it took (the only thing that may differ).
  for arch in x86 arm; do
    for ext in txt json; do
      sed -E -e 's/simulated in [0-9.]+ s \([0-9]+ steps\/s\)/simulated in (wall clock)/' \
        -e 's/"wall_time_s":[0-9.e+-]+/"wall_time_s":0/' "$work/sim-$case-$arch.$ext" \
        >"$work/sim-$case-$arch.$ext.cmp"
    done
  done
  for ext in txt.cmp json.cmp csv; do
    cmp "$work/sim-$case-x86.$ext" "$work/sim-$case-arm.$ext" \
      || fail "omni ${args[*]}: the aarch64 $ext differs from the x86 one (see $work)"
  done
  grep -q "simulated in (wall clock)" "$work/sim-$case-arm.txt.cmp" \
    || fail "the summary line of omni simulate changed: update $0"
  steps=$(($(wc -l <"$work/sim-$case-arm.csv") - 1))
  echo "   omni ${args[*]}: text, JSON (but the wall-clock time) and $steps trajectory rows identical"
done
passed

step "a short course on configs/launch/emulated.toml, every process aarch64 under qemu"
robot="smoke-$$"
launch="$work/emulated.toml"
course=tests/data/short-course.toml
sed -e "s|/tmp/omni-megapi|$work/megapi|g" \
  -e "s|\"planner\", \"--wait-for\"|\"planner\", \"--course\", \"$course\", \"--wait-for\"|" \
  configs/launch/emulated.toml >"$launch"
grep -q -- "--course" "$launch" || fail "the planner line of emulated.toml changed: update $0"
processes=$(grep -c '^\[\[process\]\]' "$launch")
# Every process the launcher starts runs through this: an aarch64 omni under qemu-user.
cat >"$work/omni-aarch64" <<EOF
#!/bin/sh
echo "\$\$ \$1" >>"$work/spawned"
QEMU_LD_PREFIX="$QEMU_LD_PREFIX" exec qemu-aarch64-static "$arm" "\$@"
EOF
chmod +x "$work/omni-aarch64"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
endpoint="tcp/127.0.0.1:$port"
# The emulated plant's true pose, watched from outside (a tool, not part of the course).
"$x86" echo --json truth --robot "$robot" --connect "$endpoint" >"$work/truth.jsonl" 2>/dev/null &
watcher=$!
trap 'kill "$watcher" 2>/dev/null || true' EXIT
rc=0
timeout 180 qemu-aarch64-static "$arm" launch "$launch" --robot "$robot" --connect "$endpoint" \
  --exe "$work/omni-aarch64" >"$work/launch.log" 2>&1 || rc=$?
kill "$watcher" 2>/dev/null || true
log="$work/launch.log"
[ "$rc" = 0 ] || { tail -n 60 "$log" >&2; fail "omni launch exited $rc (log: $log)"; }
for want in "course done" "[motor-bridge]" "port open; zeroing the motors" \
  "motors zeroed, port closed"; do
  grep -qF -- "$want" "$log" || { tail -n 60 "$log" >&2; fail "the launch log lacks '$want'"; }
done
# Every process the launcher started is one the wrapper started under qemu.
launched=$(grep -F 'launched: ' "$log" | grep -o 'pid=[0-9]*' | cut -d= -f2 | sort -n | tr '\n' ' ')
spawned=$(cut -d' ' -f1 "$work/spawned" | sort -n | tr '\n' ' ')
[ "$(wc -l <"$work/spawned")" = "$processes" ] \
  || fail "$processes processes in $launch, $(wc -l <"$work/spawned") started under qemu"
[ "$launched" = "$spawned" ] || fail "launched pids '$launched', under qemu '$spawned'"
# The plant behind the emulated board ended at the course's last waypoint (0, 0.1, 0).
tail -n 1 "$work/truth.jsonl" | python3 -c '
import json, math, sys
pose = json.loads(sys.stdin.read())["pose"]
x, y, theta = pose["x"], pose["y"], pose["theta"]
print(f"   the plant ended at x={x:.3f} y={y:.3f} theta={theta:.3f}")
sys.exit(0 if math.hypot(x, y - 0.1) < 0.05 and abs(theta) < 0.05 else 1)
' || fail "the emulated plant did not end at the last waypoint ($work/truth.jsonl)"
if grep -qF "opened with classic termios" "$log"; then
  echo "   the bridge opened the pty with classic termios (this qemu has no termios2 ioctls)"
fi
goals=$(grep -c '\[planner\].* goal [0-9]*/[0-9]*' "$log" || true)
echo "   $processes processes, all aarch64 under qemu; $goals goals, course done"
passed
echo "smoke-aarch64: all passed"
