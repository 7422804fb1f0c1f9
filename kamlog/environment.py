"""Where a run ran: kamlog's version and commit, the numeric libraries, their BLAS and its kernel, the CPU.

:func:`environment` gathers it as flat strings (what an MCAP metadata record holds); the runner writes
it into every recording as the metadata record :data:`RECORD` (``kamlog.environment``), never into a
message, so where a run ran never makes its payloads differ. :func:`read_environment` reads it back and
:func:`differences` says what differs between two of them (what ``kamlog verify`` prints). The keys:
docs/recordings.md ("Where a run ran"). The BLAS libraries, their version, OpenBLAS's kernel
(``architecture``, e.g. ``Haswell``; ``OPENBLAS_CORETYPE`` chooses another) and thread count come from
threadpoolctl. Nothing here fails: what cannot be found is an empty string.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

RECORD = "kamlog.environment"
"""The name of the MCAP metadata record that holds a run's environment."""

BLAS_VARIABLES = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "OPENBLAS_NUM_THREADS",
    "OPENBLAS_VERBOSE",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "NPY_DISABLE_CPU_FEATURES",
    "NPY_ENABLE_CPU_FEATURES",
)
"""Environment variables that change what the numeric libraries compute or with how many threads: each one
set is a key of the record, named as the variable (an unset one is no key)."""

LABELS = {
    "kamlog_version": "kamlog",
    "kamlog_commit": "kamlog commit",
    "kamlog_dirty": "kamlog uncommitted changes",
    "python": "python",
    "numpy": "numpy",
    "scipy": "scipy",
    "mujoco": "mujoco",
    "numpy_blas": "numpy blas",
    "numpy_blas_kernel": "numpy blas kernel",
    "numpy_blas_threads": "numpy blas threads",
    "scipy_blas": "scipy blas",
    "scipy_blas_kernel": "scipy blas kernel",
    "scipy_blas_threads": "scipy blas threads",
    "cpu": "cpu",
    "cpus": "cpus",
    "machine": "machine",
    "os": "os",
}
"""The keys of the record in the order :func:`differences` names them, with the words it uses (then the
variables of :data:`BLAS_VARIABLES`, by their names)."""

GIT_SECONDS = 2.0
"""How long the git calls may take before the commit is left empty."""


def _version(module: str) -> str:
    loaded = sys.modules.get(module)
    version = getattr(loaded, "__version__", None)
    if isinstance(version, str):
        return version
    try:
        return importlib.metadata.version(module)
    except importlib.metadata.PackageNotFoundError:
        return ""


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=GIT_SECONDS, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def git_state(root: Path | None = None) -> tuple[str, str]:
    """``(commit, dirty)`` of the git checkout kamlog runs from: ``("", "")`` when it is none (an
    installed package) or git is absent; ``dirty`` is ``"true"`` when tracked files differ from it."""
    root = Path(__file__).resolve().parent.parent if root is None else root
    if not (root / ".git").exists():
        return "", ""
    commit = _git(root, "rev-parse", "HEAD")
    if not commit:
        return "", ""
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    dirty = "" if status is None else "true" if status.strip() else "false"
    return commit.strip(), dirty


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else ``platform.processor()``."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor()


def _blas_of(package: str, pools: list[dict]) -> dict | None:
    """The BLAS library a package loaded: the one inside its wheel's folders, or the only one loaded."""
    blas = [p for p in pools if p.get("user_api") == "blas"]
    own = [p for p in blas if f"{os.sep}{package}" in str(p.get("filepath", ""))]
    if own:
        return own[0]
    return blas[0] if len(blas) == 1 else None


def blas_pools() -> list[dict]:
    """threadpoolctl's view of the BLAS and OpenMP libraries loaded (numpy's and scipy's BLAS loaded first)."""
    import numpy  # noqa: F401  - its BLAS is loaded with it
    import scipy.linalg.lapack  # noqa: F401  - scipy's BLAS, which the Kameleon proposal uses
    import threadpoolctl

    try:
        return [dict(p) for p in threadpoolctl.threadpool_info()]
    except Exception:  # a library threadpoolctl cannot query: the record says nothing of BLAS
        return []


def environment() -> dict[str, str]:
    """Where this process runs, as the flat strings of the ``kamlog.environment`` record (keys: :data:`LABELS`,
    the variables of :data:`BLAS_VARIABLES` that are set, and ``threadpools``, the JSON of every library
    threadpoolctl lists)."""
    from kamlog import __version__

    commit, dirty = git_state()
    pools = blas_pools()
    found = {
        "kamlog_version": __version__,
        "kamlog_commit": commit,
        "kamlog_dirty": dirty,
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "mujoco": _version("mujoco"),
    }
    for package in ("numpy", "scipy"):
        pool = _blas_of(package, pools) or {}
        found[f"{package}_blas"] = " ".join(str(pool[k]) for k in ("internal_api", "version") if pool.get(k))
        found[f"{package}_blas_kernel"] = str(pool.get("architecture") or "")
        found[f"{package}_blas_threads"] = str(pool.get("num_threads") or "")
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - no sched_getaffinity (macOS)
        cpus = os.cpu_count() or 0
    found.update({name: os.environ[name] for name in BLAS_VARIABLES if name in os.environ})
    found.update(
        cpu=cpu_model(),
        cpus=str(cpus),
        machine=platform.machine(),
        os=platform.platform(),
        threadpools=json.dumps(pools, sort_keys=True),
    )
    return found


def read_environment(path: str | os.PathLike) -> dict[str, str] | None:
    """The ``kamlog.environment`` record of a recording; None for a recording made before it was recorded.

    Raises:
        RecordingError: the file cannot be read as a kamlog recording (the reader's one line).
    """
    from kamlog.recording.reader import scan

    return scan(path, set()).metadata.get(RECORD)


def differences(recorded: Mapping[str, str] | None, current: Mapping[str, str]) -> str:
    """What differs between two environments, in one line: ``numpy blas kernel Haswell -> Sandybridge; ...``.

    ``"the same"`` when nothing listed in :data:`LABELS` or :data:`BLAS_VARIABLES` differs (``(none)``
    stands for a value not recorded or a variable not set); for a recording without the record: ``"not recorded"``.
    """
    if recorded is None:
        return "not recorded"
    named = {**LABELS, **{name: name for name in BLAS_VARIABLES}}
    changes = [
        f"{label} {recorded.get(key) or '(none)'} -> {current.get(key) or '(none)'}"
        for key, label in named.items()
        if (recorded.get(key) or "") != (current.get(key) or "")
    ]
    return "; ".join(changes) if changes else "the same"
