"""The ``gcal`` command line (every command and flag: docs/cli.md), a thin layer over :mod:`gcal.api`.

Every command works in the same order: parse and check every option, read
and check every input file, check every output location (writable, and not
an input or another output), and only then compute. Outputs are collected in
one :class:`gcal.io.files.OutputUnit` and committed together before the long
tables are printed, so a closed stdout (``| head``) loses nothing.
Before it reads anything, a command finishes the commits that a killed gcal
run left in the directories it reads or writes (:mod:`gcal.cli.recovery`).
Bad input is one line on stderr and exit status 2, with nothing written;
Ctrl-C is one line and status 130, SIGTERM one line and status 143.
"""
import os
import signal
import sys


def _interrupted_while_starting(signum, frame):
    os.write(2, b"gcal: interrupted\n")
    os._exit(130)


# Ctrl-C while the libraries below load (a second or so): one line and status 130, no traceback. A
# KeyboardInterrupt raised inside an import may surface as another error (an extension's ImportError,
# a RuntimeError from __set_name__), so the signal is handled here, not caught. Restored at the end of
# this module; main() handles Ctrl-C from then on.
_SIGINT_BEFORE = None
if signal.getsignal(signal.SIGINT) is signal.default_int_handler:     # not if SIGINT is ignored (nohup)
    try:
        _SIGINT_BEFORE = signal.signal(signal.SIGINT, _interrupted_while_starting)
    except ValueError:                                                # imported outside the main thread
        pass

import warnings  # noqa: E402

import numpy as np  # noqa: E402

from gcal.cli.common import BYTES_PER_CONFIGURATION, MAX_TRIALS  # noqa: E402,F401 (limits named in docs/bad-input.md)
from gcal.cli.parser import build_parser, parse_args  # noqa: E402
from gcal.cli.recovery import recover_before_reading  # noqa: E402
from gcal.errors import GcalInputError  # noqa: E402
from gcal.io.signals import (EXIT_STATUS, MESSAGE, Terminated, exit_by_signal, exit_process,  # noqa: E402
                              handling_termination)

# The commands: ``gcal <name>`` runs ``cmd_<name>`` of this module (looked up when it runs, gcal.cli.parser),
# imported from its own module on first use, so that a command loads no other command's modules.
_COMMANDS = {**dict.fromkeys(("cmd_calibrate", "cmd_export"), "gcal.cli.calibration"),
             **dict.fromkeys(("cmd_identify", "cmd_paper", "cmd_plan"), "gcal.cli.design"),
             **dict.fromkeys(("cmd_montecarlo", "cmd_simulate"), "gcal.cli.simulation"),
             "cmd_import": "gcal.cli.importing"}
__all__ = ["main", "run", "build_parser", "parse_args", "cmd_identify", "cmd_simulate", "cmd_calibrate", "cmd_montecarlo",
           "cmd_plan", "cmd_paper", "cmd_export", "cmd_import"]


def __getattr__(name):
    if name in _COMMANDS:
        import importlib
        return getattr(importlib.import_module(_COMMANDS[name]), name)
    raise AttributeError(f"module 'gcal.cli' has no attribute {name!r}")


def _signal_behind(exc: BaseException | None):
    """SIGINT or SIGTERM if ``exc`` is, or was raised while handling, a KeyboardInterrupt or Terminated; else None.

    Ctrl-C during an import inside a command can surface as another error: an extension module's
    ``ImportError: initialization failed``, or a ``RuntimeError`` from ``__set_name__``.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return signal.SIGINT
        if isinstance(exc, Terminated):
            return signal.SIGTERM
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


class _PipeSafeStdout:
    """stdout that turns a closed pipe (``gcal … | head``) into a quiet end of output, not a traceback."""

    def __init__(self, stream):
        self._stream, self.closed_pipe = stream, False

    def write(self, text):
        if not self.closed_pipe:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._pipe_closed()
        return len(text)

    def flush(self):
        if not self.closed_pipe:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._pipe_closed()

    def _pipe_closed(self):
        self.closed_pipe = True
        try:      # the interpreter flushes stdout at exit: give it somewhere harmless to write
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError, AttributeError):
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _error(message: str, code: int) -> int:
    try:
        print("gcal: error: " + " ".join(str(message).split()), file=sys.stderr)
    except (BrokenPipeError, OSError):
        pass
    return code


def _interrupted(signum=signal.SIGINT) -> int:
    try:
        print(MESSAGE[signum], file=sys.stderr)
    except (BrokenPipeError, OSError):
        pass
    return EXIT_STATUS[signum]


def _load_libraries(args) -> None:
    """Import what the command computes with (and draws with) as the start-up does: Ctrl-C there is one line, 130.

    These imports (GTSAM's and scipy's extension modules, matplotlib) take a second or more; a
    KeyboardInterrupt raised inside them may surface as another error or leave an extension half
    initialised, so the signal is handled as at start-up rather than caught.
    """
    import importlib
    names = ["gcal.api"] + (["gcal.report.paper_report", "gcal.report.plots"] if getattr(args, "plots", None) or args.command == "paper"
                            else [])
    import threading
    handled = (signal.getsignal(signal.SIGINT) is signal.default_int_handler
               and threading.current_thread() is threading.main_thread())      # main() called from a thread: as is
    before = signal.signal(signal.SIGINT, _interrupted_while_starting) if handled else None
    try:
        for name in names:
            importlib.import_module(name)
    finally:
        if handled:
            signal.signal(signal.SIGINT, before)


def run() -> None:
    """The ``gcal`` program: :func:`main`, then the end of the process (a signal there too is one line, 130/143)."""
    try:
        code = main(then_exit=True)
    except KeyboardInterrupt:           # a Ctrl-C after main's own handling of it, before the exit's
        exit_by_signal(signal.SIGINT)
    exit_process(code)


def main(argv=None, *, then_exit: bool = False) -> int:
    """Run one ``gcal`` command; returns the exit status (0, 2 bad input, 3 untrusted result, 130 Ctrl-C,
    143 SIGTERM). ``then_exit``: the process ends right after (:func:`run`)."""
    with handling_termination(then_exit):
        return _main(argv)


def _main(argv) -> int:
    stdout = sys.stdout
    sys.stdout = _PipeSafeStdout(stdout)
    try:
        # Floating-point trouble inside gcal's numerics is an error, never a RuntimeWarning on stderr
        # (underflow to zero is a correct IEEE result, not a failure); so are numpy's other runtime
        # warnings ("Mean of empty slice").
        with np.errstate(divide="raise", over="raise", invalid="raise", under="ignore"), \
                warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            args = parse_args(argv)
            if args.command is None:      # bare `gcal`: the help, as a request for it
                build_parser().print_help()
                code = 0
            else:
                recover_before_reading(args)
                _load_libraries(args)
                code = args.run(args)
        sys.stdout.flush()
        return code
    except GcalInputError as exc:
        return _error(exc, 2)
    except (FloatingPointError, RuntimeWarning) as exc:
        return _error(f"the computation produced a non-finite number ({exc}); nothing was written", 3)
    except MemoryError:
        return _error("out of memory; nothing was written (use fewer configurations)", 2)
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}; nothing was written", 2)
    except KeyboardInterrupt:
        return _interrupted()
    except Terminated:
        return _interrupted(signal.SIGTERM)
    except Exception as exc:
        signum = _signal_behind(exc)
        if signum is not None:
            return _interrupted(signum)
        raise
    finally:
        sys.stdout = stdout


if _SIGINT_BEFORE is not None:
    signal.signal(signal.SIGINT, _SIGINT_BEFORE)
