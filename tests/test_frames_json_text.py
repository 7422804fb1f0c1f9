"""A JSON-text column (an object the schema gives no fixed shape) reads back as the writer wrote it.

polars (2.2) re-serialises such an object with its keys in an order of its own once it has more than a
few of them, and the order differs from process to process; ``kamlog.read`` restores the writer's. The
reference is the recording decoded by mcap's own reader and Python's ``json``, which keep the order.
"""

from __future__ import annotations

import json

from mcap.reader import make_reader

from kamlog import read
from kamlog.config import RunConfig
from kamlog.runner import run


def written_payload(path, topic):
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=[topic]):
            return json.loads(message.data)
    raise AssertionError(f"{path} has no {topic}")


def test_the_run_config_reads_back_with_its_keys_in_the_order_they_were_written(tmp_path):
    config = RunConfig(target="gaussian", iterations=20, burn_in=5, rng_seed=4, initial_history_size=300)
    path = run(config, tmp_path / "run.mcap").path
    written = written_payload(path, "/run/config")["config"]
    assert len(written) > 30  # large enough for polars to reorder it
    text = read(path)["/run/config"]["config"][0]
    assert list(json.loads(text)) == list(written)
    assert json.loads(text) == written
