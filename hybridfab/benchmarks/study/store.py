"""The results file: JSON lines, appended one row at a time, read back tolerantly.

At the end of a sweep the rows are also written as ``results.parquet`` (when pyarrow is
installed); :func:`read_rows` reads either file.

A sweep killed mid-write leaves at most one partial last line; :func:`read_rows` skips lines
that do not parse (and counts them), and :class:`RowWriter` starts a fresh line before
appending, so resuming never glues a new row onto a broken one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from hybridfab.errors import UserError

RESULTS_NAME = "results.jsonl"


def results_path(path: str | Path) -> Path:
    """``DIR/results.jsonl`` for a sweep directory, or the file itself."""
    p = Path(path)
    return p / RESULTS_NAME if p.is_dir() or not p.suffix else p


#: schema metadata key of the parquet copy naming the columns held as JSON text
_JSON_COLUMNS = b"hybridfab.json_columns"


def is_parquet(p: Path) -> bool:
    """A Parquet file starts (and ends) with the magic bytes ``PAR1``."""
    try:
        with p.open("rb") as fh:
            return fh.read(4) == b"PAR1"
    except OSError:
        return False


def read_rows(path: str | Path) -> tuple[list[dict], int]:
    """(rows, number of unreadable lines) of a results.jsonl or results.parquet; a missing file
    is no rows."""
    p = results_path(path)
    if not p.is_file():
        return [], 0
    if is_parquet(p):
        return read_parquet(p), 0
    rows, bad = [], 0
    with p.open(encoding="utf-8", errors="replace") as fh:   # binary junk: unreadable lines, counted
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                row = json.loads(line)
            except ValueError:
                bad += 1
                continue
            if isinstance(row, dict):
                rows.append(row)
            else:
                bad += 1
    return rows, bad


def finished_keys(path: str | Path) -> set[str]:
    rows, _ = read_rows(path)
    return {r["key"] for r in rows if r.get("key")}


class RowWriter:
    """Append rows to a JSON-lines file, flushed and fsync'ed row by row."""

    def __init__(self, path: str | Path):
        self.path = results_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        needs_newline = self.path.is_file() and self.path.stat().st_size > 0 and \
            self.path.read_bytes()[-1:] != b"\n"
        self.fh = self.path.open("a", encoding="utf-8")
        if needs_newline:
            self.fh.write("\n")
        self.count = 0

    def write(self, row: dict) -> None:
        self.fh.write(json.dumps(row, sort_keys=True, allow_nan=False) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.count += 1

    def close(self) -> None:
        self.fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_parquet(rows: list[dict], path: str | Path) -> Path | None:
    """Columnar copy of the rows (nested fields as JSON text); None when pyarrow is missing."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    if not rows:
        return None
    cols: dict[str, list] = {}
    keys = sorted({k for r in rows for k in r})
    for k in keys:
        vals = [r.get(k) for r in rows]
        if any(isinstance(v, (dict, list)) for v in vals):
            vals = [None if v is None else json.dumps(v, sort_keys=True) for v in vals]
        elif any(isinstance(v, float) for v in vals) and all(v is None or isinstance(v, (int, float))
                                                             for v in vals):
            vals = [None if v is None else float(v) for v in vals]
        cols[k] = vals
    nested = [k for k in keys if any(isinstance(r.get(k), (dict, list)) for r in rows)]
    try:
        table = pa.table(cols)
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise UserError(f"cannot write {path}: {exc}") from None
    table = table.replace_schema_metadata({_JSON_COLUMNS: json.dumps(nested).encode()})
    out = Path(path)
    pq.write_table(table, out)
    return out


def read_parquet(path: str | Path) -> list[dict]:
    """The rows of a :func:`write_parquet` file: nested fields decoded from JSON text, and the
    nulls Parquet writes for a key a row did not have left out (as in the JSON lines)."""
    p = Path(path)
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise UserError(f"{p}: reading a Parquet file needs pyarrow; install it or give the "
                        f"results.jsonl next to it") from None
    try:
        table = pq.read_table(p)
    except Exception as exc:  # pyarrow raises several types on a damaged file
        raise UserError(f"{p}: cannot read the Parquet file ({str(exc).splitlines()[0][:100]})") from None
    meta = table.schema.metadata or {}
    try:
        nested = set(json.loads(meta.get(_JSON_COLUMNS, b"[]")))
    except ValueError:
        nested = set()
    rows = []
    for r in table.to_pylist():
        row = {}
        for k, v in r.items():
            if v is None:
                continue
            if k in nested and isinstance(v, str):
                try:
                    v = json.loads(v)
                except ValueError:
                    pass
            row[k] = v
        rows.append(row)
    return rows
def benchopt_rows(rows: list[dict]) -> list[dict]:
    """The rows in benchopt's long format: one line per point of each run's convergence curve
    (its ``history``, then its final answer), with benchopt's column names (``objective_name``,
    ``solver_name``, ``data_name``, ``idx_rep``, ``stop_val``, ``time``, ``objective_value``) and
    this study's own (``key``, ``seed``, ``status``, ``stop_reason``, ``bound``, ``final``)."""
    out = []
    for r in rows:
        base = {"objective_name": r.get("stage", "") + (f"@{r['cost']}" if r.get("cost") else ""),
                "solver_name": r.get("label") or r.get("solver", ""), "data_name": r.get("instance", ""),
                "idx_rep": int(r.get("rep") or 0), "seed": int(r.get("seed") or 0), "key": r.get("key", ""),
                "status": r.get("status", ""), "stop_reason": r.get("stop_reason", ""),
                "bound": r.get("bound"), "budget": r.get("budget") or "time"}
        hist = [(float(t), v) for t, v in r.get("history") or [] if v is not None]
        for k, (t, v) in enumerate(hist):
            out.append({**base, "stop_val": k, "time": t, "objective_value": float(v), "final": False})
        out.append({**base, "stop_val": len(hist), "time": float(r.get("wall_time_s") or 0.0),
                    "objective_value": None if r.get("objective") is None else float(r["objective"]),
                    "final": True})
    return out


def write_benchopt_parquet(rows: list[dict], path: str | Path) -> Path | None:
    """:func:`benchopt_rows` as Parquet (None when pyarrow is missing or there are no rows)."""
    return write_parquet(benchopt_rows(rows), path)
