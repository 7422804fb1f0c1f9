"""Invariants of docs/architecture.md that a test can hold: the sampler knows nothing of MuJoCo."""

from __future__ import annotations

import subprocess
import sys


def _modules_loaded_by(statement: str) -> set[str]:
    code = f"import sys; {statement}; print('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_the_sampler_loads_neither_mujoco_nor_the_simulator():
    loaded = _modules_loaded_by("import kamlog.sampler, kamlog.sampler.targets; from kamlog.sampler import sample")
    assert "kamlog.sampler.chain" in loaded  # the check looks at a real import
    assert not {m for m in loaded if m == "mujoco" or m.startswith(("mujoco.", "kamlog.sim"))}


def test_the_check_sees_an_import_of_the_simulator():
    assert "mujoco" in _modules_loaded_by("import kamlog.sim.scene")
