"""The thesis' buffered scheme for the simulated controller: no line numbers, no oks; the host
asks how many instructions are queued (``queue_query``, answered ``queue_reply``) and refills.
Lines go straight into the instruction memory (``queue_size``), a line arriving while it is full
is lost. After a reset it prints Marlin's banner (the scheme runs on Marlin-like firmware).
"""

from __future__ import annotations

from hybridfab.dnc.simulator import Cmd, SimProtocol


class Rules(SimProtocol):
    name = "buffered"
    processes_queue = False

    def banner(self, moving: bool) -> None:
        sim = self.sim
        sim._send(b"start")
        sim._send("echo:Marlin 2.1.2.1 \u00b0 simulated (hybridfab)".encode())
        sim._send(b"echo: Last Updated: 2024-01-01 | Author: (hybridfab sim)")

    def take(self, text: str) -> bool:
        sim = self.sim
        if text == sim.cfg.queue_query:
            sim._send(sim.cfg.queue_reply.format(n=len(sim.planner) + len(sim.queue)).encode())
            return True
        if len(sim.planner) >= sim.cfg.queue_size:
            sim.stats.rx_dropped_bytes += len(text) + 1   # instruction memory full: line lost
            return True
        sim.stats.accepted += 1
        sim.planner.append(Cmd(sim.stats.accepted, text, True, dwell_end=sim.cfg.move_s))
        if sim.head_end is None:
            sim.head_end = sim.now + sim.cfg.move_s
        return True
