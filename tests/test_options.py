"""The table of run options against everything built from it: the CLI, the config loader, the checks,
the recorded ``/run/config``, ``ChainSettings`` and the grasp evaluator's arguments.

Every declared option is enumerated: each one is given a value other than its default on the command
line and in a ``--config`` file and must arrive in the run's configuration; each allowed-values list and
range must refuse a value outside it in one line naming the option. A ``RunConfig`` field without a
declaration fails the first test.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import numpy as np
import pytest
import typer.main
from typer.testing import CliRunner

from kamlog.cli import app
from kamlog.config import OPTIONS, RunConfig, resolve
from kamlog.errors import KamlogError
from kamlog.options import Option
from kamlog.recording import iter_messages, read
from kamlog.runner import chain_settings, run
from kamlog.sampler import sample
from kamlog.sampler.annealing import ANNEALING_RULES
from kamlog.sampler.chain import METHODS, ChainSettings
from kamlog.sampler.targets import ANALYTIC_TARGETS

RUN_OWN = {"seed_file", "out", "force", "config", "quiet", "view", "chains"}
"""``kamlog run``'s parameters that are not run options (where to write, how to show, a file to read)."""
CLI_OPTIONS = [o for o in OPTIONS if o.cli]


def _other(o: Option) -> Any:
    """An allowed value of ``o`` that is not its default (for one option set on its own)."""
    if o.choices:
        return next(c for c in o.choices if c != o.default)
    if o.kind is bool:
        return not o.default
    if o.kind is str:
        return f"{o.default}-other"
    if o.default is None:
        return 7 if o.kind is int else 0.5
    if o.kind is int:
        return o.default + 1
    return o.default * 0.5 if o.default else 0.25


def _toml(value: Any) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else repr(value).replace("'", '"')


def test_every_run_config_field_is_declared_as_an_option():
    undeclared = [f.name for f in dataclasses.fields(RunConfig) if "option" not in f.metadata]
    assert undeclared == [], f"RunConfig fields without option(...): {undeclared}"
    assert [o.name for o in OPTIONS] == [f.name for f in dataclasses.fields(RunConfig)]
    assert RunConfig().to_dict() == {o.name: o.default for o in OPTIONS}


@pytest.fixture
def captured(monkeypatch) -> list[RunConfig]:
    """The configurations ``kamlog run`` would run (the run itself is replaced)."""
    configs: list[RunConfig] = []

    def fake_run(config, **kwargs):
        configs.append(config)
        return type("Result", (), {"status": "completed"})()

    monkeypatch.setattr("kamlog.progress.run_with_progress", fake_run)
    return configs


def test_the_run_command_has_exactly_the_declared_options_with_their_help():
    command = typer.main.get_command(app).commands["run"]
    params = {p.name: p for p in command.params}
    assert set(params) == {o.name for o in CLI_OPTIONS} | RUN_OWN
    for o in CLI_OPTIONS:
        param = params[o.name]
        assert param.opts == [o.flag], o.name
        assert param.secondary_opts == ([f"--no-{o.flag[2:]}"] if o.kind is bool else []), o.name
        assert param.help == o.help and param.default is None, o.name
    shown = "".join(CliRunner().invoke(app, ["run", "--help"]).output.split())  # wrapped lines, also at hyphens
    for o in CLI_OPTIONS:
        assert o.flag in shown and "".join(o.help.split()) in shown, o.name


@pytest.mark.parametrize("o", CLI_OPTIONS, ids=lambda o: o.name)
def test_each_option_reaches_the_run_from_the_command_line(o, captured):
    value = _other(o)
    args = ([o.flag] if value else [f"--no-{o.flag[2:]}"]) if o.kind is bool else [o.flag, str(value)]
    result = CliRunner().invoke(app, ["run", *args])
    assert result.exit_code == 0, result.output
    assert getattr(captured[-1], o.name) == value


@pytest.mark.parametrize("o", OPTIONS, ids=lambda o: o.name)
def test_each_option_is_a_config_file_key(o, tmp_path, captured):
    value = _other(o)
    for key in {o.name, o.name.replace("_", "-")}:
        (tmp_path / "run.toml").write_text(f"{key} = {_toml(value)}\n")
        assert getattr(resolve({}, tmp_path / "run.toml")[0], o.name) == value, key
    result = CliRunner().invoke(app, ["run", "--config", str(tmp_path / "run.toml")])
    assert result.exit_code == 0, result.output
    assert getattr(captured[-1], o.name) == value


