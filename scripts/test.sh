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
# The API's documentation: no link to an item the library does not export.
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --locked

# The compile core on its own: the language, plan, codegen and guard tests build and pass
# with no default feature, so without OpenCV, a serial port, a network or a pty.
# (Its lints are those of the default build, which clippy checks above: a clippy pass of
# its own re-checked every dependency under other features, over two minutes of the CI
# budget, for the few lines behind a feature gate.)
cargo test --no-default-features --all-targets --locked
if cargo tree --no-default-features --edges normal --prefix none --locked \
  | grep -E '^(opencv|serialport|nix|ureq|tiny_http|tonic|tokio|prost) ' >/dev/null; then
  echo "test: the compile core depends on a runtime crate:" >&2
  cargo tree --no-default-features --edges normal --prefix none --locked \
    | grep -E '^(opencv|serialport|nix|ureq|tiny_http|tonic|tokio|prost) ' >&2
  exit 1
fi
