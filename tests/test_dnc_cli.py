"""`hybridfab stream` and `hybridfab simulate-controller` end to end, checkpoint and --resume."""

import json
import subprocess
import sys
import threading

import pytest

from hybridfab.cli import main
from hybridfab.dnc import (
    ControllerSim,
    Faults,
    SimConfig,
    SimServer,
    StreamConfig,
    Streamer,
    executed_job_lines,
)
from hybridfab.dnc.checkpoint import Checkpoint, default_path, job_digest

pytestmark = pytest.mark.timeout(60)
LINES = [f"G1 X{i % 100} Y{i // 100} F6000" for i in range(3000)]


@pytest.fixture
def gcode(tmp_path):
    p = tmp_path / "job.gcode"
    p.write_text("; a test job\n" + "\n".join(f"{line} ; move {i}" for i, line in enumerate(LINES)) + "\n")
    return p


def test_stream_cli_completes_and_summarises(gcode, capsys):
    sim = ControllerSim(SimConfig(move_s=0.0001), Faults(seed=1, corrupt_rate=0.01, drop_ok_rate=0.01))
    with SimServer(sim, "socket://127.0.0.1:0") as server:
        code = main(["stream", str(gcode), "--port", server.url, "--quiet-s", "0.3", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "completed" and out["lines"] == len(LINES)
    assert out["resend_requests"] > 0
    assert executed_job_lines(sim).lines == LINES
    assert json.loads(default_path(gcode).read_text())["state"] == "completed"


def test_stream_cli_reset_resumes_with_yes_and_fails_without(gcode, capsys, monkeypatch):
    sim = ControllerSim(SimConfig(move_s=0.0001), Faults(reset_after_moves=1500))
    with SimServer(sim, "pty") as server:
        code = main(["stream", str(gcode), "--port", server.url, "--yes"])
    assert code == 0 and executed_job_lines(sim).lines == LINES
    assert "resets 1" in capsys.readouterr().out
    # without --yes and nobody at a terminal to confirm, it stops and says how to resume
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    sim = ControllerSim(SimConfig(move_s=0.0001), Faults(reset_after_moves=1500))
    with SimServer(sim, "pty") as server:
        code = main(["stream", str(gcode), "--port", server.url])
    out = capsys.readouterr().out
    assert code == 1 and "--resume" in out and "next line 1501, exact" in out
    cp = Checkpoint.load(default_path(gcode))
    assert cp.state == "failed" and cp.executed == 1499


def test_resume_after_the_host_stopped(gcode):
    """A clean stop writes an exact checkpoint; --resume continues; together the job ran exactly once."""
    sim = ControllerSim(SimConfig(move_s=0.0005))
    with SimServer(sim, "pty") as server:
        stop = threading.Event()
        threading.Timer(0.6, stop.set).start()
        cfg = StreamConfig(settle_s=0.05, quiet_s=0.3)
        r = Streamer(LINES, server.url, cfg, stop=stop, checkpoint=default_path(gcode), job_name=str(gcode)).run()
        assert r.status == "stopped" and r.resume_exact and 0 < r.resume_index < len(LINES)
        code = main(["stream", str(gcode), "--port", server.url, "--resume"])
    assert code == 0
    assert executed_job_lines(sim).lines == LINES


def test_resume_from_an_uncertain_checkpoint_needs_a_line(gcode, capsys):
    cp = Checkpoint(str(gcode), job_digest(LINES), len(LINES), executed=99, acked=120, exact=False)
    cp.save(default_path(gcode))
    assert main(["stream", str(gcode), "--port", "loop://", "--resume", "--yes"]) == 2
    assert "uncertain" in capsys.readouterr().err
    sim = ControllerSim(SimConfig(move_s=0.0))
    with SimServer(sim, "pty") as server:
        assert main(["stream", str(gcode), "--port", server.url, "--from-line", "101"]) == 0
    assert executed_job_lines(sim).lines == LINES[100:]


def test_stream_cli_user_errors(gcode, tmp_path, capsys):
    assert main(["stream", str(tmp_path / "missing.gcode"), "--port", "loop://"]) == 2
    assert main(["stream", str(gcode)]) == 2                          # no --port
    assert main(["stream", str(gcode), "--from-line", "0", "--port", "loop://"]) == 2
    assert main(["stream", str(gcode), "--port", "/dev/nonexistent-tty"]) == 2    # nothing sent: a user error
    assert main(["stream", str(gcode), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "3000 lines" in out and "N1 G1 X0 Y0 F6000*" in out


def test_simulate_controller_command_prints_its_port():
    proc = subprocess.Popen([sys.executable, "-m", "hybridfab", "simulate-controller", "--listen",
                             "socket://127.0.0.1:0", "--duration", "20"], stdout=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        r = Streamer(LINES[:500], url, StreamConfig(settle_s=0.05)).run()
        assert r.status == "completed"
    finally:
        proc.terminate()
        proc.wait(10)


def test_simulate_controller_rejects_a_rate_outside_0_1(capsys):
    for opt in ("--corrupt", "--drop-ok", "--garbage", "--resend-ahead"):
        with pytest.raises(SystemExit) as e:
            main(["simulate-controller", opt, "1.5", "--duration", "0"])
        assert e.value.code == 2
        assert "between 0 and 1" in capsys.readouterr().err


@pytest.mark.parametrize("port", ["/dev/ttyUSB9", "socket://127.0.0.1:9"])
def test_a_port_that_cannot_be_opened_is_a_user_error_without_checkpoint(port, tmp_path, capsys):
    """Nothing was sent: exit 2, one line naming the port, no checkpoint and no --resume advice."""
    job = tmp_path / "job.gcode"
    job.write_text("G21\nG90\nG1 X10 Y10 F3000\n")
    assert main(["stream", str(job), "--port", port]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hybridfab: error: cannot open port {port}: ")
    assert "--resume" not in cap.out + cap.err
    assert not (tmp_path / "job.gcode.dnc.json").exists()
