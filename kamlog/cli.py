"""The ``kamlog`` command line: a thin typer layer over the library API.

Every command body parses options and calls one library function. ``KamlogError`` becomes one line on
stderr and exit code 2 (no traceback unless ``--debug``).
"""

from __future__ import annotations

import functools
import inspect
import os
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
import typer.core

from kamlog.errors import KamlogError

# No command renders with MuJoCo, so the command line tells it to set up no OpenGL: otherwise every
# `import mujoco` loads GLFW, whose version probe starts a Python subprocess (~40 ms of each command's
# start-up). Only the `kamlog` process and its children see this; a user's own MUJOCO_GL is kept.
os.environ.setdefault("MUJOCO_GL", "disable")

INTERNAL_ERROR_HINT = "a bug in kamlog: run again with --debug for the traceback, and please report it"


class _OneLineUsageErrors(typer.core.TyperGroup):
    """The command line's last guard: every way out of a command is one line on stderr and an exit code.

    Usage errors (unknown option, bad value, missing argument) exit 2, Ctrl-C 130, and an exception
    nothing else caught (a bug) is ``kamlog: internal error: <type>: <message>`` and exit 1; ``--debug``
    re-raises it with its own traceback. Only typer's public API is used (``typer.TyperException``,
    the base of its usage errors, is public since typer 0.28; ``pyproject.toml`` requires that).
    """

    def parse_args(self, ctx, args):
        # No arguments: the help, on stderr and exit 2 (click's no_args_is_help error is not public).
        if not args and not ctx.resilient_parsing:
            typer.echo(ctx.get_help(), err=True)
            ctx.exit(2)
        return super().parse_args(ctx, args)

    def main(self, *args, **kwargs):
        kwargs["standalone_mode"] = False
        try:
            code = super().main(*args, **kwargs)
        except typer.TyperException as exc:  # click's usage errors and the like: they say what was wrong
            context = getattr(exc, "ctx", None)
            where = context.command_path if context is not None else "kamlog"
            message = " ".join(exc.format_message().replace("Value error, ", "").split())  # typer's Literal check
            usage = f" (see {where} --help)" if exc.exit_code == 2 else ""
            typer.echo(f"kamlog: error: {where}: {message}{usage}", err=True)
            sys.exit(exc.exit_code)
        except (typer.Abort, KeyboardInterrupt):  # typer turns EOF on a prompt into Abort
            typer.echo("kamlog: interrupted", err=True)
            sys.exit(130)
        except KamlogError as exc:  # raised outside a command body (commands word their own)
            if _state["debug"]:
                raise
            typer.echo(f"kamlog: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # a bug (a Rust panic in a library is a BaseException): one line
            if _state["debug"]:
                raise
            typer.echo(f"kamlog: internal error: {_one_line(exc)} ({INTERNAL_ERROR_HINT})", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


def _one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception on one line (the message's lines joined, at most 300 characters)."""
    message = " ".join(str(exc).split())
    if len(message) > 300:
        message = message[:299] + "…"
    return f"{type(exc).__name__}: {message}" if message else type(exc).__name__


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


def _with_run_options(func):
    """Give ``func`` (taking ``**options``) one ``--option`` per CLI option of the run options' table.

    typer reads a command's options from its signature; this one is the command's own parameters
    followed by the table's, each ``None`` unless given (so that a ``--config`` file's key is kept).
    """
    from kamlog.config import OPTIONS

    own = [p for p in inspect.signature(func, eval_str=True).parameters.values() if p.kind is not p.VAR_KEYWORD]
    declared = [
        inspect.Parameter(
            o.name,
            inspect.Parameter.KEYWORD_ONLY,
            default=None,
            annotation=Annotated[
                o.kind | None, typer.Option(f"{o.flag}/--no-{o.flag[2:]}" if o.kind is bool else o.flag, help=o.help)
            ],
        )
        for o in OPTIONS
        if o.cli
    ]
    func.__signature__ = inspect.Signature([*declared, *(p.replace(kind=p.KEYWORD_ONLY) for p in own)])
    return func


@app.command()
@user_errors
@_with_run_options
def run(
    seed_file: Annotated[
        Path | None,
        typer.Option("--seed-file", help="A seed file from 'kamlog seed-from' (transfer rows [b, c] and [0, z])."),
    ] = None,
    out: Annotated[
        str | None, typer.Option("--out", "-o", help="Recording path or folder (DIR/) [recordings/<name>.mcap].")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing recording.")] = False,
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
    chains: Annotated[
        int,
        typer.Option(
            "--chains",
            help="Run K independent chains of this configuration, one process each (seeds derived from --rng-seed).",
        ),
    ] = 1,
    **options: Any,
) -> None:
    """Sample grasp poses for an object and record every step into an MCAP file."""
    from kamlog.config import resolve

    given = {key: value for key, value in options.items() if value is not None}
    if seed_file is not None:
        if "prior" in given:
            raise KamlogError("--seed-file and --prior both name an initial history; give one")
        given["prior"] = str(seed_file)
    run_config, set_by_user = resolve(given, config)
    from kamlog.arguments import check_run_options

    check_run_options(set_by_user, run_config, out, seed_file=seed_file is not None)
    if not 1 <= chains <= 1024:
        raise KamlogError(f"--chains must be an integer in [1, 1024] (got {chains})")
    if chains > 1:
        if view is not None:
            raise KamlogError("--view watches one chain: give it without --chains")
        from kamlog.progress import run_chains_with_progress

        outcomes = run_chains_with_progress(run_config, chains, out=out, force=force, quiet=quiet)
        if any(o.status == "interrupted" for o in outcomes):
            raise typer.Exit(130)
        if any(o.status == "failed" for o in outcomes):
            raise typer.Exit(1)
        return
    from kamlog.progress import run_with_progress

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
        Literal["table2", "table3"] | None,
        typer.Option("--layout", help="The paper's Table II or III layout: rows configurations, columns objects."),
    ] = None,
    value: Annotated[str, typer.Option("--value", help="The column a --layout shows.")] = "feasible",
    view: Annotated[
        Literal["runs", "reasons", "rim", "mcmc"],
        typer.Option(
            "--view",
            help="runs (counts), reasons (why proposals failed, per phase), rim (rim-distance quantiles, per phase) "
            "or mcmc (ArviZ's R-hat, ESS and MCSE over the runs of each configuration).",
        ),
    ] = "runs",
    figure: Annotated[
        Path | None, typer.Option("--figure", help="With --view reasons|rim: also draw the view into this PNG.")
    ] = None,
    fmt: Annotated[
        Literal["table", "csv", "json", "parquet", "netcdf"],
        typer.Option("--format", help="The output's format; netcdf: the runs as ArviZ data (-o FILE)."),
    ] = "table",
    out_arg: Annotated[
        str | None, typer.Option("--out", "-o", help="Write to this file or folder (DIR/) instead of stdout.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing output file.")] = False,
    wide: Annotated[
        bool, typer.Option("--wide", help="A table with every column and full run names, at any width.")
    ] = False,
    columns: Annotated[
        str | None, typer.Option("--columns", help="A table of these columns only, e.g. run,feasible,status.")
    ] = None,
    phase: Annotated[
        Literal["sampling", "burn_in", "all"],
        typer.Option("--phase", help="With --format netcdf or --view mcmc: the iterations exported."),
    ] = "sampling",
) -> None:
    """Feasible-grasp counts and diagnostics of recorded runs: one row per run, grouped, as Table II/III, or where
    proposals fail (--view)."""
    options = dict(locals())  # the command's options, by the names stats_command takes
    from kamlog.analysis.commands import stats_command

    _echo(stats_command(**options))


def _echo(printed) -> None:
    """Print a command's :class:`kamlog.analysis.commands.Printed`: its text on stdout, its notes on stderr."""
    for text in printed.out:
        typer.echo(text, nl=False)
    for line in printed.err:
        typer.echo(line, err=True)


@app.command()
@user_errors
def grasps(
    paths: Annotated[
        list[Path] | None,
        typer.Argument(help="Run recordings or folders (searched recursively for *.mcap) [recordings/]."),
    ] = None,
    top: Annotated[int | None, typer.Option("--top", help="Keep the K best grasps (by ε) over all runs.")] = None,
    min_epsilon: Annotated[float | None, typer.Option("--min-epsilon", help="Keep grasps with ε ≥ this.")] = None,
    position_tolerance: Annotated[
        float, typer.Option("--position-tolerance", help="One grasp: grasp-frame origins within this (m).")
    ] = 0.01,
    angle_tolerance: Annotated[
        float, typer.Option("--angle-tolerance", help="One grasp: orientations within this (degrees).")
    ] = 10.0,
    fmt: Annotated[Literal["table", "csv", "json", "parquet"], typer.Option("--format", help="The format.")] = "table",
    out_arg: Annotated[
        str | None, typer.Option("--out", "-o", help="Write to this file or folder (DIR/) instead of stdout.")
    ] = None,
    seed_out: Annotated[
        Path | None,
        typer.Option("--seed-out", help="Also write the grasps as a seed file for 'kamlog run --seed-file'."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite existing output files.")] = False,
    object_name: Annotated[str | None, typer.Option("--object", help="List the runs of this object only.")] = None,
    wide: Annotated[bool, typer.Option("--wide", help="A table with every column, at any width.")] = False,
    columns: Annotated[str | None, typer.Option("--columns", help="A table of these columns only.")] = None,
) -> None:
    """The distinct feasible grasps of runs: feasible evaluations clustered by pose, each cluster's best ε."""
    options = dict(locals())  # the command's options, by the names grasps_command takes
    from kamlog.analysis.commands import grasps_command

    _echo(grasps_command(**options))


@app.command()
@user_errors
def report(
    folder: Annotated[Path, typer.Argument(metavar="DIR", help="A folder of runs, or a 'kamlog reproduce' output.")],
    out: Annotated[str, typer.Option("--out", "-o", help="The HTML file or folder (DIR/) to write.")] = "report.html",
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing report.")] = False,
) -> None:
    """One self-contained HTML page of a folder of runs: runs table, Tables II/III, figures, best grasps."""
    from kamlog.analysis.report import report as write_report
    from kamlog.analysis.steps import Steps
    from kamlog.outputs import output_path

    steps = Steps("report")
    try:
        written = write_report(folder, output_path(out, "report.html") or out, force=force, progress=steps)
    finally:
        steps.close()
    typer.echo(f"wrote {written}")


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
    from kamlog.outputs import output_path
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
    port: Annotated[int, typer.Option("--port", min=1, max=65535, help="With --serve: the gRPC server's port.")] = 9876,
    web_port: Annotated[
        int, typer.Option("--web-port", min=1, max=65535, help="With --serve: the web viewer's port.")
    ] = 9090,
    browser: Annotated[bool, typer.Option("--browser/--no-browser", help="With --serve: open a browser.")] = True,
) -> None:
    """Replay a run in Rerun: object, rims, hand, proposals, chain, contacts and time series."""
    if spawn and to == "rerun":  # first, in a fraction of a second: no display or no viewer is one line
        from kamlog.views.live.spec import native_viewer

        native_viewer("replay --spawn", elsewhere="write an .rrd: omit --spawn")
    from kamlog.analysis.replay import ReplayServer, default_output
    from kamlog.analysis.replay import replay as do_replay
    from kamlog.outputs import check_not_input, output_path

    default = run_path.with_suffix(".foxglove.mcap") if to == "foxglove" else default_output(run_path)
    target = output_path(out, default.name)
    check_not_input(target, [run_path], "recording")
    if to == "foxglove":
        from kamlog.views.foxglove_view import export

        if spawn or serve:
            raise KamlogError("--to foxglove writes a file; --spawn and --serve are for Rerun")
        from kamlog.channels import RUN_CONFIG
        from kamlog.recording import read
        from kamlog.recording.guard import guarded

        read(run_path, topics=[RUN_CONFIG.topic]).check_usable("replay --to foxglove", allow_damaged=allow_damaged)
        with guarded(run_path, "export it"):
            typer.echo(f"wrote {export(run_path, target, force=force)[0]}")
        return
    if to != "rerun":
        raise KamlogError(f"--to {to}: choose rerun or foxglove")
    result = do_replay(
        run_path, target, spawn=spawn, serve=serve, force=force, allow_damaged=allow_damaged, port=port,
        web_port=web_port, open_browser=browser,
    )  # fmt: skip
    if isinstance(result, ReplayServer):
        typer.echo(f"serving {run_path} at {result.url}, web viewer {result.web_url}; Ctrl-C to stop", err=True)
        result.wait()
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
    wide: Annotated[
        bool, typer.Option("--wide", help="Tables with every column, at any width (default: fit the terminal).")
    ] = False,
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
    from kamlog.arguments import parse_ray_resources
    from kamlog.config import RunConfig, read_toml
    from kamlog.outputs import check_output_folder
    from kamlog.progress import GridProgress

    check_output_folder(out)
    values = read_toml(config) if config is not None else {}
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
        ray_resources=parse_ray_resources(ray_resources),
        progress=GridProgress(quiet=quiet),
    )
    typer.echo(result.text(wide=wide))
    if not result.report.ok:
        raise typer.Exit(1)


@app.command()
@user_errors
def verify(
    run_path: Annotated[Path, typer.Argument(metavar="RUN.mcap", help="The run recording to re-execute.")],
    prior: Annotated[
        Path | None, typer.Option("--prior", help="The recording's prior (a run), if not at its recorded path.")
    ] = None,
    seed_file: Annotated[
        Path | None, typer.Option("--seed-file", help="The recording's seed file, if not at its recorded path.")
    ] = None,
) -> None:
    """Re-execute a recording's configuration and seed; print identical (exit 0) or the first difference (exit 1)."""
    from kamlog.verify import verify as check

    if prior is not None and seed_file is not None:
        raise KamlogError("--prior and --seed-file both name the recording's prior; give one")
    verdict = check(run_path, prior=prior or seed_file)
    typer.echo(verdict.line())
    if not verdict.identical:
        raise typer.Exit(1)


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
