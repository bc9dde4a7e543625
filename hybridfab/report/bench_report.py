"""``hybridfab report RESULTS --out DIR``: Markdown and a self-contained HTML benchmark report.

RESULTS is a ``results.jsonl`` or the sweep directory holding it (and its ``study.json``
sidecar, which gives the study hash, the machine and the versions). Per stage: the solver x
instance table, a per-solver summary (status counts: failures and time-outs are shown, never
dropped), a gap pivot, a performance profile and gap-versus-time curves. The HTML embeds the
PNG plots as base64 and loads nothing from the network.
"""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

from hybridfab.benchmarks.study.store import read_rows, results_path
from hybridfab.errors import UserError
from hybridfab.report.bench_analysis import STATUSES, StageReport, analyse

FAIRNESS = [
    "Every solver of a stage gets the same wall-clock time limit and the same thread count "
    "(set once per study or per stage, never per solver).",
    "Objectives are recomputed by the problem (`problem.objective(solution)`), never taken from the "
    "solver; a solution with violations counts as `no_solution`.",
    "`optimal` requires a proven bound from an exact solver; a heuristic's or a local NLP "
    "solver's 'optimal' is shown as `optimal†` (a local certificate, not a proof).",
    "Gaps are measured against the known optimum, else the best bound proven by an exact solver, "
    "else the best objective found by any solver (the reference column says which).",
    "Failed, timed-out and unsupported runs stay in the tables (status counts and notes).",
    "Each worker solves a tiny warm-up instance per solver before its first timed row, so backend "
    "imports and JIT compilation are not timed.",
    "Rows that stop on their time limit (stop reason `time_limit`) depend on the machine's speed and "
    "load; rows that stop by their own rule are reproducible from the study file and seed.",
]


def _f(x, spec=".6g") -> str:
    return "–" if x is None else format(x, spec)


def _pct(g) -> str:
    return "–" if g is None else f"{100 * g:.3g}%"


def _counts(c) -> str:
    order = [s for s in (*STATUSES, "optimal†") if c.get(s)]
    return ", ".join(f"{c[s]} {s}" for s in order) or "–"


def load_results(path: str | Path) -> tuple[list[dict], dict, int]:
    p = results_path(path)
    if not p.is_file():
        raise UserError(f"no results file at {p}; run `hybridfab bench STUDY.toml --out DIR` first")
    rows, bad = read_rows(p)
    if not rows:
        raise UserError(f"{p} holds no rows" if not bad else
                        f"{p} holds no rows: none of its {bad} lines is a JSON object; give the results.jsonl "
                        f"or results.parquet of `hybridfab bench`")
    side = p.parent / "study.json"
    meta = {}
    if side.is_file():
        try:
            meta = json.loads(side.read_text())
        except ValueError:
            meta = {}
    return rows, meta, bad


def _tables(sr: StageReport) -> dict[str, tuple[list[str], list[list[str]]]]:
    """name -> (header, rows) of every table of a stage section."""
    main_h = ["instance", "size", "reference", "solver", "kind", "runs", "status", "objective (median)",
              "best", "gap (median)", "time s (mean)", "notes"]
    main = []
    for i in sr.instances:
        ref = sr.refs[i]
        ref_s = "–" if ref.value is None else f"{ref.value:.6g} ({ref.kind})"
        if ref.bound_violated:
            ref_s += " ⚠ objective below bound"
        for lab in sr.labels:
            cell = sr.cells.get((i, lab))
            if cell is None:
                continue
            main.append([i, _f(sr.sizes.get(i), "d") if sr.sizes.get(i) is not None else "–", ref_s, lab,
                         sr.kinds.get(lab, "?"), str(len(cell.rows)), _counts(cell.statuses),
                         _f(cell.median_objective), _f(cell.best_objective), _pct(sr.cell_gap(cell)),
                         f"{cell.mean_time_s:.3g}", "; ".join(cell.errors)[:160]])
    sum_h = ["solver", "kind", "runs", *STATUSES, "solved", "median gap", "max gap", "geo-mean time s"]
    summ = []
    for lab in sr.labels:
        s = sr.summary(lab)
        c = s["counts"]
        opt = str(c.get("optimal", 0)) + (f" + {c['optimal†']}†" if c.get("optimal†") else "")
        summ.append([lab, s["kind"], str(s["runs"]), opt,
                     *(str(c.get(k, 0)) for k in STATUSES[1:]), f"{s['solved']}/{s['runs']}",
                     _pct(s["median_gap"]), _pct(s["max_gap"]), _f(s["geomean_time_s"], ".3g")])
    piv_h = ["instance", *sr.labels]
    piv = []
    for i in sr.instances:
        line = [i]
        for lab in sr.labels:
            cell = sr.cells.get((i, lab))
            if cell is None:
                line.append("–")
                continue
            bad = sum(v for k, v in cell.statuses.items() if k not in ("optimal", "optimal†", "feasible"))
            txt = f"{_pct(sr.cell_gap(cell))} · {cell.mean_time_s:.3g}s"
            line.append(txt + (f" · {bad} failed" if bad else ""))
        piv.append(line)
    return {"Solver × instance": (main_h, main), "Per solver": (sum_h, summ),
            "Gap · time (solver columns)": (piv_h, piv)}


