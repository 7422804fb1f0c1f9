"""Runs as ArviZ data: an ``xarray.DataTree`` with one chain per run (``kamlog stats --format netcdf``).

:func:`to_datatree` builds, with ``arviz_base.from_dict``, the groups ``posterior`` (dims chain = run,
draw = iteration: the chain's state after each iteration as the pose ``x y z qw qx qy qz`` with w ≥ 0,
or ``x`` for an analytic target, and ``log_pi``) and ``sample_stats`` (the proposal's ``accepted``,
``log_alpha``, ``temperature``, ``feasible``, ``epsilon``, ``reason``), with each run's configuration as
attributes; ``phase`` picks ``sampling`` (j ≥ burn-in, the default), ``burn_in`` or ``all``. Runs of
different lengths are cut to the shortest with a warning. ``KamlogError``: the arviz extra missing, a
damaged recording, no runs. :func:`mcmc_summary` is ``--view mcmc``. R-hat under annealing: docs/exports.md.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson
import polars as pl

from kamlog import channels
from kamlog.errors import KamlogError, RecordingError

if TYPE_CHECKING:  # xarray comes with the arviz extra; importing this module must not need it
    import xarray

PHASES = ("sampling", "burn_in", "all")
POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
TOPICS = (channels.RUN_CONFIG.topic, channels.ACCEPTANCE.topic, channels.TEMPERATURE.topic, channels.EVALUATION.topic)
HINT = "the ArviZ export needs the arviz extra: pip install 'kamlog[arviz]'"


def require_arviz() -> Any:
    """``arviz_base``, or a one-line ``KamlogError`` naming the extra to install."""
    try:
        import arviz_base
        import h5netcdf  # noqa: F401  (the netCDF engine: without it only the in-memory tree works)
        import xarray  # noqa: F401
    except ImportError as exc:
        raise KamlogError(f"{HINT} ({exc.name} is missing)") from exc
    return arviz_base


def _json(value: Any) -> Any:
    return orjson.loads(value) if isinstance(value, str) else value


def _run_arrays(path: Path, phase: str) -> dict[str, Any]:
    """One run's chain and per-iteration statistics, in iteration order."""
    from kamlog.recording import read
    from kamlog.recording.guard import guarded

    with guarded(path, "export it"):
        recording = read(path, topics=TOPICS)
        recording.check_usable("the ArviZ export")  # refuses a damaged recording
        if channels.RUN_CONFIG.topic not in recording or len(recording[channels.RUN_CONFIG.topic]) == 0:
            raise RecordingError(
                f"{path}: no {channels.RUN_CONFIG.topic} (not a run recording, or truncated before it)"
            )
        head = recording[channels.RUN_CONFIG.topic].row(0, named=True)
        config = _json(head["config"]) or {}
        acc = recording.get(channels.ACCEPTANCE.topic)
        if acc is None or len(acc) == 0:
            raise KamlogError(f"{path}: the recording holds no iterations (no {channels.ACCEPTANCE.topic} messages)")
        acc = acc.sort("iteration")
        burn_in = int(config.get("burn_in") or 0)
        if phase == "sampling":
            acc = acc.filter(pl.col("iteration") >= burn_in)
        elif phase == "burn_in":
            acc = acc.filter(pl.col("iteration") < burn_in)
        iterations = acc["iteration"]
        ev = recording[channels.EVALUATION.topic].select("iteration", "feasible", "epsilon", "reason")
        temps = recording[channels.TEMPERATURE.topic].select("iteration", "temperature")
        per = (
            acc.select("iteration", "accepted", "log_alpha", "log_density", "current")
            .join(ev, on="iteration", how="left", maintain_order="left")
            .join(temps, on="iteration", how="left", maintain_order="left")
        )
        states = np.asarray(per["current"].to_list(), float).reshape(len(per), -1)
        return {
            "path": str(path),
            "run": path.stem,
            "config": config,
            "target": str(config.get("target", "grasp")),
            "burn_in": burn_in,
            "iteration": iterations.to_numpy(),
            "states": states,
            "log_pi": per["log_density"].fill_null(-math.inf).to_numpy().astype(float),
            "accepted": per["accepted"].fill_null(False).to_numpy().astype(bool),
            "log_alpha": per["log_alpha"].fill_null(-math.inf).to_numpy().astype(float),
            "temperature": per["temperature"].fill_null(math.nan).to_numpy().astype(float),
            "feasible": per["feasible"].fill_null(False).to_numpy().astype(bool),
            "epsilon": per["epsilon"].fill_null(0.0).to_numpy().astype(float),
            "reason": np.asarray(per["reason"].fill_null("").to_list(), dtype=str),
        }


