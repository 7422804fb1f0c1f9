"""Tables that fit the terminal: the columns that fit its width, in order of importance, and a footer
naming the ones left out and how to see them.

The width is ``shutil.get_terminal_size`` (``COLUMNS`` first, then the terminal; 100 when piped). A
table keeps its identifying columns (``keep``), then adds the others in the order given (with a
``priority``, those with one value in every row last) until one does not fit; the shown columns keep
the frame's order. ``--columns`` picks columns by name and ``--wide`` shows every column at any
width; a table of column groups (:func:`fold_table`) is folded into stacked tables of whole groups
instead. Only the terminal text is fitted: csv, json and parquet hold every column.
"""

from __future__ import annotations

import shutil
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import polars as pl

from kamlog.errors import KamlogError

PIPED_WIDTH = 100
"""The width of a table when the output is not a terminal (and ``COLUMNS`` is not set)."""
MIN_WIDTH = 40


def terminal_width() -> int:
    """The terminal's width in characters (``COLUMNS`` if set; 100 when piped)."""
    return max(MIN_WIDTH, shutil.get_terminal_size((PIPED_WIDTH, 24)).columns)


def render(df: pl.DataFrame, *, string_length: int = 200) -> str:
    """A frame as aligned text (every row, no shape or types), without a trailing newline."""
    with pl.Config(
        tbl_rows=-1,
        tbl_cols=-1,
        tbl_width_chars=10_000,  # never narrower than the table (polars' limit is 65535)
        fmt_str_lengths=string_length,
        tbl_hide_column_data_types=True,
        tbl_hide_dataframe_shape=True,
        float_precision=4,
    ):
        return str(df)


def middle_ellipsis(text: str, length: int) -> str:
    """``text`` at most ``length`` characters long, its middle replaced by ``…`` (its ends tell names apart)."""
    if len(text) <= length:
        return text
    head = (length - 1) // 3
    return text[:head] + "…" + text[len(text) - (length - 1 - head) :]


def text_width(text: str) -> int:
    return max((len(line) for line in text.splitlines()), default=0)


def pick_columns(df: pl.DataFrame, columns: Sequence[str]) -> pl.DataFrame:
    """``--columns a,b,c``: those columns, in that order.

    Raises:
        KamlogError: a name that is not a column of the table.
    """
    unknown = [c for c in columns if c not in df.columns]
    if unknown:
        raise KamlogError(f"--columns: no column {', '.join(unknown)} in this table; known: {', '.join(df.columns)}")
    return df.select(list(dict.fromkeys(columns)))


def fit_table(
    df: pl.DataFrame,
    *,
    width: int | None = None,
    keep: int = 1,
    priority: Sequence[str] | None = None,
    notes: Sequence[str] = (),
    columns_option: bool = True,
) -> str:
    """``df`` as text no wider than ``width``, with a footer for what had to go.

    Args:
        df: the terminal view of a table (strings and numbers).
        width: the width to fit (default :func:`terminal_width`).
        keep: the leading columns that identify a row; kept while at least one fits.
        priority: the other columns, most informative first (default: the frame's order).
        notes: lines for the footer (e.g. that run names are shortened), wrapped to the width.
        columns_option: the command has ``--columns`` (the footer offers it).

    Returns:
        The table, then the footer lines, each at most ``width`` characters, ending in a newline.
    """
    width = width or terminal_width()
    identifying = list(df.columns[:keep])
    others = [c for c in (priority or df.columns) if c in df.columns and c not in identifying]
    others += [c for c in df.columns if c not in identifying and c not in others]
    if priority:  # a column with one value in every row says least about the rows: after the others
        others.sort(key=lambda c: df.height > 1 and df[c].n_unique() == 1)
    chosen = list(identifying)
    length = 200  # the longest string cell; shortened only when the first column alone is too wide

    def fits(columns: list[str]) -> bool:
        return text_width(render(df.select(columns), string_length=length)) <= width

    while not fits(chosen[:1]) and length > 4:
        length = length * 2 // 3
    while len(chosen) > 1 and not fits(chosen):
        chosen.pop()
    for column in others:  # in order, up to the first that does not fit: what is shown is predictable
        if not fits([c for c in df.columns if c in chosen or c == column]):
            break
        chosen.append(column)
    text = render(df.select([c for c in df.columns if c in chosen]), string_length=length)
    left_out = [c for c in df.columns if c not in chosen]
    footer = list(notes)
    if left_out:
        choose = f"choose with --columns (e.g. --columns {chosen[0]},{left_out[0]}) or " if columns_option else ""
        footer.append(
            f"{len(left_out)} column(s) left out to fit {width} characters: {', '.join(left_out)}; "
            f"{choose}show all with --wide"
        )
    lines = [text] + [line for note in footer for line in textwrap.wrap(note, width, break_on_hyphens=False)]
    return "\n".join(lines) + "\n"


