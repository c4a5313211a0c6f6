#!/usr/bin/env bash
# The GPU backend on a real GPU, prepared here and run on a machine that has the GPU but no
# Rust toolchain and no package registries.
#
#   scripts/gpu-check.sh build [DIR]   # here: builds the CLI and the GPU test binaries in
#                                      # release mode and bundles them with the Vulkan loader,
#                                      # the test fixtures and the CT head into DIR
#                                      # (default target/gpu-check)
#   scripts/gpu-check.sh run [DIR]     # there: the parity tests on the GPU, then
#                                      # `raysplit bench --gpu` (Marschner–Lobb 128³ → 512²,
#                                      # CT head → 1920×1080, GPU beside CPU); prints one table
#                                      # and writes it to $OUT (or DIR) as gpu-bench.{md,json}
#
# The run takes about 2–5 minutes on one GPU with 16 CPU cores (the CPU reference images are
# the slow part). Only the NVIDIA driver is needed there: if it ships no Vulkan ICD file, one
# is written for its libGLX_nvidia.so.0.
set -euo pipefail
mode="${1:-}"
root="$(cd "$(dirname "$0")/.." && pwd)"
dir="${2:-$root/target/gpu-check}"

build() {
  cd "$root"
  mkdir -p "$dir/bin" "$dir/lib" "$dir/fixtures" "$dir/data"
  cargo build --release --locked -p raysplit-cli
  cp target/release/raysplit "$dir/bin/"
  # The test binaries' paths come from cargo's JSON messages.
  cargo test --release --locked -p raysplit-gpu --no-run --message-format=json \
    | python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["target"]["name"], m["executable"])
' | while read -r name exe; do cp "$exe" "$dir/bin/test-$name"; done
  strip "$dir"/bin/* 2>/dev/null || true
  loader="$(ldconfig -p | awk '/libvulkan\.so\.1 .*x86-64/ {print $NF; exit}')"
  if [ -z "$loader" ]; then
    echo "no Vulkan loader here: apt-get install libvulkan1" >&2
    exit 1
  fi
  cp -L "$loader" "$dir/lib/libvulkan.so.1"
  cp tests/fixtures/*.nrrd tests/fixtures/*.nii.gz "$dir/fixtures/"
  ct="${RAYSPLIT_CT:-$root/../shared/data/ct-head.nrrd}"
  if [ -f "$ct" ]; then
    cp "$ct" "$dir/data/ct-head.nrrd"
  else
    echo "warning: $ct not found (set RAYSPLIT_CT): the CT rows will be skipped" >&2
  fi
  cp "$0" "$dir/gpu-check.sh"
  echo "newest glibc symbol the binaries need:" \
    "$(objdump -T "$dir"/bin/* 2>/dev/null | grep -o 'GLIBC_[0-9.]*' | sort -uV | tail -1)"
  du -sh "$dir"
}

# Whether a shared library is installed (ldconfig may be outside PATH there).
has_lib() {
  { ldconfig -p 2>/dev/null || /sbin/ldconfig -p 2>/dev/null; } | grep -q "$1" ||
    ls /usr/lib/x86_64-linux-gnu/"$1"* /usr/lib64/"$1"* /usr/lib/"$1"* >/dev/null 2>&1
}

run() {
  export LD_LIBRARY_PATH="$dir/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
  # Vulkan on NVIDIA: the driver's ICD file, or one written for the driver's library.
  icd="${VK_ICD_FILENAMES:-}"  # set by hand to try the run elsewhere (e.g. on lavapipe)
  for f in /usr/share/vulkan/icd.d/nvidia_icd*.json /etc/vulkan/icd.d/nvidia_icd*.json; do
    [ -z "$icd" ] && [ -f "$f" ] && icd="$f"
  done
  if [ -z "$icd" ]; then
    if has_lib libGLX_nvidia.so.0; then
      icd="$dir/nvidia_icd.json"
      printf '{"file_format_version": "1.0.0", "ICD": {"library_path": "libGLX_nvidia.so.0", "api_version": "1.3.0"}}\n' >"$icd"
    else
      echo "no NVIDIA Vulkan driver (no nvidia_icd.json, no libGLX_nvidia.so.0): the GPU is not reachable through Vulkan" >&2
      nvidia-smi -L 2>/dev/null || true
      exit 2
    fi
  fi
  export VK_ICD_FILENAMES="$icd" VK_DRIVER_FILES="$icd"
  echo "Vulkan ICD: $icd"
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null || true
  export RAYSPLIT_REQUIRE_GPU=1 RAYSPLIT_FIXTURES="$dir/fixtures" RAYSPLIT_DATA="$dir/data"
  for t in "$dir"/bin/test-*; do
    echo "== $(basename "$t")"
    timeout 120 "$t" --test-threads 1 -q
  done
  out="${OUT:-$dir}"
  ct_args=()
  [ -f "$dir/data/ct-head.nrrd" ] && ct_args=(--ct "$dir/data/ct-head.nrrd")
  echo "== raysplit bench --gpu"
  timeout 420 "$dir/bin/raysplit" bench --gpu ${ct_args[@]+"${ct_args[@]}"} --out "$out"
}

case "$mode" in
  build) build ;;
  run) run ;;
  *)
    echo "usage: $0 build|run [DIR]" >&2
    exit 64
    ;;
esac
