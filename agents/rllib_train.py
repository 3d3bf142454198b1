"""Train the project's agent with RLlib (new API stack) on a Ray cluster, then report as train.py.

``python -m agents.rllib_train`` (or ``fcirw-rllib-train``; needs the ``rllib`` extra)::

    python -m agents.rllib_train --timesteps 200000 --num-env-runners 2 \
        --num-envs-per-env-runner 8 --out runs/rllib            # a local Ray instance
    python -m agents.rllib_train --address auto ...             # an existing cluster
    python -m agents.rllib_train --resume runs/rllib/checkpoints/iter_000010 --timesteps 400000

What it does, in order:

1. connects to Ray (``--address``; none: a new local instance) with a runtime environment that
   sets every worker's threads (``NUMBA_NUM_THREADS`` = ``--physics-threads``,
   ``OMP_NUM_THREADS=1``) and the numba cache folder (``--numba-cache-dir``, node-local);
2. precompiles the numba kernels once per node (``fcirw_gym.precompile`` in a Ray task pinned to
   each alive node) before any env runner starts, so two runners on a node never compile the
   same kernels at once; ``sample_timeout_s`` (``--sample-timeout-s``, 600 s) still covers a
   cold compile;
3. trains PPO (or APPO / SAC, ``--algo``) on the agent env of :mod:`agents.rllib_env`: the
   native FCIRWVectorEnv per env runner (``gym_env_vectorize_mode="vector_entry_point"``;
   ``--vectorize sync`` for RLlib's own vectorisation of single envs), residual on the
   heuristic, fair termination and reward normalisation as Gymnasium wrappers,
   hyperparameters translated from ``agents/configs/<algo>.json`` (the SB3 defaults); a
   progress bar over iterations;
4. every ``--eval-every`` iterations evaluates the current policy on the validation lines of the
   held-out split (as train.py's EvalCallback) and keeps the best checkpoint in OUT/best;
   checkpoints in OUT/checkpoints/iter_NNNNNN (``Algorithm.save_to_path``), each with
   ``fcirw_policy.json`` so ``agents.evaluate`` can load it (:mod:`agents.rllib_policy`);
5. shuts Ray down and writes the same report as train.py (constant-force sweep, held-out
   comparison with the passive FCIRW, the best constant and the heuristic, targets, plots):
   OUT/report.json, OUT/report.md, OUT/comparison.png, OUT/traces.png, and
   OUT/validation.png (the validation cost over training).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report leaves the machine

ALGOS = ("ppo", "appo", "sac")
#: The RLlib algorithm class of each --algo.
ALGO_CLASSES = {"ppo": "PPOConfig", "appo": "APPOConfig", "sac": "SACConfig"}
ENV_NAME = "fcirw_agent"
#: A node-local folder: numba's cache files are not safe on a shared network folder.
DEFAULT_NUMBA_CACHE = os.path.join(tempfile.gettempdir(), "fcirw-numba-cache")


# ---------------------------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------------------------
def _positive_int(name: str) -> Any:
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be an integer >= 1") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be an integer >= 1")
        return v

    return parse


def _nonneg_int(name: str) -> Any:
    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be an integer >= 0") from None
        if v < 0:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be an integer >= 0")
        return v

    return parse


def _positive_float(name: str) -> Any:
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be a number > 0") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"{name} = {s!r} must be a number > 0")
        return v

    return parse


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog, description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    ap.add_argument("--algo", choices=ALGOS, default="ppo")
    ap.add_argument("--address", default=None,
                    help="Ray cluster address ('auto': the running cluster of this machine, or "
                         "host:port); default: start a local Ray instance")  # fmt: skip
    ap.add_argument("--num-env-runners", type=_nonneg_int("--num-env-runners"), default=1,
                    help="Ray actors that sample (0: sample in the driver)")  # fmt: skip
    ap.add_argument("--num-envs-per-env-runner", type=_positive_int("--num-envs-per-env-runner"),
                    default=8, help="cars per env runner (one native vector env)")  # fmt: skip
    ap.add_argument("--vectorize", choices=("native", "sync"), default="native",
                    help="native: FCIRWVectorEnv (vector_entry_point); sync: RLlib/Gymnasium "
                         "vectorise single envs")  # fmt: skip
    ap.add_argument(
        "--timesteps",
        type=_positive_int("--timesteps"),
        default=None,
        help="env steps to train for (default: the algorithm config's n_timesteps)",
    )
    ap.add_argument("--iterations", type=_positive_int("--iterations"), default=None,
                    help="stop after this many training iterations (with --timesteps: "
                         "whichever comes first)")  # fmt: skip
    ap.add_argument("--train-batch-size", type=_positive_int("--train-batch-size"), default=None,
                    help="env steps per PPO/APPO iteration (default: n_steps x n_envs of the "
                         "SB3 config, 4096)")  # fmt: skip
    ap.add_argument("--minibatch-size", type=_positive_int("--minibatch-size"), default=None)
    ap.add_argument("--num-epochs", type=_positive_int("--num-epochs"), default=None)
    ap.add_argument("--lr", type=_positive_float("--lr"), default=None, help="learning rate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--env-kwargs", default=None,
                    help="FCIRWEnv settings as JSON, e.g. '{\"duration_s\": 2.0}'")  # fmt: skip
    ap.add_argument("--out", default="runs/rllib", help="output folder")
    ap.add_argument("--resume", default=None, help="checkpoint folder to continue from")
    ap.add_argument("--checkpoint-every", type=_positive_int("--checkpoint-every"), default=10,
                    help="iterations between checkpoints (and at the end)")  # fmt: skip
    ap.add_argument(
        "--eval-every",
        type=_nonneg_int("--eval-every"),
        default=10,
        help="iterations between validation evaluations (0: at the end only)",
    )
    ap.add_argument("--eval-episodes", type=_positive_int("--eval-episodes"), default=3,
                    help="validation lines (held-out split) per evaluation")  # fmt: skip
    ap.add_argument("--heldout-episodes", type=_nonneg_int("--heldout-episodes"), default=10,
                    help="held-out lines of the final report (0: no report)")  # fmt: skip
    ap.add_argument("--sweep-scenarios", type=_positive_int("--sweep-scenarios"), default=6)
    ap.add_argument("--workers", type=_positive_int("--workers"),
                    default=min(2, os.cpu_count() or 1),
                    help="processes of the final sweep and evaluation")  # fmt: skip
    ap.add_argument(
        "--physics-threads",
        type=_positive_int("--physics-threads"),
        default=1,
        help="NUMBA_NUM_THREADS of every Ray worker (threads per vector env)",
    )
    ap.add_argument("--numba-cache-dir", default=None,
                    help="node-local numba cache of the Ray workers (default: this process's "
                         f"NUMBA_CACHE_DIR, else {DEFAULT_NUMBA_CACHE})")  # fmt: skip
    ap.add_argument(
        "--sample-timeout-s",
        type=_positive_float("--sample-timeout-s"),
        default=600.0,
        help="RLlib's sample_timeout_s (a cold compile fits)",
    )
    ap.add_argument("--no-precompile", action="store_true",
                    help="skip the per-node precompile (caches known to be warm)")  # fmt: skip
    ap.add_argument("--num-cpus", type=_positive_int("--num-cpus"), default=None,
                    help="CPUs of a local Ray instance (default: Ray's, all)")  # fmt: skip
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def parse_args(argv: Sequence[str] | None = None, prog: str | None = None) -> argparse.Namespace:
    ap = build_parser(prog)
    args = ap.parse_args(argv)
    if args.env_kwargs is not None:
        try:
            kw = json.loads(args.env_kwargs)
        except json.JSONDecodeError as e:
            ap.error(f"--env-kwargs is not valid JSON: {e}")
        if not isinstance(kw, dict):
            ap.error("--env-kwargs must be a JSON object of FCIRWEnv settings")
        args.env_kwargs = kw
    if args.resume is not None and not Path(args.resume).is_dir():
        ap.error(f"--resume {args.resume!r}: no such checkpoint folder")
    return args


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------
def train_config(args: argparse.Namespace) -> Any:
    """The project's TrainConfig (agents/configs/<algo>.json) the RLlib run follows: PPO and
    APPO take ppo.json's hyperparameters, SAC sac.json's."""
    from agents.training import apply_zoo_dict, default_config

    cfg = default_config("sac" if args.algo == "sac" else "ppo")
    over: dict[str, Any] = {"seed": int(args.seed)}
    if args.env_kwargs:
        over["env_kwargs"] = dict(args.env_kwargs)
    cfg = apply_zoo_dict(cfg, over)
    # validates the settings now (a bad keyword names itself before Ray starts)
    from fcirw_gym.env import FCIRWEnv

    FCIRWEnv(**{k: v for k, v in cfg.env.items()}).close()
    return cfg


def runtime_env(args: argparse.Namespace) -> dict[str, Any]:
    """The runtime environment of every Ray worker: threads and the numba cache."""
    cache = args.numba_cache_dir or os.environ.get("NUMBA_CACHE_DIR") or DEFAULT_NUMBA_CACHE
    return {
        "env_vars": {
            "NUMBA_NUM_THREADS": str(args.physics_threads),
            "OMP_NUM_THREADS": "1",
            "NUMBA_CACHE_DIR": str(cache),
            "RAY_USAGE_STATS_ENABLED": "0",
        }
    }


def algorithm_config(args: argparse.Namespace, cfg: Any) -> Any:
    """The RLlib AlgorithmConfig of the run (new API stack)."""
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from agents.rllib_env import agent_env_config

    hp = dict(cfg.hyperparams)
    net = list((hp.get("policy_kwargs") or {}).get("net_arch", [64, 64]))
    act = str((hp.get("policy_kwargs") or {}).get("activation_fn", "relu")).lower()
    if args.algo == "ppo":
        from ray.rllib.algorithms.ppo import PPOConfig as C
    elif args.algo == "appo":
        from ray.rllib.algorithms.appo import APPOConfig as C
    else:
        from ray.rllib.algorithms.sac import SACConfig as C
    config = C()
    config = config.environment(env=ENV_NAME, env_config=agent_env_config(cfg))
    config = config.env_runners(
        num_env_runners=args.num_env_runners,
        num_envs_per_env_runner=args.num_envs_per_env_runner,
        gym_env_vectorize_mode="vector_entry_point" if args.vectorize == "native" else "sync",
        sample_timeout_s=args.sample_timeout_s,
        num_cpus_per_env_runner=1,
    )
    config = config.learners(num_learners=0)
    config = config.debugging(seed=int(args.seed))
    lr = args.lr or float(hp.get("learning_rate", 3e-4))
    gamma = float(hp.get("gamma", 0.99))
    if args.algo in ("ppo", "appo"):
        batch = args.train_batch_size or int(hp.get("n_steps", 256)) * int(cfg.n_envs)
        mb = min(args.minibatch_size or int(hp.get("batch_size", 256)), batch)
        kw: dict[str, Any] = {
            "lr": lr, "gamma": gamma, "lambda_": float(hp.get("gae_lambda", 0.95)),
            "clip_param": float(hp.get("clip_range", 0.2)),
            "entropy_coeff": float(hp.get("ent_coef", 0.0)),
            "grad_clip": float(hp.get("max_grad_norm", 0.5)), "grad_clip_by": "global_norm",
            "train_batch_size_per_learner": batch, "use_kl_loss": False,
        }  # fmt: skip
        if args.algo == "ppo":
            kw["vf_clip_param"] = 1e6  # SB3 does not clip the value loss
            kw["minibatch_size"] = mb
            kw["num_epochs"] = args.num_epochs or int(hp.get("n_epochs", 5))
        else:
            # APPO (IMPALA-style, asynchronous): whole train batches, V-trace corrected; its
            # minibatches must be multiples of the rollout fragment
            # APPO's EnvRunnerStateServer (on by default in ray 2.61) left sample() waiting on
            # it forever with the native vector env here; the runners get weights pushed instead
            config = config.env_runners(rollout_fragment_length=64,
                                        use_env_runner_state_server=False)  # fmt: skip
            kw["minibatch_size"] = None
            kw["num_epochs"] = args.num_epochs or 1
        config = config.training(**kw)
        config = config.rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=net, fcnet_activation=act, vf_share_layers=False
            )
        )
    else:
        config = config.training(
            actor_lr=lr, critic_lr=lr, alpha_lr=lr, gamma=gamma,
            tau=float(hp.get("tau", 0.005)),
            train_batch_size_per_learner=args.train_batch_size or int(hp.get("batch_size", 256)),
            num_steps_sampled_before_learning_starts=int(hp.get("learning_starts", 2000)),
            replay_buffer_config={"type": "PrioritizedEpisodeReplayBuffer",
                                  "capacity": int(hp.get("buffer_size", 200_000))},
        )  # fmt: skip
        config = config.rl_module(
            model_config=DefaultModelConfig(fcnet_hiddens=net, fcnet_activation="relu")
        )
    return config


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------
def register_agent_env() -> None:
    """Register the agent env creator (agents.rllib_env.make_agent_env) under ENV_NAME."""
    from ray.tune.registry import register_env

    from agents.rllib_env import make_agent_env

    register_env(ENV_NAME, make_agent_env)


def precompile_on_nodes(verbose: bool = True) -> dict[str, float]:
    """fcirw_gym.precompile once on every alive node with CPUs (a Ray task pinned to each),
    in the workers' runtime environment (so into their numba cache). Returns node -> seconds."""
    import ray
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    @ray.remote(num_cpus=1)
    def _precompile() -> float:
        from fcirw_gym.precompile import precompile

        return float(precompile(jobs=1)["total"])

    nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0)]
    refs = {
        n["NodeID"]: _precompile.options(
            scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
        ).remote()
        for n in nodes
    }
    out = {node: ray.get(ref) for node, ref in refs.items()}
    if verbose:
        for node, t in out.items():
            print(f"precompiled on node {node[:12]} in {t:.1f} s", flush=True)
    return out


