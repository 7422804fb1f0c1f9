"""The ``kamlog`` command line: a thin typer layer over the library API.

Every command body parses options and calls one library function. ``KamlogError`` becomes one line on
stderr and exit code 2 (no traceback unless ``--debug``).
"""

from __future__ import annotations

import functools
import sys
import warnings
from pathlib import Path
from typing import Annotated

import typer
import typer.core

from kamlog.errors import KamlogError

# The click that typer runs on: vendored as typer._click in recent typer, the click package before.
_click = getattr(typer.core, "_click", None) or __import__("click")


class _OneLineUsageErrors(typer.core.TyperGroup):
    """Usage errors (unknown option, bad value, missing argument) as one line on stderr, exit code 2."""

    def main(self, *args, **kwargs):
        kwargs["standalone_mode"] = False
        try:
            code = super().main(*args, **kwargs)
        except _click.exceptions.NoArgsIsHelpError as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except _click.exceptions.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "kamlog"
            message = " ".join(exc.format_message().split())
            typer.echo(f"kamlog: error: {where}: {message} (see {where} --help)", err=True)
            sys.exit(exc.exit_code)
        except _click.exceptions.ClickException as exc:
            exc.show()
            sys.exit(exc.exit_code)
        except _click.exceptions.Abort:
            typer.echo("kamlog: interrupted", err=True)
            sys.exit(130)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=_OneLineUsageErrors,
    name="kamlog",
    help="Record grasp-learning runs of kernel adaptive MCMC into MCAP, and analyse them offline.",
    no_args_is_help=True,
    rich_markup_mode=None,  # help texts show defaults as [..], which rich markup would swallow
    add_completion=False,
    pretty_exceptions_enable=False,
)

_state = {"debug": False}


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
) -> None:
    _state["debug"] = debug
    # Library warnings (e.g. a mesh that is not watertight) as one line each, like our errors.
    warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: typer.echo(
        f"kamlog: warning: {message}", err=True
    )


