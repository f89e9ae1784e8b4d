#!/usr/bin/env bash
# The test command (README, and .ci/run): installs what the tests need, then fmt, clippy and every test.
# Run from anywhere as `bash tests/run.sh`; extra arguments go to `cargo test` (e.g. `--test cli`).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

if ! command -v cargo >/dev/null 2>&1; then
  echo "tests/run.sh: cargo is required (a Rust toolchain: rustup, or Debian's cargo)" >&2
  exit 1
fi
cargo --version

# Root runs apt-get itself; anyone else needs sudo.
as_root() {
  if [ "$(id -u)" -eq 0 ]; then
    "$@"
  elif command -v sudo >/dev/null 2>&1; then
    sudo "$@"
  else
    echo "tests/run.sh: need root or sudo to run: $*" >&2
    exit 1
  fi
}

# What the process-level tests drive, from Debian's packages: headless Chromium
# (tests/replay_browser.rs, tests/live_browser.rs), tmux (tests/drive.rs, tests/service_ops.rs),
# `ip netns` (tests/supervise_netns.rs, which also needs root) and systemd-analyze
# (tests/systemd.rs verifies docs/convoy.service).
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v tmux >/dev/null 2>&1 || missing+=(tmux)
command -v ip >/dev/null 2>&1 || missing+=(iproute2)
command -v systemd-analyze >/dev/null 2>&1 || missing+=(systemd)
if [ "${#missing[@]}" -gt 0 ]; then
  echo "tests/run.sh: installing Debian's ${missing[*]} for the process-level tests"
  as_root apt-get update
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y "${missing[@]}"
fi

# rustfmt and clippy come with rustup's default profile; add them where they are missing.
for tool in rustfmt clippy; do
  if ! cargo "${tool/rustfmt/fmt}" --version >/dev/null 2>&1; then
    if command -v rustup >/dev/null 2>&1; then
      rustup component add "$tool"
    else
      echo "tests/run.sh: cargo $tool is missing and there is no rustup to add it" >&2
      exit 1
    fi
  fi
done

cargo fmt --check
cargo clippy --all-targets --quiet -- -D warnings
cargo test "$@"
