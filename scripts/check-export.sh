#!/bin/sh
# Checks python/export_models.py end to end, without weights: the Python architecture tests,
# an export of random models of the real architectures (2 blocks per transformer, to stay
# fast), then `fa map --encoder clip --segmenter efficientsam` and `fa query` loading them
# through libtorch. Needs PyTorch for Python (Debian: apt-get install python3-torch, then
# /usr/bin/python3). Not part of `make test`: CI needs no Python.
#   scripts/check-export.sh [BUILD_DIR]     (PYTHON=... picks the interpreter)
set -eu
BUILD_DIR=${1:-build}
PYTHON=${PYTHON:-/usr/bin/python3}
VOCAB=${VOCAB:-../shared/data/clip/bpe_simple_vocab_16e6.txt.gz}
if ! "$PYTHON" -c 'import torch' 2>/dev/null; then
  echo "check-export: $PYTHON has no torch (on Debian: apt-get install python3-torch)" >&2
  exit 1
fi
if [ ! -f "$VOCAB" ]; then
  echo "check-export: $VOCAB not found (set VOCAB=path/to/bpe_simple_vocab_16e6.txt.gz)" >&2
  exit 1
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$PYTHON" -m unittest python/test_clip_model.py python/test_efficientsam_model.py
for dense in maskclip naclip; do
  "$PYTHON" python/export_models.py --out "$work/models-$dense" --random --layers 2 --dense "$dense" --vocab "$VOCAB"
done
"$BUILD_DIR/fa" sim -q --out "$work/scene" --frames 3 --width 160 --height 120
for dense in maskclip naclip; do
  "$BUILD_DIR/fa" map -q "$work/scene" --out "$work/map-$dense" --encoder clip --segmenter efficientsam \
    --models "$work/models-$dense" --set efficientsam.iou_threshold=0 --set efficientsam.stability_threshold=0
  "$BUILD_DIR/fa" query "$work/map-$dense" "a chair" --set clip.models="$work/models-$dense"
done
echo "check-export: exported models load and run in fa map and fa query"
