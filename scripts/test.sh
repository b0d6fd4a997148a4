#!/usr/bin/env bash
# Runs every check and test: formatting, clippy, unit, integration, property and snapshot
# tests, and the benchmarks once each in test mode.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo fmt --check
cargo clippy --all-targets --locked -- -D warnings
cargo test --all-targets --locked
cargo test --doc --locked
