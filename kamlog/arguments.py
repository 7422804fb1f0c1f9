"""Argument checks the commands share: refused before anything is allocated or written.

- Values of run options are checked by :class:`kamlog.config.RunConfig` (types, allowed values, ranges).
- Options that do not apply to the run are refused (``--object`` with an analytic target) or named
  in one warning line (Kameleon options with ``--sampler rw``, grasp options with an analytic target).
- Outputs are checked by :mod:`kamlog.outputs` (one policy for every command).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from kamlog.config import OPTIONS, RunConfig
from kamlog.errors import KamlogError


def run_option_problems(given: Mapping[str, Any], config: RunConfig) -> tuple[list[str], list[str]]:
    """Options given for a run that do not apply to it: ``(refusals, warnings)``, one line each.

    Args:
        given: the options the user set (CLI or TOML keys), ``{key: value}``.
        config: the resolved :class:`kamlog.config.RunConfig`.
    """
    refusals, warnings = [], []
    if config.target != "grasp" and "object" in given:  # an object for a run without one: surely a mistake
        refusals.append(
            f"--object {given['object']}: applies to --target grasp only (this run's target is {config.target})"
        )
    if config.target != "grasp":
        ignored = [o.flag for o in OPTIONS if o.scope == "grasp" and o.name != "object" and o.name in given]
        if ignored:
            warnings.append(f"{', '.join(ignored)}: grasp options, ignored with --target {config.target}")
    if config.sampler == "rw":
        ignored = [o.flag for o in OPTIONS if o.scope == "kameleon" and o.name in given]
        if ignored:
            warnings.append(f"{', '.join(ignored)}: Kameleon options, ignored with --sampler rw")
        if given.get("burn_in"):
            warnings.append(
                f"--burn-in {given['burn_in']}: RW does not adapt; the burn-in only splits its counts into phases"
            )
    return refusals, warnings


def check_run_options(given: Mapping[str, Any], config: RunConfig, out: str | None, *, seed_file: bool) -> None:
    """``kamlog run``'s checks before anything loads: options that do not apply (refused, or one warning line
    each), a missing mesh file, a run recording given as ``--seed-file``, an output that is the prior.

    Raises:
        KamlogError: naming the option and the problem.
    """
    refusals, notes = run_option_problems(given, config)
    if refusals:
        raise KamlogError("; ".join(refusals))
    for note in notes:
        warnings.warn(note, stacklevel=3)
    mesh = Path(config.object)
    if config.target == "grasp" and mesh.suffix.lower() in (".stl", ".obj", ".ply") and not mesh.is_file():
        # before the simulator and the mesh libraries load: a mistyped path answers at once
        raise KamlogError(f"object mesh {config.object}: no such file")
    if given.get("prior") not in (None, "random"):
        if seed_file:
            from kamlog.seeds import require_seed_file

            require_seed_file(given["prior"], config)
        if out is not None:
            from kamlog.outputs import check_not_input

            check_not_input(out, [given["prior"]], "initial history")


def parse_ray_resources(text: str | None) -> dict[str, float] | None:
    """``--ray-resources``: JSON mapping custom Ray resource names to positive amounts (None: not given)."""
    import json

    if text is None:
        return None
    try:
        resources = json.loads(text)
    except json.JSONDecodeError as exc:
        raise KamlogError(f"--ray-resources {text}: not JSON ({exc.msg})") from None
    if not isinstance(resources, dict) or not all(isinstance(v, (int, float)) and v > 0 for v in resources.values()):
        raise KamlogError(
            f"--ray-resources {text}: must map resource names to positive amounts, e.g. '{{\"kamlog\": 1}}'"
        )
    return resources
