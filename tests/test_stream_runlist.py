"""`hybridfab stream DIR/run.json`: a run list of programs streamed in order against simulated
controllers (one per head), manual steps, resume across programs, tampering and bad run lists."""

import json
import sys
import threading
import time

import pytest

from hybridfab.cli import main
from hybridfab.dnc import ControllerSim, Faults, SimConfig, SimServer, StreamConfig, executed_job_lines
from hybridfab.dnc.runlist import (
    RunCheckpoint,
    RunStreamer,
    checkpoint_path,
    load_runlist,
    prepare,
)
from hybridfab.machine import load_machine

pytestmark = pytest.mark.timeout(60)

PLATE = ["G21", "G90", "M83"] + [f"G1 X{i % 50} Y{i // 50} E0.05 F3000" for i in range(400)]
CARVE_A = ["G21", "G90", "M3 S12000"] + [f"G1 X{10 + i * 0.1:.1f} Y20 Z-0.3 F600" for i in range(300)] + ["M5"]
CARVE_B = ["G21", "G90", "M3 S12000"] + [f"G1 X30 Y{20 + i * 0.1:.1f} Z-0.3 F600" for i in range(250)] + ["M5"]
STEP = "switch to the subtractive head: fit the spindle, connect its controller"


def in_order(executed, expected):
    """Every line executed once; the moves in order. The simulator runs a command that is not a
    move when it leaves the queue (as Marlin does), so the final M5 is logged before the last
    moves of the planner end."""
    moves = [x for x in executed if x.startswith("G1")]
    return sorted(executed) == sorted(expected) and moves == [x for x in expected if x.startswith("G1")]


def write_program(path, lines):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("; written by the test\n" + "\n".join(f"{c} ; {i}" for i, c in enumerate(lines)) + "\n")


def entry(name, file, head, protocol, expected_s, step=None):
    return {"name": name, "file": file, "head": head, "protocol": protocol, "expected_s": expected_s,
            "manual_step": step}


def make_run(tmp_path, programs, **top):
    data = {"version": 1, "machine": "hybrid-gantry", "programs": programs, "switches": 1,
            "total_s": sum(p["expected_s"] for p in programs) + 30, **top}
    run = tmp_path / "run.json"
    run.write_text(json.dumps(data, indent=1))
    return run


@pytest.fixture
def hybrid(tmp_path):
    """plate (additive, buffered), then two carvings (subtractive, GRBL); a manual step before the first."""
    write_program(tmp_path / "plate.gcode", PLATE)
    write_program(tmp_path / "carve" / "dome-1-1.ngc", CARVE_A)
    write_program(tmp_path / "carve" / "dome-2-1.ngc", CARVE_B)
    return make_run(tmp_path, [entry("plate", "plate.gcode", "additive", "buffered", 600.0),
                               entry("dome-1-1", "carve/dome-1-1.ngc", "subtractive", "grbl", 40.0, STEP),
                               entry("dome-2-1", "carve/dome-2-1.ngc", "subtractive", "grbl", 35.0)])


def sims():
    additive = ControllerSim(SimConfig(protocol="buffered", move_s=0.0002))
    subtractive = ControllerSim(SimConfig(protocol="grbl", command_queue=1, move_s=0.0002))
    return additive, subtractive


def ports(a, b):
    return ["--port", f"additive={a.url}", "--port", f"subtractive={b.url}"]


