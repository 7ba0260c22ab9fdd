#!/usr/bin/env bash
# The falsification acceptance figures (issue 13) on the bundled `hard` campaign, in order:
#  1. one full run: CEM search with random at the same budget, the worst replayed and rendered,
#     shrinking, the importance-sampling estimate beside Monte Carlo of equal cost, one map;
#  2. evaluations to the first failure for cem, cmaes and tpe, 5 seeds each.
# Usage: scripts/falsify_acceptance.sh [OUT] (renders/falsify/acceptance); WORKERS=2 by default.
set -euo pipefail
OUT=${1:-renders/falsify/acceptance}
W=${WORKERS:-2}
BUDGET=${BUDGET:-50}
mkdir -p "$OUT"
mj-transport falsify hard --method cem --budget 60 --batch 4 --workers "$W" --seed 0 \
  --estimate --estimate-level 80 --estimate-final 240 \
  --map plant.sensor_noise.position,controller.u_max --map-size 6 --map-reps 2 \
  --out "$OUT/full" | tee "$OUT/full.txt"
for m in cem cmaes tpe; do
  for s in 0 1 2 3 4; do
    mj-transport falsify hard --method "$m" --budget "$BUDGET" --batch 4 --workers "$W" --seed "$s" \
      --no-baseline --no-video --no-shrink --worst 0 --out "$OUT/$m-$s" | head -1 | tee -a "$OUT/methods.txt"
  done
done
