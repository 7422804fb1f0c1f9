"""The channel schemas are found by an installed (non-editable) kamlog, not only from the repository.

Builds the wheel from this checkout with the project's own build backend (hatchling, no network),
installs it into a scratch ``--target`` folder and imports kamlog from there in a fresh interpreter
whose ``sys.path`` holds only that folder and the third-party site-packages (``-I -S``: no editable
``.pth`` hook, no repository on the path).
"""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_installed_wheel_carries_and_finds_every_schema(tmp_path):
    pytest.importorskip(
        "hatchling", reason="building the wheel needs hatchling (the build backend) in this environment"
    )
    schema_files = sorted(p.name for p in (REPO / "schemas").glob("*.json"))
    assert schema_files

    wheels = tmp_path / "wheels"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            str(wheels),
            str(REPO),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    (wheel,) = wheels.glob("kamlog-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        for name in schema_files:
            assert archive.read(f"kamlog/schemas/{name}") == (REPO / "schemas" / name).read_bytes(), name

    target = tmp_path / "installed"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-index",
            "--no-compile",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    site = [sysconfig.get_paths()[key] for key in ("purelib", "platlib")]
    probe = textwrap.dedent(
        f"""
        import json, sys
        stdlib = [p for p in sys.path if "python3" in p and "site-packages" not in p]
        sys.path[:] = [{str(target)!r}] + {site!r} + stdlib
        import kamlog
        from kamlog.recording import Writer, load_schemas, read, schema_dir
        path = {str(tmp_path / "run.mcap")!r}
        with Writer(path) as writer:
            writer.write("/sampler/temperature", {{"iteration": 0, "temperature": 0.5}})
        rec = read(path)
        print(json.dumps({{
            "kamlog": kamlog.__file__, "schema_dir": str(schema_dir()), "topics": sorted(load_schemas()),
            "temperature": rec["/sampler/temperature"]["temperature"].to_list(),
        }}))
        """
    )
    done = subprocess.run(
        [sys.executable, "-I", "-S", "-c", probe], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    assert Path(found["kamlog"]).is_relative_to(target)
    assert Path(found["schema_dir"]) == target / "kamlog" / "schemas"
    expected_topics = sorted(json.loads((REPO / "schemas" / n).read_text())["x-kamlog-topic"] for n in schema_files)
    assert found["topics"] == expected_topics
    assert found["temperature"] == [0.5]
