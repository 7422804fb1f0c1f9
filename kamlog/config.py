"""Run configuration with the paper's Table I defaults (see DESIGN.md, "The method").

One frozen dataclass holds everything a run needs; it is written whole to ``/run/config`` so that a
recording alone explains its run. CLI options and ``--config`` TOML files use the same keys.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

from kamlog.arguments import config_problems
from kamlog.errors import KamlogError

SamplerName = Literal["kameleon", "rw"]
AnnealingRule = Literal["tempered", "paper"]


@dataclass(frozen=True)
class RunConfig:
    """A fully resolved run configuration.

    Attributes:
        target: ``"grasp"`` (MuJoCo SDH) or an analytic target ``"gaussian"`` / ``"banana"``.
        object: catalogue name or mesh path (grasp target only).
        sampler: ``"kameleon"`` (MCMC Kameleon) or ``"rw"`` (random-walk MH).
        iterations: N, the number of MH iterations.
        burn_in: iterations during which Kameleon adapts z (and optionally ν²); 0 freezes from the start.
        prior: ``"random"`` (a random initial history) or the path of a recording or seed file.
        rng_seed: the run's seed; None draws fresh entropy (recorded either way).
        annealing: ``"tempered"`` (temper the target only) or ``"paper"`` (Eq. 3, whole ratio^T).
        t0, tn: initial and final temperature of the schedule.
        gamma: γ of the Kameleon proposal (the covariance carries γ²I).
        nu: ν of the Kameleon proposal (covariance ν² M H Mᵀ).
        n_subsample: n, the size of the subsample z.
        kernel_width: σ of the Gaussian kernel; None = median heuristic on the initial history.
        adapt_nu: learn ν² towards acceptance 0.234 during burn-in, starting from ν (on by default;
            ``False`` is the paper's literal fixed ν). With Table I's fixed ν and the median-heuristic
            kernel width the proposal's steps are metres long (ν² M H Mᵀ ≈ (4ν²n/σ⁴)·Σ̂_z, about
            900 Σ̂_z on the plate): every proposal leaves the reach box and the chain accepts nothing
            (measured: 0 of 5000 on plate, pan and pitcher, seeds 0 and 1). The reference
            implementation learns ν² for the same reason (reference/kameleon.md §1, §3).
        rw_position_variance: RW position proposal variance (Σ = v·I₃).
        rw_kappa: RW von Mises–Fisher concentration on S³.
        initial_history_size: size of the random initial history (Kameleon "np" rows).
        hold_test: run the hold stage for otherwise feasible grasps.
        hold_profile: which hold test decides feasibility: ``"lift"`` (RobWork's GraspTaskSimulator,
            the paper's simulator: lift 10 cm, outcome success / slipped / dropped) or ``"strict"``
            (gravity and six pushes of half the weight, < 2 cm and < 15°). Both are recorded.
        feasible_outcomes: the lift outcomes that are feasible: ``"success+slipped"`` (RobWork's
            documentation counts ObjectSlipped as a success) or ``"success"``.
        rim_angle: θ of μ' between the approach direction and p − r (``"from_rim"``) or r − p
            (``"to_rim"``): the two readings of the paper's Fig. 2.
        contact_model: ε with ``"point"`` contacts or ``"soft"`` fingers (torsional friction).
        grasp_contacts: ``"fingertip"`` (only distal links may touch: precision grasps) or ``"any"``
            (any link, at least two fingers touching, as RobWork's simulator judges a grasp).
        approach: where a proposal is executed (:mod:`kamlog.sim.approach`): ``"none"`` (at g),
            ``"forward"`` (moved along the approach axis to just short of the first contact) or
            ``"contact"`` (forward, and a preshape colliding at g first retreats out of collision).
        approach_max_travel: the approach's longest move (m), forward or back.
        approach_step: the approach's search increment (m).
        approach_standoff: distance (m) the approach stops short of the first contact.
        np_history: the random initial history of np rows: ``"uniform"`` (positions uniform in the reach
            box, uniform quaternions) or ``"walk"`` (a random-walk chain with the RW sampler's steps,
            every step accepted, from a uniform start).
        local_moves: probability of a local move from a feasible state (kamlog's method beyond the
            paper, see :mod:`kamlog.sampler.chain`); 0 is the paper's sampler.
        mu: friction coefficient of hand–object contacts (simulation and ε).
        mass_scale: factor on the catalogue object's mass and inertia.
        preshape: ``"centric"``, ``"parallel"`` or ``"cylindrical"``.
        start: where the chain starts: ``"random"`` (a random element of the initial history), ``"last"``
            (its last element) or ``"auto"`` (last for a subsample seed — the paper's [0, z] rows —
            random otherwise).
    """

    target: str = "grasp"
    object: str = "plate"
    sampler: SamplerName = "kameleon"
    iterations: int = 5000
    burn_in: int = 1000
    prior: str = "random"
    rng_seed: int | None = None
    annealing: AnnealingRule = "tempered"
    t0: float = 1.0
    tn: float = 0.05
    gamma: float = 1e-4
    nu: float = 2.38 / math.sqrt(6)
    n_subsample: int = 200
    kernel_width: float | None = None
    adapt_nu: bool = True
    rw_position_variance: float = 0.01
    rw_kappa: float = 5.0
    initial_history_size: int = 5000
    hold_test: bool = True
    hold_profile: str = "lift"
    feasible_outcomes: str = "success+slipped"
    rim_angle: str = "to_rim"
    contact_model: str = "point"
    grasp_contacts: str = "any"
    approach: str = "forward"
    approach_max_travel: float = 0.3
    approach_step: float = 0.005
    approach_standoff: float = 0.002
    np_history: str = "uniform"
    local_moves: float = 0.0
    mu: float = 1.0
    mass_scale: float = 1.0
    preshape: str = "centric"
    start: str = "auto"

    def __post_init__(self) -> None:
        problems = []
        if self.iterations <= 0:
            problems.append(f"iterations must be positive (got {self.iterations})")
        if self.burn_in < 0:
            problems.append(f"burn_in must be ≥ 0 (got {self.burn_in})")
        elif self.iterations > 0 and self.burn_in >= self.iterations:
            problems.append(f"burn_in ({self.burn_in}) must be smaller than iterations ({self.iterations})")
        for name in (
            "gamma",
            "nu",
            "t0",
            "tn",
            "rw_position_variance",
            "rw_kappa",
            "mu",
            "mass_scale",
            "approach_max_travel",
            "approach_step",
        ):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                problems.append(f"{name} must be a positive number (got {value})")
        if self.t0 > 0 and self.tn > self.t0:
            problems.append(
                f"tn ({self.tn}) must not exceed t0 ({self.t0}): annealing lowers the temperature from t0 to tn"
            )
        if not (self.approach_standoff >= 0 and math.isfinite(self.approach_standoff)):
            problems.append(f"approach_standoff must be a number ≥ 0 (got {self.approach_standoff})")
        if not 0.0 <= self.local_moves < 1.0:
            problems.append(f"local_moves must be a probability in [0, 1) (got {self.local_moves})")
        if self.n_subsample <= 0:
            problems.append(f"n_subsample must be positive (got {self.n_subsample})")
        if self.initial_history_size <= 0:
            problems.append(f"initial_history_size must be positive (got {self.initial_history_size})")
        if self.kernel_width is not None and not self.kernel_width > 0:
            problems.append(f"kernel_width must be positive (got {self.kernel_width})")
        if self.sampler not in ("kameleon", "rw"):
            problems.append(f"sampler must be 'kameleon' or 'rw' (got {self.sampler!r})")
        if self.annealing not in ("tempered", "paper"):
            problems.append(f"annealing must be 'tempered' or 'paper' (got {self.annealing!r})")
        if self.target not in ("grasp", "gaussian", "banana"):
            problems.append(f"target must be 'grasp', 'gaussian' or 'banana' (got {self.target!r})")
        if self.preshape not in ("centric", "parallel", "cylindrical"):
            problems.append(f"preshape must be centric, parallel or cylindrical (got {self.preshape!r})")
        for name, known in (
            ("hold_profile", ("lift", "strict")),
            ("feasible_outcomes", ("success+slipped", "success")),
            ("rim_angle", ("from_rim", "to_rim")),
            ("contact_model", ("point", "soft")),
            ("grasp_contacts", ("fingertip", "any")),
            ("np_history", ("uniform", "walk")),
            ("approach", ("none", "forward", "contact")),
        ):
            if getattr(self, name) not in known:
                problems.append(f"{name} must be {' or '.join(known)} (got {getattr(self, name)!r})")
        if self.start not in ("auto", "random", "last"):
            problems.append(f"start must be auto, random or last (got {self.start!r})")
        problems.extend(config_problems(self))  # ranges: seeds, iteration bound and memory, finite squares
        if problems:
            raise KamlogError("config: " + "; ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any], *, source: str = "config") -> RunConfig:
        """Build from a mapping (TOML file, CLI options, a recording's /run/config), rejecting unknown keys."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise KamlogError(f"{source}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        wrong = [problem for key, value in values.items() if (problem := _type_problem(key, value))]
        if wrong:
            raise KamlogError(f"{source}: " + "; ".join(wrong))
        return cls(**values)

    def replace(self, **changes: Any) -> RunConfig:
        return dataclasses.replace(self, **changes)


# The type each key takes (TOML and JSON give ints for whole floats, which are fine as floats).
_OPTIONAL_TYPES = {"rng_seed": int, "kernel_width": float}
_TYPE_NAMES = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}


def _type_problem(key: str, value: Any) -> str | None:
    field = next(f for f in dataclasses.fields(RunConfig) if f.name == key)
    want = _OPTIONAL_TYPES.get(key) or type(field.default)
    if value is None and key in _OPTIONAL_TYPES:
        return None
    if isinstance(value, bool) != (want is bool):  # bool is an int in Python; not here
        ok = False
    elif want is float:
        ok = isinstance(value, (int, float))
    else:
        ok = isinstance(value, want)
    return None if ok else f"{key} must be {_TYPE_NAMES[want]} (got {value!r})"
