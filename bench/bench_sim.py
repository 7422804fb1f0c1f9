"""Print the cost of grasp evaluation on the MuJoCo SDH: a realistic mix, raw stepping, one feasible grasp.

    /work/venv/bin/python bench/bench_sim.py [--object plate] [--preshape centric] [--n 400] [--seed 0]
        [--overlap-quality] [--repeats 1] [--feasible-only]

* the mix: half the poses uniform in the object's reach box (the random initial history of
  Kameleon [burn-in, np]), half near rims (a rim point, the grasp frame 2–12 cm away in a random
  direction, approach aimed at the rim point give or take 20°, random roll) — where a sampler
  spends its time once the rim heuristic has pulled it in;
* the raw ``mj_step(m, d, nstep=1000)`` throughput of the same compiled scene in a grasped state
  (a designed pinch after closing, the object's weight applied);
* efficiency = (evaluations/s × mean steps per evaluation) / raw steps/s: the share of the
  evaluation time that goes to physics at the raw rate (goal ≥ 0.85). Time spent in checks without
  steps (out-of-reach, open-preshape collision) and in ε counts against it;
* the same ratio with the raw rate of the mix's own physics: every ``mj_step`` call of the mix is
  replayed from its recorded state with nothing around it, so the ratio is the share of the mix's
  time spent inside ``mj_step`` (no choice of a reference state);
* where the mix's time goes: ``mj_step``, the other MuJoCo calls (collision checks, kinematics,
  resets, contact forces), the ε hulls, the KD-tree queries, and the rest;
* the time of one full feasible evaluation (goal ≤ 15 ms), median of repeated runs, sequential and
  with ``overlap_quality`` (the 6-D ε hull on a worker thread during the hold test; same results;
  ``kamlog run`` turns it on when the process may use two cores): for a designed grasp, and for
  the feasible grasps that 5000-iteration runs found (``bench/feasible_poses.json``, taken from
  the 10-seed reproduction's recordings), each mode checked to give the sequential evaluation.

``--overlap-quality`` runs the mix with ``overlap_quality=True``; ``--repeats`` repeats the mix and
the raw-rate measurement and prints the median efficiency.

Timings come from a shared 2-core machine; repeat a run before trusting a difference under ~30 %.
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from kamlog.sim.grasp import GraspEvaluator
from kamlog.sim.objects import load_object
from kamlog.sim.poses import random_poses

# Designed feasible grasps (the constants of tests/test_grasp.py) for the one-feasible timing.
DESIGNED = {
    ("plate", "centric"): (-0.1644, -0.0016, 0.0276, 0.576, -0.0051, 0.8174, -0.0072),
    ("plate", "parallel"): (-0.0001, 0.1654, 0.0279, 0.4022, 0.5744, 0.5815, -0.4124),
    ("pitcher", "parallel"): (-0.0547, 0.0547, 0.245, 0.0, 0.3827, 0.9239, 0.0),
    ("pan", "parallel"): (0.1462, 0.045, 0.0284, 0.5417, 0.5417, 0.4545, -0.4545),
    ("pan", "centric"): (0.2279, 0.0, 0.0525, 0.0, 0.766, 0.0, -0.6428),
    # feasible, but not robust to ±0.5 mm (ε ≈ 0.024 is close to min_GWS), hence not a test constant
    ("pitcher", "centric"): (-0.0547, 0.0547, 0.255, 0.0, 0.3827, 0.9239, 0.0),
}


def near_rim_poses(rng: np.random.Generator, n: int, rim_points: np.ndarray) -> np.ndarray:
    """Grasp frames 2–12 cm from a random rim point, approach aimed at it within ~20°, random roll."""
    r = rim_points[rng.integers(len(rim_points), size=n)]
    direction = rng.standard_normal((n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    p = r + rng.uniform(0.02, 0.12, (n, 1)) * direction
    aim = Rotation.from_rotvec(rng.normal(0.0, np.radians(20.0) / np.sqrt(2), (n, 3))).apply(-direction)
    rot = Rotation.align_vectors  # one pair at a time: z axis onto the approach
    quats = []
    for a, roll in zip(aim, rng.uniform(0, 2 * np.pi, n), strict=True):
        base = rot([a], [[0.0, 0.0, 1.0]])[0] * Rotation.from_rotvec([0.0, 0.0, roll])
        quats.append(base.as_quat(scalar_first=True))
    return np.concatenate([p, np.array(quats)], axis=1)


def raw_steps_per_second(
    ev: GraspEvaluator, grasp: np.ndarray, repeats: int = 5, nstep: int = 1000
) -> tuple[float, int]:
    """Median raw mj_step rate from the grasped state after closing, with the object's weight on."""
    ev_free = GraspEvaluator(ev.object, preshape=ev.preshape.name, hold_test=False)
    result = ev_free.evaluate(grasp)
    m, d = ev_free.model, ev_free.data
    d.xfrc_applied[ev_free.scene.object_body, 2] = -ev_free.scene.object_mass * 9.81
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    rates = []
    for _ in range(repeats):
        mujoco.mj_setState(m, d, state, spec)
        t = time.perf_counter()
        mujoco.mj_step(m, d, nstep=nstep)
        rates.append(nstep / (time.perf_counter() - t))
    return float(np.median(rates)), len(result.contacts)


