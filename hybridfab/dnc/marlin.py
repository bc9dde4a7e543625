"""The Marlin (RepRap) line protocol: numbered, checksummed lines, resends, ADVANCED_OK flow control.

Flow control. Every line is numbered and checksummed, on every transport. The lines the
controller has not acknowledged are in its command queue (at most ``command_queue`` of them,
the oldest) or in its receive ring; the rest must fit the ring (``rx_buffer_bytes``, less room
kept for a prod). A larger window overflows the ring; Marlin drops the bytes and may execute a
fragment without a line number, hence without a checksum. With ADVANCED_OK every ``ok N<n>``
says which line it acknowledges, so lines up to ``n`` leave the window and a lost ``ok`` costs
nothing. With plain ``ok`` the window pops the oldest line per ``ok`` and an ``M105`` every
``sync_every_lines`` lines resynchronises it (its ``ok T:`` proves everything sent before it was
processed).

Recovery. A lost ``ok`` is recovered by a prod, an ``M105`` numbered and checksummed like every
line (an un-numbered one damaged on the wire runs as another command, unchecked: ``M1``, ``M10``,
``M104``...; ``numbered_prods=False`` sends the plain one), never by sending a line again: Marlin
2.1 drops a repeat of either of its last two line numbers silently, so a rewind deadlocks. Lines
really missing are found by the controller's own line-number check, which asks for them. A resend
request outside the history, for a line already acknowledged, or for the same line again and
again aborts the job. The end of the job is confirmed by a numbered ``M105``: once the controller
accepts it, every line before it was accepted too.

Resend requests. Every line in flight behind a rejected one is rejected too, each with one more
request for the same line: those echoes are stale, not a stuck line. Some controllers (OctoPrint's
virtual printer) ask for a line that is still on its way; it then arrives and is accepted, and the
copies sent again are rejected as duplicates. So a request for ``k`` also says that every line
before ``k`` was read (the window keeps at most a queue's worth of them); ``ok N<n>`` accepts line
``n`` even when it was taken as rejected (its pending copies are dropped); ``expected line E got A``
with ``A < E`` is the echo of a duplicate, not a reason to send more, and so is Marlin's
``Line Number is not Last Line Number+1`` (which names no line) while copies of lines before ``E``
are unanswered, one copy per error (a checksum error never is); and a numbered ``M105`` after the
copies clears the window of those the controller rejected or dropped silently.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, replace

from hybridfab.dnc.framing import frame_marlin
from hybridfab.dnc.session import Session, StreamAbort

_RESEND = re.compile(r"^(?:resend|rs)\s*[:\s]\s*n?\s*:?\s*(\d+)", re.I)
_OK_N = re.compile(r"\bN(-?\d+)")
_ADV = re.compile(r"\bP\d+\s+B\d+")
_LAST_LINE = re.compile(r"last\s*line\s*:?\s*(\d+)", re.I)
_EXPECTED = re.compile(r"expected\s+line\s*:?\s*(\d+)(?:\s*,?\s*got\s*:?\s*(\d+))?", re.I)
# the line that arrived carried the wrong number (Marlin checks the number before the checksum)
_NUMBER_ERROR = re.compile(r"line\s*number\s*is\s*not|expected\s+line", re.I)
_EXECUTED = re.compile(r"echo:\s*executed\s+N(\d+)", re.I)
_FATAL = re.compile(r"halted|kill\(\)|maxtemp|mintemp|thermal runaway|printer stopped", re.I)
PROD = "M105"
# commands that may keep a controller without host keepalive silent for long (OctoPrint's list)
LONG_RUNNING = re.compile(r"^(G4|G28|G29|G30|G32|M0|M1|M109|M190|M191|M303|M400|M600)\b", re.I)


@dataclass
class _Entry:
    n: int | None          # line number; None: an un-numbered prod
    index: int | None      # job line; None: prod, sentinel, M110
    nbytes: int
    m105: bool = False
    sentinel: bool = False
    quiet: bool = False    # a prod after a quiet period
    seq: int = 0           # send order (a re-sent line gets a new one)
    doomed: bool = False   # rejected by a resend request, may still be on the wire, in the ring or
    #                        (damaged into an un-numbered line) in the queue, where it earns an ok
    doomed_t: float = -1.0  # when; the requested line itself (doomed_t < 0) waits for an ok
    sent_t: float = 0.0
    resent: bool = False   # a copy sent again after a resend request


class Window:
    """The lines in flight: sent and not yet answered, in send order (``out``), each with its ring
    bytes, and the history of the last ``history_lines`` numbered lines, to send again from.

    The oldest ``command_queue`` lines in flight sit in the controller's command queue; the rest
    must fit its receive ring (:meth:`fits`).
    """

    def __init__(self, s: Session):
        self.s = s
        self.cfg = s.cfg
        self.out: deque[_Entry] = deque()
        self.seq = 0
        self.rtt = deque([0.05], maxlen=32)   # send-to-ok times (an overestimate of the round trip)
        self.history: dict[int, _Entry] = {}
        self.history_data: dict[int, bytes] = {}
        self.hist_order: deque[int] = deque()
        self.next_n = 1

    def fits(self, nbytes: int, reserve: int) -> bool:
        """Whether ``nbytes`` more can be sent with ``reserve`` bytes of the ring kept free."""
        q = self.cfg.command_queue
        if len(self.out) < q:
            return True
        rx = nbytes
        for i, e in enumerate(self.out):
            if i >= q:
                rx += e.nbytes
        return rx <= self.cfg.rx_buffer_bytes - reserve

    def remember(self, entry: _Entry, data: bytes) -> None:
        self.history[entry.n] = entry
        self.history_data[entry.n] = data
        self.hist_order.append(entry.n)
        while len(self.hist_order) > self.cfg.history_lines:
            old = self.hist_order.popleft()
            self.history.pop(old, None)
            self.history_data.pop(old, None)

    def push(self, entry: _Entry) -> None:
        self.seq += 1
        entry.seq = self.seq
        entry.sent_t = self.s.clock()
        self.out.append(entry)

    def expire_doomed(self, now: float) -> None:
        """Rejected lines that were on the wire have arrived (and been dropped) after a round trip."""
        limit = now - (2 * max(self.rtt) + 0.01)
        if any(e.doomed and 0 <= e.doomed_t < limit for e in self.out):
            self.out = deque(e for e in self.out if not (e.doomed and 0 <= e.doomed_t < limit))

    def pop_through(self, pred) -> bool:
        """Pop entries up to and including the oldest one matching ``pred``; False if none matches."""
        if not any(pred(e) for e in self.out):
            return False
        while self.out:
            e = self.out.popleft()
            self.acked(e, sample=pred(e) and e.n is not None)
            if pred(e):
                return True
        return True

    def acked(self, e: _Entry, sample: bool = False) -> None:
        self.s.acked(e.index)
        if sample and not e.doomed:
            self.rtt.append(self.s.clock() - e.sent_t)

    def prune_read(self, last: int) -> None:
        """The controller has accepted line ``last`` (it asks for ``last + 1``): it has read every
        transmission sent up to the first one of ``last``, and of those only the newest
        ``command_queue`` can still wait in its queue for an ok. Older ones were answered, their ok
        lost or taken for a rejected line's: they leave the window (plain ok lags without this)."""
        first = self.history.get(last)
        if first is None or first.seq <= 0:
            return
        self.s.acked(first.index)          # progress: lines up to ``last`` are in
        read = [i for i, e in enumerate(self.out) if e.seq <= first.seq]
        excess = len(read) - self.cfg.command_queue
        if excess <= 0:
            return
        drop = set(read[:excess])
        for i in sorted(drop):
            if not self.out[i].doomed:
                self.acked(self.out[i])
        self.out = deque(e for i, e in enumerate(self.out) if i not in drop)

    def copies_unsynced(self) -> bool:
        """Lines sent again are in flight with no M105 after them (a sync clears the window of the
        copies the controller rejects or drops; a copied M105 is such a sync, else syncs chain)."""
        for e in reversed(self.out):
            if e.m105:
                return False
            if e.resent:
                return True
        return False

    def ack_all(self) -> None:
        """Everything in flight was accepted (a sync's answer proved it)."""
        while self.out:
            self.acked(self.out.popleft())


