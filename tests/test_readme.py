"""The README documents every scenario key, and its quick start has exactly two commands."""

from __future__ import annotations

import re
from pathlib import Path

from mj_transport.scenario import bundled_scenarios, load_scenario, scenario_keys

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def documented_keys() -> set[str]:
    table = README.split("## Scenarios", 1)[1].split("\n## ", 1)[0]
    keys = set(re.findall(r"^\| `([a-z0-9_.]+)` \|", table, flags=re.MULTILINE))
    if "obstacles" in keys:  # the array of tables documents its two fields in the row
        keys |= {"obstacles.center", "obstacles.radius"}
    return keys


def test_every_scenario_key_is_documented_and_nothing_else() -> None:
    assert documented_keys() == set(scenario_keys())


def test_quick_start_has_two_commands() -> None:
    quick = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = quick.split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in block.strip().splitlines() if line.strip()]
    assert len(commands) == 2


def test_every_bundled_scenario_is_valid() -> None:
    names = bundled_scenarios()
    assert {"paper", "paper_random", "collision"} <= set(names)
    for name in names:
        assert load_scenario(name).name == name
