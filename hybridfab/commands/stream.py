"""``hybridfab stream FILE.gcode --port URL``: stream G-code with flow control and recovery.

``hybridfab stream DIR/run.json --port URL``: stream a run list (several programs in order, each
with its own protocol, one checkpoint); see :mod:`hybridfab.dnc.runlist` and ``_run_list``.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

from hybridfab.cli import positive_float, positive_int
from hybridfab.errors import UserError

HEADS = ("additive", "subtractive")
#: exit code of a run list that stopped before a program with a manual step (0: completed, 1: a
#: program failed, 2: a user error, 130: stopped by Ctrl-C)
MANUAL_STEP_EXIT = 3


def register(sub) -> None:
    p = sub.add_parser(
        "stream", help="stream a G-code file to the controller (DNC)",
        description="Stream G-code over serial (a device, a pty path or socket://host:port) with "
                    "numbered, checksummed lines, flow control from the controller's own buffer "
                    "report, resend handling, lost-ok recovery, reconnect and resume after a reset. "
                    "Given DIR/run.json (written by `hybridfab plan`), streams its programs in order, "
                    "each with its own protocol, stopping before a manual step (exit code 3; continue "
                    "with --step-done), with one checkpoint for the whole list.")
    p.add_argument("gcode", metavar="FILE", help="a G-code file, or a run list DIR/run.json")
    p.add_argument("--port", action="append", metavar="[HEAD=]URL",
                   help="serial device or pyserial URL (/dev/ttyUSB0, socket://host:port); for a run list "
                        "also additive=URL / subtractive=URL for one head's programs (repeatable)")
    p.add_argument("--baud", type=positive_int, help="baud rate (default: the machine profile's, 115200)")
    p.add_argument("--protocol", choices=["marlin", "grbl", "buffered"], help="default: the profile's")
    p.add_argument("--machine", help="machine profile name or TOML path for the [dnc] settings")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint file")
    p.add_argument("--from-line", type=int, metavar="K", help="start at job line K (1-based, comments excluded)")
    p.add_argument("--yes", action="store_true", help="do not ask before resuming after a controller reset")
    p.add_argument("--dry-run", action="store_true", help="check the file and show what would be sent")
    p.add_argument("--checkpoint", help="checkpoint file (default FILE.gcode.dnc.json; a run list: DIR/run.json.dnc.json)")
    p.add_argument("--quiet-s", type=positive_float, help="seconds without ok/busy before a prod")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--step-done", action="store_true",
                   help="run list: the manual step the list stopped before is done; continue from the checkpoint")
    p.add_argument("--program", metavar="NAME", help="run list: start at this program (with --from-line K: at its "
                                                     "line K), whatever the checkpoint says")
    p.add_argument("--restart", action="store_true", help="run list: start at the first program, ignoring the "
                                                          "checkpoint")
    p.set_defaults(func=run)


def _config(args):
    from hybridfab.dnc import StreamConfig
    from hybridfab.machine import DNC, load_machine

    dnc = load_machine(args.machine).dnc if args.machine else DNC()
    return StreamConfig.from_machine(dnc, protocol=args.protocol, baud=args.baud, quiet_s=args.quiet_s)


def _ask(message: str, idx: int, exact: bool, n_lines: int) -> int | None:
    if not sys.stdin.isatty():
        return None
    default = f" [{idx + 1}]" if exact else ""
    answer = input(f"{message}\nResume from which line{default}? (number, Enter = {'yes' if exact else 'stop'}, "
                   f"n = stop): ").strip().lower()
    if answer in ("n", "no", "q"):
        return None
    if not answer:
        return idx if exact else None
    if answer in ("y", "yes") and exact:
        return idx
    try:
        k = int(answer)
    except ValueError:
        return None
    return k - 1 if 1 <= k <= n_lines else None


def _start_index(args, job, cp_path) -> int:
    from hybridfab.dnc.checkpoint import Checkpoint, job_digest

    n = len(job)
    if args.from_line is not None:
        if not 1 <= args.from_line <= n:
            raise UserError(f"--from-line {args.from_line} is outside the job (1..{n})")
        return args.from_line - 1
    if not args.resume:
        return 0
    cp = Checkpoint.load(cp_path)
    if cp.digest != job_digest(job):
        raise UserError(f"checkpoint {cp_path} belongs to a different version of {args.gcode}; "
                        f"give --from-line K to choose the start yourself")
    if cp.state == "completed":
        raise UserError(f"checkpoint {cp_path} says the job completed; nothing to resume")
    idx = cp.executed + 1
    if cp.exact:
        return idx
    msg = (f"checkpoint ({cp.state}): executed up to line {cp.executed + 1}, acknowledged up to line "
           f"{cp.acked + 1}; the resume point is uncertain (lines {idx + 1}..{cp.acked + 1} may have run)")
    if args.yes:
        raise UserError(msg + "; choose the start with --from-line K")
    choice = _ask(msg, idx, False, n)
    if choice is None:
        raise UserError(msg + "; stopped (choose the start with --from-line K)")
    return choice


def _estimate_s(args) -> float | None:
    """The job's time estimate (hybridfab.gcode.estimate) for the ETA; None when unavailable."""
    try:
        from hybridfab.gcode.estimate import estimate_file
        from hybridfab.machine import load_machine

        est = estimate_file(args.gcode, load_machine(args.machine) if args.machine else None)
        return float(est.total_s) if est.total_s and est.total_s > 0 else None
    except Exception:  # the estimate is a nicety: a file it cannot read still streams
        return None


