"""Print the cost of ε (Ferrari–Canny L1) by contact count, of its early rejection, and of building objects.

    /work/venv/bin/python bench/bench_quality.py

Contact sets are drawn on a sphere of radius 5 cm with normals tilted from the inward direction
(most are in force closure); "one-sided" sets all push up on a box's bottom face and are rejected by the
3-D pre-check before the 6-D hull. Times are medians over repeated calls on a shared machine.
"""

from __future__ import annotations

import time

import numpy as np

from kamlog.sim import objects, quality, rims


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def _sets(rng, n_contacts, count, one_sided=False):
    out = []
    for _ in range(count):
        if one_sided:  # fingers all pushing up on the bottom face of a box: no force closure
            p = np.column_stack((rng.uniform(-0.04, 0.04, (n_contacts, 2)), np.full(n_contacts, -0.05)))
            n = np.tile([0.0, 0.0, 1.0], (n_contacts, 1))
            out.append((p, n))
            continue
        p = rng.normal(size=(n_contacts, 3))
        p = 0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)
        n = -p / 0.05 + 0.3 * rng.normal(size=(n_contacts, 3))
        out.append((p, n))
    return out


def main() -> None:
    rng = np.random.default_rng(0)
    com = np.zeros(3)
    print("ε (8-edge cones, QJ hull)        median ms   mean ε   in force closure")
    for n_contacts in (2, 3, 4, 6, 9, 12):
        sets = _sets(rng, n_contacts, 40)
        values = [quality.epsilon_l1(p, n, com, 0.05) for p, n in sets]
        i = iter(range(10**9))
        ms = _median_ms(lambda sets=sets, i=i: quality.epsilon_l1(*sets[next(i) % len(sets)], com, 0.05), 80)
        print(
            f"  {n_contacts:2d} contacts                     {ms:8.2f}   "
            f"{np.mean(values):6.3f}   {np.mean(np.array(values) > 0):5.0%}"
        )
    sets = _sets(rng, 6, 40, one_sided=True)
    values = [quality.epsilon_l1(p, n, com, 0.05) for p, n in sets]
    i = iter(range(10**9))
    ms = _median_ms(lambda: quality.epsilon_l1(*sets[next(i) % len(sets)], com, 0.05), 80)
    print(
        f"   6 contacts, one-sided (rejected) {ms:7.2f}   {np.mean(values):6.3f}   {np.mean(np.array(values) > 0):5.0%}"
    )
    grasp = _sets(rng, 6, 1)[0]
    w = quality.contact_wrenches(*grasp, com, 0.05)
    print(
        "  wrench construction, 6 contacts  "
        f"{_median_ms(lambda: quality.contact_wrenches(*grasp, com, 0.05), 200):7.3f}"
    )
    print(f"  6-D hull alone, 6 contacts       {_median_ms(lambda: quality.epsilon_from_wrenches(w), 40):7.2f}")

    print("\nobject build (first load, no memo)   s     points  rims   r (mm)  rim scoring s")
    build = objects.build_catalogue_object
    for name in objects.CATALOGUE:
        t = time.perf_counter()
        obj = build(name, None, None, None)
        built = time.perf_counter() - t
        t = time.perf_counter()
        rims.detect_rims(obj.points, obj.rim_radius, obj.rim_zeta)
        scored = time.perf_counter() - t
        print(
            f"  {name:18s}               {built:5.2f}  {len(obj.points):6d} "
            f"{len(obj.rim_points):5d}  {1e3 * obj.rim_radius:6.1f}  {scored:6.3f}"
        )


if __name__ == "__main__":
    main()