def init_ray(args: argparse.Namespace) -> None:
    import ray

    kw: dict[str, Any] = {"runtime_env": runtime_env(args), "log_to_driver": False}
    if args.address:
        ray.init(address=args.address, **kw)
    else:
        ray.init(address="local", include_dashboard=False, num_cpus=args.num_cpus, **kw)


# ---------------------------------------------------------------------------------------------
# Training loop
# ---------------------------------------------------------------------------------------------
def env_steps(result: Mapping[str, Any]) -> int:
    """Env steps sampled so far (lifetime) of an RLlib result dict."""
    er = result.get("env_runners", {}) or {}
    v = er.get("num_env_steps_sampled_lifetime", result.get("num_env_steps_sampled_lifetime"))
    return int(v or 0)


def validation_cost(module: Any, args: argparse.Namespace, cfg: Any) -> float:
    """Mean combined cost of the module on the validation lines (held-out split)."""
    from agents.evaluate import evaluate_policies, fleet_of, scenario_set
    from agents.policies import residual_base
    from agents.rllib_policy import RLlibPolicy
    from agents.training import env_config_for, residual_spec

    env_cfg = env_config_for(cfg)
    base, scale = residual_base(residual_spec(cfg), env_cfg)
    pol = RLlibPolicy(module=module, algo=args.algo, env_config=env_cfg, base=base,
                      residual_scale=scale)  # fmt: skip
    scen = scenario_set("validation", args.eval_episodes, fleet_of(env_cfg))
    res = evaluate_policies({"agent": pol}, scen, {"agent": env_cfg}, workers=1, record_first=0)
    return float(sum(e.metrics["cost"] for e in res["agent"]) / len(res["agent"]))


