#!/usr/bin/env bash
# One bootstrap for everything: creates .venv (Python 3.11), installs the pinned
# requirements plus the Python package origami_rc_ros/ (editable, setup.py), then builds the
# package's messages (msg/, srv/) into .venv (tools/build_interfaces.sh). Re-running with
# nothing changed only compares two hashes and exits in well under a second.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=.venv
STAMP="$VENV/.bootstrap-hash"
IFACE_STAMP="$VENV/.interfaces-hash"
want=$(cat requirements.txt setup.py package.xml tools/bootstrap.sh | sha256sum | cut -d' ' -f1)
# The interfaces build depends on the pip environment (want), CMakeLists.txt and every file under msg/ and srv/.
want_iface=$( { echo "$want"; cat tools/build_interfaces.sh CMakeLists.txt;
                find msg srv -type f -print0 | LC_ALL=C sort -z | xargs -0 sha256sum; } \
              | sha256sum | cut -d' ' -f1)
pip_ok=0
if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$want" && -x "$VENV/bin/python" ]]; then
  pip_ok=1
  if [[ -f "$IFACE_STAMP" && "$(cat "$IFACE_STAMP")" == "$want_iface" ]]; then
    exit 0
  fi
fi
if [[ $pip_ok == 1 ]]; then
  echo "bootstrap: msg/, srv/ or CMakeLists.txt changed, rebuilding the interfaces"
  tools/build_interfaces.sh
  echo "$want_iface" > "$IFACE_STAMP"
  echo "bootstrap: done"
  exit 0
fi
PY=${PYTHON:-}
if [[ -z "$PY" ]]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY=$cand; break
    fi
  done
fi
if [[ -z "$PY" ]]; then
  echo "bootstrap: Python 3.11 is required (the ROS 2 Jazzy wheels are built for cp311); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
if [[ ! -x "$VENV/bin/python" ]]; then
  echo "bootstrap: creating $VENV with $($PY --version)"
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade "pip==26.3"
echo "bootstrap: installing pinned requirements"
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements.txt 2>&1 \
  | { grep -v "^WARNING: Location .* is ignored" || true; }
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --config-settings editable_mode=compat -e .
rm -f "$IFACE_STAMP"
echo "$want" > "$STAMP"
tools/build_interfaces.sh
echo "$want_iface" > "$IFACE_STAMP"
echo "bootstrap: done"
