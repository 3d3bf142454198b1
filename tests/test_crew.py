"""The vector environment's physics threads (env._crew) and their lock-free hand-off
(core.sync): every chunk of a batch is advanced exactly once, by whichever thread, on the
batch's own arrays; results equal one thread's bit for bit. No test measures time.
"""

import copy
import threading

import numpy as np
import pytest
from numba import njit

from fcirw_gym.core import batch
from fcirw_gym.core import sync as S
from fcirw_gym.env import _crew, vector_env
from fcirw_gym.env.vector_env import FCIRWVectorEnv

KW = {"duration_s": 0.05, "obs_noise": 0.05, "initial_offset_mm": 1.0}  # 5-step episodes


@njit(nogil=True)
def _take_all(ctl, generation, n_chunks, hits, work):
    """Claim chunks of `generation` until none is left; count each claim in hits."""
    k = S.claim_chunk(ctl, generation, n_chunks)
    acc = 0.0
    while k >= 0:
        hits[k] += 1
        for i in range(work):  # a little work, so that the threads interleave
            acc += np.sqrt(i + k)
        S.fetch_add(ctl, S.DONE, 1)
        k = S.claim_chunk(ctl, generation, n_chunks)
    return acc


def test_claims_belong_to_their_generation():
    ctl = S.new_control()
    S.publish(ctl, 3, 1)
    assert _take_one(ctl, 2, 5) == -1  # an earlier batch's thread takes nothing
    assert [_take_one(ctl, 3, 3) for _ in range(4)] == [0, 1, 2, -1]
    S.publish(ctl, 4, 1)
    assert _take_one(ctl, 3, 3) == -1
    assert S.close_claims(ctl, 4, 3) == 0  # nothing taken yet; none can be now
    assert _take_one(ctl, 4, 3) == -1
    assert S.load(ctl, S.GENERATION) == 4 and S.load(ctl, S.DONE) == 0


@njit
def _take_one(ctl, generation, n_chunks):
    return S.claim_chunk(ctl, generation, n_chunks)


def test_two_threads_take_every_chunk_exactly_once():
    ctl = S.new_control()
    rng = np.random.default_rng(0)
    for generation in range(1, 201):
        n = int(rng.integers(1, 40))
        hits = np.zeros(n, dtype=np.int64)
        S.publish(ctl, generation, 7)
        t = threading.Thread(target=_take_all, args=(ctl, generation, n, hits, 200))
        t.start()
        _take_all(ctl, generation, n, hits, 200)
        t.join()
        assert np.all(hits == 1), (generation, hits)
        assert S.wait_done(ctl, n, 10)


def _physics(B, seed, threads, monkeypatch, steps=2):
    """A vector env on `threads` physics threads after a reset and `steps` steps."""
    monkeypatch.setattr(vector_env, "physics_threads", lambda: threads)
    env = FCIRWVectorEnv(num_envs=B, **KW)
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.full((B, 4), 0.3, dtype=np.float32))
    return env


def _copy(args):
    return tuple(copy.deepcopy(a) for a in args)


@pytest.mark.parametrize("spin_us", [0.0, 1000.0])
def test_crew_equals_one_thread_when_the_arrays_change(monkeypatch, spin_us):
    # Two batches with arrays of their own, alternated: a worker must never run one batch's
    # chunks on the other's arrays (core.sync's VERSION).
    envs = [_physics(5, seed, 1, monkeypatch) for seed in (1, 2)]
    work = [_copy(e._physics_args()) for e in envs]
    ref = [_copy(e._physics_args()) for e in envs]
    bounds = np.array(vector_env.chunk_bounds(5, 5), dtype=np.int64)
    crew = _crew.Crew(1, spin_us)
    try:
        for k in (0, 1, 0, 0, 1):
            for a in (work[k][12], work[k][13], ref[k][12], ref[k][13]):
                a[:] = 0  # status, steps: as the env clears them before a step
            crew.run(bounds, work[k])
            batch.advance_many(0, 5, *ref[k])
            assert np.all(work[k][13] > 0)  # every car was advanced
            for got, want in zip(work[k], ref[k], strict=True):
                if isinstance(got, np.ndarray):
                    assert np.array_equal(got, want)
    finally:
        crew.close()
    assert not crew.alive


def test_crew_raises_what_the_kernel_raises_and_recovers(monkeypatch):
    env = _physics(4, 3, 1, monkeypatch)
    good = _copy(env._physics_args())
    bad = list(_copy(good))
    bad[14] = np.zeros((4, 7, bad[14].shape[2]))  # wheel_out with 7 wheels: refused
    bounds = np.array([0, 1, 2, 3, 4], dtype=np.int64)
    crew = _crew.Crew(1, 1000.0)
    try:
        with pytest.raises(ValueError, match="wheel_out"):
            crew.run(bounds, tuple(bad))
        ref = _copy(good)
        crew.run(bounds, good)
        batch.advance_many(0, 4, *ref)
        assert np.array_equal(good[0], ref[0])
    finally:
        crew.close()


