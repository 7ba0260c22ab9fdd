"""Campaign files (TOML): parsing, validation and the bundled registry.

A campaign names a base scenario and what varies around it::

    name = "gusty"
    base = "paper"            # bundled scenario name, or a .toml path relative to this file
    runs = 200                # per grid cell
    seed = 1
    [set]                     # dotted scenario keys -> fixed values, applied to every run
    "plant.kind" = "pointmass"
    [sample]                  # dotted scenario keys -> distributions, drawn per run
    "plant.drag" = { uniform = [0.2, 1.8] }
    [grid]                    # dotted scenario keys -> lists; the cartesian product of cells
    "controller.switching.enabled" = [true, false]
    [obstacles]               # optional random sphere field (see ObstacleField)
    count = [2, 8]
    radius = [0.4, 1.2]
    region = [[-3, -3, -3], [3, 3, 3]]
    keep_clear = 0.3

Keys may be quoted or not: TOML reads the unquoted ``plant.kind = ...`` as a table, and a table
at a scenario table's key is read as the dotted keys it holds (the base's other keys stay).
Scenario keys are treated generically: any key that :func:`mj_transport.scenario.scenario_keys`
lists (or a field under one of its tables) may be set, sampled or gridded, and the drawn scenario
goes through the scenario parser. Where neither the base nor the campaign sets
``controller.kernels``, a campaign's runs use the numba kernels (:data:`CAMPAIGN_KERNELS`): the
same results bit for bit as the Python step, a faster step for a worker that lives for many runs.
Errors raise :class:`~mj_transport.errors.ScenarioError`
naming the campaign key, so the command line prints one line and exits 2.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import importlib.util
import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mj_transport.campaign.choices import CAMPAIGN_DIR, FAILURES, bundled_campaigns
from mj_transport.campaign.distributions import (
    KINDS,
    Distribution,
    ObstacleField,
    on_line,
    parse_distribution,
    parse_obstacle_field,
    place_on_line,
)
from mj_transport.errors import ScenarioError
from mj_transport.io import folder_name
from mj_transport.scenario import (
    Scenario,
    parse_scenario,
    read_scenario_toml,
    read_toml,
    scenario_keys,
    scenario_to_dict,
)

__all__ = [
    "CAMPAIGN_DIR",
    "CampaignSpec",
    "bundled_campaigns",
    "get_dotted",
    "load_spec",
    "parse_spec",
    "set_dotted",
]

KERNELS_KEY = "controller.kernels"


def _campaign_kernels() -> str:
    """``"numba"`` where numba is installed, else ``"python"``: the kernels of a campaign's runs
    when neither the base nor the campaign sets them (the same bits; numba's one-off start-up of
    about 0.7 s per worker process is repaid after a few runs)."""
    return "numba" if importlib.util.find_spec("numba") is not None else "python"


CAMPAIGN_KERNELS = _campaign_kernels()

SPEC_KEYS = ("name", "description", "base", "runs", "seed", "failures", "set", "sample", "grid", "obstacles")


def set_dotted(raw: dict[str, Any], dotted: str, value: Any) -> None:
    """Sets ``raw[a][b][c] = value`` for the key ``a.b.c``, creating tables on the way."""
    parts = dotted.split(".")
    node = raw
    for i, p in enumerate(parts[:-1]):
        child = node.setdefault(p, {})
        if not isinstance(child, dict):
            raise ScenarioError(".".join(parts[: i + 1]), child, "expected a table")
        node = child
    node[parts[-1]] = copy.deepcopy(value)


def get_dotted(raw: Mapping[str, Any], dotted: str) -> Any:
    """The value at ``a.b.c``, or None when a part is missing."""
    node: Any = raw
    for p in dotted.split("."):
        if not isinstance(node, Mapping) or p not in node:
            return None
        node = node[p]
    return node


def _is_scenario_key(key: str, known: list[str], whole_obstacles: bool = False) -> bool:
    """A dotted scenario key (or table); ``obstacles``, the whole list, only if ``whole_obstacles``."""
    if key == "obstacles":
        return whole_obstacles
    if key.startswith("obstacles."):
        return False
    return any(k == key or k.startswith(key + ".") or key.startswith(k + ".") for k in known)


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign.

    Attributes:
        name: campaign name (the default output folder's name).
        base: the base scenario as given (bundled name or path).
        base_raw: the base scenario's TOML table, unvalidated.
        base_source: where the base was read from.
        runs: runs per grid cell.
        seed: campaign seed; run i's draws come from ``SeedSequence(seed, spawn_key=(i, ...))``.
        fixed: dotted keys set on every run.
        sample: distributions drawn per run, in file order.
        grid: ``(key, values)`` per grid axis, in file order.
        obstacles: the random obstacle field, or None to keep the base's obstacles.
        raw: the campaign's TOML table.
        source: the campaign file.
        description: free text.
        failures: the outcomes counted as failures (default: every outcome but ``ok``); a
            campaign about safety alone lists ``["contact", "clearance"]``.
    """

    name: str
    base: str
    base_raw: dict[str, Any]
    base_source: str
    runs: int
    seed: int
    fixed: dict[str, Any] = field(default_factory=dict)
    sample: tuple[Distribution, ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    obstacles: ObstacleField | None = None
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = "<campaign>"
    description: str = ""
    failures: tuple[str, ...] = FAILURES

    @property
    def cells(self) -> list[dict[str, Any]]:
        """The grid cells (the cartesian product of the grid axes), ``[{}]`` without a grid."""
        keys = [k for k, _ in self.grid]
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(v for _, v in self.grid))]

    @property
    def hash(self) -> str:
        """SHA-256 of the campaign and its base scenario (canonical JSON), hex."""
        text = json.dumps({"campaign": self.raw, "base": self.base_raw}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def scenario_raw(
        self, cell: Mapping[str, Any], values: Mapping[str, Any], obstacles: list[dict[str, Any]] | None
    ) -> dict[str, Any]:
        """The scenario table of one run: base, then ``[set]``, the cell, the drawn values and obstacles;
        ``controller.kernels`` is :data:`CAMPAIGN_KERNELS` where none of them sets it."""
        raw = copy.deepcopy(self.base_raw)
        for key, value in (*self.fixed.items(), *cell.items(), *values.items()):
            set_dotted(raw, key, value)
        if get_dotted(raw, KERNELS_KEY) is None and isinstance(raw.get("controller", {}), Mapping):
            set_dotted(raw, KERNELS_KEY, CAMPAIGN_KERNELS)
        if obstacles is not None:
            raw["obstacles"] = copy.deepcopy(obstacles)
            if on_line(obstacles):  # spheres on this run's own start-goal line
                a, b = straight_line(parse_scenario({**raw, "obstacles": []}, self.base_source))
                raw["obstacles"] = place_on_line(obstacles, a, b)
        return raw

    def probe_raw(self, cell: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
        """:meth:`scenario_raw` with no drawn field to check keys on: no obstacles where an
        ``[obstacles]`` field replaces the base's (those never fly), else the base's own."""
        return self.scenario_raw(cell, values, [] if self.obstacles is not None else None)


def _dotted(table: str, t: Mapping[str, Any], known: list[str]) -> dict[str, Any]:
    """The entries of ``[set]``, ``[sample]`` or ``[grid]`` by dotted key. A table given at a key
    that is a scenario table is read as the dotted keys it holds: TOML reads the unquoted
    ``controller.u_max = 5.0`` as ``controller = { u_max = 5.0 }``, which replaced the base's whole
    ``controller`` table (its other keys silently back to their defaults). A key whose value may
    itself be a table (a pose ``transport.start``), a distribution in ``[sample]``, and a list (of
    tables, in ``[grid]``) are values.

    Raises:
        ScenarioError: a key given twice, quoted (``"plant.kind"``) and inside a table.
    """
    out: dict[str, Any] = {}

    def walk(key: str, value: Any) -> None:
        table_key = key not in known and any(k.startswith(key + ".") for k in known)
        distribution = table == "sample" and isinstance(value, Mapping) and bool(set(value) & {*KINDS, "size"})
        if table_key and isinstance(value, Mapping) and value and not distribution:
            for sub, v in value.items():
                walk(f"{key}.{sub}", v)
            return
        if key in out:
            raise ScenarioError(
                f'{table}."{key}"', value, "given twice (as a quoted dotted key and in a table); keep one"
            )
        out[key] = value

    for key, value in t.items():
        walk(key, value)
    return out


def _keys_table(raw: Mapping[str, Any], table: str, known: list[str]) -> Mapping[str, Any]:
    t = raw.get(table, {})
    if not isinstance(t, Mapping):
        raise ScenarioError(table, t, "expected a table of dotted scenario keys")
    t = _dotted(table, t, known)
    for key in t:
        if not _is_scenario_key(key, known, whole_obstacles=table in ("set", "grid")):
            hint = ""
            if key.startswith("obstacles"):
                hint = (
                    "; a random obstacle field goes in the [obstacles] table, a fixed one in [set] or [grid] "
                    'as the whole list "obstacles" = [{ center = [x, y, z], radius = r }, ...]'
                )
            else:
                hint = _allowed_text(key, known)
            raise ScenarioError(f'{table}."{key}"', t[key], f"not a scenario key{hint}")
    return t


def _allowed_text(key: str, known: list[str]) -> str:
    """What ``key``, no scenario key, could have been: the nearest known key, and the keys of the
    deepest scenario table its dotted prefix names (``plant.actuator_lag``: those of ``plant``)."""
    parts = key.split(".")
    prefix = ""
    for n in range(len(parts) - 1, 0, -1):
        candidate = ".".join(parts[:n])
        if any(k.startswith(candidate + ".") for k in known):
            prefix = candidate
            break
    below = [k[len(prefix) + 1 :] if prefix else k for k in known if not prefix or k.startswith(prefix + ".")]
    allowed = sorted({k.split(".")[0] for k in below if not k.startswith("obstacles.")})
    close = difflib.get_close_matches(key, [k for k in known if not k.startswith("obstacles")], n=1, cutoff=0.75)
    guess = f" (did you mean {close[0]}?)" if close else ""
    return f"{guess}; allowed {'under ' + prefix if prefix else 'at the top'}: {', '.join(allowed)}"


def _int(raw: Mapping[str, Any], key: str, default: int | None, minimum: int) -> int:
    v = raw.get(key, default)
    if v is None:
        raise ScenarioError(key, None, "missing; expected an integer")
    if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
        raise ScenarioError(key, v, f"expected an integer >= {minimum}")
    return v


def _failures(raw: Mapping[str, Any]) -> tuple[str, ...]:
    v = raw.get("failures", list(FAILURES))
    allowed = f"expected a non-empty list of distinct outcomes from: {', '.join(FAILURES)}"
    if not isinstance(v, list) or not v or len(set(map(str, v))) != len(v) or not set(map(str, v)) <= set(FAILURES):
        raise ScenarioError("failures", v, allowed)
    return tuple(o for o in FAILURES if o in v)  # in outcome order


def parse_spec(raw: Mapping[str, Any], source: str = "<campaign>") -> CampaignSpec:
    """Validates a campaign given as the dictionary read from TOML.

    Raises:
        ScenarioError: the first problem, naming the campaign key (``sample."plant.drag".uniform``).
    """
    for key in raw:
        if key not in SPEC_KEYS:
            raise ScenarioError(key, raw[key], f"unknown key; allowed here: {', '.join(SPEC_KEYS)}")
    name = folder_name(raw.get("name", Path(source).stem))  # renders/campaigns/<name>/
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError("description", description, "expected a string")
    base = raw.get("base")
    if not isinstance(base, str) or not base:
        raise ScenarioError("base", base, "expected a bundled scenario name or a path to a .toml file")
    base_arg = base
    if base.endswith(".toml") and not Path(base).is_absolute() and source != "<campaign>":
        base_arg = str(Path(source).parent / base)
    try:
        base_raw, base_source = read_scenario_toml(base_arg)
    except ScenarioError as exc:
        raise ScenarioError("base", base, exc.allowed) from exc
    runs = _int(raw, "runs", 100, 1)
    seed = _int(raw, "seed", 0, 0)
    known = scenario_keys()
    fixed = dict(_keys_table(raw, "set", known))
    sample_raw = _keys_table(raw, "sample", known)
    grid_raw = _keys_table(raw, "grid", known)
    for key in sample_raw:
        other = _overlapping(key, [*fixed, *grid_raw])
        if other is not None:
            raise ScenarioError(f'sample."{key}"', sample_raw[key], _overlap_text(key, other, "[set] or [grid]"))
    for key in grid_raw:
        other = _overlapping(key, fixed)
        if other is not None:
            raise ScenarioError(f'grid."{key}"', grid_raw[key], _overlap_text(key, other, "[set]"))
    base_with_set = copy.deepcopy(base_raw)
    for key, value in fixed.items():
        try:
            set_dotted(base_with_set, key, value)
        except ScenarioError as exc:
            raise ScenarioError(
                f'set."{key}"', value, f"{exc.field} is a value ({_plain_value(exc.value)}), not a table: set it whole"
            ) from exc
    resolved: list[dict[str, Any]] = []  # the base with [set], every default written out, made when needed

    def base_value(key: str) -> Any:
        """The value a sampled key replaces (its vector size is the draws'): the file's, else the default."""
        value = get_dotted(base_with_set, key)
        if value is None:
            if not resolved:
                try:
                    field: dict[str, Any] = {"obstacles": []} if "obstacles" in raw else {}  # the base's never fly
                    resolved.append(scenario_to_dict(parse_scenario({**base_with_set, **field}, base_source)))
                except ScenarioError:  # the base needs the sampled keys to be valid: no defaults to read
                    resolved.append({})
            value = get_dotted(resolved[0], key)
        return value

    sample = tuple(parse_distribution(key, d, base_value(key), "sample") for key, d in sample_raw.items())
    grid = []
    for key, values in grid_raw.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(f'grid."{key}"', values, "expected a non-empty list of values")
        for i, value in enumerate(values):
            if any(_same_value(value, earlier) for earlier in values[:i]):
                raise ScenarioError(
                    f'grid."{key}"',
                    values,
                    f"expected distinct values; {_plain_value(value)} is given twice (two cells of the same runs)",
                )
        grid.append((key, tuple(values)))
    obstacles = parse_obstacle_field(raw["obstacles"]) if "obstacles" in raw else None
    for table, keys in (("set", fixed), ("grid", grid_raw)):
        if obstacles is not None and "obstacles" in keys:
            raise ScenarioError(
                f'{table}."obstacles"',
                keys["obstacles"],
                "the [obstacles] table draws the obstacle field this fixes: keep one of them",
            )
    spec = CampaignSpec(
        name=name,
        base=base,
        base_raw=base_raw,
        base_source=base_source,
        runs=runs,
        seed=seed,
        fixed=fixed,
        sample=sample,
        grid=tuple(grid),
        obstacles=obstacles,
        raw=copy.deepcopy(dict(raw)),
        source=source,
        description=description,
        failures=_failures(raw),
    )
    _check_values(spec)
    return spec


def straight_line(scenario: Scenario) -> tuple[list[float], list[float]]:
    """The rod's midpoints at start and goal [m] (the scenario's, pose forms and snapping applied):
    the straight line ``[obstacles] on_line`` spheres sit on."""
    t = scenario.transport
    a, b = np.asarray(t.start, dtype=float).mean(axis=0), np.asarray(t.goal, dtype=float).mean(axis=0)
    return [float(v) for v in a], [float(v) for v in b]


def _overlapping(key: str, others: Iterable[str]) -> str | None:
    """The first of ``others`` that is ``key``, a table holding it or a key inside it."""
    for other in others:
        if other == key or key.startswith(other + ".") or other.startswith(key + "."):
            return other
    return None


def _overlap_text(key: str, other: str, where: str) -> str:
    if other == key:
        return f"the key is also in {where}; keep one"
    return f'it overlaps "{other}" in {where} (one sets a table holding the other); keep one'


def _names(field: str, key: str) -> bool:
    """A scenario error on ``field`` is about campaign key ``key`` (the key, inside it, or its table)."""
    return field == key or field.startswith((key + ".", key + "[")) or key.startswith(field + ".")


def _check_values(spec: CampaignSpec) -> None:
    """Each cell with the fixed keys, and each value of a sampled ``choice``, must pass the
    scenario parser on the keys the campaign sets (a bad choice would otherwise only be redrawn,
    silently biasing the draws)."""
    for cell in spec.cells:
        try:
            parse_scenario(spec.probe_raw(cell, {}), spec.base_source)
        except ScenarioError as exc:
            for table, keys in (("set", spec.fixed), ("grid", cell)):
                for key in keys:
                    if _names(exc.field, key):
                        raise ScenarioError(f'{table}."{key}"', keys[key], str(exc)) from exc
            # Other problems (a base obstacle on the start, a drag outside S) may be what the
            # sampled keys or the obstacle field fix; the draws will tell. With neither, no run can start.
            if not spec.sample and spec.obstacles is None:
                where = "[set]" if not cell else f"[set] with {_cell_text(cell)}"
                raise ScenarioError(where, "the base scenario", str(exc)) from exc
    for dist in spec.sample:
        if dist.choices:
            for cell in spec.cells:  # a choice bad in one cell only would never be flown there
                for value in dist.choices:
                    try:
                        parse_scenario(spec.probe_raw(cell, {dist.key: value}), spec.base_source)
                    except ScenarioError as exc:
                        if _names(exc.field, dist.key):
                            where = f" ({_cell_text(cell)})" if cell else ""
                            raise ScenarioError(f'sample."{dist.key}".choice', value, f"{exc}{where}") from exc
            continue
        # A value of the wrong type or shape fails at every point of the distribution; a range that
        # is partly invalid fails at some only (those draws are redrawn and counted). Probe three.
        errors = _key_errors(spec, dist, _PROBES)
        if len(errors) == len(_PROBES):
            median, error = errors[1]
            wants_list = dist.size is None and not dist.choices and "expected a list" in str(error)
            hint = "; scalar bounds draw one number: add size = N for N components" if wants_list else ""
            raise ScenarioError(
                f'sample."{dist.key}"',
                median,
                f"no draw can be valid (its 5 %, 50 % and 95 % points fail): {error}{hint}",
            ) from error
        # A key valid on steps only (a duration or an input delay: whole control steps) passes at
        # round points such as these and fails next to them: its draws would almost all be redrawn,
        # and those kept would favour the values whose tolerance is widest.
        near = _key_errors(spec, dist, tuple(q + _NEAR for q in _PROBES))
        if len(near) == len(_PROBES):
            value, error = near[1]
            raise ScenarioError(
                f'sample."{dist.key}"',
                value,
                f"no draw can be valid but at isolated values (its 5 %, 50 % and 95 % points pass, the "
                f"points {_NEAR} further on the unit cube fail): {error}; draw such a key with a choice of its values",
            ) from error


def _key_errors(spec: CampaignSpec, dist: Distribution, points: Sequence[float]) -> list[tuple[Any, ScenarioError]]:
    """The value and the error of the key at each point of ``points`` (its unit-cube coordinate in
    every component), in order, up to the first point whose value is valid or whose error is not
    about the key: all of them failed on the key itself when the list is as long as ``points``."""
    errors: list[tuple[Any, ScenarioError]] = []
    for q in points:
        value = dist.ppf([q] * dist.dim)
        try:
            parse_scenario(spec.probe_raw(spec.cells[0], {dist.key: value}), spec.base_source)
        except ScenarioError as probe_error:
            if not _names(probe_error.field, dist.key):
                break
            errors.append((value, probe_error))
        else:
            break
    return errors


_PROBES = (0.05, 0.5, 0.95)
_NEAR = 1e-3  # [unit cube] the neighbours of the probes that tell a key on steps


def _cell_text(cell: Mapping[str, Any]) -> str:
    """``grid cell k1 = v1, k2 = v2`` (for messages)."""
    return "grid cell " + ", ".join(f"{k} = {v!r}" for k, v in cell.items())


def _same_value(a: Any, b: Any) -> bool:
    """Two grid values that give one scenario: equal, numbers as numbers (5 and 5.0), but a
    boolean never equal to a number (``true`` is not 1), also inside lists and tables."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b
    return type(a) is type(b) and a == b


def _plain_value(value: Any) -> str:
    return json.dumps(value, default=str)


def load_spec(name_or_path: str | Path) -> CampaignSpec:
    """Loads and validates a bundled campaign by name, or a campaign file by path.

    Raises:
        ScenarioError: no such campaign, malformed TOML, or an invalid key (named).
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix != ".toml":
        if text not in bundled_campaigns():
            raise ScenarioError(
                "SPEC",
                text,
                f"expected a bundled campaign ({', '.join(bundled_campaigns())}) or a path to a .toml file",
            )
        path = CAMPAIGN_DIR / f"{text}.toml"
    if not path.is_file():
        raise ScenarioError("SPEC", str(path), "no such file")
    return parse_spec(read_toml(path), str(path))
