#!/usr/bin/env bash
# Installs what labrun needs on a Debian or Ubuntu machine that has Rust, builds labrun, and
# runs the main job: protocols/dna_extraction.proto. Safe to run again: it installs only
# what is missing. Uses sudo only when not root.
set -euo pipefail
cd "$(dirname "$0")/.."

# A CI run builds once from a clean clone: incremental caches would only cost disk (GBs).
if [ "${CI:-}" = "true" ]; then export CARGO_INCREMENTAL=0; fi

# System packages: a C toolchain and pkg-config for the crates that build C, OpenCV (the
# `opencv` crate binds the system's libopencv-dev, 4.6 on Debian 12) and libclang, which the
# `opencv` crate uses to generate its bindings; Chromium and its WebDriver, for the tests
# of `labrun serve`'s page in a real browser (tests/browser.rs); protoc, which compiles the
# SiLA 2 protobuf (build.rs); xmllint, which checks the feature definitions against the SiLA
# schema, and Python's venv, for the SiLA 2 test clients (tests/sila.rs).
packages=(build-essential pkg-config libopencv-dev clang libclang-dev chromium chromium-driver
          protobuf-compiler libxml2-utils python3-venv)

if command -v dpkg-query >/dev/null 2>&1; then
  missing=()
  for p in "${packages[@]}"; do
    # Ubuntu ships Chromium and its driver under other names: either will do.
    case "$p" in
      chromium) command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 && continue ;;
      chromium-driver) command -v chromedriver >/dev/null 2>&1 && continue ;;
    esac
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    sudo=""
    if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
    $sudo apt-get update -qq
    if ! apt-cache show chromium >/dev/null 2>&1; then
      renamed=()
      for p in "${missing[@]}"; do
        case "$p" in
          chromium) renamed+=(chromium-browser) ;;
          chromium-driver) renamed+=(chromium-chromedriver) ;;
          *) renamed+=("$p") ;;
        esac
      done
      missing=("${renamed[@]}")
    fi
    echo "setup: installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
else
  echo "setup: not a Debian-family system; make sure these are installed: ${packages[*]}" >&2
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: Rust is not installed; install it with rustup (https://rustup.rs), then run this again" >&2
  exit 1
fi

# The SiLA 2 tests' clients, two independent implementations from PyPI, in a virtualenv of
# their own (tests/sila.rs finds it here).
venv=target/sila-venv
if ! "$venv/bin/python" -c "import sila2, sila, lxml, cryptography" >/dev/null 2>&1; then
  echo "setup: installing the SiLA 2 test clients (sila2, unitelabs-sila, and cryptography to read certificates) into $venv"
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check sila2==0.14.0 unitelabs-sila==0.13.0 cryptography==51.0.1
fi

# The dev profile: labrun and its dependencies optimised at level 1 (Cargo.toml), fast
# enough for a bench, and the very build the tests use, so the second Quick start command
# builds only the tests. `cargo build --release` gives the fully optimised binary.
cargo build --locked
./target/debug/labrun protocols/dna_extraction.proto
