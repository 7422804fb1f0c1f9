"""Option values of the wrong kind in a ``--config`` file, for every option, and every default pinned: the
declared one, the ``[…]`` of its help (``kamlog run --help``) and what docs/cli.md says of the default run."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import pytest
import typer.main
from typer.testing import CliRunner

from kamlog.analysis.grasps import DEFAULT_TOLERANCE
from kamlog.cli import app
from kamlog.config import OPTIONS, RunConfig, resolve
from kamlog.errors import KamlogError
from kamlog.options import Option

DOCS = Path(__file__).resolve().parent.parent / "docs"

WRONG_KIND: dict[type, list[tuple[str, Any]]] = {
    bool: [("1", 1), ("0", 0), ('"true"', "true"), ("1.0", 1.0)],
    int: [("true", True), ("false", False), ("1.5", 1.5), ('"5"', "5")],
    float: [("true", True), ("false", False), ('"0.5"', "0.5")],
    str: [("true", True), ("1", 1), ("0.5", 0.5)],
}
"""TOML values of another kind than each option kind's, with the value TOML reads them as."""

KIND_TEXT = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


@pytest.mark.parametrize("o", OPTIONS, ids=lambda o: o.name)
def test_a_config_value_of_another_kind_is_refused(o: Option, tmp_path):
    """``mu = true``, ``n_subsample = true``, ``hold_test = 1``, ``approach = 0.5`` and the like are
    refused in one line naming the file, the key and the value, for every option.

    Guards against a type check that takes a bool for an int (Python's ``True == 1``, so ``mu = true``
    would run with μ = 1.0) or an int for a bool, and against a key the check skips."""
    path = tmp_path / "run.toml"
    for text, value in WRONG_KIND[o.kind]:
        path.write_text(f"{o.name} = {text}\n")
        with pytest.raises(KamlogError) as refused:
            resolve({}, path)
        assert str(refused.value) == f"{path}: {o.name} must be {KIND_TEXT[o.kind]} (got {value!r})", text


def test_the_cli_refuses_mu_true_and_n_subsample_true_in_a_config_file(tmp_path):
    for key, kind in (("mu", "a number"), ("n_subsample", "an integer")):
        (tmp_path / "run.toml").write_text(f"{key} = true\n")
        result = CliRunner().invoke(app, ["run", "--config", str(tmp_path / "run.toml"), "-o", f"{tmp_path}/"])
        assert result.exit_code == 2
        assert result.stderr == f"kamlog: error: {tmp_path / 'run.toml'}: {key} must be {kind} (got True)\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.toml"]


DEFAULTS = {
    "target": "grasp",
    "object": "plate",
    "sampler": "kameleon",
    "iterations": 5000,
    "burn_in": 1000,
    "prior": "random",
    "rng_seed": None,
    "annealing": "tempered",
    "t0": 1.0,
    "tn": 0.05,
    "gamma": 1e-4,
    "nu": 2.38 / math.sqrt(6),
    "n_subsample": 200,
    "kernel_width": None,
    "median_states": "distinct",
    "adapt_nu": True,
    "rw_position_variance": 0.01,
    "rw_kappa": 5.0,
    "initial_history_size": 5000,
    "hold_test": True,
    "hold_profile": "lift",
    "feasible_outcomes": "success+slipped",
    "rim_angle": "to_rim",
    "contact_model": "point",
    "grasp_contacts": "any",
    "approach": "forward",
    "approach_max_travel": 0.3,
    "approach_step": 0.005,
    "approach_standoff": 0.002,
    "np_history": "uniform",
    "local_moves": 0.0,
    "mu": 1.0,
    "mass_scale": 1.0,
    "preshape": "centric",
    "start": "auto",
}
"""Every option's default, as a literal: a changed default must change this test too."""

DOCUMENTED = {
    "iterations": "5000",
    "burn_in": "1000",
    "t0": "1.0",
    "tn": "0.05",
    "gamma": "1e-4",
    "nu": "2.38/sqrt(6)",
    "n_subsample": "200",
    "kernel_width": "median heuristic",
    "median_states": "distinct",
    "adapt_nu": "on",
    "hold_profile": "lift",
    "feasible_outcomes": "success+slipped",
    "rim_angle": "to_rim",
    "contact_model": "point",
    "grasp_contacts": "any",
    "approach": "forward",
    "approach_max_travel": "0.3",
    "approach_step": "0.005",
    "approach_standoff": "0.002",
    "np_history": "uniform",
    "local_moves": "0",
    "mu": "1.0",
    "mass_scale": "1.0",
}
"""The ``[…]`` that each option's help ends with, where it has one."""


def _meaning(text: str, kind: type) -> Any:
    """The value a help's ``[…]`` text says."""
    if text == "median heuristic":
        return None
    if kind is bool:
        return {"on": True, "off": False}[text]
    if kind is str:
        return text
    if text == "2.38/sqrt(6)":
        return 2.38 / math.sqrt(6)
    return kind(float(text)) if kind is int and float(text).is_integer() else float(text)


def test_every_default_is_pinned_and_each_help_says_the_declared_one():
    """The declared defaults are the literals above, each help's ``[…]`` is the literal above, and it
    means the declared default.

    Guards against a default changed in the declaration and not in its help (``--tn`` saying [0.05]
    while running 0.1), a help whose bracket names another value, and a default changed silently."""
    assert {o.name: o.default for o in OPTIONS} == DEFAULTS
    shown = {}
    for o in OPTIONS:
        brackets = re.findall(r"\[([^\[\]]*)\]", o.help)
        assert len(brackets) <= 1, o.name
        if brackets:
            shown[o.name] = brackets[0]
            assert _meaning(brackets[0], o.kind) == o.default, o.name
    assert shown == DOCUMENTED
    command = typer.main.get_command(app).commands["run"]
    helps = {p.name: getattr(p, "help", None) for p in command.params}
    for name, text in DOCUMENTED.items():
        assert helps[name].endswith((f"[{text}].", f"[{text}]")) or f"[{text}];" in helps[name], name


