"""Runs that differ in a method option are two configurations: in labels, columns, groups and file names."""

from types import SimpleNamespace

import matplotlib.pyplot as plt
import polars as pl
import pytest
from grasp_like import write_grasp_like

from kamlog.analysis.breakdown import runs_evaluations
from kamlog.analysis.experiments import reproduce
from kamlog.analysis.grasps import grasps
from kamlog.analysis.report import feasible_figure, report
from kamlog.analysis.run_labels import configuration_label
from kamlog.analysis.run_rows import stats_table
from kamlog.analysis.stats import configuration_key, layout, summarise
from kamlog.config import OPTIONS, RunConfig
from kamlog.method_options import METHOD_OPTIONS, method_values, name_text
from kamlog.runner import default_name

NOT_METHOD = {"target", "object", "prior", "rng_seed"}


def _other(option):
    """A valid value of ``option`` other than its default."""
    if option.choices:
        return next(c for c in option.choices if c != option.default)
    if option.kind is bool:
        return not option.default
    if not option.default:
        return 0.5
    return option.default * 2


def test_the_method_options_are_the_table_s_options_but_what_is_sampled_the_prior_and_the_seed():
    assert {o.name for o in METHOD_OPTIONS} == {o.name for o in OPTIONS} - NOT_METHOD


def test_every_method_option_is_a_column_of_the_runs_table(tmp_path):
    run = write_grasp_like(tmp_path / "r.mcap", iterations=60, burn_in=20, options={"approach": "none", "mu": 0.5})
    row = stats_table([run]).row(0, named=True)
    assert {o.name for o in METHOD_OPTIONS} <= set(row)
    assert (row["approach"], row["mu"], row["gamma"], row["kernel_width"]) == ("none", 0.5, 1e-4, None)
    rw = stats_table([write_grasp_like(tmp_path / "rw.mcap", iterations=60, burn_in=0, sampler="rw")])
    assert rw["gamma"].to_list() == [None]  # a Kameleon option does not apply to an RW run


@pytest.mark.parametrize("option", METHOD_OPTIONS, ids=lambda o: o.name)
def test_runs_differing_in_one_method_option_are_two_groups_and_two_files(tmp_path, option):
    value = _other(option)
    defaults = {o.name: o.default for o in METHOD_OPTIONS if o.name not in ("iterations", "burn_in")}
    plain = write_grasp_like(tmp_path / "a.mcap", iterations=60, burn_in=20, options=defaults)
    changed = {**defaults, option.name: value}
    changed = write_grasp_like(tmp_path / "b.mcap", iterations=60, burn_in=20, options=changed)
    table = stats_table([plain, changed])
    labels = table["configuration"].to_list()
    assert labels[0] != labels[1]
    groups = summarise(table, by=["configuration"])
    assert groups["n"].to_list() == [1, 1]
    if table["prior_kind"].to_list() == ["np", "np"]:  # (an RW run is a row of its own anyway)
        assert layout(table, "table2").height == 2
    kind = "rw" if option.name == "sampler" else "np"
    name = default_name(RunConfig(rng_seed=5, **{option.name: value}), SimpleNamespace(row_kind=kind))
    assert name != default_name(RunConfig(rng_seed=5), SimpleNamespace(row_kind="np"))
    assert len(name) <= len("plate_kameleon_b1000_np_n5000_seed5.mcap") + 40


