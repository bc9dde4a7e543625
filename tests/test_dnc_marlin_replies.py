"""The Marlin protocol's reply handling, line by line, against a recording link (no controller)."""

import pytest

from hybridfab.dnc.marlin import MarlinProtocol
from hybridfab.dnc.session import Session, StreamAbort, StreamConfig

pytestmark = pytest.mark.timeout(10)


class RecordingLink:
    def __init__(self):
        self.sent = []

    def write(self, data):
        self.sent.append(data.decode())


def make(advanced=False, n=40, **cfg):
    s = Session([f"G1 X{i}" for i in range(n)], StreamConfig(advanced_ok=advanced, sync_every_lines=0, **cfg),
                RecordingLink())
    t = [0.0]
    s.clock = lambda: t[0]
    p = MarlinProtocol(s)
    p.started = True
    return s, p, t


def numbers(sent):
    return [int(x.split()[0][1:]) for x in sent if x.startswith("N")]


def test_window_is_queue_plus_ring():
    s, p, _ = make()
    p.pump()
    sent = s.link.sent
    # 4 lines may sit in the command queue; the rest must fit 128 bytes less the prod reserve (6)
    beyond = sum(len(x) for x in sent[4:])
    assert len(sent) >= 6 and beyond <= 122 and beyond + len(sent[len(sent) - 1]) > 122 - len(sent[-1])


@pytest.mark.parametrize("request_line", ["Resend: 3", "Resend:3", "rs N3", "rs 3"])
def test_resend_variants_resend_from_history(request_line):
    s, p, t = make()
    p.pump()
    first = len(s.link.sent)
    p.on_line("ok", t[0])
    p.on_line("ok", t[0])
    p.on_line("Error:checksum mismatch, Last Line: 2", t[0])
    p.on_line(request_line, t[0])
    p.on_line("ok", t[0])                 # 2.1/1.1: the ok of the rejected line, not of a processed one
    t[0] += 0.5                           # lines rejected on the wire have arrived by now
    p.pump()
    resent = numbers(s.link.sent[first:])
    assert resent[:3] == [3, 4, 5]
    assert s.stats.resend_requests == 1


def test_error_without_resend_or_ok_is_recovered_from_last_line():
    s, p, t = make()
    p.pump()
    first = len(s.link.sent)
    p.on_line("Error:Line Number is not Last Line Number+1, Last Line: 4", t[0])
    t[0] += 0.3
    p.tick(t[0])
    t[0] += 0.5
    p.pump()
    assert numbers(s.link.sent[first:])[0] == 5


def test_expected_line_variant():
    s, p, t = make()
    p.pump()
    first = len(s.link.sent)
    p.on_line("Error: expected line 2 got 4", t[0])
    p.on_line("ok", t[0])
    t[0] += 0.5
    p.pump()
    assert numbers(s.link.sent[first:])[0] == 2


def test_stale_resends_are_ignored_and_repeats_abort():
    s, p, t = make()
    p.pump()
    in_flight = len(s.link.sent)
    p.on_line("Resend: 2", t[0])
    for _ in range(in_flight - 2):      # echoes caused by the lines already on the wire
        p.on_line("Resend: 2", t[0])
    assert s.stats.stale_resends == in_flight - 2
    # every genuine request may be echoed once per line then in flight; ten genuine ones in a row abort
    with pytest.raises(StreamAbort, match="keeps requesting line N2 \\(10 times"):
        for _ in range(200):
            t[0] += 0.5
            p.pump()
            p.on_line("Resend: 2", t[0])


def test_resend_outside_history_and_already_acknowledged_abort():
    s, p, t = make(history_lines=3)
    p.pump()
    with pytest.raises(StreamAbort, match="outside the history"):
        p.on_line("Resend: 1", t[0])
    s, p, t = make(advanced=True)
    p.pump()
    p.on_line("ok N3 P14 B1", t[0])
    with pytest.raises(StreamAbort, match="already acknowledged"):
        p.on_line("Resend: 2", t[0])


