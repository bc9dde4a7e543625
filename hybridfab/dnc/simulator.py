"""A simulated controller: one core, one module per protocol.

Pure logic, no I/O: :meth:`ControllerSim.receive` takes the bytes arriving from the host,
:meth:`ControllerSim.step` advances time, :meth:`ControllerSim.take_output` returns what the
controller sends back. :mod:`hybridfab.dnc.sim_server` puts it on a pty or a TCP socket.

The core models what every controller here shares: a receive ring (128 bytes, Marlin's) that
drops bytes arriving while both the ring and the command queue (4 lines) are full; ``ok`` after
a command is processed (a move: once it is in the 16-block planner); ``ok N<n> P<planner free>
B<queue free>`` with ADVANCED_OK; ``busy:`` keepalives while a command blocks; moves run back to
back; fault injection; every executed line logged (``executed``). What a protocol decides (its
banner, real-time bytes, how a received line enters the queue) is a :class:`SimProtocol` in its
own module: :mod:`~hybridfab.dnc.sim_marlin` (Marlin's real line rules),
:mod:`~hybridfab.dnc.sim_grbl`, :mod:`~hybridfab.dnc.sim_buffered` (the thesis' scheme),
chosen by ``SimConfig.protocol``.
"""

from __future__ import annotations

import random
import re
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

_INT = re.compile(r"[+-]?\d+")
WORD = re.compile(r"^([GMT])(\d+)", re.I)
_MOVES = {"G0", "G1", "G2", "G3"}

UNSOLICITED = (
    b"echo:busy: processing", b"busy: processing", b" T:21.3 /0.0 B:20.9 /0.0 @:0 B@:0", b"wait",
    b"//action:notification hybridfab", b"echo:Settings Stored", b"echo:  M92 X80.00 Y80.00",
    b"\xff\xfe\x00garbage\x81", b"E\xef\xbf\xbd\xef\xbf\xbd\xef\xbf\xbd", b"Unknown: ?\xe9",
)


def strtol(text: str) -> int:
    """The integer at the start of ``text``, 0 if there is none (C's ``strtol``, as the firmware parses)."""
    m = _INT.match(text)
    return int(m.group()) if m else 0


@dataclass
class SimConfig:
    protocol: Literal["marlin", "grbl", "buffered"] = "marlin"
    version: Literal["2.1", "2.0", "1.1"] = "2.1"   # resend-ok and duplicate-drop rules
    advanced_ok: bool = False
    rx_buffer_bytes: int = 128
    command_queue: int = 4           # BUFSIZE (GRBL: 1 line being parsed)
    planner_blocks: int = 16         # BLOCK_BUFFER_SIZE
    move_s: float = 0.001            # time per G0-G3 move
    keepalive_s: float = 2.0         # HOST_KEEPALIVE interval while a command blocks
    report_executed: bool = True     # send "echo:executed N<n>" after each executed numbered line
    require_checksum: bool = False   # reject un-numbered lines (a firmware demanding checksums)
    ok_before_output: bool = False   # M105 answers "ok" then " T:..." on its own line
    boot_s: float = 0.05             # input ignored this long after a reset
    # line-number error text: Marlin's "Line Number is not Last Line Number+1, Last Line: L", or
    # "expected line E got A" (OctoPrint's virtual printer, other firmware)
    error_style: Literal["marlin", "expected_got"] = "marlin"
    queue_query: str = "M400"        # buffered protocol
    queue_reply: str = "queue:{n}"
    queue_size: int = 16


@dataclass
class Faults:
    """Fault injection. Rates are per line received (corruption) or per ok sent."""

    seed: int = 0
    corrupt_rate: float = 0.0
    corrupt_kinds: tuple[str, ...] = ("flip", "truncate", "drop")
    drop_ok_rate: float = 0.0
    drop_all_oks_after: int | None = None   # accepted lines before the all-oks-dropped window
    drop_all_oks_s: float = 5.0
    garbage_rate: float = 0.0               # unsolicited/garbage line per ok
    slow_every: int = 0                     # every k-th move takes slow_move_s
    slow_move_s: float = 0.0
    reset_after_moves: int | None = None    # reboot once after this many executed moves
    bogus_resend_after: int | None = None   # request line 1 again after this many accepted lines
    always_corrupt_n: int | None = None     # corrupt every copy of this line number
    # after accepting a line, request the NEXT one, still in flight (OctoPrint's virtual printer
    # resend_ratio; the line itself is kept and run here): the lines in flight are then accepted
    # and the host's resent copies rejected, one request each
    resend_ahead_rate: float = 0.0
    disconnect_after: int | None = None     # used by the server: accepted lines before a disconnect
    disconnect_s: float = 1.0


