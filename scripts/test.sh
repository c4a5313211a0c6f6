#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI) and, when the
# Python package is installed in the active environment, the Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
# The PyO3 glue crate links against libpython only inside an interpreter; it is tested
# through the installed package by pytest below.
cargo test --workspace --exclude raysplit-py --locked
if [ -d python/tests ]; then
  python -m pytest -q python/tests
fi