def _checked(path):
    """The file parsed by the G-code model; a UserError (before anything is sent) when a command
    cannot be read fully, since the controller would run it differently from the model."""
    from hybridfab.gcode.parser import parse_gcode, read_gcode_text, refuse_unreadable

    parsed = parse_gcode(read_gcode_text(path))
    refuse_unreadable(parsed, path, "streaming")
    return parsed


def _dry_run(args, job, cfg, start, parsed) -> int:
    from hybridfab.dnc.framing import frame_marlin, frame_plain
    from hybridfab.gcode.parser import line_numbers

    framed = [frame_marlin(i + 1, c) if cfg.protocol == "marlin" else frame_plain(c) for i, c in enumerate(job)]
    longest = max(len(f) for f in framed)
    print(f"{args.gcode}: {len(job)} lines, {sum(map(len, framed))} bytes framed, longest {longest} bytes")
    print(f"protocol {cfg.protocol}, port {args.port or '(none)'}, baud {cfg.baud}, start at line {start + 1}")
    if longest > cfg.rx_buffer_bytes - 8:
        raise UserError(f"a line of {longest} bytes does not fit the controller's {cfg.rx_buffer_bytes}-byte "
                        f"receive buffer; shorten it")
    est = _estimate_s(args)
    if est is not None:
        shown = f"{est:.0f} s" if est < 120 else f"{est / 60:.1f} min"
        print(f"estimated job time {shown} (hybridfab.gcode.estimate)")
    odd = parsed.not_modelled
    if odd:
        print(f"{len(odd)} line(s) not understood by the G-code model, sent as written: {line_numbers(odd)}")
        for w in odd[:5]:
            print(f"  {w}")
    for f in framed[start:start + 3]:
        print("  " + f.decode().rstrip())
    return 0


def _single_port(args) -> str | None:
    ports = args.port or []
    if len(ports) > 1 or any(p.startswith(tuple(f"{h}=" for h in HEADS)) for p in ports):
        raise UserError("one G-code file streams to one --port URL; HEAD=URL and several ports are for a "
                        "run list (DIR/run.json)")
    return ports[0] if ports else None


