"""GRBL character counting, status, hold and reset; the thesis' buffered query scheme."""

import threading
import time

import pytest

from hybridfab.dnc import (
    ControllerSim,
    Faults,
    SimConfig,
    SimServer,
    StreamConfig,
    executed_job_lines,
    stream_job,
)
from hybridfab.dnc.sim_grbl import REALTIME
from hybridfab.errors import UserError

pytestmark = pytest.mark.timeout(60)
GRBL = StreamConfig(protocol="grbl", settle_s=0.05, quiet_s=0.3, handshake_s=0.3, drain_wait_s=5)
GRBL_SIM = SimConfig(protocol="grbl", command_queue=1, move_s=0.0002)


def job(n):
    return [f"G1 X{i % 500 * 0.2:.1f} Y{i // 500} F6000" for i in range(n)]


@pytest.mark.parametrize("listen", ["pty", "socket://127.0.0.1:0"])
def test_grbl_character_counting_never_overflows(listen):
    lines = job(5000)
    sim = ControllerSim(GRBL_SIM)
    with SimServer(sim, listen) as server:
        r = stream_job(lines, server.url, GRBL)
    ex = executed_job_lines(sim)
    assert r.status == "completed", r.message
    assert ex.lines == lines
    assert sim.stats.rx_dropped_bytes == 0 and 60 < sim.stats.rx_max_bytes <= 127
    assert r.executed_index == len(lines) - 1          # from Ln: in the status reports


def test_grbl_lost_oks_recovered_from_status_report():
    lines = job(3000)
    sim = ControllerSim(GRBL_SIM, Faults(seed=1, drop_ok_rate=0.01))
    with SimServer(sim, "pty") as server:
        r = stream_job(lines, server.url, GRBL)
    assert r.status == "completed", r.message
    assert executed_job_lines(sim).lines == lines
    assert sim.stats.oks_dropped > 10 and r.stats.timeouts > 0


def test_grbl_error_stops_with_the_line_and_a_feed_hold():
    lines = job(400)
    lines[250] = "G1 X1 Q5"                      # GRBL answers error:20 for an unsupported word
    sim = ControllerSim(GRBL_SIM)
    with SimServer(sim, "pty") as server:
        r = stream_job(lines, server.url, GRBL)
        time.sleep(0.05)
    assert r.status == "failed" and "line 251" in r.message and "error:" in r.message
    assert sim._hold                              # feed hold reached the controller


def test_grbl_stop_request_holds_feed_and_reports():
    lines = job(4000)
    stop = threading.Event()
    sim = ControllerSim(SimConfig(protocol="grbl", command_queue=1, move_s=0.001))
    with SimServer(sim, "pty") as server:
        threading.Timer(0.8, stop.set).start()
        r = stream_job(lines, server.url, GRBL, stop=stop)
        time.sleep(0.05)
    assert r.status == "stopped" and sim._hold
    assert 0 < len(executed_job_lines(sim).lines) < len(lines)


def test_grbl_reset_mid_job_stops_safely_in_alarm():
    sim = ControllerSim(GRBL_SIM, Faults(reset_after_moves=1000))
    with SimServer(sim, "pty") as server:
        r = stream_job(job(3000), server.url, GRBL, confirm=lambda msg, idx, exact: idx)
    assert r.status == "failed" and "alarm" in r.message.lower()
    assert r.stats.resets == 1 and not r.resume_exact


def test_grbl_realtime_bytes_are_not_buffered():
    sim = ControllerSim(GRBL_SIM)
    sim.receive(b"G1 X1 F100\n?", 0.0)
    out = sim.take_output().decode().splitlines()
    # the status report jumps ahead of the line's own ok: real-time bytes act on receipt
    assert out[0].startswith("<Idle|") and "Bf:16,128" in out[0] and out[1] == "ok"
    assert {0x3F, 0x21, 0x7E, 0x18} == REALTIME


@pytest.mark.parametrize("listen", ["pty", "socket://127.0.0.1:0"])
def test_buffered_query_scheme_keeps_the_queue_filled(listen):
    lines = job(3000)
    sim_cfg = SimConfig(protocol="buffered", move_s=0.0005, queue_query="Q?", queue_reply="queue={n}")
    cfg = StreamConfig(protocol="buffered", settle_s=0.05, quiet_s=0.3, queue_query="Q?",
                       queue_reply=r"queue=(\d+)", queue_low=8, queue_size=16)
    sim = ControllerSim(sim_cfg)
    with SimServer(sim, listen) as server:
        t0 = time.monotonic()
        r = stream_job(lines, server.url, cfg)
        wall = time.monotonic() - t0
    assert r.status == "completed", r.message
    assert executed_job_lines(sim).lines == lines and sim.stats.rx_dropped_bytes == 0
    # the queue never ran dry for long (loose: CI shares 2 cores; the real ratio is in bench/)
    assert wall < 3000 * 0.0005 * 4 + 4.0


class _Recorder:
    def __init__(self):
        self.sent = []

    def write(self, data):
        self.sent.append(data.decode())


