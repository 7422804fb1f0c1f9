"""`kamlog verify`: a recording re-executed from its config and seed, compared message by message; the
environment record every run writes (docs/recordings.md, "Where a run ran" and "Reproducing a recording")."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy
import orjson
import pytest
from conftest import kamlog_cli
from grasp_like import cut
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from typer.testing import CliRunner

import kamlog
from kamlog import environment
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.multichain import run_chains
from kamlog.recording import Writer, iter_messages, read
from kamlog.runner import run
from kamlog.seeds import seed_from
from kamlog.verify import Verdict, first_difference, verify

GRASP = dict(iterations=30, burn_in=20, rng_seed=3, initial_history_size=400)


def _tampered(source: Path, out: Path, topic: str, iteration: int, field: str, change) -> Path:
    """A copy of ``source`` (metadata included) whose ``topic`` message of ``iteration`` has ``field`` changed."""
    with open(source, "rb") as f:
        reader = make_reader(f)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        topics = [c.topic for c in sorted(reader.get_summary().channels.values(), key=lambda c: c.id)]
        messages = [
            (c.topic, orjson.loads(m.data), m.log_time, m.sequence)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]
    with Writer(out, metadata=metadata, topics=topics) as writer:
        for t, payload, log_time, sequence in messages:
            if t == topic and payload.get("iteration") == iteration:
                payload[field] = change(payload[field])
            writer.write(t, payload, log_time_ns=log_time, sequence=sequence)
    return out


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory) -> Path:
    return run(RunConfig(**GRASP), tmp_path_factory.mktemp("grasp") / "plate.mcap").path


def test_a_short_grasp_run_verifies_identical(grasp_run):
    # The command must import the kamlog that made the recording in this process (an installed one has no
    # git commit, a checkout's has): its folder first on the path, and not a checkout's root as the cwd.
    here = {**os.environ, "PYTHONPATH": str(Path(kamlog.__file__).resolve().parent.parent)}
    done = kamlog_cli("verify", str(grasp_run), cwd=grasp_run.parent, env=here)
    assert (done.returncode, done.stdout, done.stderr) == (0, "identical\n", "")
    assert first_difference(grasp_run, grasp_run) is None


def test_every_recording_says_where_it_ran_outside_its_payloads(grasp_run):
    recorded = environment.read_environment(grasp_run)
    assert recorded is not None and set(environment.LABELS) <= set(recorded)
    assert recorded["numpy"] == numpy.__version__ and recorded["kamlog_version"] and recorded["cpu"]
    set_here = {name for name in environment.BLAS_VARIABLES if name in os.environ}
    assert {name for name in environment.BLAS_VARIABLES if name in recorded} == set_here
    assert recorded == read(grasp_run).metadata[environment.RECORD]
    assert environment.differences(recorded, environment.environment()) == "the same"
    # never in a payload: payloads compare across machines
    for _, payload, _ in iter_messages(grasp_run):
        assert "numpy_blas_kernel" not in orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY).decode()


def test_a_changed_proposal_coordinate_is_named_with_its_channel_iteration_and_both_values(grasp_run, tmp_path):
    def nudge(values):
        return [*values[:2], values[2] + 2**-30, *values[3:]]

    changed = _tampered(grasp_run, tmp_path / "changed.mcap", "/sampler/proposal", 4, "proposed", nudge)
    d = first_difference(grasp_run, changed)
    assert d is not None and (d.channel, d.iteration, d.field) == ("/sampler/proposal", 4, "proposed[2]")
    assert d.b == d.a + 2**-30
    done = kamlog_cli("verify", str(changed))
    assert done.returncode == 1 and done.stderr == "" and len(done.stdout.splitlines()) == 1
    assert done.stdout.startswith(
        f"differs: /sampler/proposal iteration 4 (message {d.index}), field proposed[2]: "
        f"recorded {d.b!r}, rerun {d.a!r}; environment: "
    )


def test_a_changed_scalar_field_is_named(grasp_run, tmp_path):
    u = next(p["u"] for t, p, _ in iter_messages(grasp_run, ["/sampler/acceptance"]) if p["iteration"] == 7)
    changed = _tampered(grasp_run, tmp_path / "changed.mcap", "/sampler/acceptance", 7, "u", lambda v: v + 2**-40)
    verdict = verify(changed)
    d = verdict.difference
    assert d is not None and (d.channel, d.iteration, d.field) == ("/sampler/acceptance", 7, "u")
    assert (d.a, d.b) == (u + 2**-40, u) and not verdict.identical
    assert verdict.line().endswith(f"field u: recorded {u + 2**-40!r}, rerun {u!r}; environment: the same")


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    return next((set(line.split(":", 1)[1].split()) for line in text.splitlines() if line.startswith("flags")), set())


KERNELS = {"Sandybridge": {"avx"}, "Haswell": {"avx2", "fma"}, "SkylakeX": {"avx512f"}}
"""OpenBLAS kernels and the CPU flags each needs (a kernel above the CPU crashes)."""


def _another_kernel() -> str:
    """An OpenBLAS kernel this CPU runs that is neither this process's kernel nor its OPENBLAS_CORETYPE."""
    here = environment.environment()
    if not here["numpy_blas"].startswith("openblas"):
        pytest.skip(f"numpy's BLAS is {here['numpy_blas'] or 'unknown'}, not OpenBLAS")
    flags = _cpu_flags()
    for kernel, needs in KERNELS.items():
        if needs <= flags and kernel not in (here["numpy_blas_kernel"], os.environ.get("OPENBLAS_CORETYPE")):
            return kernel
    pytest.skip("this CPU runs no OpenBLAS kernel other than this process's")


