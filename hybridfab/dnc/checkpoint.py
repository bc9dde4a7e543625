"""A small JSON file recording how far a job got, so that ``--resume`` works after the host restarts.

``executed`` is the last job line (0-based) the controller reported executed, ``acked`` the last
it acknowledged. ``exact`` says the resume point ``executed + 1`` is certain: the job stopped
cleanly, or the controller reset and reported every executed line. A checkpoint written while
the job was running (the host crashed) is not exact: lines after ``executed`` may have run.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from hybridfab.errors import UserError


def job_digest(lines: list[str]) -> str:
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def save_atomic(record, path: Path) -> None:
    """Write a checkpoint dataclass as JSON, stamped with the time, through a temporary file and
    a rename: a crash mid-write leaves the previous checkpoint, never half of one."""
    record.time = time.time()
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(asdict(record), indent=1))
    os.replace(tmp, path)


@dataclass
class Checkpoint:
    job: str
    digest: str
    lines: int
    executed: int = -1
    acked: int = -1
    exact: bool = True
    state: str = "running"      # running, completed, stopped, reset, failed
    message: str = ""
    time: float = 0.0

    def save(self, path: Path) -> None:
        save_atomic(self, path)

    @classmethod
    def load(cls, path: Path) -> Checkpoint:
        try:
            data = json.loads(Path(path).read_text())
            return cls(**data)
        except FileNotFoundError:
            raise UserError(f"no checkpoint {str(path)!r}: nothing to resume (run without --resume)") from None
        except (ValueError, TypeError) as exc:
            raise UserError(f"checkpoint {str(path)!r} is unreadable ({exc}); delete it or give --from-line") from None


def default_path(gcode: str | Path) -> Path:
    p = Path(gcode)
    return p.with_name(p.name + ".dnc.json")
