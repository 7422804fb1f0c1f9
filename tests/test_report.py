"""`kamlog report`: one self-contained HTML page: every image decodes, nothing outside it is referenced."""

from __future__ import annotations

import base64
import html
import io
import re
from html.parser import HTMLParser

import pytest
from grasp_like import write_grasp_like
from PIL import Image
from typer.testing import CliRunner

from kamlog.analysis.experiments import reproduce
from kamlog.analysis.report import report
from kamlog.cli import app
from kamlog.config import RunConfig
from kamlog.errors import KamlogError


class _References(HTMLParser):
    """Every URL-valued attribute and tag of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.tables: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for name, value in attrs:
            if name in ("src", "href", "srcset", "action", "data", "poster", "background") and value is not None:
                self.urls.append((tag, name, value))
            if tag == "table" and name == "class":
                self.tables.append(value or "")


def _check_self_contained(page: str) -> list[Image.Image]:
    parser = _References()
    parser.feed(page)
    images = []
    for tag, name, value in parser.urls:
        if tag == "img" and name == "src":
            assert value.startswith("data:image/png;base64,"), value[:60]
            image = Image.open(io.BytesIO(base64.b64decode(value.split(",", 1)[1], validate=True)))
            image.load()  # decodes the whole PNG
            assert image.width > 100 and image.height > 100
            images.append(image)
        else:
            assert name == "href" and value.startswith("#"), (tag, name, value)  # in-page links only
    assert "link" not in parser.tags and "iframe" not in parser.tags
    # no script or style is loaded from elsewhere, and no CSS reaches out
    assert not re.search(r"<script[^>]*\bsrc=", page)
    assert "url(" not in page and "@import" not in page
    assert "sortable" in parser.tables
    return images


def test_a_folder_of_runs_makes_one_self_contained_page(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    for seed in (1, 2):
        write_grasp_like(runs / f"plate_k{seed}.mcap", iterations=300, burn_in=100, seed=seed)
    write_grasp_like(runs / "plate_rw.mcap", iterations=300, burn_in=0, sampler="rw", seed=3)
    out = report(runs, tmp_path / "report.html")
    page = out.read_text()
    images = _check_self_contained(page)
    assert len(images) == 3  # reasons, rim, feasible over the iterations
    for section in ("Runs", "Why proposals ended as they did", "Feasible proposals over the iterations", "Best grasps"):
        assert f"<h2>{section}</h2>" in page
    assert "plate_k1" in page and "clustered at 1 cm, 10°" in page
    assert out.stat().st_size < 10 * 2**20
    with pytest.raises(KamlogError, match="already exists"):
        report(runs, out)


def test_a_reproduction_gets_its_tables_and_claims(tmp_path):
    grid = tmp_path / "grid"
    reproduce("table2", out=grid, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
              executor="inline")  # fmt: skip
    result = CliRunner().invoke(app, ["report", str(grid), "-o", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    page = (tmp_path / "r.html").read_text()
    images = _check_self_contained(page)
    assert len(images) == 2  # Table II beside the paper, feasible over the iterations
    assert "Table II: feasible grasps during grasp learning" in page and "claims" in page
    assert "MCMC Kameleon [1000,np]" in page  # the grid's labels, not the scaled burn-in
    missing = CliRunner().invoke(app, ["report", str(tmp_path / "nothing"), "-o", str(tmp_path / "x.html")])
    assert missing.exit_code == 2 and "not a folder" in missing.stderr


def _section(page: str, key: str) -> str:
    """The HTML of one ``<section id=key>`` of a page ('' when it has none)."""
    found = re.search(rf'<section id="{key}">(.*?)</section>', page, re.S)
    return found.group(1) if found else ""


def test_failed_and_skipped_tasks_head_the_page_with_their_errors(tmp_path, monkeypatch):
    from kamlog.analysis import experiments
    from kamlog.analysis.tasks import Task

    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(b"\x89MCAP0\r\n" + bytes(200))  # MCAP magic, then nothing readable
    bad = "table2/plate/rw/seed0"  # the prior of two [.,p] rows: they are skipped
    protocol = experiments.protocol

    def broken(*args, **kwargs):
        return [
            Task(t.name, t.path, t.config.replace(prior=str(corrupt)), deps=t.deps, labels=t.labels)
            if t.name == bad
            else t
            for t in protocol(*args, **kwargs)
        ]

    monkeypatch.setattr(experiments, "protocol", broken)
    grid = tmp_path / "grid"
    done = reproduce("table2", out=grid, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
                     executor="inline")  # fmt: skip
    failed, skipped = done.report.failed, done.report.skipped
    assert [o.name for o in failed] == [bad] and len(skipped) == 2
    page = report(grid, tmp_path / "r.html").read_text()
    unfinished = _section(page, "unfinished")
    assert page.index('<section id="unfinished">') < page.index('<section id="runs">')  # at the top
    assert "Failed and skipped tasks" in unfinished and "1 failed, 2 skipped" in unfinished
    assert html.escape(failed[0].error) in unfinished
    for outcome in skipped:
        assert outcome.name in unfinished and html.escape(outcome.error) in unfinished
    assert unfinished.index(bad) < unfinished.index(skipped[0].name)  # the cause before what it stopped

    monkeypatch.undo()
    clean = tmp_path / "clean"
    reproduce("table2", out=clean, base=RunConfig(target="gaussian", kernel_width=1.0), iterations_scale=0.01,
              executor="inline")  # fmt: skip
    assert 'id="unfinished"' not in report(clean, tmp_path / "clean.html").read_text()
    (clean / "reproduce.json").write_text("{not json")
    with pytest.raises(KamlogError, match=r"reproduce\.json: not readable"):
        report(clean, tmp_path / "clean.html", force=True)
