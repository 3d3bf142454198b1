"""The per-line relative cost of agents/evaluate.py (and its section in train.py's report)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.cli import report_markdown  # noqa: E402
from agents.evaluate import (  # noqa: E402
    PER_LINE_REFERENCE,
    EpisodeResult,
    evaluate_with_line_sweep,
    line_best_constants,
    mean_ci,
    per_line_markdown,
    per_line_relative,
    per_line_section,
)
from agents.evaluate import main as evaluate_main  # noqa: E402
from agents.policies import ConstantPolicy, PassivePolicy  # noqa: E402
from fcirw_gym.env.scenarios import Scenario  # noqa: E402
from fcirw_gym.params import ActuatorParams  # noqa: E402

N0 = ActuatorParams().passive_normal_force
# Two short lines (2 s each): a curve entry and a straight at speed.
CURVE = Scenario(
    name="per_line_curve",
    sections=(
        {"type": "straight", "length_m": 40.0},
        {"type": "transition", "length_m": 60.0},
        {"type": "curve", "radius_m": 2500.0, "length_m": 100.0, "cant_mm": 100.0},
    ),
    speed_kmh=200.0,
    irregularity={"spectrum": "german_high_speed_low", "seed": 7},
    duration_s=2.0,
)
STRAIGHT = Scenario(
    name="per_line_straight",
    sections=({"type": "straight", "length_m": 300.0},),
    speed_kmh=300.0,
    irregularity={"spectrum": "german_high_speed_low", "seed": 3},
    duration_s=2.0,
)
LINES = ["a", "b", "c"]


def episodes(policy: str, costs: list[float]) -> list[EpisodeResult]:
    return [EpisodeResult(policy, s, {"cost": c}) for s, c in zip(LINES, costs, strict=True)]


def sweep_of(rows: dict[float, list[float]]) -> dict:
    """A synthetic on-line sweep report: force -> its cost on each line."""
    return {
        "forces": list(rows),
        "rows": [{"force_n": f, "per_episode_cost": c} for f, c in rows.items()],
        "scenarios": LINES,
    }


def test_line_best_is_the_cheapest_force_of_each_line() -> None:
    sweep = sweep_of({0.0: [100.0, 900.0, 30.0], 5000.0: [80.0, 1000.0, 30.0]})
    best = line_best_constants(sweep)
    assert [b["scenario"] for b in best] == LINES
    assert [b["force_n"] for b in best] == [5000.0, 0.0, 0.0]  # the first of equals
    assert [b["cost"] for b in best] == [80.0, 900.0, 30.0]


def test_a_policy_equal_to_each_line_best_scores_exactly_one() -> None:
    best = [{"scenario": s, "force_n": 0.0, "cost": c} for s, c in zip(LINES, [80.0, 900.0, 30.0],
                                                                       strict=True)]  # fmt: skip
    rel = per_line_relative({"oracle": episodes("oracle", [80.0, 900.0, 30.0])}, best)
    assert rel["oracle"] == {"mean": 1.0, "ci_low": 1.0, "ci_high": 1.0, "n": 3.0}


def test_the_mean_is_over_lines_not_weighted_by_cost() -> None:
    best = [100.0, 10000.0, 10.0]
    # twice the best on the cheap lines, equal on the expensive (uncontrollable) one
    res = {"p": episodes("p", [200.0, 10000.0, 20.0]), "q": episodes("q", [100.0, 12000.0, 10.0])}
    rel = per_line_relative(res, best)
    assert rel["p"]["mean"] == pytest.approx(5.0 / 3.0, rel=1e-12)
    assert rel["q"]["mean"] == pytest.approx(3.2 / 3.0, rel=1e-12)
    # the totals would rank them the other way round: q costs more in total
    assert sum(e.metrics["cost"] for e in res["q"]) > sum(e.metrics["cost"] for e in res["p"])
    ci = mean_ci([2.0, 1.0, 2.0])
    assert rel["p"]["ci_low"] == pytest.approx(5.0 / 3.0 - ci["ci"], rel=1e-12)
    assert rel["p"]["ci_high"] == pytest.approx(5.0 / 3.0 + ci["ci"], rel=1e-12)


def test_unpaired_or_unusable_lines() -> None:
    with pytest.raises(ValueError, match="not paired"):
        per_line_relative({"p": episodes("p", [1.0, 2.0, 3.0])}, [1.0, 2.0])
    wrong = [{"scenario": s, "cost": 1.0} for s in ("a", "x", "c")]
    with pytest.raises(ValueError, match="paired with line"):
        per_line_relative({"p": episodes("p", [1.0, 2.0, 3.0])}, wrong)
    # a line whose reference cost is not positive is left out
    rel = per_line_relative({"p": episodes("p", [2.0, 5.0, 3.0])}, [1.0, 0.0, 3.0])
    assert rel["p"]["mean"] == pytest.approx(1.5) and rel["p"]["n"] == 2.0


def test_section_json_and_markdown() -> None:
    sweep = sweep_of({0.0: [100.0, 900.0, 30.0], 5000.0: [80.0, 1000.0, 30.0]})
    res = {"agent": episodes("agent", [88.0, 900.0, 33.0]),
           "passive FCIRW": episodes("passive FCIRW", [100.0, 950.0, 30.0])}  # fmt: skip
    sec = per_line_section(res, sweep)
    data = json.loads(json.dumps(sec))  # JSON-able as it is
    assert data["reference"] == PER_LINE_REFERENCE and "non-causal" in data["reference"]
    assert [row["scenario"] for row in data["lines"]] == LINES
    row = data["lines"][0]
    assert row["best_force_n"] == 5000.0 and row["best_cost"] == 80.0
    assert row["cost"] == {"agent": 88.0, "passive FCIRW": 100.0}
    assert row["relative"]["agent"] == pytest.approx(1.1)
    assert data["relative"]["agent"]["mean"] == pytest.approx((1.1 + 1.0 + 1.1) / 3)
    md = per_line_markdown(sec)
    assert "non-causal" in md and "| policy | per-line relative cost | 95 % CI |" in md
    assert "| agent | 1.067 |" in md
    assert "| a | 5 | 80 | 88 (1.10) | 100 (1.25) |" in md


def test_train_report_has_a_per_line_section() -> None:
    sweep = {"scenarios": ["t0"], "best_force": 0.0, "rows": [
        {"force_n": 0.0, **{m: {"mean": 1.0, "ci": 0.0} for m in
         ("cost", "wear_kj_per_km", "y_rms_mm", "yq_peak", "terminated")}}]}  # fmt: skip
    imp = {"relative": 0.1, "mean_diff": 1.0, "ci_diff": 0.5}
    report = {
        "command": "python train.py", "wall_time_s": 1.0, "eval_episodes": 3, "eval_set": "heldout",
        "training": {"wall_time_s": 1.0, "timesteps": 64, "steps_per_s": 64.0},
        "sweep": sweep,
        "verdict": {"vs_passive": imp, "vs_best_constant": imp, "vs_heuristic": imp,
                    "target_vs_passive": 0.25, "target_vs_best_constant": 0.1,
                    "met_vs_passive": False, "met_vs_best_constant": True,
                    "peak_yq_not_higher": True},
        "limits": {"oracle_vs_best_constant_train": 0.05, "heldout_best_constant_vs_passive": 0.1,
                   "heldout_heuristic_vs_passive": 0.1},
    }  # fmt: skip
    md = report_markdown(report, "| table |")
    assert "## Per line" not in md  # a report without the section (e.g. an older one)
    res = {"agent": episodes("agent", [88.0, 900.0, 33.0])}
    report["per_line"] = per_line_section(res, sweep_of({0.0: [80.0, 900.0, 30.0]}))
    md = report_markdown(report, "| table |")
    assert "## Per line" in md and "| agent | 1.067 |" in md
    assert md.index("## Held-out comparison") < md.index("## Per line") < md.index("## Targets")


@pytest.mark.parametrize("workers", [1, 2])
def test_line_sweep_on_two_lines_end_to_end(workers: int) -> None:
    """Two real lines, two swept forces (and N0, always added): the policies' results are
    those of a plain evaluation, the passive's episodes stand in for the N0 force, every line's
    best constant is the cheapest swept force there, and a constant among the swept forces
    scores at least 1.0."""
    lines = [(CURVE, 0), (STRAIGHT, 0)]
    pols = {"passive FCIRW": PassivePolicy(), "constant 8 kN": ConstantPolicy(8000.0)}
    cfgs = {k: {} for k in pols}
    res, sweep = evaluate_with_line_sweep(pols, lines, cfgs, forces=[0.0, 8000.0],
                                          workers=workers, record_first=0)  # fmt: skip
    assert set(res) == set(pols) and all(len(v) == 2 for v in res.values())
    assert sweep["forces"] == [0.0, N0, 8000.0]
    assert sweep["scenarios"] == ["per_line_curve", "per_line_straight"]
    by_force = {r["force_n"]: r["per_episode_cost"] for r in sweep["rows"]}
    assert by_force[N0] == [e.metrics["cost"] for e in res["passive FCIRW"]]
    assert by_force[8000.0] == [e.metrics["cost"] for e in res["constant 8 kN"]]
    best = line_best_constants(sweep)
    for k, b in enumerate(best):
        assert b["cost"] == min(c[k] for c in by_force.values())
        assert np.isfinite(b["cost"]) and b["cost"] > 0
    rel = per_line_relative(res, best)
    for r in rel.values():
        assert r["mean"] >= 1.0 - 1e-12 and r["ci_low"] <= r["mean"] <= r["ci_high"]


def test_evaluate_cli_per_line(tmp_path: Path) -> None:
    line = CURVE.replace(duration_s=0.5)
    path = line.to_json(tmp_path / "line.json")
    out, md = tmp_path / "eval.json", tmp_path / "eval.md"
    rc = evaluate_main([
        "--policy", "passive", "--policy", "heuristic", "--scenarios", str(path),
        "--episodes", "2", "--per-line", "--json", str(out), "--markdown", str(md),
        "--workers", "1",
    ])  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    sec = data["per_line"]
    assert set(sec["relative"]) == {"passive FCIRW", "heuristic"}
    assert len(sec["lines"]) == 2 and all(r["scenario"] == line.name for r in sec["lines"])
    assert sec["relative"]["passive FCIRW"]["mean"] >= 1.0 - 1e-12
    text = md.read_text()
    assert "Per-line relative cost" in text and "| heuristic |" in text
    # without the flag there is no section (and no extra sweep)
    rc = evaluate_main(["--policy", "passive", "--scenarios", str(path), "--episodes", "1",
                        "--json", str(out), "--workers", "1"])  # fmt: skip
    assert rc == 0 and json.loads(out.read_text())["per_line"] is None


def test_train_py_can_skip_the_line_sweep() -> None:
    from agents.cli import parse_args

    assert parse_args([]).no_per_line is False
    assert parse_args(["--no-per-line"]).no_per_line is True


def test_policies_of_one_name_get_their_specs_in_the_label() -> None:
    from agents.evaluate import unique_labels

    named = [
        ("a/best/best_model.zip", "agent (best_model)"),
        ("b/best/best_model.zip", "agent (best_model)"),
        ("heuristic", "heuristic"),
    ]
    assert unique_labels(named) == [
        "agent (best_model) (a/best/best_model.zip)",
        "agent (best_model) (b/best/best_model.zip)",
        "heuristic",
    ]
    assert unique_labels([("heuristic", "heuristic"), ("heuristic", "heuristic")]) is None