def test_vector_env_close_ends_its_threads(monkeypatch):
    env = _physics(4, 0, 2, monkeypatch, steps=1)
    crew = env._crew
    assert crew is not None and crew.alive
    env.close()
    assert env._crew is None and not crew.alive


def test_a_crew_larger_than_the_machine_does_not_poll():
    crew = _crew.Crew(_crew.available_cpus(), 1000.0)
    try:
        assert crew.spins == 0
    finally:
        crew.close()


@pytest.mark.parametrize("raw", ["abc", "-1", "nan", "inf", "2e6"])
def test_spin_budget_from_the_environment_is_checked(monkeypatch, raw):
    monkeypatch.setenv(_crew.SPIN_ENV_VAR, raw)
    with pytest.raises(ValueError, match=f"FCIRW_SPIN_US = '{raw}'"):
        _crew.spin_us()
    with pytest.raises(ValueError, match="FCIRW_SPIN_US"):  # when the env is built
        FCIRWVectorEnv(num_envs=2, **KW)


def test_spin_budget_default_and_zero(monkeypatch):
    monkeypatch.delenv(_crew.SPIN_ENV_VAR, raising=False)
    assert _crew.spin_us() == _crew.DEFAULT_SPIN_US
    monkeypatch.setenv(_crew.SPIN_ENV_VAR, "0")
    assert _crew.spin_us() == 0.0
    crew = _crew.Crew(1)
    try:
        assert crew.spins == 0
    finally:
        crew.close()


def test_a_copied_vector_env_steps_on_its_own(monkeypatch):
    # Copies and pickles leave the crew (threads) behind and start their own.
    import pickle

    env = _physics(4, 5, 2, monkeypatch, steps=1)
    a = np.full((4, 4), 0.2, dtype=np.float32)
    for clone in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
        x0 = env.X.copy()
        got = [clone.step(a)[0] for _ in range(3)]
        assert np.array_equal(env.X, x0) and clone._crew is not env._crew
        saved = copy.deepcopy(env)
        want = [env.step(a)[0] for _ in range(3)]
        assert all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
        clone.close()
        env = saved
    env.close()


def _step_in_child(env, a, conn):
    import os

    obs = env.step(a)[0]
    conn.send((obs, env._crew.pid == os.getpid() and env._crew.alive))
    conn.close()


def test_a_forked_child_steps_with_threads_of_its_own(monkeypatch):
    # The child inherits the crew object but not its threads: it starts a crew of its own and
    # steps exactly as the parent does.
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork on this platform")
    env = _physics(4, 6, 2, monkeypatch, steps=1)
    parent_crew = env._crew
    a = np.full((4, 4), -0.4, dtype=np.float32)
    ctx = mp.get_context("fork")
    here, there = ctx.Pipe()
    child = ctx.Process(target=_step_in_child, args=(env, a, there))
    child.start()
    assert here.poll(60), "the forked child did not step"
    got, own_crew = here.recv()
    child.join(30)
    assert own_crew
    assert child.exitcode == 0
    assert np.array_equal(got, env.step(a)[0])
    assert env._crew is parent_crew and parent_crew.alive
    env.close()


def test_an_interrupted_wait_lets_no_chunk_run_on(monkeypatch):
    # Ctrl-C while the stepping thread waits for a worker's last chunk: run() re-raises only
    # once every chunk taken has ended (the arrays stay in use until then) and hands out no
    # more of that batch.
    env = _physics(16, 8, 1, monkeypatch)
    args = env._physics_args()
    bounds = np.arange(17, dtype=np.int64)  # 16 chunks of one car
    crew = _crew.Crew(1, 1000.0)
    real_wait = _crew.S.wait_done
    calls = []

    def interrupted_wait(ctl, n, spins):
        calls.append(n)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real_wait(ctl, n, spins)

    try:
        crew.run(bounds, args)  # the worker is polling from here on
        monkeypatch.setattr(_crew.S, "wait_done", interrupted_wait)
        with pytest.raises(KeyboardInterrupt):
            crew.run(bounds, args)
        ctl = crew._state.ctl
        done = _crew.S.load(ctl, _crew.S.DONE)
        assert calls[1] == done <= 16  # waited for exactly the chunks taken
        assert _take_one(ctl, crew._state.generation, 16) == -1  # none handed out after
    finally:
        monkeypatch.undo()
        crew.close()