def replayed_physics_seconds(ev: GraspEvaluator, mix: np.ndarray) -> float:
    """The time ``mj_step`` alone takes for exactly the steps the evaluations of ``mix`` take.

    Every ``mj_step`` call of the evaluations is recorded with the full integration state it
    started from (physics, controls, applied forces, mocap, warm start), then replayed from that
    state with nothing around it: the raw rate of the same physics, contact by contact.
    """
    m, d = ev.model, ev.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    calls = []
    step = ev._step

    def recording_step(n: int) -> None:
        state = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, state, spec)
        calls.append((state, n))
        step(n)

    # the evaluator's own phases call ev._step; its hold stage holds the same function as its _step
    ev._step = ev._hold._step = recording_step
    try:
        for x in mix:
            ev.evaluate(x)
    finally:
        del ev._step
        ev._hold._step = step
    seconds = 0.0
    for state, n in calls:
        mujoco.mj_setState(m, d, state, spec)
        t = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n)
        seconds += time.perf_counter() - t
    mujoco.mj_resetData(m, d)
    return seconds


def time_breakdown(ev: GraspEvaluator, mix: np.ndarray) -> dict[str, float]:
    """Where the mix's time goes: seconds in ``mj_step``, in the other MuJoCo calls, in the ε hull,
    in the KD-tree queries (μ' and the out-of-reach check), and the rest (Python, numpy).

    Timing wrappers go around the module-level names the evaluator calls (``mujoco`` in ``grasp``,
    ``contacts`` and ``hold``, the hull behind ``quality.epsilon_l1``, the evaluator's two KD trees)
    and are removed afterwards.
    """
    from kamlog.sim import contacts, grasp, hold, quality

    spent = collections.Counter()

    def timed(fn, key):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t

        return wrapper

    class MujocoProxy:
        def __getattr__(self, name):
            value = getattr(mujoco, name)
            return (
                timed(value, "mj_step" if name == "mj_step" else "other MuJoCo calls")
                if name.startswith("mj_")
                else value
            )

    class TreeProxy:
        def __init__(self, tree):
            self.data, self.query = tree.data, timed(tree.query, "KD-tree queries")

    modules = (grasp, contacts, hold)
    saved = quality.hull_offsets, ev._surface, ev._rim
    for module in modules:
        module.mujoco = MujocoProxy()
    quality.hull_offsets = timed(quality.hull_offsets, "ε hulls")
    ev._surface, ev._rim = TreeProxy(ev._surface), TreeProxy(ev._rim)
    try:
        t = time.perf_counter()
        for x in mix:
            ev.evaluate(x)
        total = time.perf_counter() - t
    finally:
        for module in modules:
            module.mujoco = mujoco
        quality.hull_offsets, ev._surface, ev._rim = saved
    spent["the rest (Python, numpy)"] = total - sum(spent.values())
    return {key: value / total for key, value in spent.items()}


