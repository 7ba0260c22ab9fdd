"""Campaigns: statistics, spec errors, seed determinism across workers and backends, pairing,
resume, the unsafe campaign replayed by `mj-transport check`, and --only bit for bit."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mj_transport.campaign import CampaignOptions, Draw, IndependentSource, load_spec, run_campaign
from mj_transport.campaign.backends import LocalBackend
from mj_transport.campaign.runner import jobs_for
from mj_transport.campaign.stats import mcnemar_exact, rate, wilson, zero_failure_bound
from mj_transport.campaign.worker import Job, attribute, run_job
from mj_transport.cli import main
from mj_transport.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "mj_transport.cli"]

SMALL = """
name = "small"
base = "paper"
runs = {runs}
seed = 7
[set]
"plant.kind" = "pointmass"
duration = 2.0
"controller.estimation.models" = 11
[sample]
"plant.drag" = {{ uniform = [0.2, 1.8] }}
"plant.wind" = {{ normal = [0.0, 0.3], size = 3 }}
[grid]
"controller.switching.enabled" = [true, false]
[obstacles]
count = [1, 3]
radius = [0.4, 1.0]
region = [[-3.0, -3.0, -3.0], [3.0, 3.0, 3.0]]
keep_clear = 0.3
"""


def _spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _csv_without_wall(path: Path) -> list[list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    col = rows[0].index("wall_time_s")
    return [r[:col] + r[col + 1 :] for r in rows]


# --- statistics ---------------------------------------------------------------------------------


def test_zero_failure_bound_is_the_rate_that_shows_no_failure_one_time_in_twenty() -> None:
    for n in (1, 10, 100, 1000):
        p = zero_failure_bound(n)
        assert (1 - p) ** n == pytest.approx(0.05, rel=1e-12)
        if n >= 100:
            assert p == pytest.approx(-math.log(0.05) / n, rel=0.02)  # about 3/n, the rule of three
    r = rate(0, 200)
    assert r["rate"] == 0.0 and r["hi"] == pytest.approx(zero_failure_bound(200)) and r["hi"] > 0


def test_wilson_ends_solve_the_score_equation() -> None:
    z = 1.959963984540054
    for k, n in ((5, 40), (1, 10), (37, 50), (20, 20)):
        phat = k / n
        for p in wilson(k, n):
            if 0.0 < p < 1.0:
                assert (phat - p) ** 2 == pytest.approx(z * z * p * (1 - p) / n, rel=1e-9)


def test_mcnemar_exact_matches_the_binomial_tail() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 6) == pytest.approx(2 * 0.5**6)
    assert mcnemar_exact(1, 9) == pytest.approx(2 * (1 + 10) / 2**10)


# --- spec errors --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "named"),
    [
        ('[sample]\n"plant.dragg" = { uniform = [0.2, 1.8] }', 'sample."plant.dragg"'),
        ('[sample]\n"plant.drag" = { uniform = [1.8, 0.2] }', 'sample."plant.drag".uniform'),
        ('[sample]\n"plant.drag" = { gamma = [1.0, 1.0] }', 'sample."plant.drag"'),
        ('[set]\n"controller.u_max" = "fast"', 'set."controller.u_max"'),
        ('[grid]\n"controller.switching.enabled" = []', 'grid."controller.switching.enabled"'),
        ('[grid]\n"controller.u_max" = [5.0, 10, 5]', 'grid."controller.u_max": got [5.0, 10, 5]; expected distinct'),
        ('[grid]\n"plant.wind" = [[0.5, 0, 0], [0.5, 0.0, 0.0]]', 'grid."plant.wind"'),
        ('[grid]\n"obstacles" = [[], []]', 'grid."obstacles"'),
        ("[obstacles]\ncount = [2, 1]\nradius = [0.5, 1.0]\nregion = [[0, 0, 0], [1, 1, 1]]", "obstacles.count"),
        ("runz = 3", "runz"),
        ('failures = ["ok"]', "failures"),
        ("failures = []", "failures"),
        ('failures = "contact"', "failures"),
        ('failures = ["contact", "contact"]', "failures"),
        ('[sample]\n"controller.rod_constraint" = { choice = ["exact", "velocty"] }', 'rod_constraint".choice'),
        ('[set]\n"controller.deadlock.policy" = "escpe"', 'set."controller.deadlock.policy"'),
        ('[grid]\n"controller.deadlock.window" = [1.0, -1.0]', 'grid."controller.deadlock.window"'),
        ('[set]\n"plant.gust.intensity" = 2.0\n[grid]\n"plant.gust" = [{ time_constant = 0.5 }]', 'grid."plant.gust"'),
        ('[grid]\n"transport.rod_length" = [2.0]', "grid cell transport.rod_length = 2.0"),
        ('name = ".."', "name"),
        ('[sample]\n"plant.drag" = { uniform = [0.2, 1.8], size = 3 }', 'sample."plant.drag": got [1.0, 1.0, 1.0]'),
        ('[sample]\n"controller.switching.enabled" = { uniform = [0, 1] }', 'sample."controller.switching.enabled"'),
        ('[sample]\n"plant.seed" = { uniform = [0, 100] }', 'sample."plant.seed"'),
        ('[sample]\n"plant.input_delay" = { uniform = [0.0, 0.1] }', 'sample."plant.input_delay": got 0.05'),
        ("[sample]\nduration = { uniform = [2.0, 3.0] }", 'sample."duration": got 2.501; no draw can be valid but'),
        ('[set]\n"plant.drag.x" = 1.0', 'set."plant.drag.x"'),
        (
            '[sample]\n"plant.input_delay" = { choice = [0.0, 0.01, 0.02] }\n[grid]\ncontrol_dt = [0.01, 0.02]',
            "(grid cell control_dt = 0.02)",
        ),
    ],
)
def test_a_spec_error_names_the_key_and_exits_2(tmp_path: Path, capsys, body: str, named: str) -> None:
    head = "" if body.startswith("name") else 'name = "bad"\n'
    path = _spec(tmp_path, f'{head}base = "paper"\nruns = 2\n{body}\n')
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err


@pytest.mark.parametrize(
    ("body", "guess", "allowed"),
    [
        ('[grid]\n"plant.actuator_lag" = [0.0, 0.03]', "plant.actuator_tau", "under plant: actuator_tau, drag,"),
        ('[sample]\n"plant.gusts.intensity" = { uniform = [0, 1] }', "plant.gust.intensity", "under plant: "),
        ('[set]\n"controller.acbf.gama" = 1.0', "controller.acbf.gamma", "under controller.acbf: alpha, gamma,"),
        ("[set]\ndurations = 2.0", "duration", "at the top: control_dt, controller,"),
    ],
)
def test_an_unknown_scenario_key_names_the_nearest_key_and_the_keys_of_its_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, guess: str, allowed: str
) -> None:
    """The line pointed at `mj-transport list`, which lists scenarios and campaigns, not keys: a
    typo left the user with no way to find the key (`run --set` names the table's keys)."""
    path = _spec(tmp_path, f'name = "bad"\nbase = "paper"\nruns = 2\n{body}\n')
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mj-transport list" not in err
    assert f"not a scenario key (did you mean {guess}?); allowed {allowed}" in err
    assert not (tmp_path / "out").exists()


def test_an_obstacle_count_past_the_cap_is_refused_when_the_spec_is_read(tmp_path: Path) -> None:
    """count = [1, 100000000] was read, and each draw of its 400,000,001 coordinates killed the
    workers (EOFError tracebacks, no line naming the field) after campaign.json was written."""
    from mj_transport.campaign.distributions import MAX_FIELD_SPHERES

    field = "[obstacles]\nradius = [0.1, 0.2]\nregion = [[-3, -3, -3], [3, 3, 3]]\n"
    head = 'name = "n"\nbase = "paper"\nruns = 1\n'
    with pytest.raises(ScenarioError, match=r"obstacles\.count: got \[1, 100000000\]; expected at most 1,000 spheres"):
        load_spec(_spec(tmp_path, f"{head}{field}count = [1, 100000000]\n"))
    spec = load_spec(_spec(tmp_path, f"{head}{field}count = [1, {MAX_FIELD_SPHERES}]\n", "ok.toml"))
    assert spec.obstacles is not None and spec.obstacles.dim == 4 * MAX_FIELD_SPHERES + 1


@pytest.mark.parametrize("name", ["", "a/b", "a\\b", "..\\x", ".", "..", 3])
def test_scenario_and_campaign_names_are_checked_alike(name: object) -> None:
    """Both name a default output folder (renders/<name>/, renders/campaigns/<name>/) and share one
    check: the campaign's own copy let a backslash through and said less."""
    from mj_transport.campaign.spec import parse_spec
    from mj_transport.errors import ScenarioError
    from mj_transport.scenario import load_scenario

    with pytest.raises(ScenarioError) as scenario_err:
        load_scenario("paper", {"name": name})
    with pytest.raises(ScenarioError) as campaign_err:
        parse_spec({"name": name, "base": "paper", "runs": 1})
    assert scenario_err.value.field == campaign_err.value.field == "name"
    assert str(scenario_err.value) == str(campaign_err.value)
    assert "without '/' or '\\'" in str(campaign_err.value)


# --- draws --------------------------------------------------------------------------------------


def test_draws_are_a_function_of_seed_and_run_and_stay_valid(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SMALL.format(runs=4)))
    a = IndependentSource(spec).ask(6)
    b = [IndependentSource(spec).draw(r) for r in (5, 2)]
    assert a[5] == b[0] and a[2] == b[1]
    assert len({d.seed for d in a}) == 6
    for d in a:
        drag = np.asarray(d.values["plant.drag"])
        assert drag.shape == (6,) and np.all((drag >= 0.2) & (drag <= 1.8))
        assert 1 <= len(d.obstacles or []) <= 3


