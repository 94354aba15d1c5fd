#!/bin/sh
# The Navix input codings timed in turn, one bench run per drawn task, run from the repository
# root: sh benchmarks/navix_cells.sh
#   benchmarks/data/navix-cells/<task>.json       onehot and cells
#   benchmarks/data/navix-cells/<task>-view.json  onehot, cells and view (the drawn-map default)
set -e
for task in fourrooms doorkey doorkey-5x5 keycorridor-s3r2 keycorridor-s3r3; do
  ucgr bench --env navix-$task --navix-layouts random --methods crl --codings onehot,cells --reps 3 \
    --out benchmarks/data/navix-cells/$task.json
done
for task in fourrooms doorkey doorkey-5x5 keycorridor-s3r2 keycorridor-s3r3; do
  ucgr bench --env navix-$task --navix-layouts random --methods crl --codings onehot,cells,view \
    --reps 3 --out benchmarks/data/navix-cells/$task-view.json
done