def run(args) -> int:
    from hybridfab.dnc import StreamConfig, Streamer, load_job
    from hybridfab.dnc.checkpoint import default_path
    from hybridfab.dnc.runlist import is_runlist
    from hybridfab.progress import progress

    if is_runlist(args.gcode):
        return _run_list(args)
    for opt in ("step_done", "program", "restart"):
        if getattr(args, opt):
            raise UserError(f"--{opt.replace('_', '-')} is for a run list (DIR/run.json), not a G-code file")
    args.port = _single_port(args)
    job = load_job(args.gcode)
    parsed = _checked(args.gcode)
    cfg: StreamConfig = _config(args)
    if cfg.protocol == "grbl":
        from hybridfab.dnc.runlist import check_grbl_words

        check_grbl_words(args.gcode, job, cfg.grbl_axes)
    cp_path = default_path(args.gcode) if not args.checkpoint else args.checkpoint
    start = _start_index(args, job, cp_path)
    if args.dry_run:
        return _dry_run(args, job, cfg, start, parsed)
    if not args.port:
        raise UserError("--port is required (a device such as /dev/ttyUSB0, or socket://host:port)")

    def confirm(message, idx, exact):
        if exact and args.yes:
            return idx
        return _ask(message, idx, exact, len(job))

    stop = threading.Event()

    def on_sigint(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        print("\nstopping: no new lines; finishing the lines in flight (Ctrl-C again: quick stop)",
              file=sys.stderr)

    old = signal.signal(signal.SIGINT, on_sigint)
    t0 = time.monotonic()
    state = {"done": start}
    est_s = _estimate_s(args)
    try:
        with progress(f"streaming {len(job)} lines", total=len(job)) as advance:
            advance(start)

            def on_progress(done, total):
                rate = (done - start) / max(1e-6, time.monotonic() - t0)
                eta = f" job ETA {est_s * (1 - done / total) / 60:.1f} min" if est_s else ""
                advance(done - state["done"], description=f"{done}/{total} lines {rate:.0f}/s{eta}")
                state["done"] = done

            streamer = Streamer(job, args.port, cfg, confirm=confirm, stop=stop, checkpoint=cp_path,
                                log=lambda m: print(f"hybridfab: {m}", file=sys.stderr),
                                progress=on_progress, job_name=str(args.gcode))
            result = streamer.run(start)
    finally:
        signal.signal(signal.SIGINT, old)
    st = result.stats
    if args.json:
        print(json.dumps({"status": result.status, "message": result.message, "resume_line": result.resume_index + 1,
                          "resume_exact": result.resume_exact, **st.as_dict()}, indent=1))
    else:
        print(f"{result.status}: {result.message}")
        print(f"lines {st.lines}/{len(job)}  resend requests {st.resend_requests} (stale {st.stale_resends}, "
              f"lines resent {st.resent_lines})  timeouts {st.timeouts}  reconnects {st.reconnects}  "
              f"resets {st.resets}  wall {st.wall_s:.1f} s")
        if not result.ok:
            how = "exact" if result.resume_exact else "uncertain: check the part"
            print(f"resume with: hybridfab stream {args.gcode} --port {args.port} --resume "
                  f"(next line {result.resume_index + 1}, {how})")
    return {"completed": 0, "stopped": 130}.get(result.status, 1)


# ---- run lists ---------------------------------------------------------------------------------
def _ports(args) -> dict:
    """--port values: ``URL`` for every program, ``additive=URL`` / ``subtractive=URL`` for one head's."""
    ports: dict[str | None, str] = {}
    for raw in args.port or []:
        head, sep, url = raw.partition("=")
        key = head if sep and head in HEADS else None
        url = url if key else raw
        if not url:
            raise UserError(f"--port {raw}: give a URL after '='")
        if key in ports and ports[key] != url:
            raise UserError(f"--port given twice for {'the ' + key + ' head' if key else 'every program'} "
                            f"({ports[key]} and {url}); give one")
        ports[key] = url
    return ports


def _command(args, extra: str) -> str:
    ports = " ".join(f"--port {p}" for p in args.port) if args.port else "--port URL"
    machine = f" --machine {args.machine}" if args.machine else ""
    cp = f" --checkpoint {args.checkpoint}" if args.checkpoint else ""
    return f"hybridfab stream {args.gcode} {ports}{machine}{cp} {extra}"


def _run_start(args, run, progs, cp_path):
    """(program, first line, step already confirmed): from --program/--from-line, --restart, the
    checkpoint (--resume, --step-done), or the first program of a fresh run."""
    from hybridfab.dnc.runlist import RunCheckpoint, check_unchanged, resume_point

    if args.restart and (args.resume or args.program):
        raise UserError("--restart starts at the first program; do not combine it with --resume or --program")
    if args.program and args.resume:
        raise UserError("--program chooses the start itself; do not combine it with --resume")
    if args.from_line is not None and not args.program:
        raise UserError("--from-line K on a run list needs --program NAME (the program whose line K it is)")
    if args.program:
        k = run.index(args.program)
        n = len(progs[k].job)
        if args.from_line is not None and not 1 <= args.from_line <= n:
            raise UserError(f"--from-line {args.from_line} is outside program {args.program!r} (1..{n})")
        return k, (args.from_line or 1) - 1, False
    if args.restart:
        return 0, 0, False
    if not (args.resume or args.step_done):
        if cp_path.exists():
            cp = RunCheckpoint.load(cp_path)
            untouched = cp.program == 0 and cp.executed < 0 and cp.exact     # nothing of the list ran
            if not untouched and (cp.state != "completed" or cp.program + 1 < len(cp.programs)):
                what = (f"waits for a manual step before program {cp.program + 1} ({cp.programs[cp.program]['name']!r})"
                        if cp.state == "manual_step" and cp.program < len(cp.programs) else
                        f"stopped in program {cp.program + 1} of {len(cp.programs)} ({cp.state})")
                cont = "--step-done once the step is done" if cp.state == "manual_step" else "--resume"
                raise UserError(f"checkpoint {cp_path}: the run list {what}; continue with {cont}, "
                                f"or stream it all again with --restart")
        return 0, 0, False
    cp = RunCheckpoint.load(cp_path)
    check_unchanged(cp, run, progs, cp_path)
    rp = resume_point(cp, run, progs)
    if rp is None:
        raise UserError(f"checkpoint {cp_path} says the run list completed; nothing to resume "
                        f"(--restart streams it all again)")
    if rp.exact:
        return rp.program, rp.line, rp.step_confirmed
    name = run.programs[rp.program].name
    choose = f"choose the start with --program {name} --from-line K"
    if args.yes:
        raise UserError(f"{rp.note}; {choose}")
    choice = _ask(rp.note, rp.line, False, len(progs[rp.program].job))
    if choice is None:
        raise UserError(f"{rp.note}; stopped ({choose})")
    return rp.program, choice, True


def _fmt_s(s: float | None) -> str:
    if s is None:
        return "?"
    if s < 10:
        return f"{s:.1f} s"
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.2f} h"