def test_three_programs_stream_exactly_with_a_manual_step_between(hybrid, capsys, monkeypatch):
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    add, sub = sims()
    with SimServer(add, "pty") as a, SimServer(sub, "socket://127.0.0.1:0") as b:
        code = main(["stream", str(hybrid), *ports(a, b), "--quiet-s", "0.3"])
        out = capsys.readouterr().out.strip().splitlines()
        # the plate ran, then the list stopped before the carving with the step: one line, exit 3
        assert code == 3
        assert executed_job_lines(add).lines == PLATE and executed_job_lines(sub).lines == []
        assert len(out) == 1 and "'dome-1-1'" in out[0] and STEP in out[0] and "--step-done" in out[0]
        cp = RunCheckpoint.load(checkpoint_path(hybrid))
        assert (cp.program, cp.state, cp.exact) == (1, "manual_step", True)
        # running it again without confirming the step says so and sends nothing
        assert main(["stream", str(hybrid), *ports(a, b)]) == 2
        assert "--step-done" in capsys.readouterr().err
        assert main(["stream", str(hybrid), *ports(a, b), "--resume"]) == 3
        assert STEP in capsys.readouterr().out
        assert executed_job_lines(sub).lines == []
        # the step is done: both carvings run, each line once, in order; the plate is not sent again
        code = main(["stream", str(hybrid), *ports(a, b), "--step-done", "--quiet-s", "0.3", "--json"])
        summary = json.loads(capsys.readouterr().out)
        time.sleep(0.1)                      # the last moves in the planner
    assert code == 0 and summary["status"] == "completed"
    assert [p["name"] for p in summary["programs"]] == ["dome-1-1", "dome-2-1"]
    assert executed_job_lines(add).lines == PLATE
    assert in_order(executed_job_lines(sub).lines, CARVE_A + CARVE_B)
    # GRBL's Ln: names the last motion block, never the final M5: the end is seen from an idle
    # report after every ok (it used to wait drain_wait_s, 30 s, for a report that never came)
    assert all(p["wall_s"] < 10 for p in summary["programs"])
    assert RunCheckpoint.load(checkpoint_path(hybrid)).state == "completed"
    # completed: nothing to resume; --step-done for a program without a step is refused
    assert main(["stream", str(hybrid), "--port", "loop://", "--resume"]) == 2
    assert "completed" in capsys.readouterr().err
    assert main(["stream", str(hybrid), "--port", "loop://", "--program", "dome-2-1", "--step-done"]) == 2
    assert "waits for no manual step" in capsys.readouterr().err


def test_a_reset_in_program_two_resumes_in_program_two_at_the_right_line(tmp_path, capsys, monkeypatch):
    """Program 2's controller resets mid-program (it reports every executed line, so the point is
    exact); nobody confirms, so the list stops; --resume goes on in program 2 at the next line."""
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    write_program(tmp_path / "plate.gcode", PLATE)
    write_program(tmp_path / "carve" / "a.ngc", CARVE_A)
    write_program(tmp_path / "carve" / "b.ngc", CARVE_B)
    run = make_run(tmp_path, [entry("plate", "plate.gcode", "additive", "marlin", 60.0),
                              entry("a", "carve/a.ngc", "subtractive", "marlin", 40.0),
                              entry("b", "carve/b.ngc", "subtractive", "marlin", 35.0)])
    add = ControllerSim(SimConfig(move_s=0.0002))
    sub = ControllerSim(SimConfig(move_s=0.0002), Faults(reset_after_moves=120))
    with SimServer(add, "pty") as a, SimServer(sub, "socket://127.0.0.1:0") as m:
        code = main(["stream", str(run), *ports(a, m), "--quiet-s", "0.3"])
        out = capsys.readouterr().out
        assert code == 1 and "(program 'a', next line" in out and "exact)" in out
        cp = RunCheckpoint.load(checkpoint_path(run))
        ran = executed_job_lines(sub).lines
        assert cp.program == 1 and cp.exact and cp.executed + 1 == len(ran)
        assert ran == CARVE_A[:len(ran)] and 100 < len(ran) < len(CARVE_A) - 1
        assert f"next line {len(ran) + 1}," in out
        code = main(["stream", str(run), *ports(a, m), "--resume", "--quiet-s", "0.3"])
        time.sleep(0.1)
    assert code == 0
    assert executed_job_lines(add).lines == PLATE                 # not sent again
    assert in_order(executed_job_lines(sub).lines, CARVE_A + CARVE_B)    # each line once, in order


def _print_and_two_carvings(tmp_path):
    """A run list of a plate and two carvings, all on Marlin: its path."""
    write_program(tmp_path / "p1.gcode", PLATE)
    write_program(tmp_path / "p2.gcode", CARVE_A)
    write_program(tmp_path / "p3.gcode", CARVE_B)
    return make_run(tmp_path, [entry("p1", "p1.gcode", "additive", "marlin", 10.0),
                               entry("p2", "p2.gcode", "subtractive", "marlin", 10.0),
                               entry("p3", "p3.gcode", "subtractive", "marlin", 10.0)])


