"""Wall time of the paper video: simulate once, render the 30 s 640x480 30 fps video N times.

Usage: ``MUJOCO_GL=egl python scripts/bench_render.py [scenario] [--plant mujoco] [--repeat 3]``.
Prints each run's timings and the median wall time (render + encode, workers included).
"""

from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
from pathlib import Path

from mj_transport.loop import simulate
from mj_transport.render import VideoOptions, render_video
from mj_transport.scenario import load_scenario


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scenario", nargs="?", default="paper")
    p.add_argument("--plant", default="mujoco")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--quality", default="fast")
    args = p.parse_args()
    run = simulate(load_scenario(args.scenario, {"plant.kind": args.plant}))
    totals, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            c0 = _cpu()
            t = render_video(run, Path(tmp) / f"v{i}.mp4", VideoOptions(workers=args.workers, quality=args.quality))
            cpus.append(_cpu() - c0)
            totals.append(t["total_s"])
            keys = ("frames", "workers", "startup_s", "render_ms_per_frame", "overlay_ms_per_frame", "total_s")
            print(" ".join(f"{k}={t[k]:.2f}" if isinstance(t[k], float) else f"{k}={t[k]}" for k in keys), end=" ")
            print(f"cpu_s={cpus[-1]:.2f}")
    print(f"median total_s {statistics.median(totals):.2f} (min {min(totals):.2f}, max {max(totals):.2f}); ", end="")
    print(f"median CPU s (this process, workers, encoders) {statistics.median(cpus):.2f}")


def _cpu() -> float:
    """CPU seconds of this process and its finished children (workers and their ffmpeg) [s]."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


if __name__ == "__main__":
    main()