def _expected(prep, machine) -> float | None:
    """run.json's expected time of a program, else hybridfab.gcode.estimate's (None: unknown)."""
    if prep.program.expected_s is not None:
        return prep.program.expected_s
    try:
        from hybridfab.gcode.estimate import estimate_file

        est = estimate_file(str(prep.program.path), machine)
        return float(est.total_s) if est.total_s and est.total_s > 0 else None
    except Exception:  # the estimate is a nicety: a program it cannot time still streams
        return None


def _run_dry(args, run, progs, start, expected) -> int:
    k0, line0, _ = start
    n_lines = sum(len(q.job) for q in progs)
    print(f"{run.path}: {len(progs)} programs, {n_lines} lines, machine {args.machine or run.machine or '(default)'}")
    width = max(len(q.program.name) for q in progs)
    for k, (q, t) in enumerate(zip(progs, expected, strict=True)):
        mark = ">" if k == k0 else " "
        port = q.port or "(no port)"
        print(f"{mark}{k + 1:>3}  {q.program.name:<{width}}  {q.program.head:<11}  {q.cfg.protocol:<8}  "
              f"{len(q.job):>7} lines  {_fmt_s(t):>9}  {q.program.file}  port {port}")
        if q.program.manual_step:
            print(f"       manual step first: {q.program.manual_step}")
        if q.not_modelled:
            print(f"       {len(q.not_modelled)} line(s) not understood by the G-code model, sent as written")
    known = [t for t in expected if t is not None]
    total = sum(known) if len(known) == len(expected) else None
    extra = ""
    if run.total_s is not None:
        extra = f"; run.json's total {_fmt_s(run.total_s)}"
        if run.switches:
            extra += f" with {run.switches} head switch(es)"
    print(f"total: programs {_fmt_s(total)}{extra}; manual steps "
          f"{sum(1 for q in progs if q.program.manual_step)}")
    print(f"start: program {k0 + 1} ({progs[k0].program.name!r}) at line {line0 + 1}")
    return 0


