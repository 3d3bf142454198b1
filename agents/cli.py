"""The main job: train the default agent, then compare it on held-out tracks with the baselines.

The ``fcirw-train`` console script and ``python train.py`` (a thin wrapper) run :func:`main`::

    fcirw-train                           # PPO, default budget, runs/default
    fcirw-train --algo sac --timesteps 50000 --out runs/sac
    fcirw-train --config my.toml --resume runs/default/checkpoints/rl_model_100000_steps.zip

Steps: (1) sweep constant normal forces on the training split -> the best constant; (2) train
the agent (random lines of the training split; checkpoints, best model on validation tracks);
(3) evaluate the agent (the best validation model), the passive FCIRW, the best constant and the
heuristic on the held-out tracks, together with (in the same process pool) the constant-force
sweep on those lines for the per-line relative cost (each policy's cost over each line's best
constant, a non-causal reference; agents.evaluate.per_line_relative); (4) write OUT/report.json,
OUT/report.md, OUT/*.png and print the comparison table last.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate import (
    SUPERVISED,
    comparison_table,
    constant_sweep,
    evaluate_policies,
    evaluate_with_line_sweep,
    fleet_of,
    make_policy,
    paired_improvement,
    per_line_markdown,
    per_line_section,
    plot_comparison,
    plot_traces,
    results_to_json,
    scenario_set,
    summarize,
    sweep_markdown,
    write_json_atomic,
    write_text_atomic,
)
from agents.policies import SupervisedPolicy
from agents.training import (
    LockError,
    RunLock,
    apply_zoo_dict,
    default_config,
    env_config_for,
    read_config_file,
    train,
)

#: The targets of the main job (relative reductions of the combined cost on held-out tracks).
TARGET_VS_PASSIVE = 0.25
TARGET_VS_BEST_CONSTANT = 0.10
TARGET_VS_HEURISTIC = 0.05
#: Presets of the main job: "default" trains in ~20 minutes on a 2-core machine and
#: evaluates on 30 held-out lines (10 leave the paired CIs of a few per cent wider than the
#: effect); "long" is for users with more time (ten times the timesteps, twice the lines).
PRESETS: dict[str, dict[str, int]] = {
    "default": {"eval_episodes": 30, "sweep_scenarios": 6},
    "long": {"n_timesteps_factor": 10, "eval_episodes": 60, "sweep_scenarios": 12},
}


def parse_args(argv: list[str] | None = None, prog: str | None = None) -> argparse.Namespace:
    """The command line's options (prog: the program name in the help; None: from argv[0])."""
    ap = argparse.ArgumentParser(
        prog=prog, description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    ap.add_argument(
        "--algo",
        choices=("ppo", "sac", "td3"),
        default=None,
        help="algorithm (default ppo, or the config file's)",
    )
    ap.add_argument("--timesteps", type=int, default=None, help="training timesteps")
    ap.add_argument("--n-envs", type=int, default=None, help="parallel cars while training")
    ap.add_argument(
        "--scenario",
        default=None,
        help="training scenario: a name, a .json/.toml file, or 'random' (default: "
        "random lines of the training split)",
    )
    ap.add_argument(
        "--eval-scenarios",
        default=None,
        help="evaluation set: heldout (default for random training), a name or a "
        "file (default: the training scenario when --scenario is fixed)",
    )
    ap.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        default="default",
        help="default: trains in ~20 min on 2 cores; long: 10x the timesteps, 60 "
        "evaluation lines, 12 sweep lines (explicit options override the preset)",
    )
    ap.add_argument(
        "--eval-episodes", type=int, default=None, help="evaluation episodes (preset: 30)"
    )
    ap.add_argument(
        "--sweep-scenarios",
        type=int,
        default=None,
        help="training-split scenarios of the best-constant sweep (preset: 6)",
    )
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--out", default="runs/default", help="output folder")
    ap.add_argument(
        "--config", default=None, help="hyperparameter file (.json or .toml, RL Zoo style)"
    )
    ap.add_argument("--device", default=None, help="torch device (cpu)")
    ap.add_argument("--resume", default=None, help="checkpoint .zip to continue from")
    ap.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes for the sweep and the evaluation",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--no-further",
        action="store_true",
        help="skip the further comparisons (the named scenarios, held-out lines with the new "
        "vehicle)",
    )
    ap.add_argument(
        "--no-per-line",
        action="store_true",
        help="skip the constant-force sweep on the evaluation lines (the report's 'Per line' "
        "section)",
    )
    args = ap.parse_args(argv)
    preset = PRESETS[args.preset]
    if args.eval_episodes is None:
        args.eval_episodes = preset["eval_episodes"]
    if args.sweep_scenarios is None:
        args.sweep_scenarios = preset["sweep_scenarios"]
    return args


