"""DNC: stream G-code to a controller over serial with flow control and recovery.

``stream_job(lines, port, StreamConfig(...))`` streams; ``ControllerSim`` + ``SimServer`` are a
simulated controller (Marlin rules, GRBL, the thesis' buffered scheme) with fault injection.
"""

from hybridfab.dnc.framing import checksum, frame_marlin, job_lines, load_job
from hybridfab.dnc.session import StreamAbort, StreamConfig, StreamStats
from hybridfab.dnc.sim_server import SimServer
from hybridfab.dnc.simulator import ControllerSim, Faults, SimConfig, executed_job_lines
from hybridfab.dnc.stream import Streamer, StreamResult, stream_job

__all__ = ["checksum", "frame_marlin", "job_lines", "load_job", "StreamAbort", "StreamConfig", "StreamStats",
           "SimServer", "ControllerSim", "Faults", "SimConfig", "executed_job_lines", "StreamResult",
           "Streamer", "stream_job"]
