#!/usr/bin/env bash
# Builds the base, config, metrics, math, transport, dataset, inference,
# coordinator and stations unit tests
# with ASan + UBSan and with TSan (the `asan` and `tsan` presets) and runs
# them; any sanitizer report fails the run. TSan hides reports only through
# tsan.supp, which names uninstrumented vendor libraries (DDS, OpenCV's GDAL
# and TBB) and nothing else (see its comments).
#
# Usage: tests/sanitizers/run.sh [asan|tsan]...   (default: both)
set -euo pipefail
cd "$(dirname "$0")/../.."
targets=(hilumi_base_test hilumi_config_test hilumi_metrics_test hilumi_math_test
         hilumi_transport_test hilumi_dataset_test hilumi-episode-reader hilumi_inference_test
         hilumi_coordinator_test hilumi_stations_test hilumi_trainer_bridge_test)
labels='unit:hilumi_(base|config|metrics|math|transport|dataset|inference|coordinator|stations|trainer_bridge)_test'
supp="$PWD/tests/sanitizers/tsan.supp"
for preset in "${@:-asan tsan}"; do
  for p in $preset; do
    echo "==> $p: building ${targets[*]}"
    start=$(date +%s)
    cmake --preset "$p" >/dev/null
    cmake --build "build-$p" --target "${targets[@]}"
    echo "==> $p: running (label $labels)"
    # halt_on_error: the first report ends the test process with an error, so
    # ctest shows it as a failure with the report in its output.
    # Under TSan the trainer bridge's RoundRunnerTest cases (one thread, training models for
    # minutes at TSan's speed) are left out; ASan + UBSan run them, TSan the bridge's others.
    exclude=()
    [ "$p" = tsan ] && exclude=(-E '^RoundRunnerTest\.')
    ASAN_OPTIONS="new_delete_type_mismatch=0:detect_leaks=1:halt_on_error=1" \
      UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1" \
      TSAN_OPTIONS="suppressions=$supp:halt_on_error=1:second_deadlock_stack=1" \
      ctest --test-dir "build-$p" -L "$labels" "${exclude[@]}" -j2 --timeout 600 --output-on-failure
    echo "==> $p: clean in $(($(date +%s) - start)) s"
  done
done
