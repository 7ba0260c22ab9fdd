"""Compares two metrics.json files figure by figure (timings left out); exit 1 on a difference.

Usage: ``python scripts/compare_metrics.py BEFORE.json AFTER.json [--tol 1e-9]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

TIMING = ("_us", "_us_median", "_us_p99", "wall", "video", "realtime")


def _diff(a: Any, b: Any, path: str, tol: float, out: list[str]) -> None:
    if any(t in path for t in TIMING):
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'after' if k not in a else 'before'}")
            else:
                _diff(a[k], b[k], f"{path}.{k}", tol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} vs {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _diff(x, y, f"{path}[{i}]", tol, out)
    elif isinstance(a, float) and isinstance(b, float):
        if not (a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol * max(1.0, abs(a))):
            out.append(f"{path}: {a!r} vs {b!r} (diff {b - a:.3g})")
    elif a != b:
        out.append(f"{path}: {a!r} vs {b!r}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--tol", type=float, default=1e-9)
    args = p.parse_args()
    with open(args.before) as f1, open(args.after) as f2:
        a, b = json.load(f1), json.load(f2)
    out: list[str] = []
    _diff(a, b, "", args.tol, out)
    for line in out:
        print(line)
    print(f"{len(out)} differences beyond {args.tol:g}")
    return 1 if out else 0


if __name__ == "__main__":
    sys.exit(main())
