"""kamlog.channels: one declaration per channel, matching schemas/, and no topic spelled anywhere else."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import orjson
import pytest

from kamlog import channels
from kamlog.config import RunConfig
from kamlog.evaluation import Contact, Evaluation
from kamlog.recording import schema_dir
from kamlog.runner import run

PACKAGE = Path(channels.__file__).resolve().parent


def test_every_schema_file_is_one_channel_of_the_same_topic():
    files = sorted(p.name for p in schema_dir().glob("*.json"))
    assert sorted(c.schema_file for c in channels.ALL) == files
    for channel in channels.ALL:
        schema = orjson.loads((schema_dir() / channel.schema_file).read_bytes())
        assert schema["x-kamlog-topic"] == channel.topic, channel.schema_file
        assert channel.schema() == schema


def _roots() -> set[str]:
    topics = [c.topic for c in channels.ALL] + list(channels.FOXGLOVE_TOPICS)
    return {t.split("/")[1] for t in topics}


def _code_strings(tree: ast.AST):
    """Every string constant that is code, not documentation (a bare string statement is a docstring)."""
    docs = {
        id(node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)
    }
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):  # an f-string, its fields as "{}" (a field may continue a word)
            docs.update(id(part) for part in node.values)
            yield node.lineno, "".join(p.value if isinstance(p, ast.Constant) else "{}" for p in node.values)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def topic_literals(root: Path) -> list[str]:
    """``file:line: text`` of each string in ``root``'s modules (bar kamlog/channels.py) naming a topic."""
    pattern = re.compile(r"(?<![\w.])/(?:" + "|".join(sorted(_roots())) + r")(?![\w{-])")
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.resolve() == Path(channels.__file__).resolve():
            continue
        for line, text in _code_strings(ast.parse(path.read_text(), str(path))):
            if pattern.search(text):
                found.append(f"{path.relative_to(root.parent)}:{line}: {text!r}")
    return found


def test_no_topic_literal_outside_the_channels_module():
    assert {"run", "sampler", "sim", "seed", "chain", "object", "scene", "poses", "series", "tf"} <= _roots()
    assert topic_literals(PACKAGE) == []


def test_the_literal_check_sees_topics_in_strings_and_f_strings(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "m.py").write_text(
        '"""Docs may name /run/config."""\n'
        'A = "/sim/evaluation"\n'
        'B = f"{A}: no /run/summary here"\n'
        'C = "kamlog/sim/assets, /tmp/x, /runner"\n'
        'D = "/tf"\n'
        'E = f"tasks/{A}/seed{B}"\n'
    )
    assert [hit.split(":")[1] for hit in topic_literals(package)] == ["2", "3", "5"]


@pytest.mark.parametrize(
    "config",
    [
        RunConfig(target="banana", iterations=30, burn_in=10, rng_seed=3),
        RunConfig(object="plate", iterations=20, burn_in=5, rng_seed=3),
    ],
    ids=["banana", "plate"],
)
def test_each_builder_writes_exactly_its_schema_properties(config):
    """The builders and the schema files are two declarations of one payload: they must agree key for key."""
    written = run(config, sink="memory", overlap_quality=False).sink.messages
    by_topic = {c.topic: c for c in channels.ALL}
    seen = set()
    for topic, payload in written:
        assert topic in channels.RUN_TOPICS
        assert list(payload) == list(by_topic[topic].schema()["properties"]), topic
        seen.add(topic)
    # A short run need not simulate any evaluation (most proposals fail before physics): contacts below.
    expected = set(channels.RUN_TOPICS) - {channels.CONTACTS.topic}
    if config.target != "grasp":
        expected.discard(channels.OBJECT_MODEL.topic)
    assert seen - {channels.CONTACTS.topic} == expected


def test_the_contacts_builder_writes_its_schema_properties():
    contact = Contact("thumb", "distal", (0.0, 0.1, 0.0), (0.0, -1.0, 0.0), 2.0, 0.5, 0.001)
    payload = channels.CONTACTS.build(7, Evaluation(log_density=0.0, contacts=(contact,), simulated=True))
    assert list(payload) == list(channels.CONTACTS.schema()["properties"])
    assert list(payload["contacts"][0]) == list(
        channels.CONTACTS.schema()["properties"]["contacts"]["items"]["properties"]
    )
