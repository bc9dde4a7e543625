"""The thesis' scheme: ask the controller how many instructions it holds, refill below a threshold.

The query command and the reply pattern (a regex with one group, the count) come from the
machine profile (``[dnc] queue_query``, ``queue_reply``, ``queue_low``, ``queue_size``). The reply
counts every line sent before the query (the link keeps order), so after ``k`` lines and a
reply ``q`` the controller holds ``q`` instructions and has executed the other ``sent - q``.
"""

from __future__ import annotations

import re

from hybridfab.dnc.framing import frame_plain
from hybridfab.dnc.marlin import settle
from hybridfab.dnc.session import Session, StreamAbort


class BufferedProtocol:
    name = "buffered"

    def __init__(self, s: Session):
        self.s = s
        self.cfg = s.cfg
        try:
            self.reply = re.compile(self.cfg.queue_reply)
        except re.error as exc:
            raise StreamAbort(f"queue_reply {self.cfg.queue_reply!r} is not a valid regex: {exc}") from None
        if self.reply.groups != 1:
            raise StreamAbort(f"queue_reply {self.cfg.queue_reply!r} must have exactly one group (the count)")
        self.query = f"{self.cfg.queue_query}\n".encode()
        self.waiting = 0            # queries sent and not answered
        self.query_t = 0.0
        self.next_query = 0.0
        self.held_count: int | None = None
        self.base = 0               # job index of the first line sent since (re)start
        self.unanswered = 0

    def is_banner(self, line: str) -> bool:
        return line.strip() == "start" or line.startswith("Grbl ")

    def start(self, index: int, read) -> None:
        self.s.next_index = index
        self.base = index
        settle(self.s, read, self.is_banner)
        self.waiting = 0
        self.held_count = None
        self.next_query = 0.0

    def on_reset(self) -> None:
        self.waiting = 0

    def on_reconnect(self) -> None:
        self.waiting = 0
        self.next_query = 0.0

    def resume_point(self) -> tuple[int, bool]:
        return self.s.executed_index + 1, self.s.executed_known

    def quick_stop(self) -> None:
        self.s.stopping = True

    def done(self) -> bool:
        return self.s.next_index >= len(self.s.job) and self.held_count == 0 and not self.waiting

    def pump(self) -> None:
        now = self.s.clock()
        if self.waiting or now < self.next_query:
            return
        self.waiting += 1
        self.query_t = now
        self.s.send(self.query)

    def tick(self, now: float) -> None:
        if self.waiting and now - self.query_t > self.cfg.quiet_s:
            self.s.stats.timeouts += 1
            self.unanswered += 1
            if self.unanswered > self.cfg.max_prods:
                raise StreamAbort(f"the controller has not answered {self.cfg.queue_query!r} "
                                  f"{self.cfg.max_prods} times; check queue_query/queue_reply in the profile")
            self.waiting = 1          # ask again and use only the answer to the newest query
            self.query_t = now
            self.s.send(self.query)

    def on_line(self, line: str, now: float) -> None:
        m = self.reply.search(line)
        if not m:
            self.s.stats.ignored_lines += 1
            return
        self.waiting = max(0, self.waiting - 1)
        self.unanswered = 0
        if self.waiting:
            return                    # an answer to an older query: stale
        s = self.s
        q = int(m.group(1))
        self.held_count = q
        s.executed(s.next_index - q - 1 if s.next_index - q - 1 >= self.base else None)
        s.acked(s.next_index - 1 if s.next_index > self.base else None)
        if q < self.cfg.queue_low and not s.stopping:
            k = min(self.cfg.queue_size - q, len(s.job) - s.next_index)
            if k > 0:
                s.next_index += k
                s.send(b"".join(frame_plain(c) for c in s.job[s.next_index - k:s.next_index]))
            self.next_query = now
        else:
            self.next_query = now + self.cfg.poll_s
