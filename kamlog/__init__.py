"""kamlog: a logged experiment recorder and offline analysis workbench for grasp learning by
kernel adaptive MCMC (Zech, Xiong, Piater, "Active and Transfer Learning of Grasps by Kernel
Adaptive MCMC").

Public API (importable from notebooks):
    kamlog.RunConfig            run configuration (Table I defaults)
    kamlog.sampler.sample       run RW or Kameleon on any log density on R^d
    kamlog.read(path)           a recording as one polars DataFrame per channel

What lives where (docs/architecture.md has the map): ``sampler/`` (RW, Kameleon, annealing, the chain),
``sim/`` (the SDH in MuJoCo, objects, rims, grasp execution, ε), ``recording`` (MCAP: schemas, writer,
reader, frames), ``analysis/`` (stats, replay, the reproduction grid), ``runner`` (one recorded run),
``seeds`` (priors and seed files), ``config`` (Table I defaults), ``evaluation`` (the Target protocol),
``errors`` (``KamlogError``, the one error type at the boundary), ``cli`` (the thin typer layer).
"""

__version__ = "0.1.0"

import os
from typing import TYPE_CHECKING

from kamlog.config import RunConfig
from kamlog.errors import KamlogError, RecordingError

if TYPE_CHECKING:  # the recording module (and polars) load on the first read, not on `import kamlog`
    from kamlog.recording import Recording


def read(path: str | os.PathLike[str]) -> "Recording":
    """Read a recording into ``{topic: polars.DataFrame}`` (see ``kamlog.recording.read``)."""
    from kamlog.recording import read as _read

    return _read(path)


__all__ = ["KamlogError", "RecordingError", "RunConfig", "__version__", "read"]
