"""The serial link: any pyserial URL or device, read as lines, reopened after a disconnect."""

from __future__ import annotations

import select
import socket
import time

import serial


class LinkLost(Exception):
    """The port went away (USB unplugged, socket closed, pty hung up)."""


class PortUnavailable(LinkLost):
    """The port could not be opened (no such device, connection refused).

    reason : the system's short reason ("No such file or directory", "Connection refused")
    """

    def __init__(self, url: str, reason: str):
        super().__init__(f"cannot open {url}: {reason}")
        self.url = url
        self.reason = reason


def _reason(exc: BaseException) -> str:
    """The innermost system reason of a pyserial error (it nests ``[Errno 2] ...`` twice)."""
    for e in (getattr(exc, "__context__", None), exc):
        if getattr(e, "strerror", None):
            return e.strerror
    return str(exc)


class Link:
    """Lines in, bytes out, over ``serial.serial_for_url`` (a device path, ``socket://``, ``loop://``).

    Reads never wait longer than ``poll_s``; when the port has a file descriptor the wait is a
    ``select`` on it, so a reply is seen as soon as it arrives whatever the transport.
    """

    def __init__(self, url: str, baud: int = 115200, *, poll_s: float = 0.005):
        self.url = url
        self.baud = baud
        self.poll_s = poll_s
        self.ser = None
        self._buf = bytearray()
        self.bytes_out = 0
        self.bytes_in = 0

    def open(self) -> None:
        try:
            self.ser = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0, write_timeout=5,
                                             do_not_open=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortUnavailable(self.url, _reason(exc)) from None
        self._buf.clear()
        sock = getattr(self.ser, "_socket", None)
        if sock is not None:
            # pyserial leaves Nagle on: small lines would wait for the peer's delayed ack (~40 ms)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._fd = self.ser.fileno()
        except Exception:  # loop:// and other handlers without a descriptor
            self._fd = None

    def close(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except Exception:
                pass
        self.ser = None

    def write(self, data: bytes) -> None:
        if self.ser is None:
            raise LinkLost("port not open")
        try:
            self.ser.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from None
        self.bytes_out += len(data)

    def read_lines(self, wait_s: float | None = None) -> list[str]:
        """Complete lines received so far (decoded leniently), waiting up to ``wait_s`` for data."""
        if self.ser is None:
            raise LinkLost("port not open")
        wait = self.poll_s if wait_s is None else wait_s
        try:
            if self._fd is not None:
                r, _, _ = select.select([self._fd], [], [], wait)
                data = self.ser.read(65536) if r else b""
                if r and not data and self.url.startswith("/"):
                    raise LinkLost("device reports readiness to read but returned no data")
            else:
                n = self.ser.in_waiting
                if not n:
                    time.sleep(wait)
                    n = self.ser.in_waiting
                data = self.ser.read(n) if n else b""
        except (serial.SerialException, OSError) as exc:
            raise LinkLost(str(exc)) from None
        if not data:
            return []
        self.bytes_in += len(data)
        self._buf += data
        if b"\n" not in data and b"\r" not in data:
            return []
        parts = self._buf.replace(b"\r", b"\n").split(b"\n")
        self._buf = bytearray(parts.pop())
        return [p.decode("utf-8", "replace") for p in parts if p]
