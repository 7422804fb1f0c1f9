"""Argument checks the commands share: refused before anything is allocated or written.

- Numbers: a seed is an integer in [0, 2**63) (numpy's SeedSequence takes any non-negative integer,
  but stats store seeds as Int64); the iteration count has an upper bound and the chain history it
  needs must fit in this machine's memory; every positive parameter is finite with a finite square
  (the proposal uses γ², ν², σ²).
- Options that do not apply to the run are refused (``--object`` with an analytic target) or named
  in one warning line (Kameleon options with ``--sampler rw``, grasp options with an analytic target).
- Outputs: ``-o DIR/`` (a trailing slash) means a folder, also when it does not exist yet; missing
  output folders are created by every command, right before the output is written; no output is
  ever one of the command's inputs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from kamlog.errors import KamlogError

SEED_LIMIT = 2**63
"""Seeds are integers in [0, SEED_LIMIT)."""
MAX_ITERATIONS = 10**8
"""More iterations than any experiment needs (the paper runs 5000); the bound keeps typos out."""
_STATE_BYTES = 7 * 8 * 2  # a 7-d float64 history row, times 2 for the growable buffer's doubling


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def config_problems(config: Any) -> list[str]:
    """What is out of range in a :class:`kamlog.config.RunConfig` (an empty list when nothing is)."""
    problems = []
    seed = config.rng_seed
    if seed is not None and not (isinstance(seed, int) and 0 <= seed < SEED_LIMIT):
        problems.append(f"rng_seed must be an integer in [0, 2**63) (got {seed})")
    if isinstance(config.iterations, int) and config.iterations > MAX_ITERATIONS:
        problems.append(f"iterations must be at most {MAX_ITERATIONS:.0e} (got {config.iterations})")
    elif isinstance(config.iterations, int) and config.iterations > 0:
        need, have = (config.iterations + max(config.initial_history_size, 0)) * _STATE_BYTES, _memory_bytes()
        if have is not None and need > have // 2:
            problems.append(
                f"iterations {config.iterations}: the chain history alone needs {need / 2**30:.1f} GiB, "
                f"more than half of this machine's {have / 2**30:.1f} GiB"
            )
    for name in ("gamma", "nu", "t0", "tn", "rw_position_variance", "rw_kappa", "kernel_width"):
        value = getattr(config, name)
        if (
            isinstance(value, (int, float))
            and value > 0
            and math.isfinite(value)
            and not math.isfinite(float(value) * float(value))
        ):
            problems.append(f"{name} must be a number whose square is finite (got {value})")
    history = config.initial_history_size
    if (
        isinstance(config.n_subsample, int)
        and isinstance(history, int)
        and isinstance(config.iterations, int)
        and config.n_subsample > history + config.iterations > 0
    ):
        problems.append(
            f"n_subsample ({config.n_subsample}) is larger than the chain history can ever be "
            f"({history} initial states + {config.iterations} iterations)"
        )
    if isinstance(history, int) and history > MAX_ITERATIONS:
        problems.append(f"initial_history_size must be at most {MAX_ITERATIONS:.0e} (got {history})")
    return problems


_KAMELEON_ONLY = ("gamma", "nu", "n_subsample", "kernel_width", "adapt_nu")
_GRASP_ONLY = (
    "hold_test",
    "preshape",
    "hold_profile",
    "feasible_outcomes",
    "rim_angle",
    "contact_model",
    "grasp_contacts",
    "approach",
    "approach_max_travel",
    "approach_step",
    "approach_standoff",
    "mu",
    "mass_scale",
)


def run_option_problems(given: Mapping[str, Any], config: Any) -> tuple[list[str], list[str]]:
    """Options given for a run that do not apply to it: ``(refusals, warnings)``, one line each.

    Args:
        given: the options the user set (CLI or TOML keys), ``{key: value}``.
        config: the resolved :class:`kamlog.config.RunConfig`.
    """
    refusals, warnings = [], []
    flag = lambda key: "--" + key.replace("_", "-")  # noqa: E731
    if config.target != "grasp" and "object" in given:
        refusals.append(
            f"--object {given['object']}: applies to --target grasp only (this run's target is {config.target})"
        )
    if config.target != "grasp":
        ignored = [flag(k) for k in _GRASP_ONLY if k in given]
        if ignored:
            warnings.append(f"{', '.join(ignored)}: grasp options, ignored with --target {config.target}")
    if config.sampler == "rw":
        ignored = [flag(k) for k in _KAMELEON_ONLY if k in given]
        if ignored:
            warnings.append(f"{', '.join(ignored)}: Kameleon options, ignored with --sampler rw")
        if given.get("burn_in"):
            warnings.append(
                f"--burn-in {given['burn_in']}: RW does not adapt; the burn-in only splits its counts into phases"
            )
    return refusals, warnings


def output_path(out: str | os.PathLike | None, default_name: str | None) -> Path | None:
    """The output file that ``-o out`` names: ``out/default_name`` for a folder (existing, or a trailing slash).

    Raises:
        KamlogError: ``out`` names a folder and the command has no default file name.
    """
    if out is None:
        return None
    text = os.fspath(out)
    path = Path(text)
    if path.is_dir() or text.endswith(("/", os.sep)):
        if default_name is None:
            raise KamlogError(f"{text}: is a folder; give a file name")
        return path / default_name
    return path


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name one file (also through links; False when either is missing)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(out: Path | None, inputs: Iterable[str | os.PathLike], what: str = "input") -> None:
    """Refuse an output that is one of the command's inputs.

    Raises:
        KamlogError: naming the file.
    """
    if out is None:
        return
    for given in inputs:
        if same_file(out, given):
            raise KamlogError(f"{out}: is the command's {what} {given}; choose another output")


def check_folder_output(out: str | os.PathLike | None) -> None:
    """Refuse an output folder (``reproduce -o``) that exists as something other than a folder.

    Raises:
        KamlogError: naming the path.
    """
    if out is None:
        return
    path = Path(out)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                raise KamlogError(f"{out}: {part} is a file, not a folder; -o names the output folder")
            return
