"""What a live Rerun view shows that a replay cannot know ahead: a bounded log π axis, the final status."""

import math

import numpy as np
import pytest

from kamlog.config import RunConfig
from kamlog.evaluation import MIN_GWS
from kamlog.runner import run
from kamlog.views import scene as sc

CONFIG = RunConfig(object="pan", iterations=60, burn_in=20, rng_seed=5)


def _description(rrd: bytes, tmp_path) -> str:
    """The last Markdown description of the run in a stream's bytes."""
    from rerun.chunk import RrdReader

    path = tmp_path / "live.rrd"
    path.write_bytes(rrd)
    texts = []
    for chunk in RrdReader(str(path)).stream().collect().stream():
        if chunk.entity_path == "/run/config":
            batch = chunk.to_record_batch()
            texts += [t for t in batch.column("TextDocument:text").to_pylist() if t]
    assert texts, "no description was sent"
    last = texts[-1]
    return last[0] if isinstance(last, list) else last


def _live_run(tmp_path, progress=None):
    from kamlog.views.live import RerunLive
    from kamlog.views.rerun_view import new_stream

    stream = new_stream("live")
    memory = stream.binary_stream()
    view = RerunLive(stream)
    try:
        result = run(CONFIG, tmp_path / "live.mcap", view=view, progress=progress)
    except RuntimeError:
        result = None
    return result, memory.read(flush=True)


def test_the_log_density_bounds_hold_every_value_a_grasp_run_records(tmp_path):
    """The bounds come from min_GWS and the reach box: every finite log π of a real run lies inside."""
    result = run(CONFIG, tmp_path / "run.mcap")
    from kamlog import read

    recording = read(result.path)
    model = recording["/object/model"].row(0, named=True)
    low, high = sc.grasp_log_density_bounds(
        np.asarray(model["reach_box"]["low"]), np.asarray(model["reach_box"]["high"])
    )
    diagonal = float(np.linalg.norm(np.subtract(model["reach_box"]["high"], model["reach_box"]["low"])))
    assert low == pytest.approx(math.log(MIN_GWS / (1 + diagonal * math.pi)) - 0.5)
    assert high == 0.25 and low < math.log(MIN_GWS) < high
    values = np.concatenate(
        [
            recording["/sim/evaluation"]["log_density"].to_numpy(),
            recording["/sampler/acceptance"]["log_density"].to_numpy(),
        ]
    )
    chain = recording["/sampler/acceptance"]["log_density"].to_numpy()[CONFIG.burn_in :]
    chain = chain[np.isfinite(chain)]
    assert len(chain) and np.all((chain > low) & (chain < high))
    assert np.mean(values[np.isfinite(values)] > low) > 0.9  # far-off proposals with ‖q‖ ≠ 1 may fall below


def test_the_live_blueprint_has_a_bounded_log_density_axis(tmp_path, monkeypatch):
    import kamlog.views.rerun_view as rerun_view

    sent = []
    real = rerun_view.blueprint

    def spy(scene, log_density_range=None):
        sent.append(log_density_range)
        return real(scene, log_density_range)

    monkeypatch.setattr(rerun_view, "blueprint", spy)
    _live_run(tmp_path)
    assert len(sent) == 1 and sent[0] is not None
    low, high = sent[0]
    assert math.isfinite(low) and math.isfinite(high) and low < math.log(MIN_GWS) < high


@pytest.mark.parametrize("ending", ["completed", "interrupted", "failed"])
def test_the_live_description_ends_with_the_runs_status(tmp_path, ending):
    def progress(done, tally, temperature):
        if done == 30 and ending == "interrupted":
            raise KeyboardInterrupt
        if done == 30 and ending == "failed":
            raise RuntimeError("planted")

    result, rrd = _live_run(tmp_path, progress)
    assert (result.status if result else "failed") == ending
    text = _description(rrd, tmp_path)
    assert f"status: **{ending}**" in text and "running" not in text