def test_an_interrupt_in_program_two_resumes_there_exactly(tmp_path):
    """A stop request (Ctrl-C) in the middle of program 2: the lines in flight finish, the
    checkpoint is exact, and resuming runs the rest of program 2 then program 3, each line once."""
    run_path = _print_and_two_carvings(tmp_path)
    run = load_runlist(run_path)
    cfg = StreamConfig(settle_s=0.05, quiet_s=0.3, handshake_s=0.3, drain_wait_s=5)
    sim = ControllerSim(SimConfig(move_s=0.002))
    with SimServer(sim, "pty") as server:
        progs = prepare(run, lambda protocol: cfg, {None: server.url})
        stop = threading.Event()
        seen = []

        def progress(done, total, k):
            seen.append((done, total, k))
            if k == 1 and done - len(PLATE) > 60:
                stop.set()

        r = RunStreamer(run, progs, checkpoint=checkpoint_path(run_path), stop=stop, progress=progress).run()
        assert r.status == "stopped" and r.program == 1 and r.resume_exact
        assert 60 < r.resume_line < len(CARVE_A)
        # one progress over the whole list: lines of every program, never going back
        n_all = len(PLATE) + len(CARVE_A) + len(CARVE_B)
        assert {t for _, t, _ in seen} == {n_all} and [d for d, _, _ in seen] == sorted(d for d, _, _ in seen)
        assert seen[-1][0] == len(PLATE) + r.resume_line and {k for *_, k in seen} == {0, 1}
        cp = RunCheckpoint.load(checkpoint_path(run_path))
        assert cp.program == 1 and cp.exact and cp.executed + 1 == r.resume_line
        code = main(["stream", str(run_path), "--port", server.url, "--resume"])
        time.sleep(0.1)
    assert code == 0
    assert in_order(executed_job_lines(sim).lines, PLATE + CARVE_A + CARVE_B)