def _header(meta: dict, rows: list[dict], bad: int, source: Path) -> list[tuple[str, str]]:
    v = meta.get("versions", {})
    m = meta.get("machine", {})
    last = (meta.get("runs") or [{}])[-1]
    pick = ("ortools", "casadi", "ipopt", "cvxpy", "clarabel", "toppra", "elkai", "numpy", "scipy", "dask",
            "hybridfab")
    return [
        ("study", f"{meta.get('study', rows[0].get('study', '?'))} ({meta.get('study_file', '?')})"),
        ("study sha256", meta.get("study_sha256", "unknown (no study.json beside the results)")),
        ("results", f"{source} — {len(rows)} rows" + (f", {bad} unreadable lines skipped" if bad else "")),
        ("machine", f"{m.get('platform', '?')}, {m.get('cpu_count', '?')} CPUs ({m.get('processor', '?')})"),
        ("python", meta.get("python", "?")),
        ("versions", ", ".join(f"{k} {v[k]}" for k in pick if v.get(k)) or "?"),
        ("time limits / threads", f"{meta.get('time_limit_s', '?')} / {meta.get('threads', '?')}"),
        ("last run", f"{last.get('started', '?')} on executor {last.get('executor', '?')}"),
        ("report written", time.strftime("%Y-%m-%d %H:%M:%S")),
    ]


def _md_table(header, rows) -> str:
    def esc(s):
        return str(s).replace("|", "\\|")

    out = ["| " + " | ".join(map(esc, header)) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(out)


def _html_table(header, rows) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in header)
    body = "\n".join("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>\n{body}\n</tbody></table>"


CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px}
table{border-collapse:collapse;margin:1em 0;font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px}
th{background:#f0f0f0}tr:nth-child(even){background:#fafafa}img{max-width:48%;margin:0.5%}
.meta td:first-child{font-weight:bold}"""


def write_report(results: str | Path, out_dir: str | Path, *, tol: float = 1e-3) -> dict[str, Path]:
    """Write report.md, report.html and the plots; return their paths."""
    from hybridfab.output import output_dir
    from hybridfab.report.bench_plots import plot_gap_time, plot_profile

    rows, meta, bad = load_results(results)
    out = output_dir(out_dir)
    stages = analyse(rows, tol=tol)
    head = _header(meta, rows, bad, results_path(results))
    title = f"Benchmark report: {head[0][1]}"
    md = [f"# {title}", "", *(f"- **{k}**: {v}" for k, v in head), "", "## Fairness rules", "",
          *(f"- {r}" for r in FAIRNESS), ""]
    hb = [f"<h1>{html.escape(title)}</h1>", "<table class='meta'>",
          *(f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>" for k, v in head), "</table>",
          "<h2>Fairness rules</h2><ul>", *(f"<li>{html.escape(r)}</li>" for r in FAIRNESS), "</ul>"]
    paths: dict[str, Path] = {}
    for sr in stages:
        md += [f"## Stage `{sr.stage}`", ""]
        hb.append(f"<h2>Stage {html.escape(sr.stage)}</h2>")
        for name, (header, trows) in _tables(sr).items():
            md += [f"### {name}", "", _md_table(header, trows), ""]
            hb += [f"<h3>{html.escape(name)}</h3>", _html_table(header, trows)]
        prof = plot_profile(sr, out / f"{sr.stage}_profile.png")
        gapt = plot_gap_time(sr, out / f"{sr.stage}_gap_time.png")
        paths[f"{sr.stage}_profile"], paths[f"{sr.stage}_gap_time"] = prof, gapt
        md += [f"![{sr.stage} performance profile]({prof.name}) ![{sr.stage} gap versus time]({gapt.name})", ""]
        imgs = "".join(f"<img alt='{html.escape(p.stem)}' src='data:image/png;base64,"
                       f"{base64.b64encode(p.read_bytes()).decode()}'>" for p in (prof, gapt))
        hb.append(f"<div>{imgs}</div>")
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text("\n".join(md) + "\n", encoding="utf-8")
    doc = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{CSS}</style></head><body>\n" + "\n".join(hb) + "\n</body></html>\n")
    html_path.write_text(doc, encoding="utf-8")
    paths["md"], paths["html"] = md_path, html_path
    return paths
