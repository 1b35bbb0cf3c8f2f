#!/usr/bin/env bash
# The single entry point for the whole test suite (README: "Run the tests").
# Later stages (Python, QEMU, fuzz) are added here, never in .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."

# Each stage prints the seconds since the suite started, so a slow run says where its time went.
suite_start=$SECONDS
stage() { printf '\n==> [%4d s] %s\n' "$((SECONDS - suite_start))" "$*"; }

stage "prerequisites (scripts/setup.sh)"
bash scripts/setup.sh

stage "python venv (.venv)"
bash scripts/venv.sh
export VIRTUAL_ENV="$PWD/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"

stage "cargo fmt --check"
cargo fmt --all -- --check

# The host's optional live Foxglove view (feature `foxglove`, docs/host.md "Live in Foxglove") and
# ROS 2 bridge (feature `zenoh`, docs/ros2.md) are on in every host build below: one feature set,
# so their dependencies (and the proc macros whose features they widen) are built once, not once
# per set. The workspace's clippy and tests cover the bridge's code and unit tests with it.
host_features="--features vlca-host/foxglove,vlca-host/zenoh"

stage "cargo clippy --all-targets -- -D warnings"
cargo clippy --workspace --all-targets $host_features -- -D warnings

stage "no_std crates build for thumbv7em-none-eabihf"
for crate in vlca-protocol vlca-firmware; do
  cargo build -p "$crate" --target thumbv7em-none-eabihf --release
done

stage "cargo test --workspace"
cargo test --workspace $host_features

stage "python package: pip install ./host/python, then pytest host/python/tests"
# A normal PEP 517 build: pip fetches maturin from the package index into an isolated env.
python -m pip install --quiet ./host/python
# The tests that talk to `vlca sim` use this binary and must not skip here; with the live view
# (host/python/tests/test_foxglove.py) and the Zenoh bridge (test_ros2_bridge.py, docs/ros2.md).
# The binary `cargo test --workspace` built for the host's integration tests, with the same
# features: a `cargo build -p vlca-host` would resolve another feature set and rebuild about 50
# of its dependencies. Built here only if that stage left none.
vlca_bin="${CARGO_TARGET_DIR:-$PWD/target}/debug/vlca"
[[ -x "$vlca_bin" ]] || cargo build -p vlca-host --bin vlca $host_features
VLCA_BIN="$vlca_bin" VLCA_REQUIRE_SIM=1 python -m pytest host/python/tests -q

stage "boards: every image builds, is sealed and fits its chip; QEMU processor in the loop"
# Board crates are their own workspaces (docs/flashing.md); the script fails if an image does
# not fit (G431: 128 KiB flash, 32 KiB RAM). The PIL test boots the core in qemu-system-arm.
cargo build -p vlca-image --target thumbv7em-none-eabihf --release
cargo build -p vlca-link --target thumbv7em-none-eabihf --release
# The size table is deterministic (build-all.sh remaps the checkout's path out of the images), so
# docs/performance.md must quote it exactly.
sizes="${CARGO_TARGET_DIR:-$PWD/target}/build-all-sizes.md"
firmware/boards/build-all.sh | tee "$sizes"
# (The binary `cargo test --workspace` built: a `cargo run -p vlca-tests` would resolve another
# feature set and rebuild its dependencies.)
"${CARGO_TARGET_DIR:-$PWD/target}/debug/performance-report" --check --only sizes --sizes-from "$sizes"
cargo test -p vlca-pil --test pil -- --ignored --nocapture

stage "fuzz: every cargo-fuzz target (bounded, ${VLCA_FUZZ_SECONDS:-20} s each)"
bash scripts/fuzz.sh "${VLCA_FUZZ_SECONDS:-20}"

echo
echo "all stages passed in $((SECONDS - suite_start)) s"
