"""Offline analysis of kamlog recordings: statistics, seeds for transfer runs, Rerun replay, experiment grids.

Provides the notebook API that ``kamlog stats``, ``grasps``, ``seed-from`` and ``replay`` call the same way:
``read``, ``stats_table``, ``run_row``, ``summarise``, ``layout``, ``format_table``, ``grasp_table``,
``to_datatree``, ``reasons_table``/``rim_table`` (and their figures), ``seed_from``, ``replay``; the claims
are the module :mod:`kamlog.analysis.claims`. Inputs are recording files or folders (searched recursively)
or polars frames, never a run's memory; every failure is a ``KamlogError``. The worked example and the
map of the submodules are in docs/analysis.md.
"""

from kamlog.analysis.breakdown import evaluation_frame, reasons_figure, reasons_table, rim_figure, rim_table
from kamlog.analysis.datatree import to_datatree
from kamlog.analysis.grasps import grasps as grasp_table
from kamlog.analysis.replay import log_recording, replay
from kamlog.analysis.run_rows import run_row, stats_table
from kamlog.analysis.stats import format_table, layout, summarise
from kamlog.recording import iter_messages, read
from kamlog.seeds import extract_seed, read_seed, seed_from, write_seed

__all__ = [
    "evaluation_frame",
    "extract_seed",
    "format_table",
    "grasp_table",
    "iter_messages",
    "layout",
    "log_recording",
    "read",
    "read_seed",
    "reasons_figure",
    "reasons_table",
    "replay",
    "rim_figure",
    "rim_table",
    "run_row",
    "seed_from",
    "stats_table",
    "summarise",
    "to_datatree",
    "write_seed",
]