def test_two_runs_differing_only_in_approach_get_two_files_and_two_configuration_groups(tmp_path, cli):
    args = ("run", "--iterations", "30", "--burn-in", "10", "--rng-seed", "4")
    for extra in ((), ("--approach", "none")):
        proc = cli(*args, *extra, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    folder = tmp_path / "recordings"
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["plate_kameleon_b10_np_n30_approach-none_seed4.mcap", "plate_kameleon_b10_np_n30_seed4.mcap"]
    proc = cli("stats", "recordings", "--by", "configuration", "--format", "csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    groups = pl.read_csv(proc.stdout.encode())
    row = "MCMC Kameleon [10,np] iterations=30"
    assert groups["configuration"].to_list() == [row, row + " approach=none"]
    assert groups["n"].to_list() == [1, 1]


def test_the_paper_s_rows_keep_their_labels_and_others_name_what_differs():
    table1 = RunConfig().to_dict()
    assert configuration_label("kameleon", 1000, "np", config=table1) == "MCMC Kameleon [1000,np]"
    z = {**table1, "burn_in": 0, "iterations": 4000, "prior": "z.seed.mcap"}
    assert configuration_label("kameleon", 0, "z", 1000, config=z) == "MCMC Kameleon [0,z from 1000]"
    assert configuration_label("kameleon", 0, "z", 2000, config=z) == "MCMC Kameleon [0,z from 2000] iterations=4000"
    rw = {**table1, "sampler": "rw", "burn_in": 0, "gamma": 0.5}  # gamma does not apply to RW
    assert configuration_label("rw", 0, "rw", config=rw) == "RW MCMC"
    small = {**table1, "initial_history_size": 50, "approach": "none"}
    assert configuration_label("kameleon", 1000, "np", config=small) == (
        "MCMC Kameleon [1000,np] initial_history_size=50 approach=none"
    )
    seeded = {**small, "prior": "rw.mcap"}  # a prior replaces the random history: its size changes nothing
    assert configuration_label("kameleon", 1000, "p", config=seeded) == "MCMC Kameleon [1000,p] approach=none"
    labels = ["MCMC Kameleon [1000,p]", "MCMC Kameleon [1000,np] approach=none", "MCMC Kameleon [1000,np]"]
    assert sorted(labels, key=configuration_key) == [labels[2], labels[1], labels[0]]


def test_many_differences_make_a_short_stable_file_name():
    few = name_text({"approach": "none", "mu": 0.5})
    assert few == "approach-none_mu-0.5"
    many = {"approach": "none", "mu": 0.5, "gamma": 0.001, "t0": 2.0}
    assert name_text(many) == name_text(dict(reversed(many.items()))) != name_text({**many, "t0": 3.0})
    assert name_text(many).startswith("opts-") and len(name_text(many)) == 13


def test_grasps_and_the_report_tell_the_configurations_apart(tmp_path):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
    runs = [
        write_grasp_like(tmp_path / "a" / "run.mcap", iterations=120, burn_in=20, feasible_rate=0.5),
        write_grasp_like(
            tmp_path / "b" / "run.mcap", iterations=120, burn_in=20, feasible_rate=0.5, options={"approach": "none"}
        ),
    ]
    listed = grasps(runs)
    by_path = dict(zip(listed["path"].to_list(), listed["configuration"].to_list(), strict=True))
    assert by_path[str(runs[0])] + " approach=none" == by_path[str(runs[1])]
    table = stats_table(runs)
    figure = feasible_figure(runs_evaluations(table, by="object"), table)
    (legend,) = figure.legends  # one colour per configuration
    labels = [t.get_text() for t in legend.get_texts()]
    plt.close(figure)
    assert len(labels) == 2 and labels[1] == labels[0] + " approach=none"
    assert listed.filter(pl.col("run") == "run")["configuration"].n_unique() == 2


def test_a_reproduction_with_method_options_names_them_beside_the_paper_s_rows(tmp_path):
    out = tmp_path / "grid"
    base = RunConfig(target="gaussian", kernel_width=1.0)
    result = reproduce("table2", out=out, base=base, iterations_scale=0.01, executor="inline")
    assert result.report.ok and result.options == "kernel_width=1.0"
    assert "kernel_width=1.0" in (out / "table2.md").read_text().splitlines()[0]
    assert "kernel_width=1.0; paper: one run" in result.text(wide=True)
    assert set(result.runs["kernel_width"].to_list()) == {1.0, None}  # null: an RW run, where it does not apply
    page = report(out, tmp_path / "report.html").read_text()
    assert "MCMC Kameleon [1000,np] kernel_width=1.0" in page and "RW MCMC<" in page  # RW has no kernel width


def test_a_recording_from_before_an_option_is_labelled_by_what_it_did():
    """median_states came with default distinct; runs recorded before it took the median over all states."""
    old = RunConfig().to_dict()
    del old["median_states"]
    assert method_values(old)["median_states"] == "all"
    assert configuration_label("kameleon", 1000, "np", config=old) == "MCMC Kameleon [1000,np] median_states=all"
    assert configuration_label("kameleon", 1000, "np", config=RunConfig().to_dict()) == "MCMC Kameleon [1000,np]"
