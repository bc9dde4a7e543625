"""GRBL's rules for the simulated controller: real-time bytes acted on at once (``?`` a status
report with the planner's and the ring's free space, ``!`` feed hold, ``~`` cycle start, ctrl-x a
reset), ``ok`` for an empty line, ``error:<code>`` for a word GRBL does not support, ``error:9``
while in alarm until ``$X`` or ``$H``, and ``ALARM:3`` after a reset that interrupted a move.
"""

from __future__ import annotations

import re

from hybridfab.dnc.simulator import WORD, Cmd, SimProtocol, strtol

REALTIME = {0x3F, 0x21, 0x7E, 0x18}  # ? ! ~ ctrl-x


class Rules(SimProtocol):
    name = "grbl"

    def banner(self, moving: bool) -> None:
        sim = self.sim
        sim._send(b"\r\nGrbl 1.1h ['$' for help]")
        if moving:
            sim.alarm = True
            sim._send(b"ALARM:3")

    def empty_line(self) -> None:
        self.sim._send(b"ok")          # GRBL answers an empty line with ok

    def realtime(self, data: bytes, now: float) -> bytes:
        if not any(b in REALTIME for b in data):
            return data
        kept = bytearray()
        for b in data:
            if b in REALTIME:
                self._realtime(b, now)
                if b == 0x18:
                    kept.clear()
            else:
                kept.append(b)
        return bytes(kept)

    def _realtime(self, b: int, now: float) -> None:
        sim = self.sim
        if b == 0x3F:  # ?
            state = "Alarm" if sim.alarm else "Hold" if sim._hold else "Run" if sim.planner else "Idle"
            ln = sim.planner[0].n if sim.planner and sim.planner[0].n is not None else sim.last_ln
            free_p = sim.cfg.planner_blocks - len(sim.planner)
            free_rx = sim.cfg.rx_buffer_bytes - len(sim.rx) - len(sim._wire)
            sim._send(f"<{state}|MPos:0.000,0.000,0.000|Bf:{free_p},{free_rx}|Ln:{ln}|FS:0,0>".encode())
        elif b == 0x21:  # ! feed hold
            if not sim._hold and sim.head_end is not None:
                self._held_left = max(0.0, sim.head_end - now)
            sim._hold = True
        elif b == 0x7E:  # ~ cycle start
            if sim._hold:
                sim._hold = False
                if sim.planner:
                    sim.head_end = now + getattr(self, "_held_left", sim.cfg.move_s)
        elif b == 0x18:
            sim.reset(now)

    def take(self, text: str) -> bool:
        sim = self.sim
        n = None
        body = text
        if text[0] in "Nn":
            n = strtol(text[1:])
            sp = text.find(" ")
            body = text[sp + 1:].strip() if sp >= 0 else ""
        if sim.alarm and not body.startswith("$"):
            sim._send(b"error:9")
            return True
        if body in ("$X", "$H"):
            sim.alarm = False
            sim._send(b"[MSG:Caution: Unlocked]" if body == "$X" else b"ok")
            if body == "$X":
                sim._send(b"ok")
            return True
        if re.search(r"[^A-Z0-9 .\-]", body.upper().replace("$", "")) or re.search(r"[ABCDEHOQUVW]", body.upper()[1:]):
            sim._send(b"error:20")                # a word GRBL does not support
            return True
        if not WORD.match(body) or "*" in body:
            sim._send(b"error:20" if WORD.match(body) is None and body[:1].isalpha() else b"error:2")
            return True
        sim.stats.accepted += 1
        sim.queue.append(Cmd(n, body, True))
        return True
