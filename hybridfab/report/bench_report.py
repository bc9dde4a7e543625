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
from hybridfab.report.bench_analysis import STATUSES, VBS, StageReport, analyse

FAIRNESS = [
    "Every solver of a stage gets the same wall-clock time limit and the same thread count "
    "(set once per study or per stage, never per solver).",
    "Objectives are recomputed by the problem (`problem.objective(solution)`), never taken from the "
    "solver; a solution with violations counts as `no_solution`.",
    "`optimal` requires a proven bound from an exact solver; a heuristic's or a local NLP "
    "solver's 'optimal' is shown as `optimal†` (a local certificate, not a proof).",
    "One gap definition everywhere: gap = (objective - reference) / max(|objective|, |reference|) "
    "(Berthold's primal gap; (objective - bound) / objective for positive values), against the known "
    "optimum, else the best objective found by any solver (the reference column says which). The "
    "certified gap is the same gap to the best proven bound of the instance: an upper bound on the "
    "true gap, 0 only with a proof.",
    "Times: the shifted geometric mean (SGM) counts a run that found nothing or stopped on its time "
    "limit at that limit; the shift is Mittelmann's 10 s scaled to the stage's time limit (1/360 of "
    "it, 10 s at a 1-hour limit), stated per stage.",
    "The virtual best solver takes, per problem, the best objective and the least time of any solver.",
    "The primal integral of a run is the integral of its gap to the reference over [0, T] (gap 1 "
    "before its first solution, its final gap after it stops), T the longest run on that problem.",
    "Failed, timed-out and unsupported runs stay in the tables (status counts and notes).",
    "Each worker solves a tiny warm-up instance per solver before its first timed row, so backend "
    "imports and JIT compilation are not timed.",
    "Rows that stop on their time limit (stop reason `time_limit`) depend on the machine's speed and "
    "load; rows that stop by their own rule or their work limit (`budget = \"work\"`, stop reason "
    "`work_limit`) are reproducible from the study file and seed on any machine and executor.",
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
    sum_h = ["solver", "kind", "runs", *STATUSES, "solved", "median gap", "max gap",
             f"SGM time s (shift {sr.shift_s:.3g} s)", "proven optimal", "gap q10 / median / q90 (seeds)",
             "primal integral s (mean)", "certified gap (median, to the best bound)"]
    summ = []
    for lab in [*sr.labels, VBS]:
        s = sr.summary(lab)
        c = s["counts"]
        opt = str(c.get("optimal", 0)) + (f" + {c['optimal†']}†" if c.get("optimal†") else "")
        bands = "–" if s["bands"] is None else " / ".join(_pct(x) for x in s["bands"]) + f" ({s['seeds']} seeds)"
        summ.append([lab, s["kind"], str(s["runs"]), opt,
                     *(str(c.get(k, 0)) for k in STATUSES[1:]), f"{s['solved']}/{s['runs']}",
                     _pct(s["median_gap"]), _pct(s["max_gap"]), _f(s["sgm_time_s"], ".3g"),
                     "–" if s["proven"] is None else str(s["proven"]), bands, _f(s["primal_integral_s"], ".3g"),
                     _pct(s["certified_gap"])])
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
    inst_h = ["instance", "size", "reference", "best proven bound", "generator seed",
              "sha256 (file, or generator + params)"]
    insts = []
    for i in sr.instances:
        r0 = next(r for r in sr.rows if r["instance"] == i)
        ref = sr.refs[i]
        insts.append([i, _f(sr.sizes.get(i), "d") if sr.sizes.get(i) is not None else "–",
                      "–" if ref.value is None else f"{ref.value:.6g} ({ref.kind})", _f(ref.best_bound),
                      "–" if r0.get("instance_seed") is None else str(r0["instance_seed"]),
                      (r0.get("instance_sha256") or "–")[:16]])
    return {"Solver × instance": (main_h, main), "Per solver": (sum_h, summ),
            "Gap · time (solver columns)": (piv_h, piv), "Instances": (inst_h, insts)}


def _stage_notes(sr: StageReport) -> list[str]:
    c = sr.instance_counts()
    notes = [f"{c['instances']} instances: {c['with a solution']} with a solution from some solver, "
             f"{c['proven optimal']} proven optimal by an exact solver.",
             f"SGM shift {sr.shift_s:.3g} s (Mittelmann's 10 s scaled to this stage's time limit "
             f"{_f(sr.limit_s, '.3g')} s); runs without a solution or stopped on the time limit count at the limit."]
    budgets = {r.get("budget") or "time" for r in sr.rows}
    dep = sr.machine_dependent()
    heur = [r for r in dep if not r.get("exact")]
    if "time" in budgets:
        notes.append("Time budgets: the rows of heuristics (and of exact solvers that stop on the time limit) "
                     f"depend on the machine's speed and load ({len(dep)} of {len(sr.rows)} rows stopped on "
                     f"their time limit, {len(heur)} of them heuristic). Use budget = \"work\" for rows that "
                     "reproduce on any machine.")
    elif dep:
        notes.append(f"Work budgets, but {len(dep)} of {len(sr.rows)} rows hit the time cap first: those rows "
                     "depend on the machine (raise time_limit_s or lower work_limit).")
    else:
        notes.append("Work budgets: every row stopped by its own rule or its work limit; every column but the "
                     "measured times reproduces on any machine and executor.")
    return notes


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
        ("budget", meta.get("budget") or ", ".join(sorted({r.get("budget") or "time" for r in rows}))),
        ("seeds", str(meta.get("seeds", sorted({r.get("seed", 0) for r in rows})))),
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
    from hybridfab.report.bench_plots import plot_gap_bands, plot_gap_time, plot_profile, plot_ratio_profile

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
        md += [f"## Stage `{sr.stage}`", "", *(f"- {n}" for n in _stage_notes(sr)), ""]
        hb.append(f"<h2>Stage {html.escape(sr.stage)}</h2><ul>"
                  + "".join(f"<li>{html.escape(n)}</li>" for n in _stage_notes(sr)) + "</ul>")
        for name, (header, trows) in _tables(sr).items():
            md += [f"### {name}", "", _md_table(header, trows), ""]
            hb += [f"<h3>{html.escape(name)}</h3>", _html_table(header, trows)]
        plots = {"profile": plot_profile(sr, out / f"{sr.stage}_profile.png"),
                 "ratio_profile": plot_ratio_profile(sr, out / f"{sr.stage}_ratio_profile.png"),
                 "gap_time": plot_gap_time(sr, out / f"{sr.stage}_gap_time.png"),
                 "gap_bands": plot_gap_bands(sr, out / f"{sr.stage}_gap_bands.png")}
        for k, p in plots.items():
            paths[f"{sr.stage}_{k}"] = p
        md += [" ".join(f"![{sr.stage} {k.replace('_', ' ')}]({p.name})" for k, p in plots.items()), ""]
        imgs = "".join(f"<img alt='{html.escape(p.stem)}' src='data:image/png;base64,"
                       f"{base64.b64encode(p.read_bytes()).decode()}'>" for p in plots.values())
        hb.append(f"<div>{imgs}</div>")
    from hybridfab.benchmarks.study.store import write_benchopt_parquet

    pq = write_benchopt_parquet(rows, out / "benchopt.parquet")
    if pq is not None:
        paths["parquet"] = pq
        md += [f"Rows in benchopt's long format (one line per convergence point): `{pq.name}`.", ""]
        hb.append(f"<p>Rows in benchopt's long format (one line per convergence point): {html.escape(pq.name)}</p>")
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text("\n".join(md) + "\n", encoding="utf-8")
    doc = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{CSS}</style></head><body>\n" + "\n".join(hb) + "\n</body></html>\n")
    html_path.write_text(doc, encoding="utf-8")
    paths["md"], paths["html"] = md_path, html_path
    return paths
