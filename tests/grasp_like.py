"""Hand-made grasp recordings for the analysis tests and benches, written through ``recording.Writer``.

They carry every channel a ``--target grasp`` run writes, with payloads of the real shapes (validated
against the schemas in the tests): a revolved object model with rim points, proposals with
normalised poses, evaluations with feasibility, reasons, ε, μ', joint angles, contacts with normals and
forces for simulated evaluations, MH decisions, temperatures, subsample indices during burn-in and
the final z. The numbers are random (a seeded ``np.random.Generator``), not physics: the analysis
under test must only count and map what the messages say.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from kamlog.recording import Writer

FINGERS = ("thumb", "finger_1", "finger_2")
INFEASIBLE = ("collision", "no_contact", "non_fingertip_contact", "too_few_fingers", "low_quality", "dropped")


def _topics():
    from kamlog.recording import load_schemas

    return [t for t in load_schemas() if t != "/seed/history"]


def object_model(name: str = "plate", radius: float = 0.13, height: float = 0.027) -> dict:
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=24)
    mesh.apply_translation([0, 0, height / 2])
    angles = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    rims = np.stack([radius * np.cos(angles), radius * np.sin(angles), np.full_like(angles, height)], axis=1)
    return {
        "name": name,
        "vertices": np.asarray(mesh.vertices, float),
        "faces": np.asarray(mesh.faces, np.int64),
        "pieces": [{"n_vertices": 8, "centroid": [0.0, 0.0, height / 2]}],
        "rim_points": rims,
        "rim_zeta": 1e-4,
        "rim_radius": 0.01,
        "com": [0.0, 0.0, height / 2],
        "max_radius": radius,
        "mass": 0.3,
        "reach_box": {
            "low": [-radius - 0.25, -radius - 0.25, -0.25],
            "high": [radius + 0.25, radius + 0.25, height + 0.25],
        },
    }


def write_grasp_like(
    path: str | Path,
    *,
    iterations: int = 400,
    burn_in: int = 100,
    object_name: str = "plate",
    sampler: str = "kameleon",
    seed: int = 0,
    feasible_rate: float = 0.2,
    prior: dict | None = None,
    history: int = 50,
    n_subsample: int = 20,
    flush_interval: float = 1.0,
    options: dict | None = None,
) -> Path:
    """Write one grasp-like run recording and return its path (see the module docstring); ``options``
    overrides or adds keys of its ``/run/config``."""
    rng = np.random.default_rng(seed)
    path = Path(path)
    config = {
        "target": "grasp",
        "object": object_name,
        "sampler": sampler,
        "iterations": iterations,
        "burn_in": burn_in,
        "prior": "random" if prior is None else prior.get("path", "x.mcap"),
        "rng_seed": seed,
        "annealing": "tempered",
        "t0": 1.0,
        "tn": 0.05,
        "gamma": 1e-4,
        "nu": 2.38 / math.sqrt(6),
        "n_subsample": n_subsample,
        "kernel_width": None,
        "median_states": "distinct",
        "adapt_nu": False,
        "rw_position_variance": 0.01,
        "rw_kappa": 5.0,
        "initial_history_size": history,
        "hold_test": True,
        "preshape": "centric",
        "start": "auto",
        **(options or {}),
    }
    states = np.concatenate([rng.uniform(-0.3, 0.3, (history, 3)), rng.normal(size=(history, 4))], axis=1)
    start_index = int(rng.integers(history))
    current = states[start_index].copy()
    log_pi = math.log(0.01)
    chain = list(states)
    kameleon = sampler == "kameleon"
    with Writer(
        path,
        topics=_topics(),
        metadata={"kamlog.config": {k: str(v) for k, v in config.items()}},
        flush_interval=flush_interval,
    ) as w:
        w.write(
            "/run/config",
            {
                "kamlog_version": "0.1.0",
                "config": config,
                "seed_entropy": str(seed),
                "object": {"name": object_name, "source": "catalogue", "mesh_sha256": "0" * 64},
                "prior": prior or {"kind": "random", "size": history},
                "started_at": "2026-01-01T00:00:00+00:00",
            },
        )
        w.write("/object/model", object_model(object_name))
        w.write(
            "/chain/initial",
            {
                "kind": "random" if prior is None else "chain",
                "source": "random",
                "states": states,
                "start_index": start_index,
                "start": current,
            },
        )
        feasible_count = feasible_sampling = accepted_count = 0
        best = 0.0
        for j in range(iterations):
            phase = "burn_in" if j < burn_in else "sampling"
            proposed = current + rng.normal(scale=0.02, size=7)
            quat = proposed[3:] / np.linalg.norm(proposed[3:])
            quat = -quat if quat[0] < 0 else quat
            pose = np.concatenate([proposed[:3], quat])
            w.write(
                "/sampler/proposal",
                {
                    "iteration": j,
                    "phase": phase,
                    "current": current,
                    "proposed": proposed,
                    "proposed_pose": pose,
                    "log_q_forward": float(rng.normal()),
                    "log_q_backward": float(rng.normal()),
                    "kernel_width": 0.4 if kameleon else None,
                    "nu2": 0.94 if kameleon else None,
                },
                sequence=j,
            )
            feasible = bool(rng.random() < feasible_rate)
            simulated = feasible or bool(rng.random() < 0.6)
            reason = "feasible" if feasible else (str(rng.choice(INFEASIBLE)) if simulated else "collision")
            epsilon = float(rng.uniform(0.01, 0.2)) if feasible else float(rng.uniform(0, 0.01)) if simulated else 0.0
            mu_prime = None if feasible else 0.01 / (1 + float(rng.uniform(0, 0.2)) * float(rng.uniform(0, 3)))
            diverged = not feasible and j % 97 == 13
            log_density = float("-inf") if diverged else math.log(epsilon if feasible else mu_prime)
            angles = rng.uniform(-0.8, 0.8, 8) if simulated else np.zeros(0)
            if simulated:
                angles[0] = angles[1] = math.pi / 3
            w.write(
                "/sim/evaluation",
                {
                    "iteration": j,
                    "feasible": feasible,
                    "reason": reason,
                    "epsilon": epsilon,
                    "mu_prime": mu_prime,
                    "rim_distance": None if feasible else float(rng.uniform(0, 0.2)),
                    "rim_angle": None if feasible else float(rng.uniform(0, math.pi)),
                    "log_density": log_density,
                    "joint_angles": angles,
                    "sim_steps": int(rng.integers(50, 300)) if simulated else 0,
                    "hold_displacement": float(rng.uniform(0, 0.01)) if feasible else None,
                    "hold_rotation": float(rng.uniform(0, 0.1)) if feasible else None,
                    "eval_seconds": float(rng.uniform(0.001, 0.01)),
                },
                sequence=j,
            )
            if simulated:
                n = int(rng.integers(2, 5)) if feasible else int(rng.integers(0, 4))
                normals = rng.normal(size=(n, 3))
                normals /= np.linalg.norm(normals, axis=1, keepdims=True)
                w.write(
                    "/sim/contacts",
                    {
                        "iteration": j,
                        "contacts": [
                            {
                                "finger": FINGERS[k % 3],
                                "link": "distal" if feasible else str(rng.choice(["proximal", "distal"])),
                                "position": pose[:3] + rng.normal(scale=0.02, size=3),
                                "normal": normals[k],
                                "normal_force": float(rng.uniform(0.1, 3)),
                                "friction_force": float(rng.uniform(0, 1)),
                                "depth": float(rng.uniform(0, 1e-3)),
                            }
                            for k in range(n)
                        ],
                    },
                    sequence=j,
                )
            temperature = max(0.05, 1.0 * 0.05 ** (j / iterations))
            log_alpha = min(0.0, (log_density - log_pi) / temperature) if log_density > -math.inf else float("-inf")
            u = float(rng.random())
            accepted = bool(math.log(u) < log_alpha) if u > 0 else True
            if accepted:
                current, log_pi = proposed, log_density
                accepted_count += 1
            chain.append(current)
            w.write(
                "/sampler/acceptance",
                {
                    "iteration": j,
                    "log_alpha": log_alpha,
                    "u": u,
                    "accepted": accepted,
                    "current": current,
                    "log_density": log_pi,
                },
                sequence=j,
            )
            w.write("/sampler/temperature", {"iteration": j, "temperature": temperature}, sequence=j)
            if kameleon and j < burn_in:
                w.write(
                    "/sampler/subsample",
                    {
                        "iteration": j,
                        "kind": "indices",
                        "indices": rng.choice(len(chain) - 1, min(n_subsample, len(chain) - 1), replace=False),
                        "states": None,
                        "kernel_width": 0.4,
                        "nu2": 0.94,
                    },
                    sequence=j,
                )
            if kameleon and j == burn_in:
                z = np.asarray(chain[:-1])[rng.choice(len(chain) - 1, min(n_subsample, len(chain) - 1), replace=False)]
                w.write(
                    "/sampler/subsample",
                    {"iteration": j, "kind": "final", "indices": None, "states": z, "kernel_width": 0.4, "nu2": 0.94},
                    sequence=j,
                )
            if feasible:
                feasible_count += 1
                feasible_sampling += j >= burn_in
                best = max(best, epsilon)
        w.write(
            "/run/summary",
            {
                "status": "completed",
                "iterations_completed": iterations,
                "feasible_proposals": feasible_count,
                "feasible_sampling": feasible_sampling,
                "accepted": accepted_count,
                "best_epsilon": best,
                "wall_seconds": 1.0,
                "error": None,
            },
        )
    return path


def cut(path: str | Path, out: str | Path, fraction: float) -> Path:
    """Copy the first ``fraction`` of a file's bytes (a crashed run's file)."""
    data = Path(path).read_bytes()
    out = Path(out)
    out.write_bytes(data[: int(len(data) * fraction)])
    return out
