#!/usr/bin/env bash
# The Python side of roundup (crates/py): creates a fresh virtual environment (.venv, or
# VENV=dir), builds the abi3 wheel with maturin (target/wheels/), installs it there with its
# dependencies, and runs the pytest suite (crates/py/tests): PettingZoo's API, seed and
# max-cycles tests on every registered roundup scenario, the CLI-equality check and the
# vector env. `scripts/python.sh --no-test` stops after installing.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${VENV:-.venv}
python=${PYTHON:-python3}
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/pip" install -q --upgrade pip
"$venv/bin/pip" install -q "maturin>=1.5,<2" pytest "pettingzoo>=1.24" "gymnasium>=0.29" numpy
# marl-eval (id-marl-eval 0.0.4) pins pandas==1.4.4, which has no wheel for Python >= 3.11;
# its data processing needs only numpy and colorama, so it is installed without its pins.
"$venv/bin/pip" install -q --no-deps "id-marl-eval==0.0.4" colorama
rm -rf target/wheels
"$venv/bin/maturin" build --release -q -m crates/py/Cargo.toml -o target/wheels
"$venv/bin/pip" install -q target/wheels/roundup-*.whl
"$venv/bin/python" -c "import roundup; print('roundup', roundup.__version__, 'with', len(roundup.scenarios()), 'scenarios')"
[ "${1:-}" = "--no-test" ] && exit 0
# The CLI-equality test runs the CLI: ROUNDUP_BIN, else the release or the debug binary
# already built (cargo test builds the debug one), else a debug build now.
bin=${ROUNDUP_BIN:-}
if [ -z "$bin" ]; then
  for b in target/release/roundup target/debug/roundup; do [ -x "$b" ] && { bin=$b; break; }; done
fi
[ -n "$bin" ] || { cargo build -q -p roundup; bin=target/debug/roundup; }
ROUNDUP_BIN=$bin "$venv/bin/python" -m pytest -q crates/py/tests
