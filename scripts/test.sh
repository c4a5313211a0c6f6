#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI) and, when the
# Python package is installed in the active environment, the Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --locked
if [ -d python/tests ]; then
  python -m pytest -q python/tests
fi
