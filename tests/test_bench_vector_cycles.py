"""The benchmark's vector env rate counts whole episode cycles (no timing is asserted): one
cycle is an episode's steps and the autoreset step whose resets come in one burst."""

from __future__ import annotations

import math

from benchmarks.bench_sim import vector_env


def test_vector_benchmark_times_whole_cycles_with_one_burst_each():
    # Default random lines: 15 s of 10 ms control periods, then the autoreset step.
    cycle = int(math.floor(15.0 / 0.01 + 1e-9)) + 1
    out = vector_env(sizes=(2,), seconds=0.0)
    r = out[2]
    assert r["cycle_steps"] == cycle
    assert r["reset_burst_s"] > 0.0  # the window held the burst
    assert 0.0 < r["steps_per_s"] < r["between_resets_steps_per_s"]