def test_verify_names_the_blas_kernel_variable_a_recording_was_made_under(tmp_path):
    kernel, here = _another_kernel(), os.environ.get("OPENBLAS_CORETYPE") or "(none)"
    out = tmp_path / "other_kernel.mcap"
    made = kamlog_cli(
        "run", "-q", "--target", "gaussian", "--sampler", "rw", "--iterations", "40", "--burn-in", "0",
        "--rng-seed", "5", "-o", str(out), env=dict(os.environ, OPENBLAS_CORETYPE=kernel),
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    recorded = environment.read_environment(out)
    assert recorded is not None and (recorded["OPENBLAS_CORETYPE"], recorded["numpy_blas_kernel"]) == (kernel, kernel)
    # Verified in this process's environment: the same payloads (an RW run does not pass through the
    # kernels' differing paths), and the line says in which way the environment differed.
    done = kamlog_cli("verify", str(out))
    assert (done.returncode, done.stderr, len(done.stdout.splitlines())) == (0, "", 1)
    assert done.stdout.startswith("identical; environment: ") and f"OPENBLAS_CORETYPE {kernel} -> {here}" in done.stdout
    changed = _tampered(out, tmp_path / "changed.mcap", "/sampler/temperature", 30, "temperature", lambda t: t / 2)
    done = kamlog_cli("verify", str(changed))
    assert done.returncode == 1 and done.stdout.startswith("differs: /sampler/temperature iteration 30 ")
    assert f"; environment: numpy blas kernel {kernel} -> " in done.stdout
    assert f"OPENBLAS_CORETYPE {kernel} -> {here}" in done.stdout


def _gaussian(tmp_path: Path, name: str, **changes) -> Path:
    config = RunConfig(target="gaussian", iterations=40, burn_in=20, rng_seed=9, initial_history_size=200, **changes)
    return run(config, tmp_path / name).path


def _in_process(*args: str) -> subprocess.CompletedProcess:
    """``kamlog *args`` called in this process (no interpreter start-up), as a finished process."""
    result = CliRunner().invoke(app, list(args))
    return subprocess.CompletedProcess(args, result.exit_code, result.stdout, result.stderr)


def _one_error_line(done, *phrases: str) -> str:
    """The one stderr line of a refused command (exit code 2, nothing on stdout), holding every phrase."""
    lines = done.stderr.splitlines()
    assert (done.returncode, done.stdout, len(lines)) == (2, "", 1), done.stderr
    assert lines[0].startswith("kamlog: error: ") and "Traceback" not in done.stderr
    assert all(phrase in lines[0] for phrase in phrases), lines[0]
    return lines[0]


def test_a_moved_prior_run_is_refused_in_one_line_and_found_with_prior(tmp_path):
    source = _gaussian(tmp_path, "source.mcap")
    seeded = _gaussian(tmp_path, "seeded.mcap", prior=str(source))
    moved = shutil.move(source, tmp_path / "elsewhere.mcap")
    _one_error_line(_in_process("verify", str(seeded)), str(source), "no such file", "--prior PATH")
    done = _in_process("verify", str(seeded), "--prior", str(moved))
    assert (done.returncode, done.stdout) == (0, "identical\n"), done.stderr  # the rerun records the recorded path
    _one_error_line(_in_process("verify", str(seeded), "--prior", str(tmp_path / "no.mcap")), "no.mcap", "no such file")


def test_a_moved_seed_file_is_refused_in_one_line_and_found_with_seed_file(tmp_path):
    _, seed = seed_from(_gaussian(tmp_path, "source.mcap"), "chain", tmp_path / "c.seed.mcap")
    seeded = _gaussian(tmp_path, "seeded.mcap", prior=str(seed))
    moved = shutil.move(seed, tmp_path / "moved.seed.mcap")
    _one_error_line(_in_process("verify", str(seeded)), str(seed), "--seed-file PATH")
    done = _in_process("verify", str(seeded), "--seed-file", str(moved))
    assert (done.returncode, done.stdout) == (0, "identical\n"), done.stderr
    both = _in_process("verify", str(seeded), "--seed-file", str(moved), "--prior", str(moved))
    _one_error_line(both, "--prior and --seed-file")


def test_a_prior_given_for_a_random_initial_history_is_refused(tmp_path):
    plain = _gaussian(tmp_path, "plain.mcap")
    _one_error_line(_in_process("verify", str(plain), "--prior", str(plain)), "prior is random")


def test_an_interrupted_run_is_re_executed_to_the_iteration_it_reached(tmp_path):
    config = RunConfig(target="gaussian", iterations=40, burn_in=20, rng_seed=4, initial_history_size=200)
    result = run(config, tmp_path / "stopped.mcap", stop_after=12)
    assert (result.status, result.iterations_completed) == ("interrupted", 12)
    verdict = verify(result.path)
    assert verdict.identical and verdict.iterations == 12


def test_each_chain_of_a_multichain_run_verifies(tmp_path):
    config = RunConfig(target="gaussian", iterations=30, burn_in=10, rng_seed=21, initial_history_size=200)
    outcomes = run_chains(config, 2, out=tmp_path / "c.mcap", workers=1)
    assert [verify(o.path).line() for o in outcomes] == ["identical", "identical"]


def _foreign_mcap(path: Path) -> Path:
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="", library="test")
        w.register_schema("Pose", "protobuf", b"\x00\x01")
        w.finish()
    return path


