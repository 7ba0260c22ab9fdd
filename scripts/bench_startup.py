"""Start-up cost of ``mj-transport run SCENARIO --no-video --no-plots`` beyond a bare interpreter.

Runs the command with a 0.01 s duration (one control step) ``--repeat`` times, alternating with
``python -c pass``, and prints the medians of wall time and of CPU time (user + system, robust to
a loaded machine) of each, and their difference. Usage:
``python scripts/bench_startup.py [--plant mujoco] [--repeat 7]``.

The package's modules are byte-compiled first (``compileall``, as ``pip install`` does), so a
run imports them as an installed package would: without it, an environment that sets
``PYTHONDONTWRITEBYTECODE`` (this project's machine does) compiles every module of
``mj_transport`` and ``controllers`` again in every run, about 40 ms more.
"""

from __future__ import annotations

import argparse
import compileall
import importlib.util
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def _timed(cmd: list[str]) -> tuple[float, float]:
    k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (k1.ru_utime - k0.ru_utime) + (k1.ru_stime - k0.ru_stime)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scenario", nargs="?", default="paper")
    p.add_argument("--plant", default="mujoco")
    p.add_argument("--repeat", type=int, default=7)
    args = p.parse_args()
    for package in ("mj_transport", "controllers"):
        spec = importlib.util.find_spec(package)
        assert spec is not None and spec.submodule_search_locations is not None, package
        for place in spec.submodule_search_locations:
            compileall.compile_dir(place, quiet=1)
    with tempfile.TemporaryDirectory() as out:
        run = [sys.executable, "-m", "mj_transport.cli", "run", args.scenario, "--plant", args.plant]
        run += ["--no-video", "--no-plots", "--duration", "0.01", "--out", out]
        bare = [sys.executable, "-c", "pass"]
        r, b = [], []
        for _ in range(args.repeat):
            r.append(_timed(run))
            b.append(_timed(bare))
    med = [statistics.median(v) for v in zip(*r, strict=True)] + [statistics.median(v) for v in zip(*b, strict=True)]
    load = os.getloadavg()[0]
    print(f"{args.scenario} [{args.plant}] on {os.cpu_count()} cores, {args.repeat} runs, load {load:.1f}")
    lo, hi = min(w for w, _ in r), max(w for w, _ in r)
    print(f"run:  wall {med[0]:.3f} s  cpu {med[1]:.3f} s   (wall range {lo:.3f}-{hi:.3f})")
    print(f"bare: wall {med[2]:.3f} s  cpu {med[3]:.3f} s")
    print(f"beyond a bare interpreter: wall {med[0] - med[2]:.3f} s  cpu {med[1] - med[3]:.3f} s")


if __name__ == "__main__":
    main()
