"""GRBL 1.1: character counting against the receive buffer, real-time status, hold, reset.

Every line is answered by exactly one ``ok`` or ``error:<code>``; the host keeps the bytes of the
unanswered lines (each with its newline) within ``rx_buffer_bytes - 1``, as GRBL's own
``stream.py`` does. Real-time bytes are never buffered: ``?`` asks for a status report
(``<Run|...|Bf:<free blocks>,<free rx bytes>|Ln:<line>>``), ``!`` holds, ``~`` resumes and
0x18 resets. Lines carry ``N`` words so that ``Ln:`` names the line being executed. GRBL has no
checksum: a line damaged on the wire cannot be detected, so use a reliable link.
"""

from __future__ import annotations

import re
from collections import deque

from hybridfab.dnc.framing import frame_plain
from hybridfab.dnc.marlin import settle
from hybridfab.dnc.session import Session, StreamAbort

_STATUS = re.compile(r"^<([A-Za-z]+)[^>]*>")
_BF = re.compile(r"Bf:(\d+),(\d+)")
_LN = re.compile(r"Ln:(\d+)")
_ERROR = re.compile(r"^error:(\d+)", re.I)
ERRORS = {1: "expected command letter", 2: "bad number format", 3: "invalid $ statement",
          9: "G-code locked out during alarm or jog", 20: "unsupported or invalid g-code command",
          22: "feed rate has not yet been set", 24: "two G-code commands that both require XYZ"}

FEED_HOLD, CYCLE_START, STATUS, SOFT_RESET = b"!", b"~", b"?", b"\x18"


class GrblProtocol:
    name = "grbl"

    def __init__(self, s: Session):
        self.s = s
        self.cfg = s.cfg
        self.out: deque[tuple[int, int]] = deque()   # (job index, bytes) awaiting ok/error
        self.in_rx = 0
        self.state = "Unknown"
        self.ln: int | None = None
        self.bf: tuple[int, int] | None = None
        self.last_status = 0.0
        self.last_ok = s.clock()
        self.held = False
        self.bf_max = 0                # most free planner blocks seen: the planner's size when idle

    def _frame(self, index: int) -> bytes:
        n = index + 1 + self.cfg.grbl_line_offset if self.cfg.grbl_line_numbers else None
        return frame_plain(self.s.job[index], n)

    def is_banner(self, line: str) -> bool:
        return line.startswith("Grbl ")

    def start(self, index: int, read) -> None:
        self.out.clear()
        self.in_rx = 0
        self.s.next_index = index
        alarms = [line.strip() for line in settle(self.s, read, self.is_banner) if line.startswith("ALARM")]
        if alarms:
            raise StreamAbort(f"controller in alarm after its reset ({alarms[-1]}): position lost; home ($H), "
                              f"then resume with --resume or --from-line")
        self.s.send(b"\n")   # GRBL answers an empty line with ok: proves the link and the protocol
        t_end = self.s.clock() + 5 * self.cfg.handshake_s
        while self.s.clock() < t_end:
            for line in read():
                if line.strip() == "ok":
                    self.s.log("connected: GRBL protocol")
                    self.last_ok = self.s.clock()
                    return
                if line.startswith("ALARM"):
                    raise StreamAbort(f"controller in alarm ({line.strip()}): home or unlock ($H/$X) first")
        raise StreamAbort("the controller does not answer (wrong port, baud rate or protocol?)")

    def on_reset(self) -> None:
        self.out.clear()
        self.in_rx = 0

    def on_reconnect(self) -> None:
        self.s.send(STATUS)

    def resume_point(self) -> tuple[int, bool]:
        # Ln is the line executing at the last report; it may have finished since (uncertain)
        if self.ln is None or self.ln <= 0:
            return self.s.executed_index + 1, False
        return max(0, self.ln - 1), False

    def done(self) -> bool:
        return self.s.next_index >= len(self.s.job) and not self.out

    def read_wait(self, now: float) -> float | None:
        return None                    # the link's own poll interval

    def pump(self) -> None:
        s = self.s
        if self.held or s.stopping:
            return
        limit = self.cfg.rx_buffer_bytes - 1
        while s.next_index < len(s.job):
            data = self._frame(s.next_index)
            if self.in_rx + len(data) > limit:
                return
            self.out.append((s.next_index, len(data)))
            self.in_rx += len(data)
            s.next_index += 1
            s.send(data)

    def tick(self, now: float) -> None:
        if now - self.last_status >= self.cfg.status_every_s:
            self.last_status = now
            self.s.send(STATUS)

    def feed_hold(self) -> None:
        self.held = True
        self.s.send(FEED_HOLD)

    def resume(self) -> None:
        self.held = False
        self.s.send(CYCLE_START)

    def quick_stop(self) -> None:
        self.s.send(FEED_HOLD)

    def soft_reset(self) -> None:
        self.s.send(SOFT_RESET)

    def on_line(self, line: str, now: float) -> None:
        low = line.strip()
        if low == "ok":
            self._pop(now)
            return
        m = _ERROR.match(low)
        if m:
            index = self._pop(now)
            code = int(m.group(1))
            text = self.s.job[index] if index is not None else "?"
            self.feed_hold()
            raise StreamAbort(f"line {index + 1 if index is not None else '?'} ({text!r}): error:{code} "
                              f"{ERRORS.get(code, '')}; feed hold sent (lines already buffered may run)")
        if low.startswith("ALARM"):
            raise StreamAbort(f"controller alarm: {low}; home or unlock before resuming")
        m = _STATUS.match(low)
        if m:
            self.state = m.group(1)
            bf = _BF.search(low)
            if bf:
                self.bf = (int(bf.group(1)), int(bf.group(2)))
                self.bf_max = max(self.bf_max, self.bf[0])
            ln = _LN.search(low)
            if ln:
                # Ln of another program (the one before on this link, with lower N words) is <= 0
                self.ln = int(ln.group(1)) - self.cfg.grbl_line_offset
                done = self.ln if self.state == "Idle" else self.ln - 1
                if 0 < done <= len(self.s.job):
                    self.s.executed(done - 1)
            if (self.state == "Idle" and not self.out and self.s.next_index > 0 and self.bf is not None
                    and self.bf[0] >= self.bf_max):
                # every line sent was acknowledged before this report and the planner is empty: all
                # ran. Ln names the last motion block only, so a program ending in M5/M2 (as every
                # carve program does) would otherwise never be reported finished.
                self.s.executed(self.s.next_index - 1)
            self._recover_lost_ok(now)
            return
        self.s.stats.ignored_lines += 1

    def _pop(self, now: float) -> int | None:
        self.last_ok = now
        if not self.out:
            return None
        index, nbytes = self.out.popleft()
        self.in_rx -= nbytes
        self.s.acked(index)
        return index

    def _recover_lost_ok(self, now: float) -> None:
        """Idle, planner empty, receive buffer empty and Ln = last sent line: the missing oks were lost."""
        if not self.out or self.state != "Idle" or now - self.last_ok < self.cfg.quiet_s:
            return
        if self.bf is not None and self.ln == self.out[-1][0] + 1 and self.bf[1] >= self.cfg.rx_buffer_bytes - 1:
            self.s.stats.timeouts += 1
            while self.out:
                self._pop(now)