def test_the_documented_default_run_is_the_declared_one():
    """docs/cli.md's default job (``plate``, burn-in 1000, 5000 iterations, its file name) and the grasp
    tolerance's CLI defaults (1 cm, 10°, as docs/exports.md says) are the declared defaults.

    Guards against the CLI declaring its own tolerance default apart from the library's, and docs that
    describe a default run other than the one that runs."""
    cli_md = " ".join(DOCS.joinpath("cli.md").read_text().split())
    d = DEFAULTS
    assert f"{d['sampler'].capitalize()} on the catalogue object `{d['object']}`" in cli_md
    assert f"(burn-in {d['burn_in']}, a random initial history, {d['iterations']} iterations" in cli_md
    assert f"`recordings/plate_kameleon_b{d['burn_in']}_np_n{d['iterations']}_seed<seed>.mcap`" in cli_md
    command = typer.main.get_command(app).commands["grasps"]
    params = {p.name: p.default for p in command.params}
    assert (params["position_tolerance"], params["angle_tolerance"]) == (0.01, 10.0)
    assert (DEFAULT_TOLERANCE.position, DEFAULT_TOLERANCE.angle) == (0.01, 10.0)
    assert "**The defaults, 1 cm and 10°.**" in DOCS.joinpath("exports.md").read_text()


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"gamma": 0}, "gamma must be a positive number (got 0)"),
        ({"gamma": math.inf}, "gamma must be a positive number (got inf)"),
        ({"gamma": 1e200}, "gamma must be a number whose square is finite (got 1e+200)"),
        ({"iterations": 0, "burn_in": 0}, "iterations must be positive (got 0)"),
        ({"iterations": 10**30}, f"iterations must be at most 1e+08 (got {10**30})"),
        ({"burn_in": -1}, "burn_in must be ≥ 0 (got -1)"),
        ({"local_moves": 1.5}, "local_moves must be a number in [0, 1) (got 1.5)"),
        ({"rng_seed": -1}, "rng_seed must be an integer in [0, 2**63) (got -1)"),
    ],
)
def test_each_kind_of_range_says_what_the_value_must_be(values, message):
    """The exact line for a value outside each kind of range: open, unbounded (an infinite float
    refused there, a huge int compared as an int), bounded with its interval written out, and a float
    whose square overflows.

    Guards against a range text lost (``must be None``), an unbounded range that takes inf or converts
    a huge int to a float (OverflowError), and the square check dropped."""
    with pytest.raises(KamlogError) as refused:
        RunConfig.from_dict(values)
    assert str(refused.value) == f"config: {message}"


def test_a_history_larger_than_half_the_memory_is_refused(monkeypatch):
    """With 1 GiB of memory, 10^7 iterations' history (1.0 GiB) is refused in one line with both figures.

    Guards against the memory figure lost (the check then never refuses) or misprinted."""
    pages = {"SC_PHYS_PAGES": 2**18, "SC_PAGE_SIZE": 2**12}
    monkeypatch.setattr("os.sysconf", pages.__getitem__)
    with pytest.raises(KamlogError) as refused:
        RunConfig(iterations=10**7)
    assert str(refused.value) == (
        "config: iterations 10000000: the chain history alone needs 1.0 GiB, more than half of this machine's 1.0 GiB"
    )
    assert RunConfig(iterations=10**6).iterations == 10**6  # 0.1 GiB fits


def test_the_options_that_are_not_method_options_and_replace():
    """What is sampled (target, object), the prior and the seed are not method options: every other
    option, set apart from its default, makes runs two configurations. ``replace`` is checked like a
    new config.

    Guards against an option's ``method`` flag flipped (the target named in every analytic run's label,
    or a method option grouped with its default) and ``replace`` losing its result or its checks."""
    assert [o.name for o in OPTIONS if not o.method] == ["target", "object", "prior", "rng_seed"]
    changed = RunConfig().replace(iterations=10, burn_in=2)
    assert (changed.iterations, changed.burn_in) == (10, 2)
    with pytest.raises(KamlogError, match="burn_in \\(20\\) must be smaller than iterations \\(10\\)"):
        changed.replace(burn_in=20)


def test_a_range_closed_at_its_upper_bound_holds_it():
    """``Range(0, 1, high_open=False)`` holds 1 and reads ``[0, 1]``; the default is open there.

    Guards against ``<`` for ``<=`` at a closed upper bound (no option has one yet: the table alone
    would not notice)."""
    from kamlog.options import Range

    closed, half_open = Range(0, 1, high_open=False), Range(0, 1)
    assert 1 in closed and 1.0001 not in closed and 1 not in half_open and 0.9999 in half_open
    assert (closed.describe(float), half_open.describe(int)) == ("a number in [0, 1]", "an integer in [0, 1)")


def test_a_rising_schedule_and_a_missing_config_file_are_refused(tmp_path):
    """``tn`` above ``t0`` and a ``--config`` file that does not exist are one line each.

    Guards against the schedule check dropped (the temperature would rise over the run) and a missing
    file falling through to an UnboundLocalError."""
    with pytest.raises(KamlogError) as refused:
        RunConfig(t0=0.5, tn=1.0)
    assert str(refused.value) == (
        "config: tn (1.0) must not exceed t0 (0.5): annealing lowers the temperature from t0 to tn"
    )
    with pytest.raises(KamlogError) as refused:
        resolve({}, tmp_path / "missing.toml")
    assert str(refused.value) == f"--config {tmp_path / 'missing.toml'}: no such file"
