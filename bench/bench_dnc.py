"""DNC benchmark: 10,000 one-millisecond moves over a pty with added latency, ours vs ping-pong.

The simulated controller runs in its own process (``hybridfab simulate-controller`` on a pty, with
``--latency-ms`` per direction, Marlin 2.1 rules, 4-line queue, 128-byte ring, 16-block planner)
and logs every executed line; each run is checked against the job. The planner-limited ideal is
``n_lines * move_ms``. The one-line-at-a-time host (written here, as Printrun's printcore and
OctoPrint's default behave: numbered lines, resends honoured, no ok timeout) is the baseline.

    PYTHONPATH=$PWD python bench/bench_dnc.py [--quick] [--soak] [--out out/bench]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hybridfab.dnc import StreamConfig, frame_marlin, stream_job
from hybridfab.dnc.link import Link, LinkLost

ROOT = Path(__file__).resolve().parents[1]


def job(n: int) -> list[str]:
    return [f"G1 X{i % 1000 * 0.1:.1f} Y{i // 1000 % 1000} F6000" for i in range(n)]


class Controller:
    """``hybridfab simulate-controller`` in a subprocess; ``executed()`` stops it and reads its log."""

    def __init__(self, *, latency_ms=0.0, move_ms=1.0, corrupt=0.0, drop_ok=0.0, advanced=False, seed=0,
                 protocol="marlin"):
        self.log = Path(tempfile.mkstemp(suffix=".json")[1])
        args = [sys.executable, "-m", "hybridfab", "simulate-controller", "--listen", "pty", "--protocol", protocol,
                "--move-ms", str(move_ms), "--latency-ms", str(latency_ms), "--corrupt", str(corrupt),
                "--drop-ok", str(drop_ok), "--seed", str(seed), "--log", str(self.log)]
        if advanced:
            args.append("--advanced-ok")
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
        self.url = self.proc.stdout.readline().strip()
        time.sleep(0.3)

    def executed(self) -> list[dict]:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(30)
        data = json.loads(self.log.read_text())
        self.log.unlink()
        return data


def ping_pong(lines: list[str], url: str, stall_s: float = 10.0) -> dict:
    """One line in flight: send, wait for ok (or Resend), send the next. No ok timeout (printcore)."""
    link = Link(url)
    link.open()
    t0 = time.monotonic()
    time.sleep(0.05)
    link.read_lines(0.05)
    link.write(frame_marlin(0, "M110 N0"))
    i, resends, after_resend = 0, 0, False
    waiting = True
    last = time.monotonic()
    status = "completed"
    while True:
        if not waiting:
            if i >= len(lines):
                break
            link.write(frame_marlin(i + 1, lines[i]))
            i += 1
            waiting = True
        try:
            got = link.read_lines(0.01)
        except LinkLost:
            status = "link lost"
            break
        for line in got:
            low = line.strip().lower()
            if low.startswith(("resend", "rs")):
                i = int("".join(ch for ch in low if ch.isdigit())) - 1
                resends += 1
                after_resend = True
                last = time.monotonic()
            elif low.startswith("ok"):
                last = time.monotonic()
                if after_resend:
                    after_resend = False
                waiting = False
        if waiting and time.monotonic() - last > stall_s:
            status = f"stalled at line {i} (lost ok, no timeout)"
            break
    wall = time.monotonic() - t0
    # wait for the planner to finish the last moves, as the controller keeps moving after the last ok
    link.close()
    return {"status": status, "wall_s": wall, "resends": resends}


def check(lines: list[str], executed: list[dict]) -> dict:
    ran = [e["text"] for e in executed if not e["text"].startswith(("M105", "M110"))]
    first = next((k for k, (a, b) in enumerate(zip(ran, lines)) if a != b), min(len(ran), len(lines)))
    moves = [e["t"] for e in executed if e["text"].startswith("G1")]
    return {"exact": ran == lines, "executed": len(ran), "first_difference": first,
            "unchecked": sum(1 for e in executed if not e["checked"] and not e["text"].startswith(("M105", "M110"))),
            "motion_s": (moves[-1] - moves[0]) if len(moves) > 1 else 0.0}


def run_case(host: str, n: int, latency_ms: float, faults: bool, advanced: bool, move_ms: float = 1.0,
             seed: int = 0, protocol: str = "marlin") -> dict:
    lines = job(n)
    ctl = Controller(latency_ms=latency_ms, move_ms=move_ms, corrupt=0.01 if faults else 0.0,
                     drop_ok=0.01 if faults else 0.0, advanced=advanced, seed=seed, protocol=protocol)
    try:
        if host == "ours":
            cfg = StreamConfig(settle_s=0.05, quiet_s=0.5, protocol=protocol)
            r = stream_job(lines, ctl.url, cfg)
            res = {"status": r.status, "wall_s": r.stats.wall_s, "resends": r.stats.resend_requests,
                   "timeouts": r.stats.timeouts, "message": r.message}
        else:
            res = ping_pong(lines, ctl.url)
            time.sleep(0.1 + 2 * latency_ms / 1000)    # the planner still holds the last moves
    finally:
        executed = ctl.executed()
    ideal = n * move_ms / 1000
    res.update(check(lines, executed))
    res.update(host=host, protocol=protocol, lines=n, latency_ms=latency_ms, faults="1% corrupt + 1% lost ok" if faults else "none",
               advanced_ok=advanced, ideal_s=ideal,
               efficiency=ideal / res["wall_s"] if res["wall_s"] and res["exact"] and res["status"] == "completed"
               else 0.0)
    return res


def soak(n: int = 1_000_000) -> dict:
    """10^6 lines, 0.1 % corruption, zero move time (host-limited), in-process simulator."""
    from hybridfab.dnc import ControllerSim, Faults, SimConfig, SimServer, executed_job_lines

    lines = job(n)
    sim = ControllerSim(SimConfig(move_s=0.0, report_executed=False), Faults(seed=9, corrupt_rate=0.001))
    with SimServer(sim, "pty") as server:
        r = stream_job(lines, server.url, StreamConfig(settle_s=0.05, quiet_s=1.0, history_lines=2000))
        time.sleep(0.2)
    ex = executed_job_lines(sim)
    return {"host": "ours", "lines": n, "faults": "0.1% corrupt", "status": r.status, "wall_s": r.stats.wall_s,
            "resends": r.stats.resend_requests, "exact": ex.lines == lines, "unchecked": ex.unchecked,
            "corrupted": sim.stats.corrupted, "rx_dropped": sim.stats.rx_dropped_bytes}


def main(out_dir: Path, quick: bool = False, with_soak: bool = False) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    n = 2000 if quick else 10_000
    rows = []
    ours_lat = (0, 2, 8) if quick else (0, 1, 2, 4, 8, 16)
    base_lat = (0, 2) if quick else (0, 2, 8)
    cases = [("ours", lat, f, adv) for lat in ours_lat for f in (False, True) for adv in (False, True)]
    cases += [("ping-pong", lat, f, False) for lat in base_lat for f in (False, True)]
    cases = [("marlin", *c) for c in cases]
    # the other protocols, no faults (GRBL: 127-byte character counting; buffered: the thesis'
    # queue-length query, 16 instructions, refill below 8)
    cases += [(proto, "ours", lat, False, False) for proto in ("grbl", "buffered") for lat in base_lat]
    for proto, host, lat, faults, adv in cases:
        row = run_case(host, n, lat, faults, adv, protocol=proto)
        rows.append(row)
        print(f"{proto:8} {host:9} lat {lat:>4} ms  {'faults' if faults else 'clean ':6} {'adv' if adv else 'ok ':3}  "
              f"{row['status'][:40]:40} wall {row['wall_s']:7.2f} s  eff {row['efficiency']:5.1%}  "
              f"exact {row['exact']}  resends {row['resends']}", flush=True)
    if with_soak:
        row = soak()
        rows.append(row)
        print(f"soak: {row}", flush=True)
    (out_dir / "bench_dnc.json").write_text(json.dumps(rows, indent=1))
    md = ["| protocol | host | latency ms/dir | faults | ok | status | wall s | % of ideal | exact |",
          "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "latency_ms" in r:
            md.append(f"| {r['protocol']} | {r['host']} | {r['latency_ms']} | {r['faults']} | {'ADVANCED_OK' if r['advanced_ok'] else 'plain'} "
                      f"| {r['status'][:40]} | {r['wall_s']:.2f} | {r['efficiency']:.1%} | {r['exact']} |")
    (out_dir / "bench_dnc.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--quick", action="store_true", help="2,000 lines and fewer latencies")
    ap.add_argument("--soak", action="store_true", help="also the 10^6-line soak (0.1 % corruption)")
    a = ap.parse_args()
    main(Path(a.out), quick=a.quick, with_soak=a.soak)
