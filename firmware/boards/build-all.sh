#!/usr/bin/env bash
# Builds every board image (each board crate is its own workspace with its own target dir),
# seals it (length + CRC into the image header), prints flash and RAM use as a markdown table,
# and fails if an image does not fit its flash (the ACTIVE partition behind a bootloader) or
# RAM. A board with a bootloader crate (<board>-boot) gets its bootloader built and checked
# against the BOOTLOADER partition too (docs/flashing.md, "Partition maps").
#
#   firmware/boards/build-all.sh            # all boards
#   BOARDS="qemu" firmware/boards/build-all.sh
#   BOARDS_LINT=0 firmware/boards/build-all.sh   # skip clippy on the shared glue
#
# Target directories: ${BOARDS_TARGET_PREFIX}<crate> (default: target/boards/<crate> of the checkout).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd -P)"
boards="${BOARDS:-qemu b-g431b-esc1 stm32g474}"

chip_of() {
  case "$1" in
    qemu) echo mps2-an386 ;;
    b-g431b-esc1) echo stm32g431cb ;;
    stm32g474) echo stm32g474re ;;
    *) echo "unknown board $1" >&2; return 1 ;;
  esac
}

# The host-side tool, built in the main workspace.
tool_target="${CARGO_TARGET_DIR:-$root/target}"
# (The dev profile: `cargo test --workspace` has built its dependencies already.)
(cd "$root" && cargo build -q -p vlca-pil --bin vlca-board-image)
tool="$tool_target/debug/vlca-board-image"

# Reproducible sizes, so that docs/performance.md can quote them exactly:
# - The images carry source paths (panic locations): remapping the sources, the checkout (the
#   target dirs, whose generated sources the HALs include) and the cargo home takes them out.
# - Cargo names each path dependency outside the building workspace (the core, the protocol,
#   the glue) by a hash of its absolute path, and that hash orders the linked code: the G474
#   image differed by 8 bytes between two checkouts of one commit. So the boards are built
#   from a copy of the sources at one fixed path, the same in every checkout and on every
#   machine, under a lock; the target dirs stay in the checkout.
# A size then depends only on the sources, the lockfiles and the toolchain.
src="/tmp/vlca-boards-src"
exec 9>"$src.lock"
flock 9
rm -rf "$src"
mkdir -p "$src"
# What the board workspaces read: their own crates and path dependencies, the root manifest
# (workspace inheritance), the lockfile and the toolchain file.
tar -C "$root" -cf - --exclude='target' --exclude='*.elf' \
  firmware protocol Cargo.toml Cargo.lock rust-toolchain.toml | tar -C "$src" -xf -
cargo_home="${CARGO_HOME:-$HOME/.cargo}"
remap=(--config "target.thumbv7em-none-eabihf.rustflags=[\"--remap-path-prefix=$src=.\", \"--remap-path-prefix=$root=.\", \"--remap-path-prefix=$cargo_home=/cargo\"]")
# Board target dirs in the checkout's target dir: the QEMU harness builds its image from the
# checkout itself (`vlca_pil::qemu`), into the board's own target dir.
boards_target="${CARGO_TARGET_DIR:-$root/target}/boards"

rows=()
for b in $boards; do
  chip="$(chip_of "$b")"
  target_dir="${BOARDS_TARGET_PREFIX:+${BOARDS_TARGET_PREFIX}$b}"
  target_dir="${target_dir:-$boards_target/$b}"
  echo "==> building $b ($chip)" >&2
  (cd "$src/firmware/boards/$b" && env -u RUSTFLAGS CARGO_TARGET_DIR="$target_dir" cargo build --release -q "${remap[@]}")
  elf="$target_dir/thumbv7em-none-eabihf/release/vlca-board-$b"
  sealed="$here/$b/vlca-board-$b.elf"
  "$tool" seal "$elf" --chip "$chip" -o "$sealed" >&2
  row="$("$tool" size "$sealed" --chip "$chip" --name "$b")"
  rows+=("$row")
  if [[ -d "$here/$b-boot" ]]; then
    boot_target="${BOARDS_TARGET_PREFIX:+${BOARDS_TARGET_PREFIX}$b-boot}"
    boot_target="${boot_target:-$boards_target/$b-boot}"
    echo "==> building $b-boot ($chip bootloader)" >&2
    (cd "$src/firmware/boards/$b-boot" && env -u RUSTFLAGS CARGO_TARGET_DIR="$boot_target" cargo build --release -q "${remap[@]}")
    row="$("$tool" size "$boot_target/thumbv7em-none-eabihf/release/vlca-boot-$b" --chip "$chip" \
      --name "$b-boot" --bootloader)"
    rows+=("$row")
  fi
done

# Clippy on the shared STM32G4 glue. It is a path dependency of the board crates, and clippy in a
# board workspace lints only that workspace's members, so it is linted here on its own, once per
# board that builds it: with that board's lockfile (a temporary copy), target dir and features
# (the G474 with the update over the bus, `update`), whose dependencies are built already.
lint_glue() {
  local board="$1" features="$2"
  echo "==> clippy on stm32g4-glue ($board: $features)" >&2
  local glue="$src/firmware/boards/stm32g4-glue"
  local target="${BOARDS_TARGET_PREFIX:+${BOARDS_TARGET_PREFIX}$board}"
  target="${target:-$boards_target/$board}"
  cp "$src/firmware/boards/$board/Cargo.lock" "$glue/Cargo.lock"
  (cd "$glue" && env -u RUSTFLAGS CARGO_TARGET_DIR="$target" cargo clippy -q --release "${remap[@]}" \
    --target thumbv7em-none-eabihf --features "$features" -- -D warnings)
  rm -f "$glue/Cargo.lock"
}
if [[ "${BOARDS_LINT:-1}" == 1 ]]; then
  if [[ " $boards " == *" b-g431b-esc1 "* ]]; then
    lint_glue b-g431b-esc1 embassy-stm32/stm32g431cb
  fi
  if [[ " $boards " == *" stm32g474 "* ]]; then
    lint_glue stm32g474 update,embassy-stm32/stm32g474re,embassy-stm32/dual-bank
  fi
fi

echo "| image | chip | flash B | flash limit B | flash % | static RAM B | RAM limit B | RAM % |"
echo "|---|---|---|---|---|---|---|---|"
printf '%s\n' "${rows[@]}"
