"""Print the cost of the approach stage (``kamlog/sim/approach.py``) on the MuJoCo SDH.

    /work/venv/bin/python bench/bench_approach.py [--object plate] [--n 400] [--seed 0]

For each reading (none, forward, contact) it evaluates bench_sim's mix (half the poses uniform in
the reach box, half 2–12 cm from a rim point and aimed at it) and prints the evaluations per second,
the open-preshape collision checks per evaluation (one ``mj_kinematics`` + ``mj_collision`` each),
the time spent in them, the physics steps per evaluation, how many poses moved and how far, and the
feasible count. The approach costs collision checks, no physics; the grasps it makes possible cost
physics of their own (closing, lift), which shows in the steps column.

Timings come from a shared 2-core machine; repeat a run before trusting a difference under ~30 %.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_sim import near_rim_poses

from kamlog.sim.approach import ApproachSettings
from kamlog.sim.grasp import GraspEvaluator
from kamlog.sim.objects import load_object
from kamlog.sim.poses import random_poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--n", type=int, default=400, help="poses in the mix")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    obj = load_object(args.object)
    rng = np.random.default_rng(args.seed)
    half = args.n // 2
    mix = np.concatenate([random_poses(rng, half, obj), near_rim_poses(rng, args.n - half, obj.rim_points)])
    print(f"object {args.object}, {len(mix)} poses (half uniform in the reach box, half near rims)")
    print(
        "reading | eval/s | checks/eval | check time/eval (ms) | steps/eval | moved | median |travel| (cm) | feasible"
    )
    for kind in ("none", "forward", "contact"):
        ev = GraspEvaluator(obj, approach=ApproachSettings(kind))
        checks = [0, 0.0]
        inner = ev._open_collides

        def counted(palm_pos, inner=inner, checks=checks):
            t = time.perf_counter()
            hit = inner(palm_pos)
            checks[0] += 1
            checks[1] += time.perf_counter() - t
            return hit

        ev._open_collides = counted  # type: ignore[method-assign]
        reasons: collections.Counter[str] = collections.Counter()
        steps, travels = 0, []
        t0 = time.perf_counter()
        for x in mix:
            e = ev.evaluate(x)
            reasons[e.reason] += 1
            steps += e.sim_steps
            if e.approach_travel:
                travels.append(abs(e.approach_travel))
        wall = time.perf_counter() - t0
        n = len(mix)
        median = np.median(travels) * 100 if travels else 0.0
        print(
            f"{kind} | {n / wall:.0f} | {checks[0] / n:.1f} | {checks[1] / n * 1e3:.2f} | {steps / n:.0f} | "
            f"{len(travels)} | {median:.1f} | {reasons['feasible']}"
        )
        print(f"    reasons: {dict(reasons.most_common())}")


if __name__ == "__main__":
    main()