def build_config(args: argparse.Namespace) -> Any:
    file_data: dict[str, Any] = {}
    if args.config:
        file_data = read_config_file(args.config)
    algo = args.algo or str(file_data.get("algo", "ppo")).lower()
    cfg = default_config(algo)
    if file_data:
        cfg = apply_zoo_dict(cfg, {k: v for k, v in file_data.items() if k != "algo"})
    over: dict[str, Any] = {}
    if args.timesteps is not None:
        over["n_timesteps"] = args.timesteps
    elif "n_timesteps_factor" in PRESETS[args.preset]:
        over["n_timesteps"] = cfg.timesteps * PRESETS[args.preset]["n_timesteps_factor"]
    if args.n_envs is not None:
        over["n_envs"] = args.n_envs
    if args.seed is not None:
        over["seed"] = args.seed
    if args.device is not None:
        over["device"] = args.device
    if args.scenario is not None and args.scenario != "random":
        over["env_kwargs"] = {"scenario": args.scenario}
    hc = cfg.hunting_constraint
    if "n_timesteps" in over and hc and hc.get("start_timesteps"):
        # the constraint keeps its share of the training (the default: its second half)
        start = round(hc["start_timesteps"] * over["n_timesteps"] / cfg.timesteps)
        over["hunting_constraint"] = {**hc, "start_timesteps": int(start)}
    return apply_zoo_dict(cfg, over) if over else cfg


def verdict(
    sums: dict[str, Any],
    results: dict[str, Any],
    agent: str,
    passive: str,
    best: str,
    heuristic: str | None = None,
) -> dict[str, Any]:
    """Did the agent meet the targets? Relative reductions of the total combined cost."""
    vs_p = paired_improvement(results[agent], results[passive])
    vs_b = paired_improvement(results[agent], results[best])
    vs_h = paired_improvement(results[agent], results[heuristic]) if heuristic else None
    yq_a = sums[agent]["yq_peak"]["mean"]
    yq_ok = yq_a <= sums[passive]["yq_peak"]["mean"] and yq_a <= sums[best]["yq_peak"]["mean"]
    hunt_ok = sums[agent]["hunting"]["mean"] <= sums[best]["hunting"]["mean"]

    def met(v: dict[str, float] | None, target: float) -> bool:
        # met: the reduction reaches the target and its paired 95 % CI excludes zero
        return bool(
            v is not None and v["relative"] >= target and v["mean_diff"] - v["ci_diff"] > 0.0
        )

    return {
        "vs_passive": vs_p,
        "vs_best_constant": vs_b,
        "vs_heuristic": vs_h,
        "target_vs_passive": TARGET_VS_PASSIVE,
        "target_vs_best_constant": TARGET_VS_BEST_CONSTANT,
        "target_vs_heuristic": TARGET_VS_HEURISTIC,
        "met_vs_passive": met(vs_p, TARGET_VS_PASSIVE),
        "met_vs_best_constant": met(vs_b, TARGET_VS_BEST_CONSTANT),
        "met_vs_heuristic": met(vs_h, TARGET_VS_HEURISTIC),
        "peak_yq_not_higher": bool(yq_ok),
        "hunting_not_higher": bool(hunt_ok),
        "agent_hunting": float(sums[agent]["hunting"]["mean"]),
        "best_hunting": float(sums[best]["hunting"]["mean"]),
    }


