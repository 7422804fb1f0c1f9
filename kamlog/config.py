"""Run configuration with the paper's Table I defaults: the table of run options.

One frozen dataclass holds everything a run needs; it is written whole to ``/run/config`` so that a
recording alone explains its run. Every field is declared with :func:`kamlog.options.option` (help,
consumer, allowed values or range), and :data:`OPTIONS` reads the declarations back: ``kamlog run``'s
options, the ``--config`` TOML keys, the checks below, ``ChainSettings`` and the grasp evaluator's
arguments all follow from it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kamlog.errors import KamlogError
from kamlog.options import NON_NEGATIVE, POSITIVE, Consumer, Option, Range, option, table

SEED_LIMIT = 2**63
"""Seeds are integers in [0, SEED_LIMIT): numpy's SeedSequence takes any, but stats store seeds as Int64."""
MAX_ITERATIONS = 10**8
"""More iterations than any experiment needs (the paper runs 5000); the bound keeps typos out."""
_STATE_BYTES = 7 * 8 * 2  # a 7-d float64 history row, times 2 for the growable buffer's doubling


@dataclass(frozen=True)
class RunConfig:
    """A fully resolved run configuration: one field per run option (each one's ``help`` says what it is).

    A few notes the help texts leave out:

    - ``adapt_nu`` is on by default; off is the paper's literal fixed ν. With Table I's fixed ν and the
      median-heuristic kernel width the proposal's steps are metres long (ν² M H Mᵀ ≈ (4ν²n/σ⁴)·Σ̂_z,
      about 900 Σ̂_z on the plate): every proposal leaves the reach box and the chain accepts nothing
      (measured: 0 of 5000 on plate, pan and pitcher, seeds 0 and 1). The Kameleon reference
      implementation learns ν² for the same reason.
    - ``hold_profile``: both hold tests are recorded whichever one decides feasibility.
    - ``start="auto"`` is ``last`` for a subsample seed (the paper's [0, z] rows), ``random`` otherwise.
    - ``rng_seed=None`` draws fresh entropy; the seed used is recorded either way.
    """

    target: str = option(
        "grasp",
        help="grasp (MuJoCo SDH), or an analytic gaussian / banana target.",
        consumer="run",
        choices=("grasp", "gaussian", "banana"),
        method=False,
    )
    object: str = option(
        "plate",
        help="Catalogue name (plate, pan, pitcher, ...) or a mesh path (.stl/.obj/.ply).",
        consumer="run",
        scope="grasp",
        method=False,
    )
    sampler: str = option(
        "kameleon",
        help="kameleon (MCMC Kameleon) or rw (random-walk MH).",
        consumer="chain",
        choices=("kameleon", "rw"),
        setting="method",
    )
    iterations: int = option(5000, help="N, the number of MH iterations [5000].", consumer="chain", range=POSITIVE)
    burn_in: int = option(
        1000, help="Kameleon burn-in (z adapts, then freezes) [1000].", consumer="chain", range=NON_NEGATIVE
    )
    prior: str = option(
        "random",
        help="random, an earlier RUN.mcap (its chain is the initial history), or a seed file.",
        consumer="run",
        method=False,
    )
    rng_seed: int | None = option(
        None,
        help="Seed of the run's random numbers (default: fresh, recorded).",
        consumer="run",
        range=Range(0, SEED_LIMIT, text="[0, 2**63)"),
        method=False,
    )
    annealing: str = option(
        "tempered",
        help="tempered (temper the target) or paper (Eq. 3, whole ratio^T).",
        consumer="chain",
        choices=("tempered", "paper"),
    )
    t0: float = option(1.0, help="Initial temperature T0 [1.0].", consumer="chain", range=POSITIVE)
    tn: float = option(0.05, help="Final temperature TN [0.05].", consumer="chain", range=POSITIVE)
    gamma: float = option(
        1e-4, help="Kameleon gamma (covariance gamma^2 I) [1e-4].", consumer="chain", range=POSITIVE, scope="kameleon"
    )
    nu: float = option(
        2.38 / math.sqrt(6),
        help="Kameleon nu (covariance nu^2 M H M^T) [2.38/sqrt(6)].",
        consumer="chain",
        range=POSITIVE,
        scope="kameleon",
    )
    n_subsample: int = option(
        200, help="Size n of the subsample z [200].", consumer="chain", range=POSITIVE, scope="kameleon"
    )
    kernel_width: float | None = option(
        None,
        help="Gaussian kernel width sigma [median heuristic].",
        consumer="chain",
        range=POSITIVE,
        scope="kameleon",
    )
    median_states: str = option(
        "distinct",
        help="The median heuristic's states: each distinct state of the initial history once (a chain's "
        "history repeats its state at every rejection), or all rows [distinct].",
        consumer="chain",
        choices=("distinct", "all"),
        scope="kameleon",
    )
    adapt_nu: bool = option(
        True,
        help="Learn nu^2 towards acceptance 0.234 during burn-in [on]; --no-adapt-nu is the paper's literal fixed nu.",
        consumer="chain",
        scope="kameleon",
    )
    rw_position_variance: float = option(
        0.01, help="RW position proposal variance v (Sigma = v I3).", consumer="chain", range=POSITIVE, cli=False
    )
    rw_kappa: float = option(
        5.0, help="RW von Mises-Fisher concentration kappa on S^3.", consumer="chain", range=POSITIVE, cli=False
    )
    initial_history_size: int = option(
        5000,
        help="Size of the random initial history (Kameleon's np rows).",
        consumer="run",
        range=POSITIVE,
        cli=False,
    )
    hold_test: bool = option(
        True, help="Simulate gravity and a disturbance for feasible grasps.", consumer="evaluator", scope="grasp"
    )
    hold_profile: str = option(
        "lift",
        help="lift (RobWork's 10 cm lift, the paper's simulator) or strict (gravity and six pushes) [lift].",
        consumer="evaluator",
        choices=("lift", "strict"),
        scope="grasp",
    )
    feasible_outcomes: str = option(
        "success+slipped",
        help="Lift outcomes that are feasible: success+slipped or success [success+slipped].",
        consumer="evaluator",
        choices=("success+slipped", "success"),
        scope="grasp",
    )
    rim_angle: str = option(
        "to_rim",
        help="theta of mu' against p - r (from_rim) or r - p (to_rim) [to_rim].",
        consumer="evaluator",
        choices=("from_rim", "to_rim"),
        scope="grasp",
    )
    contact_model: str = option(
        "point",
        help="Contacts in epsilon: point or soft (torsional friction) [point].",
        consumer="evaluator",
        choices=("point", "soft"),
        scope="grasp",
    )
    grasp_contacts: str = option(
        "any",
        help="Links that may touch a feasible grasp: fingertip (precision grasps only) or any (RobWork) [any].",
        consumer="evaluator",
        choices=("fingertip", "any"),
        scope="grasp",
    )
    approach: str = option(
        "forward",
        help="Where a proposal is executed: none (at g), forward (to just short of the first contact along "
        "the approach axis) or contact (forward, and out of a collision backwards) [forward].",
        consumer="run",
        choices=("none", "forward", "contact"),
        scope="grasp",
    )
    approach_max_travel: float = option(
        0.3, help="The approach's longest move (m) [0.3].", consumer="run", range=POSITIVE, scope="grasp"
    )
    approach_step: float = option(
        0.005, help="The approach's search step (m) [0.005].", consumer="run", range=POSITIVE, scope="grasp"
    )
    approach_standoff: float = option(
        0.002,
        help="Distance (m) the approach stops short of the contact [0.002].",
        consumer="run",
        range=NON_NEGATIVE,
        scope="grasp",
    )
    np_history: str = option(
        "uniform",
        help="Random initial history: uniform (poses in the reach box) or walk (a random-walk chain) [uniform].",
        consumer="run",
        choices=("uniform", "walk"),
    )
    local_moves: float = option(
        0.0,
        help="Probability of a local move from a feasible state (beyond the paper) [0].",
        consumer="chain",
        range=Range(0, 1),
    )
    mu: float = option(
        1.0, help="Hand-object friction coefficient [1.0].", consumer="evaluator", range=POSITIVE, scope="grasp"
    )
    mass_scale: float = option(
        1.0, help="Factor on the object's mass [1.0].", consumer="run", range=POSITIVE, scope="grasp"
    )
    preshape: str = option(
        "centric",
        help="Hand preshape: centric, parallel or cylindrical.",
        consumer="evaluator",
        choices=("centric", "parallel", "cylindrical"),
        scope="grasp",
    )
    start: str = option(
        "auto",
        help="auto, random (a random history element) or last.",
        consumer="run",
        choices=("auto", "random", "last"),
    )

    def __post_init__(self) -> None:
        failing = {o.name: p for o in OPTIONS if (p := o.value_problem(getattr(self, o.name)))}
        problems, bad = list(failing.values()), set(failing)
        if not bad & {"iterations", "burn_in"} and self.burn_in >= self.iterations:
            problems.append(f"burn_in ({self.burn_in}) must be smaller than iterations ({self.iterations})")
        if not bad & {"t0", "tn"} and self.tn > self.t0:
            problems.append(
                f"tn ({self.tn}) must not exceed t0 ({self.t0}): annealing lowers the temperature from t0 to tn"
            )
        for o in OPTIONS:  # the proposal uses γ², ν², σ², and so on: a positive number's square must be finite
            value = getattr(self, o.name)
            if (
                o.kind is float
                and o.name not in bad
                and value is not None
                and not math.isfinite(float(value) * float(value))
            ):
                problems.append(f"{o.name} must be a number whose square is finite (got {value})")
        problems.extend(_size_problems(self))
        if problems:
            raise KamlogError("config: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def arguments(self, consumer: Consumer) -> dict[str, Any]:
        """The options one consumer takes, under the names it takes them (e.g. ``ChainSettings``'s)."""
        return {o.setting or o.name: getattr(self, o.name) for o in OPTIONS if o.consumer == consumer}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], *, source: str = "config") -> RunConfig:
        """Build from a mapping (TOML file, CLI options, a recording's /run/config), rejecting unknown keys."""
        known = {o.name: o for o in OPTIONS}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise KamlogError(f"{source}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        wrong = [problem for key, value in values.items() if (problem := known[key].type_problem(value))]
        if wrong:
            raise KamlogError(f"{source}: " + "; ".join(wrong))
        return cls(**values)

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


OPTIONS: tuple[Option, ...] = table(RunConfig)
"""The run options, in ``RunConfig``'s field order."""


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _size_problems(config: RunConfig) -> list[str]:
    """Sizes beyond one option's range: the iteration bound and the memory the history needs, z against it."""
    problems = []
    iterations, history = config.iterations, config.initial_history_size
    if iterations > MAX_ITERATIONS:
        problems.append(f"iterations must be at most {MAX_ITERATIONS:.0e} (got {iterations})")
    elif iterations > 0:
        need, have = (iterations + max(history, 0)) * _STATE_BYTES, _memory_bytes()
        if have is not None and need > have // 2:
            problems.append(
                f"iterations {iterations}: the chain history alone needs {need / 2**30:.1f} GiB, "
                f"more than half of this machine's {have / 2**30:.1f} GiB"
            )
    if config.n_subsample > history + iterations > 0:
        problems.append(
            f"n_subsample ({config.n_subsample}) is larger than the chain history can ever be "
            f"({history} initial states + {iterations} iterations)"
        )
    if history > MAX_ITERATIONS:
        problems.append(f"initial_history_size must be at most {MAX_ITERATIONS:.0e} (got {history})")
    return problems


def read_toml(path: Path) -> dict[str, Any]:
    """The keys of a ``--config`` TOML file (``burn-in`` and ``burn_in`` alike), not yet checked.

    Raises:
        KamlogError: the file is missing or not TOML.
    """
    import tomllib  # only a run given --config reads TOML: not imported by every command's start-up

    try:
        with open(path, "rb") as f:
            values = tomllib.load(f)
    except FileNotFoundError:
        raise KamlogError(f"--config {path}: no such file") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise KamlogError(f"--config {path}: not a readable TOML file ({' '.join(str(exc).split())[:200]})") from None
    return {key.replace("-", "_"): value for key, value in values.items()}


def resolve(given: Mapping[str, Any], config_file: Path | None = None) -> tuple[RunConfig, dict[str, Any]]:
    """The configuration of ``kamlog run``: a ``--config`` file's keys, overridden by the options given.

    Args:
        given: the options set on the command line (None values left out).
        config_file: the ``--config`` TOML file, if any.

    Returns:
        ``(config, set_by_user)``: the checked configuration and every key the user set (file or option).

    Raises:
        KamlogError: an unknown key, a value of the wrong type or out of range, naming it.
    """
    values = read_toml(config_file) if config_file is not None else {}
    values.update(given)
    set_by_user = dict(values)
    if values.get("sampler") == "rw" and "burn_in" not in values:
        values["burn_in"] = 0  # RW does not adapt; its whole chain is the "sampling" phase
    return RunConfig.from_dict(values, source=str(config_file) if config_file else "options"), set_by_user