def save_checkpoint(algo: Any, path: Path, args: argparse.Namespace, cfg: Any,
                    extra: Mapping[str, Any]) -> Path:  # fmt: skip
    from agents.evaluate import write_json_atomic
    from agents.rllib_policy import write_policy_marker
    from agents.training import env_config_for, residual_spec

    path = Path(path).resolve()
    algo.save_to_path(str(path))
    write_policy_marker(path, {"algo": args.algo, "env": env_config_for(cfg),
                               "residual": residual_spec(cfg), **extra})  # fmt: skip
    write_json_atomic(path / "fcirw_train_args.json", vars(args))
    return path


def train(args: argparse.Namespace, cfg: Any, out: Path) -> dict[str, Any]:
    """Steps 2-4 of the module docstring (Ray is initialised). Returns the training summary."""
    from tqdm import tqdm

    register_agent_env()
    if not args.no_precompile:
        precompile_on_nodes(verbose=not args.no_progress)
    config = algorithm_config(args, cfg)
    algo = config.build_algo()
    if args.resume:
        algo.restore_from_path(str(Path(args.resume).resolve()))
    target_steps = args.timesteps or int(cfg.timesteps)
    max_iter = args.iterations
    validation: list[dict[str, Any]] = []
    best_path = out / "best"
    best_cost = float("inf")
    hist_path = out / "training_history.json"
    if args.resume and hist_path.is_file():
        hist = json.loads(hist_path.read_text())
        validation = hist.get("validation", [])
        best_cost = min([v["cost"] for v in validation], default=float("inf"))
    steps = 0
    it0 = int(algo.iteration or 0)
    it = it0
    t0 = time.time()
    steps0: int | None = None
    last_ckpt: Path | None = None
    bar = tqdm(total=target_steps, unit="step", disable=args.no_progress, desc="RLlib " + args.algo)
    try:
        while True:
            result = algo.train()
            it = int(algo.iteration)
            steps = env_steps(result)
            if steps0 is None:
                steps0 = 0 if not args.resume else steps - _iter_steps(result)
            bar.n = min(steps, target_steps)
            done = steps >= target_steps or (max_iter is not None and it >= max_iter)
            if (args.eval_every and it % args.eval_every == 0) or done:
                cost = validation_cost(algo.get_module(), args, cfg)
                validation.append({"iteration": it, "timesteps": steps, "cost": cost,
                                   "mean_reward": -cost})  # fmt: skip
                if cost < best_cost:
                    best_cost = cost
                    save_checkpoint(algo, best_path, args, cfg,
                                    {"iteration": it, "timesteps": steps,
                                     "validation_cost": cost})  # fmt: skip
                bar.set_postfix(validation_cost=f"{cost:.0f}", best=f"{best_cost:.0f}")
            if it % args.checkpoint_every == 0 or done:
                last_ckpt = save_checkpoint(algo, out / "checkpoints" / f"iter_{it:06d}", args,
                                            cfg, {"iteration": it, "timesteps": steps})  # fmt: skip
            bar.refresh()
            if done:
                break
    finally:
        bar.close()
    wall = time.time() - t0
    from agents.evaluate import write_json_atomic

    write_json_atomic(hist_path, {"validation": validation})
    algo.stop()
    trained = steps - (steps0 or 0)
    return {
        "algo": args.algo,
        "iterations": it - it0,
        "timesteps": steps,
        "wall_time_s": wall,
        "steps_per_s": trained / max(wall, 1e-9),
        "validation": validation,
        "best_checkpoint": str(best_path.resolve()) if best_path.is_dir() else None,
        "last_checkpoint": str(last_ckpt) if last_ckpt else None,
    }