def test_pairing_cells_share_the_draw_and_differ_only_in_the_grid_key(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SMALL.format(runs=2)))
    draw = IndependentSource(spec).draw(3)
    a, b = jobs_for(spec, draw)
    assert (a.index, b.index) == (6, 7) and a.run == b.run == 3 and a.seed == b.seed
    assert a.raw["controller"]["switching"]["enabled"] is True
    assert b.raw["controller"]["switching"]["enabled"] is False
    b.raw["controller"]["switching"]["enabled"] = True
    assert a.raw == b.raw


# --- worker -------------------------------------------------------------------------------------


def test_a_sphere_passed_through_between_states_is_unsafe_for_attribution_and_classification() -> None:
    """The point mass has no physics referee between its states: a rod that sweeps across a
    small sphere between states 2 and 3 makes state 3 the first unsafe one, and the run a
    clearance failure, although every recorded state clears the sphere."""
    from mj_transport.campaign.worker import classify

    K = 5
    x = np.zeros((K + 1, 12))
    x[:, 0] = x[:, 6] = np.linspace(-0.1, 0.1, K + 1)  # along x, 4 cm a step, the rod along y
    x[:, 1], x[:, 7] = 0.5, -0.5
    arrays = {
        "t": np.arange(K + 1) * 0.1,
        "x": x,
        "obstacle_centers": np.array([[0.0, 0.2, 0.0]]),  # between states 2 (x = -0.02) and 3 (x = 0.02)
        "obstacle_radii": np.array([0.015]),
        "obstacle_radii_controller": np.array([0.015]),
        "clearance": np.full((K + 1, 1), 0.005),
        "acbf_slack": np.zeros((K, 2)),
        "aclf_found": np.ones(K, dtype=bool),
        "acbf_found": np.ones(K, dtype=bool),
    }
    got = attribute(arrays)
    assert got["first_unsafe_time"] == pytest.approx(0.3) and got["attribution"] == "model"
    metrics = {"min_clearance": [0.005], "min_swept_clearance": [-0.015], "min_h": 0.005, "arrival_time": 1.0}
    assert classify(metrics) == "clearance"
    assert classify({**metrics, "min_swept_clearance": [0.004]}) == "ok"


def test_attribution_reads_the_first_unsafe_state_and_what_came_before() -> None:
    K = 10
    x = np.zeros((K + 1, 12))
    x[:, 0], x[:, 6] = 5.0, 6.0  # the rod from (5, 0, 0) to (6, 0, 0): h = 4 m off the unit sphere at 0
    arrays = {
        "t": np.arange(K + 1) * 0.1,
        "x": x,
        "obstacle_centers": np.zeros((1, 3)),
        "obstacle_radii_controller": np.ones(1),
        "clearance": np.ones((K + 1, 1)),
        "h": np.ones((K, 1)),
        "acbf_slack": np.zeros((K, 2)),
        "aclf_found": np.ones(K, dtype=bool),
        "acbf_found": np.ones(K, dtype=bool),
    }
    assert attribute(arrays)["first_unsafe_time"] is None
    arrays["h"][3, 0] = -0.5  # the controller's h at a noisy measurement: the true state is outside
    assert attribute(arrays)["first_unsafe_time"] is None
    x[6, 0], x[6, 6] = 0.99, 1.99  # h = -0.01 at the true state 6
    arrays["acbf_slack"][0, 0] = 1.0  # the rod's slack is not the obstacle filter's
    got = attribute(arrays)
    assert got["first_unsafe_time"] == pytest.approx(0.6) and got["attribution"] == "model"
    arrays["acbf_slack"][5, 1] = 0.1
    assert attribute(arrays)["attribution"] == "authority"
    arrays["acbf_slack"][5, 1] = 0.0
    arrays["acbf_found"][6] = False  # at the unsafe step, not before it
    assert attribute(arrays)["attribution"] == "model"
    # no safety filter: its columns are placeholders (found, no slack); neither explanation holds
    got = attribute(arrays, safety_filter=False)
    assert got["attribution"] == "no_filter" and got["first_unsafe_time"] == pytest.approx(0.6)
    arrays["aclf_found"][2] = False
    assert attribute(arrays, safety_filter=False)["attribution"] == "no_filter"
    arrays["clearance"][:] = 1.0
    x[6, 0], x[6, 6] = 5.0, 6.0
    assert attribute(arrays, safety_filter=False)["attribution"] is None  # never unsafe


def test_a_clearance_of_zero_is_a_touch_as_for_check_and_h_zero_is_safe() -> None:
    """classify and `check` (experiment.violations) agree: clearance 0 is unsafe; h = 0 lies on
    the boundary of the safe set h >= 0."""
    from mj_transport.campaign.worker import classify
    from mj_transport.experiment import violations
    from mj_transport.scenario import load_scenario

    base = {"contacts": 0, "min_clearance": [0.5, 0.0], "min_clearance_time": [1.0, 2.0], "arrival_time": 3.0}
    assert classify({**base, "min_h": 0.1}) == "clearance" and violations(base, load_scenario("paper"))
    assert classify({**base, "min_clearance": [0.5, 1e-9], "min_h": 0.0}) == "ok"


def test_a_plant_kinds_collision_radius_makes_a_segment_clearance_within_it_unsafe_as_for_check() -> None:
    """A plant kind of one's own without geometric clearance but with a collision radius: `check`
    calls a segment clearance within the radius a violation (its geometry touched), and so do
    classify and attribute (they read clearance 0 as the limit, the point mass's: both said safe)."""
    from mj_transport.campaign.worker import classify
    from mj_transport.experiment import violations
    from mj_transport.scenario import load_scenario

    paper = load_scenario("paper")
    metrics = {
        "contacts": 0,
        "min_clearance": [0.5],  # every state clear of the radius, and h >= 0 at them
        "min_clearance_time": [1.0],
        "min_swept_clearance": [0.1],  # within 0.2 m between two states
        "min_swept_clearance_time": [1.5],
        "min_h": 0.25,
        "collision_radius": 0.2,
        "arrival_time": 3.0,
    }
    assert violations(metrics, paper) and classify(metrics) == "clearance"  # was "ok"
    clear = {**metrics, "min_swept_clearance": [0.3]}
    assert not violations(clear, paper) and classify(clear) == "ok"
    at_radius = {**metrics, "min_clearance": [0.2], "min_swept_clearance": [0.2], "min_h": 0.0}
    assert violations(at_radius, paper) and classify(at_radius) == "clearance"  # c <= radius, as check
    mujoco = {**metrics, "geometric_clearance": [0.1]}  # measured: the geometry's own clearance
    assert classify(mujoco) == "ok"

    K = 5  # the rod along y sweeps along x past a sphere 2.5 cm above its line, 1 cm clear at x = 0
    x = np.zeros((K + 1, 12))
    x[:, 0] = x[:, 6] = np.linspace(-0.1, 0.1, K + 1)
    x[:, 1], x[:, 7] = 0.5, -0.5
    arrays = {
        "t": np.arange(K + 1) * 0.1,
        "x": x,
        "obstacle_centers": np.array([[0.0, 0.2, 0.025]]),  # passed between states 2 and 3
        "obstacle_radii": np.array([0.015]),
        "obstacle_radii_controller": np.array([0.0275]),  # the radius and the collision radius
        "clearance": np.full((K + 1, 1), 0.017),  # states 2 and 3, the nearest, clear the radius
        "collision_radius": np.asarray(0.0125),
        "acbf_slack": np.zeros((K, 2)),
        "aclf_found": np.ones(K, dtype=bool),
        "acbf_found": np.ones(K, dtype=bool),
    }
    assert attribute(arrays)["first_unsafe_time"] == pytest.approx(0.3)  # was None
    assert attribute({**arrays, "collision_radius": np.asarray(0.005)})["first_unsafe_time"] is None


def test_a_run_that_raises_is_an_error_with_its_message_and_one_too_long_a_timeout(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, SMALL.format(runs=1)))
    job = jobs_for(spec, IndependentSource(spec).draw(0))[0]
    bad = Job(**{**job.__dict__, "raw": {**job.raw, "duration": -1.0}})
    rec = run_job(bad)
    assert rec["outcome"] == "error" and "duration" in rec["message"]
    slow = Job(**{**job.__dict__, "raw": {**job.raw, "duration": 200.0}, "timeout": 0.2})
    backend = LocalBackend(1)
    try:
        (rec,) = list(backend.run([slow]))
    finally:
        backend.close()
    assert rec["outcome"] == "timeout" and rec["wall_time_s"] < 5.0


def test_a_run_time_limit_holds_where_no_alarm_can_raise(tmp_path: Path) -> None:
    """Outside the main thread no SIGALRM reaches the run (as when C code drops the alarm's
    exception, numba's cache loading its kernels through ctypes): the loop's own check of the
    deadline still ends it as a timeout, long before its 200 s of simulated time are done."""
    import threading

    spec = load_spec(_spec(tmp_path, SMALL.format(runs=1)))
    job = jobs_for(spec, IndependentSource(spec).draw(0))[0]
    slow = Job(**{**job.__dict__, "raw": {**job.raw, "duration": 200.0}, "timeout": 0.2})
    out: list[dict[str, Any]] = []
    thread = threading.Thread(target=lambda: out.append(run_job(slow)))
    thread.start()
    thread.join(timeout=60.0)
    assert not thread.is_alive() and out
    assert out[0]["outcome"] == "timeout" and "at step" in out[0]["message"] and out[0]["wall_time_s"] < 5.0


