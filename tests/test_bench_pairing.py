"""The benchmark's single env / HalfCheetah-v5 ratio: a median of adjacent windows' ratios."""

from __future__ import annotations

import itertools

import pytest

from benchmarks import bench_env


def test_ratio_is_the_median_of_paired_windows(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the machine's speed moving between rounds, the ratio pairs each round's default-mode
    window with the HalfCheetah window right after it. Rounds (env, HalfCheetah): (10, 10),
    (30, 15), (20, 40): paired ratios 1, 2, 0.5, median 1; the ratio of the medians would be
    20 / 15."""
    env_rates = itertools.cycle([10.0, 30.0, 20.0])
    hc_rates = iter([10.0, 15.0, 40.0])
    calls: list[str] = []

    def fake_single(env_id: str, steps: int) -> dict[str, float]:
        calls.append(env_id)
        r = next(env_rates) if env_id == bench_env.MODES[bench_env.DEFAULT_MODE] else 1.0
        return {"rate": r, "step_only": 2.0 * r, "physics_us": 0.0, "overhead_us": 0.0}

    def fake_half_cheetah(steps: int) -> float:
        calls.append("hc")
        return next(hc_rates)

    def fake_vector(n: int, steps: int) -> dict[str, float]:
        return {"rate": 1.0, "physics_us": 0.0, "overhead_us": 0.0}

    monkeypatch.setattr(bench_env, "_single", fake_single)
    monkeypatch.setattr(bench_env, "_half_cheetah", fake_half_cheetah)
    monkeypatch.setattr(bench_env, "_vector", fake_vector)
    out = bench_env.run(repeat=3)
    assert out["ratios"]["single_over_half_cheetah"] == pytest.approx(1.0)
    assert out["ratios"]["single_step_only_over_half_cheetah"] == pytest.approx(2.0)
    assert out["half_cheetah"] == pytest.approx(15.0)
    # HalfCheetah's window comes right after the default mode's in every round.
    default = bench_env.MODES[bench_env.DEFAULT_MODE]
    for k, c in enumerate(calls):
        if c == "hc":
            assert calls[k - 1] == default
    assert calls.count("hc") == 3
