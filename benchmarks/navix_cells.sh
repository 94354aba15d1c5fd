#!/bin/sh
# The Navix input codings onehot and cells, timed in turn in one bench run per drawn task
# (benchmarks/data/navix-cells/<task>.json). Run from the repository root: sh benchmarks/navix_cells.sh
set -e
for task in fourrooms doorkey doorkey-5x5 keycorridor-s3r2 keycorridor-s3r3; do
  ucgr bench --env navix-$task --navix-layouts random --methods crl --codings onehot,cells --reps 3 \
    --out benchmarks/data/navix-cells/$task.json
done
