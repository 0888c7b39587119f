"""``tsrsim`` command line: a thin shell over the library API.

Exit codes: 0 success; 1 a simulation failure (divergence; the log is finalised up to
that point); 2 bad input (scenario, controller, log) with one clear message;
130 interrupted (Ctrl-C / SIGTERM; the log is finalised).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import sys
from pathlib import Path

from tsrsim.errors import TsrsimError, caused_by_interrupt

EXIT_OK, EXIT_SIM, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own exit code is 2 as well; keep one line
        self.print_usage(sys.stderr)
        print(f"tsrsim: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def _default_log_path(sc) -> Path:
    from tsrsim.paths import scenario_output_path

    # a user's "file.py:Class" / "pkg.mod:Class": the class name only
    return scenario_output_path(f"{sc.name}_{sc.controller.name.rpartition(':')[2]}.mcap")


def _log_path(args, sc) -> Path:
    """Where the run's log goes: ``--out`` as given, else the scenario's ``log.path`` or the
    default name, under runs/ (refused if they leave it); never a scenario file of the run,
    never through a symbolic link, a directory or a device (docs/decisions/0301-output-files.md)."""
    from tsrsim.paths import check_output_target, scenario_output_path
    from tsrsim.scenario.loader import scenario_files

    if args.out:
        out = Path(args.out)
    elif sc.log.path:
        out = scenario_output_path(sc.log.path)
    else:
        out = _default_log_path(sc)
    check_output_target(out, inputs=scenario_files(args.scenario))
    return out


def _load(args):
    """The scenario of ``args``, its options applied in ``tsrsim.scenario.OPTION_ORDER``."""
    from tsrsim.scenario import load_scenario

    return load_scenario(args.scenario, list(args.set or []), controller=getattr(args, "controller", None),
                         duration=getattr(args, "duration", None))


def announce_compilation(stream) -> None:
    """Write one line to ``stream`` when numba starts compiling in this process (a first run
    after an install or an update compiles the laws' kernels for seconds: record 0421; later
    runs load them from the cache and say nothing)."""
    from numba.core import event

    class _Once(event.Listener):  # (stays registered: numba iterates its listeners as it calls them)
        said = False

        def on_start(self, ev):
            if self.said:
                return
            self.said = True
            print("tsrsim: compiling the numba kernels of this run (the first run after an install "
                  "or an update; cached for later runs)...", file=stream, flush=True)

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Once())


def _simulation(args, sc):
    """The scenario's Simulation. A ValueError while its model is built from a validated
    scenario (MuJoCo refusing an inertia, a singular mass matrix) is the scenario's: one line,
    exit 2 (docs/decisions/0303-physical-validation.md)."""
    from tsrsim.core.loop import Simulation
    from tsrsim.errors import ScenarioError

    if sys.stderr.isatty():  # (a terminal: say why the first run pauses; logs and pipes stay clean)
        announce_compilation(sys.stderr)
    try:
        return Simulation(sc)
    except ValueError as exc:
        raise ScenarioError(str(args.scenario), "", f"not a physical system: {_one_line(exc)}") from None


def _progress_bar(duration):
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=round(duration, 3), unit="sim s", file=sys.stderr, leave=False,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")

    def update(t, total):
        bar.n = round(min(t, total), 3)
        bar.refresh()

    return update, bar.close


def _controller_timeout() -> float | None:
    """A controller step's wall-time limit: TSRSIM_CONTROLLER_TIMEOUT_S, else the loop's."""
    from tsrsim.core import loop
    from tsrsim.core.watchdog import limit_from_env

    try:
        return limit_from_env(loop.Simulation.run.__kwdefaults__["controller_timeout_s"])
    except ValueError as exc:
        raise TsrsimError(str(exc)) from None


def _times(factor: float) -> str:
    """A real-time factor as the run line prints it: whole numbers from 10x, two significant
    digits below (a 0.1 s run's 0.13x, not 0x)."""
    return f"{factor:.0f}x" if factor >= 10 or factor != factor else f"{factor:.2g}x"


def cmd_run(args) -> int:
    from tsrsim.analysis.summary import format_table

    from tsrsim.paths import PARTIAL_SUFFIX

    sc = _load(args)
    out = _log_path(args, sc) if sc.log.enabled else None
    sim = _simulation(args, sc)
    video = None
    if getattr(args, "video", None):
        from tsrsim.render import LiveVideo

        from tsrsim.scenario.loader import scenario_files

        inputs = (*scenario_files(args.scenario), *((out,) if out is not None else ()))
        if out is not None and os.path.abspath(args.video) == os.path.abspath(out):
            from tsrsim.errors import OutputError

            raise OutputError(f"--video {args.video}: is the run's log (--out); give another name")
        video = LiveVideo(sim, args.video, fps=args.fps, size=args.size, inputs=inputs)
    progress, close = _progress_bar(sc.duration_s)
    try:
        result = sim.run(out, progress=progress, controller_timeout_s=_controller_timeout())
    finally:
        close()
        if video is not None:
            video.close()
    print(f"scenario {sc.name} | controller {sc.controller.name} | {result.status} at t = {result.t_end:.3f} s "
          f"| {result.n_control_steps} control steps in {result.wall_time_s:.2f} s wall "
          f"({_times(result.realtime_factor)} real time)")
    if video is not None:
        left_out = f" (without {', '.join(video.skipped_overlays)}: tsrsim render of the log draws them)" \
            if video.skipped_overlays else ""
        print(f"video: {video.out}, {video.frames} frames{left_out}")
    if result.status in ("diverged", "failed"):  # (first: a table of a diverged run cannot hide it)
        print(f"tsrsim: {result.error}", file=sys.stderr)
    if result.log_path is not None:
        partial = Path(str(result.log_path) + PARTIAL_SUFFIX)
        if partial.exists():  # the writer stalled: the log was not completed
            print(f"tsrsim: the log could not be completed (the disk stopped accepting writes); what "
                  f"reached it is in {partial}; {result.log_path} is unchanged", file=sys.stderr)
        else:
            print(f"log: {result.log_path}")
            if not args.quiet:
                try:
                    print(format_table(result.summary))
                except (TypeError, ValueError, KeyError, IndexError, OverflowError) as exc:
                    print(f"tsrsim: warning: no summary table ({type(exc).__name__}: "
                          f"{str(exc)[:100]}); 'tsrsim summary {result.log_path}' reads the log", file=sys.stderr)
    if result.status in ("diverged", "failed"):
        return EXIT_SIM
    if result.status == "interrupted":
        print(f"tsrsim: interrupted at t = {result.t_end:.3f} s; the log is complete up to there", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def cmd_summary(args) -> int:
    from tsrsim.analysis.summary import format_table, summarize

    metrics = summarize(args.log)
    print(json.dumps(metrics, indent=2) if args.json else format_table(metrics))
    return EXIT_OK


def cmd_replay(args) -> int:
    from tsrsim.analysis.replay import replay

    verify = args.verify or args.tolerance is not None
    rep = replay(args.log, tolerance=args.tolerance)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        where = f" ({rep['max_diff_state']} at t = {rep['max_diff_t_s']:.6g} s)" if rep["max_abs_state_diff"] else ""
        print(f"replayed {rep['scenario']} from {rep['log']}: {rep['steps_compared']} steps, "
              f"largest state difference {rep['max_abs_state_diff']:.3g}{where}; "
              f"model {'differs from' if rep['model_differences'] else 'matches'} the embedded scenario")
    for line in rep["model_differences"]:
        print(f"tsrsim: {'' if verify else 'warning: '}model: {line}", file=sys.stderr)
    if verify and rep["problems"]:
        for problem in rep["problems"]:
            print(f"tsrsim: verify failed: {problem}", file=sys.stderr)
        return EXIT_SIM
    if verify and not args.json:
        print(f"verified: the embedded scenario gives the embedded model; every state within {rep['tolerance']:g}")
    return EXIT_OK


def cmd_validate(args) -> int:
    if args.keys:
        from tsrsim import systems
        from tsrsim.scenario import Scenario
        from tsrsim.scenario.typed import describe

        rows = describe(Scenario)
        for name in systems.available():
            plugin = systems.get(name)
            rows.append((name, "mapping", None, f"{plugin.summary} (system {name} only)"))
            rows.extend(describe(plugin.config, name))
        for key, tp, default, doc in rows:
            print(f"{key:<42} {tp:<28} {default!s:<14} {doc}")
        return EXIT_OK
    if not args.scenario:
        raise TsrsimError("validate: give a SCENARIO (or --keys)")
    sc = _load(args)
    # Build the simulation too: controller params are validated by the controller, the
    # model by MuJoCo (what validate accepts, run can run).
    _simulation(args, sc)
    print(f"{args.scenario}: valid ({sc.system}, controller {sc.controller.name}, {sc.duration_s:g} s, "
          f"dt {sc.physics.timestep_s:g} s x {sc.substeps} per control period)")
    return EXIT_OK


def cmd_list(args) -> int:
    import controllers
    from tsrsim.paths import bundled_scenarios, models_dir
    from tsrsim.scenario import load_scenario

    print("scenarios:")
    for name, path in bundled_scenarios().items():
        try:
            desc = load_scenario(path).description
        except TsrsimError as exc:
            desc = f"(invalid: {exc})"
        print(f"  {name:<24} {desc}")
    from tsrsim import systems

    print("systems:")
    for name, summ in systems.available().items():
        print(f"  {name:<24} {summ}")
    print("controllers:")
    for c in controllers.describe():
        systems = "any system" if controllers.ANY_SYSTEM in c["systems"] else ", ".join(c["systems"])
        print(f"  {c['name']:<24} {c['summary']} [{systems}; {c['origin']}]")
    print("models:")
    for p in sorted(models_dir().glob("*/scene.xml")):
        print(f"  {p.parent.name:<24} {p}")
    return EXIT_OK


def _order_epilog() -> str:
    from tsrsim.scenario import OPTION_ORDER

    import textwrap

    items = [textwrap.fill(line, 88, initial_indent="  ", subsequent_indent="     ") for line in OPTION_ORDER.splitlines()]
    return "options apply in this order:\n" + "\n".join(items)


def _add_run(sub) -> None:
    r = sub.add_parser("run", help=COMMANDS["run"],
                       description="Run a scenario, log it to MCAP, print a summary.",
                       epilog=_order_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("scenario", help="scenario file or bundled name (tsrsim list)")
    r.add_argument("--out", help="MCAP log path (default runs/<scenario>_<controller>.mcap)")
    r.add_argument("--duration", type=float, help="simulated time, s")
    r.add_argument("--controller", help="controller name (tsrsim list), or your own: FILE.py:Class or "
                                        "package.module:Class (another law than the file's: the file's "
                                        "controller params are dropped; --set ones are kept)")
    r.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a scenario key (repeatable; applied last, in the order given)")
    r.add_argument("--quiet", action="store_true", help="no summary table")
    r.add_argument("--video", metavar="F.mp4", help="render a video as the run goes (.mp4, .gif or a directory "
                                                    "of PNG frames; off by default)")
    r.add_argument("--fps", type=float, default=30.0, help="with --video: frames per simulated second (default 30)")
    r.add_argument("--size", default="640x480", help="with --video: WIDTHxHEIGHT (default 640x480)")
    r.set_defaults(fn=cmd_run)


def _add_summary(sub) -> None:
    s = sub.add_parser("summary", help=COMMANDS["summary"])
    s.add_argument("log")
    s.add_argument("--json", action="store_true")
    s.set_defaults(fn=cmd_summary)


def _add_replay(sub) -> None:
    from tsrsim.analysis.replay import DEFAULT_TOLERANCE

    rp = sub.add_parser(
        "replay", help=COMMANDS["replay"],
        description="Re-simulate a log from its embedded scenario and model. --verify exits 1 if the "
                    "embedded scenario does not compile to the embedded model (the arrays that differ "
                    "are listed), if the replay has another number of steps, or if any replayed state "
                    "(q, qd) differs from the logged one by more than --tolerance (the largest "
                    "difference, its time and state are printed).")
    rp.add_argument("log")
    rp.add_argument("--verify", action="store_true",
                    help="check the model and the states; exit 1 on any difference beyond --tolerance")
    rp.add_argument("--tolerance", type=float, default=None,
                    help=f"largest accepted |replayed - logged| state, in the state's units (default "
                         f"{DEFAULT_TOLERANCE:g}: a replay on the same build is bit-exact; implies --verify)")
    rp.add_argument("--json", action="store_true")
    rp.set_defaults(fn=cmd_replay)


def _add_validate(sub) -> None:
    v = sub.add_parser("validate", help=COMMANDS["validate"],
                       description="Check a scenario (and its controller params).",
                       epilog=_order_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("scenario", nargs="?")
    v.add_argument("--set", action="append", metavar="KEY=VALUE", help="as for run")
    v.add_argument("--controller", help="as for run")
    v.add_argument("--duration", type=float, help="as for run")
    v.add_argument("--keys", action="store_true", help="list every scenario key with type, default and doc")
    v.set_defaults(fn=cmd_validate)


def _add_list(sub) -> None:
    ls = sub.add_parser("list", help=COMMANDS["list"])
    ls.set_defaults(fn=cmd_list)


def _plugin(module: str):
    """``add_cli`` of a module that defines its own command (plot, compare, results)."""
    def add(sub) -> None:
        import importlib

        importlib.import_module(module).add_cli(sub)
    return add


#: Every command and its one-line help, in the order ``tsrsim --help`` lists them. The help
#: of a plugin command is its module's own (tests/test_api.py checks they agree).
COMMANDS = {
    "run": "run a scenario, log it to MCAP, print a summary",
    "summary": "metrics recomputed from a log",
    "replay": "re-simulate a log from what it embeds",
    "validate": "check a scenario (and its controller params)",
    "list": "bundled scenarios, controllers and models",
    "plot": "figures (PNG, SVG or PDF) of one log, or of several logs overlaid",
    "compare": "run variants of a scenario and compare their metrics",
    "results": "run a publication's reproduction matrix and write docs/results.md",
    "render": "a video (MP4, GIF or PNG frames) of a logged run",
    "campaign": "Monte Carlo dispersions and sweeps of a scenario, on a process pool or on Ray",
}
_BUILDERS = {"run": _add_run, "summary": _add_summary, "replay": _add_replay, "validate": _add_validate,
             "list": _add_list, "plot": _plugin("tsrsim.analysis.plotting"), "compare": _plugin("tsrsim.analysis.compare"),
             "results": _plugin("tsrsim.analysis.results"), "render": _plugin("tsrsim.render"),
             "campaign": _plugin("tsrsim.campaign.cli")}


def _command_of(argv) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not an option), or None."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser, with ``command``'s arguments (its module imported only then) and every
    other command as a name with its help (``tsrsim --help`` lists them all). ``command``
    None: every command in full."""
    from tsrsim import __version__

    p = _Parser(prog="tsrsim", description="MuJoCo testbed for space-robot capture and detumble control")
    p.add_argument("--version", action="version", version=f"tsrsim {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    full = COMMANDS if command is None else (command,)
    for name, help_ in COMMANDS.items():
        if name in full:
            _BUILDERS[name](sub)
        else:
            sub.add_parser(name, help=help_, add_help=False)
    return p


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings (e.g. a T_d the torque limits cannot meet) as one line, without the source."""
    print(f"tsrsim: warning: {message}", file=sys.stderr if file is None else file)


#: Commands that read a log given on the command line: an exception while they interpret
#: its content is a bad log (exit 2, one line), not a traceback.
_LOG_READERS = ("summary", "plot", "replay")


#: The interrupts this process's command has received (main's handlers; a log writer's
#: handler chains to them): an error while one is seen is reported as the interrupt, since
#: C extensions may turn the KeyboardInterrupt raised inside them into their own error.
SIGNALS_SEEN: list[int] = []


def _interrupted() -> int:
    """The interrupt's one line; its exit code."""
    print("tsrsim: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def _on_sigint(signum, frame):
    SIGNALS_SEEN.append(signum)
    raise KeyboardInterrupt


class _Interrupted(KeyboardInterrupt):
    """SIGTERM / SIGHUP outside a run (start-up, a summary): ends the command like Ctrl-C."""


def _interrupt_handlers():
    """SIGTERM and SIGHUP raise :class:`_Interrupted` once (a burst of signals gives one
    message and exit 130, not a traceback or exit 143); the previous handlers are returned.
    A run's own handlers (tsrsim.io.log) take over while it writes a log."""
    import signal

    fired = []

    def handler(signum, frame):
        SIGNALS_SEEN.append(signum)
        if fired:
            return  # already stopping
        fired.append(signum)
        raise _Interrupted

    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, handler)
    return previous


def _one_line(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def main(argv=None) -> int:
    import threading

    import signal

    main_thread = threading.current_thread() is threading.main_thread()
    if argv is None:  # the process's own command: the collector seldom during start-up's imports
        # (numba's ~1e6 objects made each full collection cost; measured: -10 % CPU of a short
        # run, as with the collector off; docs/decisions/0418-collector-in-the-cli.md)
        gc.set_threshold(20_000, 20, 100)
    SIGNALS_SEEN.clear()
    sigint_before = signal.getsignal(signal.SIGINT) if main_thread else None
    if main_thread and sigint_before is signal.default_int_handler:  # (not an ignored SIGINT: `cmd &`)
        signal.signal(signal.SIGINT, _on_sigint)
    previous = _interrupt_handlers() if main_thread else {}
    code = None
    swallowed = []  # an interrupt that arrived inside a finaliser (Python prints and drops it)
    hook = sys.unraisablehook

    def unraisable(info):
        if isinstance(info.exc_value, KeyboardInterrupt):
            swallowed.append(info.exc_value)
        else:
            hook(info)

    sys.unraisablehook = unraisable
    def dropped() -> int:  # signals a log writer held during its close and dropped (tsrsim.io.log)
        log_module = sys.modules.get("tsrsim.io.log")
        return len(log_module.DROPPED_SIGNALS) if log_module is not None else 0

    late = []  # signals after the command's work, while its exit code is decided

    def mark(signum, frame):
        late.append(signum)

    dropped_before = dropped()
    try:
        try:
            code = _main(argv)
            if main_thread:  # the work is done: from the first of these calls on, an interrupt only marks it
                for sig in (signal.SIGINT, *previous):
                    signal.signal(sig, mark)
        except KeyboardInterrupt:  # (arrived between _main's handlers and here)
            code = None
        if code is None or (code == EXIT_OK and (swallowed or late or dropped() > dropped_before)):
            code = _interrupted()
    finally:
        # The process's own command, ended: later signals are ignored (the code is decided; a
        # default action now would turn exit 130 into 143 or a traceback, and the interpreter's
        # finalisation puts SIG_DFL back under a Python handler: a Ctrl-C there was exit -2).
        # Called with argv (in-process), the caller's handlers are put back. An interrupt
        # while they are put back is dropped (once ending, the code is decided).
        ending = argv is None
        if ending:  # the interpreter's exit collects every object left (numba's, MuJoCo's): ~0.2-0.6 s
            gc.freeze()  # of CPU for nothing; frozen objects are skipped by it (files and the log are
            # closed by now; atexit handlers still run)
        try:
            sys.unraisablehook = hook
            for sig, handler in previous.items():
                signal.signal(sig, signal.SIG_IGN if ending else (signal.SIG_DFL if handler is None else handler))
            if main_thread:
                signal.signal(signal.SIGINT, signal.SIG_IGN if ending else
                              (signal.SIG_DFL if sigint_before is None else sigint_before))
        except KeyboardInterrupt:
            pass
    if code == EXIT_OK and late:  # (marked while the handlers were put back)
        code = _interrupted()
    return code


def _main(argv) -> int:
    command = None
    try:
        import warnings

        warnings.showwarning = _one_line_warning
        own, argv = argv is None, sys.argv[1:] if argv is None else list(argv)
        command = _command_of(argv)
        # MuJoCo picks its OpenGL backend at import: none for a command of this process that never renders,
        # else headless EGL (docs/decisions/0281-opengl-backend.md)
        no_gl = own and "MUJOCO_GL" not in os.environ and command in COMMANDS and command != "render"
        os.environ.setdefault("MUJOCO_GL", "disable" if no_gl else "egl")
        parser = build_parser(command if command in COMMANDS else "")
        args = parser.parse_args(argv)
        if no_gl and getattr(args, "video", None):  # run --video (its parser imports no mujoco)
            os.environ["MUJOCO_GL"] = "egl"
        return int(args.fn(args) or 0)
    except TsrsimError as exc:
        # A C extension may turn the interrupt into its own error (a pybind11 call's "incompatible
        # function arguments", then a bad scenario key): reported as the interrupt it was.
        if SIGNALS_SEEN and exc.exit_code != EXIT_INTERRUPTED:
            return _interrupted()
        print(f"tsrsim: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return _interrupted()
    except ImportError as exc:  # Ctrl-C inside a C extension's import arrives as its ImportError
        if not (SIGNALS_SEEN or caused_by_interrupt(exc)):  # (numba's init replaces the cause)
            raise
        return _interrupted()
    except BrokenPipeError:
        return EXIT_OK
    except SystemExit as exc:
        if isinstance(exc.code, int) and exc.code > 128:  # a Terminated from a run's handler
            return _interrupted()
        raise
    except OSError as exc:  # a path the OS refuses (an output folder on a read-only disk, ...)
        if SIGNALS_SEEN:
            return _interrupted()
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"tsrsim: {where}{exc.strerror or _one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if SIGNALS_SEEN:
            return _interrupted()
        if command not in _LOG_READERS:
            raise
        logs = [a for a in (argv or []) if a.endswith(".mcap")]
        print(f"tsrsim: {', '.join(logs) or 'log'}: content not as a tsrsim log has it "
              f"({type(exc).__name__}: {_one_line(exc)[:150]})", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
