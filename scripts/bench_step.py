"""CPU time of the controller step alone, replaying the recorded states of a run (open loop).

The states of one ``paper`` run are fed to fresh controllers ``--repeat`` times; each step is
timed with ``time.process_time`` (CPU time: robust to a loaded machine, unlike wall time). The
replay takes the same decisions as the run (same states, same controller), so two code versions
are compared on identical work. Usage: ``python scripts/bench_step.py [--plant pointmass] [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from controllers import TransportController
from mj_transport.cli import setting
from mj_transport.loop import simulate
from mj_transport.scenario import load_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scenario", nargs="?", default="paper")
    p.add_argument("--plant", default="pointmass")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument(
        "--set", type=setting, action="append", default=[], help="scenario override KEY=VALUE, as on the command line"
    )
    p.add_argument("--spheres", type=int, help="this many obstacles: the scenario's, then far ones (as --sweep)")
    args = p.parse_args()
    over: dict[str, object] = {"plant.kind": args.plant, **dict(args.set)}
    sc = load_scenario(args.scenario, over)
    if args.spheres is not None:
        import dataclasses

        from mj_transport.bench import _ring

        own = sc.obstacles[: args.spheres]
        sc = dataclasses.replace(sc, obstacles=own + _ring(args.spheres - len(own), sc))
    run = simulate(sc)
    xs = np.asarray(run["x"])
    cfg = sc.controller_config(sc.believed_masses(), run.collision_radius)
    medians, p99s = [], []
    for _ in range(args.repeat):
        ctl = TransportController(cfg, xs[0], sc.control_dt)
        t = np.empty(len(xs) - 1)
        clock = time.process_time
        for k in range(len(xs) - 1):
            t0 = clock()
            ctl.step(xs[k])
            t[k] = clock() - t0
        medians.append(float(np.median(t)) * 1e6)
        p99s.append(float(np.percentile(t, 99)) * 1e6)
    print(
        f"{sc.name} [{args.plant}] controller step, CPU time over {len(xs) - 1} replayed steps, {args.repeat} replays:"
    )
    print(
        f"median {statistics.median(medians):.1f} us (replays {min(medians):.1f}-{max(medians):.1f}), "
        f"p99 {statistics.median(p99s):.1f} us"
    )


if __name__ == "__main__":
    main()
