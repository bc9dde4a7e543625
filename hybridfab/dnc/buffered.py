"""The thesis' scheme: ask the controller how many instructions it holds, refill below a threshold.

The query command and the reply pattern (a regex with one group, the count) come from the
machine profile (``[dnc] queue_query``, ``queue_reply``, ``queue_low``, ``queue_size``). The reply
counts every line sent before the query (the link keeps order), so after ``k`` lines and a
reply ``q`` the controller holds ``q`` instructions and has executed the other ``sent - q``.
Nothing is sent while a query is unanswered, so an answer to any query still open describes the
lines sent so far. A query that times out is asked again and the first answer used; the other
answer, if it comes at all, would count fewer lines than were sent after it (the memory would be
overfilled and the controller drops what does not fit), so it is discarded, and the next query
waits ``quiet_s`` for it. A reply when no query is open is discarded too. The job ends when a
reply after the last line says the controller holds nothing: every line has run.

Pacing. A reply is a round trip old and the lines it triggers land half a round trip later, so
the threshold is applied to the count expected when a refill decided at the *next* answer would
land (``q - rate * 1.5 * rtt``, the rate being the lines executed per second between two replies
that both found the controller busy): refilling only when the reported count is below
``queue_low`` lets the memory run nearly dry at every refill once the round trip is a few moves
long (88 % of the ideal at 2 ms per direction with 1 ms moves). While no refill is due, the next
query is timed for when that expected count reaches ``queue_low``: ``poll_s`` apart until a rate
is known, at most 0.25 s apart after.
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
        self.waiting = False        # a query is open
        self.timed_out = 0          # queries timed out since the last answer (their answer may be late)
        self.query_t = 0.0
        self.next_query = 0.0
        self.held_count: int | None = None
        self.base = 0               # job index of the first line sent since (re)start
        self.unanswered = 0
        self.rate: float | None = None   # lines executed per second while busy
        self.rtt: float | None = None    # query-to-answer time
        self.last_sample: tuple[float, int, int] | None = None   # (time, executed index, count)

    def is_banner(self, line: str) -> bool:
        return line.strip() == "start" or line.startswith("Grbl ")

    def start(self, index: int, read) -> None:
        self.s.next_index = index
        self.base = index
        settle(self.s, read, self.is_banner)
        self.waiting, self.timed_out = False, 0
        self.last_sample = None
        self.held_count = None
        self.next_query = 0.0

    def on_reset(self) -> None:
        self.waiting, self.timed_out = False, 0
        self.last_sample = None

    def on_reconnect(self) -> None:
        self.waiting, self.timed_out = False, 0
        self.last_sample = None
        self.next_query = 0.0

    def resume_point(self) -> tuple[int, bool]:
        return self.s.executed_index + 1, self.s.executed_known

    def quick_stop(self) -> None:
        self.s.stopping = True

    def done(self) -> bool:
        return self.s.next_index >= len(self.s.job) and self.held_count == 0 and not self.waiting

    def read_wait(self, now: float) -> float | None:
        """Do not sleep past a paced query (None: the link's own poll interval)."""
        if self.waiting:
            return None
        return min(self.cfg.poll_s, max(0.0, self.next_query - now))

    def pump(self) -> None:
        now = self.s.clock()
        if self.waiting or now < self.next_query:
            return
        self.waiting = True
        self.query_t = now
        self.s.send(self.query)

    def tick(self, now: float) -> None:
        if self.waiting and now - self.query_t > self.cfg.quiet_s:
            self.s.stats.timeouts += 1
            self.unanswered += 1
            if self.unanswered > self.cfg.max_prods:
                raise StreamAbort(f"the controller has not answered {self.cfg.queue_query!r} "
                                  f"{self.cfg.max_prods} times; check queue_query/queue_reply in the profile")
            # ask again: the first answer to either query will do (nothing was sent in between)
            self.timed_out += 1
            self.query_t = now
            self.s.send(self.query)

    def on_line(self, line: str, now: float) -> None:
        m = self.reply.search(line)
        if not m:
            self.s.stats.ignored_lines += 1
            return
        self.unanswered = 0
        if not self.waiting:
            # no query open: the late answer to one that timed out, or noise; it may count fewer
            # lines than were sent since
            self.s.stats.stale_replies += 1
            return
        self.waiting = False
        late, self.timed_out = self.timed_out, 0
        s = self.s
        q = int(m.group(1))
        if not late:
            rtt = now - self.query_t
            self.rtt = rtt if self.rtt is None else 0.7 * self.rtt + 0.3 * rtt
        self._sample(now, s.next_index - q - 1, q)
        self.held_count = q
        s.executed(s.next_index - q - 1 if s.next_index - q - 1 >= self.base else None)
        s.acked(s.next_index - 1 if s.next_index > self.base else None)
        if self._expected(q) < self.cfg.queue_low and not s.stopping:
            k = min(self.cfg.queue_size - q, len(s.job) - s.next_index)
            if k > 0:
                s.next_index += k
                s.send(b"".join(frame_plain(c) for c in s.job[s.next_index - k:s.next_index]))
                self.held_count = q + k   # not done until a later reply says these have run
            self.next_query = now
        else:
            self.next_query = now + self._pause(q)
        if late:
            # the other answer to a query that timed out may still come: it must not be taken
            # for the answer to the next query
            self.next_query = now + self.cfg.quiet_s

    def _sample(self, now: float, executed: int, q: int) -> None:
        prev, self.last_sample = self.last_sample, (now, executed, q)
        if prev is None or prev[2] == 0 or q == 0 or now - prev[0] < 1e-3 or executed < prev[1]:
            return                      # idle in between: no rate from this pair
        rate = (executed - prev[1]) / (now - prev[0])
        self.rate = rate if self.rate is None else 0.7 * self.rate + 0.3 * rate

    def _expected(self, q: float) -> float:
        """The count when a refill decided at the next answer would land: a round trip for that
        query and half of one for the lines (``q`` until a rate is known)."""
        if not self.rate or self.rtt is None:
            return q
        return q - self.rate * 1.5 * self.rtt

    def _pause(self, q: int) -> float:
        """How long to wait before asking again, no refill needed yet."""
        if not self.rate or self.rtt is None:
            return self.cfg.poll_s
        return min(0.25, max(0.0, (self._expected(q) - self.cfg.queue_low) / self.rate))
