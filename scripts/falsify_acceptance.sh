#!/usr/bin/env bash
# The falsification acceptance figures (issue 13) on the bundled `hard` campaign:
#  full: one CEM search with random at the same budget, the worst replayed and rendered,
#        shrinking, the importance-sampling estimate beside Monte Carlo of equal cost;
#  map:  the failure boundary over gust intensity and sensor noise;
#  methods: evaluations to the first failure for cem, cmaes and tpe, 5 seeds each, up to BUDGET;
#  random: evaluations to the first failure of random sampling, 5 seeds, up to RANDOM_BUDGET (1000);
#  estimate1: two more importance-sampling estimates (seeds 1, 2), no search, no Monte Carlo;
#  estimate2: two larger ones (seeds 3, 4: 150 draws per level, 1000 final draws);
#  map2: the map over gust intensity and u_max;
#  demo: a TPE search that fails (seed 2): progress plot, the worst replayed and rendered, shrinking.
# Usage: scripts/falsify_acceptance.sh [OUT] [full|map|methods ...] (renders/falsify/acceptance, all);
# WORKERS=2, BUDGET=200 by default.
set -euo pipefail
OUT=${1:-renders/falsify/acceptance}
shift || true
PARTS=${*:-full map methods random estimate1 estimate2 map2 demo}
W=${WORKERS:-2}
BUDGET=${BUDGET:-200}
mkdir -p "$OUT"
for part in $PARTS; do
  case $part in
  full)
    mj-transport falsify hard --method cem --budget 60 --batch 4 --workers "$W" --seed 0 \
      --estimate --estimate-level 80 --estimate-final 240 --out "$OUT/full" | tee "$OUT/full.txt" ;;
  map)
    mj-transport falsify hard --method random --budget 4 --batch 4 --workers "$W" --seed 0 --worst 0 \
      --no-video --no-shrink --map plant.gust.intensity,plant.sensor_noise.position --map-size 8 --map-reps 3 \
      --out "$OUT/map" | tee "$OUT/map.txt" ;;
  methods)
    for m in tpe cmaes cem; do
      for s in 0 1 2 3 4; do
        mj-transport falsify hard --method "$m" --budget "$BUDGET" --until-failure --batch 4 --workers "$W" \
          --seed "$s" --no-baseline --no-video --no-shrink --worst 0 --out "$OUT/$m-$s" > "$OUT/$m-$s.txt"
        head -1 "$OUT/$m-$s.txt" | tee -a "$OUT/methods.txt"
      done
    done ;;
  random)
    for s in 0 1 2 3 4; do
      mj-transport falsify hard --method random --budget "${RANDOM_BUDGET:-1000}" --until-failure --batch 20 \
        --workers "$W" --seed "$s" --no-baseline --no-video --no-shrink --worst 0 --out "$OUT/random-$s" \
        | grep '^random:' | tee -a "$OUT/random.txt"
    done ;;
  map2)
    mj-transport falsify hard --method random --budget 4 --batch 4 --workers "$W" --seed 0 --worst 0 \
      --no-video --no-shrink --no-baseline --map plant.gust.intensity,controller.u_max --map-size 8 --map-reps 4 \
      --out "$OUT/map2" | tee "$OUT/map2.txt" ;;
  estimate1 | estimate2)
    cat > "$OUT/estimate1.py" <<'PY'  # a file, not stdin: spawned workers re-import __main__
import json, sys
from pathlib import Path
from mj_transport.campaign.spec import load_spec
from mj_transport.falsify.estimate import estimate_failure
from mj_transport.falsify.evaluate import CampaignEvaluator

if __name__ == "__main__":
    ev = CampaignEvaluator(load_spec("hard"), Path(sys.argv[1]), "h", "local", 2)
    n_level, n_final = int(sys.argv[3]), int(sys.argv[4])
    try:
        est = estimate_failure(ev.space, ev, seed=int(sys.argv[2]), n_level=n_level, n_final=n_final)
    finally:
        ev.close()
    print(json.dumps(est.as_dict()))
PY
    if [ "$part" = estimate1 ]; then seeds="1 2" sizes="80 240"; else seeds="3 4" sizes="150 1000"; fi
    for s in $seeds; do
      # shellcheck disable=SC2086
      python "$OUT/estimate1.py" "$OUT/estimate-seed$s" "$s" $sizes | tee "$OUT/estimate-seed$s.json"
    done ;;
  demo)
    mj-transport falsify hard --method tpe --budget 60 --batch 4 --workers "$W" --seed 2 --out "$OUT/demo" \
      | tee "$OUT/demo.txt" ;;
  esac
done
