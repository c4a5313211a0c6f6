#!/usr/bin/env bash
# Before/after timings of two `raysplit` binaries, side by side in one run: each scene is
# rendered by both, interleaved, RUNS times (default 5), and the fastest time of each is kept
# (this machine is noisy; the minimum is the most repeatable statistic). Prints a markdown table.
#
#   bench/bench-compare.sh OLD_BINARY NEW_BINARY [THREADS]
#
# Build the old binary from an earlier commit with e.g.
#   git worktree add /tmp/old REV && cargo build --release -p raysplit-cli --manifest-path /tmp/old/Cargo.toml
# The CT and MRI rows need the scans beside the checkout (as bench/scenes/ct_head.json and
# bench/scenes/mri_colin27.json name them); a row whose scan is missing reads "(failed)".
set -euo pipefail
cd "$(dirname "$0")/.."
old=$1
new=$2
threads=${3:-1}
runs=${RUNS:-5}

# name | scene | extra arguments
scenes=(
  "Marschner–Lobb 128³ → 512², peaks 0.002, split adaptive 1e-3|bench/scenes/marschner_lobb_narrow.json|"
  "Marschner–Lobb 128³ → 512², peaks 0.05, split adaptive 1e-3|examples/marschner_lobb.json|"
  "Marschner–Lobb 128³ → 512², peaks 0.002, split f32|bench/scenes/marschner_lobb_narrow.json|--precision f32"
  "CT head → 960×540, split adaptive 1e-3|bench/scenes/ct_head.json|--size 960x540"
  "CT head → 512², split adaptive 1e-3|bench/scenes/ct_head.json|--size 512x512"
  "Colin27 MRI 1 mm → 512², split adaptive 1e-3|bench/scenes/mri_colin27.json|--size 512x512"
  "Marschner–Lobb 128³ → 512², peaks 0.002, split shaded|bench/scenes/marschner_lobb_narrow.json|--shading"
  "CT head → 512², split shaded|bench/scenes/ct_head.json|--size 512x512 --shading"
)

seconds() { # binary scene args...
  local bin=$1 scene=$2 line
  shift 2
  if line=$("$bin" render "$scene" --threads "$threads" -q --timing-json -o "${TMPDIR:-/tmp}/bench-compare.npy" "$@" 2>/dev/null); then
    python3 -c 'import json, sys; print(json.loads(sys.stdin.read())["seconds"])' <<<"$line"
  else # a binary from before --timing-json: read the human line
    "$bin" render "$scene" --threads "$threads" -q -o "${TMPDIR:-/tmp}/bench-compare.npy" "$@" 2>&1 |
      sed -n 's/.* in \([0-9.]*\) s .*/\1/p'
  fi
}

unit=threads
[ "$threads" = 1 ] && unit=thread
echo "| scene ($threads $unit, fastest of $runs) | before (s) | after (s) | speed-up |"
echo "|---|---|---|---|"
for row in "${scenes[@]}"; do
  IFS='|' read -r name scene extra <<<"$row"
  [ -f "$scene" ] || continue
  # shellcheck disable=SC2206
  args=($extra)
  best_old=1e9
  best_new=1e9
  for _ in $(seq "$runs"); do
    t=$(seconds "$old" "$scene" ${args[@]+"${args[@]}"}) || t=""
    [ -n "$t" ] || { echo "| $name | (failed) | | |"; continue 2; }
    best_old=$(awk -v a="$best_old" -v b="$t" 'BEGIN { print (b < a) ? b : a }')
    t=$(seconds "$new" "$scene" ${args[@]+"${args[@]}"})
    best_new=$(awk -v a="$best_new" -v b="$t" 'BEGIN { print (b < a) ? b : a }')
  done
  awk -v n="$name" -v a="$best_old" -v b="$best_new" 'BEGIN { printf "| %s | %.3f | %.3f | %.2f× |\n", n, a, b, a / b }'
done
