"""A run list: several programs streamed in order, each with its own protocol, under one checkpoint.

``DIR/run.json`` (written by ``hybridfab plan`` for a hybrid job) lists the programs in the order
they run::

    {"version": 1, "machine": "hybrid-gantry",
     "programs": [
      {"name": "plate", "file": "plate.gcode", "head": "additive", "protocol": "buffered",
       "expected_s": 5321.4, "manual_step": null},
      {"name": "dome-1-1", "file": "carve/dome-1-1.ngc", "head": "subtractive", "protocol": "grbl",
       "expected_s": 84.2, "manual_step": "switch to the subtractive head: ..."}],
     "switches": 1, "total_s": 5515.6}

``file`` is relative to run.json's folder; ``manual_step`` is null or the sentence a person must
carry out before that program starts. :class:`RunStreamer` streams the programs one after the
other with :class:`~hybridfab.dnc.stream.Streamer`, stops before a program with a manual step
until it is confirmed, and keeps one checkpoint for the whole list (which program, which line,
whether that point is exact) with the hash of run.json and of every program, so that a resume
goes on at the right program and line and refuses files that changed since.

Example::

    run = load_runlist("out/run.json")
    progs = prepare(run, lambda protocol: StreamConfig(protocol=protocol), {None: "/dev/ttyUSB0"})
    result = RunStreamer(run, progs, checkpoint=checkpoint_path(run.path)).run()
    print(result.status, result.message)
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from hybridfab.dnc.checkpoint import Checkpoint, job_digest, save_atomic
from hybridfab.dnc.framing import frame_marlin, frame_plain, load_job
from hybridfab.dnc.link import Link, LinkLost, PortUnavailable
from hybridfab.dnc.session import StreamConfig
from hybridfab.dnc.stream import PROTOCOLS, Confirm, Streamer, StreamResult, port_error
from hybridfab.errors import UserError, missing_file

VERSION = 1
HEADS = ("additive", "subtractive")
_PROGRAM_KEYS = {"name", "file", "head", "protocol", "expected_s", "manual_step"}
_TOP_KEYS = {"version", "machine", "programs", "switches", "total_s", "controller", "switch_s"}
#: the words GRBL 1.1's parser takes besides its axis words (``[dnc] grbl_axes``, "XYZ"); it
#: answers any other letter with error:20 and stops the program at that line
GRBL_WORDS = set("FGIJKLMNPRST")


@dataclass(frozen=True)
class RunProgram:
    name: str
    file: str                     # as run.json writes it (relative to its folder)
    path: Path
    head: str
    protocol: str
    expected_s: float | None
    manual_step: str | None


@dataclass(frozen=True)
class RunList:
    path: Path
    machine: str | None
    programs: tuple[RunProgram, ...]
    digest: str                   # sha256 of run.json's bytes
    total_s: float | None = None
    switches: int | None = None

    def index(self, name: str) -> int:
        for k, p in enumerate(self.programs):
            if p.name == name:
                return k
        from hybridfab.config import suggest
        raise UserError(f"{self.path}: no program {name!r}{suggest(name, [p.name for p in self.programs])}")


def is_runlist(path: str | Path) -> bool:
    """A run list is given as its JSON file (G-code files never end in .json)."""
    return Path(path).suffix.lower() == ".json"


def _fail(path: Path, what: str) -> UserError:
    return UserError(f"{path}: {what}")


def _unknown(path: Path, where: str, keys, valid) -> None:
    from hybridfab.config import suggest
    extra = sorted(set(keys) - valid)
    if extra:
        raise _fail(path, f"unknown key {extra[0]!r} in {where}{suggest(extra[0], valid)}")


def load_runlist(path: str | Path) -> RunList:
    """Read and check run.json; a one-line UserError for anything wrong (nothing is sent)."""
    p = Path(path)
    if not p.is_file():
        raise missing_file(p, "run list")
    raw = p.read_bytes()
    try:
        data = json.loads(raw)
    except ValueError as exc:
        raise _fail(p, f"not valid JSON ({exc}); give the run.json that `hybridfab plan` wrote") from None
    if not isinstance(data, dict) or "programs" not in data:
        raise _fail(p, "not a run list (a JSON object with \"version\" and \"programs\"); give the run.json "
                       "that `hybridfab plan` wrote")
    if data.get("version") != VERSION:
        raise _fail(p, f"run list version {data.get('version')!r} is not supported (this hybridfab reads "
                       f"version {VERSION}); write it again with this version's `hybridfab plan`")
    _unknown(p, "the run list", data, _TOP_KEYS)
    entries = data.get("programs")
    if not isinstance(entries, list) or not entries:
        raise _fail(p, "\"programs\" must be a non-empty list of programs")
    machine = data.get("machine")
    if machine is not None and not isinstance(machine, str):
        raise _fail(p, f"\"machine\" must be a profile name, got {machine!r}")
    programs, seen = [], set()
    for k, e in enumerate(entries, 1):
        where = f"program {k}"
        if not isinstance(e, dict):
            raise _fail(p, f"{where} must be an object with name, file, head, protocol")
        _unknown(p, where, e, _PROGRAM_KEYS)
        for key in ("name", "file", "head", "protocol"):
            if not isinstance(e.get(key), str) or not e[key].strip():
                raise _fail(p, f"{where} needs \"{key}\" (a non-empty string)")
        name = e["name"]
        where = f"program {k} ({name!r})"
        if name in seen:
            raise _fail(p, f"{where}: the name is used twice; every program needs its own name")
        seen.add(name)
        if e["head"] not in HEADS:
            raise _fail(p, f"{where}: head {e['head']!r} is not one of {', '.join(HEADS)}")
        if e["protocol"] not in PROTOCOLS:
            from hybridfab.config import suggest
            raise _fail(p, f"{where}: unknown protocol {e['protocol']!r}{suggest(e['protocol'], PROTOCOLS)}")
        expected = e.get("expected_s")
        if expected is not None and (isinstance(expected, bool) or not isinstance(expected, int | float)
                                     or not expected >= 0):
            raise _fail(p, f"{where}: expected_s must be a number of seconds >= 0, got {expected!r}")
        step = e.get("manual_step")
        if step is not None and (not isinstance(step, str) or not step.strip()):
            raise _fail(p, f"{where}: manual_step must be null or the sentence a person must do, got {step!r}")
        file = (p.parent / e["file"])
        if not file.is_file():
            raise _fail(p, f"{where}: program file {e['file']!r} not found (looked for {file})")
        programs.append(RunProgram(name, e["file"], file, e["head"], e["protocol"],
                                   None if expected is None else float(expected), step))
    total = data.get("total_s")
    return RunList(p, machine, tuple(programs), hashlib.sha256(raw).hexdigest(),
                   float(total) if isinstance(total, int | float) and not isinstance(total, bool) else None,
                   data.get("switches") if isinstance(data.get("switches"), int) else None)


# ---- the programs, checked before anything is sent -------------------------------------------
@dataclass
class Prepared:
    program: RunProgram
    job: list[str]
    cfg: StreamConfig
    port: str | None
    digest: str
    framed_bytes: int
    longest: int
    not_modelled: list = field(default_factory=list)


def check_grbl_words(path, job: list[str], axes: str = "XYZ") -> None:
    """A UserError for the first job line with a word the GRBL controller does not take (it would
    answer error:20 there, mid-job): GRBL 1.1 has the axes X Y Z only; ``axes`` widens that
    (``[dnc] grbl_axes``, e.g. "XYZBC" for grblHAL with two rotary axes)."""
    allowed = GRBL_WORDS | set(axes.upper())
    for i, line in enumerate(job, 1):
        for ch in line.upper():
            if ch.isalpha() and ch not in allowed:
                raise UserError(f"{path}: job line {i} {line[:60]!r} has the word {ch}, which this GRBL "
                                f"controller does not take (axes {axes.upper()}: it would answer error:20 and stop "
                                f"there); set [dnc] grbl_axes in the profile if it has that axis (grblHAL), "
                                f"or give the program a protocol its controller speaks")


def check_program(program: RunProgram, cfg: StreamConfig, port: str | None, line_offset: int = 0) -> Prepared:
    """The program loaded and checked as ``hybridfab stream`` checks one file: every command
    readable by the G-code model, every framed line within the controller's receive buffer, and
    for GRBL only words GRBL takes. A UserError names the program and the line."""
    from hybridfab.gcode.parser import parse_gcode, read_gcode_text, refuse_unreadable

    job = load_job(program.path)
    parsed = parse_gcode(read_gcode_text(program.path))
    refuse_unreadable(parsed, program.path, "streaming the run list")
    framed = [frame_marlin(i + 1, c) if cfg.protocol == "marlin"
              else frame_plain(c, i + 1 + line_offset if cfg.protocol == "grbl" else None) for i, c in enumerate(job)]
    longest = max(len(f) for f in framed)
    if longest > cfg.rx_buffer_bytes - 8:
        k = max(range(len(framed)), key=lambda i: len(framed[i]))
        raise UserError(f"{program.path}: job line {k + 1} is {longest} bytes framed and does not fit the "
                        f"controller's {cfg.rx_buffer_bytes}-byte receive buffer; shorten it")
    if cfg.protocol == "grbl":
        check_grbl_words(program.path, job, cfg.grbl_axes)
    return Prepared(program, job, cfg, port, job_digest(job), sum(map(len, framed)), longest,
                    list(parsed.not_modelled))


def port_for(program: RunProgram, ports: dict[str | None, str]) -> str | None:
    """The port of a program: the one given for its head, else the one given for every program."""
    return ports.get(program.head) or ports.get(None)


def prepare(run: RunList, config: Callable[[str], StreamConfig],
            ports: dict[str | None, str]) -> list[Prepared]:
    """Every program checked, in order, before the first line of any is sent."""
    out: list[Prepared] = []
    for p in run.programs:
        # GRBL lines are numbered on from the lines before (see RunStreamer): frame them so
        out.append(check_program(p, config(p.protocol), port_for(p, ports), sum(len(q.job) for q in out)))
    return out


# ---- the checkpoint ----------------------------------------------------------------------------
@dataclass
class RunCheckpoint:
    """How far a run list got. ``program`` is the program the line fields refer to (0-based);
    ``state`` is that program's (running, completed, stopped, reset, failed) or ``manual_step``
    (waiting before ``program`` for its step). ``step_confirmed``: the manual step of
    ``program`` was confirmed (a resume at its first line does not ask again)."""

    runlist: str
    digest: str
    programs: list                # [{"name", "file", "digest", "lines"}] as streamed
    program: int = 0
    executed: int = -1
    acked: int = -1
    exact: bool = True
    state: str = "running"
    message: str = ""
    step_confirmed: bool = False
    kind: str = "run list"
    time: float = 0.0

    def save(self, path: Path) -> None:
        save_atomic(self, path)

    @classmethod
    def load(cls, path: Path) -> RunCheckpoint:
        try:
            data = json.loads(Path(path).read_text())
            if data.get("kind") != "run list":
                raise ValueError("not a run list's checkpoint")
            return cls(**data)
        except FileNotFoundError:
            raise UserError(f"no checkpoint {str(path)!r}: nothing to resume (run without --resume)") from None
        except (ValueError, TypeError, AttributeError) as exc:
            raise UserError(f"checkpoint {str(path)!r} is unreadable ({exc}); delete it, or choose the start "
                            f"with --program NAME [--from-line K]") from None


def checkpoint_path(runlist: str | Path) -> Path:
    p = Path(runlist)
    return p.with_name(p.name + ".dnc.json")


@dataclass(frozen=True)
class ResumePoint:
    program: int
    line: int                     # 0-based first job line still to run
    exact: bool
    step_confirmed: bool
    note: str                     # why the point is uncertain, when it is


def check_unchanged(cp: RunCheckpoint, run: RunList, progs: list[Prepared], cp_path: Path) -> None:
    """Refuse a checkpoint written for another version of run.json or of any of its programs."""
    how = "start again with --restart, or choose the start yourself with --program NAME [--from-line K]"
    if cp.digest != run.digest:
        raise UserError(f"{run.path} changed since the checkpoint {cp_path} was written (hash differs): the "
                        f"resume point may not mean the same program and line; {how}")
    names = [(q.get("name"), q.get("digest")) for q in cp.programs]
    for k, prep in enumerate(progs):
        if k >= len(names) or names[k] != (prep.program.name, prep.digest):
            raise UserError(f"program {prep.program.name!r} ({prep.program.path}) changed since the checkpoint "
                            f"{cp_path} was written (hash differs); {how}")


def resume_point(cp: RunCheckpoint, run: RunList, progs: list[Prepared]) -> ResumePoint | None:
    """Where the checkpoint says the list goes on; None when the whole list completed."""
    k = cp.program
    if not 0 <= k < len(progs):
        raise UserError(f"checkpoint names program {k + 1}, but {run.path} has {len(progs)}; use --restart")
    n_lines = len(progs[k].job)
    if cp.state == "completed" or (cp.exact and cp.executed + 1 >= n_lines):
        return None if k + 1 >= len(progs) else ResumePoint(k + 1, 0, True, False, "")
    if cp.exact:
        return ResumePoint(k, cp.executed + 1, True, cp.step_confirmed or cp.executed >= 0, "")
    idx = cp.executed + 1
    note = (f"program {run.programs[k].name!r}: executed up to line {cp.executed + 1}, acknowledged up to line "
            f"{cp.acked + 1} ({cp.state}); the resume point is uncertain (lines {idx + 1}..{cp.acked + 1} "
            f"may have run)")
    return ResumePoint(k, idx, False, True, note)


# ---- streaming the list ------------------------------------------------------------------------
@dataclass
class RunResult:
    status: str                   # completed, manual_step, stopped, failed
    message: str
    program: int                  # the program the list stopped in or before (len: completed)
    resume_line: int              # its first job line still to run (0-based)
    resume_exact: bool
    step: str | None = None       # the manual step waited for
    results: list[tuple[str, StreamResult]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "completed"


#: progress(lines done over the list, lines in the list, index of the program streaming)
RunProgress = Callable[[int, int, int], None]


class RunStreamer:
    """Stream prepared programs in order; see the module docstring.

    A program whose ``manual_step`` is set is not started unless its step is confirmed
    (``step_done`` for the first program of this run, or the checkpoint recorded it). Programs
    that share a port share one open link: reopening a USB serial port resets many controllers.
    """

    def __init__(self, run: RunList, progs: list[Prepared], *, checkpoint: str | Path | None = None,
                 confirm: Confirm | None = None, log: Callable[[str], None] | None = None,
                 progress: RunProgress | None = None, stop: threading.Event | None = None):
        self.run_list = run
        self.progs = progs
        self.cp_path = Path(checkpoint) if checkpoint else None
        self.confirm = confirm
        self._log = log
        self.progress = progress
        self.stop = stop or threading.Event()
        self.cp = RunCheckpoint(str(run.path), run.digest,
                                [{"name": q.program.name, "file": q.program.file, "digest": q.digest,
                                  "lines": len(q.job)} for q in progs])
        self.offsets = [sum(len(q.job) for q in progs[:k]) for k in range(len(progs) + 1)]

    def log(self, msg: str) -> None:
        if self._log:
            self._log(msg)

    def _write(self, program: int, state: str, exact: bool, executed: int = -1, acked: int = -1,
               message: str = "", step_confirmed: bool = False) -> None:
        if self.cp_path is None:
            return
        c = self.cp
        c.program, c.state, c.exact, c.executed, c.acked = program, state, exact, executed, acked
        c.message, c.step_confirmed = message, step_confirmed
        try:
            c.save(self.cp_path)
        except OSError as exc:
            self.log(f"warning: cannot write checkpoint {self.cp_path}: {exc.strerror}")
            self.cp_path = None

    def _program_checkpoint(self, k: int) -> Callable[[Checkpoint], None]:
        def save(cp: Checkpoint) -> None:
            self._write(k, cp.state, cp.exact, cp.executed, cp.acked, cp.message, True)
        return save

    def run(self, start_program: int = 0, start_line: int = 0, *, step_done: bool = False,
            step_confirmed: bool = False) -> RunResult:
        progs, names = self.progs, [q.program.name for q in self.progs]
        results: list[tuple[str, StreamResult]] = []
        links: dict[str, Link] = {}
        try:
            for k in range(start_program, len(progs)):
                q = progs[k]
                line0 = start_line if k == start_program else 0
                confirmed = k == start_program and (step_done or step_confirmed or line0 > 0)
                if self.stop.is_set():
                    msg = f"stopped before program {k + 1} of {len(progs)} ({names[k]!r})"
                    self._write(k, "stopped", True, line0 - 1, line0 - 1, msg, confirmed)
                    return RunResult("stopped", msg, k, line0, True, results=results)
                if q.program.manual_step and not confirmed:
                    msg = (f"before program {k + 1} of {len(progs)} ({names[k]!r}): {q.program.manual_step}")
                    self._write(k, "manual_step", True, -1, -1, msg)    # the caller says it, once
                    return RunResult("manual_step", msg, k, 0, True, q.program.manual_step, results)
                if q.port is None:
                    raise UserError(f"no port for program {names[k]!r} ({q.program.head} head): give --port URL "
                                    f"or --port {q.program.head}=URL")
                link = links.setdefault(q.port, Link(q.port, q.cfg.baud))
                if link.ser is None:
                    try:
                        link.open()
                    except PortUnavailable as exc:      # nothing of this program sent: a user error
                        raise port_error(exc) from None
                    except LinkLost:
                        pass                             # the streamer reconnects and reports
                self.log(f"program {k + 1} of {len(progs)}: {names[k]} ({q.program.head} head, "
                         f"{q.cfg.protocol}, {len(q.job)} lines) on {q.port}, from line {line0 + 1}")
                self._write(k, "running", True, line0 - 1, line0 - 1, "", True)   # nothing of it sent yet
                off = self.offsets[k]

                def on_progress(done, total, off=off, k=k):
                    if self.progress:
                        self.progress(off + done, self.offsets[-1], k)

                cfg = replace(q.cfg, grbl_line_offset=off) if q.cfg.protocol == "grbl" else q.cfg
                streamer = Streamer(q.job, q.port, cfg, confirm=self.confirm, log=self._log,
                                    progress=on_progress, stop=self.stop, link=link,
                                    on_checkpoint=self._program_checkpoint(k),
                                    job_name=f"{self.run_list.path}:{names[k]}")
                r = streamer.run(line0)
                results.append((names[k], r))
                if not r.ok:
                    msg = f"program {k + 1} of {len(progs)} ({names[k]!r}): {r.message}"
                    return RunResult(r.status, msg, k, r.resume_index, r.resume_exact, results=results)
            msg = f"run list completed: {len(progs) - start_program} program(s) streamed"
            self._write(len(progs) - 1, "completed", True, len(progs[-1].job) - 1, len(progs[-1].job) - 1, msg, True)
            return RunResult("completed", msg, len(progs), 0, True, results=results)
        finally:
            for link in links.values():
                link.close()
