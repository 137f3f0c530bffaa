"""SIGINT and SIGTERM in a gcal run: held during the renames of a commit, one line and 130 / 143 otherwise.

A signal whose disposition is the default (SIGTERM's: end the process) is
delivered by the kernel to any thread that does not block it, and BLAS,
tqdm or Dask threads block nothing; blocking it in the main thread alone
therefore does not hold it. A Python handler, in contrast, is process-wide:
whichever thread the kernel picks, the C-level handler only records the
signal and Python runs the handler in the main thread. So :func:`held`
installs a handler that records the signal for the few renames of a commit
and raises it again after them; :func:`handling_termination` turns SIGTERM
into :class:`Terminated` for a whole command; :func:`exit_process` ends the
process so that a signal during the interpreter's exit is still one line
and status 130 or 143, never death by the signal.
"""
import atexit
import os
import signal
import sys
import threading
from contextlib import contextmanager

HELD = (signal.SIGINT, signal.SIGTERM)
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}            # 128 + the signal's number
MESSAGE = {signal.SIGINT: "gcal: interrupted", signal.SIGTERM: "gcal: terminated"}


class Terminated(BaseException):
    """SIGTERM reached a gcal command (like KeyboardInterrupt for SIGINT): exit status 143."""


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def held():
    """SIGINT and SIGTERM recorded, not acted on, inside the block; raised again, in this thread, after it."""
    if not _in_main_thread():             # handlers can only be set from the main thread: block here at least
        before = signal.pthread_sigmask(signal.SIG_BLOCK, HELD)
        try:
            yield
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, before)
        return
    pending = []
    before = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in HELD}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


def _raise_terminated(signum, frame):
    if os.getpid() != _OWNER[0]:          # a forked worker: die by the signal, as it would without gcal
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        return
    raise Terminated()


_OWNER = [0]


@contextmanager
def handling_termination():
    """SIGTERM raises :class:`Terminated` in the main thread inside the block (nothing changes elsewhere)."""
    if not _in_main_thread() or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return
    _OWNER[0] = os.getpid()
    before = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def _exit_by(signum, frame):
    os.write(2, (MESSAGE[signum] + "\n").encode())
    os._exit(EXIT_STATUS[signum])


def exit_process(code: int) -> None:
    """End the process with ``code``: flush, run the exit handlers, and leave with no interpreter teardown.

    From here on SIGINT and SIGTERM print one line and exit 130 or 143. The
    interpreter's own teardown would put the default dispositions back before
    it ends, so a Ctrl-C then would kill the process by the signal.
    """
    for s in HELD:
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _exit_by)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    try:
        atexit._run_exitfuncs()
    finally:
        os._exit(code)
