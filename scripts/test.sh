#!/usr/bin/env bash
# Runs every check and test: formatting, clippy, unit, integration, property and snapshot
# tests, and the benchmarks once each in test mode.
set -euo pipefail
cd "$(dirname "$0")/.."

# A CI run builds once from a clean clone: incremental caches would only cost disk (GBs).
if [ "${CI:-}" = "true" ]; then export CARGO_INCREMENTAL=0; fi

cargo fmt --check
cargo clippy --all-targets --locked -- -D warnings
cargo test --all-targets --locked
cargo test --doc --locked
