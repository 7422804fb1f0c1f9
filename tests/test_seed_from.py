"""`kamlog seed-from` and the transfer rows end to end on the analytic targets (real run loop, real files).

docs/cli.md, "Priors and seed files": [b, c] starts at a random element of the source chain with the whole chain as
its initial history and burn-in b; [0, z] has no burn-in, z frozen from the first iteration (the
source's z at its last burn-in iteration) and starts at z's last element.
"""

from __future__ import annotations

import numpy as np
import pytest
from grasp_like import cut, write_grasp_like
from typer.testing import CliRunner

from kamlog.analysis.run_rows import run_row
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError
from kamlog.recording import iter_messages, read, validate
from kamlog.runner import run
from kamlog.seeds import extract_seed, read_seed, seed_from, write_seed


def _source(tmp_path, target="gaussian", burn_in=100, iterations=300, rng_seed=11, **changes):
    config = RunConfig(
        target=target, iterations=iterations, burn_in=burn_in, rng_seed=rng_seed, initial_history_size=400, **changes
    )
    return run(config, tmp_path / f"{target}_b{burn_in}_{rng_seed}.mcap").path


def _raw(path, topic):
    return [payload for _, payload, _ in iter_messages(path, [topic])]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return _source(tmp_path_factory.mktemp("source"))


def test_chain_seed_holds_the_source_chain_and_its_provenance(tmp_path, source):
    seed, path = seed_from(source, "chain", tmp_path / "c.seed.mcap")
    chain = np.array([p["current"] for p in _raw(source, "/sampler/acceptance")])
    np.testing.assert_array_equal(seed.states, chain)
    back = read_seed(path)
    np.testing.assert_array_equal(back.states, chain)
    assert (back.kind, back.object, back.sampler, back.burn_in, back.iterations, back.status, back.source_run) == (
        "chain",
        "gaussian",
        "kameleon",
        100,
        300,
        "completed",
        source.stem,
    )
    assert validate(path) == 1


def test_bc_transfer_run_starts_in_the_source_chain(tmp_path, source):
    _, seed_path = seed_from(source, "chain", tmp_path / "c.seed.mcap")
    chain = np.array([p["current"] for p in _raw(source, "/sampler/acceptance")])
    # Another object (the banana target) makes it a transfer row [b, c].
    result = run(
        RunConfig(target="banana", iterations=200, burn_in=50, rng_seed=5, prior=str(seed_path)), tmp_path / "t.mcap"
    )
    initial = _raw(result.path, "/chain/initial")[0]
    np.testing.assert_array_equal(np.array(initial["states"]), chain)
    start = np.array(initial["start"])
    assert np.any(np.all(chain == start, axis=1))  # a (random) element of the source chain
    np.testing.assert_array_equal(chain[initial["start_index"]], start)
    assert _raw(result.path, "/sampler/proposal")[0]["current"] == initial["start"]
    row = run_row(result.path)
    assert (row["prior_kind"], row["configuration"], row["source_run"], row["source_object"]) == (
        "c",
        "MCMC Kameleon [50,c] iterations=200",  # a row of 5000 iterations in the paper
        source.stem,
        "gaussian",
    )
    # The same seed on the source's own object is a [b, p] row.
    same = run(
        RunConfig(target="gaussian", iterations=100, burn_in=20, rng_seed=5, prior=str(seed_path)), tmp_path / "p.mcap"
    )
    assert run_row(same.path)["prior_kind"] == "p"


def test_z_transfer_run_freezes_the_source_z_from_iteration_0_and_starts_at_its_last_element(tmp_path, source):
    _, seed_path = seed_from(source, "subsample", tmp_path / "z.seed.mcap")
    finals = [p for p in _raw(source, "/sampler/subsample") if p["kind"] == "final"]
    assert [p["iteration"] for p in finals] == [100]  # the source froze z at its first sampling iteration
    z = np.array(finals[0]["states"])
    np.testing.assert_array_equal(read_seed(seed_path).states, z)

    result = run(
        RunConfig(target="gaussian", iterations=150, burn_in=0, rng_seed=6, prior=str(seed_path)), tmp_path / "z.mcap"
    )
    subsample = _raw(result.path, "/sampler/subsample")
    assert [(p["iteration"], p["kind"]) for p in subsample] == [(0, "final")]  # no redraws ("indices") at all
    np.testing.assert_array_equal(np.array(subsample[0]["states"]), z)
    initial = _raw(result.path, "/chain/initial")[0]
    np.testing.assert_array_equal(np.array(initial["states"]), z)
    assert initial["start"] == z[-1].tolist() and initial["start_index"] == len(z) - 1
    proposals = _raw(result.path, "/sampler/proposal")
    assert proposals[0]["current"] == z[-1].tolist()
    assert {p["phase"] for p in proposals} == {"sampling"}
    assert len({(p["kernel_width"], p["nu2"]) for p in proposals}) == 1  # the proposal never adapts
    # ... and it is the source's: z with the σ and ν² it froze with (the run has no burn-in to learn them)
    assert proposals[0]["kernel_width"] == finals[0]["kernel_width"]
    assert proposals[0]["nu2"] == pytest.approx(finals[0]["nu2"], rel=1e-12)  # ν² → ν → ν² round trip
    row = run_row(result.path)
    assert (row["prior_kind"], row["configuration"], row["source_burn_in"]) == (
        "z",
        "MCMC Kameleon [0,z from 100] iterations=150",  # from a burn-in of 100: no paper row, 5000 by default
        100,
    )


