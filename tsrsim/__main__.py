"""``python -m tsrsim`` is the ``tsrsim`` command."""
import signal
import sys


def _interrupted(signum, frame):  # (until tsrsim.cli.main installs its own)
    raise KeyboardInterrupt


for _name in ("SIGTERM", "SIGHUP"):
    if hasattr(signal, _name):
        signal.signal(getattr(signal, _name), _interrupted)
try:
    from tsrsim.cli import main
except KeyboardInterrupt:  # Ctrl-C / SIGTERM during the first imports: one line, exit 130
    print("tsrsim: interrupted", file=sys.stderr)
    sys.exit(130)
except ImportError as _exc:  # (the same inside a C extension's import)
    _cause = _exc
    while _cause is not None and not isinstance(_cause, KeyboardInterrupt):
        _cause = _cause.__cause__ or _cause.__context__
    if _cause is None:
        raise
    print("tsrsim: interrupted", file=sys.stderr)
    sys.exit(130)

try:
    _code = main()
except KeyboardInterrupt:  # (between the import and main's own handlers)
    print("tsrsim: interrupted", file=sys.stderr)
    _code = 130
sys.exit(_code)
