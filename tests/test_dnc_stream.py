"""Streaming a >= 10,000-line job against the simulated controller, over a real pty and socket://,
under every fault the simulator injects: the executed sequence must equal the job exactly, every job line must
have arrived numbered and checksummed, the receive ring must never overflow, and no run may hang."""

import time
from dataclasses import replace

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

N = 10_000
FAST = StreamConfig(settle_s=0.05, quiet_s=0.3, handshake_s=0.3, reconnect_max_s=15, drain_wait_s=5)
# (transport, ADVANCED_OK): every fault runs on both transports, each with one ok style
LINKS = [("pty", False), ("socket", True)]


def job(n=N, dwell_every=0):
    lines = []
    for i in range(n):
        if dwell_every and i % dwell_every == dwell_every - 1:
            lines.append("G4 P600")
        else:
            lines.append(f"G1 X{i % 1000 * 0.1:.1f} Y{i // 1000} F6000")
    return lines


def run(transport, advanced, faults=None, *, lines=None, sim_cfg=None, cfg=FAST, tmp_path=None, confirm=None):
    lines = lines or job()
    sim = ControllerSim(sim_cfg or SimConfig(advanced_ok=advanced, move_s=0.00005), faults or Faults())
    listen = "pty" if transport == "pty" else "socket://127.0.0.1:0"
    link = tmp_path / "ttySIM" if (tmp_path is not None and transport == "pty") else None
    with SimServer(sim, listen, link=link) as server:
        t0 = time.monotonic()
        result = stream_job(lines, server.url, cfg, confirm=confirm)
        wall = time.monotonic() - t0
        time.sleep(0.05)
    return result, sim, executed_job_lines(sim), wall


def assert_exact(result, sim, ex, lines=None):
    assert result.status == "completed", result.message
    lines = lines or job()
    assert len(ex.lines) == len(lines)
    assert ex.lines == lines, "executed sequence differs from the job"
    assert ex.unchecked == 0 and sim.stats.unchecked_executed == 0
    assert sim.stats.rx_dropped_bytes == 0
    assert sim.stats.rx_full == 0, sim.stats


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
@pytest.mark.parametrize("kind", ["flip", "truncate", "drop"])
def test_one_percent_corruption(transport, advanced, kind):
    r, sim, ex, _ = run(transport, advanced, Faults(seed=11, corrupt_rate=0.01, corrupt_kinds=(kind,)))
    assert_exact(r, sim, ex)
    assert sim.stats.corrupted > 50 and sim.stats.errors > 0
    # each corrupted line costs a resend request (a few more are stale echoes of the same request)
    assert r.stats.resend_requests - r.stats.stale_resends >= sim.stats.corrupted * 0.5


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS + [("pty", True), ("socket", False)])
def test_one_percent_oks_dropped(transport, advanced):
    r, sim, ex, wall = run(transport, advanced, Faults(seed=5, drop_ok_rate=0.01))
    assert_exact(r, sim, ex)
    assert sim.stats.oks_dropped > 50
    assert r.stats.resend_requests == 0          # recovered without any rewind or resend


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced,window_s", [("pty", False, 5.0), ("socket", True, 1.5)])
def test_all_oks_dropped_for_a_while(transport, advanced, window_s):
    cfg = replace(FAST, quiet_s=0.5, max_prods=40)
    r, sim, ex, wall = run(transport, advanced, Faults(seed=2, drop_all_oks_after=3000, drop_all_oks_s=window_s),
                           cfg=cfg)
    assert_exact(r, sim, ex)
    assert r.stats.timeouts >= 2 and r.stats.resend_requests == 0
    assert wall < window_s + 15


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
@pytest.mark.parametrize("version", ["2.0", "2.1", "1.1"])
def test_resends_with_and_without_ok(transport, advanced, version):
    sim_cfg = SimConfig(version=version, advanced_ok=advanced, move_s=0.00005)
    r, sim, ex, _ = run(transport, advanced, Faults(seed=7, corrupt_rate=0.01, drop_ok_rate=0.005), sim_cfg=sim_cfg)
    assert_exact(r, sim, ex)
    assert r.stats.resend_requests > 50


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
@pytest.mark.parametrize("version,style", [("2.0", "marlin"), ("2.1", "marlin"), ("1.1", "marlin"),
                                           ("2.1", "expected_got"), ("2.0", "expected_got")])
