"""A `tsrsim run` whose disk hangs: the fourth write to the log never returns (the process
prints "stalled" first). Run as ``python -c STALLED_RUN OUT.mcap``; ``python -c STALLED_RUN
OUT.mcap noop`` gives SIGINT a handler that does nothing (a host program's own) first."""

STALLED_RUN = """
import sys, threading
import tsrsim.io.log as L
real, calls = L._write, [0]
def write(f, data):
    calls[0] += 1
    if calls[0] > 3:  # the disk hangs
        print("stalled", flush=True)
        threading.Event().wait()
    real(f, data)
L._write = write
if sys.argv[2:] == ["noop"]:
    import signal
    signal.signal(signal.SIGINT, lambda signum, frame: None)
from tsrsim.cli import main
sys.exit(main(["run", "detumble", "--duration", "3000", "--out", sys.argv[1], "--quiet"]))
"""
