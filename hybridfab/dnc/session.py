"""State shared by the streamer core and its protocol: the job, progress indices, counters."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal

from hybridfab.dnc.link import Link


class StreamAbort(Exception):
    """The job cannot go on; the message says why and what to do."""


@dataclass
class StreamConfig:
    """How to talk to the controller. Defaults suit a real Marlin/GRBL over USB; tests shorten times."""

    protocol: Literal["marlin", "grbl", "buffered"] = "marlin"
    baud: int = 115200
    rx_buffer_bytes: int = 128
    command_queue: int = 4
    checksum_every_line: bool = False  # the controller rejects un-numbered lines: prods are numbered too
    # Lost-ok prods numbered and checksummed too. An un-numbered M105 damaged on the wire runs as
    # another command, unchecked (M1, M10, M104, M125...: 64 % of single-byte damages in the
    # simulator); False sends the plain "M105" Marlin hosts use.
    numbered_prods: bool = True
    advanced_ok: bool | None = None    # None: detect from the first ok
    quiet_s: float = 2.5               # no ok/busy this long with lines in flight: prod (lost ok)
    sync_every_lines: int = 64         # plain ok: an M105 sync every this many lines (0: never)
    history_lines: int = 1000
    max_same_resend: int = 10          # the same line requested this often in a row: abort
    max_prods: int = 8                 # prods without any answer: abort
    settle_s: float = 0.5              # after opening / a reset: wait this long without input
    boot_wait_s: float = 8.0           # ... but no longer than this
    handshake_s: float = 1.0           # re-send the first M110 after this long without ok
    reconnect_max_s: float = 60.0      # give up reconnecting after this long
    checkpoint_every_s: float = 0.5
    drain_wait_s: float = 30.0         # at the end, wait this long for executed reports
    status_every_s: float = 0.2        # GRBL '?' polling
    grbl_line_numbers: bool = True     # send N words so GRBL reports Ln:
    # N of job line i is i + 1 + this: a run list numbers its programs' lines one after the other,
    # so that the Ln: GRBL keeps reporting from the program before is never read as this one's
    grbl_line_offset: int = 0
    grbl_axes: str = "XYZ"             # axis words the GRBL controller takes (GRBL 1.1: X Y Z only)
    queue_query: str = "M400"          # buffered protocol
    queue_reply: str = r"queue:(\d+)"
    queue_low: int = 8
    queue_size: int = 16
    poll_s: float = 0.005              # buffered: pause between queries while the queue is full

    @classmethod
    def from_machine(cls, dnc, **overrides) -> StreamConfig:
        """From a machine profile's ``[dnc]`` section (``hybridfab.machine.DNC``)."""
        kw = dict(protocol=dnc.protocol, baud=dnc.baud, rx_buffer_bytes=dnc.rx_buffer_bytes,
                  command_queue=dnc.command_queue, checksum_every_line=dnc.checksum_every_line,
                  queue_query=dnc.queue_query, queue_reply=dnc.queue_reply, queue_low=dnc.queue_low,
                  queue_size=dnc.queue_size)
        for name in ("advanced_ok", "quiet_s", "history_lines", "numbered_prods", "grbl_axes"):
            if getattr(dnc, name, None) is not None:
                kw[name] = getattr(dnc, name)
        kw.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**kw)


@dataclass
class StreamStats:
    lines: int = 0
    bytes_sent: int = 0
    resend_requests: int = 0
    stale_resends: int = 0
    resent_lines: int = 0
    errors: int = 0
    timeouts: int = 0          # prods after a quiet period (lost ok)
    syncs: int = 0             # periodic M105 syncs
    busy: int = 0
    reconnects: int = 0
    resets: int = 0
    ignored_lines: int = 0
    stale_replies: int = 0     # buffered: queue-length replies discarded (answers to older queries)
    wall_s: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


class Session:
    """What a protocol needs from the streamer: the job, the link and the progress indices.

    Indices are 0-based job lines. ``acked_index``: last line the controller acknowledged;
    ``executed_index``: last line it reported as executed (-1: none); ``executed_known``: the
    controller reports executed lines at all (our simulator, GRBL ``Ln:``).
    """

    def __init__(self, job: list[str], cfg: StreamConfig, link: Link,
                 log: Callable[[str], None] | None = None):
        self.job = job
        self.cfg = cfg
        self.link = link
        self.stats = StreamStats()
        self.log = log or (lambda msg: None)
        self.next_index = 0
        self.acked_index = -1
        self.executed_index = -1
        self.executed_known = False
        self.stopping = False
        self.clock = time.monotonic

    def send(self, data: bytes) -> None:
        self.stats.bytes_sent += len(data)
        self.link.write(data)

    def acked(self, index: int | None) -> None:
        if index is not None and index > self.acked_index:
            self.stats.lines += index - self.acked_index
            self.acked_index = index

    def executed(self, index: int | None) -> None:
        if index is not None:
            self.executed_known = True
            if index > self.executed_index:
                self.executed_index = index