def limits_analysis(sweep: dict[str, Any], sums: dict[str, Any], names: dict[str, str]
                    ) -> dict[str, Any]:  # fmt: skip
    """Evidence of what bounds the gain: how far constants and the heuristic are from passive.

    oracle_constant: the per-scenario best constant on the sweep's scenarios (a lower bound of any
    policy that holds one force per line, e.g. a perfect speed/curvature schedule).
    """
    rows = sweep["rows"]
    per = [r["per_episode_cost"] for r in rows]
    n = len(per[0])
    oracle = sum(min(p[k] for p in per) for k in range(n))
    p0 = next((r for r in rows if abs(r["force_n"] - sweep.get("passive_force", -1)) < 1e-6),
              None)  # fmt: skip
    best = min(rows, key=lambda r: r["cost"]["mean"])
    out: dict[str, Any] = {
        "sweep_best_vs_worst": 1 - best["cost"]["mean"] / max(r["cost"]["mean"] for r in rows),
        "oracle_constant_total": oracle,
        "best_constant_total": sum(best["per_episode_cost"]),
    }
    out["oracle_vs_best_constant_train"] = 1 - oracle / max(out["best_constant_total"], 1e-12)
    if p0 is not None:
        tot_p = sum(p0["per_episode_cost"])
        out["passive_total_train"] = tot_p
        out["best_constant_vs_passive_train"] = 1 - out["best_constant_total"] / tot_p
        out["oracle_constant_vs_passive_train"] = 1 - oracle / tot_p
    c = {k: sums[v]["cost"]["mean"] for k, v in names.items()}
    out["heldout_heuristic_vs_passive"] = 1 - c["heuristic"] / c["passive"]
    out["heldout_best_constant_vs_passive"] = 1 - c["best"] / c["passive"]
    for key, metric in (("hunting", "hunting"), ("band_mm", "y_band_rms_mm"),
                        ("flange", "flange_share")):  # fmt: skip
        for who in ("agent", "best"):
            stat = sums[names[who]].get(metric)
            if stat is not None:
                out[f"heldout_{who}_{key}"] = stat["mean"]
    return out


#: Reset seeds per named scenario in the further comparison (each a service condition under
#: fleet="service").
NAMED_SEEDS = 2


def further_comparisons(pols: dict[str, Any], names: dict[str, str], env_cfg: dict[str, Any],
                        episodes: int, workers: int) -> dict[str, Any]:  # fmt: skip
    """The held-out comparison's policies on two further sets: the five named scenarios
    (NAMED_SEEDS reset seeds each, in the training environment) and the held-out lines with the
    new vehicle (fleet "nominal": the default profile, dampers as built, one friction per
    line). Per set: the markdown table and the paired reductions of the agent's total cost."""
    from fcirw_gym.env.scenarios import SCENARIO_NAMES

    named = [pair for n in SCENARIO_NAMES for pair in scenario_set(n, NAMED_SEEDS)]
    nominal = {**env_cfg, "fleet": "nominal"}
    nominal.pop("profile", None)  # the nominal fleet's default profile
    sets = {
        "named scenarios": (named, env_cfg),
        "held-out lines, new vehicle": (scenario_set("heldout", episodes, "nominal"), nominal),
    }
    out: dict[str, Any] = {}
    for label, (scen, cfg) in sets.items():
        res = evaluate_policies(pols, scen, {k: cfg for k in pols}, workers=workers,
                                record_first=0)  # fmt: skip
        sums = {k: summarize(v) for k, v in res.items()}
        a = names["agent"]
        out[label] = {
            "episodes": len(scen),
            "fleet": fleet_of(cfg),
            "table": comparison_table(sums, reference=names["passive"]),
            "vs_passive": paired_improvement(res[a], res[names["passive"]]),
            "vs_best_constant": paired_improvement(res[a], res[names["best"]]),
            "vs_heuristic": paired_improvement(res[a], res[names["heuristic"]]),
            "results": results_to_json(res),
        }
    return out


