"""``hybridfab stream FILE.gcode --port URL``: stream G-code with flow control and recovery."""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

from hybridfab.cli import positive_float, positive_int
from hybridfab.errors import UserError


def register(sub) -> None:
    p = sub.add_parser(
        "stream", help="stream a G-code file to the controller (DNC)",
        description="Stream G-code over serial (a device, a pty path or socket://host:port) with "
                    "numbered, checksummed lines, flow control from the controller's own buffer "
                    "report, resend handling, lost-ok recovery, reconnect and resume after a reset.")
    p.add_argument("gcode", metavar="FILE.gcode")
    p.add_argument("--port", help="serial device or pyserial URL (/dev/ttyUSB0, socket://host:port)")
    p.add_argument("--baud", type=positive_int, help="baud rate (default: the machine profile's, 115200)")
    p.add_argument("--protocol", choices=["marlin", "grbl", "buffered"], help="default: the profile's")
    p.add_argument("--machine", help="machine profile name or TOML path for the [dnc] settings")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint file")
    p.add_argument("--from-line", type=int, metavar="K", help="start at job line K (1-based, comments excluded)")
    p.add_argument("--yes", action="store_true", help="do not ask before resuming after a controller reset")
    p.add_argument("--dry-run", action="store_true", help="check the file and show what would be sent")
    p.add_argument("--checkpoint", help="checkpoint file (default FILE.gcode.dnc.json)")
    p.add_argument("--quiet-s", type=positive_float, help="seconds without ok/busy before a prod")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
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


def run(args) -> int:
    from hybridfab.dnc import StreamConfig, Streamer, load_job
    from hybridfab.dnc.checkpoint import default_path
    from hybridfab.progress import progress

    job = load_job(args.gcode)
    parsed = _checked(args.gcode)
    cfg: StreamConfig = _config(args)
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
