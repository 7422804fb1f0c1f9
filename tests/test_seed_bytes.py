"""A seed file's message bytes are the same whichever process writes it.

A chain seed copies its source run's config. polars (2.2) hands a JSON-text column back with the keys
of a large object in an order that differs from process to process, so the copy must not keep that
order (found by the two-node Ray test: the seed files written on the cluster and locally differed).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

from kamlog.config import RunConfig
from kamlog.runner import run

WRITE = "import sys; from kamlog.seeds import seed_from; seed_from(sys.argv[1], 'chain', sys.argv[2])"


def test_a_chain_seed_written_by_three_processes_has_the_same_message_bytes(tmp_path):
    config = RunConfig(target="gaussian", iterations=100, burn_in=20, rng_seed=3, initial_history_size=300)
    source = run(config, tmp_path / "source.mcap").path
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    written = []
    for hash_seed in ("1", "2", "3"):  # three processes, each with its own hash order
        out = tmp_path / f"seed{hash_seed}.mcap"
        subprocess.run(
            [sys.executable, "-c", WRITE, str(source), str(out)],
            env={**env, "PYTHONHASHSEED": hash_seed},
            check=True,
            capture_output=True,
        )
        with open(out, "rb") as f:  # the messages as mcap's reader gives them (the file also holds its time)
            written.append([(channel.topic, message.data) for _, channel, message in make_reader(f).iter_messages()])
    assert written[0] and written[0] == written[1] == written[2]
