"""`kamlog run --target gaussian|banana`: the recorded pipeline end to end without the simulator."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import kamlog
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import read, validate
from kamlog.runner import run

TIMING_FIELDS = {"eval_seconds", "wall_seconds", "started_at"}
PER_ITERATION = ("/sampler/proposal", "/sim/evaluation", "/sampler/acceptance", "/sampler/temperature")


def _config(**changes):
    base = dict(target="gaussian", iterations=300, burn_in=100, rng_seed=7, initial_history_size=500)
    base.update(changes)
    return RunConfig(**base)


def _strip_timing(messages):
    return [(topic, {k: v for k, v in payload.items() if k not in TIMING_FIELDS}) for topic, payload in messages]


@pytest.mark.parametrize("target", ["gaussian", "banana"])
def test_run_writes_every_channel_with_consistent_counts(tmp_path, target):
    result = run(_config(target=target), tmp_path / "r.mcap")
    assert result.status == "completed"
    rec = read(result.path)
    assert not rec.truncated
    for topic in PER_ITERATION:
        assert len(rec[topic]) == 300, topic
        assert rec[topic]["iteration"].to_list() == list(range(300))
    assert len(rec["/run/config"]) == len(rec["/run/summary"]) == len(rec["/chain/initial"]) == 1
    assert len(rec["/sim/contacts"]) == 0  # analytic targets simulate nothing
    sub = rec["/sampler/subsample"]
    assert sub.filter(sub["kind"] == "indices")["iteration"].to_list() == list(range(100))
    assert sub.filter(sub["kind"] == "final")["iteration"].to_list() == [100]
    # The chain the acceptance channel records is the one the proposals continue from.
    acc = np.array(rec["/sampler/acceptance"]["current"].to_list())
    cur = np.array(rec["/sampler/proposal"]["current"].to_list())
    np.testing.assert_array_equal(cur[1:], acc[:-1])
    summary = rec["/run/summary"].row(0, named=True)
    assert summary["accepted"] == int(rec["/sampler/acceptance"]["accepted"].sum()) == result.accepted
    assert rec.metadata["kamlog.config"]["target"] == target
    assert validate(result.path) > 1200


def test_same_seed_same_payloads_and_other_seed_differs(tmp_path):
    a = run(_config(), sink="memory").sink.messages
    b = run(_config(), sink="memory").sink.messages
    c = run(_config(rng_seed=8), sink="memory").sink.messages
    assert _strip_timing(a) == _strip_timing(b)
    assert _strip_timing(a) != _strip_timing(c)
    # The file sink records the same payloads as the memory twin.
    path = run(_config(), tmp_path / "a.mcap").path
    from kamlog.recording import iter_messages

    from_file = [(t, p) for t, p, _ in iter_messages(path)]
    assert _strip_timing(from_file) == _strip_timing(a)


def test_unseeded_run_records_the_seed_that_reproduces_it():
    first = run(_config(rng_seed=None), sink="memory")
    again = run(first.config, sink="memory")
    assert first.config.rng_seed is not None
    assert _strip_timing(first.sink.messages) == _strip_timing(again.sink.messages)


def test_prior_from_a_recording_is_its_chain(tmp_path):
    source = run(_config(), tmp_path / "src.mcap").path
    chain = np.array(read(source)["/sampler/acceptance"]["current"].to_list())
    result = run(_config(prior=str(source), rng_seed=3), tmp_path / "p.mcap")
    initial = read(result.path)["/chain/initial"].row(0, named=True)
    assert initial["kind"] == "chain" and initial["source"] == str(source)
    np.testing.assert_array_equal(np.array(initial["states"]), chain)
    assert any(np.array_equal(initial["start"], row) for row in chain)


def test_prior_from_another_target_warns_and_is_recorded(tmp_path, capsys):
    source = run(_config(target="banana"), tmp_path / "src.mcap").path
    result = run(_config(prior=str(source)), tmp_path / "p.mcap")
    assert "was recorded on 'banana'" in capsys.readouterr().err
    prior = read(result.path)["/run/config"]["prior"][0]
    assert "banana" in prior and "warnings" in prior


@pytest.mark.parametrize(
    "args, message",
    [
        (["--iterations", "100"], "burn_in (1000) must be smaller than iterations (100)"),
        (["--iterations", "0", "--burn-in", "0"], "iterations must be positive"),
        (["--iterations", "50", "--burn-in", "-1"], "burn_in must be ≥ 0"),
        (["--gamma", "-1"], "gamma must be a positive number"),
        (["--n-subsample", "0"], "n_subsample must be positive"),
        (["--sampler", "hmc"], "sampler must be kameleon or rw (got 'hmc')"),
        (["--prior", "missing.mcap"], "missing.mcap: no such file"),
        (["--prior", "notmcap.bin"], "not an MCAP file"),
        (["--config", "missing.toml"], "missing.toml: no such file"),
        (["--config", "typo.toml"], "typo.toml: iterations must be an integer (got '300')"),
        (["--tn", "2"], "tn (2.0) must not exceed t0 (1.0)"),
        (["--out", "blocker/x.mcap"], "is not a folder"),
    ],
)
def test_bad_input_gets_one_line_and_leaves_nothing(tmp_path, cli, args, message):
    (tmp_path / "notmcap.bin").write_text("hello")
    (tmp_path / "typo.toml").write_text('iterations = "300"\n')
    (tmp_path / "blocker").write_text("a file where a folder should be")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    out = [] if "--out" in args else ["--out", "r.mcap"]
    proc = cli("run", "--target", "gaussian", *out, *args, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_existing_output_is_not_overwritten_without_force(tmp_path, cli):
    target = tmp_path / "r.mcap"
    target.write_bytes(b"precious")
    proc = cli("run", "--target", "gaussian", "--iterations", "20", "--burn-in", "5", "-o", str(target))
    assert proc.returncode == 2 and "already exists" in proc.stderr
    assert target.read_bytes() == b"precious"
    proc = cli(
        "run", "--target", "gaussian", "--iterations", "20", "--burn-in", "5", "-o", str(target), "--force", "-q"
    )
    assert proc.returncode == 0, proc.stderr
    assert len(read(target)["/sampler/proposal"]) == 20


def test_a_history_without_a_kernel_width_is_refused_before_any_file_is_touched(tmp_path, cli):
    # A chain that never moved has median pairwise distance 0: no median-heuristic width. The refusal
    # must come before the writer opens, so that even --force leaves the existing recording alone.
    import dataclasses

    from kamlog.seeds import extract_seed, write_seed

    source = run(_config(sampler="rw", burn_in=0, iterations=20), tmp_path / "rw.mcap").path
    seed = extract_seed(source, "chain")
    write_seed(dataclasses.replace(seed, states=np.repeat(seed.states[:1], 50, axis=0)), tmp_path / "still.seed.mcap")
    target = tmp_path / "r.mcap"
    target.write_bytes(b"precious")
    proc = cli("run", "--target", "gaussian", "--seed-file", "still.seed.mcap", "-o", "r.mcap", "--force", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "still.seed.mcap" in lines[0] and "--kernel-width" in lines[0], proc.stderr
    assert target.read_bytes() == b"precious"


def test_config_file_keys_match_options(tmp_path, cli):
    (tmp_path / "run.toml").write_text('target = "banana"\niterations = 40\nburn-in = 10\nrng_seed = 5\n')
    proc = cli("run", "--config", "run.toml", "--iterations", "30", "-o", "r.mcap", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    config = read(tmp_path / "r.mcap").metadata["kamlog.config"]
    assert (config["target"], config["iterations"], config["burn_in"], config["rng_seed"]) == (
        "banana",
        "30",
        "10",
        "5",
    )
    (tmp_path / "bad.toml").write_text("iteratons = 3\n")
    proc = cli("run", "--config", "bad.toml", "-o", "b.mcap", cwd=tmp_path)
    assert proc.returncode == 2 and "unknown key(s) iteratons" in proc.stderr


def test_default_output_name_is_descriptive(tmp_path, cli):
    proc = cli(
        "run", "--target", "banana", "--iterations", "20", "--burn-in", "5", "--rng-seed", "3", "-q", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert [p.name for p in (tmp_path / "recordings").iterdir()] == ["banana_kameleon_b5_np_n20_seed3.mcap"]


def _start_long_run(path):
    # An analytic run long enough to be interrupted (about 10^4 iterations/s).
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kamlog",
            "run",
            "--target",
            "gaussian",
            "--iterations",
            "3000000",
            "--burn-in",
            "10",
            "--rng-seed",
            "1",
            "-q",
            "-o",
            str(path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_iterations(path, proc, minimum=2000, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if path.exists() and path.stat().st_size > 200_000:
            try:
                if len(read(path)["/sampler/acceptance"]) >= minimum:
                    return
            except (KamlogError, KeyError):
                pass
        time.sleep(0.3)
    raise AssertionError("the run did not get going")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_finishes_the_recording(tmp_path, signum):
    path = tmp_path / "long.mcap"
    proc = _start_long_run(path)
    _wait_for_iterations(path, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    rec = read(path)
    assert not rec.truncated
    summary = rec["/run/summary"].row(0, named=True)
    assert summary["status"] == "interrupted"
    assert summary["iterations_completed"] == len(rec["/sampler/acceptance"]) >= 2000


def test_sigkill_leaves_a_readable_prefix(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = _start_long_run(path)
    _wait_for_iterations(path, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    rec = read(path)
    assert rec.truncated
    assert len(rec["/run/config"]) == 1 and len(rec["/run/summary"]) == 0
    n = len(rec["/sampler/acceptance"])
    assert n >= 2000
    assert rec["/sampler/acceptance"]["iteration"].to_list() == list(range(n))


def test_kamlog_read_is_the_public_reader(tmp_path):
    path = run(_config(iterations=20, burn_in=5), tmp_path / "r.mcap").path
    assert len(kamlog.read(path)["/sampler/temperature"]) == 20


def test_a_crash_mid_run_leaves_a_finished_recording_of_every_iteration_before_it(tmp_path, monkeypatch):
    """An exception inside the chain: the iterations before it (also those still held for a batched
    hand-over to the writer) are in the file, with a summary that says failed and why."""
    from kamlog import runner

    step, calls = runner.chain.step, []

    def failing_step(*args, **kwargs):
        calls.append(1)
        if len(calls) == 77:
            raise RuntimeError("boom")
        return step(*args, **kwargs)

    monkeypatch.setattr(runner.chain, "step", failing_step)
    with pytest.raises(RuntimeError, match="boom"):
        run(RunConfig(target="gaussian", iterations=500, burn_in=100, rng_seed=1), tmp_path / "crash.mcap")
    rec = read(tmp_path / "crash.mcap")
    assert rec.truncated is False
    assert rec["/sampler/acceptance"]["iteration"].to_list() == list(range(76))
    summary = rec["/run/summary"].row(0, named=True)
    assert (summary["status"], summary["iterations_completed"], summary["error"]) == (
        "failed",
        76,
        "RuntimeError: boom",
    )


def test_ctrl_c_before_the_chain_loop_is_one_line_and_exit_130(monkeypatch):
    # E.g. during a long mesh decomposition, before any recording exists: no traceback.
    from typer.testing import CliRunner

    from kamlog import cli as kamlog_cli_module
    from kamlog import progress

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(progress, "run_with_progress", interrupted)
    result = CliRunner().invoke(kamlog_cli_module.app, ["run", "--target", "gaussian"])
    assert result.exit_code == 130
    assert result.stderr.strip() == "kamlog: interrupted" and "Traceback" not in result.output


class _DiskFillsUp:
    """A file that accepts ``capacity`` bytes, then fails every write as a full disk does (ENOSPC)."""

    def __init__(self, file, capacity: int) -> None:
        self.file, self.left = file, capacity

    def write(self, data) -> int:
        if len(data) > self.left:
            self.file.write(bytes(data[: self.left]))  # a short write, as the kernel does
            self.left = 0
            self.file.flush()
            raise OSError(28, os.strerror(28))
        self.left -= len(data)
        return self.file.write(data)

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def test_a_full_disk_mid_run_is_one_error_and_leaves_the_flushed_iterations_readable(tmp_path, monkeypatch):
    import functools

    from kamlog import runner
    from kamlog.errors import RecordingWriteError
    from kamlog.recording import Writer, writer

    opened = writer.open_for_writing
    monkeypatch.setattr(
        writer, "open_for_writing", lambda path, **kw: _DiskFillsUp(opened(path, **kw), capacity=150_000)
    )
    monkeypatch.setattr(
        runner, "Writer", functools.partial(Writer, chunk_size=1 << 16)
    )  # a chunk every ~100 iterations
    path = tmp_path / "r.mcap"
    with pytest.raises(
        RecordingWriteError, match=r"r.mcap: cannot write .No space left on device.; the file keeps the"
    ):
        run(_config(iterations=3000, burn_in=100), path)
    recording = read(path)
    assert recording.truncated and len(recording["/run/summary"]) == 0
    done = len(recording["/sampler/proposal"])
    assert 0 < done < 3000
    assert all(len(recording[topic]) == done for topic in PER_ITERATION)  # chunks hold whole iterations
    assert recording["/sampler/proposal"]["iteration"].to_list() == list(range(done))


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux's /dev/full")
def test_cli_on_a_device_that_is_full_says_so_in_one_line_and_removes_nothing(tmp_path, cli):
    # Through a link, so that a regression unlinks the link, not the device.
    out = tmp_path / "full.mcap"
    out.symlink_to("/dev/full")
    proc = cli("run", "--target", "gaussian", "--iterations", "20", "--burn-in", "5", "-o", str(out), "--force")
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [f"kamlog: error: {out}: cannot write (No space left on device)"]
    assert out.is_symlink() and os.path.exists("/dev/full")


def test_help_shows_the_default_hints(cli):
    # Rich markup took "[median heuristic]" and the like for style tags and dropped them.
    proc = cli("run", "--help")
    text = " ".join(proc.stdout.split())
    for hint in ("[recordings/<name>.mcap]", "[median heuristic]", "burn-in [on]", "[5000]"):
        assert hint in text, hint
