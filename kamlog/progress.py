"""Progress display for ``kamlog run``: a rich bar on a terminal, plain lines otherwise.

The bar shows iterations/s, feasible grasps so far, the acceptance rate and the temperature. Off a
terminal (a pipe, a log file, CI) it prints a plain line every 10 % instead; ``--quiet`` prints only
the summary.
"""

from __future__ import annotations

import sys
import time

from kamlog.runner import RunResult, run


def _summary(result: RunResult) -> str:
    where = result.path if result.path is not None else "(no file)"
    rate = result.iterations_completed / result.wall_seconds if result.wall_seconds > 0 else 0.0
    lines = [
        f"{where}",
        f"  status {result.status}: {result.iterations_completed}/{result.config.iterations} iterations "
        f"in {result.wall_seconds:.1f} s ({rate:.0f} it/s), --rng-seed {result.config.rng_seed}",
    ]
    if result.config.target == "grasp":
        lines.append(
            f"  feasible grasps {result.feasible_proposals} (sampling phase {result.feasible_sampling}), "
            f"best epsilon {result.best_epsilon:.4f}"
        )
        if result.feasible_proposals == 0 and result.status == "completed":
            # Measured (README): 19 of 20 default plate runs on fresh seeds found one.
            lines.append("  no feasible grasp this time (1 of 20 default plate runs on fresh seeds found none);")
            lines.append("  try another --rng-seed, or more --iterations (see the README)")
    lines.append(f"  acceptance rate {result.acceptance_rate:.3f}")
    return "\n".join(lines)


def run_with_progress(config, *, out=None, force=False, quiet=False, view=None) -> RunResult:
    """``kamlog.runner.run`` with a progress display and a printed summary (``view``: a live view spec, see ``run``)."""
    if quiet:
        result = run(config, out=out, force=force, view=view)
    elif sys.stderr.isatty():
        result = _run_rich(config, out, force, view)
    else:
        result = _run_plain(config, out, force, view)
    print(_summary(result))
    return result


def _stats(done: int, tally, temperature: float, grasp: bool = True) -> str:
    acc = tally.accepted / done if done else 0.0
    feasible = f"feasible {tally.feasible}  " if grasp else ""
    return f"{feasible}acc {acc:.2f}  T {temperature:.3f}"


def _run_rich(config, out, force, view=None) -> RunResult:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[speed]} it/s"),
        TextColumn("{task.fields[stats]}"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task(config.object if config.target == "grasp" else config.target, total=config.iterations, speed="-", stats="")
        t_start = time.perf_counter()
        last = [0.0]

        def progress(done, tally, temperature):
            now = time.perf_counter()
            if now - last[0] < 0.1 and done < config.iterations:
                return  # redrawing every iteration would cost more than a cheap evaluation
            last[0] = now
            speed = f"{done / (now - t_start):.0f}" if now > t_start else "-"
            bar.update(task, completed=done, speed=speed, stats=_stats(done, tally, temperature, config.target == "grasp"))

        return run(config, out=out, force=force, progress=progress, view=view)


def _run_plain(config, out, force, view=None) -> RunResult:
    step = max(1, config.iterations // 10)
    t_start = time.perf_counter()

    def progress(done, tally, temperature):
        if done % step == 0 or done == config.iterations:
            elapsed = time.perf_counter() - t_start
            print(
                f"  {done}/{config.iterations} it  {done / elapsed if elapsed else 0:.0f} it/s  {_stats(done, tally, temperature, config.target == 'grasp')}",
                file=sys.stderr,
                flush=True,
            )

    return run(config, out=out, force=force, progress=progress, view=view)
