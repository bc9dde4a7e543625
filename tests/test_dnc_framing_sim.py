"""DNC framing over loop:// and the simulated controller's Marlin rules, without a streamer."""

import pytest
import serial

from hybridfab.dnc import ControllerSim, Faults, SimConfig, checksum, frame_marlin, job_lines
from hybridfab.dnc.link import Link
from hybridfab.errors import UserError

pytestmark = pytest.mark.timeout(30)


def test_checksum_is_xor_of_bytes_before_star():
    # N1 G28 -> 0x4E ^ 0x31 ^ 0x20 ^ 0x47 ^ 0x32 ^ 0x38 = 18 (the value printcore/Marlin agree on)
    assert checksum("N1 G28") == 18
    assert frame_marlin(1, "G28") == b"N1 G28*18\n"


def test_loop_url_round_trips_framed_lines():
    ser = serial.serial_for_url("loop://", timeout=0.1)
    ser.write(frame_marlin(1, "G28"))
    assert ser.read(100) == b"N1 G28*18\n"
    link = Link("loop://")
    link.open()
    link.write(frame_marlin(7, "G1 X1") + b"partial")
    assert link.read_lines(0.05) == ["N7 G1 X1*" + str(checksum("N7 G1 X1"))]
    link.write(b" tail\r\nok\n")
    assert link.read_lines(0.05) == ["partial tail", "ok"]
    link.close()


def test_job_lines_strip_comments_and_refuse_numbers():
    assert job_lines("G28 ; home\n\n(setup) G1 X1 (x)\n%\n; only comment\n") == ["G28", "G1 X1"]
    with pytest.raises(UserError, match="line number"):
        job_lines("N10 G1 X1\n")
    with pytest.raises(UserError, match="checksum"):
        job_lines("G1 X1*33\n")


def feed(sim, *lines, t=0.0):
    for line in lines:
        sim.receive(line if isinstance(line, bytes) else frame_marlin(*line), t)
    return sim.take_output().decode("utf-8", "replace").splitlines()


def test_marlin_rules_number_checksum_resend_and_ok_variants():
    for version, ok_after in (("2.1", True), ("2.0", False), ("1.1", True)):
        sim = ControllerSim(SimConfig(version=version, report_executed=False))
        assert feed(sim, (0, "M110 N0"), (1, "M105")) == ["ok", "ok T:21.3 /0.0 B:20.9 /0.0 @:0 B@:0"]
        out = feed(sim, (3, "G1 X1"))
        assert out[:2] == ["Error:Line Number is not Last Line Number+1, Last Line: 1", "Resend: 2"]
        assert (out[2:] == ["ok"]) is ok_after
        bad = frame_marlin(2, "G1 X1").replace(b"X1", b"X2")
        out = feed(sim, bad)
        assert out[:2] == ["Error:checksum mismatch, Last Line: 1", "Resend: 2"]
        out = feed(sim, b"N2 G1 X1\n")
        assert out[0].startswith("Error:No Checksum")


def test_marlin_21_drops_repeats_of_last_two_numbers_silently():
    sim = ControllerSim(SimConfig(version="2.1", report_executed=False))
    feed(sim, (0, "M110 N0"), (1, "M105"), (2, "M105"))
    assert feed(sim, (2, "M105"), (1, "M105")) == []           # no ok: a rewind would wait forever
    assert sim.stats.silent_duplicates == 2
    old = ControllerSim(SimConfig(version="2.0", report_executed=False))
    feed(old, (0, "M110 N0"), (1, "M105"), (2, "M105"))
    assert feed(old, (2, "M105"))[1] == "Resend: 3"


def test_advanced_ok_and_executed_reports():
    sim = ControllerSim(SimConfig(advanced_ok=True, move_s=0.01))
    assert feed(sim, (0, "M110 N0"), (1, "G1 X1")) == ["echo:executed N0", "ok N0 P16 B3", "ok N1 P15 B3"]
    sim.step(0.02)
    assert sim.take_output() == b"echo:executed N1\n"
    assert [(e.n, e.text, e.checked) for e in sim.executed] == [(0, "M110 N0", True), (1, "G1 X1", True)]


