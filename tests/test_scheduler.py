"""Connecting to a Dask scheduler takes at most --scheduler-timeout, whatever listens at the address (loopback only).

Three peers that are not a working scheduler: a socket that accepts and
never answers, one that answers HTTP, and a real ``dask scheduler`` stopped
with SIGSTOP. Each must be one line and exit status 2 within the timeout
plus 5 s (the start of the command included).
"""
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gcal.errors import GcalInputError
from gcal.planning.scheduler import Scheduler, check_scheduler, probe

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 3.0


class _Peer:
    """A TCP server on 127.0.0.1 that accepts connections and, per connection, sends ``answer`` (or nothing)."""

    def __init__(self, answer: bytes | None):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port, self._answer, self._conns = self.sock.getsockname()[1], answer, []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self._conns.append(conn)
            if self._answer is not None:
                conn.sendall(self._answer)

    def close(self):
        for c in self._conns:
            c.close()
        self.sock.close()

    @property
    def address(self):
        return f"tcp://127.0.0.1:{self.port}"


@pytest.fixture
def silent():
    peer = _Peer(None)
    yield peer
    peer.close()


@pytest.fixture
def http():
    peer = _Peer(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n" * 4)
    yield peer
    peer.close()


def _free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return s.getsockname()[1]


@pytest.fixture
def stopped_scheduler(tmp_path):
    """A real ``dask scheduler`` on loopback, answering at first, then frozen with SIGSTOP."""
    pytest.importorskip("distributed")
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                             "--port", str(port), "--no-dashboard", "--no-show"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    scheduler = Scheduler(f"tcp://127.0.0.1:{port}", 30.0)
    deadline = time.monotonic() + 60
    while True:                               # wait until it answers a handshake
        try:
            probe(scheduler)
            break
        except GcalInputError:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
    os.kill(proc.pid, signal.SIGSTOP)
    yield scheduler.address
    os.kill(proc.pid, signal.SIGCONT)
    proc.terminate()
    proc.wait(timeout=30)


def _gcal(*argv, timeout=60):
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "gcal", *argv], capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"})
    return proc, time.monotonic() - start


@pytest.mark.parametrize("peer", ["silent", "http", "stopped_scheduler"])
def test_plan_against_a_peer_that_is_no_working_scheduler_exits_2_within_the_timeout(peer, request, tmp_path):
    fixture = request.getfixturevalue(peer)
    address = fixture if isinstance(fixture, str) else fixture.address
    proc, seconds = _gcal("plan", "--method", "position", "--configs", "10", "--pool", "200",
                          "--out", str(tmp_path / "plan.csv"), "--scheduler", address,
                          "--scheduler-timeout", str(TIMEOUT))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    expected = (f"{address} is not a Dask scheduler" if peer == "http"
                else f"no Dask scheduler answered at {address} within {TIMEOUT:g} s")
    assert expected in lines[0] and "memory" not in lines[0]
    assert seconds < TIMEOUT + 5, seconds
    if peer != "http":
        assert seconds >= TIMEOUT                 # it did wait the whole timeout, no less
    assert not (tmp_path / "plan.csv").exists() and os.listdir(tmp_path) == []


def test_the_default_timeout_is_30_s_and_is_named_in_the_message(silent):
    scheduler = check_scheduler(silent.address)
    assert scheduler.timeout == 30.0
    assert "within 30 s" in str(scheduler.no_answer())


@pytest.mark.parametrize("bad", [0, -1, "10", True, float("nan"), 1e9])
def test_a_timeout_that_is_no_positive_number_of_seconds_is_refused(bad):
    with pytest.raises(GcalInputError, match="--scheduler-timeout"):
        check_scheduler("tcp://127.0.0.1:8786", bad)


def test_a_working_scheduler_passes_the_probe_and_its_client_connects():
    distributed = pytest.importorskip("distributed")
    from gcal.planning.scheduler import connect
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as c:
        scheduler = Scheduler(c.scheduler_address, 30.0)
        probe(scheduler)
        client = connect(scheduler)
        try:
            assert client.submit(sum, [1, 2]).result(timeout=30) == 3
        finally:
            client.close()
