"""Which columns a fitted terminal table shows: the exact header of a small hand-made table at given widths."""

from __future__ import annotations

import polars as pl
import pytest

from kamlog.analysis.terminal import TerminalTable, fit_table

# run identifies a row; const has one value in every row; bravo_wide_column is the widest
TABLE = pl.DataFrame(
    {"run": ["r1", "r2"], "alpha": [1, 2], "bravo_wide_column": ["x", "y"], "const": [7, 7], "delta": [3.5, 4.25]}
)
PRIORITY = ("const", "delta", "bravo_wide_column", "alpha")
"""Most informative first; const goes last all the same, having one value: delta, bravo, alpha, const."""


@pytest.mark.parametrize(
    ("width", "header"),
    [
        (15, "│ run │"),
        (16, "│ run ┆ delta  │"),
        (30, "│ run ┆ delta  │"),
        (43, "│ run ┆ bravo_wide_column ┆ delta  │"),
        (44, "│ run ┆ alpha ┆ bravo_wide_column ┆ delta  │"),
        (51, "│ run ┆ alpha ┆ bravo_wide_column ┆ delta  │"),
        (52, "│ run ┆ alpha ┆ bravo_wide_column ┆ const ┆ delta  │"),
    ],
)
def test_the_header_at_each_width(width, header):
    """The identifying column, then the priority order with the constant column last, up to the first
    column that does not fit (at 30 alpha would fit, but bravo_wide_column came first and did not); the
    shown columns in the frame's order; a table exactly as wide as the width fits.

    Guards against the priority order ignored or the constant column kept in its place (16: ``run
    const``), a fill that skips a column that does not fit and goes on (30: ``run alpha delta``), the
    columns shown in priority order (43: ``run delta bravo_wide_column``), and ``<`` for ``≤`` (16, 52)."""
    text = fit_table(TABLE, width=width, priority=PRIORITY)
    assert text.splitlines()[1] == header
    assert max(len(line) for line in text.splitlines()) <= width
    assert TerminalTable(TABLE, priority=PRIORITY).text(width=width) == text


def test_the_whole_text_at_one_width():
    """The table and its footer at 40 characters, as a terminal shows them."""
    assert fit_table(TABLE, width=40, priority=PRIORITY) == (
        "┌─────┬───────────────────┬────────┐\n"
        "│ run ┆ bravo_wide_column ┆ delta  │\n"
        "╞═════╪═══════════════════╪════════╡\n"
        "│ r1  ┆ x                 ┆ 3.5000 │\n"
        "│ r2  ┆ y                 ┆ 4.2500 │\n"
        "└─────┴───────────────────┴────────┘\n"
        "2 column(s) left out to fit 40\n"
        "characters: alpha, const; choose with\n"
        "--columns (e.g. --columns run,alpha) or\n"
        "show all with --wide\n"
    )


def test_without_a_priority_the_frame_s_order_fills_and_a_constant_column_keeps_its_place():
    """With no priority the columns fill in the frame's order, the constant one in its place.

    Guards against the constant-last rule applied without a priority (a table whose order is its
    priority, such as a runs table, would lose its middle columns first)."""
    assert fit_table(TABLE, width=43).splitlines()[1] == "│ run ┆ alpha ┆ bravo_wide_column ┆ const │"
    assert fit_table(TABLE, width=42).splitlines()[1] == "│ run ┆ alpha ┆ bravo_wide_column │"


def test_columns_the_priority_does_not_name_follow_in_the_frame_s_order():
    """A priority naming only delta: delta first, then the others in the frame's order (alpha, then
    bravo_wide_column, which does not fit at 30), the constant one last.

    Guards against the unnamed columns dropped (only ``run delta`` at any width)."""
    assert fit_table(TABLE, width=30, priority=("delta",)).splitlines()[1] == "│ run ┆ alpha ┆ delta  │"
    assert fit_table(TABLE, width=52, priority=("delta",)).splitlines()[1] == (
        "│ run ┆ alpha ┆ bravo_wide_column ┆ const ┆ delta  │"
    )


def test_a_long_string_is_cut_at_200_characters_or_to_the_width():
    """A 250-character run name shows its first 200 characters and ``…`` on a wide terminal; at 100
    characters it is cut by thirds until the table fits (88 characters).

    Guards against another cut on a wide terminal and a first column that overflows a narrow one."""
    name = "r" * 120 + "x" * 130
    frame = pl.DataFrame({"run": [name, "b"], "n": [1, 2]})
    assert fit_table(frame, width=1000).splitlines()[3] == f"│ {name[:200]}… ┆ 1 │"
    assert fit_table(frame, width=100).splitlines()[3] == f"│ {name[:88]}… ┆ 1 │"


def test_the_width_of_a_pipe_and_of_a_narrow_terminal(monkeypatch):
    """Piped (no terminal, no ``COLUMNS``) a table is 100 characters wide; ``COLUMNS`` is taken, but never
    below 40.

    Guards against another piped width (every piped table's columns would change) and a lost minimum."""
    from kamlog.analysis import terminal

    def no_terminal(*args):
        raise OSError("not a terminal")

    monkeypatch.delenv("COLUMNS", raising=False)
    monkeypatch.setattr("os.get_terminal_size", no_terminal)
    assert terminal.terminal_width() == 100
    monkeypatch.setenv("COLUMNS", "30")
    assert terminal.terminal_width() == 40
    monkeypatch.setenv("COLUMNS", "132")
    assert terminal.terminal_width() == 132


def test_notes_are_wrapped_at_spaces_never_inside_a_hyphenated_name():
    """A footer note is wrapped to the width at spaces: a name such as ``approach-none`` or an option
    such as ``--columns`` stays whole, in a fitted and in a folded table alike.

    Guards against textwrap's default, which breaks after a hyphen (``approach-`` / ``none``)."""
    from kamlog.analysis.terminal import fold_table

    small = TABLE.select("run", "delta")  # 16 characters wide: the table fits, the note does not
    note = "x" * 30 + " approach-none"
    for text in (fit_table(small, width=40, notes=(note,)), fold_table(small, [("delta",)], width=40, notes=(note,))):
        assert text.splitlines()[-2:] == ["x" * 30, "approach-none"], text
