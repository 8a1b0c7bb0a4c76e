#!/usr/bin/env bash
# The suite looped N times after one build (issue 19's proof): run it in a clone with its own
# target directory, with whatever load beside it you want to prove it under.
#
#   scripts/loop-suite.sh [N]      (default 20; one line per run in target/loop-suite/summary.txt)
set -u
cd "$(dirname "$0")/.."
n="${1:-20}"
out=target/loop-suite
mkdir -p "$out"
# As .ci/run does: cores of crashed children into this clone's target (CI=true below makes a
# missing backtrace a failure, and core_pattern is machine-wide, so another run may have moved it).
ulimit -c unlimited
cores="$PWD/target/omni-tests/cores"
mkdir -p "$cores"
if [ -w /proc/sys/kernel/core_pattern ]; then echo "$cores/core.%e.%p" > /proc/sys/kernel/core_pattern; fi
: > "$out/summary.txt"
for i in $(seq 1 "$n"); do
  start=$(date +%s)
  CI=true cargo test --workspace --no-fail-fast > "$out/run-$i.log" 2>&1
  rc=$?
  fails=$(grep -E "^test .* FAILED$" "$out/run-$i.log" | sed 's/^test //; s/ \.\.\. FAILED$//' \
    | sort -u | tr '\n' ' ')
  passed=$(grep -E "^test result:" "$out/run-$i.log" | awk '{s+=$4} END {print s}')
  echo "run $i rc=$rc $(($(date +%s) - start))s passed=$passed load=$(cut -d' ' -f1-3 /proc/loadavg) failed: $fails" \
    | tee -a "$out/summary.txt"
done
