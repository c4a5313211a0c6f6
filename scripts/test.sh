#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI) and, when the
# Python package is installed in the active environment, the Python tests.
set -euo pipefail
cd "$(dirname "$0")/.."
# The PyO3 glue crate links against libpython only inside an interpreter; it is tested
# through the installed package by pytest below.
cargo test --workspace --exclude raysplit-py --locked
if [ -d python/tests ]; then
  # The Python tests need only the installed package (and the CLI binary built above): run them
  # with no Rust toolchain on PATH, as a user of the wheel has it.
  no_cargo=$(printf '%s' "$PATH" | tr ':' '\n' | while read -r d; do [ -x "$d/cargo" ] || printf '%s:' "$d"; done)
  PATH="${no_cargo%:}" python -m pytest -q python/tests
fi
