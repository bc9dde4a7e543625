"""`hybridfab report`: Markdown + self-contained HTML; failed and timed-out runs are shown, never dropped."""

from __future__ import annotations

import textwrap
from html.parser import HTMLParser
from pathlib import Path

import pytest

from hybridfab.benchmarks.study.store import read_rows
from hybridfab.benchmarks.study.sweep import run_sweep
from hybridfab.cli import main

DATA = Path(__file__).resolve().parent / "data" / "tsplib"

STUDY = f"""
[study]
name = "report-check"
time_limit_s = 0.5
seeds = [0]

[[instances]]
stage = "tsp"
generator = "random_points"
params = {{ n = 9 }}
seeds = [0, 1]

[[instances]]
stage = "tsp"
files = ["{DATA / 'berlin52.tsp'}"]

[[solvers]]
stage = "tsp"
name = "two_opt"
backend = {{ kicks = 30 }}

[[solvers]]
stage = "tsp"
name = "mtz"            # times out on berlin52 within 0.5 s

[[solvers]]
stage = "tsp"
name = "circuit"
label = "circuit-bad"
backend = {{ no_such_parameter = 1 }}   # fails on every instance

[[instances]]
stage = "transition"
generator = "random_transition"
seeds = [0]

[[solvers]]
stage = "transition"
name = "stop"

[[solvers]]
stage = "transition"
name = "closed_form"
"""


class Tables(HTMLParser):
    """Collect every table row's cell texts and every image source."""

    def __init__(self):
        super().__init__()
        self.rows, self.images, self._row, self._cell = [], [], None, None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = ""
        elif tag == "img":
            self.images.append(dict(attrs).get("src", ""))

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(self._cell)
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("report")
    study = tmp / "study.toml"
    study.write_text(textwrap.dedent(STUDY))
    out = tmp / "sweep"
    run_sweep(study, out, workers=2, quiet=True)
    return out


def test_report_renders_every_row_and_shows_failures(sweep, tmp_path, capsys):
    rows, _ = read_rows(sweep)
    assert len(rows) == 3 * 3 + 2
    bad = [r for r in rows if r["label"] == "circuit-bad"]
    assert len(bad) == 3 and all(r["status"] == "error" and r["message"] for r in bad)
    mtz = next(r for r in rows if r["solver"] == "mtz" and r["instance"] == "berlin52")
    assert mtz["status"] in ("feasible", "no_solution") and mtz["stop_reason"] == "time_limit"

    out = tmp_path / "rep"
    assert main(["report", str(sweep), "--out", str(out)]) == 0
    assert "report.html" in capsys.readouterr().out
    page = Tables()
    page.feed((out / "report.html").read_text())
    page.close()
    cells = {(r[0], r[3]): r for r in page.rows if len(r) == 12 and r[4] in ("exact", "heuristic")}
    expected = {(r["instance"], r["label"]) for r in rows}
    assert set(cells) == expected
    for inst in ("random_points-n9-s0", "random_points-n9-s1", "berlin52"):
        assert "1 error" in cells[(inst, "circuit-bad")][6]
        assert cells[(inst, "circuit-bad")][11]  # the message is in the notes column
    assert cells[("berlin52", "mtz")][6] in ("1 feasible", "1 no_solution")
    assert "7542 (optimum)" in cells[("berlin52", "two_opt")][2]
    summary = [r for r in page.rows if r and r[0] == "circuit-bad"]
    assert summary and summary[0][7] == "3"  # the error column of the per-solver table
    assert len(page.images) == 8 and all(s.startswith("data:image/png;base64,") for s in page.images)
    for stage in ("tsp", "transition"):
        for kind in ("profile", "ratio_profile", "gap_time", "gap_bands"):
            png = out / f"{stage}_{kind}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "report.md").read_text()
    assert "## Fairness rules" in md and "same wall-clock time limit" in md
    assert "study sha256" in md and "ortools" in md
    assert md.count("| berlin52 |") >= 3
    # a time-budget study: the report says which rows depend on the machine
    assert "Time budgets: the rows of heuristics" in md and "stopped on their time limit" in md
    assert "virtual best" in md and "SGM time s (shift" in md and "primal integral" in md
    html_text = (out / "report.html").read_text()
    assert "http://" not in html_text and "https://" not in html_text  # works offline


def test_report_errors_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none"), "--out", str(tmp_path / "rep")]) == 2
    assert "no results file" in capsys.readouterr().err
    (tmp_path / "results.jsonl").write_text("not json\n")
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "rep")]) == 2
    assert "holds no rows" in capsys.readouterr().err


def test_report_reads_the_parquet_copy_like_the_json_lines(sweep, tmp_path, capsys):
    pytest.importorskip("pyarrow", reason="the sweep writes results.parquet only with pyarrow")
    pq = sweep / "results.parquet"
    assert pq.is_file()
    from_json, _ = read_rows(sweep / "results.jsonl")
    from_pq, bad = read_rows(pq)
    assert bad == 0 and len(from_pq) == len(from_json)
    key = lambda r: r["key"]  # noqa: E731
    for a, b in zip(sorted(from_json, key=key), sorted(from_pq, key=key)):
        assert {k: v for k, v in a.items() if v is not None} == b
    out = tmp_path / "rep_pq"
    assert main(["report", str(pq), "--out", str(out)]) == 0
    assert (out / "report.md").read_text().count("berlin52") >= 1
    assert "unreadable" not in capsys.readouterr().err


def test_report_of_a_damaged_parquet_file_is_one_line(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    f = tmp_path / "results.parquet"
    f.write_bytes(b"PAR1" + b"\0" * 50)
    assert main(["report", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot read the Parquet file" in err[0]
