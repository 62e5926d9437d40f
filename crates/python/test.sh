#!/usr/bin/env bash
# The Python package's tests, in a fresh virtual environment: installs the
# package (`pip install ./crates/python`, which fetches maturin itself) and
# its test dependencies (pytest, hmmlearn 0.3.3), builds the `supportive`
# command that some tests run, and runs pytest. Nothing needs to be
# installed by hand first. VENV overrides where the environment goes.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="${VENV:-$root/target/python-venv}"
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet "$root/crates/python[test]"
cargo build --quiet -p supportive-cli
cd "$root"
SUPPORTIVE_BIN="$root/target/debug/supportive" "$venv/bin/python" -m pytest "$root/crates/python/tests" -q
