"""DNC benchmark against a controller nobody here wrote: OctoPrint's virtual printer.

Our streamer (``stream_job``, Marlin protocol, over ``socket://``) sends a job of 10,000 one-
millisecond moves to ``octoprint.plugins.virtual_printer.virtual.VirtualPrinter`` (bridged to TCP
by ``bench/octoprint_bridge.py``, which runs under a Python that has OctoPrint: ``$OCTOPRINT_PYTHON``
or ``/tmp/octovenv/bin/python``): the DNC matrix (no faults at 0-16 ms latency per direction; 1 %
corrupted lines + 1 % lost oks injected by the bridge) and each fault option the printer offers.
Each run is checked against the moves the printer executed (its ``_performMove``): completed,
every line acknowledged, the executed moves equal to the job's, no resend storm. OctoPrint is
optional: without it this prints why it skipped.

The virtual printer runs a move in 0.1x its nominal time: ``G1 X<k+1> F6000`` (1 mm at 100 mm/s)
takes 1 ms, so the ideal is ``n * 1 ms``. Its RX queue is 64 bytes with back-pressure (no drops)
and its command buffer 4 moves.

    PYTHONPATH=$PWD python bench/bench_dnc_octoprint.py [--quick] [--out out/bench]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from hybridfab.dnc import StreamConfig, stream_job

HERE = Path(__file__).resolve().parent
BRIDGE = HERE / "octoprint_bridge.py"

# OctoPrint's own default fault list for the plugin (settings "simulated_errors")
OCTO_ERRORS = ["100:resend", "105:resend_with_timeout", "110:missing_lineno", "115:checksum_mismatch"]

#: name, printer settings, stream config overrides, added latency per direction (ms), bridge faults
# the DNC matrix's 1 % corruption + 1 % lost oks; marlin_resend: the printer asks for lastN+1 after
# a checksum error, as Marlin does (its own counter also counts rejected copies: see the bridge)
FAULTS = {"corrupt": 0.01, "drop_ok": 0.01, "marlin_resend": True}
CASES: list[tuple[str, dict, dict, float, dict]] = [
    *[("clean", {}, {}, lat, {}) for lat in (0, 1, 2, 4, 8, 16)],
    # the printer's RX queue pushes back instead of dropping bytes: a profile may allow a larger window
    *[("clean, rx_buffer_bytes 512 (RX with back-pressure)", {}, {"rx_buffer_bytes": 512}, lat, {}) for lat in (8, 16)],
    *[("1 % corrupt + 1 % lost ok (bridge)", {}, {}, lat, FAULTS) for lat in (0, 2, 8, 16)],
    # the printer as shipped: its first request for a line never sent must stop the job cleanly
    ("1 % corrupt, printer's own resend counter", {}, {}, 0, {"corrupt": 0.01}),
    ("simulated_errors (OctoPrint defaults)", {"simulated_errors": OCTO_ERRORS}, {}, 0, {}),
    ("resend_ratio 1 %", {"resend_ratio": 1}, {}, 0, {}),
    ("resend_ratio 1 % + simulated_errors", {"resend_ratio": 1, "simulated_errors": OCTO_ERRORS}, {}, 2, {}),
    ("brokenResend + simulated_errors", {"brokenResend": True, "simulated_errors": OCTO_ERRORS}, {}, 0, {}),
    ("okBeforeCommandOutput", {"okBeforeCommandOutput": True}, {}, 0, {}),
    ("forceChecksum", {"forceChecksum": True}, {}, 0, {}),
    ("forceChecksum, checksum_every_line", {"forceChecksum": True}, {"checksum_every_line": True}, 0, {}),
    ("okFormatString 'ok N{lastN} P0 B{buffer}'", {"okFormatString": "ok N{lastN} P0 B{buffer}"}, {}, 0, {}),
    ("okFormatString ADVANCED_OK + 1 % corrupt + 1 % lost ok", {"okFormatString": "ok N{lastN} P0 B{buffer}"}, {}, 8,
     FAULTS),
]
QUICK = {("clean", 0), ("clean", 8), ("1 % corrupt + 1 % lost ok (bridge)", 2)}


def octoprint_python() -> tuple[str | None, str]:
    """The interpreter with OctoPrint, or None and why not."""
    cand = os.environ.get("OCTOPRINT_PYTHON") or "/tmp/octovenv/bin/python"
    if not Path(cand).exists():
        return None, f"{cand} not found (set OCTOPRINT_PYTHON, or: python3 -m venv /tmp/octovenv && " \
                     f"/tmp/octovenv/bin/pip install octoprint)"
    probe = subprocess.run([cand, "-c", "import octoprint.plugins.virtual_printer.virtual as v, octoprint; "
                            "print(octoprint.__version__)"], capture_output=True, text=True)
    if probe.returncode:
        return None, f"{cand} cannot import octoprint's virtual printer: {probe.stderr.strip().splitlines()[-1:]}"
    return cand, probe.stdout.strip()


def job(n: int) -> list[str]:
    """G90, then n distinct 1 mm moves (1 ms each on the virtual printer)."""
    return ["G90"] + [f"G1 X{i + 1} F6000" for i in range(n)]


class Printer:
    def __init__(self, python: str, settings: dict, latency_ms: float, bridge: dict | None = None):
        self.log = Path(tempfile.mkstemp(suffix=".json")[1])
        args = [python, str(BRIDGE), "--log", str(self.log), "--latency-ms", str(latency_ms)]
        for k, v in (bridge or {}).items():
            flag = f"--{k.replace('_', '-')}"
            args += ([flag] if v else []) if isinstance(v, bool) else [flag, str(v)]
        settings = {"simulated_errors": [], **settings}
        for k, v in settings.items():
            args += ["--set", f"{k}={json.dumps(v)}"]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.url = self.proc.stdout.readline().strip()

    def result(self) -> dict:
        try:
            self.proc.wait(5)             # the bridge exits when the host disconnects
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(10)
        data = json.loads(self.log.read_text())
        self.log.unlink()
        return data


def check(lines: list[str], executed: list[dict]) -> dict:
    want = [x for x in lines if x.startswith("G1")]
    ran = [e["text"] for e in executed]
    first = next((k for k, (a, b) in enumerate(zip(ran, want)) if a != b), min(len(ran), len(want)))
    missing = sorted(set(want) - set(ran))
    return {"exact": ran == want, "executed": len(ran), "first_difference": first,
            "missing": len(missing), "missing_first": missing[:5], "duplicated": len(ran) - len(set(ran)),
            "motion_s": executed[-1]["t"] - executed[0]["t"] if len(executed) > 1 else 0.0}


def run_case(python: str, name: str, settings: dict, overrides: dict, latency_ms: float, n: int,
             bridge: dict | None = None) -> dict:
    lines = job(n)
    printer = Printer(python, settings, latency_ms, bridge)
    cfg = StreamConfig(settle_s=0.05, quiet_s=0.5, **overrides)
    t0 = time.monotonic()
    r = stream_job(lines, printer.url, cfg)
    wall = time.monotonic() - t0
    data = printer.result()
    row = {"case": name, "settings": settings, "stream_overrides": overrides, "latency_ms": latency_ms,
           "lines": len(lines), "status": r.status, "message": r.message, "wall_s": wall,
           "acked": r.acked_index + 1, "stats": r.stats.as_dict(), "printer_received_lines": data["received_lines"]}
    row.update(check(lines, data["executed"]))
    # lines the printer itself threw away (resend_ratio asks for the line after the one it drops;
    # resend_with_timeout marks the line it asks for as done and swallows its copy)
    row["printer_dropped"] = len(data["printer_drops"])
    row["printer_drops"] = data["printer_drops"]
    # exactly the moves the printer dropped are missing, nothing else, nothing twice, order kept
    dropped_moves = {d["text"] for d in data["printer_drops"] if (d["text"] or "").startswith("G1")}
    moves = [x for x in lines if x.startswith("G1")]
    ran = [e["text"] for e in data["executed"]]
    row["missing_explained"] = (set(moves) - set(ran) == dropped_moves and row["duplicated"] == 0
                                and ran == [x for x in moves if x not in dropped_moves])
    injected = settings.get("resend_ratio", 0) * data["received_lines"] / 100 + len(settings.get("simulated_errors", [])) \
        + data["injected"]["corrupted"]
    row["injected_faults"] = injected
    row["bridge_faults"] = data["injected"]
    row["resend_storm"] = r.stats.resent_lines > 10 * max(1.0, injected) + 20
    row["ideal_s"] = n * 0.001
    row["passed"] = (r.status == "completed" and row["acked"] == len(lines) and row["missing_explained"]
                     and not row["resend_storm"])
    if bridge and bridge.get("corrupt") and not bridge.get("marlin_resend"):
        # expected: a clean stop at the printer's first request for a line never sent (before it, the
        # same counter may already have made the printer skip lines it never ran: reported, not ours)
        ran_set = set(ran)
        row["skipped_by_printer"] = sum(x not in ran_set for x in moves[:moves.index(ran[-1]) + 1]) if ran else 0
        row["passed"] = (r.status == "failed" and "outside the history" in r.message and row["duplicated"] == 0
                         and wall < 10)
        row["expected"] = "clean abort"
    row["efficiency"] = row["ideal_s"] / wall if row["passed"] and r.status == "completed" else 0.0
    return row


def outcome(row: dict) -> str:
    """Empty for a plain pass; the message for an expected stop, or for a failure."""
    if row["passed"]:
        return f"expected {row['expected']}: {row['message'][:60]}" if row.get("expected") else ""
    return f"FAIL: {row['message'][:60]}"


def main(out_dir: Path, quick: bool = False) -> None:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    python, why = octoprint_python()
    if python is None:
        print(f"bench_dnc_octoprint: skipped: {why}")
        (out_dir / "bench_dnc_octoprint.json").write_text(json.dumps({"skipped": why}))
        return
    print(f"OctoPrint {why} virtual printer via {python}")
    n = 2000 if quick else 10_000
    rows = []
    for name, settings, overrides, lat, bridge in CASES:
        if quick and (name, lat) not in QUICK and lat:
            continue
        row = run_case(python, name, settings, overrides, lat, n, bridge)
        rows.append(row)
        st = row["stats"]
        print(f"{name[:44]:44} lat {lat:>2} ms  {row['status']:9} wall {row['wall_s']:6.2f} s  "
              f"eff {row['efficiency']:5.1%}  exact {row['exact']!s:5} missing {row['missing']:>3} "
              f"(printer dropped {row['printer_dropped']:>3}) dup {row['duplicated']:>2}  resends {st['resend_requests']:>3}  resent {st['resent_lines']:>4}  "
              f"timeouts {st['timeouts']:>2}  {outcome(row)}",
              flush=True)
    (out_dir / "bench_dnc_octoprint.json").write_text(json.dumps(rows, indent=1))
    md = ["| printer option | latency ms/dir | status | wall s | % of ideal | exact | missing (dropped by printer) "
          "| resend req | resent lines | prods |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = r["stats"]
        md.append(f"| {r['case']} | {r['latency_ms']:g} | {r['status']} | {r['wall_s']:.2f} | {r['efficiency']:.1%} "
                  f"| {r['exact']} | {r['missing']} ({r['printer_dropped']}) | {st['resend_requests']} | {st['resent_lines']} | {st['timeouts']} |")
    (out_dir / "bench_dnc_octoprint.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--quick", action="store_true", help="2,000 moves instead of 10,000")
    a = ap.parse_args()
    main(Path(a.out), quick=a.quick)