@dataclass
class Executed:
    n: int | None
    text: str
    checked: bool   # arrived numbered and checksum-verified
    t: float = 0.0


@dataclass
class SimStats:
    lines_received: int = 0
    accepted: int = 0
    corrupted: int = 0
    errors: int = 0
    silent_duplicates: int = 0
    rx_dropped_bytes: int = 0
    rx_max_bytes: int = 0         # highest receive-ring fill seen
    oks_sent: int = 0
    oks_dropped: int = 0
    resets: int = 0
    unchecked_executed: int = 0
    busy_sent: int = 0
    ahead_requests: int = 0       # resend_ahead_rate faults injected
    rx_full: int = 0              # lines that met a completely full ring (the host overfilled it)


@dataclass
class Cmd:
    """A command in the queue, or a block in the planner (there ``dwell_end`` is its duration)."""

    n: int | None
    text: str
    checked: bool
    blocked_since: float | None = None
    dwell_end: float | None = None


class SimProtocol(ABC):
    """What one controller's protocol decides: its banner after a reset, the real-time bytes it
    acts on at once, how a received line enters the command queue. The core (:class:`ControllerSim`)
    owns the receive ring, the queue, the planner, the oks and the faults."""

    name = ""
    processes_queue = True      # commands at the head of the queue are processed (not: buffered)

    def __init__(self, sim: ControllerSim):
        self.sim = sim

    @property
    def reports_executed(self) -> bool:
        """Whether each executed numbered line is reported (``echo:executed N<n>``)."""
        return False

    def banner(self, moving: bool) -> None:
        """What the controller prints after a reset (``moving``: the planner was not empty)."""
        return None

    def realtime(self, data: bytes, now: float) -> bytes:
        """Act on the real-time bytes in ``data``; the rest, which goes to the receive ring."""
        return data

    def empty_line(self) -> None:
        """An empty line (or only a comment) was taken from the ring."""
        return None

    @abstractmethod
    def take(self, text: str) -> bool:
        """One line from the ring into the command queue; False after an error (ring drained)."""


#: protocol name -> module holding its ``Rules`` class
PROTOCOLS = {"marlin": "hybridfab.dnc.sim_marlin", "grbl": "hybridfab.dnc.sim_grbl",
             "buffered": "hybridfab.dnc.sim_buffered"}


def protocol_rules(name: str) -> type[SimProtocol]:
    """The simulated protocol called ``name`` (imported on first use: the modules import this one)."""
    import importlib

    if name not in PROTOCOLS:
        raise ValueError(f"unknown simulated protocol {name!r}; known: {', '.join(PROTOCOLS)}")
    return importlib.import_module(PROTOCOLS[name]).Rules


