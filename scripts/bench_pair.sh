#!/bin/bash
# Paired performance figures of two source trees, alternated in rounds (the README's Performance table).
#
# Usage: scripts/bench_pair.sh TREE_A TREE_B OUT [ROUNDS]
#   TREE_A, TREE_B: checkouts of this repository (e.g. `git worktree add /tmp/a <commit>`);
#   OUT: folder for the figures; ROUNDS: rounds of one run of each (2).
# Each round and tree: a host-speed reading (timeit), `bench --repeat 3` on the point mass, MuJoCo
# and the quadrotor with the Python step and the numba kernels (JSON), the paper video
# (scripts/bench_render.py), start-up (scripts/bench_startup.py) and 50 `robustness` runs; then
# `bench --sweep` once per tree. Run it from outside both trees, on an otherwise idle machine.
set -u
A=$1; B=$2; OUT=$3; ROUNDS=${4:-2}
PY=${PYTHON:-python}
HERE=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$OUT"
export MUJOCO_GL=${MUJOCO_GL:-egl}
cd "$(mktemp -d)"
for round in $(seq 1 "$ROUNDS"); do
  for T in "$A" "$B"; do
    tag=$(basename "$T")_r$round
    $PY -m timeit -n 20000 "sum(range(1000))" > "$OUT/calib_$tag.txt" 2>&1
    for plant in pointmass mujoco quadrotor; do
      sc=paper; [ "$plant" = quadrotor ] && sc=paper_quadrotor
      for k in python numba; do
        PYTHONPATH=$T $PY -m mj_transport.cli bench $sc --plant $plant --repeat 3 \
          --set controller.kernels="\"$k\"" --json "$OUT/bench_${plant}_${k}_$tag.json" > /dev/null 2>&1
      done
    done
    PYTHONPATH=$T $PY "$HERE/bench_render.py" --repeat 1 > "$OUT/video_$tag.txt" 2>&1
    for plant in mujoco pointmass; do
      PYTHONPATH=$T $PY "$HERE/bench_startup.py" --plant $plant --repeat 5 > "$OUT/startup_${plant}_$tag.txt" 2>&1
    done
    rm -rf campaign
    PYTHONPATH=$T $PY -m mj_transport.cli campaign robustness --runs 25 --workers 2 --out campaign \
      --video-worst 0 > "$OUT/campaign_$tag.txt" 2>&1
  done
done
for T in "$A" "$B"; do
  PYTHONPATH=$T $PY -m mj_transport.cli bench --sweep --plant pointmass --json "$OUT/sweep_$(basename "$T").json" > "$OUT/sweep_$(basename "$T").txt" 2>&1
done
echo "figures in $OUT"