def test_z_needs_a_burn_in_and_kameleon(tmp_path, source):
    no_burn = _source(tmp_path, burn_in=0, iterations=50)
    with pytest.raises(KamlogError, match="no burn-in"):
        seed_from(no_burn, "subsample", tmp_path / "a.seed.mcap")
    rw = run(
        RunConfig(target="gaussian", sampler="rw", iterations=50, burn_in=0, rng_seed=1), tmp_path / "rw.mcap"
    ).path
    with pytest.raises(KamlogError, match="rw run has no subsample"):
        seed_from(rw, "subsample", tmp_path / "b.seed.mcap")
    assert not (tmp_path / "a.seed.mcap").exists() and not (tmp_path / "b.seed.mcap").exists()
    with pytest.raises(KamlogError, match="--kind"):
        seed_from(source, "history", tmp_path / "c.seed.mcap")
    # A z seed run with a burn-in is refused by the run itself.
    _, z = seed_from(source, "subsample", tmp_path / "z.seed.mcap")
    with pytest.raises(KamlogError, match="burn-in 0"):
        run(RunConfig(target="gaussian", iterations=50, burn_in=10, prior=str(z)), tmp_path / "bad.mcap")


def test_truncated_sources(tmp_path):
    full = write_grasp_like(tmp_path / "full.mcap", iterations=300, burn_in=200, seed=2, flush_interval=0.0)
    early = cut(full, tmp_path / "early.mcap", 0.3)  # cut during burn-in: no final z
    assert read(early).truncated
    seed, _ = seed_from(early, "chain", tmp_path / "c.seed.mcap")
    chain = [p["current"] for p in _raw(early, "/sampler/acceptance")]
    assert seed.status == "truncated" and 0 < len(seed.states) == len(chain) < 300
    with pytest.raises(KamlogError, match="truncated before its burn-in"):
        seed_from(early, "subsample", tmp_path / "z.seed.mcap")
    late = cut(full, tmp_path / "late.mcap", 0.9)  # cut after the freeze: its z is usable
    seed, _ = seed_from(late, "subsample", tmp_path / "late_z.seed.mcap")
    final = next(p for p in _raw(full, "/sampler/subsample") if p["kind"] == "final")
    np.testing.assert_array_equal(seed.states, np.array(final["states"]))


def test_bad_input_writes_nothing(tmp_path, source):
    out = tmp_path / "s.seed.mcap"
    (tmp_path / "notes.mcap").write_text("hello")
    with pytest.raises(KamlogError, match="not an MCAP file"):
        seed_from(tmp_path / "notes.mcap", "chain", out)
    with pytest.raises(KamlogError, match="cannot open"):
        seed_from(tmp_path / "missing.mcap", "chain", out)
    assert not out.exists()
    seed_from(source, "chain", out)
    before = out.read_bytes()
    with pytest.raises(KamlogError, match="already exists"):
        seed_from(source, "subsample", out)
    assert out.read_bytes() == before
    with pytest.raises(KamlogError, match="seed file, not a run"):
        seed_from(out, "chain", tmp_path / "other.seed.mcap")
    with pytest.raises(KamlogError, match="is the command's source recording"):
        seed_from(source, "chain", source, force=True)
    assert read(source)["/run/summary"]["status"].to_list() == ["completed"]
    seed_from(source, "subsample", out, force=True)
    assert read_seed(out).kind == "subsample"


def test_write_seed_round_trip(tmp_path, source):
    seed = extract_seed(source, "subsample")
    back = read_seed(write_seed(seed, tmp_path / "z.seed.mcap"))
    assert back.payload().keys() == seed.payload().keys()
    np.testing.assert_array_equal(back.states, seed.states)
    assert (back.kernel_width, back.nu2, back.source_config) == (seed.kernel_width, seed.nu2, seed.source_config)


def test_cli_seed_from(tmp_path, source):
    runner = CliRunner()
    out = tmp_path / "z.seed.mcap"
    result = runner.invoke(app, ["seed-from", str(source), "--kind", "subsample", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}: subsample seed, 200 states of dimension 7" in result.stdout
    assert "object gaussian, kameleon, burn-in 100" in result.stdout
    result = runner.invoke(app, ["seed-from", str(source), "--kind", "subsample", "-o", str(out)])
    assert result.exit_code == 2 and result.stderr.strip().count("\n") == 0 and "already exists" in result.stderr
    result = runner.invoke(app, ["seed-from", str(source)])  # default: next to the run
    assert result.exit_code == 0 and (source.parent / f"{source.stem}_chain.seed.mcap").exists()
    no_burn = _source(tmp_path, burn_in=0, iterations=50)
    result = runner.invoke(app, ["seed-from", str(no_burn), "--kind", "subsample", "-o", str(tmp_path / "x.mcap")])
    assert result.exit_code == 2 and "no burn-in" in result.stderr and not (tmp_path / "x.mcap").exists()
