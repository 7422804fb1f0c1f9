"""kamlog: a logged experiment recorder and offline analysis workbench for grasp learning by kernel adaptive
MCMC (Zech, Xiong, Piater, "Active and Transfer Learning of Grasps by Kernel Adaptive MCMC").

Public API (importable from notebooks): ``kamlog.RunConfig`` (a run's configuration, Table I defaults),
``kamlog.sampler.sample`` (RW or Kameleon on any log density on R^d), ``kamlog.read(path)`` (a recording
as one polars DataFrame per channel). Every failure at the library boundary is a
:class:`~kamlog.errors.KamlogError`. The packages and modules, and what lives where: docs/architecture.md.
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
