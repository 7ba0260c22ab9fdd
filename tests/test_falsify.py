"""`mj-transport falsify` through the campaign runner, on a campaign whose failure set is known:
the safety filter is a sampled choice and the obstacle sits on the straight line, so a run fails
(h < 0) exactly when the filter is off."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import pytest

from mj_transport.campaign import load_spec, run_campaign
from mj_transport.campaign.runner import CampaignOptions
from mj_transport.cli import main
from mj_transport.errors import ScenarioError
from mj_transport.falsify.evaluate import space_of
from mj_transport.falsify.runner import FalsifyOptions, nominal_point, run_falsify

KNOWN = """
name = "known"
base = "collision"
runs = 4
seed = 3
[set]
"plant.kind" = "pointmass"
duration = 4.0
"controller.estimation.models" = 11
[sample]
"controller.safety_filter" = { choice = [true, false] }
"plant.gust.intensity" = { uniform = [0.0, 0.2] }
"""


def _spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_a_spec_with_nothing_to_sample_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _spec(tmp_path, 'name = "fixed"\nbase = "collision"\n[set]\n"plant.kind" = "pointmass"\n')
    with pytest.raises(ScenarioError, match="nothing to search"):
        space_of(load_spec(path))
    assert main(["falsify", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "nothing to search" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["--seed", "-1"], "--seed"),
        (["--worst", "-1"], "--worst"),
        (["--estimate", "--estimate-level", "0"], "--estimate-level"),
        (["--estimate", "--estimate-final", "1"], "--estimate-final"),
        (["--map", "plant.gust.intensity,controller.u_max", "--map-reps", "0"], "--map-reps"),
        (["--map", "plant.gust.intensity,controller.u_max", "--map-size", "1"], "--map-size"),  # a 1 x 1 map
        (["--run-timeout", "-1"], "--run-timeout"),
        (["--run-timeout", "nan"], "--run-timeout"),
        (["--controller", "no_such_module:Factory"], "--controller"),  # cannot be imported
        (["--controller", "mj_transport:no_such_factory"], "--controller"),  # no such attribute
        (["--controller", "plain_cbf"], "--controller"),  # no MODULE:ATTR
    ],
)
def test_a_bad_falsify_option_is_one_line_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], named: str
) -> None:
    out = tmp_path / "o"
    assert main(["falsify", str(_spec(tmp_path, KNOWN)), "--out", str(out), "--no-video", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and named in err and not out.exists()


def test_a_mostly_invalid_space_or_an_out_through_a_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Nine tenths of this drag range lie outside S: the search cannot spend its budget."""
    text = 'name = "mostly_invalid"\nbase = "paper"\n[set]\n"plant.kind" = "pointmass"\nduration = 0.5\n'
    path = _spec(tmp_path, text + '[sample]\n"plant.drag" = { uniform = [1.9, 2.9] }\n')
    argv = ["falsify", str(path), "--budget", "4", "--batch", "4", "--workers", "1", "--no-video", "--no-baseline"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "evaluations" not in line[:30]]
    assert len(err) == 1 and err[0].startswith("mj-transport: [sample]: ") and "mostly invalid" in err[0]
    (tmp_path / "a_file").write_text("")
    assert main([*argv, "--out", str(tmp_path / "a_file" / "sub")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "is a file" in err[0]


def test_map_keys_must_be_sampled_scalars(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="--map"):
        run_falsify(_spec(tmp_path, KNOWN), FalsifyOptions(map=("plant.gust.intensity", "controller.u_max")))


def test_nominal_values_are_the_base_scenarios(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, KNOWN))
    nominal = nominal_point(spec, space_of(spec))
    assert nominal["plant.gust.intensity"] == [0.0]  # no gust by default
    assert nominal["controller.safety_filter"] is not None  # the [set]/base value is a choice


def test_falsify_finds_the_known_failures_shrinks_and_replays(tmp_path: Path) -> None:
    out = tmp_path / "f"
    r = run_falsify(
        _spec(tmp_path, KNOWN),
        FalsifyOptions(method="tpe", budget=6, batch=2, workers=2, out=out, video=False, worst=2, seed=1),
    )
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(records) == 6 == len(r.trace.scores)
    for rec in records:  # the known failure set: exactly the runs with the filter off
        assert (rec["score"] < 0.0) == (rec["values"]["controller.safety_filter"] is False), rec
        assert rec["score"] == rec["min_h"]
    assert r.trace.failures > 0 and r.random is not None
    # The worst runs replay bit for bit through the campaign command's --only path.
    assert all(w["same_on_replay"] for w in r.summary["worst"])
    again = run_campaign(
        load_spec(_spec(tmp_path, KNOWN)), CampaignOptions(only=(r.summary["worst"][0]["index"],), out=out)
    )
    assert again.records[0]["same_as_campaign"] is True
    # Shrinking keeps the run failing, pulls the gust to its nominal 0 and keeps the obstacle it needs.
    sh = r.summary["shrink"]
    assert sh["shrunk"] is not None and sh["shrunk"]["score"] < 0.0
    assert sh["values"]["plant.gust.intensity"] == 0.0
    assert sh["values"]["controller.safety_filter"] is False
    assert (out / sh["shrunk"]["folder"] / "scenario.toml").is_file()
    assert (out / sh["original"]["folder"] / "scenario.toml").is_file()
    assert (out / "progress.png").is_file() and (out / "progress.csv").read_text().startswith("evaluation,")


def test_the_shrunk_failure_is_the_least_robust_cell_of_its_run_as_the_original_is(tmp_path: Path) -> None:
    """With the filter on in grid cell 0 and off in cell 1, a draw fails in cell 1 only. The
    shrunk record was the first of its run's records to arrive (cell 0 with one worker), a run that
    did not fail (h > 0), beside the original taken from cell 1, the run's least robust."""
    text = KNOWN.replace('"controller.safety_filter" = { choice = [true, false] }\n', "").replace(
        "duration = 4.0", "duration = 1.5"
    )
    text += '[grid]\n"controller.safety_filter" = [true, false]\n'
    out = tmp_path / "f"
    r = run_falsify(
        _spec(tmp_path, text),
        FalsifyOptions(method="random", budget=1, workers=1, out=out, video=False, worst=0, baseline=False),
    )
    sh = r.summary["shrink"]
    records = [json.loads(line) for line in (out / "shrink" / "runs.jsonl").read_text().splitlines()]
    shrunk = next(rec for rec in records if rec["index"] == sh["shrunk"]["index"])
    assert sh["original"]["score"] < 0.0 and sh["shrunk"]["score"] == shrunk["score"] < 0.0
    assert shrunk["cell"] == 1 and shrunk["values"]["controller.safety_filter"] is False
    assert sh["values"]["controller.safety_filter"] is False and sh["values"]["plant.gust.intensity"] == 0.0


def test_nominal_coordinates_invert_each_distribution() -> None:
    """ppf(cdf(v)) = v: the shrinking target is the nominal value itself, in every kind."""
    from mj_transport.campaign.distributions import parse_distribution
    from mj_transport.falsify.runner import _cdf

    cases = [
        ({"uniform": [2.0, 6.0]}, 3.0),
        ({"loguniform": [0.1, 10.0]}, 2.0),
        ({"normal": [1.0, 0.5]}, 1.7),
        ({"choice": ["a", "b", "c"]}, "b"),
    ]
    for raw, value in cases:
        d = parse_distribution("k", raw, None)
        u = _cdf(d, value)
        assert u is not None
        got = d.ppf(u)
        assert got == value if isinstance(value, str) else got == pytest.approx(value)
    assert _cdf(parse_distribution("k", {"uniform": [2.0, 6.0]}, None), 9.0) is None  # outside the support
    top = parse_distribution("k", {"loguniform": [4.0, 20.0]}, None)
    assert top.ppf(_cdf(top, 20.0)) == 20.0  # a shrunk u_max is the nominal 20 itself, not 19.99999...


def test_a_search_on_ray_is_the_search_on_the_local_pool(ray_cluster, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """The same seed on the Ray backend evaluates the same draws, with the same scores (records are
    written as runs finish, so they are compared by index)."""
    spec = _spec(tmp_path, KNOWN)
    common = {"method": "cem", "budget": 4, "batch": 2, "workers": 2, "video": False, "worst": 0, "shrink": False}
    runs = {}
    for backend in ("local", "ray"):
        out = tmp_path / backend
        run_falsify(spec, FalsifyOptions(backend=backend, out=out, baseline=False, **common))  # type: ignore[arg-type]
        records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
        runs[backend] = sorted(records, key=lambda rec: rec["index"])
    assert len(runs["ray"]) == 4
    fields = ("index", "values", "score", "outcome")
    for a, b in zip(runs["local"], runs["ray"], strict=True):
        assert [a[f] for f in fields] == [b[f] for f in fields]


def test_estimate_through_the_command_brackets_the_known_failure_rate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """KNOWN fails exactly when its filter is off, one draw in two: the importance-sampling
    estimate and Monte Carlo of the same cost both bracket p = 0.5, and the command prints both."""
    out = tmp_path / "e"
    args = ["falsify", str(_spec(tmp_path, KNOWN)), "--method", "random", "--budget", "2", "--workers", "2"]
    args += ["--estimate", "--estimate-level", "8", "--estimate-final", "24", "--no-baseline", "--no-video"]
    assert main([*args, "--no-shrink", "--worst", "0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "importance sampling: p = " in printed and "Monte Carlo, same cost: " in printed
    summary = json.loads((out / "falsify.json").read_text())
    est, mc = summary["estimate"], summary["monte_carlo"]
    assert est["lo"] <= 0.5 <= est["hi"] and mc["lo"] <= 0.5 <= mc["hi"]
    assert est["reached"] and est["cost"] == mc["n"]


def test_a_map_axis_over_a_normal_key_keeps_to_its_valid_values(tmp_path: Path) -> None:
    """A normal key whose lower tail is invalid (a position noise below 0, which Monte Carlo
    redraws): the map axis spans +-6 sigma cut to the valid stretch around the mean, so every
    cell runs (before, half the cells of N(0.02, 0.01) lay below 0 and were NaN rows)."""
    import math

    from mj_transport.falsify.runner import _map_axis

    text = KNOWN.replace(
        '"plant.gust.intensity" = { uniform = [0.0, 0.2] }',
        '"plant.sensor_noise.position" = { normal = [0.02, 0.01] }\n"controller.u_max" = { uniform = [10.0, 20.0] }',
    )
    spec = load_spec(_spec(tmp_path, text))
    axis = _map_axis(spec, space_of(spec), "plant.sensor_noise.position", 5)
    dist = {d.key: d for d in spec.sample}["plant.sensor_noise.position"]
    values = [float(dist.ppf([u])) for u in axis]
    assert values[0] >= 0.0 and values[0] < 0.002  # the first valid probe above 0
    assert values[-1] == pytest.approx(0.02 + 6 * 0.01, rel=1e-6)  # the upper tail is all valid
    assert all(b > a for a, b in itertools.pairwise(values))
    res = run_falsify(
        spec.source,
        FalsifyOptions(
            method="random", budget=1, workers=1, out=tmp_path / "out", worst=0, video=False, shrink=False,
            map=("plant.sensor_noise.position", "controller.u_max"), map_size=3, map_reps=1,
        ),
    )  # fmt: skip
    assert res.map is not None and not any(math.isnan(v) for v in res.map.min_score.ravel())


def test_the_maps_cells_cover_exactly_the_sampled_ranges(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """map.png's mesh spans the sampled ranges, not half a cell past them: a loguniform key's
    cells from its lower to its upper bound (before, cells centred on the values of the slices'
    centres, their ends mirrored, began below 10 and ended above 20), a normal key's from its
    first to its last sampled value (before, half a cell beyond each); the inner edges lie
    between neighbouring cells' values."""
    import numpy as np

    import mj_transport.falsify.plots as plots

    text = KNOWN.replace(
        '"plant.gust.intensity" = { uniform = [0.0, 0.2] }',
        '"plant.sensor_noise.position" = { normal = [0.02, 0.01] }\n"controller.u_max" = { loguniform = [10.0, 20.0] }',
    )
    path = _spec(tmp_path, text)
    figures: list[Any] = []

    def kept(*args: Any, **kwargs: Any) -> Any:
        fig, axes = real(*args, **kwargs)
        figures.append(fig)
        return fig, axes

    real = plots.subplots
    monkeypatch.setattr(plots, "subplots", kept)
    res = run_falsify(
        path,
        FalsifyOptions(
            method="random", budget=1, workers=1, out=tmp_path / "out", worst=0, video=False, shrink=False,
            map=("controller.u_max", "plant.sensor_noise.position"), map_size=4, map_reps=1,
        ),
    )  # fmt: skip
    assert res.map is not None
    dist = {d.key: d for d in load_spec(path).sample}
    xs = [float(dist["controller.u_max"].ppf([u])) for u in res.map.ua]
    ys = [float(dist["plant.sensor_noise.position"].ppf([u])) for u in res.map.ub]
    (fig,) = [f for f in figures if len(f.axes) > 2]  # the map: two panels and their colour bars
    for ax in fig.axes[:2]:
        (mesh,) = [c for c in ax.collections if c.__class__.__name__ == "QuadMesh"]
        corners = mesh.get_coordinates()  # (n_y + 1, n_x + 1, 2)
        xe, ye = corners[0, :, 0], corners[:, 0, 1]
        assert (len(xe), len(ye)) == (5, 5)
        assert xe[0] == pytest.approx(10.0, rel=1e-12) and xe[-1] == pytest.approx(20.0, rel=1e-12)
        assert ye[0] == pytest.approx(ys[0], rel=1e-12) and ye[-1] == pytest.approx(ys[-1], rel=1e-12)
        assert np.all(xe[:-1] < np.array(xs)) and np.all(np.array(xs) < xe[1:])  # each value inside its cell
        assert np.all(ye[1:-1] > np.array(ys[:-1])) and np.all(ye[1:-1] < np.array(ys[1:]))


def test_falsify_flies_a_custom_controller_and_its_records_and_failures_name_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--controller`` flies every evaluation (on the spawned workers too): with the filter off,
    where the paper's stack enters the obstacle (the known failure set above), the example's
    plain CBF-QP, which always filters, stays out. The records, ``falsify.json`` and the failures'
    ``scenario.toml`` name it, and a replay must give it."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "examples"))  # the workers' sys.path
    spec, out, mine = str(_spec(tmp_path, KNOWN)), tmp_path / "f", "plain_cbf:PlainCbf"
    argv = ["falsify", spec, "--method", "random", "--budget", "2", "--batch", "2", "--workers", "2"]
    assert main([*argv, "--no-baseline", "--no-video", "--worst", "1", "--out", str(out), "--controller", mine]) == 0
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(records) == 2 and all(r["outcome"] != "error" and r["controller"] == mine for r in records), records
    assert any(r["values"]["controller.safety_filter"] is False for r in records)  # the paper's stack fails these
    assert all(r["score"] > 0.0 for r in records)  # ... and the plain CBF-QP does not: it flew them
    assert json.loads((out / "falsify.json").read_text())["controller"] == mine
    failed = sorted((out / "failures").glob("*/scenario.toml"))  # no_arrival counts here: 4 s is short
    assert failed and all(f.read_text().splitlines()[1].endswith(f"--controller {mine}") for f in failed)
    worst = next(iter((out / "only").glob("*/scenario.toml")))  # the replay flew it too
    assert worst.read_text().startswith(f"# This run flew the controller {mine}")
    capsys.readouterr()
    index = worst.parent.name
    assert main(["campaign", spec, "--out", str(out), "--only", index]) == 2  # the paper's stack: refused
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"give --controller {mine}" in err[0], err
    assert main(["campaign", spec, "--out", str(out), "--only", index, "--controller", mine]) == 0
    assert "same as the campaign's record" in capsys.readouterr().out


def test_the_printed_and_saved_failure_counts_name_what_they_count_beside_the_campaigns(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run too short to arrive fails the campaign (no_arrival: summary.json and failures/ count
    it) with a positive least h (no failure of the search): falsify.json and the printed lines
    give both counts, each named, and the campaign's matches the folder's summary.json."""
    text = (
        'name = "short"\nbase = "paper"\nruns = 2\nseed = 1\n[set]\n"plant.kind" = "pointmass"\nduration = 0.3\n'
        '[sample]\n"plant.drag" = { uniform = [0.5, 1.5] }\n'
    )
    out = tmp_path / "o"
    argv = ["falsify", str(_spec(tmp_path, text)), "--method", "cem", "--budget", "3", "--workers", "1"]
    assert main([*argv, "--worst", "0", "--no-video", "--no-shrink", "--out", str(out)]) == 0
    said = capsys.readouterr().out.splitlines()
    saved = json.loads((out / "falsify.json").read_text())
    assert saved["failures"] == 0 and "least min_h is negative" in saved["failures_counted"]
    for folder, counts in ((out, saved["campaign_failures"]), (out / "random", saved["random"]["campaign_failures"])):
        summary = json.loads((folder / "summary.json").read_text())["overall"]
        assert counts["runs"] == summary["n"] == 3
        assert counts["failing"] == summary["failure"]["count"] == len(list((folder / "failures").iterdir())) == 3
    assert said[0].startswith("cem: least h ") and "0 failures (h < 0) in 3 evaluations" in said[0]
    assert "3 of 3 runs fail by the campaign's outcomes (every outcome but ok; summary.json)" in said[0]
    assert "(every outcome but ok; random/summary.json)" in said[1]
