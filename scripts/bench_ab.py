"""The controller step of two source trees, alternated step by step in one process (CPU time).

One ``paper`` run (the point mass unless ``--set plant.kind=...``) is simulated with tree A; its
states are then replayed through a fresh controller of each tree, ``--repeat`` times, the two
stepped alternately on the same state (which goes first alternates too), each step timed with
``time.process_time``. Both trees see the same host at the same moments, so a change of a
fraction of a microsecond shows through a host whose speed moves by 2x within minutes (an A/A
comparison, the same tree twice, reads 0.1-0.35 µs). Usage::

    python scripts/bench_ab.py TREE_A TREE_B [--repeat 7] [--set controller.estimation.models=1001]

Run it from outside both trees, without ``PYTHONPATH``: each tree's ``controllers`` and
``mj_transport`` are imported from the tree itself, one after the other.
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import time
import tomllib
from types import ModuleType
from typing import Any

import numpy as np


def _tree(path: str) -> tuple[ModuleType, ModuleType, ModuleType]:
    """``controllers``, ``mj_transport.scenario`` and ``mj_transport.loop`` of the tree at ``path``."""
    for name in [m for m in sys.modules if m.split(".")[0] in ("controllers", "mj_transport")]:
        del sys.modules[name]
    sys.path.insert(0, path)
    try:
        return (
            importlib.import_module("controllers"),
            importlib.import_module("mj_transport.scenario"),
            importlib.import_module("mj_transport.loop"),
        )
    finally:
        sys.path.remove(path)


def _setting(text: str) -> tuple[str, Any]:
    key, _, value = text.partition("=")
    return key, tomllib.loads(f"v = {value}")["v"] if value else value


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("tree_a")
    p.add_argument("tree_b")
    p.add_argument("--repeat", type=int, default=7)
    p.add_argument("--set", type=_setting, action="append", default=[], help="scenario override KEY=TOML")
    args = p.parse_args()
    over = {"plant.kind": "pointmass", **dict(args.set)}
    trees = []
    for path in (args.tree_a, args.tree_b):
        controllers, scenario, loop = _tree(path)
        sc = scenario.load_scenario("paper", over)
        run = loop.simulate(sc) if not trees else trees[0][2]
        config = sc.controller_config(sc.believed_masses(), run.collision_radius)
        trees.append((controllers.TransportController, config, run, sc.control_dt))
    xs = np.asarray(trees[0][2]["x"])
    clock = time.process_time
    medians: list[list[float]] = [[], []]
    for _ in range(args.repeat):
        ctls = [cls(config, xs[0], dt) for cls, config, _, dt in trees]
        t = np.empty((2, len(xs) - 1))
        for k in range(len(xs) - 1):
            order = (k % 2, 1 - k % 2)
            for i in order:
                t0 = clock()
                ctls[i].step(xs[k])
                t[i, k] = clock() - t0
        for i in range(2):
            medians[i].append(float(np.median(t[i])) * 1e6)
    a, b = (statistics.median(m) for m in medians)
    print(
        f"{over}: A {a:.2f} us, B {b:.2f} us, B - A {b - a:+.2f} us "
        f"(medians of {args.repeat} replays; A {min(medians[0]):.1f}-{max(medians[0]):.1f}, "
        f"B {min(medians[1]):.1f}-{max(medians[1]):.1f})"
    )


if __name__ == "__main__":
    main()
