"""``python -m tsrsim`` and the installed ``tsrsim`` command (its entry point is :func:`main`
here, not ``tsrsim.cli.main``: an interrupt while the command line's modules are imported is
then reported like any other, exit 130 and one line)."""
import signal
import sys


def _interrupted(signum, frame):  # (until tsrsim.cli.main installs its own)
    raise KeyboardInterrupt


def main() -> None:
    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _interrupted)
    try:
        from tsrsim.cli import main as cli_main
    except KeyboardInterrupt:  # Ctrl-C / SIGTERM during the first imports: one line, exit 130
        print("tsrsim: interrupted", file=sys.stderr)
        sys.exit(130)
    except ImportError as exc:  # (the same inside a C extension's import)
        from tsrsim.errors import caused_by_interrupt  # (imported with the package already)

        if not caused_by_interrupt(exc):
            raise
        print("tsrsim: interrupted", file=sys.stderr)
        sys.exit(130)
    try:
        code = cli_main()
    except KeyboardInterrupt:  # (between the import and main's own handlers)
        print("tsrsim: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)


if __name__ == "__main__":
    main()