def test_truncated_damaged_and_other_files_are_refused_in_one_line(grasp_run, tmp_path):
    data = bytearray(grasp_run.read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside a chunk
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    (tmp_path / "notes.mcap").write_text("iteration,feasible\n1,true\n")
    _, seed = seed_from(grasp_run, "chain", tmp_path / "c.seed.mcap")
    cases = {
        cut(grasp_run, tmp_path / "cut.mcap", 0.6): r"truncated \(the run was killed",
        tmp_path / "bad.mcap": "damaged: .*verify needs an undamaged recording",
        tmp_path / "none.mcap": "no such recording",
        tmp_path / "notes.mcap": "not an MCAP file",
        _foreign_mcap(tmp_path / "foreign.mcap"): "an MCAP file not written by kamlog",
        seed: "no /run/config message: not a run recording",
    }
    for path, message in cases.items():
        with pytest.raises(KamlogError, match=message):
            verify(path)
        line = _one_error_line(_in_process("verify", str(path)), str(path))
        assert re.search(message, line), line


def test_environment_differences_in_one_line():
    now = {"numpy_blas_kernel": "Haswell", "cpu": "X", "threadpools": "[1]"}
    assert environment.differences(None, now) == "not recorded"
    assert environment.differences({**now, "threadpools": "[2]"}, now) == "the same"
    assert (
        environment.differences({**now, "numpy_blas_kernel": "Sandybridge", "cpu": ""}, now)
        == "numpy blas kernel Sandybridge -> Haswell; cpu (none) -> X"
    )
    assert (
        environment.differences({**now, "OPENBLAS_CORETYPE": "Haswell"}, now) == "OPENBLAS_CORETYPE Haswell -> (none)"
    )


def test_an_identical_rerun_elsewhere_says_what_differed():
    here = environment.environment()
    assert Verdict(Path("r.mcap"), None, here, here, 1).line() == "identical"
    assert Verdict(Path("r.mcap"), None, None, here, 1).line() == "identical; environment: not recorded"
    elsewhere = {**here, "cpu": "Other CPU"}
    assert (
        Verdict(Path("r.mcap"), None, elsewhere, here, 1).line()
        == f"identical; environment: cpu Other CPU -> {here['cpu']}"
    )