class ResendTracker:
    """What the controller's errors and resend requests have said so far.

    An error line is kept (:meth:`note_error`) until its resend request, or an ok, arrives. The
    lines to send again wait in ``resend_queue``; the copies sent and not yet answered, in
    ``copies``. A request for the same line as the last one counts toward ``max_same_resend``,
    and the requests expected as echoes of one rejection, toward ``stale_budget``.
    """

    def __init__(self, cfg):
        self.cfg = cfg
        self.resend_queue: deque[int] = deque()
        self.after_resend = False
        self.stale_n: int | None = None
        self.stale_budget = 0
        self.last_resend_n: int | None = None
        self.same_resend = 0
        self.max_acked_n = 0               # moves only on an explicit "ok N<n>" (a prod's answer also clears lost lines)
        self.err_expect: int | None = None
        self.err_got: int | None = None    # "expected line E got A": the rejected line's number
        self.err_number = False            # the error was a line-number error (not a checksum)
        self.copied: set[int] = set()      # line numbers sent again at least once
        # copies (seq, n) not yet answered by a rejection or by a later sync's "ok T:"
        self.copies: deque[tuple[int, int]] = deque()
        self.err_expect_t = 0.0

    def clear(self) -> None:
        """The controller was reset: nothing it asked for is still wanted."""
        self.resend_queue.clear()
        self.copies.clear()

    def note_error(self, low: str, now: float) -> None:
        """Keep what an error line says: the line it expects next, the one it rejected, the kind."""
        m = _EXPECTED.search(low)
        self.err_got = None
        self.err_number = bool(_NUMBER_ERROR.search(low))
        if m:
            self.err_expect = int(m.group(1))
            self.err_got = int(m.group(2)) if m.group(2) else None
        else:
            m = _LAST_LINE.search(low)
            if m:
                self.err_expect = int(m.group(1)) + 1
        self.err_expect_t = now

    def take_error(self) -> tuple[int | None, bool]:
        """The rejected line's number (if the error named it) and whether it was a number error;
        both forgotten."""
        got, self.err_got = self.err_got, None
        number_error, self.err_number = self.err_number, False
        return got, number_error

    def note_copy(self, seq: int, n: int) -> None:
        """Line ``n`` was sent again, as transmission ``seq``."""
        self.copied.add(n)
        self.copies.append((seq, n))
        if len(self.copies) > self.cfg.history_lines:
            self.copies.popleft()      # (a sync's answer normally clears them long before)

    def copies_read_before(self, seq: int) -> None:
        """Every copy sent before transmission ``seq`` has been read: accepted or already rejected."""
        while self.copies and self.copies[0][0] < seq:
            self.copies.popleft()

    def drop_copy(self, pred) -> tuple[int, int] | None:
        """Forget the oldest unanswered copy matching ``pred(n)``; the (seq, n) forgotten, if any."""
        c = next((c for c in self.copies if pred(c[1])), None)
        if c is not None:
            self.copies.remove(c)
        return c

    def count_request(self, n: int) -> None:
        """One more request for line ``n``; too many in a row for the same line aborts."""
        if n == self.last_resend_n:
            self.same_resend += 1
            if self.same_resend >= self.cfg.max_same_resend:
                raise StreamAbort(f"the controller keeps requesting line N{n} "
                                  f"({self.same_resend} times in a row); communication is stuck")
        else:
            self.last_resend_n, self.same_resend = n, 1