def feasible_found_by_runs(obj, preshape: str) -> None:
    """Time the full evaluation of feasible grasps that runs found (``bench/feasible_poses.json``)."""
    poses = json.loads((Path(__file__).with_name("feasible_poses.json")).read_text()).get(obj.name)
    if not poses or preshape != "centric":
        return
    kinds = {"sequential": {}, "overlap_quality": {"overlap_quality": True}}
    evaluators = {kind: GraspEvaluator(obj, preshape=preshape, **options) for kind, options in kinds.items()}
    times: dict[str, list[float]] = {kind: [] for kind in kinds}
    steps, contacts, feasible = [], [], 0
    for pose in poses:
        x = np.array(pose)
        result = evaluators["sequential"].evaluate(x)
        feasible += result.feasible
        steps.append(result.sim_steps)
        contacts.append(len(result.contacts))
        for kind, evaluator in evaluators.items():  # interleaved, medians of 5
            runs = []
            for _ in range(5):
                t = time.perf_counter()
                same = evaluator.evaluate(x) == result
                runs.append(time.perf_counter() - t)
                assert same, f"{kind} evaluated {pose} differently"
            times[kind].append(np.median(runs))
    print(
        f"\nfeasible grasps found by 5000-iteration runs ({len(poses)}, {feasible} still feasible): "
        f"{np.mean(contacts):.1f} contacts, {np.median(steps):.0f} steps (median; max {max(steps)})"
    )
    seq = np.array(times["sequential"])
    for kind, measured in times.items():
        ms = np.array(measured) * 1e3
        print(
            f"  full evaluation, {kind}: median {np.median(ms):.1f} ms (max {ms.max():.1f}), "
            f"per grasp / sequential {np.median(np.array(measured) / seq):.2f}; "
            f"goal ≤ 15 ms met by {np.mean(ms <= 15):.0%}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--object", default="plate")
    parser.add_argument("--preshape", default="centric")
    parser.add_argument("--n", type=int, default=400, help="poses in the mix")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--overlap-quality", action="store_true", help="ε hull on a worker thread during the hold test")
    parser.add_argument("--repeats", type=int, default=1, help="repeat the mix, print the median efficiency")
    parser.add_argument("--feasible-only", action="store_true", help="only the feasible grasps that runs found")
    args = parser.parse_args()

    obj = load_object(args.object)
    if args.feasible_only:
        feasible_found_by_runs(obj, args.preshape)
        return
    t = time.perf_counter()
    ev = GraspEvaluator(obj, preshape=args.preshape, overlap_quality=args.overlap_quality)
    build = time.perf_counter() - t
    print(
        f"object {args.object} ({len(obj.pieces)} convex pieces, {len(obj.extra_geoms)} primitives), "
        f"preshape {args.preshape}, evaluator built in {build * 1e3:.0f} ms, reach radius {ev.reach_radius:.3f} m"
    )

    rng = np.random.default_rng(args.seed)
    half = args.n // 2
    mix = np.concatenate([random_poses(rng, half, obj), near_rim_poses(rng, args.n - half, obj.rim_points)])
    grasp = np.array(DESIGNED.get((args.object, args.preshape), DESIGNED[("plate", "centric")]))
    if (args.object, args.preshape) not in DESIGNED:
        grasp = None
    efficiencies = []
    for _ in range(max(1, args.repeats)):
        reasons = collections.Counter()
        steps = 0
        stepped_time = 0.0
        per_reason_time = collections.defaultdict(float)
        t0 = time.perf_counter()
        for x in mix:
            t = time.perf_counter()
            e = ev.evaluate(x)
            reason = e.reason + (" (swept)" if e.reason == "no_contact" and e.sim_steps == 0 else "")
            per_reason_time[reason] += time.perf_counter() - t
            reasons[reason] += 1
            steps += e.sim_steps
            if e.sim_steps:
                stepped_time += time.perf_counter() - t
        wall = time.perf_counter() - t0
        rate = len(mix) / wall
        mean_steps = steps / len(mix)
        raw, ncontacts = raw_steps_per_second(ev, grasp) if grasp is not None else (float("nan"), 0)
        efficiencies.append(rate * mean_steps / raw)
    physics = replayed_physics_seconds(ev, mix)

    print(f"\nmix of {len(mix)} poses (50 % uniform in the reach box, 50 % near rims)")
    print(f"  evaluations/s              {rate:10.1f}   ({wall * 1e3 / len(mix):.2f} ms mean)")
    print(f"  mean steps per evaluation  {mean_steps:10.1f}")
    print(f"  raw mj_step, grasped state {raw:10.0f} steps/s ({ncontacts} contacts after merging)")
    print(f"  efficiency                 {rate * mean_steps / raw:10.2f}   (goal ≥ 0.85)")
    if len(efficiencies) > 1:
        print(
            f"  median efficiency of {len(efficiencies)} repeats  {np.median(efficiencies):5.2f}   "
            f"(each: {', '.join(f'{v:.2f}' for v in efficiencies)}; the figures above are the last)"
        )
    print(
        f"  efficiency of the evaluations that step  {steps / stepped_time / raw:5.2f}   "
        f"(their time {stepped_time / wall:.0%} of the total; the rest are checks without physics)"
    )
    print(
        f"  raw mj_step over the mix's own steps, replayed from their states: {steps / physics:.0f} steps/s; "
        f"efficiency with it {physics / wall:.2f} (= the share of the mix's time inside mj_step), "
        f"{physics / stepped_time:.2f} for the evaluations that step"
    )
    shares = time_breakdown(ev, mix)
    print(
        "  where the time goes (wrapped calls; the wrappers add a little to the rest): "
        + ", ".join(f"{key} {share:.0%}" for key, share in sorted(shares.items(), key=lambda kv: -kv[1]))
    )
    print("  reason                  count   share   mean ms")
    for reason, count in reasons.most_common():
        print(f"    {reason:22s} {count:5d}   {count / len(mix):5.1%}   {per_reason_time[reason] * 1e3 / count:7.2f}")

    if grasp is not None:
        evaluators = {
            overlap: GraspEvaluator(obj, preshape=args.preshape, overlap_quality=overlap) for overlap in (False, True)
        }
        times = {False: [], True: []}
        result = None
        for _ in range(15):  # interleaved, so that both modes see the same load
            for overlap, evaluator in evaluators.items():
                t = time.perf_counter()
                result = evaluator.evaluate(grasp)
                times[overlap].append(time.perf_counter() - t)
        print(
            f"\none full feasible evaluation ({result.reason}, ε = {result.epsilon:.4f}, {result.sim_steps} steps, "
            f"{len(result.contacts)} contacts): median {np.median(times[False]) * 1e3:.1f} ms sequential, "
            f"{np.median(times[True]) * 1e3:.1f} ms with overlap_quality (goal ≤ 15 ms); "
            f"physics at the raw rate would be {result.sim_steps / raw * 1e3:.1f} ms"
        )
    else:
        print(f"\nno designed grasp for ({args.object}, {args.preshape}); known: {sorted(DESIGNED)}")
    feasible_found_by_runs(obj, args.preshape)


if __name__ == "__main__":
    main()
