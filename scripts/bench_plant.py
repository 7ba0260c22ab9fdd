"""CPU time of the MuJoCo plant step, replaying the recorded inputs of a ``paper`` run (open loop).

Each control step is ten physics steps, every one's contacts seen (MuJoCo's maxuse_con). The
inputs of one run are fed to fresh plants ``--repeat`` times; steps, and the signals the loop logs
after each (``log_signals``, where the plant has it), are timed with ``time.process_time``.
Usage: ``python scripts/bench_plant.py [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from mj_transport.loop import simulate
from mj_transport.plants.mujoco_plant import MujocoPlant
from mj_transport.scenario import load_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scenario", nargs="?", default="paper")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    sc = load_scenario(args.scenario, {"plant.kind": "mujoco"})
    us = np.asarray(simulate(sc)["u"])
    step_med, sig_med = [], []
    for _ in range(args.repeat):
        plant = MujocoPlant(sc)
        plant.reset()
        t, s = np.empty(len(us)), np.empty(len(us))
        signals = getattr(plant, "log_signals", plant.signals)  # what the loop logs
        clock = time.process_time
        for k, u in enumerate(us):
            t0 = clock()
            plant.step(u)
            t1 = clock()
            signals()
            t[k], s[k] = t1 - t0, clock() - t1
        step_med.append(float(np.median(t)) * 1e6)
        sig_med.append(float(np.median(s)) * 1e6)
    print(f"{sc.name} MuJoCo plant, CPU time over {len(us)} replayed inputs, {args.repeat} replays:")
    print(
        f"step median {statistics.median(step_med):.1f} us (replays {min(step_med):.1f}-{max(step_med):.1f}), "
        f"signals {statistics.median(sig_med):.1f} us"
    )


if __name__ == "__main__":
    main()
