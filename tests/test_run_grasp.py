"""`kamlog run` on the MuJoCo grasp target: every channel, consistent counts, determinism, bad input."""

import numpy as np
import pytest

from kamlog import runner
from kamlog.config import RunConfig
from kamlog.recording import iter_messages, read, validate
from kamlog.runner import run

TIMING_FIELDS = {"eval_seconds", "wall_seconds", "started_at"}
PER_ITERATION = ("/sampler/proposal", "/sim/evaluation", "/sampler/acceptance", "/sampler/temperature")


def _config(**changes):
    base = dict(iterations=60, burn_in=20, rng_seed=11, initial_history_size=400)
    base.update(changes)
    return RunConfig(**base)


@pytest.mark.parametrize("name", ["plate", "pan", "pitcher"])
def test_short_run_writes_every_channel_with_consistent_counts(tmp_path, name):
    result = run(_config(object=name), tmp_path / "r.mcap")
    rec = read(result.path)
    assert result.status == "completed" and not rec.truncated
    for topic in PER_ITERATION:
        assert rec[topic]["iteration"].to_list() == list(range(60)), topic
    evaluations = rec["/sim/evaluation"]
    simulated = evaluations.filter(evaluations["sim_steps"] > 0)["iteration"].to_list()
    assert rec["/sim/contacts"]["iteration"].to_list() == simulated
    model = rec["/object/model"].row(0, named=True)
    assert model["name"] == name and len(model["rim_points"]) > 100 and len(model["faces"]) > 100
    initial = rec["/chain/initial"].row(0, named=True)
    assert initial["kind"] == "random" and len(initial["states"]) == 400
    assert initial["start"] == initial["states"][initial["start_index"]]
    # every infeasible evaluation records its reason and, inside the reach box, μ' with d and θ
    for row in evaluations.iter_rows(named=True):
        assert row["reason"]
        if row["reason"] not in ("feasible", "outside_reach_box", "invalid_pose", "diverged"):
            assert 0 < row["mu_prime"] <= 0.01 and row["rim_distance"] >= 0 and 0 <= row["rim_angle"] <= np.pi
    # the normalised pose (w ≥ 0) is recorded beside the raw proposal
    proposals = rec["/sampler/proposal"]
    for raw, pose in zip(proposals["proposed"].to_list(), proposals["proposed_pose"].to_list(), strict=True):
        q = np.array(raw[3:])
        expected = np.concatenate([raw[:3], (q if q[0] >= 0 else -q) / np.linalg.norm(q)])
        np.testing.assert_allclose(pose, expected, atol=1e-12)
    summary = rec["/run/summary"].row(0, named=True)
    assert summary["feasible_proposals"] == int(evaluations["feasible"].sum())
    assert validate(result.path) == sum(len(rec[t]) for t in rec)


def test_same_seed_gives_identical_payloads(tmp_path):
    def payloads(path):
        return [(t, {k: v for k, v in p.items() if k not in TIMING_FIELDS}) for t, p, _ in iter_messages(path)]

    # the ε hull on a second thread (the default on a multi-core machine) changes no payload
    a = run(_config(), tmp_path / "a.mcap", overlap_quality=True).path
    b = run(_config(), tmp_path / "b.mcap", overlap_quality=False).path
    c = run(_config(rng_seed=12), tmp_path / "c.mcap").path
    assert payloads(a) == payloads(b)
    assert payloads(a) != payloads(c)


def test_iterations_handed_over_in_batches_record_the_same_payloads(tmp_path, monkeypatch):
    """The run holds up to 32 iterations' payloads before encoding them: holding must change no
    payload (nothing in them is mutated later), and each iteration keeps its own log time."""

    def messages(path):
        return [
            (t, {k: v for k, v in p.items() if k not in TIMING_FIELDS}, log_time)
            for t, p, log_time in iter_messages(path)
        ]

    batched = messages(run(_config(), tmp_path / "batched.mcap").path)
    monkeypatch.setattr(runner._IterationBuffer, "BATCH_ITERATIONS", 1)
    one_by_one = messages(run(_config(), tmp_path / "single.mcap").path)
    assert [m[:2] for m in batched] == [m[:2] for m in one_by_one]
    times: dict[int, set[int]] = {}
    for topic, payload, log_time in batched:
        if "iteration" in payload and topic != "/chain/initial":
            times.setdefault(payload["iteration"], set()).add(log_time)
    assert all(len(t) == 1 for t in times.values())
    ordered = [next(iter(times[j])) for j in sorted(times)]
    assert ordered == sorted(ordered)


def test_rw_prior_gives_a_p_row_and_another_object_warns(tmp_path, capsys):
    rw = run(_config(sampler="rw", burn_in=0), tmp_path / "rw.mcap").path
    chain = read(rw)["/sampler/acceptance"]["current"].to_list()
    p_row = run(_config(prior=str(rw)), tmp_path / "p.mcap").path
    assert read(p_row)["/chain/initial"]["states"].to_list()[0] == chain
    assert "recorded on" not in capsys.readouterr().err
    other = run(_config(object="soup_plate", prior=str(rw)), tmp_path / "c.mcap").path
    assert "was recorded on 'plate', this run samples 'soup_plate'" in capsys.readouterr().err
    prior = read(other)["/run/config"]["prior"][0]
    assert "soup_plate" in prior and "plate" in prior


@pytest.mark.parametrize(
    "args, message",
    [
        (["--object", "plat"], "did you mean plate"),
        (["--object", "missing.stl"], "missing.stl: no such file"),
        (["--object", "empty.stl"], "empty.stl"),
        (["--preshape", "fist"], "preshape must be centric, parallel or cylindrical"),
    ],
)
def test_bad_object_input_gets_one_line_and_leaves_nothing(tmp_path, cli, args, message):
    (tmp_path / "empty.stl").write_text("solid nothing\nendsolid nothing\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = cli("run", "-o", "r.mcap", "--iterations", "10", "--burn-in", "2", *args, cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_default_job_prints_path_and_summary(tmp_path, cli):
    proc = cli("run", "--iterations", "30", "--burn-in", "10", "--rng-seed", "4", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "recordings" / "plate_kameleon_b10_np_n30_seed4.mcap"
    assert path.exists() and str(path.relative_to(tmp_path)) in proc.stdout
    assert "feasible grasps" in proc.stdout and "acceptance rate" in proc.stdout


def test_summary_names_the_seed_and_says_what_to_do_without_a_feasible_grasp():
    from dataclasses import replace

    from kamlog.progress import _summary

    result = run(_config(iterations=30, burn_in=10), sink="null")
    assert "--rng-seed 11" in _summary(result)
    none_found = replace(result, feasible_proposals=0)
    found = replace(result, feasible_proposals=2, best_epsilon=0.03)
    assert "no feasible grasp this time" in _summary(none_found) and "try another --rng-seed" in _summary(none_found)
    assert "no feasible grasp" not in _summary(found)
