#!/usr/bin/env bash
# Installs the independent readers that the export tests validate against, into
# ${MESHTWIN_VALIDATORS:-/var/cache/meshtwin/validators}:
#   venv/  a Python venv with OpenCASCADE (cadquery-ocp-novtk), numpy-stl and trimesh
#   npm/   an npm prefix with the Khronos glTF validator (gltf-validator)
#   rerun/ a Python venv with rerun-sdk 0.36.3, whose `rerun rrd verify` checks the
#          recordings the Rerun view writes (the viewer reads its own minor version)
# Idempotent: a part whose marker file exists is skipped (bump the marker names when the
# pinned versions change). Versions are pinned so that a
# re-run installs the same readers.
set -euo pipefail

DIR="${MESHTWIN_VALIDATORS:-/var/cache/meshtwin/validators}"
PY_PACKAGES=(cadquery-ocp-novtk==8.0.1.1.0 numpy-stl==4.1.1 trimesh==5.2.0 numpy==2.4.6)
NPM_PACKAGES=(gltf-validator@2.0.0-dev.3.10)
PY_MARK="$DIR/venv/.installed-v1"
NPM_MARK="$DIR/npm/.installed-v1"
RERUN_PACKAGES=(rerun-sdk==0.36.3)
RERUN_MARK="$DIR/rerun/.installed-v1"

mkdir -p "$DIR"
start=$(date +%s)

if [[ -f "$PY_MARK" ]]; then
    echo "validators: Python venv already installed at $DIR/venv"
else
    python=$(command -v python3 || true)
    [[ -n "$python" ]] || { echo "validators: python3 is required" >&2; exit 1; }
    rm -rf "$DIR/venv"
    "$python" -m venv "$DIR/venv"
    "$DIR/venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-input \
        "${PY_PACKAGES[@]}"
    "$DIR/venv/bin/python" -c "import OCP, stl, trimesh; print('validators: OCP, numpy-stl, trimesh import')"
    touch "$PY_MARK"
fi

if [[ -f "$NPM_MARK" ]]; then
    echo "validators: npm prefix already installed at $DIR/npm"
else
    command -v npm >/dev/null || { echo "validators: npm is required" >&2; exit 1; }
    rm -rf "$DIR/npm"
    mkdir -p "$DIR/npm"
    npm install --prefix "$DIR/npm" --no-audit --no-fund --loglevel=error "${NPM_PACKAGES[@]}"
    node -e "require('$DIR/npm/node_modules/gltf-validator'); console.log('validators: gltf-validator loads')"
    touch "$NPM_MARK"
fi

if [[ -f "$RERUN_MARK" ]]; then
    echo "validators: rerun already installed at $DIR/rerun"
else
    rm -rf "$DIR/rerun"
    python3 -m venv "$DIR/rerun"
    "$DIR/rerun/bin/python" -m pip install --quiet --disable-pip-version-check --no-input \
        "${RERUN_PACKAGES[@]}"
    "$DIR/rerun/bin/rerun" analytics disable >/dev/null 2>&1 || true
    "$DIR/rerun/bin/rerun" --version
    touch "$RERUN_MARK"
fi

echo "validators: ready in $(( $(date +%s) - start )) s"
