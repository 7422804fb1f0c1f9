"""A live view's process starts at the run's priority and yields to the run once it shows the run."""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

import pytest

from kamlog.config import RunConfig
from kamlog.runner import run
from kamlog.views.live import ProcessView
from kamlog.views.live.process import VIEW_NICENESS

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread niceness is Linux's")


def test_the_view_process_starts_at_the_runs_priority_then_yields(tmp_path, monkeypatch):
    # At niceness 10 from its first instruction, the view's start (Python, rerun, the scene) took 15-40 s
    # on a busy machine: the first picture came after most of the run.
    import live_factories

    here = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH")) if p))
    lines = tmp_path / "niceness.txt"
    view = ProcessView(functools.partial(live_factories.niceness, str(lines)), "niceness probe")

    def halfway(done, tally, temperature) -> None:
        # Iterations come in 32s: at 1504 the view has them all; the rest waits for its first batch.
        deadline = time.monotonic() + 120
        while done == 1504 and "send" not in (lines.read_text() if lines.exists() else ""):
            assert time.monotonic() < deadline, "the view drew no batch"
            time.sleep(0.05)

    config = RunConfig(target="gaussian", sampler="rw", iterations=3000, burn_in=0, rng_seed=2)
    run(config, tmp_path / "run.mcap", view=view, progress=halfway)
    assert view.join(60) and not view.failed
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    seen = [line.split() for line in lines.read_text().splitlines()]
    assert seen[0] == ["start", str(ours)]
    assert seen[1] == ["send", str(ours)]  # the first batch too: the viewer shows the run's start
    assert len(seen) > 2, "one batch only: nothing to see after it"
    assert seen[-1] == ["send", str(min(19, ours + VIEW_NICENESS))]
