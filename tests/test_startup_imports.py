"""A plain ``kamlog run`` imports only what a run uses (issue 22): a run writes a recording, so it loads
no frame library (polars), no viewer (rerun, matplotlib), no cluster (ray), no mesh library for a cached
catalogue object (trimesh), no OpenGL (glfw) and no recording reader."""

from __future__ import annotations

import json
import subprocess
import sys

from kamlog.sim import objects

NOT_ON_THE_RUN_PATH = ("polars", "rerun", "matplotlib", "ray", "trimesh", "glfw", "kamlog.recording.reader")

# The command line called in-process, as `kamlog run` calls it, then the modules it left loaded.
_PROBE = """
import json, sys
from kamlog.cli import app
try:
    app(sys.argv[2:], prog_name="kamlog")
except SystemExit as exc:
    code = exc.code
with open(sys.argv[1], "w") as f:
    json.dump({"code": code, "modules": sorted(sys.modules)}, f)
"""


def modules_after(args: list[str], tmp_path) -> tuple[object, set[str]]:
    """The exit code of ``kamlog *args`` in a fresh interpreter and the modules loaded when it ended."""
    out = tmp_path / "modules.json"
    subprocess.run([sys.executable, "-c", _PROBE, str(out), *args], cwd=tmp_path, capture_output=True, check=True)
    found = json.loads(out.read_text())
    return found["code"], set(found["modules"])


def loaded_from(modules: set[str], package: str) -> set[str]:
    return {m for m in modules if m == package or m.startswith(package + ".")}


def test_a_plain_run_imports_no_frame_viewer_cluster_or_mesh_library(tmp_path):
    objects.load_object("plate")  # a cached catalogue model, as every run after the first has (a miss imports trimesh)
    code, modules = modules_after(
        ["run", "-q", "--iterations", "10", "--burn-in", "5", "--rng-seed", "0", "-o", "x.mcap"], tmp_path
    )
    assert code == 0 and (tmp_path / "x.mcap").is_file()
    assert {"mujoco", "kamlog.sim.grasp", "kamlog.recording.writer"} <= modules  # the probe saw a real run
    assert {p: sorted(loaded_from(modules, p)) for p in NOT_ON_THE_RUN_PATH if loaded_from(modules, p)} == {}


def test_the_probe_sees_polars_when_a_command_reads_a_recording(tmp_path):
    objects.load_object("plate")
    assert modules_after(["run", "-q", "--iterations", "2", "--burn-in", "1", "-o", "x.mcap"], tmp_path)[0] == 0
    code, modules = modules_after(["stats", "x.mcap"], tmp_path)
    assert code == 0 and "polars" in modules
