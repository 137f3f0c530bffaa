"""A Dask scheduler's address and the time it has to answer: connecting never hangs.

``distributed.Client(address, timeout=…)`` alone does not bound every step:
against a socket that accepts and never answers, or a frozen (SIGSTOPped)
scheduler, it was seen not to return in 200 s, and a peer that speaks
another protocol (an HTTP server) has its first bytes read as a frame length
("out of memory"). So :func:`connect` first probes the scheduler itself,
with one deadline for all of it: the TCP connection, then the handshake
that a Dask server sends as soon as it accepts a connection (an 8-byte
length, then msgpack frames holding a dict with ``compression`` and
``python``). Only a peer that sent that handshake is handed to
``distributed.Client``, which runs in a thread of its own and must be
connected (its first request answered) before the same deadline.
"""
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass

from gcal.errors import GcalInputError

from gcal.planning.scheduler_timeout import DEFAULT_TIMEOUT, MAX_TIMEOUT  # noqa: F401 (used here, set there)
_ADDRESS = re.compile(r"^tcp://([^\s/:]+):(\d{1,5})$")
_MAX_HANDSHAKE_BYTES = 1 << 16     # a handshake is some 60 bytes


@dataclass(frozen=True)
class Scheduler:
    """Where a Dask scheduler listens, and how long connecting to it may take."""
    address: str                  # tcp://HOST:PORT
    timeout: float = DEFAULT_TIMEOUT   # seconds for the connection, the handshake and the first response

    @property
    def host_port(self) -> tuple[str, int]:
        host, port = _ADDRESS.match(self.address).groups()
        return host, int(port)

    def no_answer(self) -> GcalInputError:
        return GcalInputError(f"--scheduler: no Dask scheduler answered at {self.address} within {self.timeout:g} s "
                              "(--scheduler-timeout)")

    def not_dask(self, answer: bytes) -> GcalInputError:
        shown = answer[:24].decode("ascii", "backslashreplace").encode("unicode_escape").decode("ascii")
        return GcalInputError(f"--scheduler: {self.address} is not a Dask scheduler (it answered {shown!r})")


def check_scheduler(address, timeout=DEFAULT_TIMEOUT):
    """``None``, or a :class:`Scheduler` for a ``tcp://HOST:PORT`` address (a Scheduler passes unchanged).

    Raises GcalInputError for another address or a timeout that is not a
    number of seconds in (0, 86400].
    """
    if address is None or isinstance(address, Scheduler):
        return address
    match = _ADDRESS.match(address) if isinstance(address, str) else None
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise GcalInputError(f"--scheduler must be tcp://HOST:PORT, got {address!r}")
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout <= MAX_TIMEOUT:
        raise GcalInputError(f"--scheduler-timeout must be a number of seconds in (0, {MAX_TIMEOUT:g}], got {timeout!r}")
    return Scheduler(address, float(timeout))


def probe(scheduler: Scheduler, deadline: float | None = None) -> None:
    """Connect to ``scheduler`` and read its handshake before ``deadline`` (``time.monotonic()``), then close.

    Raises GcalInputError: nothing listens, no answer in time, or the answer
    is not a Dask handshake.
    """
    deadline = time.monotonic() + scheduler.timeout if deadline is None else deadline
    try:
        sock = socket.create_connection(scheduler.host_port, timeout=max(deadline - time.monotonic(), 1e-3))
    except (socket.timeout, TimeoutError):
        raise scheduler.no_answer() from None
    except OSError as exc:
        raise GcalInputError(f"--scheduler {scheduler.address}: cannot connect ({exc.strerror or exc})") from None
    with sock:
        header = _read(sock, 8, deadline, scheduler)
        (size,) = struct.unpack("<Q", header)
        if not 16 <= size <= _MAX_HANDSHAKE_BYTES:
            raise scheduler.not_dask(header)
        body = _read(sock, size, deadline, scheduler)
        if not _is_handshake(body):
            raise scheduler.not_dask(header + body)


def _read(sock, n: int, deadline: float, scheduler: Scheduler) -> bytes:
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise scheduler.no_answer()
        sock.settimeout(left)
        try:
            chunk = sock.recv(n - len(data))
        except (socket.timeout, TimeoutError):
            raise scheduler.no_answer() from None
        except OSError as exc:
            raise GcalInputError(f"--scheduler {scheduler.address}: the connection failed "
                                 f"({exc.strerror or exc})") from None
        if not chunk:
            raise scheduler.not_dask(data) if data else GcalInputError(
                f"--scheduler: {scheduler.address} closed the connection without a word: not a Dask scheduler")
        data += chunk
    return data


def _is_handshake(body: bytes) -> bool:
    """Whether ``body`` is the frames of a Dask handshake message (a dict with ``compression`` and ``python``)."""
    try:
        from distributed.protocol import loads
        from distributed.protocol.utils import unpack_frames
        (count,) = struct.unpack_from("<Q", body)
        if not 1 <= count <= 16:
            return False
        message = loads([bytes(f) for f in unpack_frames(body)], deserialize=False)
    except Exception:           # noqa: BLE001 (any failure to decode means: not a Dask handshake)
        return False
    return isinstance(message, dict) and "compression" in message and "python" in message


def connect(scheduler: Scheduler):
    """A ``distributed.Client`` connected to ``scheduler`` within its timeout; GcalInputError otherwise."""
    try:
        from distributed import Client
    except ImportError:
        raise GcalInputError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    deadline = time.monotonic() + scheduler.timeout
    probe(scheduler, deadline)
    outcome = {}

    def make_client():
        try:
            outcome["client"] = Client(scheduler.address, timeout=max(deadline - time.monotonic(), 1.0))
        except BaseException as exc:        # noqa: BLE001 (handed to the caller's thread)
            outcome["error"] = exc

    thread = threading.Thread(target=make_client, name="gcal-dask-connect", daemon=True)
    thread.start()
    thread.join(max(deadline - time.monotonic(), 0.0))
    if thread.is_alive() or "error" in outcome and isinstance(outcome["error"], (TimeoutError, OSError)):
        raise scheduler.no_answer()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["client"]