def pose_variables(states: np.ndarray) -> dict[str, np.ndarray]:
    """The pose of grasp chain states (..., 7): x, y, z and the unit quaternion with w ≥ 0."""
    q = states[..., 3:7]
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.divide(q, norm, out=np.full_like(q, np.nan), where=norm > 0)
    q = np.where(q[..., :1] < 0, -q, q)
    columns = np.concatenate([states[..., :3], q], axis=-1)
    return {name: columns[..., i] for i, name in enumerate(POSE)}


def _config_key(path: str) -> str:
    """A run's config without its seed, as JSON (runs with the same key are one configuration)."""
    from kamlog.recording import read

    config = _json(read(path, topics=[channels.RUN_CONFIG.topic])[channels.RUN_CONFIG.topic]["config"][0]) or {}
    return orjson.dumps({k: v for k, v in config.items() if k != "rng_seed"}, option=orjson.OPT_SORT_KEYS).decode()


def _same_but_seed(configs: list[dict]) -> bool:
    def strip(c: dict) -> dict:
        return {k: v for k, v in c.items() if k != "rng_seed"}

    return all(strip(c) == strip(configs[0]) for c in configs)


def to_datatree(paths: str | os.PathLike | Iterable[str | os.PathLike], phase: str = "sampling") -> xarray.DataTree:
    """The runs under ``paths`` as an ``xarray.DataTree`` of ArviZ groups (see docs/exports.md).

    Args:
        paths: run recordings and/or folders (searched recursively for ``*.mcap``; seed files skipped).
        phase: ``sampling`` (iterations j ≥ burn-in), ``burn_in`` or ``all``.

    Raises:
        KamlogError: the arviz extra is missing, an unknown phase, no run recordings, a damaged
            recording, or a phase with no iterations. Runs of analytic targets beside grasp runs are
            left out with a warning.
    """
    from kamlog.analysis.inputs import recording_paths

    az = require_arviz()
    if phase not in PHASES:
        raise KamlogError(f"--phase: must be one of {', '.join(PHASES)} (got {phase!r})")
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    named = {Path(p).resolve() for p in paths if Path(p).is_file()}
    runs = []
    for path in recording_paths(paths):
        try:
            runs.append(_run_arrays(path, phase))
        except RecordingError as exc:
            if path.resolve() in named:
                raise
            if "seed file" not in str(exc) and channels.RUN_CONFIG.topic not in str(exc):
                warnings.warn(f"{exc}; skipped", stacklevel=2)
    if not runs:
        raise KamlogError(f"{', '.join(map(str, paths)) or '(no paths)'}: no run recordings (*.mcap) found")
    analytic = [r for r in runs if r["target"] != "grasp"]
    if analytic and len(analytic) < len(runs):  # one tree holds one kind of chain: the grasp runs, beside a banana
        runs = [r for r in runs if r["target"] == "grasp"]
        warnings.warn(
            f"{len(analytic)} run(s) of analytic targets left out (a tree holds grasp runs or analytic ones; "
            f"name them alone to export them): {', '.join(r['run'] for r in analytic)}",
            stacklevel=2,
        )
    kinds = {"grasp" if r["target"] == "grasp" else "analytic" for r in runs}
    draws = min(len(r["iteration"]) for r in runs)
    if draws == 0:
        raise KamlogError(
            f"no iterations in the {phase} phase of {', '.join(r['run'] for r in runs if not len(r['iteration']))}"
        )
    if any(len(r["iteration"]) != draws for r in runs):
        warnings.warn(f"the runs differ in length; every chain is cut to the shortest, {draws} draws", stacklevel=2)
    if len({r["run"] for r in runs}) < len(runs):
        names = [f"{r['run']} ({r['path']})" for r in runs]
    else:
        names = [r["run"] for r in runs]

    def stack(key: str) -> np.ndarray:
        return np.stack([r[key][:draws] for r in runs])

    states = stack("states")
    if kinds == {"grasp"}:
        posterior: dict[str, np.ndarray] = pose_variables(states)
        dims: dict[str, list[str]] = {}
    else:
        posterior, dims = {"x": states}, {"x": ["x_dim"]}
    posterior["log_pi"] = stack("log_pi")
    sample_stats = {k: stack(k) for k in ("accepted", "log_alpha", "temperature", "feasible", "epsilon", "reason")}
    first = runs[0]["iteration"][:draws]
    same_draws = all(np.array_equal(r["iteration"][:draws], first) for r in runs)
    coords = {"chain": names, "draw": first if same_draws else np.arange(draws)}
    configs = [r["config"] for r in runs]
    attrs = {
        "runs": orjson.dumps(names).decode(),
        "paths": orjson.dumps([r["path"] for r in runs]).decode(),
        "phase": phase,
        "draw_is_iteration": int(same_draws),
        "configs": orjson.dumps(configs).decode(),
        **({"config": orjson.dumps(configs[0]).decode()} if _same_but_seed(configs) else {}),
    }
    return az.from_dict(
        {"posterior": posterior, "sample_stats": sample_stats}, coords=coords, dims=dims, attrs={"/": attrs}
    )


