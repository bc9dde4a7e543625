"""Stream a G-code job to a controller: the loop around a protocol.

The loop sends what the protocol allows, reads replies, runs the protocol's timers, and deals
with what no protocol can: a lost link (reopen with back-off, then let the protocol find what
was lost), a controller reset (its start banner: stop at once, report, resume only from the
last line the controller reported executed, after confirmation), a stop request (stop feeding,
finish what is in flight), progress and the checkpoint file.

Example::

    from hybridfab.dnc import StreamConfig, stream_job
    result = stream_job(["G28", "G1 X10 F3000"], "/dev/ttyUSB0", StreamConfig(protocol="marlin"))
    print(result.status, result.stats.resend_requests)
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hybridfab.dnc.buffered import BufferedProtocol
from hybridfab.dnc.checkpoint import Checkpoint, job_digest
from hybridfab.dnc.grbl import GrblProtocol
from hybridfab.dnc.link import Link, LinkLost, PortUnavailable
from hybridfab.dnc.marlin import MarlinProtocol
from hybridfab.dnc.session import Session, StreamAbort, StreamConfig, StreamStats
from hybridfab.errors import UserError

PROTOCOLS = {"marlin": MarlinProtocol, "grbl": GrblProtocol, "buffered": BufferedProtocol}

#: confirm(message, suggested_index, exact) -> index to resume from, or None to stop
Confirm = Callable[[str, int, bool], "int | None"]


@dataclass
class StreamResult:
    status: str                      # completed, stopped, failed
    message: str
    stats: StreamStats
    acked_index: int
    executed_index: int
    resume_index: int                # first job line (0-based) still to run
    resume_exact: bool
    checkpoint: str | None = None
    events: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == "completed"


def port_error(exc: PortUnavailable) -> UserError:
    return UserError(f"cannot open port {exc.url}: {exc.reason}; check --port (a device such "
                     f"as /dev/ttyUSB0, a pty path or socket://host:port)")


class Streamer:
    def __init__(self, job: list[str], port: str, cfg: StreamConfig | None = None, *,
                 confirm: Confirm | None = None, log: Callable[[str], None] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 stop: threading.Event | None = None, checkpoint: str | Path | None = None,
                 job_name: str = "job", link: Link | None = None,
                 on_checkpoint: Callable[[Checkpoint], None] | None = None):
        if cfg is None:
            cfg = StreamConfig()
        if cfg.protocol not in PROTOCOLS:
            raise UserError(f"unknown protocol {cfg.protocol!r}; known: {', '.join(PROTOCOLS)}")
        self.events: list[str] = []
        self._log = log
        # a link given by the caller stays open after the job (a run list's next program on the
        # same port: reopening a USB serial port resets many boards, which loses their position)
        self._own_link = link is None
        self.link = Link(port, cfg.baud) if link is None else link
        self.s = Session(job, cfg, self.link, self.log)
        try:
            self.proto = PROTOCOLS[cfg.protocol](self.s)
        except StreamAbort as exc:            # a configuration the protocol cannot use
            raise UserError(str(exc)) from None
        self.confirm = confirm or (lambda msg, idx, exact: idx if exact else None)
        self.progress = progress
        self.stop = stop or threading.Event()
        self.cp_path = Path(checkpoint) if checkpoint else None
        self._on_checkpoint = on_checkpoint   # instead of the file: the caller stores the checkpoint
        self.cp = Checkpoint(job_name, job_digest(job), len(job))
        self._cp_t = 0.0
        self._after_reset: tuple[int, bool] | None = None

    def log(self, msg: str) -> None:
        self.events.append(msg)
        if self._log:
            self._log(msg)

    # ---- helpers ------------------------------------------------------------------------------
    def _read(self) -> list[str]:
        return self.link.read_lines()

    def _save(self, state: str, exact: bool, message: str = "") -> None:
        if self.cp_path is None and self._on_checkpoint is None:
            return
        self.cp.executed, self.cp.acked = self.s.executed_index, self.s.acked_index
        self.cp.exact, self.cp.state, self.cp.message = exact, state, message
        try:
            if self._on_checkpoint is not None:
                self._on_checkpoint(self.cp)
            else:
                self.cp.save(self.cp_path)
        except OSError as exc:
            self.log(f"warning: cannot write checkpoint {exc.filename or self.cp_path}: {exc.strerror}")
            self.cp_path = self._on_checkpoint = None

    def _reconnect(self, why: str) -> None:
        s = self.s
        s.stats.reconnects += 1
        self.log(f"link lost ({why}); reconnecting")
        self.link.close()
        t0 = s.clock()
        delay = 0.05
        while True:
            if self.stop.is_set():
                raise StreamAbort("stopped while reconnecting")
            time.sleep(delay)
            try:
                self.link.open()
                break
            except LinkLost:
                if s.clock() - t0 > s.cfg.reconnect_max_s:
                    raise StreamAbort(f"link lost and not back after {s.cfg.reconnect_max_s:g} s: {why}") from None
                delay = min(delay * 2, 2.0)
        self.log(f"reconnected after {s.clock() - t0:.1f} s")
        self.proto.on_reconnect()

    def _on_reset(self, line: str) -> None:
        s = self.s
        s.stats.resets += 1
        self.proto.on_reset()
        idx, exact = self.proto.resume_point()
        done = f"acknowledged up to line {s.acked_index + 1}, executed up to line {s.executed_index + 1}"
        ahead = sorted(i for i in getattr(self.proto, "ran_ahead", ()) if i >= idx)
        if exact:
            msg = f"controller reset during the job ({done}); resume from line {idx + 1}"
            if ahead:
                shown = ", ".join(f"{i + 1} ({s.job[i][:20]})" for i in ahead[:4]) + (" ..." if len(ahead) > 4 else "")
                msg += (f"; line(s) {shown} ran ahead of the moves before them (not a move: run when "
                        f"they left the queue) and will run again")
        else:
            lo = max(0, idx)
            msg = (f"controller reset during the job ({done}); the resume point is uncertain: "
                   f"the controller does not report executed lines, lines {lo + 1}..{s.acked_index + 1} "
                   f"may or may not have run")
        self.log(msg)
        self._save("reset", exact, msg)
        choice = self.confirm(msg, idx, exact)
        if choice is None:
            self._after_reset = (idx, exact)     # the planner was lost: this point stays valid
            raise StreamAbort(msg + "; stopped (resume with --resume, or --from-line N)")
        self.log(f"resuming from line {choice + 1}")
        s.executed_index = min(s.executed_index, choice - 1)
        s.acked_index = min(s.acked_index, choice - 1)
        s.stats.lines = s.acked_index + 1
        self.proto.start(choice, self._read)

    # ---- the loop -----------------------------------------------------------------------------
    def run(self, start_index: int = 0) -> StreamResult:
        s = self.s
        t0 = s.clock()
        status, message = "completed", "job completed"
        try:
            try:
                if self.link.ser is None:
                    self.link.open()
            except PortUnavailable as exc:
                # nothing was sent: a user error (wrong --port), not a job to resume
                raise port_error(exc) from None
            except LinkLost as exc:
                raise StreamAbort(str(exc)) from None
            self.proto.start(start_index, self._read)
            s.executed_index = max(s.executed_index, start_index - 1)
            s.acked_index = start_index - 1
            s.stats.lines = start_index
            self._save("running", False)
            last_report = 0.0
            while not self.proto.done():
                if self.stop.is_set() and not s.stopping:
                    s.stopping = True
                    self.log(f"stop requested: no new lines after line {s.next_index}; "
                             f"finishing the lines in flight")
                    if isinstance(self.proto, GrblProtocol):
                        self.proto.feed_hold()
                        break
                try:
                    self.proto.pump()
                    lines = self.link.read_lines(self.proto.read_wait(s.clock()))
                    now = s.clock()
                    for line in lines:
                        if self.proto.is_banner(line.strip()):
                            self._on_reset(line)
                            break
                        self.proto.on_line(line, now)
                    self.proto.tick(s.clock())
                except LinkLost as exc:
                    self._reconnect(str(exc))
                now = s.clock()
                if now - last_report > 0.1:
                    last_report = now
                    if self.progress:
                        self.progress(s.acked_index + 1, len(s.job))
                    if now - self._cp_t > s.cfg.checkpoint_every_s:
                        self._cp_t = now
                        self._save("running", False)
            if not s.stopping:
                self._drain()
            else:
                status = "stopped"
                message = (f"stopped after line {s.next_index} of {len(s.job)} "
                           f"(last reported executed: {s.executed_index + 1})")
        except StreamAbort as exc:
            status, message = "failed", str(exc)
        except LinkLost as exc:               # lost while connecting or after a reset
            status, message = "failed", f"link lost: {exc}"
        except KeyboardInterrupt:
            status, message = "failed", "interrupted again: quick stop sent, position of the last lines unknown"
            try:
                self.proto.quick_stop()
            except LinkLost:
                pass
        finally:
            s.stats.wall_s = s.clock() - t0
            if self._own_link or status != "completed":
                self.link.close()
        if self.progress:
            self.progress(s.acked_index + 1, len(s.job))
        if status == "completed":
            resume, exact = len(s.job), True
        elif status == "stopped" and not isinstance(self.proto, GrblProtocol):
            resume, exact = s.next_index, True     # every line sent was accepted and will run
        elif self._after_reset is not None:
            resume, exact = self._after_reset
        else:
            resume, exact = s.executed_index + 1, False
        self.s.executed_index = max(s.executed_index, resume - 1) if exact else s.executed_index
        self._save(status, exact, message)
        self.log(message)
        return StreamResult(status, message, s.stats, s.acked_index, s.executed_index, resume, exact,
                            str(self.cp_path) if self.cp_path else None, self.events)

    def _drain(self) -> None:
        """Wait for the executed reports of the last lines (only if the controller sends them)."""
        s = self.s
        end = s.next_index - 1
        if not s.executed_known or s.executed_index >= end:
            return
        t_end = s.clock() + s.cfg.drain_wait_s
        while s.executed_index < end and s.clock() < t_end:
            try:
                for line in self.link.read_lines(0.02):
                    if self.proto.is_banner(line.strip()):
                        raise StreamAbort("controller reset while finishing the last moves")
                    self.proto.on_line(line, s.clock())
                self.proto.tick(s.clock())
            except LinkLost:
                return


def stream_job(job: list[str], port: str, cfg: StreamConfig | None = None, **kw) -> StreamResult:
    """Stream ``job`` (commands without comments) to ``port``; see :class:`Streamer`."""
    start = kw.pop("start_index", 0)
    return Streamer(job, port, cfg, **kw).run(start)