class MarlinProtocol:
    """The protocol: what to send next (job lines, prods, syncs, copies) and what each reply means,
    over a :class:`Window` of the lines in flight and a :class:`ResendTracker`."""

    name = "marlin"

    def __init__(self, s: Session):
        self.s = s
        self.cfg = s.cfg
        self.ran_ahead: set[int] = set()    # job lines reported executed past the executed prefix
        self._reset_state()

    def _reset_state(self) -> None:
        self.win = Window(self.s)
        self.rs = ResendTracker(self.cfg)
        self.since_sync = 0
        self.end_phase = False
        self.confirmed = False
        # the end-of-job M105 got a plain "ok"; its " T:" report follows on its own line
        self.sentinel_ok = False
        now = self.s.clock()
        self.last_progress = now
        self.last_prod = now
        self.prods_unanswered = 0
        self.advanced = self.cfg.advanced_ok
        self.started = False

    # ---- lifecycle ----------------------------------------------------------------------------
    def is_banner(self, line: str) -> bool:
        return line.strip() == "start"

    def start(self, index: int, read) -> None:
        """Wait for the controller to settle, then ``M110`` so the next line is N1."""
        self._reset_state()
        self.s.next_index = index
        settle(self.s, read, self.is_banner)
        data = frame_marlin(0, "M110 N0")
        t_end = self.s.clock() + 5 * self.cfg.handshake_s
        while True:
            self.s.send(data)
            t_retry = self.s.clock() + self.cfg.handshake_s
            while self.s.clock() < t_retry:
                for line in read():
                    low = line.strip()
                    if low.startswith("ok"):
                        if self.advanced is None:
                            self.advanced = bool(_ADV.search(low)) and bool(_OK_N.search(low))
                        self.started = True
                        self.last_progress = self.last_prod = self.s.clock()
                        self.s.log(f"connected: Marlin protocol, {'ADVANCED_OK' if self.advanced else 'plain ok'}")
                        return
            if self.s.clock() > t_end:
                raise StreamAbort("the controller does not answer M110 (wrong port, baud rate or protocol?)")

    def on_reset(self) -> None:
        self.win.out.clear()
        self.rs.clear()

    def _executed(self, index: int) -> None:
        """One job line reported executed. The executed index is the prefix every line of which
        ran: a command that is not a move runs when it leaves the queue, ahead of the moves still
        in the planner (M106, M3, M5...), and a reset then loses those moves. Taking its report
        as "everything up to here ran" made the resume point skip them (9-23 moves lost per reset
        with an M106 every 50 lines)."""
        s = self.s
        s.executed_known = True
        if index <= s.executed_index:
            return
        self.ran_ahead.add(index)
        nxt = s.executed_index + 1
        while nxt in self.ran_ahead:
            self.ran_ahead.discard(nxt)
            nxt += 1
        s.executed(nxt - 1)

    def on_reconnect(self) -> None:
        """Terminate any half-sent line, then prod: the line-number check finds what was lost."""
        self.s.send(b"\n")
        self.last_progress = self.s.clock()
        self._prod(self.s.clock(), count=False)

    def quick_stop(self) -> None:
        self.s.send(b"M410\n")     # emergency parser: acts on receipt, empties the planner

    def done(self) -> bool:
        return self.confirmed and not self.rs.resend_queue

    def resume_point(self) -> tuple[int, bool]:
        return self.s.executed_index + 1, self.s.executed_known

    # ---- sending ------------------------------------------------------------------------------
    def _prod_bytes(self, numbered: bool | None = None) -> int:
        if numbered is None:
            numbered = self.cfg.checksum_every_line or self.cfg.numbered_prods
        if numbered:
            return len(str(self.win.next_n)) + 11      # "N<n> M105*<cs>\n"
        return len(PROD) + 1

    def _can_send(self, nbytes: int, reserve: int | None = None) -> bool:
        if len(self.win.out) < self.cfg.command_queue:
            return True
        if reserve is None:
            # room for one prod (numbered, as at the end of the job) and a newline after a reconnect
            reserve = self._prod_bytes(numbered=True) + 1
        return self.win.fits(nbytes, reserve)

    def _send_numbered(self, command: str, index: int | None, *, sentinel: bool = False) -> None:
        n = self.win.next_n
        data = frame_marlin(n, command)
        entry = _Entry(n, index, len(data), command == PROD, sentinel)
        self.win.remember(entry, data)
        self.win.next_n += 1
        self.win.push(entry)
        self.s.send(data)

    def read_wait(self, now: float) -> float | None:
        return None                    # the link's own poll interval

    def pump(self) -> None:
        s = self.s
        self.win.expire_doomed(s.clock())
        while True:
            if self.rs.resend_queue:
                n = self.rs.resend_queue[0]
                data = self.win.history_data[n]
                if not self._can_send(len(data)):
                    return
                self.rs.resend_queue.popleft()
                self.win.push(replace(self.win.history[n], resent=True))
                self.rs.note_copy(self.win.seq, n)
                s.stats.resent_lines += 1
                s.send(data)
                continue
            if self.win.copies_unsynced() and self._can_send(self._prod_bytes(numbered=True)):
                # Its "ok T:" proves every line sent before it was answered: the copies the
                # controller rejected, or dropped as repeats without any ok, leave the window
                s.stats.syncs += 1
                self._send_prod(numbered=True)
            end = len(s.job) if not s.stopping else s.next_index
            if s.next_index < end:
                cmd = s.job[s.next_index]
                if not self._can_send(len(cmd) + 12 + len(str(self.win.next_n))):
                    return
                s.next_index += 1          # before writing: a write that fails may still have reached it
                self._send_numbered(cmd, s.next_index - 1)
                self.since_sync += 1
                if self.cfg.sync_every_lines and not self.advanced and self.since_sync >= self.cfg.sync_every_lines \
                        and self._can_send(self._prod_bytes(numbered=True)):
                    self.since_sync = 0
                    s.stats.syncs += 1
                    # numbered: an un-numbered line damaged on the wire runs unchecked ("M105" -> "M1")
                    self._send_prod(numbered=True)
                continue
            if not self.end_phase and self._can_send(self._prod_bytes(numbered=True)):
                self.end_phase = True
                self._send_numbered(PROD, None, sentinel=True)
            return

    def _send_prod(self, numbered: bool = False, quiet: bool = False) -> bool:
        if quiet:
            # An earlier prod still unanswered after a second, longer quiet period was processed
            # (its ok lost) or lost on the way: forget it, or the window shrinks for good. Not while
            # a long-running command is in flight: the controller may simply not be reading.
            if not any(e.index is not None and LONG_RUNNING.match(self.s.job[e.index]) for e in self.win.out):
                self.win.out = deque(e for e in self.win.out if not e.quiet)
        numbered = numbered or self.cfg.checksum_every_line or self.cfg.numbered_prods
        if quiet and not self._can_send(self._prod_bytes(numbered), reserve=0):
            return False
        if numbered:
            self._send_numbered(PROD, None, sentinel=self.end_phase)
            self.win.out[-1].quiet = quiet
        else:
            self.win.push(_Entry(None, None, len(PROD) + 1, True, quiet=quiet))
            self.s.send(f"{PROD}\n".encode())
        return True

    def _prod(self, now: float, count: bool = True) -> None:
        self.prods_unanswered += 1
        if self.prods_unanswered > self.cfg.max_prods:
            raise StreamAbort(f"the controller has not answered for {now - self.last_progress:.0f} s "
                              f"({self.cfg.max_prods} prods); last line acknowledged: {self.s.acked_index + 1}")
        if count:
            self.s.stats.timeouts += 1
        self.last_prod = now
        self._send_prod(numbered=self.end_phase, quiet=True)

    def tick(self, now: float) -> None:
        if self.rs.err_expect is not None and now - self.rs.err_expect_t > 0.2:
            self._resend(self.rs.err_expect, now)
        waiting = bool(self.win.out) or (self.end_phase and not self.confirmed)
        # back off: quiet_s, 2x, 4x, then every 4x while nothing answers
        interval = self.cfg.quiet_s * min(4, 2 ** max(0, self.prods_unanswered - 1))
        if waiting and now - self.last_progress > self.cfg.quiet_s and now - self.last_prod > interval:
            self._prod(now)

    # ---- receiving ----------------------------------------------------------------------------
    def on_line(self, line: str, now: float) -> None:
        low = line.strip()
        if not low:
            return
        head = low[:2].lower()
        if head == "ok":
            if self.rs.err_expect is not None:
                self._resend(self.rs.err_expect, now)
            self._on_ok(low, now)
            return
        m = _RESEND.match(low)
        if m:
            self.rs.err_expect = None
            self._resend(int(m.group(1)), now)
            return
        lower = low.lower()
        if lower.startswith(("error", "!!")):
            self._on_error(low, now)
            return
        if self.rs.err_expect is not None:
            self._resend(self.rs.err_expect, now)
        if "busy:" in lower:
            self.s.stats.busy += 1
            self.last_progress = now
            return
        m = _EXECUTED.match(low)
        if m:
            entry = self.win.history.get(int(m.group(1)))
            if entry is not None and entry.index is not None:
                self._executed(entry.index)
            return
        if lower == "wait" and self.win.out:
            self.last_progress = min(self.last_progress, now - self.cfg.quiet_s - 1)
            return
        if self.sentinel_ok and "t:" in lower:
            # the end-of-job M105's own report after its plain "ok": the same proof as "ok T:"
            self.win.ack_all()
            self.sentinel_ok = False
            self.confirmed = True
            return
        if lower.startswith("//action:"):
            self.s.log(f"controller: {low}")
        self.s.stats.ignored_lines += 1

    def _progress(self, now: float) -> None:
        self.last_progress = now
        self.prods_unanswered = 0

    def _on_ok(self, low: str, now: float) -> None:
        self._progress(now)
        has_t = "T:" in low
        m = _OK_N.search(low) if self.advanced and not has_t else None
        if self.rs.after_resend:
            self.rs.after_resend = False
            # the ok after a resend request acknowledges the rejected line, not a processed one;
            # "ok T:" answers an M105 and "ok N<n>" names its line (firmware that sends no ok after
            # a resend request, 2.0.x, lets the next real ok come first)
            if not has_t and not m:
                return
        if m:
            n = int(m.group(1))
            # "ok N<n>": line n was accepted and processed, so was every line before it, even one
            # we took as rejected (a controller may ask for a line still on its way, then take it)
            target = next((e for e in self.win.out if e.n == n), None)
            if self.win.pop_through(lambda e: e.n == n):
                self.rs.max_acked_n = max(self.rs.max_acked_n, n)
                first = self.win.history.get(n)
                if first is not None:
                    self.s.acked(first.index)
                while self.rs.resend_queue and self.rs.resend_queue[0] <= n:
                    self.rs.resend_queue.popleft()
            if self.end_phase and target is not None and target.sentinel:
                self.sentinel_ok = True   # "ok N.." before the M105's own " T:" report
            return
        if has_t:
            first = next((e for e in self.win.out if e.m105), None)
            self.win.pop_through(lambda e: e.m105)
            if first is not None:
                self.rs.copies_read_before(first.seq)
            if self.end_phase and first is not None and first.sentinel:
                # only a numbered M105 can have answered: it was accepted, so was every line before
                self.win.ack_all()
                self.confirmed = True
            return
        if self.advanced:
            first = next((e for e in self.win.out if e.n is None), None)
            self.win.pop_through(lambda e: e.n is None)
        elif self.win.out:
            first = self.win.out.popleft()
            self.win.acked(first, sample=True)
        else:
            first = None
        if self.end_phase and first is not None and first.sentinel:
            self.sentinel_ok = True   # "ok" before the command's own output: wait for its " T:"

    def _on_error(self, low: str, now: float) -> None:
        self.s.stats.errors += 1
        self._progress(now)
        if _FATAL.search(low):
            raise StreamAbort(f"controller error: {low}")
        self.rs.note_error(low, now)

    def _resend(self, n: int, now: float) -> None:
        s = self.s
        self.rs.err_expect = None
        self.rs.after_resend = True
        self.sentinel_ok = False
        self._progress(now)
        s.stats.resend_requests += 1
        got, number_error = self.rs.take_error()
        self.win.prune_read(n - 1)
        n_on_its_way = n == self.win.next_n or any(e.n == n and not e.doomed for e in self.win.out)
        if got is not None and got < n and got in self.rs.copied and n_on_its_way:
            # The controller rejected a copy of line `got`, which it already has, and line n is on
            # its way (or not sent yet): an echo of a copy sent after a request for a line still in
            # flight. Resending would only make more copies to reject, request after request.
            s.stats.stale_resends += 1
            copy = next((i for i, e in enumerate(self.win.out) if e.n == got and e.resent), None)
            if copy is not None:
                del self.win.out[copy]     # that copy was read and rejected
            self.rs.drop_copy(lambda k: k == got)
            return
        if self.rs.stale_n == n and self.rs.stale_budget > 0:
            # caused by a line sent before we handled the first request for n
            self.rs.stale_budget -= 1
            s.stats.stale_resends += 1
            for i, e in enumerate(self.win.out):
                if e.doomed:
                    del self.win.out[i]        # the stale request was that line being read and rejected
                    break
            return
        if got is None and number_error and n_on_its_way:
            # Marlin's text names no rejected line, but a line-number error while copies of lines
            # before n are unanswered is the oldest of them being read and rejected (the controller
            # has those lines already). Each such error consumes one copy, so a line n really lost
            # is still asked for once the copies are used up (a sync's "ok T:" clears them too).
            c = self.rs.drop_copy(lambda k: k < n)
            if c is not None:
                s.stats.stale_resends += 1
                i = next((i for i, e in enumerate(self.win.out) if e.seq == c[0]), None)
                if i is not None:
                    del self.win.out[i]    # that copy was read and rejected
                return
        if n > self.win.next_n or (n < self.win.next_n and n not in self.win.history):
            lo = self.win.hist_order[0] if self.win.hist_order else self.win.next_n
            raise StreamAbort(f"the controller asks to resend line N{n}, outside the history "
                              f"(N{lo}..N{self.win.next_n - 1}); stopping instead of guessing")
        if self.advanced and n <= self.rs.max_acked_n:
            raise StreamAbort(f"the controller asks to resend line N{n}, which it already acknowledged "
                              f"(its line counter went back: reset or noise); stopping")
        self.rs.count_request(n)
        # rejected lines keep their place (and their ring space) until an ok, a stale request or a
        # later line's ok shows the controller has read them
        # Every line in flight that is not n will be rejected with one more request for n: the
        # lines after n, and copies sent again of lines before it (a controller may ask for a
        # line still on its way, then accept it and reject the copies: OctoPrint's virtual printer)
        in_flight = sum(1 for e in self.win.out if e.n is not None and not e.doomed and e.n != n
                        and (e.n > n or e.resent))
        # A doomed M105 stays an M105: its "ok T:", if it was accepted after all, proves what was
        # sent before it; attributing that answer to a later copy would free ring space too early
        self.win.out = deque(replace(e, doomed=True, index=None, sentinel=False, quiet=False,
                                 doomed_t=-1.0 if e.n == n else now)
                         if e.n is not None and e.n >= n and not e.doomed else e for e in self.win.out)
        self.rs.resend_queue = deque(range(n, self.win.next_n))
        # copies of n and later are rejected by this request: their echoes count on stale_budget
        self.rs.copies = deque(c for c in self.rs.copies if c[1] < n)
        self.rs.stale_n = n
        self.rs.stale_budget = max(0, self.win.next_n - n - 1, in_flight)


def settle(s: Session, read, is_banner) -> list[str]:
    """Read until the controller has been silent for ``settle_s`` (a boot banner ends); the lines seen."""
    t0 = s.clock()
    last = t0
    seen: list[str] = []
    while True:
        now = s.clock()
        if now - last >= s.cfg.settle_s or now - t0 >= s.cfg.boot_wait_s:
            return seen
        lines = read()
        if lines:
            seen += lines
            last = s.clock()
