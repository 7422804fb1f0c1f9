"""One row per evaluation of a run: its phase, reason, acceptance and rim distances (the rows of
:func:`kamlog.analysis.breakdown.evaluation_frame`).

:func:`run_evaluations` reads them from a recording (or takes one already read); :func:`messages_evaluations`
builds them from a run's raw messages as :func:`kamlog.analysis.run_rows.stats_table` hands them to ``each=``,
parsing only the fields it uses (``kamlog report`` reads each recording once). The rim distance d of a pose is
that of its position to the nearest of the object's rim points (null without rims).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import polars as pl

from kamlog.channels import ACCEPTANCE, EVALUATION, OBJECT_MODEL, PROPOSAL

EVALUATION_FRAME: dict[Any, Any] = {  # Any keys: polars wants a Mapping over its selector types
    "path": pl.String,
    "iteration": pl.Int64,
    "phase": pl.String,
    "reason": pl.String,
    "accepted": pl.Boolean,
    "proposal_rim_distance": pl.Float64,
    "state_rim_distance": pl.Float64,
}
"""The columns of a run's evaluation rows."""


def _rim_distances(rim_points: np.ndarray | None, poses: Sequence | pl.Series) -> np.ndarray:
    """d for each pose (its first three entries, a position), NaN when there are no rims or no pose."""
    out = np.full(len(poses), np.nan)
    if rim_points is None or len(rim_points) == 0 or len(poses) == 0:
        return out
    from scipy.spatial import cKDTree

    valid = np.array([p is not None and len(p) >= 3 for p in poses])
    if valid.any():
        positions = np.array([p[:3] for p, ok in zip(poses, valid, strict=True) if ok], dtype=float)
        out[valid] = cKDTree(np.asarray(rim_points, dtype=float)).query(positions)[0]
    return out


EVALUATION_TOPICS = (OBJECT_MODEL.topic, EVALUATION.topic, PROPOSAL.topic, ACCEPTANCE.topic)
"""The channels :func:`run_evaluations` reads."""


def run_evaluations(path: str, burn_in: int, rec=None) -> pl.DataFrame:
    """The per-evaluation rows of one recording (:func:`kamlog.analysis.breakdown.evaluation_frame`) without
    the run's labels; ``rec``: the recording already read (with :data:`EVALUATION_TOPICS`), else read here."""
    from kamlog.recording import read

    rec = rec if rec is not None else read(path, topics=list(EVALUATION_TOPICS))
    model = rec.get(OBJECT_MODEL.topic)
    rims = None
    if model is not None and model.height and "rim_points" in model.columns and model["rim_points"][0] is not None:
        rims = np.array(model["rim_points"][0].to_list(), dtype=float).reshape(-1, 3)
    return _rows(path, burn_in, rims, rec.get(EVALUATION.topic), rec.get(PROPOSAL.topic), rec.get(ACCEPTANCE.topic))


def messages_evaluations(path: str, burn_in: int, messages: dict[str, list]) -> pl.DataFrame:
    """:func:`run_evaluations` from a run's raw messages (JSON bytes by topic, with at least
    :data:`EVALUATION_TOPICS`), as :func:`kamlog.analysis.run_rows.stats_table` passes them to ``each``:
    only the fields used are parsed, and the file is not read again."""
    import orjson

    from kamlog.analysis.inputs import messages_frame

    model = messages.get(OBJECT_MODEL.topic) or []
    head = orjson.loads(model[0]) if model and isinstance(model[0], (bytes, bytearray)) else (model or [None])[0]
    rims = None
    if isinstance(head, dict) and head.get("rim_points"):
        rims = np.array(head["rim_points"], dtype=float).reshape(-1, 3)
    floats = pl.List(pl.Float64)
    ev = messages_frame(messages.get(EVALUATION.topic, []), {"iteration": pl.Int64, "reason": pl.String})
    proposals = messages_frame(messages.get(PROPOSAL.topic, []), {"iteration": pl.Int64, "proposed": floats})
    acceptance = messages_frame(
        messages.get(ACCEPTANCE.topic, []), {"iteration": pl.Int64, "accepted": pl.Boolean, "current": floats}
    )
    return _rows(path, burn_in, rims, ev, proposals, acceptance)


def _rows(path, burn_in: int, rims, ev, proposals, acceptance) -> pl.DataFrame:
    if ev is None or ev.is_empty():
        return pl.DataFrame(schema=EVALUATION_FRAME)
    ev = ev.select("iteration", "reason")
    proposal = pl.DataFrame(schema={"iteration": pl.Int64, "proposal_rim_distance": pl.Float64})
    if proposals is not None and proposals.height:
        proposal = pl.DataFrame(
            {
                "iteration": proposals["iteration"],
                "proposal_rim_distance": _rim_distances(rims, proposals["proposed"].to_list()),
            }
        )
    state = pl.DataFrame(schema={"iteration": pl.Int64, "accepted": pl.Boolean, "state_rim_distance": pl.Float64})
    if acceptance is not None and acceptance.height:
        state = pl.DataFrame(
            {
                "iteration": acceptance["iteration"],
                "accepted": acceptance["accepted"],
                "state_rim_distance": _rim_distances(rims, acceptance["current"].to_list()),
            }
        )
    return (
        ev.join(proposal, on="iteration", how="left")
        .join(state, on="iteration", how="left")
        .with_columns(
            pl.lit(str(path)).alias("path"),
            pl.when(pl.col("iteration") < burn_in).then(pl.lit("burn_in")).otherwise(pl.lit("sampling")).alias("phase"),
            pl.col("proposal_rim_distance").fill_nan(None),
            pl.col("state_rim_distance").fill_nan(None),
        )
        .select(list(EVALUATION_FRAME))
        .cast(EVALUATION_FRAME)
    )
