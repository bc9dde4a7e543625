"""Marlin's line rules for the simulated controller (``Marlin/src/gcode/queue.cpp``).

The checks in the firmware's order (line number, then checksum, then missing checksum); the whole
receive ring drained after an error, then ``Resend: <last_N+1>`` (followed by ``ok`` on 1.1.x and
2.1, not on 2.0.x); 2.1's silent drop of a line numbered ``last_N`` or ``last_N-1``; un-numbered
lines executed without any check (or rejected, for a firmware demanding checksums); ``start`` and
a banner (with non-ASCII bytes) after a reset; each executed numbered line optionally reported as
``echo:executed N<n>``.
"""

from __future__ import annotations

from hybridfab.dnc.framing import checksum
from hybridfab.dnc.simulator import Cmd, SimProtocol, strtol


class Rules(SimProtocol):
    name = "marlin"

    def __init__(self, sim):
        super().__init__(sim)
        self._bogus_done = False

    @property
    def reports_executed(self) -> bool:
        return self.sim.cfg.report_executed

    def banner(self, moving: bool) -> None:
        sim = self.sim
        sim._send(b"start")
        sim._send("echo:Marlin 2.1.2.1 \u00b0 simulated (hybridfab)".encode())
        sim._send(b"echo: Last Updated: 2024-01-01 | Author: (hybridfab sim)")

    def take(self, text: str) -> bool:
        sim = self.sim
        if text[0] == "N":
            m110 = "M110" in text
            npos = text
            if m110:
                j = text.find("N", 4)
                if j >= 0:
                    npos = text[j:]
            n = strtol(npos[1:])
            if n != sim.last_n + 1 and not m110:
                if sim.cfg.version == "2.1" and n in (sim.last_n - 1, sim.last_n):
                    sim.stats.silent_duplicates += 1
                    return True
                return self._line_error("Line Number is not Last Line Number+1", got=n)
            star = text.rfind("*")
            if star < 0:
                return self._line_error("No Checksum with line number")
            if strtol(text[star + 1:]) != checksum(text[:star]):
                return self._line_error("checksum mismatch")
            sim.last_n = n
            body = text[:star]
            sp = body.find(" ")
            body = body[sp + 1:].strip() if sp >= 0 else ""
            sim.stats.accepted += 1
            self._check_faults_on_accept()
            sim.queue.append(Cmd(n, body, True))
            if sim.faults.resend_ahead_rate and sim.rng.random() < sim.faults.resend_ahead_rate:
                sim.stats.ahead_requests += 1
                self._report_error("checksum mismatch", drain=False)   # the lines in flight stay
        else:
            if sim.cfg.require_checksum:
                return self._line_error("No Line Number with checksum")
            star = text.rfind("*")
            sim.queue.append(Cmd(None, (text[:star] if star >= 0 else text).strip(), False))
        return True

    def _check_faults_on_accept(self) -> None:
        sim = self.sim
        f = sim.faults
        if f.bogus_resend_after is not None and not self._bogus_done and sim.stats.accepted >= f.bogus_resend_after:
            self._bogus_done = True
            sim._send(b"Resend: 1")
            sim._send(b"ok")

    def _line_error(self, msg: str, got: int | None = None) -> bool:
        self._report_error(msg, got)
        return False

    def _report_error(self, msg: str, got: int | None = None, *, drain: bool = True) -> None:
        sim = self.sim
        sim.stats.errors += 1
        if got is not None and sim.cfg.error_style == "expected_got":
            sim._send(f"Error:expected line {sim.last_n + 1} got {got}".encode())
        else:
            sim._send(f"Error:{msg}, Last Line: {sim.last_n}".encode())
        if drain:
            sim.rx.clear()                 # Marlin drains the whole ring after an error
        sim._send(f"Resend: {sim.last_n + 1}".encode())
        if sim.cfg.version in ("2.1", "1.1"):
            sim._ok(None)
