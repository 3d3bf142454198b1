"""The main job's options, verdict and learning curve (agents.cli)."""

from __future__ import annotations

import pytest

from agents import cli
from agents.evaluate import EpisodeResult


def _episodes(name: str, costs: list[float], hunting: float = 0.0) -> list[EpisodeResult]:
    return [
        EpisodeResult(name, f"line{k}", {"cost": c, "yq_peak": 0.5, "hunting": hunting})
        for k, c in enumerate(costs)
    ]


def test_presets_fill_unset_options_and_explicit_options_win():
    a = cli.parse_args([])
    assert (a.eval_episodes, a.sweep_scenarios) == (30, 6)
    b = cli.parse_args(["--preset", "long"])
    assert (b.eval_episodes, b.sweep_scenarios) == (60, 12)
    assert cli.build_config(b).timesteps == 10 * cli.build_config(a).timesteps
    c = cli.parse_args(["--preset", "long", "--timesteps", "1000", "--eval-episodes", "3"])
    assert cli.build_config(c).timesteps == 1000 and c.eval_episodes == 3
    # the hunting constraint keeps its share of the training: the default's second half
    start = {k: cli.build_config(x).hunting_constraint["start_timesteps"] for k, x in
             (("a", a), ("b", b), ("c", c))}  # fmt: skip
    assert start == {"a": 4_000_000, "b": 40_000_000, "c": 500}
    assert cli.build_config(a).timesteps == 2 * start["a"]
    with pytest.raises(SystemExit):
        cli.parse_args(["--preset", "huge"])


def _sums(results):
    return {
        k: {m: {"mean": sum(e.metrics[m] for e in v) / len(v), "ci": 0.0} for m in v[0].metrics}
        for k, v in results.items()
    }


def test_a_target_needs_its_size_and_a_ci_that_excludes_zero():
    base = [100.0, 200.0, 300.0, 400.0]
    res = {
        "agent": _episodes("agent", [60.0, 120.0, 180.0, 240.0]),  # 40 % lower, every line
        "passive": _episodes("passive", base),
        "best": _episodes("best", [70.0, 140.0, 210.0, 280.0]),
        # the same total reduction against the heuristic but of mixed sign per line: the paired
        # interval spans zero, so the 5 % target is not met though the total is 14 % lower
        "heuristic": _episodes("heuristic", [20.0, 240.0, 60.0, 375.0]),
    }
    v = cli.verdict(_sums(res), res, "agent", "passive", "best", "heuristic")
    assert v["met_vs_passive"] and v["vs_passive"]["relative"] == pytest.approx(0.4)
    assert v["met_vs_best_constant"]
    assert v["vs_heuristic"]["relative"] > cli.TARGET_VS_HEURISTIC
    assert not v["met_vs_heuristic"]
    assert v["hunting_not_higher"] and v["peak_yq_not_higher"]
    res["agent"] = _episodes("agent", [60.0, 120.0, 180.0, 240.0], hunting=1.0)
    assert not cli.verdict(_sums(res), res, "agent", "passive", "best", "heuristic")[
        "hunting_not_higher"
    ]


def test_learning_curve_plot_and_report_section(tmp_path):
    curve = {
        "lines": 3,
        "timesteps": [50_000, 100_000],
        "agent_cost": [5000.0, 4800.0],
        "heuristic_cost": 4850.0,
        "best_constant_cost": 5400.0,
        "best_force": 1500.0,
    }
    path = cli.plot_learning_curve(curve, tmp_path / "learning_curve.png")
    assert path is not None and path.stat().st_size > 1000
    md = "\n".join(cli._learning_curve_lines(curve))
    assert "learning_curve.png" in md and "last 4800" in md and "heuristic 4850" in md
    assert cli._learning_curve_lines(None) == []
    assert cli.plot_learning_curve({**curve, "timesteps": []}, tmp_path / "x.png") is None


def test_report_says_by_how_much_the_hunting_target_is_missed_and_why():
    res = {
        "agent": _episodes("agent", [60.0, 120.0, 180.0, 240.0], hunting=1.0),
        "passive": _episodes("passive", [100.0, 200.0, 300.0, 400.0]),
        "best": _episodes("best", [70.0, 140.0, 210.0, 280.0]),
        "heuristic": _episodes("heuristic", [90.0, 180.0, 270.0, 360.0]),
    }
    sums = _sums(res)
    names = {"agent": "agent", "passive": "passive", "best": "best", "heuristic": "heuristic"}
    for who, band, flange in (("agent", 1.6, 0.2), ("best", 1.0, 0.5)):
        sums[who]["y_band_rms_mm"] = {"mean": band, "ci": 0.0}
        sums[who]["flange_share"] = {"mean": flange, "ci": 0.0}
    sweep = {"rows": [{"force_n": 1500.0, "cost": {"mean": 1.0}, "per_episode_cost": [1.0]}],
             "passive_force": 1500.0}  # fmt: skip
    lim = cli.limits_analysis(sweep, sums, names)
    assert lim["heldout_agent_hunting"] == 1.0 and lim["heldout_best_band_mm"] == 1.0
    v = cli.verdict(sums, res, "agent", "passive", "best", "heuristic")
    lines = "\n".join(cli._hunting_limit_lines(v, lim))
    assert "share 1.00 against the best constant's 0.00" in lines
    assert "lateral motion in the hunting band 1.60 mm RMS against 1.00" in lines
    assert "off the flange with a coupling that oscillates" in lines
    sums["agent"]["flange_share"]["mean"] = 0.6  # no longer off the flange: figures only
    lim = cli.limits_analysis(sweep, sums, names)
    assert "oscillates" not in "\n".join(cli._hunting_limit_lines(v, lim))
    assert cli._hunting_limit_lines({**v, "hunting_not_higher": True}, lim) == []


def test_shipped_no_stability_config_is_the_default_first_phase() -> None:
    # agents/configs/ppo_no_stability.toml: the default without the monitor and the
    # constraint, for the constraint's start (docs/agents.md: run I)
    from agents.training import CONFIG_DIR

    path = CONFIG_DIR / "ppo_no_stability.toml"
    plain = cli.build_config(cli.parse_args(["--config", str(path)])).to_dict()
    default = cli.build_config(cli.parse_args([])).to_dict()
    assert plain["stability_monitor"] is None and plain["hunting_constraint"] is None
    assert plain["timesteps"] == default["hunting_constraint"]["start_timesteps"]
    for k in ("stability_monitor", "hunting_constraint", "timesteps"):
        plain.pop(k), default.pop(k)
    assert plain == default
