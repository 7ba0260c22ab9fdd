"""Controller-step scaling with obstacles and models: ``python scripts/sweep.py [--plant pointmass] [--repeat 1]``.

The same table as ``mj-transport bench --sweep`` (medians [us] per control step), for trees whose
CLI has no ``--sweep``: it needs only :mod:`mj_transport.bench`.
"""

from __future__ import annotations

import argparse
import json

from mj_transport.bench import sweep, sweep_scenarios


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--plant", default="pointmass")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--json")
    args = p.parse_args()
    rows = sweep(sweep_scenarios("paper", args.plant), args.repeat)
    cols = ("controller", "rows", "acbf_qp", "plant", "log", "loop")
    print(f"{'':12s}" + "".join(f"{c:>12s}" for c in cols) + f"{'ctl p99':>10s}")
    for r in rows:
        cells = "".join(f"{r.get(f'{c}_us_median', float('nan')):12.1f}" for c in cols)
        print(f"{r['label']:12s}{cells}{r['controller_us_p99']:10.1f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
