#!/usr/bin/env bash
# Formatting and lint checks (what .ci/run checks before the tests).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
if [ -d python ] && command -v ruff >/dev/null 2>&1; then
  ruff check python examples scripts bench
  ruff format --check python examples scripts bench
fi