def _further_lines(further: dict[str, Any] | None) -> list[str]:
    if not further:
        return []
    lines: list[str] = []
    for label, f in further.items():
        red = ", ".join(
            f"{100 * f[k]['relative']:.1f} % below {who} (paired difference per episode "
            f"{f[k]['mean_diff']:.0f} ± {f[k]['ci_diff']:.0f})"
            for k, who in (("vs_passive", "passive"), ("vs_best_constant", "the best constant"),
                           ("vs_heuristic", "the heuristic"))
        )  # fmt: skip
        lines += [f"## Also: {label} ({f['episodes']} episodes, fleet {f['fleet']})", "",
                  f["table"], "", f"Agent: {red}.", ""]  # fmt: skip
    return lines


def pct(x: float) -> str:
    """A relative figure as a per cent with one decimal."""
    return f"{100 * x:.1f} %"


def _supervised_target_lines(v: dict[str, Any] | None, report: dict[str, Any]) -> list[str]:
    """The targets of the agent with the stability supervisor (defaults; not trained with it)."""
    if not v:
        return []

    def mark(ok: bool) -> str:
        return "met" if ok else "MISSED"

    hunting, best_hunting = v.get("agent_hunting"), v.get("best_hunting")
    return [
        "- the same model with the stability supervisor (its defaults, not trained with it; "
        "docs/agents.md, \"Stability supervisor\"): "
        f"{pct(v['vs_passive']['relative'])} below passive ({mark(v['met_vs_passive'])}), "
        f"{pct(v['vs_best_constant']['relative'])} below the best constant "
        f"({mark(v['met_vs_best_constant'])}), {pct(v['vs_heuristic']['relative'])} below the "
        f"heuristic ({mark(v['met_vs_heuristic'])}; paired difference "
        f"{v['vs_heuristic']['mean_diff']:.0f} ± {v['vs_heuristic']['ci_diff']:.0f}), peak Y/Q "
        f"not higher: {'yes' if v['peak_yq_not_higher'] else 'NO'}, hunting share not higher: "
        f"{'yes' if v['hunting_not_higher'] else 'NO'}"
        + (f" ({hunting:.2f} against {best_hunting:.2f})" if hunting is not None
           and best_hunting is not None else ""),
    ]  # fmt: skip


