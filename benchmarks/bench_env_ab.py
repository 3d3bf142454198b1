"""Side-by-side steps/s of the environments (and the simulator's real-time factor) at two git
revisions (docs/performance.md).

``python benchmarks/bench_env_ab.py REV_A REV_B [--pairs 3] [--steps 4000] [--cars 64] [--sim]``
checks each revision out into a temporary work tree (``worktree`` means the files on disk) and
runs ``bench_env._single`` (the single environment, with resets) and ``bench_env._vector`` in
fresh subprocesses, alternating A and B, so that a change of the machine's speed hits both
alike; ``--sim`` adds the headline simulator figure (``bench_sim.simulator``: S1002, Polach,
FCIRW, 2 ms), which unlike ``bench_ab.py`` runs each revision's whole package. Each checkout
compiles its kernels once first (numba caches them next to the sources). It prints every pair
and the ratios B/A; the results themselves are compared by the equivalence tests, not here.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
WORKTREE = "worktree"

_CODE = r"""
import json, sys, warnings
warnings.filterwarnings("ignore")
from benchmarks.bench_env import _single, _vector
single = _single("FCIRW-v0", {steps})
vector = _vector({cars}, {vector_steps}) if {cars} else {{}}
sim = 0.0
if {sim}:
    from benchmarks.bench_sim import simulator
    sim = simulator(("s1002",), ("polach",), ("fcirw",), dt=2e-3)[0]["real_time_factor"]
print(json.dumps({{"single": single["rate"], "vector": vector.get("rate", 0.0), "sim": sim}}))
"""


def _run(
    root: Path, steps: int, cars: int, vector_steps: int, sim: bool = False
) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(root))
    code = _CODE.format(steps=steps, cars=cars, vector_steps=vector_steps, sim=sim)
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, check=False
    )
    if p.returncode != 0:
        raise RuntimeError(f"benchmark at {root} failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev_a")
    ap.add_argument("rev_b")
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--steps", type=int, default=4000, help="single-env steps per measurement")
    ap.add_argument("--cars", type=int, default=64, help="vector env size (0: skip it)")
    ap.add_argument("--vector-steps", type=int, default=40)
    ap.add_argument("--sim", action="store_true", help="also the simulator's real-time factor")
    args = ap.parse_args()
    if args.pairs < 1 or args.steps < 100 or args.cars < 0 or args.vector_steps < 1:
        raise SystemExit("need --pairs >= 1, --steps >= 100, --cars >= 0, --vector-steps >= 1")
    with tempfile.TemporaryDirectory(prefix="fcirw_env_ab_") as tmp:
        roots = {}
        for tag, rev in (("A", args.rev_a), ("B", args.rev_b)):
            if rev == WORKTREE:
                roots[tag] = REPO
                continue
            root = Path(tmp) / tag
            subprocess.run(
                ["git", "worktree", "add", "--detach", "-f", str(root), rev],
                cwd=REPO, check=True, capture_output=True,
            )  # fmt: skip
            roots[tag] = root
        try:
            for root in roots.values():  # compile once (not timed)
                _run(root, 100, min(args.cars, 2), 2, args.sim)
            ratios_s, ratios_v, ratios_sim = [], [], []
            for k in range(args.pairs):
                a = _run(roots["A"], args.steps, args.cars, args.vector_steps, args.sim)
                b = _run(roots["B"], args.steps, args.cars, args.vector_steps, args.sim)
                ratios_s.append(b["single"] / a["single"])
                line = f"pair {k + 1}: single A {a['single']:8.0f} B {b['single']:8.0f} steps/s"
                if args.cars:
                    ratios_v.append(b["vector"] / a["vector"])
                    line += f"; vector({args.cars}) A {a['vector']:8.0f} B {b['vector']:8.0f}"
                if args.sim:
                    ratios_sim.append(b["sim"] / a["sim"])
                    line += f"; simulator A {a['sim']:6.1f}x B {b['sim']:6.1f}x"
                print(line, flush=True)
        finally:
            for root in roots.values():
                if root != REPO:
                    subprocess.run(
                        ["git", "worktree", "remove", "--force", str(root)],
                        cwd=REPO, check=False, capture_output=True,
                    )  # fmt: skip
    print(f"single env B/A: {', '.join(f'{r:.3f}' for r in ratios_s)}")
    if ratios_v:
        print(f"vector env B/A: {', '.join(f'{r:.3f}' for r in ratios_v)}")
    if ratios_sim:
        print(f"simulator B/A: {', '.join(f'{r:.3f}' for r in ratios_sim)}")


if __name__ == "__main__":
    main()
