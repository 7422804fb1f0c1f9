"""Development-seed measurements behind the defaults of the paper's open readings (README, "Readings
of what the paper leaves open").

Runs the default job (Kameleon [1000, np], 5000 iterations) for each variant × object × seed through
the runner API with a memory sink (the same payloads as ``kamlog run``) and prints, per variant and
object, the feasible proposals per run under the run's own rule and under the other counting rules
(lift success only, strict push test), how many runs found any, the feasible proposals per CPU-second,
the median rim distance of the sampling phase's proposals, and (indented below each row) the
sampling phase's five commonest reasons and the CPU seconds per run.

    python bench/readings.py                                 # the table's variants, seeds 100-109
    python bench/readings.py --seeds 100-102 --objects plate --variant '{"local_moves": 0.5}'

Only development seeds (≥ 100) were used to choose defaults; the reported tables use 0-9.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from multiprocessing import Pool

import numpy as np

# The approach decision (README, --approach and --rim-angle rows; seeds 100-104): the previous
# defaults, the forward approach under either θ reading (the last is today's default), the retreat.
# The earlier rows of the table were measured with the defaults of their time (approach none,
# from_rim): {"approach": "none", "rim_angle": "from_rim", ...} reproduces them.
VARIANTS = [
    {"approach": "none", "rim_angle": "from_rim"},
    {"rim_angle": "from_rim"},
    {},
    {"approach": "contact"},
]


def one(job):
    from kamlog import runner
    from kamlog.config import RunConfig

    variant, obj, seed, iterations = job
    config = RunConfig(object=obj, rng_seed=seed, iterations=iterations, **variant)
    cpu = time.process_time()
    result = runner.run(config, sink="memory", overlap_quality=False)
    cpu = time.process_time() - cpu
    evaluations = [p for topic, p in result.sink.messages if topic == "/sim/evaluation"]
    lift = collections.Counter(e["lift_outcome"] for e in evaluations)
    strict = collections.Counter(e["strict_outcome"] for e in evaluations)
    rim = [e["rim_distance"] for e in evaluations[config.burn_in :] if e["rim_distance"] is not None]
    reasons = collections.Counter(e["reason"] for e in evaluations[config.burn_in :])
    return dict(
        variant=variant,
        object=obj,
        seed=seed,
        feasible=result.feasible_proposals,
        lift_success=lift["success"],
        strict_held=strict["held"],
        cpu=cpu,
        rim_median=float(np.median(rim)) if rim else float("nan"),
        reasons=reasons,
    )


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        first, last = (int(v) for v in text.split("-"))
        return list(range(first, last + 1))
    return [int(v) for v in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100-109")
    parser.add_argument("--objects", default="plate,pan,pitcher")
    parser.add_argument("--variant", action="append", help="a JSON object of RunConfig keys (repeatable)")
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("-j", "--jobs", type=int, default=2)
    parser.add_argument("--log", help="append one JSON line per finished run to this file")
    parser.add_argument("--interleave", action="store_true", help="run seed by seed rather than variant by variant")
    args = parser.parse_args()
    variants = [json.loads(v) for v in args.variant] if args.variant else VARIANTS
    jobs = [(v, o, s, args.iterations) for v in variants for o in args.objects.split(",") for s in seeds_of(args.seeds)]
    if args.interleave:  # seed-major order: a cut-short measurement still covers every variant and object
        jobs.sort(key=lambda job: (job[2], args.objects.split(",").index(job[1])))
    rows = []
    with Pool(args.jobs) as pool:
        for row in pool.imap_unordered(one, jobs):
            rows.append(row)
            if args.log:  # one line per finished run, for a measurement that may be cut short
                with open(args.log, "a") as log:
                    log.write(json.dumps({**row, "reasons": dict(row["reasons"])}) + "\n")
    print(
        "variant | object | feasible/run (runs ≥ 1) | lift success only | strict | "
        "feasible/CPU-s | median rim distance (m)"
    )
    for v in variants:
        for o in args.objects.split(","):
            rs = [r for r in rows if r["variant"] == v and r["object"] == o]
            f = np.array([r["feasible"] for r in rs])
            print(
                f"{json.dumps(v) or '{}'} | {o} | {f.mean():.1f} ({(f >= 1).sum()}/{len(f)}) | "
                f"{np.mean([r['lift_success'] for r in rs]):.1f} | {np.mean([r['strict_held'] for r in rs]):.1f} | "
                f"{f.sum() / sum(r['cpu'] for r in rs):.2f} | {np.median([r['rim_median'] for r in rs]):.3f}"
            )
            reasons = sum((r["reasons"] for r in rs), collections.Counter())
            total = sum(reasons.values())
            shares = ", ".join(f"{k} {v / total:.1%}" for k, v in reasons.most_common(5))
            print(f"    sampling-phase reasons: {shares}; CPU-s/run {np.mean([r['cpu'] for r in rs]):.1f}")


if __name__ == "__main__":
    main()