# --- campaigns ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three runs x two cells on two workers, every log kept."""
    tmp = tmp_path_factory.mktemp("small")
    spec = _spec(tmp, SMALL.format(runs=3))
    run_campaign(spec, CampaignOptions(workers=2, out=tmp / "w2", keep_logs="all"))
    return tmp


def test_results_are_equal_with_one_and_two_workers(small_campaign: Path) -> None:
    out = small_campaign / "w1"
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=1, out=out))
    assert [r["index"] for r in res.records] == list(range(6))
    assert _csv_without_wall(out / "results.csv") == _csv_without_wall(small_campaign / "w2" / "results.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["provenance"]["spec_hash"] == res.spec.hash
    assert set(summary["provenance"]["versions"]) >= {"mujoco", "osqp", "numpy"}
    assert (out / "report.md").is_file() and (out / "distributions.png").is_file()


def test_only_reruns_bit_for_bit(small_campaign: Path) -> None:
    out = small_campaign / "w2"
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=2, out=out, only=(1, 4)))
    assert [r["index"] for r in res.records] == [1, 4]
    assert all(r["same_as_campaign"] for r in res.records)
    for i in (1, 4):
        folder = "failures" if res.records[(i > 1)]["outcome"] != "ok" else "logs"
        with np.load(out / folder / str(i) / "log.npz") as a, np.load(out / "only" / str(i) / "log.npz") as b:
            timing = {k for k in a.files if k.endswith("_us")} | {"wall_time"}  # clocks, not results
            assert {"x", "u", "h", "theta_hat"} <= set(a.files) - timing
            for key in set(a.files) - timing:
                np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_resume_after_a_torn_runs_file_gives_each_index_once(small_campaign: Path, tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "resumed"
    out.mkdir()
    shutil.copy(small_campaign / "w2" / "campaign.json", out / "campaign.json")  # written before any run
    lines = (small_campaign / "w2" / "runs.jsonl").read_text().splitlines()
    (out / "runs.jsonl").write_text("\n".join(lines[:2]) + "\n" + lines[2][: len(lines[2]) // 2])
    with pytest.raises(Exception, match="--resume"):
        run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=2, out=out))
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=2, out=out, resume=True))
    assert res.new_runs == 4
    # the torn line is cut off, not kept: the file is valid JSON Lines again
    indices = [json.loads(line)["index"] for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted(indices) == list(range(6))
    assert _csv_without_wall(out / "results.csv") == _csv_without_wall(small_campaign / "w2" / "results.csv")


def test_resume_asking_for_fewer_runs_than_the_folder_holds_is_refused_and_changes_nothing(
    small_campaign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder of 3 runs per cell resumed with --runs 2 (or --until-halfwidth up to --max-runs
    2): one line naming the option and the 3 to give, exit 2, every file as it was. Before, it
    ran nothing, exited 0 and summarised the 3 runs per cell as if 2 had been asked."""
    import shutil

    out = tmp_path / "held"
    shutil.copytree(small_campaign / "w2", out)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    spec = str(small_campaign / "spec.toml")
    for extra, flag in (
        (["--runs", "2"], "--runs: got 2; expected at least 3"),
        (["--until-halfwidth", "0.4", "--max-runs", "2", "--runs", "1"], "--max-runs: got 2; expected at least 3"),
    ):
        assert main(["campaign", spec, "--out", str(out), "--workers", "1", "--resume", *extra]) == 2
        err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(err) == 1 and flag in err[0] and "runs up to 3 per cell" in err[0], err
        assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_ctrl_c_before_any_run_finished_leaves_campaign_json_alone(
    small_campaign: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Stopped before a run finished: campaign.json (what --resume reads) and an empty runs.jsonl,
    no tables, report or CSV of zero runs; the resume then runs everything."""
    import mj_transport.campaign.runner as runner

    class Interrupted:
        def run(self, jobs):  # type: ignore[no-untyped-def]
            raise KeyboardInterrupt
            yield  # a generator, as the backends' run

        def close(self) -> None:
            pass

    real = runner.make_backend
    monkeypatch.setattr(runner, "make_backend", lambda *a: Interrupted())
    out = tmp_path / "stopped"
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=2, out=out))
    assert res.interrupted and res.records == []
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json", "runs.jsonl"]
    monkeypatch.setattr(runner, "make_backend", real)
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(workers=2, out=out, resume=True))
    assert res.new_runs == 6 and (out / "summary.json").is_file()


def test_ctrl_c_stops_cleanly_and_resume_finishes(tmp_path: Path) -> None:
    spec = _spec(tmp_path, SMALL.format(runs=40).replace("duration = 2.0", "duration = 4.0"))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [*CLI, "campaign", str(spec), "--out", str(out), "--workers", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not runs.is_file() or len(runs.read_text().splitlines()) < 3):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err
    done = len(runs.read_text().splitlines())
    assert 3 <= done < 80
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "2", "--resume"]) == 0
    indices = [json.loads(line)["index"] for line in runs.read_text().splitlines()]
    assert sorted(indices) == list(range(80))


UNSAFE = """
name = "unsafe"
base = "collision"
runs = 2
seed = 3
[set]
"plant.kind" = "{plant}"
"controller.safety_filter" = false
"controller.estimation.models" = 11
[sample]
"metrics.goal_tolerance" = {{ uniform = [0.04, 0.06] }}  # leaves the dynamics alone
"""