def _iter_steps(result: Mapping[str, Any]) -> int:
    er = result.get("env_runners", {}) or {}
    return int(er.get("num_env_steps_sampled", 0) or 0)


# ---------------------------------------------------------------------------------------------
# Report (as train.py's)
# ---------------------------------------------------------------------------------------------
def plot_validation(validation: Sequence[Mapping[str, Any]], path: Path) -> Path | None:
    if not validation:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    ax.plot([v["timesteps"] for v in validation], [v["cost"] for v in validation], "o-")
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean combined cost, validation lines")
    ax.set_title("RLlib training: held-out validation", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def report(args: argparse.Namespace, cfg: Any, out: Path, tr: Mapping[str, Any],
           t_start: float) -> dict[str, Any]:  # fmt: skip
    """The held-out comparison and report of train.py for the best RLlib checkpoint."""
    from agents.cli import limits_analysis, verdict, write_report
    from agents.evaluate import (
        comparison_table,
        constant_sweep,
        evaluate_policies,
        fleet_of,
        make_policy,
        results_to_json,
        scenario_set,
        summarize,
    )
    from agents.training import env_config_for

    env_cfg = env_config_for(cfg)
    agent_path = tr["best_checkpoint"] or tr["last_checkpoint"]
    scen = scenario_set("heldout", args.heldout_episodes, fleet_of(env_cfg))
    sweep = constant_sweep(n_scenarios=args.sweep_scenarios, env_config=env_cfg,
                           workers=args.workers)  # fmt: skip
    names = {"agent": f"RLlib {args.algo.upper()} agent", "passive": "passive FCIRW",
             "best": f"best constant ({sweep['best_force'] / 1e3:g} kN)",
             "heuristic": "heuristic"}  # fmt: skip
    pols: dict[str, Any] = {
        names["agent"]: str(agent_path),
        names["passive"]: make_policy("passive", env_cfg),
        names["best"]: make_policy("best-constant", env_cfg, best_force=sweep["best_force"]),
        names["heuristic"]: make_policy("heuristic", env_cfg),
    }
    res = evaluate_policies(pols, scen, {k: env_cfg for k in pols}, workers=args.workers)
    sums = {k: summarize(v) for k, v in res.items()}
    table = comparison_table(sums, reference=names["passive"])
    ver = verdict(sums, res, names["agent"], names["passive"], names["best"], names["heuristic"])
    lim = limits_analysis(sweep, sums, names)
    rep = {
        "command": " ".join(["python -m agents.rllib_train"] + sys.argv[1:]),
        "wall_time_s": time.time() - t_start,
        "config": cfg.to_dict(),
        "rllib_args": vars(args),
        "model": str(agent_path),
        "training": dict(tr),
        "sweep": sweep,
        "eval_set": "heldout",
        "eval_episodes": len(scen),
        "results": results_to_json(res),
        "verdict": ver,
        "limits": lim,
        "table": table,
    }
    write_report(out, rep, res, sums, table, t_start)
    print(f"\nHeld-out comparison ({len(scen)} episodes of 'heldout', mean ± 95 % CI); report in "
          f"{out}/report.md:\n")  # fmt: skip
    print(table)
    return rep


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Run; exit status 0 done, 2 a bad configuration, 3 the output folder locked."""
    t_start = time.time()
    run_as_module = Path(sys.argv[0]).name == "rllib_train.py"
    args = parse_args(argv, prog or ("python -m agents.rllib_train" if run_as_module else None))
    try:
        cfg = train_config(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        import ray
    except ImportError:
        print("error: ray is not installed: pip install 'fcirw-gym[rllib]'", file=sys.stderr)
        return 2
    from agents.training import LockError, RunLock

    out = Path(args.out)
    lock = RunLock(out)
    try:
        lock.acquire()
    except LockError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    try:
        init_ray(args)
        try:
            tr = train(args, cfg, out)
        finally:
            ray.shutdown()
        plot_validation(tr["validation"], out / "validation.png")
        summary = (f"trained {tr['timesteps']} env steps in {tr['wall_time_s']:.0f} s "
                   f"({tr['steps_per_s']:.0f} steps/s); best checkpoint "
                   f"{tr['best_checkpoint']}")  # fmt: skip
        print(summary, flush=True)
        if args.heldout_episodes > 0:
            report(args, cfg, out, tr, t_start)
        else:
            from agents.evaluate import write_json_atomic

            write_json_atomic(out / "report.json", {"training": tr, "rllib_args": vars(args)})
        return 0
    finally:
        lock.release()


if __name__ == "__main__":
    raise SystemExit(main())
