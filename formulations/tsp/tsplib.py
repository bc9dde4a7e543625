"""TSPLIB95 files -> :class:`~formulations.tsp.problem.TourProblem` (and ``.opt.tour`` tours).

Supported: ``TYPE`` TSP / ATSP (and TOUR for tour files); ``EDGE_WEIGHT_TYPE`` EUC_2D (TSPLIB's
``nint`` rounding), CEIL_2D, ATT, GEO, and EXPLICIT with ``EDGE_WEIGHT_FORMAT`` FULL_MATRIX,
UPPER_ROW, LOWER_ROW, UPPER_DIAG_ROW or LOWER_DIAG_ROW; ``DISPLAY_DATA_SECTION`` is read and
ignored. Every malformed input raises :class:`InvalidProblem` with one line
``"<file>:<line>: <what is wrong>"``.

The known optimum of an instance (stored on ``TourProblem.optimum`` for reports, closed tours
only) comes from, in this order: a sidecar ``<stem>.opt`` file holding the number; a row of an
``OPTIMA.md`` table (``| name | nodes | optimal length |``) in the same folder; the file's
``COMMENT`` (``optimum 426``, ``optimal tour length: 426``); the length of a sidecar
``<stem>.opt.tour``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formulations.errors import InvalidProblem
from formulations.tsp.problem import TourProblem

#: TSPLIB edge weight type -> metric name of formulations.tsp.metrics
COORD_METRICS = {"EUC_2D": "euc_2d", "CEIL_2D": "ceil_2d", "ATT": "att", "GEO": "geo"}
MATRIX_FORMATS = ("FULL_MATRIX", "UPPER_ROW", "LOWER_ROW", "UPPER_DIAG_ROW", "LOWER_DIAG_ROW")
_HEADER_KEYS = {"NAME", "TYPE", "COMMENT", "DIMENSION", "EDGE_WEIGHT_TYPE", "EDGE_WEIGHT_FORMAT",
                "NODE_COORD_TYPE", "DISPLAY_DATA_TYPE", "CAPACITY"}
_SECTIONS = {"NODE_COORD_SECTION", "EDGE_WEIGHT_SECTION", "DISPLAY_DATA_SECTION", "TOUR_SECTION",
             "FIXED_EDGES_SECTION"}
_OPT_COMMENT = re.compile(r"\b(?:optimum|optimal(?:\s+tour)?(?:\s+length)?|best known)\b\D{0,12}?"
                          r"(\d+(?:\.\d+)?)", re.IGNORECASE)


@dataclass(frozen=True)
class TsplibData:
    """The parsed content of a TSPLIB file (1-based ids already turned 0-based)."""

    path: Path
    name: str
    type: str
    comment: str
    dimension: int
    edge_weight_type: str
    edge_weight_format: str
    coords: np.ndarray | None   # (n, 2) float, file order
    matrix: np.ndarray | None   # (n, n) float, explicit weights (diagonal set to 0)
    tour: np.ndarray | None     # (n,) int, 0-based, TOUR_SECTION


class _Lines:
    """Numbered, stripped, non-empty lines of a file, with one-line errors naming the line."""

    def __init__(self, path: Path):
        self.path = path
        try:
            text = path.read_text(encoding="utf-8", errors="strict")
        except FileNotFoundError:
            raise InvalidProblem(f"{path}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InvalidProblem(f"{path}: cannot read it as a text file ({exc})") from None
        self.items = [(k + 1, s.strip()) for k, s in enumerate(text.splitlines()) if s.strip()]
        self.pos = 0

    def error(self, line: int | None, msg: str) -> InvalidProblem:
        return InvalidProblem(f"{self.path}:{line}: {msg}" if line else f"{self.path}: {msg}")

    def peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else (None, None)

    def next(self):
        item = self.peek()
        self.pos += 1
        return item


def _keyword(text: str) -> str:
    return text.split(":", 1)[0].split()[0].upper() if text.split() else ""


def _is_section_or_eof(text: str) -> bool:
    kw = _keyword(text)
    return kw in _SECTIONS or kw == "EOF"


def _tokens(lines: _Lines, count: int | None, what: str, stop_at: str | None = None):
    """Numbers of a section spanning lines: exactly ``count`` of them, or up to ``stop_at``."""
    out: list[tuple[int, str]] = []
    while count is None or len(out) < count:
        line, text = lines.peek()
        if line is None or _is_section_or_eof(text):
            if count is None:
                raise lines.error(line, f"{what} does not end with {stop_at}")
            raise lines.error(line, f"{what} ends after {len(out)} of {count} values")
        lines.next()
        for tok in text.split():
            if count is not None and len(out) == count:
                raise lines.error(line, f"{what} has more than {count} values ({tok!r} is extra)")
            if stop_at is not None and tok == stop_at:
                return out
            out.append((line, tok))
    return out


def _number(lines: _Lines, line: int, tok: str, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise lines.error(line, f"{what}: {tok!r} is not a number") from None
    if not math.isfinite(v):
        raise lines.error(line, f"{what}: {tok!r} is not a finite number")
    return v


def _read_coords(lines: _Lines, n: int, section: str) -> np.ndarray:
    coords = np.full((n, 2), np.nan)
    seen = np.zeros(n, bool)
    for _ in range(n):
        line, text = lines.peek()
        if line is None or _is_section_or_eof(text):
            raise lines.error(line, f"{section} has {int(seen.sum())} of {n} nodes")
        lines.next()
        fields = text.split()
        if len(fields) != 3:
            raise lines.error(line, f"{section}: expected 'id x y', got {text!r}")
        try:
            node = int(fields[0])
        except ValueError:
            raise lines.error(line, f"{section}: node id {fields[0]!r} is not an integer") from None
        if not 1 <= node <= n:
            raise lines.error(line, f"{section}: node id {node} is outside 1..{n} (DIMENSION)")
        if seen[node - 1]:
            raise lines.error(line, f"{section}: node id {node} appears twice")
        seen[node - 1] = True
        coords[node - 1] = [_number(lines, line, t, f"{section} node {node}") for t in fields[1:]]
    return coords


def _read_matrix(lines: _Lines, n: int, fmt: str) -> np.ndarray:
    counts = {"FULL_MATRIX": n * n, "UPPER_ROW": n * (n - 1) // 2, "LOWER_ROW": n * (n - 1) // 2,
              "UPPER_DIAG_ROW": n * (n + 1) // 2, "LOWER_DIAG_ROW": n * (n + 1) // 2}
    toks = _tokens(lines, counts[fmt], "EDGE_WEIGHT_SECTION")
    vals = np.array([_number(lines, ln, t, "EDGE_WEIGHT_SECTION") for ln, t in toks])
    m = np.zeros((n, n))
    if fmt == "FULL_MATRIX":
        m = vals.reshape(n, n).copy()
    else:
        k = {"UPPER_ROW": 1, "LOWER_ROW": -1, "UPPER_DIAG_ROW": 0, "LOWER_DIAG_ROW": 0}[fmt]
        upper = fmt.startswith("UPPER")
        rows, cols = np.triu_indices(n, k) if upper else np.tril_indices(n, k)
        # triu/tril indices are row-major, which is TSPLIB's order for these formats
        m[rows, cols] = vals
        m[cols, rows] = vals
    np.fill_diagonal(m, 0.0)
    return m


def _read_tour_section(lines: _Lines, n: int) -> np.ndarray:
    toks = _tokens(lines, None, "TOUR_SECTION", stop_at="-1")
    ids = []
    for ln, t in toks:
        try:
            v = int(t)
        except ValueError:
            raise lines.error(ln, f"TOUR_SECTION: {t!r} is not a node id") from None
        if not 1 <= v <= n:
            raise lines.error(ln, f"TOUR_SECTION: node id {v} is outside 1..{n}")
        ids.append(v)
    tour = np.array(ids, dtype=np.int64) - 1
    if tour.size != n or np.unique(tour).size != n:
        last = toks[-1][0] if toks else None
        raise lines.error(last, f"TOUR_SECTION lists {tour.size} ids ({np.unique(tour).size} distinct) "
                                f"for DIMENSION {n}")
    return tour


def parse_tsplib(path) -> TsplibData:
    """Parse a TSPLIB ``.tsp`` / ``.atsp`` / ``.tour`` file; raises InvalidProblem naming the line."""
    path = Path(path)
    lines = _Lines(path)
    head: dict[str, str] = {}
    coords = matrix = tour = None
    while True:
        line, text = lines.next()
        if line is None or _keyword(text) == "EOF":
            break
        kw = _keyword(text)
        if kw in _SECTIONS:
            if "DIMENSION" not in head:
                raise lines.error(line, f"{kw} before DIMENSION")
            n = _dimension(lines, head)
            if kw == "NODE_COORD_SECTION":
                if head.get("NODE_COORD_TYPE", "TWOD_COORDS") != "TWOD_COORDS":
                    raise lines.error(line, f"NODE_COORD_TYPE {head['NODE_COORD_TYPE']} is not supported "
                                            "(only TWOD_COORDS)")
                coords = _read_coords(lines, n, kw)
            elif kw == "DISPLAY_DATA_SECTION":
                _read_coords(lines, n, kw)  # drawing positions only; distances come from elsewhere
            elif kw == "EDGE_WEIGHT_SECTION":
                fmt = head.get("EDGE_WEIGHT_FORMAT")
                if fmt not in MATRIX_FORMATS:
                    raise lines.error(line, f"EDGE_WEIGHT_FORMAT {fmt} is not supported; "
                                            f"supported: {', '.join(MATRIX_FORMATS)}")
                matrix = _read_matrix(lines, n, fmt)
            elif kw == "TOUR_SECTION":
                tour = _read_tour_section(lines, n)
            else:
                raise lines.error(line, f"{kw} is not supported")
            continue
        if ":" not in text:
            raise lines.error(line, f"expected 'KEY : VALUE' or a section name, got {text[:40]!r}")
        key, value = (s.strip() for s in text.split(":", 1))
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise lines.error(line, f"unknown keyword {key!r}; known: {', '.join(sorted(_HEADER_KEYS))}")
        if key == "COMMENT" and "COMMENT" in head:
            head[key] += " " + value
        else:
            head[key] = value
        if key == "DIMENSION":
            head["_DIMENSION_LINE"] = str(line)
            _dimension(lines, head)
    if "DIMENSION" not in head:
        raise lines.error(None, "no DIMENSION line")
    return TsplibData(path=path, name=head.get("NAME", path.stem), type=head.get("TYPE", "").upper(),
                      comment=head.get("COMMENT", ""), dimension=_dimension(lines, head),
                      edge_weight_type=head.get("EDGE_WEIGHT_TYPE", "").upper(),
                      edge_weight_format=head.get("EDGE_WEIGHT_FORMAT", "").upper(),
                      coords=coords, matrix=matrix, tour=tour)


def _dimension(lines: _Lines, head: dict) -> int:
    line = int(head.get("_DIMENSION_LINE", 0)) or None
    try:
        n = int(head["DIMENSION"])
    except ValueError:
        raise lines.error(line, f"DIMENSION {head['DIMENSION']!r} is not an integer") from None
    if n < 2:
        raise lines.error(line, f"DIMENSION {n}: a TSP instance needs at least 2 nodes")
    return n


def read_tsplib(path, *, closed: bool = True, start: int | None = None,
                end: int | None = None) -> TourProblem:
    """A TSPLIB instance as a :class:`TourProblem` (node ``k`` = the file's node ``k + 1``).

    ``closed=False`` makes it an open path (its known optimum is then unknown and left None).
    """
    data = parse_tsplib(path)
    where = data.path
    if data.type not in ("TSP", "ATSP"):
        raise InvalidProblem(f"{where}: TYPE {data.type or '(missing)'} is not a TSP instance (TSP or ATSP)")
    ewt = data.edge_weight_type
    if ewt in COORD_METRICS:
        if data.coords is None:
            raise InvalidProblem(f"{where}: EDGE_WEIGHT_TYPE {ewt} needs a NODE_COORD_SECTION")
        kwargs = {"points": data.coords, "metric": COORD_METRICS[ewt]}
    elif ewt == "EXPLICIT":
        if data.matrix is None:
            raise InvalidProblem(f"{where}: EDGE_WEIGHT_TYPE EXPLICIT needs an EDGE_WEIGHT_SECTION")
        kwargs = {"matrix": data.matrix}
    else:
        raise InvalidProblem(f"{where}: EDGE_WEIGHT_TYPE {ewt or '(missing)'} is not supported; "
                             f"supported: {', '.join([*COORD_METRICS, 'EXPLICIT'])}")
    try:
        problem = TourProblem(**kwargs, closed=closed, start=start, end=end, name=data.name)
    except InvalidProblem as exc:
        raise InvalidProblem(f"{where}: {exc}") from None
    if closed:
        optimum = known_optimum(data, problem)
        if optimum is not None:
            object.__setattr__(problem, "optimum", optimum)  # compare=False field, set once here
    return problem


def read_tour(path, dimension: int | None = None) -> np.ndarray:
    """The 0-based node order of a TSPLIB ``.tour`` file (``TOUR_SECTION`` ending with -1)."""
    data = parse_tsplib(path)
    if data.tour is None:
        raise InvalidProblem(f"{data.path}: no TOUR_SECTION")
    if dimension is not None and data.dimension != dimension:
        raise InvalidProblem(f"{data.path}: tour DIMENSION {data.dimension} but the instance has {dimension}")
    return data.tour


def known_optimum(data: TsplibData, problem: TourProblem) -> float | None:
    """The instance's known optimal tour length from a sidecar or the comment (see module doc)."""
    folder, stem = data.path.parent, data.path.name.split(".")[0]
    opt_file = folder / f"{stem}.opt"
    if opt_file.is_file():
        try:
            return float(opt_file.read_text().split()[0])
        except (ValueError, IndexError):
            raise InvalidProblem(f"{opt_file}:1: expected the optimal length as a number") from None
    table = folder / "OPTIMA.md"
    if table.is_file():
        for line in table.read_text(encoding="utf-8").splitlines():
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) >= 3 and cells[0] in (data.name, stem):
                try:
                    return float(cells[-1].replace(",", ""))
                except ValueError:
                    continue
    m = _OPT_COMMENT.search(data.comment)
    if m:
        return float(m.group(1))
    tour_file = folder / f"{stem}.opt.tour"
    if tour_file.is_file():
        return problem.objective(read_tour(tour_file, problem.n))
    return None