def test_a_program_changed_since_the_checkpoint_is_refused(hybrid, capsys):
    add, sub = sims()
    with SimServer(add, "pty") as a, SimServer(sub, "pty") as b:
        assert main(["stream", str(hybrid), *ports(a, b)]) == 3      # plate done, waiting for the step
        capsys.readouterr()
        carve = hybrid.parent / "carve" / "dome-1-1.ngc"
        carve.write_text(carve.read_text().replace("Z-0.3", "Z-0.5", 1))
        assert main(["stream", str(hybrid), *ports(a, b), "--step-done"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "'dome-1-1'" in err[0] and "changed since the checkpoint" in err[0]
        # a changed run.json is refused the same way
        hybrid.write_text(hybrid.read_text().replace("35.0", "36.0"))
        assert main(["stream", str(hybrid), *ports(a, b), "--step-done"]) == 2
        assert "run.json changed since the checkpoint" in capsys.readouterr().err
    assert executed_job_lines(sub).lines == []


def test_a_bad_program_late_in_the_list_fails_before_anything_is_sent(hybrid, capsys):
    carve = hybrid.parent / "carve" / "dome-2-1.ngc"
    carve.write_text(carve.read_text() + "G1 X10.0.1 Y5\n")         # a number the model cannot read
    add, sub = sims()
    with SimServer(add, "pty") as a, SimServer(sub, "pty") as b:
        assert main(["stream", str(hybrid), *ports(a, b)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dome-2-1.ngc" in err[0] and "cannot be read" in err[0]
    assert executed_job_lines(add).lines == [] and add.stats.accepted == 0
    assert not checkpoint_path(hybrid).exists()


def test_a_rotary_word_in_a_grbl_program_is_refused_up_front(hybrid, capsys):
    """GRBL 1.1 has no rotary axes: a B/C word would stop the program at that line with error:20."""
    carve = hybrid.parent / "carve" / "dome-2-1.ngc"
    carve.write_text(carve.read_text() + "G0 X10 Y10 Z5 B15 C30\n")
    assert main(["stream", str(hybrid), "--port", "loop://"]) == 2
    err = capsys.readouterr().err
    assert "word B" in err and "GRBL" in err and "dome-2-1.ngc" in err
    # a profile whose GRBL controller has the rotary axes (grblHAL) takes it
    from pathlib import Path
    base = Path(load_machine("hybrid-gantry").source).read_text()
    profile = hybrid.parent / "grblhal.toml"
    profile.write_text(base.replace("[dnc]\n", '[dnc]\ngrbl_axes = "XYZBC"\n', 1))
    assert main(["stream", str(hybrid), "--machine", str(profile), "--dry-run"]) == 0
    # and the same check guards one G-code file streamed with GRBL
    assert main(["stream", str(carve), "--protocol", "grbl", "--port", "loop://"]) == 2
    assert "word B" in capsys.readouterr().err


@pytest.mark.parametrize("change,expect", [
    (lambda d: d["programs"][1].update(file="carve/missing.ngc"), "'carve/missing.ngc' not found"),
    (lambda d: d["programs"][2].update(protocol="grlb"), "unknown protocol 'grlb'; did you mean 'grbl'"),
    (lambda d: d.update(version=2), "version 2 is not supported"),
    (lambda d: d["programs"][0].update(head="laser"), "head 'laser'"),
    (lambda d: d["programs"][0].update(expected_s="soon"), "expected_s"),
    (lambda d: d["programs"][1].update(name="plate"), "used twice"),
    (lambda d: d["programs"][0].update(protcol="x"), "unknown key 'protcol'"),
    (lambda d: d.update(programs=[]), "non-empty list"),
    (lambda d: d.pop("programs"), "not a run list"),
])
def test_bad_run_lists_are_one_line_and_exit_2(hybrid, capsys, change, expect):
    data = json.loads(hybrid.read_text())
    change(data)
    hybrid.write_text(json.dumps(data))
    assert main(["stream", str(hybrid), "--port", "loop://"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err


def test_bad_run_list_files_and_options(hybrid, tmp_path, capsys):
    assert main(["stream", str(tmp_path / "nothing.json"), "--port", "loop://"]) == 2
    (tmp_path / "broken.json").write_text("{not json")
    assert main(["stream", str(tmp_path / "broken.json"), "--port", "loop://"]) == 2
    assert main(["stream", str(hybrid), "--port", "loop://", "--from-line", "5"]) == 2     # which program?
    assert main(["stream", str(hybrid), "--port", "loop://", "--program", "dome-3-1"]) == 2
    assert main(["stream", str(hybrid), "--port", "loop://", "--protocol", "grbl"]) == 2
    assert main(["stream", str(hybrid), "--port", "loop://", "--step-done"]) == 2           # no checkpoint
    assert main(["stream", str(hybrid), "--port", "additive=loop://"]) == 2                 # no subtractive port
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 7 and all(e.startswith("hybridfab: error: ") for e in err)
    assert "not found" in err[0] and "not valid JSON" in err[1] and "--program NAME" in err[2]
    assert "did you mean 'dome-2-1'" in err[3] and "no port for program 'dome-1-1'" in err[6]


def test_dry_run_lists_programs_heads_protocols_times_steps_and_total(hybrid, capsys):
    assert main(["stream", str(hybrid), "--dry-run"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].endswith(f"3 programs, {len(PLATE) + len(CARVE_A) + len(CARVE_B)} lines, machine hybrid-gantry")
    row = [x for x in lines if "dome-1-1" in x and "lines" in x][0].split()
    assert row[2:5] == ["subtractive", "grbl", str(len(CARVE_A))] and "40 s" in " ".join(row)
    assert f"manual step first: {STEP}" in out
    assert "total: programs 11.2 min; run.json's total 11.8 min with 1 head switch(es); manual steps 1" in out
    assert "start: program 1 ('plate') at line 1" in out


def test_a_program_chosen_explicitly_needs_its_step_confirmed(hybrid, capsys, monkeypatch):
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    add, sub = sims()
    with SimServer(add, "pty") as a, SimServer(sub, "pty") as b:
        assert main(["stream", str(hybrid), *ports(a, b), "--program", "dome-1-1"]) == 3
        capsys.readouterr()
        code = main(["stream", str(hybrid), *ports(a, b), "--program", "dome-2-1", "--from-line", "101",
                     "--quiet-s", "0.3"])
        time.sleep(0.1)
    assert code == 0
    assert executed_job_lines(add).lines == [] and in_order(executed_job_lines(sub).lines, CARVE_B[100:])


def test_the_profile_gives_the_dnc_settings_and_each_program_its_protocol(hybrid):
    run = load_runlist(hybrid)
    from hybridfab.dnc.session import StreamConfig as SC
    dnc = load_machine(run.machine).dnc
    progs = prepare(run, lambda protocol: SC.from_machine(dnc, protocol=protocol), {None: "loop://"})
    assert [q.cfg.protocol for q in progs] == ["buffered", "grbl", "grbl"]
    assert progs[0].cfg.queue_query == dnc.queue_query
    assert [len(q.job) for q in progs] == [len(PLATE), len(CARVE_A), len(CARVE_B)]


def test_grbl_lines_are_numbered_on_so_the_previous_programs_ln_is_not_read_as_executed():
    """GRBL keeps reporting the Ln: of the program before until the next one's first block runs;
    with the run list's numbering (program 2's N words go on from program 1's) that report names
    no line of program 2, where it used to mark its first lines executed."""
    from hybridfab.dnc.grbl import GrblProtocol
    from hybridfab.dnc.session import Session

    class Sent:
        def __init__(self):
            self.data = []

        def write(self, data):
            self.data.append(data)

    s = Session(CARVE_B, StreamConfig(protocol="grbl", grbl_line_offset=len(CARVE_A)), Sent())
    p = GrblProtocol(s)
    p.pump()
    assert s.link.data[0].startswith(f"N{len(CARVE_A) + 1} ".encode())
    p.on_line(f"<Idle|MPos:0,0,0|Bf:16,128|Ln:{len(CARVE_A) - 50}|FS:0,0>", 0.0)
    assert s.executed_index == -1
    p.on_line(f"<Run|MPos:0,0,0|Bf:14,40|Ln:{len(CARVE_A) + 3}|FS:0,0>", 0.0)
    assert s.executed_index == 1                      # job lines 1 and 2 ran, line 3 is running


def test_an_uncertain_point_asks_for_the_line_and_the_program(tmp_path, capsys):
    run_path = _print_and_two_carvings(tmp_path)
    run = load_runlist(run_path)
    progs = prepare(run, lambda protocol: StreamConfig(protocol=protocol), {None: "loop://"})
    streamer = RunStreamer(run, progs, checkpoint=checkpoint_path(run_path))
    streamer._write(1, "running", False, 99, 120, "", True)     # the host died in program 2
    assert main(["stream", str(run_path), "--port", "loop://", "--resume", "--yes"]) == 2
    err = capsys.readouterr().err
    assert "uncertain (lines 101..121 may have run)" in err and "--program p2 --from-line K" in err
    sim = ControllerSim(SimConfig(move_s=0.0))
    with SimServer(sim, "pty") as server:
        assert main(["stream", str(run_path), "--port", server.url, "--program", "p2", "--from-line", "101"]) == 0
        time.sleep(0.1)
    assert in_order(executed_job_lines(sim).lines, CARVE_A[100:] + CARVE_B)


def test_dry_run_times_a_program_without_expected_s_with_the_estimate(hybrid, capsys):
    data = json.loads(hybrid.read_text())
    data["programs"][2]["expected_s"] = None
    data["programs"][2]["file"] = "short.ngc"
    (hybrid.parent / "short.ngc").write_text("G21\nG90\nG1 X10 Y0 F600\nG1 X10 Y10 F600\n")
    hybrid.write_text(json.dumps(data))
    assert main(["stream", str(hybrid), "--dry-run"]) == 0
    row = [x for x in capsys.readouterr().out.splitlines() if "dome-2-1" in x][0]
    assert " 2.0 s " in row                            # 20 mm at 600 mm/min


def test_a_port_that_cannot_be_opened_leaves_a_list_that_runs_again_plainly(hybrid, capsys, monkeypatch):
    """Nothing was sent: after fixing --port, the same command (no --resume) streams the list."""
    monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
    assert main(["stream", str(hybrid), "--port", "/dev/ttyUSB9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hybridfab: error: cannot open port /dev/ttyUSB9: ")
    add, sub = sims()
    with SimServer(add, "pty") as a, SimServer(sub, "pty") as b:
        assert main(["stream", str(hybrid), *ports(a, b)]) == 3          # the plate, then the step
    assert executed_job_lines(add).lines == PLATE
