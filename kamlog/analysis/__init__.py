"""Offline analysis of kamlog recordings: statistics, seeds for transfer runs, Rerun replay, experiment grids.

The notebook API (the same functions the ``kamlog stats``, ``seed-from`` and ``replay`` commands call)::

    from kamlog.analysis import read, stats_table, summarise, layout, seed_from, replay, claims

    rec = read("recordings/plate_kameleon_b1000_np_n5000_seed1.mcap")   # {topic: polars.DataFrame}
    rec["/sim/evaluation"].filter("feasible")
    table = stats_table(["recordings/"])                # one row per run
    grasp_table(["recordings/"], top=10)                 # the distinct feasible grasps (kamlog grasps)
    to_datatree(["recordings/"])                         # the runs as ArviZ data (xarray.DataTree; arviz extra)
    summarise(table, by=["object", "configuration"])     # mean, sd, n over seeds
    layout(table, "table2")                              # the paper's Table II layout
    reasons_table(["recordings/"], by="object")          # why proposals failed, per phase (reasons_figure)
    rim_table(["recordings/"], by="object")              # rim-distance quantiles per phase (rim_figure)
    claims.claims(table)                                 # the paper's claims over seeds (module kamlog.analysis.claims)
    seed, path = seed_from(rec.path, "subsample")        # a [0, z] seed file next to the run
    replay(rec.path)                                     # run.rrd next to the recording

Modules: ``inputs`` (the recordings that files and folders name), ``run_rows`` (one row per run: the
feasible-proposal count and every other column), ``stats``
(summaries over seeds, the paper's table layouts, text and file output), ``terminal`` (tables that
fit the terminal's width), ``replay`` (a recording in
Rerun), ``experiments`` (the paper's protocol as a grid of tasks: ``kamlog reproduce``), ``executors``
(running a grid resumably: resume, scheduling, the local and inline backends), ``tasks`` (one task of a
grid: what it is, running it in a worker, its outcome), ``ray_backend`` (the grid on a Ray cluster),
``breakdown`` (why proposals failed and their rim distances, per phase: ``kamlog stats --view``),
``claims`` (the paper's claims tested over seeds), ``paper`` (the paper's published numbers and our
tables beside them), ``outputs`` (output files written whole, never overwritten silently),
``grasps`` (the distinct feasible grasps: the clustering behind ``kamlog grasps`` and ``distinct_feasible``),
``datatree`` (runs as ArviZ data), ``report`` (one self-contained HTML page of a folder of runs).
Seeds for transfer runs live in :mod:`kamlog.seeds`, reading in :mod:`kamlog.recording`.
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