def _run_list(args) -> int:
    from pathlib import Path

    from hybridfab.dnc import StreamConfig
    from hybridfab.dnc.runlist import RunStreamer, checkpoint_path, load_runlist, prepare
    from hybridfab.machine import DNC, load_machine
    from hybridfab.progress import progress

    run = load_runlist(args.gcode)
    if args.protocol:
        raise UserError("--protocol: a run list gives every program its own protocol; edit run.json instead")
    name = args.machine or run.machine
    machine = load_machine(name) if name else None
    dnc = machine.dnc if machine else DNC()

    def config(protocol):
        return StreamConfig.from_machine(dnc, protocol=protocol, baud=args.baud, quiet_s=args.quiet_s)

    ports = _ports(args)
    progs = prepare(run, config, ports)          # every program checked before anything is sent
    cp_path = Path(args.checkpoint) if args.checkpoint else checkpoint_path(run.path)
    k0, line0, confirmed = _run_start(args, run, progs, cp_path)
    if args.step_done and not (line0 == 0 and progs[k0].program.manual_step):
        raise UserError(f"--step-done: the run list goes on at program {k0 + 1} ({progs[k0].program.name!r}) "
                        f"line {line0 + 1}, which waits for no manual step; continue with --resume")
    expected = [_expected(q, machine) for q in progs]
    if args.dry_run:
        return _run_dry(args, run, progs, (k0, line0, confirmed), expected)
    if not ports:
        raise UserError("--port is required (a device such as /dev/ttyUSB0, or socket://host:port; "
                        "additive=URL / subtractive=URL for one head's programs)")
    for q in progs[k0:]:
        if q.port is None:
            raise UserError(f"no port for program {q.program.name!r} ({q.program.head} head): give --port URL or "
                            f"--port {q.program.head}=URL")

    stop = threading.Event()
    state = {"k": k0}

    def confirm(message, idx, exact):
        if exact and args.yes:
            return idx
        return _ask(message, idx, exact, len(progs[state["k"]].job))

    def on_sigint(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        print("\nstopping: no new lines; finishing the lines in flight (Ctrl-C again: quick stop)",
              file=sys.stderr)

    total = sum(len(q.job) for q in progs)
    offsets = [sum(len(q.job) for q in progs[:k]) for k in range(len(progs) + 1)]
    eta_known = all(t is not None for t in expected)
    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        with progress(f"run list: {len(progs)} programs, {total} lines", total=total) as advance:
            done0 = offsets[k0] + line0
            advance(done0)
            shown = {"done": done0}

            def on_progress(done, total_lines, k):
                state["k"] = k
                q = progs[k]
                frac = (done - offsets[k]) / max(1, len(q.job))
                eta = ""
                if eta_known:
                    left = expected[k] * (1 - frac) + sum(expected[k + 1:])
                    eta = f" list ETA {_fmt_s(left)}"
                advance(done - shown["done"], description=f"{q.program.name} ({k + 1}/{len(progs)}) "
                                                          f"{done - offsets[k]}/{len(q.job)} lines{eta}")
                shown["done"] = done

            streamer = RunStreamer(run, progs, checkpoint=cp_path, confirm=confirm, stop=stop, progress=on_progress,
                                   log=lambda m: print(f"hybridfab: {m}", file=sys.stderr))
            result = streamer.run(k0, line0, step_done=args.step_done, step_confirmed=confirmed)
    finally:
        signal.signal(signal.SIGINT, old)
    where = progs[result.program].program.name if result.program < len(progs) else None
    if args.json:
        print(json.dumps({"status": result.status, "message": result.message, "program": where,
                          "program_index": result.program + 1, "resume_line": result.resume_line + 1,
                          "resume_exact": result.resume_exact, "step": result.step,
                          "programs": [{"name": n, "status": r.status, "message": r.message, **r.stats.as_dict()}
                                       for n, r in result.results]}, indent=1))
    elif result.status == "manual_step":
        print(f"manual step before program {result.program + 1} of {len(progs)} ({where!r}): {result.step}; "
              f"when it is done: {_command(args, '--step-done')}")
    else:
        for n, r in result.results:
            st = r.stats
            print(f"{n}: {r.status}, lines {st.lines}, resend requests {st.resend_requests}, timeouts {st.timeouts}, "
                  f"reconnects {st.reconnects}, resets {st.resets}, wall {st.wall_s:.1f} s")
        print(f"{result.status}: {result.message}")
        if not result.ok:
            if result.resume_exact:
                print(f"resume with: {_command(args, '--resume')} (program {where!r}, next line "
                      f"{result.resume_line + 1}, exact)")
            else:
                print(f"resume with: {_command(args, f'--program {where} --from-line K')} (program {where!r}: "
                      f"the resume point is uncertain, last reported executed line {result.resume_line}; "
                      f"check the part)")
    return {"completed": 0, "manual_step": MANUAL_STEP_EXIT, "stopped": 130}.get(result.status, 1)