def user_errors(func):
    """Turn KamlogError into one clear stderr line and a non-zero exit, Ctrl-C into exit 130, unless --debug."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except KamlogError as exc:
            if _state["debug"]:
                raise
            typer.echo(f"kamlog: error: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:  # an I/O failure kamlog did not word itself (e.g. a full disk under stats -o)
            if _state["debug"]:
                raise
            where = f"{exc.filename}: " if exc.filename else ""
            typer.echo(f"kamlog: error: {where}{exc.strerror or exc}", err=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            # Ctrl-C outside a run's chain loop (which finishes its recording itself), e.g. while a
            # mesh is decomposed: a line, not a traceback.
            if _state["debug"]:
                raise
            typer.echo("kamlog: interrupted", err=True)
            raise typer.Exit(130) from None

    return wrapper


def _load_toml(path: Path) -> dict:
    import tomllib

    try:
        with open(path, "rb") as f:
            values = tomllib.load(f)
    except FileNotFoundError:
        raise KamlogError(f"--config {path}: no such file") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise KamlogError(f"--config {path}: not a readable TOML file ({' '.join(str(exc).split())[:200]})") from None
    return {key.replace("-", "_"): value for key, value in values.items()}


def _check_run_options(given: dict, config, out: str | None) -> None:
    """Refuse options that do not apply (or warn in one line), a run recording as --seed-file, -o = an input."""
    from kamlog.arguments import check_not_input, run_option_problems
    from kamlog.seeds import require_seed_file

    refusals, notes = run_option_problems(given, config)
    if refusals:
        raise KamlogError("; ".join(refusals))
    for note in notes:
        warnings.warn(note, stacklevel=2)
    if given.get("prior") not in (None, "random"):
        if given.get("_seed_file"):
            require_seed_file(given["prior"])
        if out is not None:
            check_not_input(Path(out), [given["prior"]], "initial history")


@app.command()
@user_errors
def run(
    object: Annotated[
        str | None,
        typer.Option("--object", help="Catalogue name (plate, pan, pitcher, ...) or a mesh path (.stl/.obj/.ply)."),
    ] = None,
    sampler: Annotated[str | None, typer.Option(help="kameleon (MCMC Kameleon) or rw (random-walk MH).")] = None,
    iterations: Annotated[int | None, typer.Option(help="N, the number of MH iterations [5000].")] = None,
    burn_in: Annotated[
        int | None, typer.Option("--burn-in", help="Kameleon burn-in (z adapts, then freezes) [1000].")
    ] = None,
    prior: Annotated[
        str | None,
        typer.Option(help="random, an earlier RUN.mcap (its chain is the initial history), or a seed file."),
    ] = None,
    seed_file: Annotated[
        Path | None,
        typer.Option("--seed-file", help="A seed file from 'kamlog seed-from' (transfer rows [b, c] and [0, z])."),
    ] = None,
    rng_seed: Annotated[
        int | None, typer.Option("--rng-seed", help="Seed of the run's random numbers (default: fresh, recorded).")
    ] = None,
    out: Annotated[
        str | None, typer.Option("--out", "-o", help="Recording path or folder (DIR/) [recordings/<name>.mcap].")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing recording.")] = False,
    annealing: Annotated[
        str | None, typer.Option(help="tempered (temper the target) or paper (Eq. 3, whole ratio^T).")
    ] = None,
    adapt_nu: Annotated[
        bool | None,
        typer.Option(
            "--adapt-nu/--no-adapt-nu",
            help="Learn nu^2 towards acceptance 0.234 during burn-in "
            "[on]; --no-adapt-nu is the paper's literal fixed nu.",
        ),
    ] = None,
    hold_test: Annotated[
        bool | None,
        typer.Option("--hold-test/--no-hold-test", help="Simulate gravity and a disturbance for feasible grasps."),
    ] = None,
    preshape: Annotated[str | None, typer.Option(help="Hand preshape: centric, parallel or cylindrical.")] = None,
    gamma: Annotated[float | None, typer.Option(help="Kameleon gamma (covariance gamma^2 I) [1e-4].")] = None,
    nu: Annotated[float | None, typer.Option(help="Kameleon nu (covariance nu^2 M H M^T) [2.38/sqrt(6)].")] = None,
    n_subsample: Annotated[int | None, typer.Option("--n-subsample", help="Size n of the subsample z [200].")] = None,
    kernel_width: Annotated[
        float | None, typer.Option("--kernel-width", help="Gaussian kernel width sigma [median heuristic].")
    ] = None,
    t0: Annotated[float | None, typer.Option("--t0", help="Initial temperature T0 [1.0].")] = None,
    tn: Annotated[float | None, typer.Option("--tn", help="Final temperature TN [0.05].")] = None,
    start: Annotated[str | None, typer.Option(help="auto, random (a random history element) or last.")] = None,
    target: Annotated[
        str | None, typer.Option(help="grasp (MuJoCo SDH), or an analytic gaussian / banana target.")
    ] = None,
    hold_profile: Annotated[
        str | None,
        typer.Option(
            "--hold-profile",
            help="lift (RobWork's 10 cm lift, the paper's simulator) or strict (gravity and six pushes) [lift].",
        ),
    ] = None,
    feasible_outcomes: Annotated[
        str | None,
        typer.Option(
            "--feasible-outcomes", help="Lift outcomes that are feasible: success+slipped or success [success+slipped]."
        ),
    ] = None,
    rim_angle: Annotated[
        str | None,
        typer.Option("--rim-angle", help="theta of mu' against p - r (from_rim) or r - p (to_rim) [to_rim]."),
    ] = None,
    contact_model: Annotated[
        str | None,
        typer.Option("--contact-model", help="Contacts in epsilon: point or soft (torsional friction) [point]."),
    ] = None,
    grasp_contacts: Annotated[
        str | None,
        typer.Option(
            "--grasp-contacts",
            help="Links that may touch a feasible grasp: fingertip (precision grasps only) or any (RobWork) [any].",
        ),
    ] = None,
    approach: Annotated[
        str | None,
        typer.Option(
            "--approach",
            help="Where a proposal is executed: none (at g), forward (to just short of the first contact along "
            "the approach axis) or contact (forward, and out of a collision backwards) [forward].",
        ),
    ] = None,
    approach_max_travel: Annotated[
        float | None, typer.Option("--approach-max-travel", help="The approach's longest move (m) [0.3].")
    ] = None,
    approach_step: Annotated[
        float | None, typer.Option("--approach-step", help="The approach's search step (m) [0.005].")
    ] = None,
    approach_standoff: Annotated[
        float | None,
        typer.Option("--approach-standoff", help="Distance (m) the approach stops short of the contact [0.002]."),
    ] = None,
    np_history: Annotated[
        str | None,
        typer.Option(
            "--np-history",
            help="Random initial history: uniform (poses in the reach box) or walk (a random-walk chain) [uniform].",
        ),
    ] = None,
    mu: Annotated[float | None, typer.Option("--mu", help="Hand-object friction coefficient [1.0].")] = None,
    mass_scale: Annotated[float | None, typer.Option("--mass-scale", help="Factor on the object's mass [1.0].")] = None,
    local_moves: Annotated[
        float | None,
        typer.Option("--local-moves", help="Probability of a local move from a feasible state (beyond the paper) [0]."),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML file with the same keys as these options.")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display; print only the summary.")] = False,
    view: Annotated[
        str | None,
        typer.Option(
            "--view",
            help=(
                "Watch the run live: rerun (spawn a viewer), rerun+http://HOST:PORT/proxy, foxglove or "
                "foxglove:PORT (a WebSocket server)."
            ),
        ),
    ] = None,
) -> None:
    """Sample grasp poses for an object and record every step into an MCAP file."""
    from kamlog.config import RunConfig
    from kamlog.progress import run_with_progress

    if seed_file is not None and prior is not None:
        raise KamlogError("--seed-file and --prior both name an initial history; give one")
    values = _load_toml(config) if config is not None else {}
    given = {
        "object": object,
        "sampler": sampler,
        "iterations": iterations,
        "burn_in": burn_in,
        "prior": str(seed_file) if seed_file is not None else prior,
        "rng_seed": rng_seed,
        "annealing": annealing,
        "adapt_nu": adapt_nu,
        "hold_test": hold_test,
        "preshape": preshape,
        "gamma": gamma,
        "nu": nu,
        "n_subsample": n_subsample,
        "kernel_width": kernel_width,
        "t0": t0,
        "tn": tn,
        "start": start,
        "target": target,
        "hold_profile": hold_profile,
        "feasible_outcomes": feasible_outcomes,
        "rim_angle": rim_angle,
        "contact_model": contact_model,
        "grasp_contacts": grasp_contacts,
        "approach": approach,
        "approach_max_travel": approach_max_travel,
        "approach_step": approach_step,
        "approach_standoff": approach_standoff,
        "np_history": np_history,
        "mu": mu,
        "mass_scale": mass_scale,
        "local_moves": local_moves,
    }
    values.update({key: value for key, value in given.items() if value is not None})
    set_by_user = dict(values, _seed_file=seed_file is not None)
    if values.get("sampler") == "rw" and "burn_in" not in values:
        values["burn_in"] = 0  # RW does not adapt; its whole chain is the "sampling" phase
    run_config = RunConfig.from_dict(values, source=str(config) if config else "options")
    _check_run_options(set_by_user, run_config, out)
    result = run_with_progress(run_config, out=out, force=force, quiet=quiet, view=view)
    if result.status == "interrupted":
        raise typer.Exit(130)


@app.command()
@user_errors
def stats(
    paths: Annotated[
        list[Path] | None,
        typer.Argument(help="Run recordings or folders (searched recursively for *.mcap) [recordings/]."),
    ] = None,
    by: Annotated[
        list[str] | None,
        typer.Option("--by", help="Group runs by this column (repeatable); shows mean ± sd over the rest (seeds)."),
    ] = None,
    layout: Annotated[
        str | None,
        typer.Option("--layout", help="table2 or table3: the paper's layout, rows configurations, columns objects."),
    ] = None,
    value: Annotated[str, typer.Option("--value", help="The column a --layout shows.")] = "feasible",
    view: Annotated[
        str,
        typer.Option(
            "--view",
            help="runs (counts), reasons (why proposals failed, per phase) or rim (rim-distance quantiles, per phase).",
        ),
    ] = "runs",
    figure: Annotated[
        Path | None, typer.Option("--figure", help="With --view reasons|rim: also draw the view into this PNG.")
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="table, csv, json or parquet.")] = "table",
    out_arg: Annotated[str | None, typer.Option("--out", "-o", help="Write to this file instead of stdout.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output file.")] = False,
) -> None:
    """Feasible-grasp counts and diagnostics of recorded runs: one row per run, grouped, as Table II/III, or where
    proposals fail (--view)."""
    from kamlog.analysis import stats as st
    from kamlog.arguments import check_not_input, output_path

    out = output_path(out_arg, None)
    st.check_output(out, force=force)
    check_not_input(out, list(paths or []) + st.recording_paths(paths or [Path("recordings")]), "input")
    if view != "runs" or figure is not None:
        from kamlog.analysis import breakdown

        if view == "runs" or layout:
            raise KamlogError(
                "--figure needs --view reasons or rim" if view == "runs" else "--view and --layout: give one"
            )
        table, runs = breakdown.view_report(paths or [Path("recordings")], view, by=by, figure=figure, force=force)
        text = st.format_table(breakdown.display(view, table) if fmt == "table" else table, fmt, out, force=force)
        if text is not None:
            typer.echo(text, nl=False)
        if figure is not None:
            typer.echo(f"wrote {figure}", err=True)
        _damage_notes(runs)
        return
    shown, runs = st.report(paths or [Path("recordings")], by=by, layout_kind=layout, value=value)
    text = st.format_table(st.display_frame(shown) if fmt == "table" else shown, fmt, out, force=force)
    if text is not None:
        typer.echo(text, nl=False)
    _damage_notes(runs)


def _damage_notes(runs) -> None:
    """One note line per kind of damage among the runs a table was built from (damage is never silent)."""
    if (runs["status"] == "damaged").any():
        typer.echo(
            f"kamlog: note: {int((runs['status'] == 'damaged').sum())} damaged recording(s) counted from their "
            "intact chunks only (status damaged)",
            err=True,
        )
    if runs["truncated"].any():
        typer.echo(
            f"kamlog: note: {int(runs['truncated'].sum())} truncated "
            "recording(s) counted up to their last complete chunk "
            "(status truncated; † in layouts)",
            err=True,
        )


@app.command("seed-from")
@user_errors
def seed_from(
    run_path: Annotated[Path, typer.Argument(metavar="RUN.mcap", help="The source run recording.")],
    kind: Annotated[
        str,
        typer.Option(
            "--kind", help="chain (the run's chain: transfer rows [b, c]) or subsample (its final z: rows [0, z])."
        ),
    ] = "chain",
    out: Annotated[
        str | None,
        typer.Option("--out", "-o", help="The seed file or folder (DIR/) [<run>_<kind>.seed.mcap next to the run]."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing seed file.")] = False,
    allow_damaged: Annotated[
        bool, typer.Option("--allow-damaged", help="Use the intact chunks of a damaged recording.")
    ] = False,
) -> None:
    """Extract a chain history or the final subsample z of a run into a seed file for 'kamlog run --seed-file'."""
    from kamlog.arguments import output_path
    from kamlog.seeds import default_seed_path, describe_seed
    from kamlog.seeds import seed_from as make_seed

    target = output_path(out, default_seed_path(run_path, kind).name)
    seed, path = make_seed(run_path, kind, target, force=force, allow_damaged=allow_damaged)
    typer.echo(describe_seed(seed, path))


@app.command()
@user_errors
def replay(
    run_path: Annotated[Path, typer.Argument(metavar="RUN.mcap", help="The run recording to replay.")],
    out: Annotated[
        str | None,
        typer.Option("--out", "-o", help="The .rrd file or folder (DIR/) [RUN.rrd next to the recording]."),
    ] = None,
    spawn: Annotated[
        bool, typer.Option("--spawn", help="Open a native Rerun viewer instead of writing a file.")
    ] = False,
    serve: Annotated[
        bool, typer.Option("--serve", help="Serve a web viewer (until Ctrl-C) instead of writing a file.")
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing .rrd file.")] = False,
    to: Annotated[
        str,
        typer.Option(
            "--to", help="rerun (an .rrd or a viewer) or foxglove (an MCAP in Foxglove's schemas, RUN.foxglove.mcap)."
        ),
    ] = "rerun",
    allow_damaged: Annotated[
        bool, typer.Option("--allow-damaged", help="Replay the intact chunks of a damaged recording.")
    ] = False,
) -> None:
    """Replay a run in Rerun: object, rims, hand, proposals, chain, contacts and time series."""
    import time

    from kamlog.analysis.replay import default_output
    from kamlog.analysis.replay import replay as do_replay
    from kamlog.arguments import check_not_input, output_path

    default = run_path.with_suffix(".foxglove.mcap") if to == "foxglove" else default_output(run_path)
    target = output_path(out, default.name)
    check_not_input(target, [run_path], "recording")
    if to == "foxglove":
        from kamlog.views.foxglove_view import export

        if spawn or serve:
            raise KamlogError("--to foxglove writes a file; --spawn and --serve are for Rerun")
        from kamlog.recording import read
        from kamlog.recording.guard import guarded

        read(run_path, topics=["/run/config"]).check_usable("replay --to foxglove", allow_damaged=allow_damaged)
        with guarded(run_path, "export it"):
            typer.echo(f"wrote {export(run_path, target, force=force)[0]}")
        return
    if to != "rerun":
        raise KamlogError(f"--to {to}: choose rerun or foxglove")
    result = do_replay(run_path, target, spawn=spawn, serve=serve, force=force, allow_damaged=allow_damaged)
    if serve:
        typer.echo(f"serving {run_path} at {result} (web viewer opened); Ctrl-C to stop", err=True)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    elif not spawn:
        typer.echo(f"wrote {result}")


@app.command()
@user_errors
def reproduce(
    which: Annotated[str, typer.Argument(help="table2, table3 or all.")] = "all",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output folder (default recordings/reproduce, or recordings/reproduce-x<scale> when scaled).",
        ),
    ] = None,
    rng_seeds: Annotated[
        int, typer.Option("--rng-seeds", help="K: repeat every configuration over seed indices F..F+K-1.")
    ] = 1,
    first_seed: Annotated[
        int,
        typer.Option(
            "--first-seed",
            help="F, the first seed index (e.g. 100 for development seeds; default output folder gets -from<F>).",
        ),
    ] = 0,
    iterations_scale: Annotated[
        float,
        typer.Option(
            "--iterations-scale", help="Multiply every iteration count and burn-in (e.g. 0.02 for a quick look)."
        ),
    ] = 1.0,
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", help="Tasks at once (default: the CPUs; with ray, the cluster's CPUs)."),
    ] = None,
    executor: Annotated[
        str, typer.Option(help="local (processes), ray, or inline (this process, for debugging).")
    ] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option("--ray-address", help="Ray cluster address (default: an existing local cluster, or a new one)."),
    ] = None,
    ray_shared_fs: Annotated[
        bool,
        typer.Option(
            "--ray-shared-fs",
            help=(
                "Every Ray node mounts --out at the same path: tasks write there themselves (default: recordings "
                "come home as bytes)."
            ),
        ),
    ] = False,
    ray_resources: Annotated[
        str | None,
        typer.Option(
            "--ray-resources",
            help="Custom Ray resources per task, JSON as for ray start --resources, e.g. '{\"kamlog\": 1}'.",
        ),
    ] = None,
    transfer_source: Annotated[
        str,
        typer.Option(
            "--transfer-source",
            help="Seed Table III from the similar learning object's Kameleon p runs (p) or np runs (np).",
        ),
    ] = "p",
    target: Annotated[
        str, typer.Option(help="grasp, or an analytic gaussian / banana target to try the machinery in seconds.")
    ] = "grasp",
    force: Annotated[
        bool, typer.Option("--force", help="Run everything again, overwriting completed recordings.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only failures and the tables.")] = False,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="TOML file of method options for every run (e.g. local_moves = 0.5); "
            "the protocol sets object, sampler, iterations, burn-in, prior and seeds.",
        ),
    ] = None,
) -> None:
    """Run the paper's Tables II and III protocol (resuming), print ours beside the paper, plot both, test its
    claims."""
    from kamlog.analysis.experiments import reproduce as run_protocol
    from kamlog.arguments import check_folder_output
    from kamlog.config import RunConfig
    from kamlog.progress import GridProgress

    check_folder_output(out)
    values = _load_toml(config) if config is not None else {}
    fixed = sorted(set(values) & {"object", "sampler", "iterations", "burn_in", "prior", "rng_seed", "start", "target"})
    if fixed:
        raise KamlogError(f"--config {config}: the protocol sets {', '.join(fixed)} itself; remove them")
    base = RunConfig.from_dict({**values, "target": target}, source=str(config) if config else "options")
    result = run_protocol(
        which,
        out=out,
        rng_seeds=rng_seeds,
        iterations_scale=iterations_scale,
        transfer_source=transfer_source,
        base=base,
        executor=executor,
        jobs=jobs,
        ray_address=ray_address,
        force=force,
        first_seed=first_seed,
        ray_shared_fs=ray_shared_fs,
        ray_resources=_ray_resources(ray_resources),
        progress=GridProgress(quiet=quiet),
    )
    typer.echo(result.text())
    if not result.report.ok:
        raise typer.Exit(1)


def _ray_resources(text: str | None) -> dict[str, float] | None:
    import json

    if text is None:
        return None
    try:
        resources = json.loads(text)
    except json.JSONDecodeError as exc:
        raise KamlogError(f"--ray-resources {text}: not JSON ({exc.msg})") from None
    if not isinstance(resources, dict) or not all(isinstance(v, (int, float)) and v > 0 for v in resources.values()):
        raise KamlogError(
            f"--ray-resources {text}: must map resource names to positive amounts, e.g. '{{\"kamlog\": 1}}'"
        )
    return resources


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
