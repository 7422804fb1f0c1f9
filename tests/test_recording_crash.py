"""A crashed run stays readable: SIGKILL mid-run, files cut mid-chunk, files without a footer."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from kamlog.recording import Writer, iter_messages, read

# The child process and the tests build the same payloads from the message index alone.
PAYLOADS = textwrap.dedent(
    """
    def payload(k):
        j = k // 2
        if k % 2 == 0:
            return "/sampler/acceptance", {
                "iteration": j, "log_alpha": float("-inf") if j % 5 == 0 else -1.0 / (j + 1), "u": (j % 97) / 97,
                "accepted": j % 3 == 0, "current": [j * 1e-3 + i for i in range(7)],
                "log_density": float("-inf") if j % 11 == 0 else float(j),
            }
        return "/sampler/temperature", {"iteration": j, "temperature": 1.0 / (1 + j)}
    """
)
namespace: dict = {}
exec(PAYLOADS, namespace)
payload = namespace["payload"]

CHILD = PAYLOADS + textwrap.dedent(
    """
    import os, sys
    from kamlog.recording import Writer

    path, side = sys.argv[1], sys.argv[2]
    with Writer(path, flush_interval=0.01, metadata={"run_config": {"seed": "3"}}) as writer:
        reported = k = 0
        while True:
            topic, message = payload(k)
            writer.write(topic, message, sequence=k)
            k += 1
            if writer.flushed_messages != reported:
                # after each flush, tell the parent how many messages are on disk (atomic replace)
                reported = writer.flushed_messages
                with open(side + ".tmp", "w") as f:
                    f.write(str(reported))
                os.replace(side + ".tmp", side)
    """
)


def expected(n: int) -> list[tuple[str, dict]]:
    return [payload(k) for k in range(n)]


def test_sigkill_mid_run_keeps_every_flushed_message(tmp_path):
    path, side = tmp_path / "run.mcap", tmp_path / "flushed.txt"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    child = subprocess.Popen([sys.executable, str(script), str(path), str(side)], stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and child.poll() is None:
            if side.exists() and int(side.read_text() or 0) >= 20_000:
                break
            time.sleep(0.02)
        assert child.poll() is None, child.stderr.read().decode()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    flushed = int(side.read_text())  # read after the kill: the last count the child reported
    assert flushed >= 20_000
    rec = read(path)
    assert rec.truncated is True
    assert rec.metadata == {"run_config": {"seed": "3"}}
    back = [(t, p) for t, p, _ in iter_messages(path)]
    assert len(back) >= flushed
    assert back == expected(len(back))  # everything read is the exact prefix, −inf included
    assert len(rec["/sampler/acceptance"]) + len(rec["/sampler/temperature"]) == len(back)
    assert rec["/sampler/acceptance"]["log_alpha"].to_list() == [
        p["log_alpha"] for t, p in back if t == "/sampler/acceptance"
    ]


def chunked_file(path: Path, messages: int = 3000, per_chunk: int = 500) -> list[tuple[int, int]]:
    """A finished recording with one chunk per ``per_chunk`` messages; returns (offset, length) of each chunk."""
    with Writer(path, flush_interval=3600) as writer:
        for k in range(messages):
            writer.write(*payload(k), log_time_ns=k)
            if (k + 1) % per_chunk == 0:
                writer.flush()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes]


@pytest.mark.parametrize("chunk", [0, 2, 5])
def test_cut_mid_chunk_reads_the_prefix(tmp_path, chunk):
    path = tmp_path / "run.mcap"
    chunks = chunked_file(path)
    assert len(chunks) == 6
    offset, length = chunks[chunk]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: offset + length // 2])
    rec = read(cut)
    assert rec.truncated is True
    back = [(t, p) for t, p, _ in iter_messages(cut)]
    assert back == expected(500 * chunk)
    assert sum(len(f) for f in rec.values()) == 500 * chunk


def test_file_without_summary_or_footer(tmp_path):
    path = tmp_path / "run.mcap"
    chunks = chunked_file(path)
    data = path.read_bytes()
    last_end = chunks[-1][0] + chunks[-1][1]
    for name, size in [("no-footer", len(data) - 10), ("no-summary", last_end + 200), ("at-chunk-end", last_end)]:
        cut = tmp_path / f"{name}.mcap"
        cut.write_bytes(data[:size])
        rec = read(cut)
        assert rec.truncated is True, name
        assert [(t, p) for t, p, _ in iter_messages(cut)] == expected(3000), name


def test_unfinished_writer_file_is_readable(tmp_path):
    """A snapshot of a file that a live writer has flushed but not finished (no DataEnd, no footer)."""
    path = tmp_path / "live.mcap"
    writer = Writer(path, flush_interval=3600, metadata={"run_config": {"seed": "1"}})
    snapshot = tmp_path / "snapshot.mcap"
    shutil.copy(path, snapshot)  # header and metadata only, before the first chunk
    rec = read(snapshot)
    assert rec.truncated is True and rec.metadata == {"run_config": {"seed": "1"}} and len(rec) == 0
    for k in range(1200):
        writer.write(*payload(k))
    writer.flush()
    writer.write(*payload(1200))  # in the open chunk: not on disk yet
    shutil.copy(path, snapshot)
    writer.finish()
    rec = read(snapshot)
    assert rec.truncated is True
    assert [(t, p) for t, p, _ in iter_messages(snapshot)] == expected(1200)
    assert read(path).truncated is False
    assert [(t, p) for t, p, _ in iter_messages(path)] == expected(1201)


@pytest.mark.parametrize("into", ["between indexes", "second index head", "second index"])
def test_cut_inside_a_chunks_message_index_is_a_truncation(tmp_path, into):
    # A run killed while the writer appends a chunk's MessageIndex records: the chunk itself is whole.
    path = tmp_path / "run.mcap"
    offset, length = chunked_file(path)[2]
    data = path.read_bytes()
    first = offset + length  # one MessageIndex record per channel follows the chunk
    second = first + 9 + int.from_bytes(data[first + 1 : first + 9], "little")
    size = {"between indexes": second, "second index head": second + 5, "second index": second + 20}[into]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:size])
    rec = read(cut)
    assert (rec.truncated, rec.damaged) == (True, False), rec.describe_damage()
    assert [(t, p) for t, p, _ in iter_messages(cut)] == expected(1500)
