"""K chains of one configuration: each recording is the single run of its seed; failures and signals."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import orjson
from mcap.reader import make_reader

import kamlog
from kamlog.config import RunConfig
from kamlog.multichain import chain_outputs, chain_seeds, run_chains
from kamlog.runner import run

TIMING = {"eval_seconds", "wall_seconds", "started_at"}


def payloads(path):
    with open(path, "rb") as f:
        out = []
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            payload = orjson.loads(message.data)
            out.append((channel.topic, {k: v for k, v in payload.items() if k not in TIMING}))
        return out


def test_chain_seeds_are_distinct_reproducible_and_in_range():
    seeds = chain_seeds(12345, 8)
    assert seeds == chain_seeds(12345, 8) and len(set(seeds)) == 8
    assert chain_seeds(12345, 3) == seeds[:3]  # chain k's seed does not depend on K
    assert chain_seeds(12346, 8) != seeds
    assert all(0 <= s < 2**63 for s in seeds)


def test_chain_outputs():
    assert chain_outputs(None, 2) == [None, None]
    assert chain_outputs("runs/", 2) == ["runs/", "runs/"]
    assert chain_outputs("x/run.mcap", 2) == ["x/run_chain0.mcap", "x/run_chain1.mcap"]


def test_each_chain_is_the_single_run_of_its_seed(tmp_path):
    config = RunConfig(object="pan", iterations=120, burn_in=40, rng_seed=3)
    outcomes = run_chains(config, 2, out=tmp_path / "chains" / "run.mcap")
    assert [o.status for o in outcomes] == ["completed", "completed"]
    assert [o.seed for o in outcomes] == chain_seeds(3, 2)
    for o in outcomes:
        single = run(config.replace(rng_seed=o.seed), out=tmp_path / f"single{o.index}.mcap")
        assert payloads(o.path) == payloads(single.path)
        assert (o.iterations, o.feasible, o.accepted) == (120, single.feasible_proposals, single.accepted)
    assert payloads(outcomes[0].path) != payloads(outcomes[1].path)


def test_a_failed_chain_is_reported_and_the_others_finish(tmp_path):
    (tmp_path / "run_chain1.mcap").write_bytes(b"someone else's file")
    failures = []
    config = RunConfig(target="banana", iterations=300, burn_in=50, rng_seed=1)
    outcomes = run_chains(config, 3, out=tmp_path / "run.mcap", on_failure=failures.append)
    assert [o.status for o in outcomes] == ["completed", "failed", "completed"]
    assert failures == [outcomes[1]] and "exists" in outcomes[1].error
    assert (tmp_path / "run_chain1.mcap").read_bytes() == b"someone else's file"
    for k in (0, 2):
        assert kamlog.read(outcomes[k].path)["/sampler/acceptance"].height == 300


def test_sigterm_finishes_every_recording(tmp_path):
    script = textwrap.dedent(
        f"""
        import sys
        from kamlog.config import RunConfig
        from kamlog.multichain import run_chains
        def progress(done, feasible):
            if all(v > 0 for v in done.values()):
                print("running", flush=True)
        outcomes = run_chains(RunConfig(target="banana", iterations=10**6, burn_in=10, rng_seed=2), 2,
                              out={str(tmp_path / "run.mcap")!r}, on_progress=progress)
        print(" ".join(o.status for o in outcomes), flush=True)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    deadline = time.monotonic() + 60
    while child.stdout.readline().strip() != "running":
        assert time.monotonic() < deadline and child.poll() is None
    child.send_signal(signal.SIGTERM)
    rest, _ = child.communicate(timeout=60)
    assert rest.strip().splitlines()[-1] == "interrupted interrupted"
    for k in (0, 1):
        recording = kamlog.read(Path(tmp_path / f"run_chain{k}.mcap"))
        assert recording.integrity == "intact"
        summary = recording["/run/summary"]
        assert summary["status"].to_list() == ["interrupted"]
        assert 0 < recording["/sampler/acceptance"].height < 10**6
        assert np.all(np.diff(recording["/sampler/acceptance"]["iteration"].to_numpy()) == 1)


def test_the_cli_runs_k_chains_and_names_their_seeds(tmp_path, cli):
    done = cli(
        "run",
        "--target",
        "banana",
        "--iterations",
        "200",
        "--burn-in",
        "20",
        "--rng-seed",
        "9",
        "--chains",
        "2",
        "-q",
        "-o",
        f"{tmp_path}/",
    )
    assert done.returncode == 0, done.stderr
    seeds = chain_seeds(9, 2)
    for k, seed in enumerate(seeds):
        assert f"chain {k} --rng-seed {seed}:" in done.stdout
        assert len(list(tmp_path.glob(f"*seed{seed}.mcap"))) == 1
    assert "2 chains (seeds derived from --rng-seed 9): 2 finished, 400 iterations" in done.stdout


def test_the_cli_refuses_a_view_of_several_chains(tmp_path, cli):
    done = cli("run", "--target", "banana", "--chains", "2", "--view", "rerun", "-o", f"{tmp_path}/")
    assert (
        done.returncode == 2
        and done.stderr.strip() == "kamlog: error: --view watches one chain: give it without --chains"
    )
    assert not list(tmp_path.iterdir())


def test_sigterm_with_more_chains_than_workers_starts_no_more_chains(tmp_path):
    """3 chains on 1 worker, SIGTERM while chain 0 runs: "interrupted, not started, not started".

    Guards against a stop that leaves the waiting chains pending (``run_chains`` then loops forever:
    the child is killed at the time limit and the test fails rather than hangs) or starts them after
    the signal (they would run their million iterations past the limit)."""
    script = textwrap.dedent(
        f"""
        from kamlog.config import RunConfig
        from kamlog.multichain import run_chains
        def progress(done, feasible):
            if done[0] > 0:
                print("running", flush=True)
        outcomes = run_chains(RunConfig(target="banana", iterations=10**6, burn_in=10, rng_seed=2), 3,
                              out={str(tmp_path / "run.mcap")!r}, workers=1, on_progress=progress)
        print(",".join(o.status for o in outcomes), flush=True)
        """
    )
    # a session of its own: at the time limit the chain processes are killed with their parent
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert child.stdout is not None
    try:
        deadline = time.monotonic() + 60
        while child.stdout.readline().strip() != "running":
            assert time.monotonic() < deadline and child.poll() is None
        child.send_signal(signal.SIGTERM)
        rest, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.communicate()
    assert rest.strip().splitlines()[-1] == "interrupted,not started,not started"
    assert kamlog.read(tmp_path / "run_chain0.mcap")["/run/summary"]["status"].to_list() == ["interrupted"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run_chain0.mcap"]


def test_the_chain_seeds_are_pinned():
    """``--chains K --rng-seed S`` gives chain k the k-th child of ``SeedSequence(S)``, its 64-bit state
    shifted right by one: these literals are what every past ``--chains`` recording used.

    Guards against another derivation (``S + k``, a 32-bit state, the top bit masked off instead of
    shifted out, the children of ``SeedSequence(S, spawn_key=...)``): the documented reruns of chains
    would silently give other runs."""
    assert chain_seeds(9, 3) == [2970696102250620006, 4812274140072301014, 7128686231692472407]
    assert chain_seeds(0, 2) == [4334430513956379144, 2440950710608614359]
    assert chain_seeds(2**63 - 1, 2) == [4469158401452630045, 453824526341104212]
