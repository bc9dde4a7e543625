"""OctoPrint's virtual printer (plugin ``virtual_printer``) as a TCP serial peer, for bench_dnc_octoprint.

Run with a Python that has OctoPrint installed (not the project venv)::

    /tmp/octovenv/bin/python bench/octoprint_bridge.py --log exec.json [--set KEY=JSON ...] [--latency-ms 2]

It prints ``socket://127.0.0.1:PORT`` on stdout, accepts one connection, and bridges it to
``octoprint.plugins.virtual_printer.virtual.VirtualPrinter`` (its ``write()`` / ``readline()``
serial interface). The printer's settings are the plugin's own defaults
(``VirtualPrinterPlugin.get_settings_defaults()``) overridden by ``--set`` (e.g.
``--set resend_ratio=1 --set simulated_errors=[]``). Every move the printer executes (its
``_performMove``) is logged; on disconnect or SIGTERM the log (JSON: executed moves and what the
printer received) is written to ``--log``. ``--latency-ms`` delays each direction, like a USB link.
``--corrupt F`` flips one bit of one byte in the command of a fraction F of the numbered lines
(between the line number and the ``*``: what the checksum covers; a damaged checksum field would
crash the printer's reader, a damaged ``N`` turns the line into an un-numbered command there);
``--drop-ok F`` drops a fraction F of the printer's ``ok`` lines (``--seed`` for both).
After a checksum error the printer asks for ``current_line + 1``, a counter that also counts the
rejected copies of a resend, and sets its line counter to it: after any resend it asks for lines
never sent and skips lines it never ran. ``--marlin-resend`` makes it ask for ``lastN + 1``, as
Marlin does (``last_N + 1``); without it our streamer stops cleanly at the first such request.
This file only imports OctoPrint; it is not part of the hybridfab package.
"""

from __future__ import annotations

import argparse
import copy
import json
import random
import re
import signal
import socket
import sys
import tempfile
import threading
import time
from collections import deque


class StubSettings:
    """The slice of OctoPrint's PluginSettings that VirtualPrinter reads, over a plain dict."""

    def __init__(self, values: dict, basedir: str):
        self.values = values
        self.basedir = basedir

    def get(self, path, merged=False):
        v = self.values
        for key in path:
            v = v[key]
        return copy.deepcopy(v)

    def get_int(self, path):
        v = self.get(path)
        return None if v is None else int(v)

    def get_float(self, path):
        v = self.get(path)
        return None if v is None else float(v)

    def get_boolean(self, path):
        return bool(self.get(path))

    def global_get_basefolder(self, name):
        return self.basedir


class _NoPlugins:
    def get_hooks(self, name):
        return {}


