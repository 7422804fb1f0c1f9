"""The paper's Tables II and III: its one run per cell, as published (Zech, Xiong and Piater)."""

from __future__ import annotations

import polars as pl

COLUMNS = {
    "table2": ("pitcher", "pan", "plate"),
    "table3": ("pitcher_tall", "pan_small", "soup_plate", "pitcher_tall_wide", "pan_large", "plate_large"),
}
TITLES = {
    "table2": "Table II: feasible grasps during grasp learning",
    "table3": "Table III: feasible grasps during transfer learning",
}

_T2 = {  # Pitcher, Pan, Plate
    "RW MCMC": (12, 3, 20),
    "MCMC Kameleon [1000,np]": (12, 10, 35),
    "MCMC Kameleon [1000,p]": (2, 34, 20),
    "MCMC Kameleon [2000,np]": (16, 54, 95),
    "MCMC Kameleon [2000,p]": (14, 115, 81),
}
_T3 = {  # upper half (Pitcher, Pan, Plate), then lower half
    "MCMC Kameleon [1000,c]": (3, 53, 117, 3, 29, 45),
    "MCMC Kameleon [0,z from 1000]": (0, 0, 0, 0, 0, 0),
    "MCMC Kameleon [2000,c]": (2, 19, 7, 1, 6, 62),
    "MCMC Kameleon [0,z from 2000]": (4, 68, 0, 0, 41, 0),
}
PUBLISHED: dict[str, dict[str, dict[str, int]]] = {
    "table2": {row: dict(zip(COLUMNS["table2"], values, strict=True)) for row, values in _T2.items()},
    "table3": {row: dict(zip(COLUMNS["table3"], values, strict=True)) for row, values in _T3.items()},
}
"""``PUBLISHED[table][configuration][object]``: the paper's feasible-grasp count of that cell."""


def published(table: str) -> pl.DataFrame:
    """The paper's table in long form: configuration, object, paper."""
    rows = [
        {"configuration": c, "object": o, "paper": v} for c, cells in PUBLISHED[table].items() for o, v in cells.items()
    ]
    return pl.DataFrame(rows, schema={"configuration": pl.String, "object": pl.String, "paper": pl.Int64})
