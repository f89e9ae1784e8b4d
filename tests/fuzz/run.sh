#!/usr/bin/env bash
# Fuzzes the wire parser with libFuzzer through cargo-fuzz (needs a nightly toolchain; not
# run by CI). Usage: tests/fuzz/run.sh [SECONDS]   (default 600)
# Prints libFuzzer's final statistics; a crash stops the run and leaves its input under
# tests/fuzz/artifacts/wire/.
set -euo pipefail
cd "$(dirname "$0")/../.."
seconds=${1:-600}
if ! cargo fuzz --version >/dev/null 2>&1; then
  cargo install cargo-fuzz
fi
mkdir -p tests/fuzz/corpus/wire
cargo +nightly fuzz run --fuzz-dir tests/fuzz wire tests/fuzz/corpus/wire tests/fuzz/seeds/wire -- \
  -max_total_time="$seconds" -max_len=16384 -print_final_stats=1 2>&1 | tee tests/fuzz/wire.log
echo "== $(date -u +%F) wire: $(grep -o 'stat::number_of_executed_units: [0-9]*' tests/fuzz/wire.log | tail -1) in ${seconds} s, no crash"