def test_rx_ring_drops_bytes_when_queue_and_ring_are_full_and_fragments_run_unchecked():
    # planner and queue full (long moves): the next bytes fill the 128-byte ring, the rest is lost
    sim = ControllerSim(SimConfig(move_s=10.0, report_executed=False))
    feed(sim, (0, "M110 N0"))
    data = b"".join(frame_marlin(i, f"G1 X{i} Y{i} F3000") for i in range(1, 40))
    sim.receive(data, 0.0)
    assert sim.stats.rx_dropped_bytes > 0 and len(sim.rx) == 128
    # an un-numbered line (a fragment that lost its N) is executed without any check
    sim2 = ControllerSim(SimConfig(report_executed=False))
    feed(sim2, b"G1 X5\n")
    sim2.step(1.0)
    assert sim2.stats.unchecked_executed == 1


def test_corruption_kinds_are_detected_by_the_line_checks():
    for kind in ("flip", "truncate", "drop"):
        sim = ControllerSim(SimConfig(report_executed=False), Faults(seed=3, corrupt_rate=1.0, corrupt_kinds=(kind,)))
        feed(sim, *[(i, f"G1 X{i}.5 Y2 F3000") for i in range(1, 200)])
        sim.step(10.0)
        assert sim.stats.corrupted == 199
        # whatever got through had a valid number and checksum, or did not run as a move
        assert sim.stats.unchecked_executed == 0
        assert all(e.checked for e in sim.executed)


def test_keepalive_while_blocked_and_reset_banner():
    sim = ControllerSim(SimConfig(keepalive_s=0.5, report_executed=False))
    feed(sim, (0, "M110 N0"), (1, "G4 P2000"))
    sim.step(0.6)
    assert "echo:busy: processing" in sim.take_output().decode()
    sim.reset(1.0)
    out = sim.take_output()
    assert out.startswith(b"start\n") and "\u00b0".encode() in out      # non-ASCII in the banner
    assert sim.last_n == 0 and not sim.queue and not sim.planner


def test_a_damaged_unnumbered_m105_runs_as_another_command_a_numbered_one_is_rejected():
    """Why lost-ok prods are numbered by default: one damaged byte turns "M105" into M1, M10,
    M104, M125... which Marlin runs without any check; "N<n> M105*<cs>" is rejected instead."""
    plain = ControllerSim(SimConfig(), Faults(seed=1, corrupt_rate=1.0))
    for i in range(200):
        plain.receive(b"M105\n", i * 0.01)
    assert plain.stats.unchecked_executed > 60
    numbered = ControllerSim(SimConfig(), Faults(seed=1, corrupt_rate=1.0))
    for i in range(200):
        numbered.receive(frame_marlin(1, "M105"), 0.01 * (i + 1))
    # every damaged copy rejected (line number, checksum) or, without its N, an unknown command
    assert numbered.stats.corrupted == 200 and numbered.stats.accepted == 0
    assert numbered.executed == [] and numbered.stats.errors > 150


def test_each_protocol_is_its_own_module_behind_the_core():
    from hybridfab.dnc.simulator import PROTOCOLS, protocol_rules

    for name in PROTOCOLS:
        sim = ControllerSim(SimConfig(protocol=name))
        assert sim.proto.name == name and type(sim.proto) is protocol_rules(name)
        sim.reset(0.0)
        banner = sim.take_output()
        assert banner.startswith(b"\r\nGrbl") if name == "grbl" else banner.startswith(b"start\n")
    with pytest.raises(ValueError, match="unknown simulated protocol 'smoothie'"):
        ControllerSim(SimConfig(protocol="smoothie"))
    # only Marlin reports executed lines; the buffered scheme never processes its queue
    assert protocol_rules("marlin")(ControllerSim()).reports_executed
    assert not protocol_rules("grbl")(ControllerSim()).reports_executed
    assert not protocol_rules("buffered").processes_queue