def test_resend_requested_for_a_line_still_in_flight(transport, advanced, version, style):
    """A controller that asks for the line after the one it just accepted, before that line
    arrived (OctoPrint's virtual printer, resend_ratio): the lines in flight are accepted, every
    copy sent again is rejected with one more request for the same line. Those requests are
    echoes, not a stuck line: no abort, and the window must not leak."""
    sim_cfg = SimConfig(version=version, advanced_ok=advanced, move_s=0.00005, error_style=style)
    faults = Faults(seed=9, resend_ahead_rate=0.01)
    r, sim, ex, wall = run(transport, advanced, faults, sim_cfg=sim_cfg)
    assert_exact(r, sim, ex)
    ahead = sim.stats.ahead_requests
    assert ahead > 50
    assert r.stats.timeouts <= 5, "the window leaked: the streamer stalled until a prod"
    # one copy of each line in flight per request (about 3 here, 0.5 with ADVANCED_OK); the copies'
    # rejections are echoes, so requests do not cascade into further rounds (that was 11-23)
    per_fault = r.stats.resent_lines / ahead
    assert per_fault < 7, per_fault


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_unsolicited_and_garbage_lines(transport, advanced):
    r, sim, ex, _ = run(transport, advanced, Faults(seed=3, garbage_rate=0.03))
    assert_exact(r, sim, ex)
    assert r.stats.ignored_lines > 100


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_slow_commands_with_busy_keepalive_cause_no_false_timeout(transport, advanced):
    lines = job(10_000, dwell_every=2500)            # four 0.6 s dwells, twice the prod timeout
    sim_cfg = SimConfig(advanced_ok=advanced, move_s=0.00005, keepalive_s=0.1)
    r, sim, ex, _ = run(transport, advanced, lines=lines, sim_cfg=sim_cfg)
    assert_exact(r, sim, ex, lines)
    assert r.stats.busy >= 8 and r.stats.timeouts == 0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS + [("pty", True), ("socket", False)])
def test_disconnect_and_reconnect_mid_job(transport, advanced, tmp_path):
    faults = Faults(seed=4, disconnect_after=4000, disconnect_s=0.7, corrupt_rate=0.005)
    r, sim, ex, _ = run(transport, advanced, faults, tmp_path=tmp_path)
    assert_exact(r, sim, ex)
    assert r.stats.reconnects == 1


@pytest.mark.timeout(60)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_reset_mid_job_resumes_from_last_executed_line(transport, advanced):
    asked = []

    def confirm(message, idx, exact):
        asked.append((message, idx, exact))
        return idx

    r, sim, ex, _ = run(transport, advanced, Faults(seed=1, reset_after_moves=5000, corrupt_rate=0.005),
                        confirm=confirm)
    assert_exact(r, sim, ex)
    assert sim.stats.resets == 1 and r.stats.resets == 1
    (message, idx, exact), = asked
    assert exact and "reset" in message
    # the reset came after 5000 executed moves: resume exactly there, not after the last acknowledged line
    assert idx == 5000 and r.acked_index + 1 >= idx


@pytest.mark.timeout(30)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_reset_without_executed_reports_is_uncertain_and_stops(transport, advanced):
    sim_cfg = SimConfig(advanced_ok=advanced, move_s=0.00005, report_executed=False)
    r, sim, ex, _ = run(transport, advanced, Faults(reset_after_moves=3000), sim_cfg=sim_cfg)
    assert r.status == "failed" and "uncertain" in r.message and not r.resume_exact
    assert ex.unchecked == 0


