#!/usr/bin/env bash
# Install the least-squares peer (numpy + scipy, pinned) into its own virtual environment.
#
#   bench/peer/install.sh            # venv at ${MESHTWIN_PEER_VENV:-/var/cache/meshtwin/peer-venv}
#
# Idempotent: when the venv already holds the pinned versions it only prints the python path.
# Prints the venv's python path as its last line of standard output; messages go to stderr.
# PYTHON picks the interpreter that creates the venv (default: python3; CPython 3.11+).
set -euo pipefail

NUMPY_VERSION=2.4.6
SCIPY_VERSION=1.17.1

VENV="${MESHTWIN_PEER_VENV:-/var/cache/meshtwin/peer-venv}"
PY="$VENV/bin/python"
BASE_PYTHON="${PYTHON:-python3}"

die() { echo "bench/peer/install.sh: error: $*" >&2; exit 1; }

have_pins() {
    [ -x "$PY" ] || return 1
    "$PY" - "$NUMPY_VERSION" "$SCIPY_VERSION" <<'PYEOF' >/dev/null 2>&1
import sys
import numpy, scipy
sys.exit(0 if (numpy.__version__, scipy.__version__) == (sys.argv[1], sys.argv[2]) else 1)
PYEOF
}

if have_pins; then
    echo "$PY"
    exit 0
fi

command -v "$BASE_PYTHON" >/dev/null 2>&1 || die "no '$BASE_PYTHON' on PATH (set PYTHON to a CPython 3.11+ interpreter)"
"$BASE_PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || die "'$BASE_PYTHON' is $("$BASE_PYTHON" -V 2>&1); numpy $NUMPY_VERSION and scipy $SCIPY_VERSION need CPython 3.11 or newer"

if [ ! -x "$PY" ]; then
    echo "creating virtual environment at $VENV" >&2
    mkdir -p "$(dirname "$VENV")" || die "cannot create $(dirname "$VENV")"
    "$BASE_PYTHON" -m venv "$VENV" || die "'$BASE_PYTHON -m venv $VENV' failed (is the venv module installed? Debian: apt-get install python3-venv)"
fi

echo "installing numpy==$NUMPY_VERSION scipy==$SCIPY_VERSION into $VENV" >&2
if ! "$PY" -m pip install --quiet --disable-pip-version-check --only-binary=:all: \
        "numpy==$NUMPY_VERSION" "scipy==$SCIPY_VERSION" >&2; then
    die "pip could not install numpy==$NUMPY_VERSION scipy==$SCIPY_VERSION into $VENV (no network to the package index, or no wheel for $("$PY" -V 2>&1) on this platform); see pip's message above"
fi

have_pins || die "installed, but $PY does not import numpy $NUMPY_VERSION and scipy $SCIPY_VERSION"
echo "$PY"
