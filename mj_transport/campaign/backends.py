"""Where the runs execute: a local process pool, or Ray tasks. Both yield records as runs finish.

:class:`LocalBackend` keeps ``workers`` spawned processes (no fork: MuJoCo and GL state are not
fork-safe), each started with :data:`~mj_transport.campaign.worker.WORKER_ENV` in its
environment, so one BLAS thread and ``MUJOCO_GL`` hold before numpy or MuJoCo load. One job at
a time goes to each; a worker that does not answer within the run time limit plus a grace is
killed and replaced (the run is a ``timeout``), one that dies is replaced (the run is an
``error``). Workers ignore SIGINT: Ctrl-C reaches the runner, which stops them.

:class:`RayBackend` submits the jobs as Ray tasks with the same environment through the task's
runtime environment, at most one per cluster CPU in flight (so a task's submission is close to
its start and the time limit means what it says), and collects them with ``ray.wait``. An
explicit cluster address is first tried (:func:`check_address`: a gRPC answer to an HTTP/2
preface, through a TLS handshake with ``RAY_USE_TLS``): ``ray.init`` waits for an address that
does not answer without end.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import socket
import ssl
import time
from collections.abc import Iterable, Iterator
from multiprocessing.connection import Connection, wait
from typing import Any, Protocol

from mj_transport.campaign.choices import BACKENDS
from mj_transport.campaign.worker import WORKER_ENV, Job, failed_record, run_job
from mj_transport.errors import ScenarioError
from mj_transport.processes import environment, shield, start_shielded

__all__ = ["Backend", "LocalBackend", "RayBackend", "check_address", "make_backend", "ray_endpoint"]

log = logging.getLogger(__name__)

GRACE_S = 30.0  # [s] beyond the run time limit before a silent worker is killed
POLL_S = 0.5  # [s]
CONNECT_TIMEOUT_S = 5.0  # [s] for the TCP connection that tries a Ray address
RAY_GCS_PORT = 6379  # Ray's default port of a head node (``host`` alone)
RAY_CLIENT_PORT = 10001  # Ray Client's default port (``ray://host`` alone)
_ADDRESS_FORMS = "expected host:port of a Ray head node, ray://host:port (Ray Client), auto or local"


class Backend(Protocol):
    """Runs jobs; yields their records in the order they finish."""

    workers: int

    def run(self, jobs: Iterable[Job]) -> Iterator[dict[str, Any]]:
        """Yields one record per job; ``jobs`` is consumed lazily, as workers free up."""
        ...

    def close(self) -> None:
        """Stops the workers (a cluster only when this backend started it)."""
        ...


def _serve(conn: Connection) -> None:
    """A local worker: runs the jobs it receives until it receives None.

    The worker leaves the terminal's foreground process group (its own group): a Ctrl-C at the
    terminal reaches the parent alone, which stops the pool (:meth:`LocalBackend.close`).
    Ignoring SIGINT is not enough: OSQP installs its own SIGINT handler for the length of each
    solve, and a Ctrl-C there printed "Solver interrupted" on the terminal and failed that QP.
    """
    shield()
    while True:
        try:
            job = conn.recv()
        except EOFError:  # the parent is gone (a Ctrl-C stopped it between jobs): nothing to report to
            break
        if job is None:
            break
        conn.send(run_job(job))


class _Worker:
    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        with environment(WORKER_ENV):
            self.process = ctx.Process(target=_serve, args=(child,), daemon=True)
            start_shielded(self.process)
        child.close()
        self.job: Job | None = None
        self.started = 0.0

    def give(self, job: Job) -> None:
        self.job, self.started = job, time.perf_counter()
        self.conn.send(job)

    def stop(self, kill: bool = False) -> None:
        if self.process.is_alive() and not kill:
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                kill = True
            self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class LocalBackend:
    """A pool of spawned worker processes.

    Args:
        workers: number of processes.
    """

    def __init__(self, workers: int) -> None:
        self.workers = max(1, int(workers))
        self._ctx = mp.get_context("spawn")
        self._pool: list[_Worker] = []

    def _ensure(self) -> None:
        while len(self._pool) < self.workers:
            self._pool.append(_Worker(self._ctx))

    def _replace(self, w: _Worker) -> None:
        w.stop(kill=True)
        self._pool[self._pool.index(w)] = _Worker(self._ctx)

    def run(self, jobs: Iterable[Job]) -> Iterator[dict[str, Any]]:
        """Yields one record per job as each finishes."""
        self._ensure()
        pending = iter(jobs)
        more = True
        while True:
            for w in self._pool:
                if w.job is None and more:
                    job = next(pending, None)
                    if job is None:
                        more = False
                    else:
                        w.give(job)
            busy = [w for w in self._pool if w.job is not None]
            if not busy:
                return
            ready = wait([w.conn for w in busy], timeout=POLL_S)
            now = time.perf_counter()
            for w in busy:
                job = w.job
                assert job is not None
                if w.conn in ready:
                    try:
                        rec = w.conn.recv()
                    except (EOFError, OSError):
                        w.process.join(timeout=1.0)  # the pipe closes before the exit code is set
                        code = w.process.exitcode
                        self._replace(w)
                        yield failed_record(job, "error", f"the worker process died (exit code {code})")
                        continue
                    w.job = None
                    yield rec
                elif job.timeout is not None and now - w.started > job.timeout + GRACE_S:
                    self._replace(w)
                    yield failed_record(job, "timeout", f"no answer within {job.timeout} s (+{GRACE_S} s); killed")

    def close(self) -> None:
        """Stops every worker (kills those still running a job)."""
        for w in self._pool:
            w.stop(kill=w.job is not None)
        self._pool = []


def ray_endpoint(address: str) -> tuple[str, int] | None:
    """The host and port that a Ray ``address`` connects to, or None for ``auto`` and ``local``
    (Ray finds or starts the cluster itself).

    Raises:
        ScenarioError: naming ``--address``, when it has none of Ray's forms or its port is not
            one (1..65535).
    """
    text = address.strip()
    if text.lower() in ("auto", "local"):
        return None
    rest, default = (text[len("ray://") :], RAY_CLIENT_PORT) if text.startswith("ray://") else (text, RAY_GCS_PORT)
    if rest.startswith("["):  # [IPv6] or [IPv6]:port
        host, _, tail = rest[1:].partition("]")
        port_text = tail.removeprefix(":") if tail else None
        well_formed = bool(host) and (not tail or tail.startswith(":"))
    else:
        host, colon, after = rest.partition(":")
        port_text = after if colon else None
        well_formed = bool(host) and not any(c in host for c in "/[] ")
    if not well_formed or (port_text is not None and not port_text.isdigit()):
        raise ScenarioError("--address", address, _ADDRESS_FORMS)
    port = default if port_text is None else int(port_text)
    if not 1 <= port <= 65535:
        raise ScenarioError("--address", address, f"{_ADDRESS_FORMS}, with a port in 1..65535")
    return host, port


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00"
"""What an HTTP/2 client sends first: the connection preface and an empty SETTINGS frame (length
0, type 4, no flags, stream 0). Ray's head (GCS) and client server are gRPC servers, which speak
HTTP/2 and answer with a SETTINGS frame of their own."""


TLS_FILES = ("RAY_TLS_SERVER_CERT", "RAY_TLS_SERVER_KEY", "RAY_TLS_CA_CERT")
"""The environment variables naming a TLS cluster's files, as Ray reads them: its clients present
the server certificate and key as their own (mutual TLS) and check the server against the CA."""


def _uses_tls() -> bool:
    """Whether ``RAY_USE_TLS`` asks for gRPC over TLS, as Ray reads it."""
    return os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true")


def _tls_context() -> ssl.SSLContext:
    """A client context as Ray's with ``RAY_USE_TLS``: ALPN ``h2`` (gRPC), the certificate and key
    of ``RAY_TLS_SERVER_CERT`` and ``RAY_TLS_SERVER_KEY`` presented where both are set, the server
    checked against ``RAY_TLS_CA_CERT`` where set (its chain, not its name: a head is often
    reached by an address its certificate does not list), else not checked (the handshake alone).

    Raises:
        ScenarioError: naming the variable, when a file it names cannot be read as PEM.
    """
    paths = {name: os.environ.get(name) or None for name in TLS_FILES}
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    ctx.set_alpn_protocols(["h2"])
    cert, key, ca = (paths[name] for name in TLS_FILES)
    try:
        if ca is not None:
            ctx.verify_mode = ssl.CERT_REQUIRED
            name = "RAY_TLS_CA_CERT"
            ctx.load_verify_locations(cafile=ca)
        if cert is not None and key is not None:
            name = "RAY_TLS_SERVER_CERT"
            ctx.load_cert_chain(certfile=cert, keyfile=key)
    except (OSError, ssl.SSLError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise ScenarioError(name, paths[name], f"a PEM file Ray can read with RAY_USE_TLS set ({reason})") from None
    return ctx


def check_address(address: str, timeout_s: float | None = None) -> None:
    """Raises a ScenarioError naming ``--address`` unless a gRPC (HTTP/2) server answers at the
    host and port of the Ray ``address`` within ``timeout_s`` [s] (``auto`` and ``local`` are left
    to Ray). Called before ``ray.init``, which waits without end for an address that does not
    answer, and for one that accepts the connection but is not Ray (another service on the port:
    more than 2 minutes, measured, repeating "Failed to connect to GCS"): such a server answers
    the HTTP/2 preface with no SETTINGS frame (its first frame header's fourth byte, the type, is
    4), or closes, or says nothing. ``timeout_s`` None: :data:`CONNECT_TIMEOUT_S`, for the
    connection, again for the TLS handshake where there is one, and again for the answer.

    With ``RAY_USE_TLS`` set (a cluster whose gRPC is behind TLS) the preface goes through a TLS
    handshake first (:func:`_tls_context`: ALPN ``h2``, the files of :data:`TLS_FILES` where
    set): a port that accepts but completes no handshake within the time (a plain TCP service,
    one that closes) is refused, as is one whose certificate the CA does not sign.
    """
    endpoint = ray_endpoint(address)
    if endpoint is None:
        return
    if timeout_s is None:
        timeout_s = CONNECT_TIMEOUT_S
    where = f"{endpoint[0]}:{endpoint[1]}"
    tls = _tls_context() if _uses_tls() else None  # a bad file is its own line, before any connection
    try:
        with socket.create_connection(endpoint, timeout=timeout_s) as raw:
            conn: socket.socket = raw
            if tls is not None:
                try:
                    conn = tls.wrap_socket(raw, server_hostname=endpoint[0])  # handshakes within timeout_s
                except (OSError, ssl.SSLError) as exc:
                    why = f"none within {timeout_s:g} s" if isinstance(exc, TimeoutError) else _tls_reason(exc)
                    raise ScenarioError(
                        "--address",
                        address,
                        f"something accepts connections at {where} but completes no TLS handshake, which "
                        f"RAY_USE_TLS asks for ({why}); give the port of a Ray head started with the same "
                        "RAY_TLS_* files, or unset RAY_USE_TLS for a cluster without TLS",
                    ) from None
            try:
                conn.sendall(HTTP2_PREFACE)
                reply = _read_at_most(conn, 9, time.monotonic() + timeout_s)
            except OSError:
                reply = b""
            finally:
                if conn is not raw:
                    conn.close()
    except ScenarioError:
        raise
    except OSError as exc:
        reason = f"no answer within {timeout_s:g} s" if isinstance(exc, TimeoutError) else exc.strerror or exc
        raise ScenarioError(
            "--address",
            address,
            f"no Ray cluster answers at {where} ({reason}); start one there "
            "(ray start --head), or leave --address out for a local cluster",
        ) from None
    if len(reply) < 9 or reply[3] != 0x04:
        said = "nothing" if not reply else f"{reply[:9]!r}"
        over = " over TLS" if tls is not None else ""
        raise ScenarioError(
            "--address",
            address,
            f"something accepts connections at {where} but is not a Ray cluster (no gRPC answer to an HTTP/2 "
            f"preface{over} within {timeout_s:g} s: it sent {said}); give the port of the Ray head (6379 by default, "
            "ray:// for the client server's 10001), or leave --address out for a local cluster",
        )


def _tls_reason(exc: Exception) -> str:
    """A failed handshake in a few words: the SSL library's reason, or the socket's error."""
    if isinstance(exc, ssl.SSLError):
        return str(exc.reason or exc).lower().replace("_", " ")
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return "the connection closed" if not str(exc) else str(exc).splitlines()[0]


def _read_at_most(conn: socket.socket, n: int, deadline: float) -> bytes:
    """Up to ``n`` bytes from ``conn``, until it closes or the monotonic clock passes ``deadline``."""
    got = b""
    while len(got) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        conn.settimeout(left)
        try:
            chunk = conn.recv(n - len(got))
        except TimeoutError:
            break
        if not chunk:
            break
        got += chunk
    return got


class RayBackend:
    """Ray tasks on a running cluster (``address``) or on a local one started for the campaign.

    Args:
        workers: CPUs of a local cluster (ignored when connecting to ``address`` or when Ray is
            already initialised in this process).
        address: a cluster address (``"auto"``, ``"ray://host:10001"``, ...), or None.
    """

    def __init__(self, workers: int, address: str | None = None) -> None:
        import ray

        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": max(1, int(workers))}
            if address:
                check_address(address)
            try:
                ray.init(include_dashboard=False, logging_level=logging.WARNING, **kwargs)
            except ConnectionError as exc:  # "auto" with no cluster running, or one that refused us
                if not address:
                    raise
                raise ScenarioError("--address", address, f"Ray cannot connect: {exc}".splitlines()[0]) from None
            self._started = True
        self.workers = max(1, int(ray.cluster_resources().get("CPU", workers)))
        self._task = ray.remote(num_cpus=1, max_retries=0)(run_job).options(runtime_env={"env_vars": dict(WORKER_ENV)})

    def run(self, jobs: Iterable[Job]) -> Iterator[dict[str, Any]]:
        """Yields one record per job as each finishes."""
        ray = self._ray
        pending = iter(jobs)
        more = True
        flight: dict[Any, tuple[Job, float]] = {}
        while more or flight:
            while more and len(flight) < self.workers:
                job = next(pending, None)
                if job is None:
                    more = False
                    break
                flight[self._task.remote(job)] = (job, time.perf_counter())
            ready, _ = ray.wait(list(flight), num_returns=1, timeout=POLL_S)
            for ref in ready:
                job, _t0 = flight.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    yield failed_record(job, "error", f"Ray: {type(exc).__name__}: {exc}".splitlines()[0])
            now = time.perf_counter()
            for ref, (job, t0) in list(flight.items()):
                if job.timeout is not None and now - t0 > job.timeout + GRACE_S:
                    ray.cancel(ref, force=True)
                    del flight[ref]
                    yield failed_record(job, "timeout", f"no answer within {job.timeout} s (+{GRACE_S} s); cancelled")

    def close(self) -> None:
        """Shuts Ray down when this backend started it."""
        if self._started:
            self._ray.shutdown()


def make_backend(kind: str, workers: int, address: str | None = None) -> Backend:
    """The backend named ``kind`` (see :data:`BACKENDS`)."""
    if kind == "local":
        return LocalBackend(workers)
    if kind == "ray":
        try:
            return RayBackend(workers, address)
        except ImportError as exc:
            raise ScenarioError("--backend", kind, "Ray is not installed: pip install 'mj-transport[ray]'") from exc
    raise ScenarioError("--backend", kind, f"expected one of {', '.join(BACKENDS)}")