def constraint_summary(log: dict[str, Any] | None) -> dict[str, Any] | None:
    """What the report keeps of a constrained training's log (agents.training, the hunting
    constraint): its settings, the final multiplier, the last rollouts' unsafe-step rate, and
    the validation kept as best model (None: no constraint)."""
    if not log:
        return None
    rolls, vals = log.get("rollouts") or [], log.get("validations") or []
    tail = rolls[-max(1, len(rolls) // 10) :] if rolls else []
    saved = [v for v in vals if v.get("saved")]
    kept = saved[-1] if saved else None
    return {
        "settings": log.get("settings"),
        "final_multiplier": rolls[-1]["multiplier"] if rolls else None,
        "train_unsafe_rate_last_tenth": float(np.mean([r["unsafe_rate"] for r in tail]))
        if tail
        else None,
        "kept_validation": kept,
        "feasible_validations": sum(bool(v["feasible"]) for v in vals),
        "validations": len(vals),
    }


def _constraint_lines(c: dict[str, Any] | None) -> list[str]:
    if not c or not c.get("settings"):
        return []
    s, kept = c["settings"], c.get("kept_validation")
    lines = [
        "## Hunting constraint",
        "",
        'Trained against the hunting constraint (Lagrangian; docs/agents.md, "Stability '
        f'monitor and hunting constraint"): budget {s["budget"]:.3f} of steps with the '
        f"band-passed lateral envelope above {1e3 * s['amplitude_m']:.1f} mm; final multiplier "
        f"{c['final_multiplier']:.2f} (ceiling {s['max_multiplier']:g}); unsafe-step rate in "
        f"the last tenth of training {c['train_unsafe_rate_last_tenth']:.3f}.",
    ]
    if kept:
        lines.append(
            f"Kept model: the validation at {kept['timesteps']} timesteps, cost "
            f"{-kept['mean_reward']:.0f}, unsafe-step rate {kept['unsafe_rate']:.3f} "
            f"({'within' if kept['feasible'] else 'above'} the budget; "
            f"{c['feasible_validations']} of {c['validations']} validations within it)."
        )
    return [*lines, ""]


def _learning_curve_lines(curve: dict[str, Any] | None) -> list[str]:
    if not curve or not curve.get("timesteps"):
        return []
    last = curve["agent_cost"][-1]
    return [
        "## Learning curve",
        "",
        f"![learning curve](learning_curve.png): mean combined cost on the {curve['lines']} "
        f"validation lines (held-out split, disjoint from the test lines) at each evaluation; "
        f"last {last:.0f}, heuristic {curve['heuristic_cost']:.0f}, best constant "
        f"{curve['best_constant_cost']:.0f} on the same lines.",
        "",
    ]


def learning_curve(validation: list[dict[str, float]], env_cfg: dict[str, Any],
                   episodes: int, best_force: float, workers: int) -> dict[str, Any]:  # fmt: skip
    """The agent's validation costs (minus SB3's mean validation reward) with the heuristic's
    and the best constant's mean costs on the same validation lines."""
    scen = scenario_set("validation", episodes, fleet_of(env_cfg))
    pols = {
        "heuristic": make_policy("heuristic", env_cfg),
        "best": make_policy("best-constant", env_cfg, best_force=best_force),
    }
    res = evaluate_policies(pols, scen, {k: env_cfg for k in pols}, workers=workers,
                            record_first=0)  # fmt: skip
    cost = {k: float(np.mean([e.metrics["cost"] for e in v])) for k, v in res.items()}
    return {
        "lines": len(scen),
        "timesteps": [int(x["timesteps"]) for x in validation],
        "agent_cost": [-float(x["mean_reward"]) for x in validation],
        "heuristic_cost": cost["heuristic"],
        "best_constant_cost": cost["best"],
        "best_force": best_force,
    }


def plot_learning_curve(curve: dict[str, Any], path: Path) -> Path | None:
    """learning_curve.png: the agent's validation cost against timesteps, with the heuristic's
    and the best constant's levels."""
    if not curve.get("timesteps"):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(curve["timesteps"], curve["agent_cost"], "o-", label="agent (validation)")
    ax.axhline(curve["heuristic_cost"], color="C1", ls="--", label="heuristic")
    ax.axhline(curve["best_constant_cost"], color="C2", ls=":",
               label=f"best constant ({curve['best_force'] / 1e3:g} kN)")  # fmt: skip
    ax.set_xlabel("timesteps")
    ax.set_ylabel(f"mean combined cost, {curve['lines']} validation lines")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(
    out: Path, report: dict[str, Any], res: Any, sums: Any, table: str, t_start: float
) -> None:
    """The comparison's plots (traces.png, comparison.png), report.json and report.md in out;
    report's wall_time_s is set from t_start (time.time() at the job's start) first."""
    plot_traces(res, out / "traces.png")
    plot_comparison(sums, out / "comparison.png")
    if report.get("learning_curve"):
        plot_learning_curve(report["learning_curve"], out / "learning_curve.png")
    report["wall_time_s"] = time.time() - t_start
    write_json_atomic(out / "report.json", report)
    write_text_atomic(out / "report.md", report_markdown(report, table))


def _hunting_limit_lines(v: dict[str, Any], lim: dict[str, Any]) -> list[str]:
    """The report's evidence line when the hunting target is missed (else none)."""
    if v.get("hunting_not_higher", True) or "heldout_agent_band_mm" not in lim:
        return []
    return [
        f"- hunting: share {lim['heldout_agent_hunting']:.2f} against the best constant's "
        f"{lim['heldout_best_hunting']:.2f}, with lateral motion in the hunting band "
        f"{lim['heldout_agent_band_mm']:.2f} mm RMS against "
        f"{lim['heldout_best_band_mm']:.2f} and time in flange contact "
        f"{lim['heldout_agent_flange']:.2f} against {lim['heldout_best_flange']:.2f}"
        + (
            ": the agent holds the wheelsets off the flange with a coupling that oscillates, "
            "and the combined cost pays for that trade"
            if lim["heldout_agent_flange"] < lim["heldout_best_flange"]
            and lim["heldout_agent_band_mm"] > lim["heldout_best_band_mm"]
            else ""
        )
        + ". The stability supervisor brings the share down at a price in cost (the agent "
        'with it: under Targets; docs/agents.md, "Stability supervisor" and "Stability '
        'monitor and hunting constraint").'
    ]


def report_markdown(report: dict[str, Any], table: str) -> str:
    v, lim = report["verdict"], report["limits"]

    lines = [
        "# Training report",
        "",
        f"Command: `{report['command']}`; wall time {report['wall_time_s']:.0f} s "
        f"(training {report['training']['wall_time_s']:.0f} s, "
        f"{report['training']['timesteps']} timesteps at "
        f"{report['training']['steps_per_s']:.0f} steps/s).",
        "",
        "## Best constant normal force (training split)",
        "",
        sweep_markdown(report["sweep"]),
        "",
        f"## Held-out comparison ({report['eval_episodes']} episodes, '{report['eval_set']}', "
        "mean ± 95 % CI)",
        "",
        table,
        "",
        *_per_line_lines(report.get("per_line")),
        "## Targets",
        "",
        f"- combined cost vs passive FCIRW: {pct(v['vs_passive']['relative'])} lower "
        f"(target {pct(v['target_vs_passive'])}): {'met' if v['met_vs_passive'] else 'MISSED'}",
        f"- combined cost vs best constant: {pct(v['vs_best_constant']['relative'])} lower "
        f"(target {pct(v['target_vs_best_constant'])}): "
        f"{'met' if v['met_vs_best_constant'] else 'MISSED'}",
        f"- peak Y/Q not higher than both: {'yes' if v['peak_yq_not_higher'] else 'NO'}",
        f"- hunting share not higher than the best constant's: "
        f"{'yes' if v.get('hunting_not_higher', True) else 'NO'}"
        + (
            f" ({lim['heldout_agent_hunting']:.2f} against {lim['heldout_best_hunting']:.2f})"
            if "heldout_agent_hunting" in lim
            else ""
        ),
        f"- combined cost vs the heuristic (the learned part's contribution): "
        f"{pct(v['vs_heuristic']['relative'])} lower (target "
        f"{pct(v.get('target_vs_heuristic', TARGET_VS_HEURISTIC))}; paired mean difference per "
        f"episode {v['vs_heuristic']['mean_diff']:.0f} ± {v['vs_heuristic']['ci_diff']:.0f}): "
        f"{'met' if v.get('met_vs_heuristic') else 'MISSED'}"
        if v.get("vs_heuristic")
        else "",
        *(
            [
                f"- also against the heuristic with the agent's stability supervisor: "
                f"{pct(v['vs_heuristic_supervised']['relative'])} lower (paired mean difference "
                f"per episode {v['vs_heuristic_supervised']['mean_diff']:.0f} ± "
                f"{v['vs_heuristic_supervised']['ci_diff']:.0f})"
            ]
            if v.get("vs_heuristic_supervised")
            else []
        ),
        *_supervised_target_lines(v.get("supervised"), report),
        "",
        "A target is met when the reduction reaches it and the paired 95 % CI of the per-episode "
        "difference excludes zero.",
        "",
        *_further_lines(report.get("further")),
        *_learning_curve_lines(report.get("learning_curve")),
        *_constraint_lines(report.get("training", {}).get("constraint")),
        "## Reproducibility",
        "",
        "On the same machine with the same library versions (constraints.txt) this report "
        "comes out the same to every printed digit. numba compiles the physics for the host CPU "
        "and torch picks its kernels by CPU, so on another CPU the trained agent's row moves at "
        "the level of rounding changes amplified by training: by 0.3 % of its combined cost "
        "between two machines of the same kind (2039 against 2044, measured on the 0.1.0 model); "
        "the passive, constant and "
        "heuristic rows (no learning) move in the last digits only. The reductions above hold "
        "to about 0.5 percentage points across machines; quote them to whole per cent.",
        "",
        "## What limits the gain (evidence)",
        "",
        f"- best constant vs passive on the training sweep: "
        f"{pct(lim.get('best_constant_vs_passive_train', float('nan')))}; per-line oracle "
        f"constant (the best force chosen per line, a bound for any speed/curvature schedule): "
        f"{pct(lim.get('oracle_constant_vs_passive_train', float('nan')))}; so choosing the "
        f"force per line gains at most {pct(lim['oracle_vs_best_constant_train'])} over the "
        "best single constant: beating it by 10 % needs gains within a line (transitions, "
        "irregularity, hunting), which is what the agent's correction must find.",
        f"- held out: best constant vs passive {pct(lim['heldout_best_constant_vs_passive'])}, "
        f"heuristic vs passive {pct(lim['heldout_heuristic_vs_passive'])}.",
    ]
    lines += _hunting_limit_lines(v, lim)
    val = report["training"].get("validation") or []
    if val:
        lines.append(
            "- validation reward during training (timesteps: mean episode reward): "
            + ", ".join(f"{x['timesteps']}: {x['mean_reward']:.0f}" for x in val)
        )
    lines.append("")
    return "\n".join(lines)


def _per_line_lines(section: dict[str, Any] | None) -> list[str]:
    """report.md's "Per line" section (nothing for a report without one)."""
    if not section:
        return []
    return ["## Per line", "", per_line_markdown(section), ""]


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run the main job (argv: the options; None: sys.argv[1:]); returns the exit status:
    0 done, 2 a bad configuration, 3 the output folder locked by another training."""
    t_start = time.time()
    args = parse_args(argv, prog)
    try:
        cfg = build_config(args)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    lock = RunLock(out)
    try:
        lock.acquire()
    except LockError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    try:
        return _run(args, cfg, out, t_start)
    finally:
        lock.release()


def _run(args: argparse.Namespace, cfg: Any, out: Path, t_start: float) -> int:
    from fcirw_gym.params import ActuatorParams

    env_cfg = env_config_for(cfg)
    fixed = cfg.env.get("scenario") not in (None, "random")
    eval_set = args.eval_scenarios or (cfg.env["scenario"] if fixed else "heldout")
    scen = scenario_set(eval_set, args.eval_episodes, fleet_of(env_cfg))
    log = (lambda m: None) if args.no_progress else (lambda m: print(m, flush=True))

    log(f"[1/4] constant-force sweep on {args.sweep_scenarios} training-split lines ...")
    sweep = constant_sweep(n_scenarios=args.sweep_scenarios, env_config=env_cfg,
                           workers=args.workers)  # fmt: skip
    passive_force = ActuatorParams().passive_normal_force
    sweep["passive_force"] = passive_force
    log(sweep_markdown(sweep))

    log(f"[2/4] training {cfg.algo.upper()} for {cfg.timesteps} timesteps "
        f"({cfg.n_envs} cars) into {out} ...")  # fmt: skip
    tr = train(cfg, out, resume=args.resume, progress_bar=not args.no_progress, lock=False)
    agent_path = tr.best_model_path or tr.model_path

    log(
        f"[3/4] evaluating on {len(scen)} '{eval_set}' episodes"
        f"{'' if args.no_per_line else ', with the constant-force sweep on those lines'} ..."
    )
    agent = make_policy(str(agent_path), env_cfg)
    names = {
        "agent": f"{cfg.algo.upper()} agent",
        "passive": "passive FCIRW",
        "best": f"best constant ({sweep['best_force'] / 1e3:g} kN)",
        "heuristic": "heuristic",
    }
    pols: dict[str, Any] = {
        names["agent"]: str(agent_path),
        names["passive"]: make_policy("passive", env_cfg),
        names["best"]: make_policy("best-constant", env_cfg, best_force=sweep["best_force"]),
        names["heuristic"]: make_policy("heuristic", env_cfg),
    }
    if getattr(agent, "supervisor", None) is not None:
        # the learned part's contribution, like for like: the heuristic with the same supervisor
        names["heuristic_supervised"] = "heuristic + supervisor"
        pols[names["heuristic_supervised"]] = SupervisedPolicy(
            make_policy("heuristic", env_cfg), copy.deepcopy(agent.supervisor),
            name=names["heuristic_supervised"],
        )  # fmt: skip
    else:
        # the hunting target's variant of the same model: with the stability supervisor (its
        # defaults), not trained with it
        names["agent_supervised"] = f"{names['agent']} + supervisor"
        pols[names["agent_supervised"]] = SUPERVISED + str(agent_path)
    del agent
    cfgs = {k: env_cfg for k in pols}
    per_line = None
    if args.no_per_line:
        res = evaluate_policies(pols, scen, cfgs, workers=args.workers)
    else:
        # The policies and the constant-force sweep on the same lines (the per-line reference)
        # as one batch of jobs in one pool; the passive and best constants' episodes are reused.
        res, line_sweep = evaluate_with_line_sweep(
            pols, scen, cfgs, sweep_env_config=env_cfg, workers=args.workers
        )
        per_line = per_line_section(res, line_sweep)
    sums = {k: summarize(v) for k, v in res.items()}
    table = comparison_table(sums, reference=names["passive"])

    further = None
    if not args.no_further:
        log("[3/4] ... and on the named scenarios and on held-out lines with the new vehicle ...")
        further = further_comparisons(pols, names, env_cfg, args.eval_episodes, args.workers)
    log("[4/4] writing the report ...")
    curve = learning_curve(tr.validation, env_cfg, cfg.eval_episodes, sweep["best_force"],
                           args.workers) if tr.validation else None  # fmt: skip
    ver = verdict(sums, res, names["agent"], names["passive"], names["best"], names["heuristic"])
    if "heuristic_supervised" in names:
        ver["vs_heuristic_supervised"] = paired_improvement(
            res[names["agent"]], res[names["heuristic_supervised"]]
        )
    if "agent_supervised" in names:
        ver["supervised"] = verdict(sums, res, names["agent_supervised"], names["passive"],
                                    names["best"], names["heuristic"])  # fmt: skip
    lim = limits_analysis(sweep, sums, names)
    report = {
        "command": _command_line(),
        "wall_time_s": time.time() - t_start,
        "config": cfg.to_dict(),
        "model": str(agent_path),
        "final_model": str(tr.model_path),
        "training": {
            "timesteps": tr.timesteps,
            "wall_time_s": tr.wall_time_s,
            "steps_per_s": tr.steps_per_s,
            "validation": tr.validation,
            "constraint": constraint_summary(tr.constraint),
        },  # fmt: skip
        "sweep": sweep,
        "eval_set": eval_set,
        "eval_episodes": len(scen),
        "results": results_to_json(res),
        "verdict": ver,
        "limits": lim,
        "per_line": per_line,
        "learning_curve": curve,
        "further": further,
        "table": table,
    }
    write_report(out, report, res, sums, table, t_start)
    v = ver
    # Whole per cent: what holds across machines (report.md, "Reproducibility").
    print(
        f"\nAgent {names['agent']} ({agent_path}); combined cost "
        f"{100 * v['vs_passive']['relative']:.0f} % below passive (target "
        f"{100 * TARGET_VS_PASSIVE:.0f} %), {100 * v['vs_best_constant']['relative']:.0f} % below "
        f"the best constant (target {100 * TARGET_VS_BEST_CONSTANT:.0f} %), peak Y/Q "
        f"{'not higher' if v['peak_yq_not_higher'] else 'HIGHER'}, "
        f"{100 * v['vs_heuristic']['relative']:.0f} % below the heuristic (target "
        f"{100 * TARGET_VS_HEURISTIC:.0f} %); report in "
        f"{out}/report.md; "
        f"wall time {report['wall_time_s']:.0f} s.\n"
    )
    print(f"Held-out comparison ({len(scen)} episodes of '{eval_set}', mean ± 95 % CI):\n")
    print(table)
    if per_line is not None:
        rel = per_line["relative"]
        print(
            "\nPer-line relative cost (mean over lines of cost / that line's best constant, a "
            "non-causal reference; 1.0 = as good, lower is better): "
            + ", ".join(f"{k} {v['mean']:.2f}" for k, v in rel.items())
        )
    return 0


def _command_line() -> str:
    """How this run was started: ``python train.py ...`` or ``fcirw-train ...``."""
    prog = Path(sys.argv[0]).name
    head = f"python {prog}" if prog.endswith(".py") else prog
    return " ".join([head] + sys.argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
