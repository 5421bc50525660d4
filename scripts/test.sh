#!/usr/bin/env bash
# The test command of the README: sets up what the tests need, then runs the whole suite.
# - a Python venv (.venv) with the packages of the cross-checks (NumPy, SciPy, scikit-learn,
#   TensorBoard's own event reader);
# - every test of the workspace, built once in the release profile.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${ORIGAMI_VENV:-.venv}
PY_PACKAGES=(numpy scipy scikit-learn tensorboard feetech-servo-sdk pyserial)
CONSTRAINTS=scripts/python-constraints.txt
# The venv is reused as it is only when set up from these packages and constraints (a stamp
# inside it); otherwise pip brings it to them (an ORIGAMI_VENV of one's own keeps its other
# packages).
STAMP="$(cat "$CONSTRAINTS"; echo "${PY_PACKAGES[*]}")"
STAMP_FILE="$VENV/.origami-test-stamp"
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$STAMP_FILE" 2>/dev/null)" != "$STAMP" ] \
  || ! "$VENV/bin/python" -c 'import numpy, scipy, sklearn, tensorboard, scservo_sdk, serial' 2>/dev/null; then
  echo "== setting up the Python venv $VENV (${PY_PACKAGES[*]}, constrained by $CONSTRAINTS)"
  [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -c "$CONSTRAINTS" "${PY_PACKAGES[@]}"
  printf '%s' "$STAMP" > "$STAMP_FILE"
fi
export ORIGAMI_PYTHON="$(cd "$VENV" && pwd)/bin/python"
export ORIGAMI_REQUIRE_PYTHON=1

# The renderer's tests need a Vulkan driver: Debian's lavapipe (software Vulkan) where none is.
if ! ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "== installing mesa-vulkan-drivers (lavapipe) for the renderer's tests"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers) >/dev/null 2>&1 \
      || echo "could not install mesa-vulkan-drivers: the renderer's tests will skip without an adapter"
  else
    echo "note: without a Vulkan driver the renderer's tests skip; install one: sudo apt-get install mesa-vulkan-drivers"
  fi
fi
if ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then export ORIGAMI_REQUIRE_GPU=1; fi
# lavapipe draws on the calling thread: faster for the tests' small frames on 2 cores
# (origami_sim::render::prefer_inline_software_rasterizer, which the binaries apply).
export LP_NUM_THREADS="${LP_NUM_THREADS:-0}"

echo "== cargo test (release)"
cargo test --release --workspace --all-targets "$@"

# The GPU backends of origami-rl only compile here (no GPU in CI); their own target directory
# keeps burn's wgpu feature set from rebuilding the main tree (STACK.md). CUDA is loaded at run
# time (cudarc's dynamic loading: no toolkit needed), but cubecl-cuda 0.11 pulls cubecl-llvm,
# whose build script (tracel-llvm-bundler) downloads a prebuilt LLVM from outside the package
# registries; DOCS_RS=1 is that script's documented switch to skip it, harmless for a check
# (nothing is linked). A real CUDA build needs that download once.
echo "== cargo check origami-rl --features wgpu,cuda"
DOCS_RS=1 CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}/gpu-check" cargo check -p origami-rl --features wgpu,cuda