def test_an_option_only_for_config_files_is_not_on_the_command_line():
    hidden = [o for o in OPTIONS if not o.cli]
    assert hidden  # rw_position_variance, rw_kappa, initial_history_size
    for o in hidden:
        result = CliRunner().invoke(app, ["run", o.flag, str(_other(o))])
        assert result.exit_code == 2 and o.flag in result.output, o.name


@pytest.mark.parametrize("o", [o for o in OPTIONS if o.choices or o.range], ids=lambda o: o.name)
def test_values_outside_an_option_s_choices_or_range_are_refused_naming_it(o):
    if o.choices:
        bad = "nonsense"
    else:
        assert o.range is not None
        bad = o.range.low if o.range.low_open else o.range.low - 1
    with pytest.raises(KamlogError, match=rf"^config: {o.name} must be [^;]*\(got '?{bad}'?\)$"):
        RunConfig.from_dict({o.name: bad})
    if o.range is not None and o.range.high is not None:
        with pytest.raises(KamlogError, match=rf"^config: {o.name} must be "):
            RunConfig.from_dict({o.name: o.range.high})


@pytest.mark.parametrize("o", OPTIONS, ids=lambda o: o.name)
def test_a_value_of_the_wrong_type_is_refused_naming_the_option_and_the_file(o):
    wrong = 1.5 if o.kind in (bool, int, str) else "many"
    with pytest.raises(KamlogError, match=rf"^run.toml: {o.name} must be "):
        RunConfig.from_dict({o.name: wrong}, source="run.toml")


def test_the_recorded_config_holds_every_option(tmp_path):
    config = RunConfig(target="gaussian", iterations=20, burn_in=5, rng_seed=1)
    path = run(config, tmp_path / "r.mcap").path
    recorded = next(payload for topic, payload, _ in iter_messages(path, ["/run/config"]))["config"]
    assert recorded == config.to_dict()
    assert list(recorded) == [o.name for o in OPTIONS]
    assert list(read(path).metadata["kamlog.config"]) == [o.name for o in OPTIONS]
    assert RunConfig.from_dict(recorded, source="recording") == config


def test_chain_options_are_chain_settings():
    fields = {f.name for f in dataclasses.fields(ChainSettings)}
    for o in (o for o in OPTIONS if o.consumer == "chain"):
        assert (o.setting or o.name) in fields, o.name
        value = _other(o)
        if o.name == "burn_in":
            value = 0  # RunConfig's default burn-in, 1000, is not ChainSettings' default of 0
        settings = chain_settings(RunConfig(**{o.name: value}), freeze_from_start=False)
        assert getattr(settings, o.setting or o.name) == value, o.name
    assert next(o for o in OPTIONS if o.name == "sampler").choices == METHODS
    assert next(o for o in OPTIONS if o.name == "annealing").choices == ANNEALING_RULES
    assert next(o for o in OPTIONS if o.name == "target").choices == ("grasp", *ANALYTIC_TARGETS)


def test_evaluator_options_are_the_grasp_evaluator_s_arguments():
    from kamlog.sim import grasp, hold

    parameters = inspect.signature(grasp.GraspEvaluator.__init__).parameters
    evaluator = {o.name: o for o in OPTIONS if o.consumer == "evaluator"}
    # Every evaluator option is a GraspEvaluator argument, passed explicitly by the runner
    # (``config.arguments("evaluator")``). The evaluator's own defaults are the paper's simulator taken
    # literally; a run's defaults are the readings chosen on development seeds, so only the names
    # and the allowed values must agree.
    for name in evaluator:
        assert name in parameters, name
    run_arguments = RunConfig().arguments("evaluator")
    assert set(run_arguments) == set(evaluator)
    allowed = {
        "preshape": tuple(grasp.PRESHAPES),
        "rim_angle": grasp.RIM_ANGLES,
        "contact_model": grasp.CONTACT_MODELS,
        "grasp_contacts": grasp.GRASP_CONTACTS,
        "hold_profile": hold.HOLD_PROFILES,
        "feasible_outcomes": tuple(hold.FEASIBLE_OUTCOMES),
    }
    for name, values in allowed.items():
        assert set(evaluator[name].choices) == set(values), name


def test_sample_takes_chain_settings_or_their_fields_by_name():
    def log_density(x):
        return -0.5 * float(x @ x)

    by_name = sample(log_density, np.zeros((1, 2)), method="rw", iterations=30, rw_scale=0.5, seed=3)
    settings = ChainSettings(method="rw", iterations=30, rw_scale=0.5)
    given = sample(log_density, np.zeros((1, 2)), settings, seed=3)
    assert np.array_equal(by_name.states, given.states) and by_name.method == "rw"
    with pytest.raises(KamlogError, match=r"unknown setting.*iteratons"):
        sample(log_density, np.zeros((1, 2)), iteratons=30)
