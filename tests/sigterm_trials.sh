#!/usr/bin/env bash
# SIGTERM trials against a live run (not run by CI; its last result is in README.md).
#
# Each trial starts `convoy sim` (a chain of 3 followers, ephemeral ports, a command log)
# and `convoy run` against it, waits until every follower is being driven, lets it run for
# a random 0-1 s more, sends SIGTERM to the daemon, and checks that it
#   - exited with status 0 within 1 s, and
#   - left (0, 0) as the last command of every follower in the simulator's command log.
# Usage: tests/sigterm_trials.sh [TRIALS]   (default 100)
set -euo pipefail
cd "$(dirname "$0")/.."
trials=${1:-100}
cargo build --release --quiet
bin=$PWD/target/release/convoy
work=$(mktemp -d)
sim_pid=""
cleanup() {
  if [[ -n "$sim_pid" ]]; then kill "$sim_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
followers=(Rover Follower2 Follower3)

rovers() { # [[rover]] entries; $1 = "ports" to add port lines from $work/ports
  local names=(Leader "${followers[@]}") prev=""
  for n in "${names[@]}"; do
    echo "[[rover]]"
    echo "name = \"$n\""
    [[ -n "$prev" ]] && echo "follows = \"$prev\""
    if [[ "${1:-}" == ports ]]; then
      echo "port = $(awk -v n="$n" '$1 == "listening" && $2 == n { split($3, a, ":"); print a[2] }' "$work/sim.out")"
    fi
    prev=$n
  done
}

clean=0
slowest_ms=0
failures=()
for i in $(seq 1 "$trials"); do
  rm -rf "${work:?}"/*
  { echo "[simulator]"; echo "base_port = 0"; rovers; } > "$work/sim.toml"
  RUST_LOG=warn "$bin" sim "$work/sim.toml" --command-log "$work/commands.csv" > "$work/sim.out" 2> "$work/sim.err" &
  sim_pid=$!
  for _ in $(seq 1 200); do
    [[ $(grep -c '^listening' "$work/sim.out" 2>/dev/null || true) -ge 4 ]] && break
    sleep 0.01
  done
  { echo "[simulator]"; echo 'mode = "external"'; echo "[run]"; echo "duration_s = 0"; rovers ports; } > "$work/run.toml"
  RUST_LOG=warn "$bin" run "$work/run.toml" --out "$work/out" > "$work/run.out" 2> "$work/run.err" &
  run_pid=$!
  # Until every follower has been driven a few times.
  for _ in $(seq 1 500); do
    ok=1
    for f in "${followers[@]}"; do
      [[ $(grep -c ",$f," "$work/commands.csv" 2>/dev/null || true) -ge 5 ]] || ok=0
    done
    [[ $ok == 1 ]] && break
    sleep 0.01
  done
  sleep "0.$(( RANDOM % 1000 ))"
  t0=$(date +%s%N)
  kill -TERM "$run_pid"
  status=0
  wait "$run_pid" || status=$?
  took_ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  (( took_ms > slowest_ms )) && slowest_ms=$took_ms
  all_stopped=1
  for f in "${followers[@]}"; do
    last=$(awk -F, -v f="$f" '$2 == f { l = $3 "," $4 } END { print l }' "$work/commands.csv")
    [[ "$last" == "0,0" ]] || all_stopped=0
  done
  kill "$sim_pid" 2>/dev/null || true
  wait "$sim_pid" 2>/dev/null || true
  sim_pid=""
  if [[ $status == 0 && $all_stopped == 1 && $took_ms -le 1000 ]]; then
    clean=$((clean + 1))
  else
    failures+=("trial $i: exit $status, ${took_ms} ms, every last command (0,0): $all_stopped")
  fi
done
for f in "${failures[@]}"; do echo "$f"; done
echo "$clean/$trials stopped cleanly (exit 0 within 1 s, every follower's last command (0,0)); slowest stop ${slowest_ms} ms"
