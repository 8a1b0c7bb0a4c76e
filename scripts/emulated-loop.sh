#!/usr/bin/env bash
# The control loop under configs/launch/emulated.toml (the real motor bridge on the MegaPi
# emulator's pty), measured as a user would: `omni hz` on the three keys of the loop while the
# course runs, the bridge's own count of updates written (state/bridge), and at the end the
# estimate (state/pose) against the emulated plant's truth (sim/truth).
#
#   scripts/emulated-loop.sh [RUNS] [COURSE]     (default: 1 run of tests/data/short-course.toml)
#
# Prints one line per run; figures go to BENCHMARKS.md ("The loop at its configured rate").
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-1}"
course="${2:-tests/data/short-course.toml}"
omni="${OMNI:-target/debug/omni}"
[ -x "$omni" ] || cargo build -q -p omni
work="$(mktemp -d)"
trap 'pkill -P $$ 2>/dev/null || true; rm -rf "$work"' EXIT
# One MegaPi update (four motor frames) on the wire, bytes; the link carries baud/10 bytes/s.
update_bytes=36
link_bytes_s=11520

echo "run  twist_hz  wheels_hz  pose_hz  updates_per_s  link_load  drift_cm  drift_deg"
for run in $(seq 1 "$runs"); do
  port=$((20000 + RANDOM % 20000))
  robot="loop$run-$$"
  sed -e "s|/tmp/omni-megapi|$work/megapi-$run|; s|tcp/127.0.0.1:7447|tcp/127.0.0.1:$port|" \
      -e "s|\"planner\", \"--wait-for\"|\"planner\", \"--course\", \"$course\", \"--wait-for\"|" \
      configs/launch/emulated.toml > "$work/launch.toml"
  common=(--robot "$robot" --connect "tcp/127.0.0.1:$port")
  XDG_STATE_HOME="$work/state" "$omni" launch "$work/launch.toml" --robot "$robot" \
      > "$work/launch-$run.log" 2>&1 &
  launch=$!
  # Wait until the wheels turn, then watch the loop for 3 s of driving.
  for _ in $(seq 1 300); do
    "$omni" echo wheels -n 1 --json "${common[@]}" 2>/dev/null \
      | jq -e 'any(.duty[]; . != 0)' >/dev/null 2>&1 && break
    sleep 0.1
  done
  rate() {
    timeout 10 "$omni" hz "$1" --duration 3 "${common[@]}" 2>/dev/null | grep "average rate" | tail -1 \
      | sed -n 's/.*average rate \([0-9.]*\) Hz.*/\1/p'
  }
  rate twist > "$work/twist" & rate wheels > "$work/wheels" & rate pose > "$work/pose" &
  timeout 10 "$omni" echo bridge -n 4 --json "${common[@]}" 2>/dev/null | tail -1 \
    | jq -r '.updates_per_s' > "$work/updates" || echo 0 > "$work/updates"
  # Keep the newest pose and truth until the course ends.
  "$omni" echo pose --json "${common[@]}" 2>/dev/null | tail -c 4096 > "$work/poses" &
  "$omni" echo truth --json "${common[@]}" 2>/dev/null | tail -c 4096 > "$work/truths" &
  wait "$launch" || echo "run $run: omni launch failed, see $work/launch-$run.log" >&2
  sleep 0.5
  pkill -f "echo (pose|truth) --json --robot $robot" 2>/dev/null || true
  wait 2>/dev/null || true
  last() { tail -1 "$1" | jq -c "[.pose.x, .pose.y, .pose.theta]"; }
  drift=$(python3 -c "
import json, math, sys
e, t = json.loads(sys.argv[1]), json.loads(sys.argv[2])
d = math.atan2(math.sin(e[2] - t[2]), math.cos(e[2] - t[2]))
print(f'{100 * math.hypot(e[0] - t[0], e[1] - t[1]):.2f}  {math.degrees(abs(d)):.2f}')
" "$(last "$work/poses")" "$(last "$work/truths")")
  updates=$(printf "%.1f" "$(cat "$work/updates")")
  load=$(python3 -c "print(f'{100 * $updates * $update_bytes / $link_bytes_s:.1f} %')")
  printf '%-4s %-9s %-10s %-8s %-14s %-10s %s\n' "$run" "$(cat "$work/twist")" \
    "$(cat "$work/wheels")" "$(cat "$work/pose")" "$updates" "$load" "$drift"
done
