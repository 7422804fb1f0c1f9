"""Progress displays: a rich bar on a terminal, plain lines otherwise.

``kamlog run``: the bar shows iterations/s, feasible grasps so far, the acceptance rate and the
temperature. Off a terminal (a pipe, a log file, CI) it prints a plain line every 10 % instead;
``--quiet`` prints only the summary.

``kamlog reproduce`` (any executor): :class:`GridProgress` shows the grid's tasks done / running /
failed with an ETA; off a terminal one line per finished task with the same counts.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from kamlog.runner import RunResult, run

if TYPE_CHECKING:
    from rich.progress import Progress

    from kamlog.analysis.tasks import Task, TaskOutcome


def best_epsilon(feasible: int, best: float) -> str:
    """The best ε as a summary prints it: ``none`` without a feasible grasp (``kamlog stats`` has null there)."""
    return f"{best:.4f}" if feasible else "none"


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
            f"best epsilon {best_epsilon(result.feasible_proposals, result.best_epsilon)}"
        )
        if result.feasible_proposals == 0 and result.status == "completed":
            lines.append("  no feasible grasp this time: try another --rng-seed, or more --iterations")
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
        task = bar.add_task(
            config.object if config.target == "grasp" else config.target, total=config.iterations, speed="-", stats=""
        )
        t_start = time.perf_counter()
        last = [0.0]

        def progress(done, tally, temperature):
            now = time.perf_counter()
            if now - last[0] < 0.1 and done < config.iterations:
                return  # redrawing every iteration would cost more than a cheap evaluation
            last[0] = now
            speed = f"{done / (now - t_start):.0f}" if now > t_start else "-"
            bar.update(
                task, completed=done, speed=speed, stats=_stats(done, tally, temperature, config.target == "grasp")
            )

        return run(config, out=out, force=force, progress=progress, view=view)


def _run_plain(config, out, force, view=None) -> RunResult:
    step = max(1, config.iterations // 10)
    t_start = time.perf_counter()

    def progress(done, tally, temperature):
        if done % step == 0 or done == config.iterations:
            elapsed = time.perf_counter() - t_start
            print(
                f"  {done}/{config.iterations} it  {done / elapsed if elapsed else 0:.0f} "
                f"it/s  {_stats(done, tally, temperature, config.target == 'grasp')}",
                file=sys.stderr,
                flush=True,
            )

    return run(config, out=out, force=force, progress=progress, view=view)


class GridProgress:
    """The progress of a grid: ``progress=`` of :func:`kamlog.analysis.executors.execute`, which calls
    :meth:`begin`, :meth:`started` and :meth:`finished` as the grid runs and :meth:`end` after it.

    The ETA weighs tasks by their iterations (a seed extraction counts as 1) and extrapolates the
    time the finished ones took since the first one started; kept tasks count as done and take no
    time. Failed and skipped tasks get their one line above the bar (or among the plain lines) also
    when ``quiet``, which hides everything else.

    Args:
        quiet: only failed and skipped tasks, no bar.
        terminal: draw a rich bar (default: when ``stream`` is a terminal); else one plain line per
            finished task with the counts.
        stream: where to write (default stderr).
    """

    def __init__(self, *, quiet: bool = False, terminal: bool | None = None, stream=None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._quiet = quiet
        self._rich = (self._stream.isatty() if terminal is None else terminal) and not quiet
        self._cost: dict[str, int] = {}
        self._work = self._work_done = self._work_kept = 0
        self.running = self.done = self.failed = 0
        self._t_first: float | None = None
        self._bar: Progress | None = None

    def begin(self, tasks: Sequence[Task]) -> None:
        self._cost = {t.name: t.cost for t in tasks}
        self._work = sum(self._cost.values())
        if self._rich:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(
                TextColumn("[bold]grid"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn(
                    "done  {task.fields[running]} running  {task.fields[failed]} failed  ETA {task.fields[eta]}"
                ),
                TimeElapsedColumn(),
                console=Console(file=self._stream),
            )
            self._bar.start()
            self._bar_task = self._bar.add_task("grid", total=len(tasks), running=0, failed=0, eta="-")

    def started(self, task: Task) -> None:
        if self._t_first is None:
            self._t_first = time.perf_counter()
        self.running += 1
        self._update()

    def finished(self, outcome: TaskOutcome, done: int, total: int) -> None:
        self.done = done
        cost = self._cost.get(outcome.name, 1)
        if outcome.status == "kept":
            self._work_kept += cost
        else:
            self._work_done += cost
        if outcome.status in ("ran", "failed"):
            self.running -= 1
        self.failed += outcome.status == "failed"
        line = f"[{done}/{total}] {outcome.line()}"
        if self._bar is not None:
            if not outcome.ok:
                self._bar.console.print(line, markup=False, highlight=False)
            self._update()
        elif not self._quiet:
            print(f"{line}  ({self.counts()})", file=self._stream, flush=True)
        elif not outcome.ok:
            print(line, file=self._stream, flush=True)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def eta(self) -> float | None:
        """Seconds left, or None before the first task finished."""
        if self._t_first is None or self._work_done == 0:
            return None
        left = self._work - self._work_kept - self._work_done
        return (time.perf_counter() - self._t_first) * left / self._work_done

    def counts(self) -> str:
        return f"{self.running} running, {self.failed} failed, ETA {_clock(self.eta())}"

    def _update(self) -> None:
        if self._bar is not None:
            self._bar.update(
                self._bar_task, completed=self.done, running=self.running, failed=self.failed, eta=_clock(self.eta())
            )


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    seconds = round(seconds)
    return (
        f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
        if seconds >= 3600
        else f"{seconds // 60}:{seconds % 60:02d}"
    )


def run_chains_with_progress(config, chains: int, *, out=None, force=False, quiet=False) -> list:
    """``kamlog.multichain.run_chains`` with one progress display over all chains and a summary."""
    from kamlog.multichain import run_chains, with_seed

    config = with_seed(config)
    total = chains * config.iterations
    failures: list[str] = []

    def failed(outcome) -> None:
        line = f"kamlog: chain {outcome.index} (--rng-seed {outcome.seed}) failed: {outcome.error}"
        failures.append(line)
        print(line, file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    if quiet or not sys.stderr.isatty():
        step = max(1, total // 10)
        shown = [0]

        def plain(done, feasible):
            n = sum(done.values())
            if not quiet and (n - shown[0] >= step or (n == total and shown[0] != total)):
                shown[0] = n
                elapsed = time.perf_counter() - t_start
                print(
                    f"  {n}/{total} it over {chains} chains  {n / elapsed if elapsed else 0:.0f} it/s  "
                    f"feasible {sum(feasible.values())}",
                    file=sys.stderr,
                    flush=True,
                )

        outcomes = run_chains(config, chains, out=out, force=force, on_progress=plain, on_failure=failed)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        columns = (
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("feasible {task.fields[feasible]}"),
            TimeRemainingColumn(),
        )
        with Progress(*columns, transient=False) as bar:
            task = bar.add_task(f"{chains} chains", total=total, feasible=0)

            def rich_progress(done, feasible):
                bar.update(task, completed=sum(done.values()), feasible=sum(feasible.values()))

            outcomes = run_chains(config, chains, out=out, force=force, on_progress=rich_progress, on_failure=failed)
    wall = time.perf_counter() - t_start
    print(_chains_summary(outcomes, config, wall))
    return outcomes


def _chains_summary(outcomes, config, wall: float) -> str:
    lines = []
    for o in outcomes:
        head = f"chain {o.index} --rng-seed {o.seed}: {o.path or '(no file)'}"
        if o.status == "failed":
            lines.append(f"{head}\n  failed: {o.error}")
        else:
            grasp = (
                f"feasible grasps {o.feasible}, best epsilon {best_epsilon(o.feasible, o.best_epsilon)}, "
                if config.target == "grasp"
                else ""
            )
            rate = o.accepted / o.iterations if o.iterations else 0.0
            lines.append(
                f"{head}\n  status {o.status}: {o.iterations}/{config.iterations} iterations, "
                f"{grasp}acceptance {rate:.3f}"
            )
    finished = [o for o in outcomes if o.status != "failed"]
    iterations = sum(o.iterations for o in finished)
    line = (
        f"{len(outcomes)} chains (seeds derived from --rng-seed {config.rng_seed}): {len(finished)} finished, "
        f"{iterations} iterations in {wall:.1f} s ({iterations / wall if wall > 0 else 0:.0f} it/s)"
    )
    if config.target == "grasp":
        best = max((o.best_epsilon for o in finished if o.feasible), default=0.0)
        feasible = sum(o.feasible for o in finished)
        line += f", feasible grasps {feasible}, best epsilon {best_epsilon(feasible, best)}"
    lines.append(line)
    return "\n".join(lines)
