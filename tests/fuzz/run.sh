#!/usr/bin/env bash
# Runs the libFuzzer targets: every seed and regression input once, then SECONDS of fuzzing
# per target from them (into a scratch corpus, so the checked-in seeds stay as they are).
# Exits non-zero on the first crash, leak, timeout or sanitizer report; the input that
# caused it is left in the scratch directory and its path printed.
#   tests/fuzz/run.sh BUILD_DIR SECONDS [TARGET...]     (TARGET: score_energy manifest episode)
# CI runs it for a few seconds per target; docs/testing.md says how to run it for hours.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
build=$1
seconds=$2
shift 2
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(score_energy manifest episode)
scratch=$(mktemp -d /tmp/hilumi-fuzz.XXXXXX)
for target in "${targets[@]}"; do
  bin="$build/tests/fuzz/hilumi_fuzz_$target"
  [ -x "$bin" ] || { echo "fuzz: $bin not built (cmake --preset fuzz && cmake --build build-fuzz)"; exit 2; }
  # Regression inputs exist only for targets that once failed (git keeps no
  # empty directory), so a missing one is not an error.
  dirs=("$here/corpus/$target")
  [ -d "$here/regressions/$target" ] && dirs+=("$here/regressions/$target")
  mapfile -t inputs < <(find "${dirs[@]}" -type f | sort)
  mkdir -p "$scratch/$target"
  echo "==> $target: ${#inputs[@]} seed and regression inputs"
  "$bin" -artifact_prefix="$scratch/$target/" "${inputs[@]}" > "$scratch/$target.replay.log" 2>&1 ||
    { tail -40 "$scratch/$target.replay.log"; echo "fuzz: $target failed on a checked-in input"; exit 1; }
  echo "==> $target: fuzzing for $seconds s"
  if ! "$bin" -max_total_time="$seconds" -timeout=60 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="$scratch/$target/" "$scratch/$target" "${dirs[@]}" \
      > "$scratch/$target.log" 2>&1; then
    tail -60 "$scratch/$target.log"
    echo "fuzz: $target found a problem; inputs in $scratch/$target/"
    exit 1
  fi
  grep -E "^stat::number_of_executed_units|^hilumi fuzz:|^Done" "$scratch/$target.log" || true
done
rm -rf "$scratch"
echo "fuzz: ${targets[*]}: no crash"
