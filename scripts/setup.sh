#!/usr/bin/env bash
# Installs what the test suite needs on a fresh machine; idempotent, so a second run only checks.
# Called by scripts/test.sh (the README's test command) and so by .ci/run.
#
#   - rustup: rustfmt, clippy and the thumbv7em-none-eabihf target (rust-toolchain.toml names
#     them, but not every rustup installs them on its own);
#   - Debian: qemu-system-arm for the processor-in-the-loop test (apt-get, as root or with sudo);
#   - nightly and cargo-fuzz for the bounded fuzz stage.
# Set VLCA_SETUP=0 to skip it (for a machine that is already set up and has no network).
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "${VLCA_SETUP:-1}" = 0 ]; then
  echo "setup: skipped (VLCA_SETUP=0)"
  exit 0
fi

rustup component add rustfmt clippy
rustup target add thumbv7em-none-eabihf

if ! command -v qemu-system-arm >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ]; then
    sudo=()
  elif command -v sudo >/dev/null 2>&1; then
    sudo=(sudo)
  else
    echo "setup: qemu-system-arm is missing and neither root nor sudo is available;" >&2
    echo "       install the Debian package qemu-system-arm, then rerun." >&2
    exit 1
  fi
  "${sudo[@]}" apt-get update -q
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q qemu-system-arm
fi

rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  cargo install cargo-fuzz --locked
fi