def _buffered(n):
    from hybridfab.dnc.buffered import BufferedProtocol
    from hybridfab.dnc.session import Session
    cfg = StreamConfig(protocol="buffered", quiet_s=0.3, queue_query="Q?", queue_reply=r"queue=(\d+)",
                       queue_low=8, queue_size=16)
    s = Session(job(n), cfg, _Recorder())
    t = [0.0]
    s.clock = lambda: t[0]
    return s, BufferedProtocol(s), t


def _sent_lines(s):
    return sum(x.count("\n") for x in s.link.sent if x != "Q?\n")


def test_buffered_job_is_done_only_when_a_reply_after_the_last_line_says_empty():
    """The refill that sends the last lines follows a reply of 0 (the controller ran dry): the job
    is not done until a later reply says those lines have run (it used to end at once and wait
    30 s for executed reports that no query would bring)."""
    s, p, t = _buffered(20)
    p.pump()
    p.on_line("queue=0", t[0])                 # 16 lines
    assert _sent_lines(s) == 16 and not p.done()
    p.pump()
    p.on_line("queue=0", t[0])                 # ran dry: the last 4 lines
    assert _sent_lines(s) == 20 and s.next_index == 20
    assert not p.done()
    p.pump()
    p.on_line("queue=2", t[0])
    assert not p.done() and s.executed_index == 17
    p.pump()
    p.on_line("queue=0", t[0])
    assert p.done() and s.executed_index == 19


def test_buffered_late_reply_to_an_older_query_does_not_overfill():
    """A query times out and is asked again; both answers arrive. The first one is used and the
    refill sent; the second describes the memory before that refill and is discarded (using it
    would send up to queue_size more lines into a full memory, which drops them), and the next
    query waits quiet_s so that late answer cannot be taken for its own."""
    s, p, t = _buffered(400)
    p.pump()
    p.on_line("queue=0", t[0])
    assert _sent_lines(s) == 16
    t[0] += 0.01
    p.pump()                                    # query
    t[0] += 0.4
    p.tick(t[0])                                # timed out: asked again
    assert s.stats.timeouts == 1 and s.link.sent.count("Q?\n") == 3
    p.on_line("queue=4", t[0])                  # the (late) answer to the first: refill 12
    assert _sent_lines(s) == 28
    p.pump()
    assert s.link.sent.count("Q?\n") == 3      # no query until the other answer is in or overdue
    t[0] += 0.05
    p.on_line("queue=4", t[0])                  # the answer to the second: stale
    assert _sent_lines(s) == 28 and s.stats.stale_replies == 1
    t[0] += 0.3
    p.pump()
    assert s.link.sent.count("Q?\n") == 4
    p.on_line("queue=10", t[0])                 # the next query's answer is used again
    assert s.executed_index == 28 - 10 - 1


def test_buffered_refill_is_decided_on_the_count_expected_when_the_lines_would_land():
    """With 1 ms moves and a 4 ms round trip, a reply of 9 (above queue_low = 8) means about 3 by
    the time a refill decided at the next answer would land: refill now. A full memory is asked
    again only when its expected count nears queue_low, not every poll_s."""
    s, p, t = _buffered(400)
    ran = 0
    for _ in range(6):                        # learn the rate (1000 lines/s) and round trip (4 ms)
        p.pump()
        t[0] += 0.004
        ran = min(s.next_index, ran + 4)
        p.on_line(f"queue={s.next_index - ran}", t[0])
        t[0] += 0.001
        ran = min(s.next_index, ran + 1)
    assert p.rate == pytest.approx(1000, rel=0.3) and p.rtt == pytest.approx(0.004, rel=0.01)
    p.pump()
    t[0] += 0.004
    sent = s.next_index
    p.on_line("queue=9", t[0])
    assert s.next_index == sent + 16 - 9       # refilled although 9 >= queue_low
    p.pump()
    t[0] += 0.004
    p.on_line("queue=16", t[0])
    assert s.next_index == sent + 7            # full: no refill, and the next query is paced
    pause = p.next_query - t[0]
    assert pause == pytest.approx((16 - p.rate * 1.5 * p.rtt - 8) / p.rate, rel=1e-6) and pause > 0.001


@pytest.mark.parametrize("lose", [(), (3,), (3, 4), (5, 9, 10, 11)])
def test_buffered_lost_queries_cost_one_timeout_each_and_never_overfill(lose):
    """A controller that answers every query it receives, with queries lost on the way: each loss
    costs one timeout, the memory never holds more than queue_size, and the job ends."""
    s, p, t = _buffered(400)
    held, queries, run = 0, 0, 0
    for _ in range(2000):
        t[0] += 0.01
        p.pump()
        p.tick(t[0])
        run += min(held, 2)                     # two moves run per step
        held -= min(held, 2)
        held = s.next_index - run
        assert held <= 16, "overfilled"
        n = s.link.sent.count("Q?\n")
        while queries < n:
            queries += 1
            if queries not in lose:
                p.on_line(f"queue={held}", t[0])
        if p.done():
            break
    assert p.done() and run == 400 and s.executed_index == 399
    assert s.stats.timeouts == len(lose) and s.stats.stale_replies == 0


def test_buffered_bad_reply_pattern_is_refused():
    cfg = StreamConfig(protocol="buffered", queue_reply="queue:\\d+")
    with pytest.raises(UserError, match="exactly one group"):
        stream_job(job(10), "loop://", cfg)