class Delay:
    """A one-way pipe that delivers each chunk ``latency_s`` after it was put."""

    def __init__(self, latency_s: float, deliver):
        self.latency_s, self.deliver = latency_s, deliver
        self.q: deque = deque()
        self.cv = threading.Condition()
        threading.Thread(target=self._run, daemon=True).start()

    def put(self, data: bytes) -> None:
        if self.latency_s <= 0:
            self.deliver(data)
            return
        with self.cv:
            self.q.append((time.monotonic() + self.latency_s, data))
            self.cv.notify()

    def _run(self) -> None:
        while True:
            with self.cv:
                while not self.q:
                    self.cv.wait()
                t, data = self.q.popleft()
            dt = t - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            try:
                self.deliver(data)
            except OSError:
                return


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", required=True, help="JSON file written at the end")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="override a virtual_printer setting (value parsed as JSON, else a string)")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="added delay per direction")
    ap.add_argument("--corrupt", type=float, default=0.0, help="fraction of numbered lines damaged")
    ap.add_argument("--drop-ok", type=float, default=0.0, help="fraction of oks dropped")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--marlin-resend", action="store_true",
                    help="after a checksum error ask for lastN+1 (Marlin), not current_line+1")
    a = ap.parse_args(argv)

    from octoprint.plugins import virtual_printer as plugin
    from octoprint.plugins.virtual_printer import virtual

    values = plugin.VirtualPrinterPlugin().get_settings_defaults()
    for item in a.set:
        key, _, raw = item.partition("=")
        try:
            values[key] = json.loads(raw)
        except json.JSONDecodeError:
            values[key] = raw
    virtual.plugin_manager = lambda: _NoPlugins()   # no OctoPrint server: no custom_action hooks

    executed: list[dict] = []
    received = {"lines": 0}
    printer_drops: list[dict] = []
    sent_text: dict[int, str] = {}     # line number -> command, as the host sent it
    t0 = time.monotonic()
    rng_in, rng_out = random.Random(a.seed), random.Random(a.seed + 1)   # one per direction (thread)
    injected = {"corrupted": 0, "oks_dropped": 0}

    def maybe_corrupt(line: bytes) -> bytes:
        m = re.match(rb"N\d+ ", line)
        star = line.rfind(b"*")
        if not a.corrupt or m is None or star <= m.end() or rng_in.random() >= a.corrupt:
            return line
        b = bytearray(line)
        pos = rng_in.randrange(m.end(), star)
        b[pos] ^= 1 << rng_in.randrange(7)
        if b[pos] in (0x0A, 0x0D):       # not a line break: flip another bit
            b[pos] ^= 0x20
        injected["corrupted"] += 1
        return bytes(b)

    class LoggedPrinter(virtual.VirtualPrinter):
        def _performMove(self, line):
            executed.append({"t": time.monotonic() - t0, "text": line.strip()})
            return super()._performMove(line)

        def _triggerResend(self, expected=None, actual=None, checksum=None):
            if (a.marlin_resend and expected is not None and actual is None and checksum is None
                    and expected == self.current_line + 1
                    and not (expected in self._simulated_errors and expected not in self._already_simulated_errors)):
                expected = self.lastN + 1      # the checksum-error path, with Marlin's counter
            # Two of the printer's fault models lose a line whatever the host does:
            # resend_ratio's resend comes after lastN was set to the line just received, so it asks
            # for the NEXT line and the received one is never run;
            if (checksum and expected is None and actual is None and self._resend_every_n
                    and self._received_lines % self._resend_every_n == 0):
                printer_drops.append({"kind": "resend_ratio", "n": self.lastN})
            # simulated error "resend_with_timeout" asks for line n, then sets lastN = n and swallows
            # the next line it receives: line n never runs and a copy of it is rejected
            elif (expected is not None and actual is None and checksum is None
                    and self._simulated_errors.get(expected) == "resend_with_timeout"
                    and expected not in self._already_simulated_errors and not self._writingToSd):
                printer_drops.append({"kind": "resend_with_timeout", "n": expected})
            return super()._triggerResend(expected=expected, actual=actual, checksum=checksum)

    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    print(f"socket://127.0.0.1:{srv.getsockname()[1]}", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())

    def serve() -> None:
        conn, _ = srv.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with tempfile.TemporaryDirectory() as tmp:
            vp = LoggedPrinter(StubSettings(values, tmp), None, tmp, read_timeout=0.05, write_timeout=30.0)
            rx_size = int(values["rxBuffer"])
            to_host = Delay(a.latency_ms / 1000, conn.sendall)

            def write_all(data: bytes) -> None:
                # The RX queue (rxBuffer bytes) is filled only with what fits now, waiting outside
                # write() while it is full (flow control, no byte lost). VirtualPrinter.write() blocks
                # while holding the printer's _incoming_lock, which its reader needs to send a resend
                # request: a blocking write deadlocks it until write_timeout. A chunk larger than the
                # queue would also never fit.
                while data:
                    q = vp.incoming
                    if q is None:
                        return
                    free = q.maxsize - q.qsize()
                    if free <= 0:
                        time.sleep(0.0002)
                        continue
                    n = vp.write(data[:min(free, rx_size)])
                    received["lines"] += data[:n].count(b"\n")
                    data = data[n:]
            to_printer = Delay(a.latency_ms / 1000, write_all)

            def host_to_printer() -> None:
                # VirtualPrinter processes ONE line per write() chunk (the rest of a multi-line
                # chunk waits for the next write); OctoPrint writes one line per call, and so do we
                pending = b""
                while True:
                    try:
                        data = conn.recv(4096)
                    except OSError:
                        data = b""
                    if not data:
                        done.set()
                        return
                    pending += data
                    *lines, pending = pending.split(b"\n")
                    for line in lines:
                        m = re.match(rb"N(\d+) (.*?)\*\d+", line)
                        if m:
                            sent_text[int(m.group(1))] = m.group(2).decode("ascii", "replace").strip()
                        line = maybe_corrupt(line)
                        to_printer.put(line + b"\n")

            def printer_to_host() -> None:
                while not done.is_set():
                    line = vp.readline()
                    if line and a.drop_ok and line.strip().startswith(b"ok") and rng_out.random() < a.drop_ok:
                        injected["oks_dropped"] += 1
                        continue
                    if line:
                        try:
                            to_host.put(line if line.endswith(b"\n") else line + b"\n")
                        except OSError:
                            done.set()
                            return

            threading.Thread(target=host_to_printer, daemon=True).start()
            threading.Thread(target=printer_to_host, daemon=True).start()
            done.wait()
            t_end = time.monotonic() + 5.0        # let the queued moves finish before closing
            while vp.buffered is not None and vp.buffered.unfinished_tasks and time.monotonic() < t_end:
                time.sleep(0.01)
            vp.close()
            conn.close()

    threading.Thread(target=serve, daemon=True).start()
    done.wait()
    time.sleep(0.3)
    with open(a.log, "w") as f:
        for d in printer_drops:
            d["text"] = sent_text.get(d["n"])
        json.dump({"executed": executed, "received_lines": received["lines"], "printer_drops": printer_drops,
                   "injected": injected,
                   "settings": {
            k: values[k] for k in ("resend_ratio", "simulated_errors", "okBeforeCommandOutput", "brokenResend",
                                   "forceChecksum", "okFormatString", "rxBuffer", "commandBuffer")}}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