def test_lost_ok_is_prodded_never_rewound_and_busy_holds_the_timeout():
    s, p, t = make(quiet_s=1.0)
    p.pump()
    before = list(s.link.sent)
    t[0] = 0.9
    p.on_line("echo:busy: processing", t[0])
    t[0] = 1.5
    p.tick(t[0])
    assert s.link.sent == before                       # busy keeps the controller alive
    t[0] = 3.0
    p.tick(t[0])
    prod, = s.link.sent[len(before):]                  # a prod, not a line sent again
    assert prod.startswith(f"N{p.win.next_n - 1} M105*")  # numbered: damage cannot make it another command
    assert s.stats.timeouts == 1
    p.on_line("ok T:21.0 /0.0 B:20.0 /0.0", t[0])      # its answer clears the window
    assert not p.win.out


def test_plain_m105_prods_on_request():
    s, p, t = make(quiet_s=1.0, numbered_prods=False)
    p.pump()
    before = list(s.link.sent)
    t[0] = 3.0
    p.tick(t[0])
    assert s.link.sent[len(before):] == ["M105\n"]
    p.on_line("ok T:21.0 /0.0 B:20.0 /0.0", t[0])
    assert not p.win.out


def test_advanced_ok_resynchronises_from_n():
    s, p, t = make(advanced=True)
    p.pump()
    n_sent = len(p.win.out)
    p.on_line("ok N5 P10 B0", t[0])                   # oks for 1..4 were lost: no matter
    assert len(p.win.out) == n_sent - 5 and s.acked_index == 4


def test_unsolicited_lines_are_ignored():
    s, p, t = make()
    p.pump()
    n = len(p.win.out)
    for line in ["echo:Unknown command", " T:20.0 /0.0", "wait", "//action:pause", "\ufffd\ufffdgarbage", "start?"]:
        p.on_line(line, t[0])
    assert len(p.win.out) == n and s.stats.resend_requests == 0


def test_end_of_job_is_confirmed_by_a_numbered_m105():
    s, p, t = make(n=3)
    p.pump()
    assert s.link.sent[-1].startswith("N4 M105*")
    for _ in range(3):
        p.on_line("ok", t[0])
    assert not p.done()
    p.on_line("ok T:21.0 /0.0", t[0])
    assert p.done()


REJECT_COPY = {
    "expected_got": lambda expect, c: f"Error: expected line {expect} got {c}",
    "marlin": lambda expect, c: f"Error:Line Number is not Last Line Number+1, Last Line: {expect - 1}",
}


@pytest.mark.parametrize("style", sorted(REJECT_COPY))
def test_a_request_for_a_line_still_in_flight_is_sent_once_and_its_echoes_are_stale(style):
    """OctoPrint's virtual printer (resend_ratio) asks for line 3 while 3.. are on their way, then
    accepts them and rejects every copy ("expected line E got A", or Marlin's text that names no
    line): one round of copies, no abort, no further rounds, and the window is clean once the M105
    after the copies answers."""
    s, p, t = make()
    p.pump()
    k = p.win.next_n - 1                                   # N1..Nk in flight
    p.on_line("ok", t[0])
    p.on_line("ok", t[0])
    p.on_line("Error: Checksum mismatch", t[0])
    p.on_line("Resend:3", t[0])
    p.on_line("ok", t[0])
    t[0] += 0.5                                        # (a real rejection's lines have arrived by now)
    first = len(s.link.sent)
    p.pump()
    copies = s.link.sent[first:]
    assert numbers(copies)[:k - 2] == list(range(3, k + 1))
    sync = next(x for x in copies if " M105*" in x)    # a numbered M105 right after the copies
    assert numbers([sync]) == [k + 1] and copies.index(sync) == k - 2
    for _ in range(3, k + 1):                          # the originals arrive and are accepted
        p.on_line("ok", t[0])
    for c in range(3, k + 1):                          # each copy rejected as a duplicate
        p.on_line(REJECT_COPY[style](k + 1, c), t[0])
        p.on_line(f"Resend:{k + 1}", t[0])
        p.on_line("ok", t[0])
    p.on_line("ok T:21.3 /0.0 B:21.3 /0.0 @:64", t[0])  # the sync
    assert s.stats.resent_lines == k - 2               # one round only
    assert s.stats.stale_resends == k - 2
    assert [e.n for e in p.win.out if e.n is not None and e.n <= k + 1] == []   # nothing left of them
    assert s.acked_index >= k - 1                       # lines 1..k are done


