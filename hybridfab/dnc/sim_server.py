"""Serve a :class:`~hybridfab.dnc.simulator.ControllerSim` on a pty pair or a TCP socket.

``listen="pty"`` makes a pty pair with ``os.openpty`` and, when ``link`` is given, a symlink to
its slave that comes back after a simulated disconnect, pointing to the new pty (the way
``/dev/serial/by-id/...`` disappears on unplug and comes back on a USB re-plug). ``listen="socket://127.0.0.1:PORT"`` accepts one TCP client at a time (port 0 picks a
free one). ``latency_s`` delays each direction, as a USB-serial adapter does. A disconnect fault
closes the link for ``faults.disconnect_s`` while the controller keeps running.
"""

from __future__ import annotations

import errno
import os
import select
import socket
import threading
import time
import tty
from collections import deque
from pathlib import Path
from urllib.parse import urlsplit

from hybridfab.dnc.simulator import ControllerSim


class SimServer:
    def __init__(self, sim: ControllerSim, listen: str = "pty", *, latency_s: float = 0.0,
                 link: str | Path | None = None):
        self.sim = sim
        self.listen = listen
        self.latency_s = latency_s
        self.link = Path(link) if link else None
        self.disconnects = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._inbound: deque[tuple[float, bytes]] = deque()
        self._outbound: deque[tuple[float, bytes]] = deque()
        self._pending_out = bytearray()
        self._offline_until: float | None = None
        self._disconnect_done = False
        self._t0 = time.monotonic()
        self.master = self.slave = None
        self.lsock = self.conn = None
        if listen == "pty":
            self._open_pty()
        elif listen.startswith("socket://"):
            u = urlsplit(listen)
            self._host, self._port = u.hostname or "127.0.0.1", u.port or 0
            self._open_listener()
        else:
            raise ValueError(f"listen must be 'pty' or socket://host:port, got {listen!r}")

    # ---- endpoints ----------------------------------------------------------------------------
    def _open_pty(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)            # no echo, no line discipline before the host configures it
        os.set_blocking(self.master, False)
        if self.link:
            tmp = self.link.with_name(self.link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(os.ttyname(self.slave))
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None

    def _open_listener(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self._host, self._port))
        self._port = s.getsockname()[1]
        s.listen(1)
        s.setblocking(False)
        self.lsock = s

    @property
    def url(self) -> str:
        """What the host opens: the pty slave path (or its symlink) or the socket:// URL."""
        if self.listen == "pty":
            return str(self.link) if self.link else os.ttyname(self.slave)
        return f"socket://{self._host}:{self._port}"

    # ---- run ----------------------------------------------------------------------------------
    def start(self) -> SimServer:
        self._thread = threading.Thread(target=self.serve_forever, name="sim-controller", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(5)
        self._close_pty()
        for s in (self.conn, self.lsock):
            if s is not None:
                s.close()
        self.conn = self.lsock = None
        if self.link:
            self.link.unlink(missing_ok=True)

    def __enter__(self) -> SimServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def serve_forever(self) -> None:
        while not self._stop.is_set():
            now = self.now()
            self._maybe_disconnect(now)
            fds = self._fds()
            timeout = 0.01
            for t in (self.sim.next_event(),
                      self._inbound[0][0] if self._inbound else None,
                      self._outbound[0][0] if self._outbound else None):
                if t is not None:
                    timeout = min(timeout, max(0.0, t - now))
            wfds = [self._data_fd()] if self._pending_out and self._data_fd() is not None else []
            r = []
            try:
                if fds:
                    r = select.select(fds, wfds, [], timeout)[0]
                else:
                    time.sleep(timeout)
            except (OSError, ValueError):   # a descriptor closed by a disconnect fault
                r = []
            now = self.now()
            for fd in r:
                self._on_readable(fd, now)
            while self._inbound and self._inbound[0][0] <= now:
                self.sim.receive(self._inbound.popleft()[1], now)
            self.sim.step(now)
            data = self.sim.take_output()
            if data:
                if self.latency_s:
                    self._outbound.append((now + self.latency_s, data))
                else:
                    self._queue_out(data)
            while self._outbound and self._outbound[0][0] <= now:
                self._queue_out(self._outbound.popleft()[1])
            self._flush_out()

    def _fds(self) -> list:
        if self._offline_until is not None:
            return []
        if self.listen == "pty":
            return [self.master]
        return [s for s in (self.lsock, self.conn) if s is not None]

    def _data_fd(self):
        return self.master if self.listen == "pty" else self.conn

    def _on_readable(self, fd, now: float) -> None:
        if fd is self.lsock:
            try:
                c, _ = self.lsock.accept()
            except OSError:
                return
            if self.conn is not None:
                self.conn.close()
            c.setblocking(False)
            c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.conn = c
            self._pending_out.clear()
            return
        try:
            data = os.read(fd, 65536) if self.listen == "pty" else fd.recv(65536)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:      # pty: no host has the slave open right now
                return
            data = b""
        if not data:
            if self.listen != "pty":        # the client closed its socket: the controller stays up
                self.conn.close()
                self.conn = None
                self.sim.on_disconnect()
            return
        if self.latency_s:
            self._inbound.append((now + self.latency_s, data))
        else:
            self.sim.receive(data, now)

    def _queue_out(self, data: bytes) -> None:
        if self._data_fd() is not None and self._offline_until is None:
            self._pending_out += data       # lost while nobody is connected, like a real UART

    def _flush_out(self) -> None:
        fd = self._data_fd()
        if not self._pending_out or fd is None:
            return
        try:
            n = os.write(fd, self._pending_out) if self.listen == "pty" else fd.send(self._pending_out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._pending_out.clear()
            return
        del self._pending_out[:n]

    # ---- faults -------------------------------------------------------------------------------
    def _maybe_disconnect(self, now: float) -> None:
        f = self.sim.faults
        if self._offline_until is not None:
            if now >= self._offline_until:
                self._offline_until = None
                if self.listen == "pty":
                    self._open_pty()
                else:
                    self._open_listener()
            return
        if f.disconnect_after is None or self._disconnect_done or self.sim.stats.accepted < f.disconnect_after:
            return
        self._disconnect_done = True
        self.disconnects += 1
        self.sim.on_disconnect()
        self._inbound.clear()
        self._outbound.clear()
        self._pending_out.clear()
        if self.listen == "pty":
            if self.link:
                # unplugged: the symlink goes first, as udev removes /dev/serial/by-id/...; the
                # freed pty number may go to another process's pty, which the link must not reach
                self.link.unlink(missing_ok=True)
            self._close_pty()
        else:
            for s in (self.conn, self.lsock):
                if s is not None:
                    s.close()
            self.conn = self.lsock = None
        self._offline_until = now + f.disconnect_s