@pytest.mark.timeout(30)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_resend_outside_history_aborts_cleanly(transport, advanced):
    t0 = time.monotonic()
    r, sim, ex, _ = run(transport, advanced, Faults(bogus_resend_after=3000))
    assert r.status == "failed" and "N1" in r.message
    assert time.monotonic() - t0 < 10
    assert ex.lines == job()[:len(ex.lines)]          # what ran is a clean prefix of the job


@pytest.mark.timeout(30)
@pytest.mark.parametrize("transport,advanced", LINKS)
def test_same_line_requested_again_and_again_aborts(transport, advanced):
    r, sim, ex, _ = run(transport, advanced, Faults(always_corrupt_n=1234))
    assert r.status == "failed" and "keeps requesting line N1234" in r.message
    assert ex.lines == job()[:len(ex.lines)] and len(ex.lines) < 1234


@pytest.mark.timeout(60)
def test_planner_bound_window_never_overflows_and_keeps_up():
    """Real 1 ms moves: queue and ring stay full; the window must fit them exactly."""
    lines = job(3000)
    r, sim, ex, wall = run("pty", False, lines=lines, sim_cfg=SimConfig(move_s=0.001))
    assert_exact(r, sim, ex, lines)
    assert sim.stats.rx_max_bytes > 64            # the ring really was used
    # keeps up with the planner (loose on a shared CI machine; bench/bench_dnc.py measures it)
    assert r.stats.wall_s < 3.0 * 2 + 3.0


@pytest.mark.timeout(60)
def test_a_window_larger_than_the_ring_overflows_it():
    """Control for the test above: a host that believes in a 512-byte ring makes the controller drop bytes."""
    lines = job(3000)
    cfg = replace(FAST, rx_buffer_bytes=512)
    r, sim, ex, _ = run("pty", True, lines=lines, sim_cfg=SimConfig(move_s=0.001, advanced_ok=True), cfg=cfg)
    assert sim.stats.rx_dropped_bytes > 0


@pytest.mark.timeout(60)
@pytest.mark.parametrize("advanced", [False, True])
def test_ok_before_the_m105_report_completes(advanced):
    """Firmware that answers M105 with "ok" and then " T:..." on its own line (OctoPrint's
    virtual printer okBeforeCommandOutput): the end-of-job check must still confirm, not hang."""
    lines = job(2000)
    r, sim, ex, wall = run("socket", advanced, lines=lines,
                           sim_cfg=SimConfig(advanced_ok=advanced, move_s=0.00005, ok_before_output=True))
    assert_exact(r, sim, ex, lines)
    assert wall < 30


@pytest.mark.timeout(60)
@pytest.mark.parametrize("reset_after", [500, 777])
def test_a_reset_loses_no_move_when_commands_that_are_not_moves_ran_ahead(reset_after):
    """A command that is not a move (M106) runs when it leaves the queue, ahead of the moves still
    in the planner. A reset then loses those moves: the resume point is the executed prefix, not
    the highest line reported (that skipped 9-23 moves per reset). A command that ran ahead may
    run again; the reset message names it."""
    lines = ["M106 S128" if i % 50 == 49 else f"G1 X{i % 100} Y{i // 100} F6000" for i in range(1500)]
    r, sim, ex, _ = run("pty", False, Faults(reset_after_moves=reset_after), lines=lines,
                        sim_cfg=SimConfig(move_s=0.0005), confirm=lambda msg, idx, exact: idx if exact else None)
    assert r.status == "completed" and r.stats.resets == 1, r.message
    moves = [x for x in ex.lines if x.startswith("G1")]
    assert moves == [x for x in lines if x.startswith("G1")]          # every move once, in order
    twice = len(ex.lines) - len(lines)
    assert sorted(set(ex.lines)) == sorted(set(lines)) and twice >= 0
    reset_msg = next(e for e in r.events if e.startswith("controller reset"))
    assert (twice > 0) == ("ran ahead" in reset_msg)
