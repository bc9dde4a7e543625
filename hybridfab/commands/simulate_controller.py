"""``hybridfab simulate-controller``: a simulated Marlin/GRBL/buffered controller on a pty or TCP port."""

from __future__ import annotations

import json
import signal
import sys
import time

from hybridfab.cli import fraction


def register(sub) -> None:
    p = sub.add_parser(
        "simulate-controller", help="run a simulated controller (for trying `stream` without hardware)",
        description="Serve a simulated controller with Marlin's line rules (128-byte receive buffer, "
                    "4-line queue, 16-block planner, resend and duplicate rules), GRBL or the buffered "
                    "query scheme, with fault injection. Prints the port to give to `stream --port`.")
    p.add_argument("--protocol", choices=["marlin", "grbl", "buffered"], default="marlin")
    p.add_argument("--listen", default="pty", help="pty (default) or socket://127.0.0.1:PORT")
    p.add_argument("--link", help="pty only: also make this symlink to the slave (survives disconnects)")
    p.add_argument("--marlin-version", choices=["2.1", "2.0", "1.1"], default="2.1")
    p.add_argument("--advanced-ok", action="store_true", help="answer ok N<n> P<planner> B<queue>")
    p.add_argument("--move-ms", type=float, default=1.0, help="time per move (default 1 ms)")
    p.add_argument("--latency-ms", type=float, default=0.0, help="added latency per direction")
    p.add_argument("--corrupt", type=fraction, default=0.0, help="fraction of received lines corrupted")
    p.add_argument("--drop-ok", type=fraction, default=0.0, help="fraction of oks dropped")
    p.add_argument("--garbage", type=fraction, default=0.0, help="unsolicited/garbage lines per ok")
    p.add_argument("--resend-ahead", type=fraction, default=0.0,
                   help="fraction of accepted lines followed by a resend request for the next line, "
                        "still in flight (OctoPrint's virtual printer resend_ratio)")
    p.add_argument("--error-style", choices=["marlin", "expected_got"], default="marlin",
                   help="line-number error text: Marlin's 'Last Line: L' or 'expected line E got A'")
    p.add_argument("--reset-after", type=int, help="reboot once after this many executed moves")
    p.add_argument("--disconnect-after", type=int, help="drop the link after this many accepted lines")
    p.add_argument("--disconnect-s", type=float, default=2.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: Ctrl-C)")
    p.add_argument("--log", help="write the executed lines (JSON) here on exit")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.dnc import ControllerSim, Faults, SimConfig, SimServer

    cfg = SimConfig(protocol=args.protocol, version=args.marlin_version, advanced_ok=args.advanced_ok,
                    move_s=args.move_ms / 1000, command_queue=1 if args.protocol == "grbl" else 4,
                    error_style=args.error_style)
    faults = Faults(seed=args.seed, corrupt_rate=args.corrupt, drop_ok_rate=args.drop_ok,
                    garbage_rate=args.garbage, resend_ahead_rate=args.resend_ahead,
                    reset_after_moves=args.reset_after,
                    disconnect_after=args.disconnect_after, disconnect_s=args.disconnect_s)
    sim = ControllerSim(cfg, faults)
    server = SimServer(sim, args.listen, latency_s=args.latency_ms / 1000, link=args.link)
    def stop(signum, frame):
        raise KeyboardInterrupt

    # also when started in the background, where SIGINT arrives ignored
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    print(server.url, flush=True)
    print(f"simulated {args.protocol} controller on {server.url} (Ctrl-C to stop)", file=sys.stderr)
    server.start()
    t0 = time.monotonic()
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    st = sim.stats
    print(f"executed {len(sim.executed)} lines; received {st.lines_received}, errors {st.errors}, "
          f"corrupted {st.corrupted}, oks dropped {st.oks_dropped}, rx bytes dropped {st.rx_dropped_bytes}, "
          f"unchecked executed {st.unchecked_executed}", file=sys.stderr)
    if args.log:
        with open(args.log, "w") as fh:
            json.dump([{"n": e.n, "text": e.text, "checked": e.checked, "t": e.t} for e in sim.executed], fh)
    return 0