@pytest.mark.parametrize(("plant", "outcome"), [("mujoco", "contact"), ("pointmass", "clearance")])
def test_an_unsafe_campaign_reports_it_and_its_failures_replay_with_check(
    tmp_path: Path, plant: str, outcome: str
) -> None:
    spec = _spec(tmp_path, UNSAFE.format(plant=plant))
    res = run_campaign(spec, CampaignOptions(workers=2, out=tmp_path / "out"))
    assert [r["outcome"] for r in res.records] == [outcome, outcome]
    rec = res.records[1]
    assert all(r["first_unsafe_time"] is not None for r in res.records)
    assert [r["attribution"] for r in res.records] == ["no_filter", "no_filter"]  # the spec turns the filter off
    assert res.summary["overall"]["attribution"] == {"authority": 0, "model": 0, "no_filter": 2}
    report = (tmp_path / "out" / "report.md").read_text()
    assert "0 with the QPs feasible" in report and "2 without the safety filter" in report
    failure = tmp_path / "out" / "failures" / "1"
    assert (failure / "log.npz").is_file()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    check = subprocess.run(
        [*CLI, "check", str(failure / "scenario.toml"), "--out", str(tmp_path / "check")],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 1, check.stdout + check.stderr
    m = json.loads((tmp_path / "check" / "metrics.json").read_text())
    assert m["contacts"] == rec["contacts"]
    from mj_transport.campaign.worker import least_clearance

    assert least_clearance(m) == rec["min_clearance"]  # the replay's own, between states included


def test_failures_key_decides_what_the_table_counts_and_what_is_kept(tmp_path: Path) -> None:
    """The same runs (2 s: none arrives) counted with every non-ok outcome, then with safety alone."""
    counts = {}
    for name, line in (("all", ""), ("safety", 'failures = ["contact", "clearance"]\n')):
        text = SMALL.format(runs=1).replace("seed = 7\n", "seed = 7\n" + line)
        res = run_campaign(_spec(tmp_path, text, f"{name}.toml"), CampaignOptions(workers=2, out=tmp_path / name))
        assert [r["outcome"] for r in res.records] == ["no_arrival", "no_arrival"]
        counts[name] = res.summary["overall"]["failure"]["count"]
        assert (tmp_path / name / "failures").is_dir() == (name == "all")  # failing runs keep their files
    assert counts == {"all": 2, "safety": 0}
    assert res.summary["failures"] == ["contact", "clearance"]


# --- Ray ----------------------------------------------------------------------------------------


def test_ray_gives_the_local_results(ray_cluster, small_campaign: Path) -> None:  # type: ignore[no-untyped-def]
    out = small_campaign / "ray"
    res = run_campaign(small_campaign / "spec.toml", CampaignOptions(backend="ray", out=out))
    assert not res.interrupted and len(res.records) == 6
    assert _csv_without_wall(out / "results.csv") == _csv_without_wall(small_campaign / "w2" / "results.csv")
    assert math.isfinite(res.throughput)


def test_every_bundled_campaign_loads_and_draws_a_valid_seeded_run() -> None:
    from mj_transport.campaign import bundled_campaigns
    from mj_transport.scenario import parse_scenario

    assert {"robustness", "wind", "drag_steps"} <= set(bundled_campaigns())
    for name in bundled_campaigns():
        spec = load_spec(name)
        draw = IndependentSource(spec).draw(0)
        for job in jobs_for(spec, draw):
            scenario = parse_scenario(job.raw, job.source)
            assert scenario.plant.seed == draw.seed  # every cell: the same disturbance seed


def test_until_halfwidth_adds_runs_until_every_interval_is_narrow_enough(tmp_path: Path) -> None:
    from mj_transport.campaign.stats import max_halfwidth

    spec = _spec(tmp_path, SMALL.format(runs=2).replace("duration = 2.0", "duration = 1.0"))
    opts = CampaignOptions(workers=2, out=tmp_path / "out", until_halfwidth=0.3, max_runs=20, keep_logs="none")
    res = run_campaign(spec, opts)
    per_cell = len(res.records) // 2
    assert len(res.records) == 2 * per_cell and per_cell % 2 == 0 and per_cell > 2
    assert max_halfwidth(res.summary) <= 0.3 or per_cell == 20
    shorter = summarize_first(res.records, per_cell - 2, res.spec.cells)
    assert max_halfwidth(shorter) > 0.3  # it did not run more than it needed


def test_until_halfwidth_logs_every_run_its_check_covers_on_a_resume(
    small_campaign: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A folder of 3 runs per cell resumed with --runs 1 --max-runs 3: the check covers the 3
    runs there, and its log line says 3 per cell. Before, it said 1 (the --runs asked)."""
    import logging
    import shutil

    out = tmp_path / "held"
    shutil.copytree(small_campaign / "w2", out)
    opts = CampaignOptions(workers=1, out=out, resume=True, runs=1, until_halfwidth=0.49, max_runs=3)
    with caplog.at_level(logging.INFO, logger="mj_transport.campaign.runner"):
        res = run_campaign(small_campaign / "spec.toml", opts)
    assert res.new_runs == 0 and len(res.records) == 6
    checks = [r.getMessage() for r in caplog.records if "halfwidth" in r.getMessage()]
    # One check over the 3 runs: before, the same 3 were checked again at 1, 2 and 3 runs per cell.
    assert len(checks) == 1 and checks[0].startswith("3 runs per cell: "), checks


def summarize_first(records: list, per_cell: int, cells: list) -> dict:
    from mj_transport.campaign.stats import summarize

    return summarize([r for r in records if r["run"] < per_cell], cells)


def test_a_search_source_gets_each_batch_told_before_it_is_asked_again(tmp_path: Path) -> None:
    from mj_transport.campaign.source import make_draw, unit_dimensions

    spec = load_spec(_spec(tmp_path, SMALL.format(runs=4).replace("duration = 2.0", "duration = 1.0")))
    plain = IndependentSource(spec).draw(1)
    assert make_draw(spec, 1, plain.u) == Draw(1, plain.seed, plain.u, plain.values, plain.obstacles)

    class Proposals:
        """Proposes the unit cube's centre shifted by the batch number; records what it was told."""

        def __init__(self) -> None:
            self.next_run, self.told, self.asked_after = 0, [], []

        def ask(self, n: int) -> list[Draw]:
            self.asked_after.append(len(self.told))
            out = []
            for _ in range(n):
                u = {name: [0.3 + 0.1 * len(self.asked_after)] * dim for name, dim in unit_dimensions(spec)}
                out.append(make_draw(spec, self.next_run, u))
                self.next_run += 1
            return out

        def tell(self, records) -> None:  # type: ignore[no-untyped-def]
            self.told += list(records)

    source = Proposals()
    res = run_campaign(spec, CampaignOptions(workers=2, out=tmp_path / "out", source=source, batch=2))
    assert source.asked_after == [0, 4]  # two draws x two cells told before the second batch
    assert [r["index"] for r in res.records] == list(range(8))
    assert res.records[7]["u"]["plant.drag"] == [0.5] * 6
    assert res.records[7]["values"]["plant.drag"] == pytest.approx([0.2 + 0.5 * 1.6] * 6)


# --- your own controller through a campaign ------------------------------------------------------


def test_a_custom_controller_runs_through_the_campaign(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``CampaignOptions.controller`` puts a factory (by import path) through the same draws and referee."""
    monkeypatch.syspath_prepend(str(ROOT / "examples"))  # spawned workers start with this process's sys.path
    spec = load_spec(_spec(tmp_path, SMALL.format(runs=1)))
    mine = run_campaign(
        spec,
        CampaignOptions(workers=1, out=tmp_path / "mine", keep_logs="all", controller="plain_cbf:PlainCbf"),
    )
    paper = run_campaign(spec, CampaignOptions(workers=1, out=tmp_path / "paper", keep_logs="all"))
    assert len(mine.records) == len(paper.records) == 2
    for rec, ref in zip(mine.records, paper.records, strict=True):
        assert rec["outcome"] != "error", rec.get("message")
        assert rec["index"] == ref["index"] and rec["values"] == ref["values"]  # the same draws
    logs = sorted((tmp_path / "mine").rglob("log.npz"))
    assert logs
    import numpy as np

    with np.load(logs[0]) as a:
        assert "u" in a.files and "j_star" not in a.files  # the plain controller ran, not the paper's


def test_a_bad_controller_path_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _spec(tmp_path, SMALL.format(runs=1))
    assert main(["campaign", str(path), "--out", str(tmp_path / "o"), "--controller", "no_such_module:F"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controller" in err[0]


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--run-timeout", "nan"], "--run-timeout"),
        (["--run-timeout", "inf"], "--run-timeout"),
        (["--max-runs", "4"], "--max-runs"),
        (["--address", "127.0.0.1:6379"], "--address"),
        (["--video-worst", "-1"], "--video-worst"),
        (["--until-halfwidth", "0.3", "--max-runs", "1"], "--max-runs"),  # the spec's 2 runs start it
    ],
)
def test_a_bad_campaign_option_is_one_line_before_any_run(tmp_path: Path, capsys, argv: list[str], named: str) -> None:
    spec = _spec(tmp_path, SMALL.format(runs=2))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err and not (tmp_path / "out").exists()


def test_resume_and_only_refuse_another_controller_or_spec_and_the_redraws_count_once(
    small_campaign: Path, tmp_path: Path
) -> None:
    from mj_transport.campaign.stats import summarize

    done = small_campaign / "w2"
    spec = small_campaign / "spec.toml"
    with pytest.raises(Exception, match="--controller"):
        run_campaign(spec, CampaignOptions(out=done, resume=True, controller="controllers:TransportController"))
    other = _spec(tmp_path, SMALL.format(runs=3).replace("seed = 7", "seed = 8"), "other.toml")
    with pytest.raises(Exception, match="another spec"):
        run_campaign(other, CampaignOptions(out=done, only=[1]))
    with pytest.raises(Exception, match="no such records"):
        run_campaign(spec, CampaignOptions(out=done, only=[999]))
    records = [json.loads(line) for line in (done / "runs.jsonl").read_text().splitlines()]
    for r in records:  # as if run k had needed k + 1 redraws: its two cells share that draw
        r["redraws"] = r["run"] + 1
    per_run = {r["run"]: r["redraws"] for r in records}
    assert sum(per_run.values()) == 6 and len(records) == 6
    overall = summarize(records, load_spec(spec).cells)["overall"]
    assert overall["invalid_draws"] == sum(per_run.values())  # not once per cell


def test_resume_refuses_a_folder_of_runs_without_campaign_json(small_campaign: Path, tmp_path: Path) -> None:
    """Runs without a campaign.json (a falsification's folder: search-biased draws of its own
    spec) are not resumed as this campaign's: before, they were counted and summarised with it."""
    import shutil

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    shutil.copy(small_campaign / "w2" / "runs.jsonl", foreign / "runs.jsonl")
    before = (foreign / "runs.jsonl").read_text()
    with pytest.raises(ScenarioError, match=r"no campaign\.json"):
        run_campaign(small_campaign / "spec.toml", CampaignOptions(out=foreign, resume=True))
    assert (foreign / "runs.jsonl").read_text() == before and not (foreign / "campaign.json").exists()
    assert main(["campaign", str(small_campaign / "spec.toml"), "--resume", "--out", str(foreign)]) == 2


def test_the_resume_hint_repeats_every_option_that_decides_the_runs() -> None:
    import argparse

    from mj_transport.campaign.cli import _resume_command

    args = argparse.Namespace(
        spec="robustness", runs=40, workers=2, backend="ray", address=None, run_timeout=30.0,
        until_halfwidth=None, max_runs=None, video_worst=0, keep_logs="failures", controller="m:C",
    )  # fmt: skip
    cmd = _resume_command(args, Path("out"))
    assert cmd[:6] == ["mj-transport", "campaign", "robustness", "--out", "out", "--resume"]
    for pair in (["--runs", "40"], ["--backend", "ray"], ["--run-timeout", "30.0"], ["--controller", "m:C"]):
        assert any(cmd[i : i + 2] == pair for i in range(len(cmd))), (pair, cmd)


def test_a_sampled_vector_key_the_base_file_leaves_out_takes_its_size_from_the_default(tmp_path: Path) -> None:
    """paper.toml sets no plant.wind: the draws still have the default's three components."""
    spec = load_spec(
        _spec(tmp_path, 'name = "w"\nbase = "paper"\nruns = 2\n[sample]\n"plant.wind" = { uniform = [-0.5, 0.5] }\n')
    )
    (dist,) = spec.sample
    assert dist.size == 3
    draw = IndependentSource(spec).draw(0)
    assert len(draw.values["plant.wind"]) == 3 and draw.redraws == 0


def test_the_seed_column_is_the_seed_the_run_used_when_the_grid_fixes_it(tmp_path: Path) -> None:
    text = 'name = "s"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\n[grid]\n"plant.seed" = [11, 12]\n'
    spec = load_spec(_spec(tmp_path, text))
    jobs = jobs_for(spec, IndependentSource(spec).draw(0))
    assert [j.seed for j in jobs] == [11, 12] == [j.raw["plant"]["seed"] for j in jobs]
    free = load_spec(_spec(tmp_path, SMALL.format(runs=1), "free.toml"))
    draw = IndependentSource(free).draw(0)
    assert {j.seed for j in jobs_for(free, draw)} == {draw.seed}  # not fixed: the run's own seed


def test_runs_use_the_numba_kernels_unless_the_base_or_the_campaign_sets_them(tmp_path: Path) -> None:
    """Unset: the campaign's runs get CAMPAIGN_KERNELS; a value in [set], [grid] or the base stays."""
    from mj_transport.campaign.spec import CAMPAIGN_KERNELS

    assert CAMPAIGN_KERNELS == "numba"  # numba is a dependency of the package
    head = 'name = "k"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\n'
    unset = load_spec(_spec(tmp_path, f'base = "paper"\n{head}'))
    assert [j.raw["controller"]["kernels"] for j in jobs_for(unset, IndependentSource(unset).draw(0))] == ["numba"]
    grid = load_spec(_spec(tmp_path, f'base = "paper"\n{head}[grid]\n"controller.kernels" = ["python", "numba"]\n'))
    assert [j.raw["controller"]["kernels"] for j in jobs_for(grid, IndependentSource(grid).draw(0))] == [
        "python",
        "numba",
    ]
    _spec(tmp_path, 'base = "paper"\n[controller]\nkernels = "python"\n', "python_base.toml")
    based = load_spec(_spec(tmp_path, f'base = "python_base.toml"\n{head}', "based.toml"))
    assert based.scenario_raw({}, {}, None)["controller"]["kernels"] == "python"


def test_draws_are_checked_with_the_collision_radius_of_their_own_plant_geometry() -> None:
    """A quadrotor's arm length moves its rotors: the radius a draw is checked with is its own,
    not the first draw's of the same plant kind."""
    from mj_transport.campaign.source import _radius
    from mj_transport.scenario import load_scenario

    short = load_scenario("paper_quadrotor", {"plant.quadrotor.arm_length": 0.1})
    long = load_scenario("paper_quadrotor", {"plant.quadrotor.arm_length": 0.4})
    r_short, r_long = _radius(short)[1], _radius(long)[1]
    assert r_long > r_short + 0.2
    assert _radius(load_scenario("paper_quadrotor", {"plant.quadrotor.arm_length": 0.1}))[1] == r_short


def test_an_out_folder_that_cannot_be_made_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    spec = _spec(tmp_path, SMALL.format(runs=1))
    assert main(["campaign", str(spec), "--out", "/proc/no_such_folder/out"]) == 2  # procfs makes no folders
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "cannot be made" in err[0]


def test_a_plant_kind_registered_here_reaches_the_spawned_workers(tmp_path: Path, monkeypatch) -> None:
    """Workers start with the built-in kinds; the jobs carry the ones this process added."""
    from mj_transport.plants import registry

    kind = registry.PlantKind(name="pointmass_copy", factory="mj_transport.plants.pointmass:PointMassPlant")
    monkeypatch.setitem(registry._KINDS, kind.name, kind)
    assert registry.added_kinds() == (kind,)
    text = 'name = "k"\nbase = "paper"\nruns = 2\n[set]\n"plant.kind" = "pointmass_copy"\nduration = 0.3\n'
    result = run_campaign(load_spec(_spec(tmp_path, text)), CampaignOptions(workers=2, out=tmp_path / "o"))
    assert [r["outcome"] for r in result.records] == ["no_arrival", "no_arrival"], result.records[0]["message"]


def test_an_unsafe_run_of_a_controller_that_logs_no_qp_is_scored_not_an_error() -> None:
    """attribute() on a log without the QPs' outcomes: when it was first unsafe, not why."""
    K = 4
    x = np.zeros((K + 1, 12))
    x[:, 0], x[:, 6] = 0.5, 1.5  # inside the unit sphere's inflated radius 1.0 from the start
    arrays = {"t": np.arange(K + 1) * 0.1, "x": x, "obstacle_centers": np.zeros((1, 3))}
    arrays["obstacle_radii_controller"] = np.ones(1)
    got = attribute(arrays)
    assert got == {"first_unsafe_time": 0.0, "slack_before": None, "failed_before": None, "attribution": None}


def test_a_campaign_leaves_the_processs_matplotlib_alone(tmp_path: Path) -> None:
    """Its figures are drawn on their own Agg canvases: no pyplot, no backend chosen."""
    spec = _spec(tmp_path, SMALL.format(runs=1).replace("duration = 2.0", "duration = 0.2"))
    code = (
        "import sys; from mj_transport.campaign import run_campaign, CampaignOptions, load_spec; "
        f"run_campaign(load_spec({str(spec)!r}), CampaignOptions(workers=1, out={str(tmp_path / 'o')!r})); "
        "print('matplotlib.pyplot' in sys.modules)"
    )
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert got.stdout.strip().splitlines()[-1] == "False" and (tmp_path / "o" / "distributions.png").is_file()


def test_runs_that_end_in_error_are_counted_and_a_campaign_of_errors_only_exits_1(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    (tmp_path / "boom_controller.py").write_text(
        "class Boom:\n"
        "    def __init__(self, config, x0, dt):\n        pass\n"
        "    def step(self, x):\n        raise RuntimeError('boom at the first step')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers start with this process's sys.path
    spec = _spec(tmp_path, SMALL.format(runs=1))
    argv = ["campaign", str(spec), "--workers", "1", "--controller", "boom_controller:Boom"]
    argv += ["--out", str(tmp_path / "o")]
    assert main(argv) == 1  # every run raised: was 0
    got = capsys.readouterr()
    assert "2 runs ended in error; the most common message (2): RuntimeError: boom at the first step" in got.out
    raised = [line for line in got.err.splitlines() if "raised" in line]  # besides the progress lines
    assert raised == [
        "mj-transport campaign: every run (2) raised; the first, run 0: RuntimeError: boom at the first step"
    ]
    for name in ("runs.jsonl", "results.csv", "summary.json", "table.txt", "report.md"):
        assert (tmp_path / "o" / name).is_file(), name
    assert main([*argv, "--only", "1"]) == 1  # a re-run of one that raised
    assert "every run (1) raised; the first, run 1: RuntimeError" in capsys.readouterr().err


def test_an_unreachable_ray_address_is_one_line_and_exit_2_without_a_cluster(tmp_path: Path, capsys) -> None:
    import socket

    with socket.socket() as closed:  # bound, not listening: a connection to it is refused
        closed.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{closed.getsockname()[1]}"
        spec = _spec(tmp_path, SMALL.format(runs=2))
        t0 = time.perf_counter()
        for given in (address, f"ray://{address}"):
            argv = ["campaign", str(spec), "--backend", "ray", "--address", given, "--out", str(tmp_path / "o")]
            assert main(argv) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith(f"mj-transport: --address: got '{given}'"), err
            assert f"no Ray cluster answers at {address}" in err[0]
        assert time.perf_counter() - t0 < 10.0  # refused, not waited for
    assert not (tmp_path / "o").exists()  # before any run or output


@contextlib.contextmanager
def _tcp_server(answer: bytes | None) -> Iterator[str]:
    """A TCP server on 127.0.0.1 that is not Ray: it reads what comes and sends ``answer`` (None:
    says nothing and holds the connection; b"": closes it). Yields its ``host:port``."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                conn, _ = server.accept()
                held.append(conn)
                conn.recv(64)
                if answer is not None:
                    conn.sendall(answer)
                    if not answer:
                        conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()
        for conn in held:
            conn.close()


@pytest.mark.parametrize("answer", [b"HTTP/1.1 400 Bad Request\r\n\r\n", b"", None])
def test_a_ray_address_where_another_service_listens_is_one_line_and_exit_2(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch, answer: bytes | None
) -> None:
    """A port that accepts the connection but is not Ray's (an HTTP server, one that closes, one
    that says nothing): the TCP probe passed and ray.init then waited more than 2 minutes,
    repeating "Failed to connect to GCS". Now a gRPC server must answer the HTTP/2 preface."""
    from mj_transport.campaign import backends

    monkeypatch.setattr(backends, "CONNECT_TIMEOUT_S", 0.5)
    spec = _spec(tmp_path, SMALL.format(runs=2))
    with _tcp_server(answer) as address:
        t0 = time.perf_counter()
        argv = ["campaign", str(spec), "--backend", "ray", "--address", address, "--out", str(tmp_path / "o")]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"mj-transport: --address: got '{address}'"), err
        assert f"something accepts connections at {address} but is not a Ray cluster" in err[0]
        assert time.perf_counter() - t0 < 5.0
    assert not (tmp_path / "o").exists()


def test_a_ray_address_whose_server_speaks_http2_passes_the_probe() -> None:
    """What Ray's head (a gRPC server) answers the preface with: a SETTINGS frame (type 4)."""
    from mj_transport.campaign.backends import check_address

    with _tcp_server(b"\x00\x00\x06\x04\x00\x00\x00\x00\x00\x00\x03\x00\x00\x00\x64") as address:
        check_address(address, timeout_s=2.0)
        check_address(f"ray://{address}", timeout_s=2.0)


SETTINGS_FRAME = b"\x00\x00\x06\x04\x00\x00\x00\x00\x00\x00\x03\x00\x00\x00\x64"  # what a gRPC server answers


def _self_signed(folder: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1 and its key (PEM), made with the ``cryptography``
    package or the ``openssl`` command; the test is skipped where there is neither."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    try:
        import datetime

        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError:
        import shutil

        openssl = shutil.which("openssl")
        if openssl is None:
            pytest.skip("neither the cryptography package nor openssl is available to make a certificate")
        made = subprocess.run(
            [openssl, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(key), "-out", str(cert), "-days", "2", "-subj", "/CN=127.0.0.1"],
            capture_output=True, check=False, timeout=30,
        )  # fmt: skip
        if made.returncode != 0:
            pytest.skip(f"openssl could not make a certificate: {made.stderr.decode(errors='replace')[-200:]}")
        return cert, key
    private = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = datetime.datetime.now(datetime.UTC)
    certificate = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(private.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=2))
        .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
        .sign(private, hashes.SHA256())
    )
    cert.write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
    key.write_bytes(
        private.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
    )
    return cert, key


@contextlib.contextmanager
def _tls_server(cert: Path, key: Path, answer: bytes) -> Iterator[str]:
    """A TLS server on 127.0.0.1 with ``cert`` (ALPN h2, as gRPC's): after each handshake it reads
    what comes and sends ``answer``. Yields its ``host:port``."""
    import socket
    import ssl
    import threading

    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.load_cert_chain(str(cert), str(key))
    ctx.set_alpn_protocols(["h2"])
    server = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                raw, _ = server.accept()
                held.append(raw)
                try:
                    conn = ctx.wrap_socket(raw, server_side=True)
                except (OSError, ssl.SSLError):
                    continue  # a client that refused our certificate
                held.append(conn)
                conn.recv(64)
                conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"127.0.0.1:{server.getsockname()[1]}"
    finally:
        server.close()
        for conn in held:
            conn.close()


@pytest.mark.parametrize("answer", [None, b"", b"HTTP/1.1 400 Bad Request\r\n\r\n", SETTINGS_FRAME])
def test_a_ray_address_with_tls_must_complete_a_tls_handshake(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch, answer: bytes | None
) -> None:
    """With RAY_USE_TLS the probe only connected: any port that accepted passed, and ray.init then
    waited. Now a plain TCP server (silent, closing, answering in clear, even with a SETTINGS
    frame) is refused with one line within the time, exit 2, as a port where nothing listens."""
    import socket

    from mj_transport.campaign import backends
    from mj_transport.campaign.backends import check_address

    def init(**kwargs: Any) -> None:  # the probe passed: ray.init would wait minutes
        raise ConnectionError("the probe let it through")

    monkeypatch.setenv("RAY_USE_TLS", "1")
    monkeypatch.setattr(backends, "CONNECT_TIMEOUT_S", 0.5)
    monkeypatch.setattr("ray.init", init)
    spec = _spec(tmp_path, SMALL.format(runs=2))
    with _tcp_server(answer) as address:
        t0 = time.perf_counter()
        argv = ["campaign", str(spec), "--backend", "ray", "--address", address, "--out", str(tmp_path / "o")]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"mj-transport: --address: got '{address}'"), err
        assert f"something accepts connections at {address} but completes no TLS handshake" in err[0], err
        assert time.perf_counter() - t0 < 5.0
    assert not (tmp_path / "o").exists()
    with socket.socket() as free:  # a port where nothing listens
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    with pytest.raises(ScenarioError, match="no Ray cluster answers"):
        check_address(f"127.0.0.1:{port}", timeout_s=0.5)


def test_a_ray_address_with_tls_passes_where_a_tls_grpc_server_answers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A TLS server (a self-signed certificate made here) that answers the preface with a SETTINGS
    frame passes, without RAY_TLS_* files and with them (its own certificate as the CA, and as the
    client's); one that completes the handshake and then says nothing is not Ray; a CA that did
    not sign the server's certificate is refused; a RAY_TLS_* file that cannot be read is one line
    naming the variable."""
    from mj_transport.campaign.backends import check_address

    cert, key = _self_signed(tmp_path)
    (tmp_path / "other").mkdir()
    other, _ = _self_signed(tmp_path / "other")
    monkeypatch.setenv("RAY_USE_TLS", "1")
    for name in ("RAY_TLS_SERVER_CERT", "RAY_TLS_SERVER_KEY", "RAY_TLS_CA_CERT"):
        monkeypatch.delenv(name, raising=False)
    with _tls_server(cert, key, SETTINGS_FRAME) as address:
        check_address(address, timeout_s=2.0)
        check_address(f"ray://{address}", timeout_s=2.0)
        monkeypatch.setenv("RAY_TLS_SERVER_CERT", str(cert))
        monkeypatch.setenv("RAY_TLS_SERVER_KEY", str(key))
        monkeypatch.setenv("RAY_TLS_CA_CERT", str(cert))
        check_address(address, timeout_s=2.0)
        monkeypatch.setenv("RAY_TLS_CA_CERT", str(other))
        with pytest.raises(ScenarioError, match=r"completes no TLS handshake.*certificate verify failed"):
            check_address(address, timeout_s=2.0)
        monkeypatch.setenv("RAY_TLS_CA_CERT", str(tmp_path / "missing.pem"))
        with pytest.raises(ScenarioError, match=r"^RAY_TLS_CA_CERT: got '.*missing.pem'; a PEM file"):
            check_address(address, timeout_s=2.0)
    monkeypatch.delenv("RAY_TLS_CA_CERT")
    with _tls_server(cert, key, b"") as address, pytest.raises(ScenarioError, match=r"preface over TLS.*sent nothing"):
        check_address(address, timeout_s=0.5)
    monkeypatch.setenv("RAY_USE_TLS", "0")  # without TLS, a cleartext preface to a TLS port is no gRPC answer
    with _tls_server(cert, key, SETTINGS_FRAME) as address, pytest.raises(ScenarioError, match="is not a Ray cluster"):
        check_address(address, timeout_s=0.5)


@pytest.mark.parametrize(
    ("address", "endpoint"),
    [
        ("10.0.0.5:6380", ("10.0.0.5", 6380)),
        ("head", ("head", 6379)),
        ("ray://head", ("head", 10001)),
        ("ray://head:9000", ("head", 9000)),
        ("[::1]:6379", ("::1", 6379)),
        ("auto", None),
        ("local", None),
        ("head:", "expected host:port"),
        ("head:port", "expected host:port"),
        ("a:b:c", "expected host:port"),
        ("head:70000", "1..65535"),
        ("ray://", "expected host:port"),
    ],
)
def test_ray_addresses_are_read_as_ray_reads_them(address: str, endpoint: Any) -> None:
    from mj_transport.campaign.backends import ray_endpoint
    from mj_transport.errors import ScenarioError

    if isinstance(endpoint, str):
        with pytest.raises(ScenarioError, match=f"--address: got '{address}'.*{endpoint}"):
            ray_endpoint(address)
    else:
        assert ray_endpoint(address) == endpoint


def test_a_ray_address_that_does_not_answer_in_time_names_the_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    import socket

    from mj_transport.campaign.backends import check_address
    from mj_transport.errors import ScenarioError

    def silent(endpoint: tuple[str, int], timeout: float) -> None:
        raise TimeoutError("timed out")

    monkeypatch.setattr(socket, "create_connection", silent)
    with pytest.raises(ScenarioError, match=r"--address: got '10.0.0.5:6379'; .*\(no answer within 2 s\)"):
        check_address("10.0.0.5:6379", timeout_s=2.0)
    check_address("auto", timeout_s=2.0)  # Ray finds the cluster itself: nothing to try


def test_a_fixed_obstacle_field_can_be_set_or_gridded_whole(tmp_path: Path) -> None:
    """'obstacles' as a whole list in [set] or [grid] (an empty field, or one of several fixed
    fields) is a scenario value like any other (`run --set obstacles=[]` took it; a campaign
    refused it); a part of it, or beside the random [obstacles] table, is one line naming it."""
    from mj_transport.campaign.spec import parse_spec
    from mj_transport.scenario import parse_scenario

    head = 'name = "f"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\n'
    spec = load_spec(_spec(tmp_path, head + '"obstacles" = []\n', "empty.toml"))
    assert parse_scenario(spec.scenario_raw(spec.cells[0], {}, None), spec.base_source).obstacles == ()
    field = "[{ center = [0.0, 0.0, 0.0], radius = 0.5 }]"
    grid = load_spec(_spec(tmp_path, head + f'[grid]\n"obstacles" = [[], {field}]\n', "grid.toml"))
    radii = [
        [o.radius for o in parse_scenario(grid.scenario_raw(c, {}, None), grid.base_source).obstacles]
        for c in grid.cells
    ]
    assert radii == [[], [0.5]]
    field_table = "[obstacles]\ncount = [1, 2]\nradius = [0.2, 0.3]\nregion = [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]\n"
    import tomllib

    for text, named in (
        (head + '"obstacles" = []\n' + field_table, 'set."obstacles"'),
        (head + '"obstacles.0.radius" = 1.0\n', 'set."obstacles.0.radius"'),
        (head + '[sample]\n"obstacles" = { uniform = [0.0, 1.0] }\n', 'sample."obstacles"'),
    ):
        with pytest.raises(ScenarioError) as exc:
            parse_spec(tomllib.loads(text), str(tmp_path / "x.toml"))
        assert exc.value.field == named


def test_long_cell_labels_are_wrapped_on_the_plot_axis_without_a_layout_warning(tmp_path: Path) -> None:
    """A grid over whole obstacle fields gives cell labels hundreds of characters long: the
    cells plot wraps them to at most three lines (matplotlib warned 'Tight layout not applied')."""
    import warnings

    from mj_transport.campaign.outputs import _tick_label

    field = ", ".join(f"{{ center = [{i}.0, 9.0, 0.0], radius = 0.2 }}" for i in range(8))
    text = (
        'name = "long"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\nduration = 0.3\n'
        f'"controller.estimation.models" = 11\n[grid]\n"obstacles" = [[], [{field}]]\n'
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        res = run_campaign(_spec(tmp_path, text), CampaignOptions(workers=1, out=tmp_path / "out"))
    assert (tmp_path / "out" / "cells.png").is_file()
    label = _tick_label(res.summary["cells"][1])
    assert len(label.splitlines()) == 3 and label.endswith("(cell 1)")
    assert all(len(line) <= 40 for line in label.splitlines())


def test_the_failure_rate_of_a_discrete_key_is_plotted_at_each_of_its_values() -> None:
    """failure_vs_keys.png: a choice of u_max 3, 6 or 20 is drawn at 3, 6 and 20, one point each
    (quantile bins drew it at their middles, 4.1, 6.9 and 13.9, a boolean at 0.375 and 0.875,
    and could put two values in one bin); a continuous key keeps bins of equal counts."""
    from mj_transport.campaign.outputs import rate_by_value

    x = np.array([3.0, 3.0, 6.0, 6.0, 6.0, 6.0, 6.0, 20.0])
    pos, rates = rate_by_value(x, np.array([1.0, 0, 1, 0, 0, 0, 0, 0]))
    assert pos.tolist() == [3.0, 6.0, 20.0] and rates.tolist() == [0.5, 0.2, 0.0]
    x = np.array([3.0] * 500 + [6.0] + [20.0] * 499)  # one run at 6: binned, it joined the 20s
    pos, rates = rate_by_value(x, (x == 6.0).astype(float))
    assert pos.tolist() == [3.0, 6.0, 20.0] and rates.tolist() == [0.0, 1.0, 0.0]
    x = np.linspace(0.0, 1.0, 800)
    pos, rates = rate_by_value(x, (x > 0.5).astype(float))
    assert len(pos) == 8 and rates[0] == 0.0 and rates[-1] == 1.0 and np.all(np.diff(pos) > 0)


def test_grid_values_that_differ_as_booleans_and_numbers_are_distinct() -> None:
    from mj_transport.campaign.spec import _same_value

    assert _same_value(5, 5.0) and _same_value([1, {"a": 2}], [1.0, {"a": 2.0}])
    assert not _same_value(True, 1) and not _same_value([0], [False]) and not _same_value("5", 5)
    assert not _same_value([1, 2], [1, 2, 3]) and not _same_value({"a": 1}, {"b": 1})


def test_only_names_each_record_with_its_run_and_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--only takes record indices (run * cells + cell): record 1 of a two-cell grid is run 0's
    second cell, which the command printed as 'run 1'."""
    text = (
        'name = "two"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\nduration = 0.3\n'
        '"controller.estimation.models" = 11\n[grid]\n"controller.switching.enabled" = [true, false]\n'
    )
    assert main(["campaign", str(_spec(tmp_path, text)), "--out", str(tmp_path / "out"), "--only", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("record 1 (run 0, cell 1): ") and "run 1:" not in out


def test_unquoted_dotted_keys_set_sample_and_grid_those_keys_and_keep_the_bases_others(tmp_path: Path) -> None:
    """TOML reads `controller.u_max = 10.0` (no quotes) under [set] as the table
    `controller = { u_max = 10.0 }`, which replaced the base's whole controller table: on
    `collision` its `safety_filter = false` silently went back to true. A table at a scenario
    table's key is now read as the dotted keys it holds, in [set], [sample] and [grid] alike."""
    import tomllib

    from mj_transport.campaign.spec import parse_spec

    head = 'name = "unquoted"\nbase = "collision"\nruns = 1\n'
    text = (
        head + '[set]\nplant.kind = "pointmass"\nduration = 1.0\ncontroller.u_max = 10.0\n'
        "[sample]\nplant.gust.intensity = { uniform = [0.0, 0.5] }\n"
        "[grid]\ncontroller.acbf.margin = [0.05, 0.1]\n"
    )
    spec = parse_spec(tomllib.loads(text), str(tmp_path / "x.toml"))
    assert spec.fixed == {"plant.kind": "pointmass", "duration": 1.0, "controller.u_max": 10.0}
    assert [d.key for d in spec.sample] == ["plant.gust.intensity"]
    assert spec.grid == (("controller.acbf.margin", (0.05, 0.1)),)
    raw = spec.scenario_raw(spec.cells[1], {"plant.gust.intensity": 0.2}, None)
    assert raw["controller"]["safety_filter"] is False and raw["controller"]["u_max"] == 10.0
    assert raw["plant"]["drag"] == [1.0] * 6 and raw["plant"]["gust"] == {"intensity": 0.2}
    # a pose stays a value; a key given both ways is one line naming it
    pose = '[set]\n"transport.goal" = { center = [3.5, 4.0, 4.0], direction = [1.0, 0.0, 0.0] }\n'
    assert parse_spec(tomllib.loads(head + pose), "x.toml").fixed["transport.goal"]["direction"] == [1.0, 0.0, 0.0]
    with pytest.raises(ScenarioError) as exc:
        parse_spec(tomllib.loads(head + '[set]\n"controller.u_max" = 5.0\ncontroller.u_max = 6.0\n'), "x.toml")
    assert exc.value.field == 'set."controller.u_max"'
    with pytest.raises(ScenarioError) as exc:
        parse_spec(tomllib.loads(head + "[set]\ncontroller.u_maxx = 6.0\n"), "x.toml")
    assert exc.value.field == 'set."controller.u_maxx"'


NEVER_PLACED = """
name = "never"
base = "paper"
runs = 2
seed = 1
[set]
"plant.kind" = "pointmass"
[obstacles]
count = [1, 1]
radius = [50.0, 50.0]                          # covers the start wherever its centre is
region = [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1]]
"""


def test_a_campaign_whose_every_draw_is_invalid_is_one_line_exit_2_and_leaves_no_campaign_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """No run can be made: one line naming the drawn table and the last draw's problem, exit 2,
    and neither campaign.json nor an empty runs.jsonl left to claim a campaign; a folder that was
    there keeps what it held (an earlier campaign.json byte for byte)."""
    from mj_transport.campaign import source

    monkeypatch.setattr(source, "MAX_REDRAWS", 5)  # the same refusal, 200 times sooner
    spec = _spec(tmp_path, NEVER_PLACED)
    fresh = tmp_path / "made" / "here"
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(fresh)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("mj-transport: obstacles: ") and "no run can be made" in err[0]
    assert "transport.start" in err[0] and "inside obstacles[0]" in err[0]
    assert not (tmp_path / "made").exists()  # the folders this call made are gone again

    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "notes.txt").write_text("mine")
    meta = json.dumps({"provenance": {"spec_hash": load_spec(spec).hash}, "options": {"runs": 9}})
    (kept / "campaign.json").write_text(meta)  # a campaign stopped before its first run
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(kept), "--resume"]) == 2
    assert sorted(p.name for p in kept.iterdir()) == ["campaign.json", "notes.txt"]
    assert (kept / "campaign.json").read_text() == meta and (kept / "notes.txt").read_text() == "mine"


DERIVED = ("results.csv", "summary.json", "table.txt", "report.md", "distributions.png", "cells.png")


def _only_two_drawable(monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs 0 and 1 can be drawn; every draw of run 2 and later is invalid (3 redraws each)."""
    from mj_transport.campaign import source

    real = source.make_draw

    def only_two(spec, run, u, seed_key=None):  # type: ignore[no-untyped-def]
        if run >= 2:
            raise ScenarioError("obstacles", f"draw of run {run}", "invalid (as a spec none of whose draws is)")
        return real(spec, run, u, seed_key)

    monkeypatch.setattr(source, "make_draw", only_two)
    monkeypatch.setattr(source, "MAX_REDRAWS", 3)


def test_a_run_that_cannot_be_drawn_after_runs_finished_keeps_their_outputs_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Runs 0 and 1 can be drawn, run 2 cannot (every draw invalid): the two runs of each cell
    are made and summarised (whatever the number of draws asked at a time), the stop is one line
    on stderr, exit 2; a --resume asking for more, none of whose new runs can be drawn, rewrites
    the outputs of the runs there and leaves campaign.json as it was. Before, the error went up
    with no derived output at all (and the first call ran nothing: the draws of runs 0 and 1 were
    asked with run 2's and lost with it)."""
    _only_two_drawable(monkeypatch)
    spec = _spec(tmp_path, SMALL.format(runs=4))
    out = tmp_path / "out"
    assert main(["campaign", str(spec), "--workers", "2", "--out", str(out)]) == 2
    printed = capsys.readouterr()
    err = [line for line in printed.err.splitlines() if line.startswith("mj-transport")]  # not progress
    assert len(err) == 1, err
    assert err[0].startswith("mj-transport campaign: sample and obstacles: ") and "3 draws of run 2" in err[0]
    assert "run 2 cannot be made" in err[0]
    assert "the outputs summarise the 4 finished runs (2 per cell)" in err[0]
    assert "switching.enabled" in printed.out  # the table of the runs made
    indices = sorted(json.loads(line)["index"] for line in (out / "runs.jsonl").read_text().splitlines())
    assert indices == [0, 1, 2, 3]
    assert all((out / name).is_file() for name in DERIVED)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["summary"]["overall"]["n"] == 4 and "run 2" in summary["invalid"]
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 4

    meta = (out / "campaign.json").read_bytes()
    for name in DERIVED:
        (out / name).unlink()
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(out), "--resume", "--runs", "5"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("mj-transport")]
    assert len(err) == 1 and "3 draws of run 2" in err[0] and "4 finished runs" in err[0], err
    assert all((out / name).is_file() for name in DERIVED)
    assert json.loads((out / "summary.json").read_text())["summary"]["overall"]["n"] == 4
    assert (out / "campaign.json").read_bytes() == meta  # the campaign there is still the 4-run one
    assert len((out / "runs.jsonl").read_text().splitlines()) == 4


def test_ctrl_c_in_a_call_stopped_by_an_invalid_draw_prints_both_lines_and_exits_130(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Run 2 cannot be drawn, and Ctrl-C comes after 2 of the 4 runs given before it: the invalid
    draw's line, then the resume command, exit 130. Before, the invalid line alone and exit 2."""
    import mj_transport.campaign.runner as runner

    class Greedy:
        def run(self, jobs):  # type: ignore[no-untyped-def]
            given = list(jobs)  # the stream ends at run 2, which cannot be drawn
            assert len(given) == 4
            yield from (run_job(j) for j in given[:2])
            raise KeyboardInterrupt

        def close(self) -> None:
            pass

    _only_two_drawable(monkeypatch)
    monkeypatch.setattr(runner, "make_backend", lambda *a: Greedy())
    out = tmp_path / "out"
    spec = _spec(tmp_path, SMALL.format(runs=4))
    assert main(["campaign", str(spec), "--workers", "1", "--out", str(out)]) == 130
    err = [line for line in capsys.readouterr().err.splitlines() if "runs, " not in line]  # not progress
    assert len(err) == 2, err
    assert err[0].startswith("mj-transport campaign: ") and "run 2 cannot be made" in err[0]
    assert "the outputs summarise the 2 finished runs" in err[0]
    assert err[1].startswith("interrupted after 2 runs; resume with: mj-transport campaign ") and "--resume" in err[1]


@pytest.mark.parametrize("workers", [1, 2])
def test_the_progress_total_is_the_runs_made_once_a_run_cannot_be_drawn(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, workers: int
) -> None:
    """Runs 0 and 1 can be drawn of the 4 asked, run 2 cannot: the progress ends at 4 of 4 runs
    made, not 4 of the 8 asked, and never shows more runs done than its total. Before, every call
    gave the total asked (the last one 4/8)."""
    _only_two_drawable(monkeypatch)
    calls: list[tuple[int, int, int]] = []
    opts = CampaignOptions(workers=workers, out=tmp_path / "out", keep_logs="none", progress=lambda *a: calls.append(a))
    res = run_campaign(_spec(tmp_path, SMALL.format(runs=4)), opts)
    assert res.invalid is not None and len(res.records) == 4
    assert calls[-1][:2] == (4, 4), calls
    assert all(done <= total for done, total, _ in calls), calls


SHORT_ROD = """
name = "short_rod"
base = "paper"
runs = 3
seed = 1
[set]
"plant.kind" = "mujoco"
duration = 0.05
"transport.rod_length" = 0.25                  # the drones' geometry reaches 0.30 m
"transport.start" = [[-4.0, -5.0, -5.0], [-3.75, -5.0, -5.0]]
"transport.goal" = [[3.0, 4.0, 4.0], [3.25, 4.0, 4.0]]
[sample]
"plant.drag" = { uniform = [0.5, 1.5] }
"""


def test_the_short_rod_warning_is_given_once_per_campaign_not_once_per_run(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, capfd: pytest.CaptureFixture[str]
) -> None:
    """Every run of a rod shorter than the drones' geometry warns: the workers hand the warning
    back in the record (not stored) and the campaign logs it once (it printed once per run)."""
    import logging

    spec = load_spec(_spec(tmp_path, SHORT_ROD))
    with caplog.at_level(logging.WARNING):
        result = run_campaign(spec, CampaignOptions(workers=2, out=tmp_path / "o"))
    assert len(result.records) == 3 and all(r["outcome"] != "error" for r in result.records)
    said = caplog.text + capfd.readouterr().err  # the parent's log and the workers' own stderr
    assert said.count("is less than twice the drones' collision radius") == 1, said
    assert all("warnings" not in r for r in result.records)  # runs.jsonl is as before


@pytest.mark.skipif(not hasattr(os, "setpgrp"), reason="process groups are POSIX")
def test_a_local_worker_leaves_the_terminals_process_group_so_ctrl_c_reaches_the_parent_alone() -> None:
    """A terminal's Ctrl-C signals its whole foreground group; OSQP catches SIGINT during each
    solve whatever the worker ignores ("Solver interrupted" on the terminal, the QP failed). The
    workers run in their own group: the parent alone gets it, and stops them."""
    backend = LocalBackend(1)
    try:
        backend._ensure()
        pid = backend._pool[0].process.pid
        assert pid is not None
        deadline = time.monotonic() + 60
        while os.getpgid(pid) != pid and time.monotonic() < deadline:  # the worker starts, then leaves
            time.sleep(0.05)
        assert os.getpgid(pid) == pid != os.getpgid(0)
    finally:
        backend.close()


def test_a_progress_callback_that_cannot_be_copied_runs_as_on_a_terminal(tmp_path: Path) -> None:
    """On a terminal the command line's progress is a tqdm bar holding its stream: campaign.json's
    options were made by dataclasses.asdict, which deep-copies every field, so `mj-transport
    campaign` on a terminal stopped with "cannot pickle '_io.TextIOWrapper' object"."""
    import threading

    class Bar:  # like tqdm: it holds what cannot be copied
        def __init__(self) -> None:
            self.lock, self.calls = threading.Lock(), 0

        def __call__(self, done: int, total: int, failing: int) -> None:
            self.calls += 1

    bar = Bar()
    spec = load_spec(_spec(tmp_path, SMALL.format(runs=1).replace("duration = 2.0", "duration = 0.2")))
    result = run_campaign(spec, CampaignOptions(workers=1, out=tmp_path / "o", progress=bar))
    assert len(result.records) == 2 and bar.calls == 2
    options = json.loads((tmp_path / "o" / "campaign.json").read_text())["options"]
    assert "progress" not in options and options["workers"] == 1 and options["out"] == str(tmp_path / "o")


def test_no_two_cell_labels_of_the_cells_plot_overlap(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A grid over two keys (plant.kind x switching: 6 cells) drew its vertical bars' labels, each
    two keys long, rotated 20 degrees and 1.2 in apart: every label ran into its neighbours."""
    from matplotlib.figure import Figure

    saved: dict[str, Figure] = {}
    original = Figure.savefig

    def keep(fig: Figure, fname: Any, *args: Any, **kwargs: Any) -> None:
        saved[Path(fname).name] = fig
        original(fig, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    text = (
        'name = "two_keys"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\nduration = 0.2\n'
        '"controller.estimation.models" = 11\n[grid]\n"controller.estimation.mu" = [1.0, 2.0, 3.0]\n'
        '"controller.switching.enabled" = [true, false]\n'
    )
    run_campaign(_spec(tmp_path, text), CampaignOptions(workers=1, out=tmp_path / "out"))
    fig = saved["cells.png"]
    renderer = fig.canvas.get_renderer()
    (ax,) = fig.axes
    labels = [t for t in [*ax.get_xticklabels(), *ax.get_yticklabels()] if "switching" in t.get_text()]
    assert len(labels) == 6
    boxes = [t.get_window_extent(renderer) for t in labels]
    for i, a in enumerate(boxes):
        assert a.x0 >= 0 and a.x1 <= fig.bbox.x1 and a.y0 >= 0 and a.y1 <= fig.bbox.y1, labels[i].get_text()
        for j in range(i):
            assert not a.overlaps(boxes[j]), (labels[i].get_text(), labels[j].get_text())


def test_a_start_inside_a_base_obstacle_that_the_drawn_field_replaces_is_no_error(tmp_path: Path) -> None:
    """paper's sphere at the origin never flies under an [obstacles] field, yet a [set] start next
    to it was refused ('the rod at its start lies inside obstacles[0]') by campaign and falsify alike."""
    from mj_transport.falsify.evaluate import space_of
    from mj_transport.falsify.runner import nominal_point

    text = (
        'name = "moved"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "pointmass"\nduration = 0.2\n'
        '"controller.estimation.models" = 11\n'
        '"transport.start" = [[-2.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]\n'
        '"transport.goal" = [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]\n'
        '[sample]\n"controller.u_max" = { uniform = [5.0, 20.0] }\n'
        "[obstacles]\ncount = [1, 2]\nradius = [0.2, 0.3]\nregion = [[-0.5, 2.0, -0.5], [0.5, 3.0, 0.5]]\n"
    )
    spec = load_spec(_spec(tmp_path, text))
    draw = IndependentSource(spec).draw(0)
    assert draw.obstacles is not None and 1 <= len(draw.obstacles) <= 2
    assert set(nominal_point(spec, space_of(spec))) == {"controller.u_max"}
    # Without the field the base's sphere flies: the same start is still refused, naming it.
    with pytest.raises(ScenarioError, match=r"set\.\"transport\.start\".*inside obstacles\[0\]"):
        load_spec(_spec(tmp_path, text[: text.index("[obstacles]")], "nofield.toml"))


def test_check_of_a_kept_mujoco_run_prints_the_least_clearance_its_record_holds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A campaign's min_clearance is MuJoCo's geometric one; `check RUN_DIR` printed only the rod
    segment's (1.314 m beside the record's 1.164 m on paper), which read as a replay that disagrees."""
    text = (
        'name = "geo"\nbase = "paper"\nruns = 1\n[set]\n"plant.kind" = "mujoco"\nduration = 0.3\n'
        '"controller.estimation.models" = 11\n'
    )
    res = run_campaign(_spec(tmp_path, text), CampaignOptions(workers=1, out=tmp_path / "out", keep_logs="all"))
    (rec,) = res.records
    capsys.readouterr()
    assert main(["check", str(tmp_path / "out" / "failures" / "0")]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert f"(geometric {rec['min_clearance']:.3f} m)" in first, first


def test_workers_outlive_an_interrupt_that_reaches_them_while_they_start() -> None:
    """A Ctrl-C to the process group (a terminal's, or `timeout -s INT`) in the first second of a
    campaign reached the spawned workers before _serve ignores SIGINT: the first one (whose start
    also starts multiprocessing's resource tracker) died of it, printing a KeyboardInterrupt
    traceback. They start with SIGINT blocked now, and stop cleanly (exit code 0)."""
    backend = LocalBackend(2)
    backend._ensure()
    for w in backend._pool:  # microseconds after the spawn: the child is still loading Python
        os.kill(w.process.pid, signal.SIGINT)
    processes = [w.process for w in backend._pool]
    backend.close()
    assert [p.exitcode for p in processes] == [0, 0]


def test_a_worker_whose_parent_is_gone_exits_quietly() -> None:
    """The parent stopped by Ctrl-C between jobs closes the pipe: the worker read EOF and died of
    an EOFError traceback after the one line 'mj-transport: interrupted'."""
    import multiprocessing as mp

    from mj_transport.campaign.backends import _serve

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    process = ctx.Process(target=_serve, args=(child,), daemon=True)
    process.start()
    child.close()
    parent.close()
    process.join(timeout=30.0)
    assert process.exitcode == 0