class ControllerSim:
    """The controller's core: receive ring, command queue, planner, oks, faults; ``proto`` (a
    :class:`SimProtocol` chosen by ``SimConfig.protocol``) decides what the protocol decides."""

    def __init__(self, config: SimConfig | None = None, faults: Faults | None = None):
        self.cfg = config or SimConfig()
        self.faults = faults or Faults()
        self.rng = random.Random(self.faults.seed)
        self.stats = SimStats()
        self.executed: list[Executed] = []
        self.out = bytearray()
        self.now = 0.0
        self.proto = protocol_rules(self.cfg.protocol)(self)
        self._wire = bytearray()     # bytes of a line still arriving (corruption acts per line)
        self._power_on(0.0)
        self._oks_dropped_until: float | None = None
        self._moves_done = 0
        self._reset_done = False
        self._hold = False

    # ---- state ---------------------------------------------------------------------------------
    def _power_on(self, now: float) -> None:
        self.rx = bytearray()
        self.queue: deque[Cmd] = deque()
        self.planner: deque[Cmd] = deque()
        self.head_end: float | None = None
        self.last_n = 0
        self.booting_until = now + (self.cfg.boot_s if self.stats.resets else 0.0)
        self.alarm = False
        self.last_ln = 0

    def reset(self, now: float) -> None:
        """Reboot: buffers and planner lost, line counter zero, start banner."""
        self.stats.resets += 1
        moving = bool(self.planner)
        self._power_on(now)
        self._wire.clear()
        self._hold = False
        self.proto.banner(moving)

    # ---- output -------------------------------------------------------------------------------
    def _send(self, line: bytes) -> None:
        self.out += line + b"\n"

    def take_output(self) -> bytes:
        data = bytes(self.out)
        self.out.clear()
        return data

    def _ok(self, cmd: Cmd | None = None, *, text: bytes | None = None) -> None:
        f = self.faults
        if f.drop_all_oks_after is not None and self._oks_dropped_until is None \
                and self.stats.accepted >= f.drop_all_oks_after:
            self._oks_dropped_until = self.now + f.drop_all_oks_s
        if (self._oks_dropped_until is not None and self.now < self._oks_dropped_until) or \
                (f.drop_ok_rate and self.rng.random() < f.drop_ok_rate):
            self.stats.oks_dropped += 1
        else:
            self.stats.oks_sent += 1
            if text is not None:
                self._send(text)
            elif self.cfg.advanced_ok:
                n = f"N{cmd.n} " if cmd is not None and cmd.n is not None else ""
                free_p = self.cfg.planner_blocks - len(self.planner)
                free_b = self.cfg.command_queue - len(self.queue)  # acking command still holds a slot
                self._send(f"ok {n}P{free_p} B{free_b}".encode())
            else:
                self._send(b"ok")
        if f.garbage_rate and self.rng.random() < f.garbage_rate:
            self._send(self.rng.choice(UNSOLICITED))

    # ---- input --------------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        self.now = now
        if now < self.booting_until:
            return
        data = self.proto.realtime(data, now)
        self._wire += data
        while True:
            i = self._wire.find(b"\n")
            if i < 0:
                break
            line = bytes(self._wire[: i + 1])
            del self._wire[: i + 1]
            self.stats.lines_received += 1
            self._rx_put(self._maybe_corrupt(line))
        self.step(now)

    def on_disconnect(self) -> None:
        """A half-received line stays in the receive ring, as on a real MCU."""
        if self._wire:
            self._rx_put(bytes(self._wire))
            self._wire.clear()

    def _maybe_corrupt(self, line: bytes) -> bytes:
        f = self.faults
        forced = False
        if f.always_corrupt_n is not None and line.startswith(f"N{f.always_corrupt_n} ".encode()):
            forced = True
        if not forced and not (f.corrupt_rate and self.rng.random() < f.corrupt_rate):
            return line
        body = line[:-1]
        if len(body) < 2:
            return line
        self.stats.corrupted += 1
        kind = self.rng.choice(f.corrupt_kinds)
        pos = self.rng.randrange(len(body))
        if kind == "flip":
            b = bytearray(body)
            b[pos] ^= 1 << self.rng.randrange(7)
            if b[pos] == 0x0A:            # a flipped byte that became a newline: flip another bit
                b[pos] ^= 0x20
            body = bytes(b)
        elif kind == "truncate":
            body = body[: max(1, pos)]
        else:  # drop one byte
            body = body[:pos] + body[pos + 1:]
        return body + b"\n"

    def _rx_put(self, data: bytes) -> None:
        cap = self.cfg.rx_buffer_bytes
        while data:
            space = cap - len(self.rx)
            if space <= 0:
                self.stats.rx_full += 1
                self._service()            # a fast main loop empties the ring into free queue slots
                space = cap - len(self.rx)
                if space <= 0:
                    self.stats.rx_dropped_bytes += len(data)
                    return
            self.rx += data[:space]
            data = data[space:]
            if len(self.rx) > self.stats.rx_max_bytes:
                self.stats.rx_max_bytes = len(self.rx)
        self._service()

    # ---- main loop ----------------------------------------------------------------------------
    def step(self, now: float) -> None:
        self.now = now
        self._run_planner(now)
        self._service()

    def next_event(self) -> float | None:
        """When something will happen without new input (a move ends, a keepalive, a dwell ends)."""
        times = []
        if self.head_end is not None and not self._hold:
            times.append(self.head_end)
        if self.queue:
            c = self.queue[0]
            if c.dwell_end is not None:
                times.append(c.dwell_end)
            if c.blocked_since is not None:
                times.append(c.blocked_since + self.cfg.keepalive_s)
        if self._oks_dropped_until is not None and self._oks_dropped_until > self.now:
            times.append(self._oks_dropped_until)
        return min(times) if times else None

    def _service(self) -> None:
        progress = True
        while progress:
            progress = False
            while len(self.queue) < self.cfg.command_queue and b"\n" in self.rx:
                if not self._take_line():
                    break
                progress = True
            if self.queue and self._process_head():
                progress = True

    def _take_line(self) -> bool:
        """Move one line from the ring into the command queue. False after an error (ring drained)."""
        i = self.rx.find(b"\n")
        raw = bytes(self.rx[:i]).rstrip(b"\r")
        del self.rx[: i + 1]
        text = raw.decode("latin-1").split(";", 1)[0].strip(" ")
        if not text:
            self.proto.empty_line()
            return True
        return self.proto.take(text)

    def _process_head(self) -> bool:
        """Process the command at the head of the queue; False while it blocks."""
        c = self.queue[0]
        m = WORD.match(c.text)
        word = f"{m.group(1).upper()}{int(m.group(2))}" if m else ""
        if not self.proto.processes_queue:
            return False
        if word in _MOVES:
            if len(self.planner) >= self.cfg.planner_blocks or self.alarm:
                return self._blocked(c)
            dur = self.cfg.move_s
            f = self.faults
            if f.slow_every and (self.stats.accepted % f.slow_every == 0):
                dur = f.slow_move_s
            self.planner.append(Cmd(c.n, c.text, c.checked, dwell_end=dur))
            if self.head_end is None:
                self.head_end = self.now + dur
            self._finish(c, log=False)
            return True
        if word in ("G4", "M400", "M109", "M190"):
            if self.planner:
                return self._blocked(c)            # synchronize: wait for the planner to empty
            if c.dwell_end is None:
                p = re.search(r"P(\d+(?:\.\d*)?)", c.text)
                s = re.search(r"S(\d+(?:\.\d*)?)", c.text)
                secs = float(p.group(1)) / 1000 if p else float(s.group(1)) if s and word == "G4" else 0.0
                c.dwell_end = self.now + secs
                c.blocked_since = self.now
            if self.now < c.dwell_end:
                return self._blocked(c)
            self._finish(c, log=True)
            return True
        if word == "M105":
            if self.cfg.ok_before_output:
                self._ok(c)
                self._send(b" T:21.3 /0.0 B:20.9 /0.0 @:0 B@:0")
            else:
                self._ok(c, text=b"ok T:21.3 /0.0 B:20.9 /0.0 @:0 B@:0")
            self._log(c)
            self.queue.popleft()
            return True
        if word == "M110":
            nm = re.search(r"N(-?\d+)", c.text)
            if nm:
                self.last_n = int(nm.group(1))
        if not m:
            self._send(f'echo:Unknown command: "{c.text}"'.encode("latin-1", "replace"))
            self.queue.popleft()
            self._ok(c)
            return True
        self._finish(c, log=True)
        return True

    def _blocked(self, c: Cmd) -> bool:
        if c.blocked_since is None:
            c.blocked_since = self.now
        elif self.now - c.blocked_since >= self.cfg.keepalive_s:
            self.stats.busy_sent += 1
            self._send(b"echo:busy: processing")
            c.blocked_since = self.now
        return False

    def _finish(self, c: Cmd, *, log: bool) -> None:
        if log:
            self._log(c)
        self._ok(c)
        self.queue.popleft()

    def _log(self, c: Cmd) -> None:
        self.executed.append(Executed(c.n, c.text, c.checked, self.now))
        if not c.checked and not c.text.upper().startswith(("M105", "M110")):
            self.stats.unchecked_executed += 1
        if c.n is not None:
            self.last_ln = c.n
            if self.proto.reports_executed:
                self._send(f"echo:executed N{c.n}".encode())

    def _run_planner(self, now: float) -> None:
        while self.head_end is not None and not self._hold and now >= self.head_end:
            done = self.planner.popleft()
            t_end = self.head_end
            self.executed.append(Executed(done.n, done.text, done.checked, t_end))
            if not done.checked:
                self.stats.unchecked_executed += 1
            if done.n is not None:
                self.last_ln = done.n
                if self.proto.reports_executed:
                    self._send(f"echo:executed N{done.n}".encode())
            self._moves_done += 1
            # moves run back to back: the next one starts when this one ends, not when we look
            self.head_end = t_end + self.planner[0].dwell_end if self.planner else None
            f = self.faults
            if f.reset_after_moves is not None and not self._reset_done and self._moves_done >= f.reset_after_moves:
                self._reset_done = True
                self.reset(now)
                return
            self._service()

@dataclass
class SimSummary:
    """What a test compares: executed job lines, in order, and whether each was checked."""

    lines: list[str] = field(default_factory=list)
    unchecked: int = 0


def executed_job_lines(sim: ControllerSim, prods: tuple[str, ...] = ("M105", "M110")) -> SimSummary:
    """The executed lines without the streamer's own prods and counter resets."""
    s = SimSummary()
    for e in sim.executed:
        if e.text.upper().startswith(prods):
            continue
        s.lines.append(e.text)
        if not e.checked:
            s.unchecked += 1
    return s