def test_with_marlin_text_a_line_really_lost_behind_the_copies_is_still_resent():
    """Marlin's line-number error names no line, so one arriving while copies are in flight is taken
    as a copy's rejection; each such error consumes one copy. A line lost behind the copies (its
    number damaged) is asked for again once they are gone, and a checksum error never counts as a
    copy's rejection."""
    s, p, t = make(n=400)
    p.pump()
    k = p.win.next_n - 1
    p.on_line("ok", t[0])
    p.on_line("ok", t[0])
    p.on_line("Error:checksum mismatch, Last Line: 2", t[0])
    p.on_line("Resend: 3", t[0])
    p.on_line("ok", t[0])
    t[0] += 0.5
    first = len(s.link.sent)
    p.pump()
    copies = [c for c in numbers(s.link.sent[first:]) if c <= k]
    assert copies == list(range(3, k + 1))
    for _ in range(3, k + 1):                           # the originals are accepted
        p.on_line("ok", t[0])
    text = "Error:Line Number is not Last Line Number+1, Last Line: {}"
    for _ in copies:                                   # each copy rejected: stale
        p.on_line(text.format(k), t[0])
        p.on_line(f"Resend: {k + 1}", t[0])
        p.on_line("ok", t[0])
    assert s.stats.resent_lines == len(copies)
    # the next line, k+1, arrives with its number damaged: rejected with the same text; the copies
    # are gone, so this one is real and k+1 onwards is sent again
    before = len(s.link.sent)
    p.on_line(text.format(k), t[0])
    p.on_line(f"Resend: {k + 1}", t[0])
    p.on_line("ok", t[0])
    p.pump()
    assert numbers(s.link.sent[before:])[0] == k + 1
    assert s.stats.resent_lines > len(copies)
    # a checksum error for a line whose copies are in flight is never taken for a copy's rejection
    resent = s.stats.resent_lines
    m = p.win.next_n - 1
    p.on_line(f"Error:checksum mismatch, Last Line: {m - 1}", t[0])
    p.on_line(f"Resend: {m}", t[0])
    p.pump()
    assert s.stats.resent_lines > resent


def test_resend_tracker_reads_both_error_styles_and_forgets_after_taking():
    from hybridfab.dnc.marlin import ResendTracker

    rs = ResendTracker(StreamConfig())
    rs.note_error("Error:expected line 5 got 3", 1.0)
    assert (rs.err_expect, rs.err_expect_t) == (5, 1.0) and rs.take_error() == (3, True)
    assert rs.take_error() == (None, False)
    rs.note_error("Error:checksum mismatch, Last Line: 7", 2.0)
    assert rs.err_expect == 8 and rs.take_error() == (None, False)
    rs.note_error("Error:Line Number is not Last Line Number+1, Last Line: 9", 3.0)
    assert rs.err_expect == 10 and rs.take_error() == (None, True)


def test_resend_tracker_aborts_on_the_same_request_again_and_again():
    from hybridfab.dnc.marlin import ResendTracker

    rs = ResendTracker(StreamConfig(max_same_resend=3))
    rs.count_request(4)
    rs.count_request(5)                  # another line: the count starts again
    rs.count_request(5)
    with pytest.raises(StreamAbort, match="keeps requesting line N5"):
        rs.count_request(5)


def test_resend_tracker_copies_are_bounded_and_dropped_by_line():
    from hybridfab.dnc.marlin import ResendTracker

    rs = ResendTracker(StreamConfig(history_lines=3))
    for seq, n in enumerate((7, 8, 9, 10), start=1):
        rs.note_copy(seq, n)
    assert list(rs.copies) == [(2, 8), (3, 9), (4, 10)] and rs.copied == {7, 8, 9, 10}
    assert rs.drop_copy(lambda k: k > 8) == (3, 9) and rs.drop_copy(lambda k: k > 10) is None
    rs.copies_read_before(4)
    assert list(rs.copies) == [(4, 10)]


def test_window_counts_only_lines_beyond_the_queue_against_the_ring():
    from hybridfab.dnc.marlin import _Entry

    s, p, _ = make(n=0, command_queue=2, rx_buffer_bytes=30)
    w = p.win
    for k in range(4):
        w.push(_Entry(k + 1, k, 10))
    # 2 lines in the queue, 2 x 10 bytes in the ring: 8 more fit with 2 kept free, 9 do not
    assert w.fits(8, reserve=2) and not w.fits(9, reserve=2)
    w.pop_through(lambda e: e.n == 1)
    assert len(w.out) == 3 and s.acked_index == 0 and w.fits(18, reserve=2) and not w.fits(19, reserve=2)