def fold_table(
    df: pl.DataFrame,
    groups: Sequence[Sequence[str]],
    *,
    width: int | None = None,
    keep: int = 1,
    notes: Sequence[str] = (),
    columns_option: bool = True,
) -> str:
    """``df`` as stacked tables no wider than ``width``: the ``keep`` columns, then as many whole ``groups``
    (e.g. an object's columns) as fit; a group too wide on its own is fitted by :func:`fit_table`. In a
    stacked table of one group, its columns named ``<its first column> ...`` lose that prefix (``pan
    paper``: ``paper``), since its first column names them.

    Returns:
        The tables one after another, then the ``notes`` wrapped to the width, ending in a newline.
    """
    width = width or terminal_width()
    identifying = list(df.columns[:keep])
    if text_width(render(df)) <= width:
        blocks = [df.columns]
    else:
        blocks = []
        for group in groups:
            if blocks and text_width(render(df.select(*blocks[-1], *group))) <= width:
                blocks[-1] = [*blocks[-1], *group]
            else:
                blocks.append([*identifying, *group])
    texts = []
    for block in blocks:
        part = df.select(block)
        rest = tuple(block[len(identifying) :])
        renamed = len(blocks) > 1 and rest in {tuple(g) for g in groups}  # one group: its first column names it
        if renamed:
            part = part.rename({c: c[len(rest[0]) + 1 :] for c in rest[1:] if c.startswith(rest[0] + " ")})
        if text_width(render(part)) <= width:
            texts.append(render(part))
        else:  # --columns takes the frame's names, not the shortened ones
            texts.append(fit_table(part, width=width, keep=keep, columns_option=columns_option and not renamed))
    lines = [text.rstrip("\n") for text in texts]
    lines += [line for note in notes for line in textwrap.wrap(note, width, break_on_hyphens=False)]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class TerminalTable:
    """A table's terminal view and how to fit it (see :func:`fit_table`).

    Attributes:
        frame: the columns a terminal may show, in display order.
        keep: the leading columns that identify a row.
        priority: the other columns, most informative first.
        notes: footer lines (e.g. that run names are shortened).
        columns_option: the command has ``--columns`` (the footer offers it).
        groups: columns that belong together (an object's mean, range and paper count): when given, a
            table too wide for the terminal is folded into stacked tables of whole groups
            (:func:`fold_table`) instead of losing columns.
    """

    frame: pl.DataFrame
    keep: int = 1
    priority: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    columns_option: bool = True
    groups: tuple[tuple[str, ...], ...] = ()

    def text(self, *, width: int | None = None, wide: bool = False, columns: Sequence[str] | None = None) -> str:
        """The table fitted to ``width``; every column with ``wide``; the named ``columns`` as they are."""
        if columns:
            return render(pick_columns(self.frame, columns)) + "\n"
        if wide:
            return render(self.frame) + "\n"
        if self.groups:
            return fold_table(
                self.frame,
                self.groups,
                width=width,
                keep=self.keep,
                notes=self.notes,
                columns_option=self.columns_option,
            )
        return fit_table(
            self.frame,
            width=width,
            keep=self.keep,
            priority=self.priority,
            notes=self.notes,
            columns_option=self.columns_option,
        )