def write_netcdf(tree: xarray.DataTree, out: str | os.PathLike) -> Path:
    """Write a DataTree to a netCDF-4 file (h5netcdf engine), whole or not at all."""
    from kamlog.outputs import write_whole

    out = Path(out)
    write_whole(out, lambda tmp: tree.to_netcdf(tmp, engine="h5netcdf"))
    return out


SUMMARY_VARIABLES = ("log_pi", *POSE)


def mcmc_summary(paths: str | os.PathLike | Iterable[str | os.PathLike], phase: str = "sampling") -> pl.DataFrame:
    """ArviZ's summary (mean, sd, R-hat, bulk and tail ESS, MCSE) of log π and the pose, per configuration.

    The runs are grouped by object and configuration (as ``kamlog stats`` labels them, and their
    configs equal up to the seed): R-hat compares the runs of one group, which share the target and
    the annealing schedule.

    Returns:
        One row per (object, configuration, variable), the diagnostics first: ``r_hat`` (null for a
        group of one run: R-hat needs two chains), ``ess_bulk``, ``ess_tail``, ``mcse_mean``,
        ``mcse_sd``, then ``mean``, ``sd``, ``runs`` and ``draws``.

    Raises:
        KamlogError: as :func:`to_datatree`.
    """
    from kamlog.analysis.run_rows import stats_table

    require_arviz()
    import arviz_stats

    table = stats_table([paths] if isinstance(paths, (str, os.PathLike)) else list(paths))
    rows = []
    # one group: one object, one paper row, and configs equal up to the seed
    table = table.with_columns(pl.col("path").map_elements(_config_key, return_dtype=pl.String).alias("_config"))
    groups = table.group_by("object", "configuration", "_config", maintain_order=True).agg("path")
    for object_name, configuration, _, group_paths in groups.iter_rows():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the folder's warnings were given by stats_table already
            tree = to_datatree(group_paths, phase=phase)
        chains = tree["posterior"].sizes["chain"]
        names = [v for v in SUMMARY_VARIABLES if v in tree["posterior"]] or [
            str(v) for v in tree["posterior"].data_vars
        ]
        with np.errstate(divide="ignore", invalid="ignore"):  # a short or stuck chain: inf and NaN say it
            summary = arviz_stats.summary(tree, var_names=names, kind="all", round_to="none")
        for variable, values in summary.iterrows():
            rows.append(
                {
                    "object": object_name,
                    "configuration": configuration,
                    "variable": str(variable),
                    # R-hat compares runs: one run has none (the ESS and MCSE of one chain stand)
                    **{
                        k: float(values[k]) if k != "r_hat" or chains > 1 else None
                        for k in ("r_hat", "ess_bulk", "ess_tail", "mcse_mean", "mcse_sd", "mean", "sd")
                    },
                    "runs": chains,
                    "draws": tree["posterior"].sizes["draw"],
                }
            )
    return pl.DataFrame(rows, schema_overrides={"r_hat": pl.Float64})
