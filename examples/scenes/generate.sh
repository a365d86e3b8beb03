#!/usr/bin/env bash
# Regenerates the benchmark's generated scenes with `meshtwin generate` (the wall's own scene,
# wall.scene.json, is `meshtwin generate wall`). Run from the repository root:
#   bash examples/scenes/generate.sh
set -euo pipefail
cd "$(dirname "$0")"
mt() { cargo run --quiet --release -p meshtwin-mirror --no-default-features -- "$@"; }
mt generate wall --out wall.scene.json
mt generate cylinder --rings 4 --around 12 --radius 0.6 --height 0.3 --out cylinder.scene.json
mt generate grid --rows 7 --cols 7 --spacing 0.3 --anchored l --out saddle.scene.json
mt generate grid --rows 24 --cols 24 --spacing 0.3 --anchored tlr --out net-1k.scene.json
mt generate grid --rows 72 --cols 72 --spacing 0.3 --anchored tlr --out net-10k.scene.json
