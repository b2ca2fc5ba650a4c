"""Where the scenes of `generate` and the views of `eval` run: local processes or a Ray cluster.

Both backends map a plain, picklable function over work items and yield one :class:`Outcome`
per item as it finishes (any order; ``Outcome.index`` is the item's position). An exception
in one item becomes that item's ``Outcome.error``; the other items go on.

Ray is the optional extra ``pip install -e .[cluster]``: it is imported only when the Ray
backend starts (an optional dependency, and a 2 s import the core install must not pay).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import socket
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

BACKENDS = ("local", "ray")
RAY_EXTRA_HINT = "the Ray backend needs the cluster extra: pip install -e '.[cluster]' (or pip install ray==2.61.0)"


class BackendError(RuntimeError):
    """The backend cannot start (Ray missing, cluster unreachable); the message says what to do."""


@dataclass(frozen=True)
class Outcome:
    index: int  # the item's position in the input
    item: Any
    value: Any = None
    error: str | None = None  # "ExcType: message" when the call raised
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def _call(fn: Callable, index: int, item) -> Outcome:
    """Run fn(item) and keep an exception as data, so one bad item never stops the others."""
    try:
        return Outcome(index, item, fn(item))
    except Exception as e:  # noqa: BLE001 - every failure is reported per item
        return Outcome(index, item, error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())


def _call_pair(fn_and_pair) -> Outcome:
    fn, (index, item) = fn_and_pair
    return _call(fn, index, item)


class LocalBackend:
    """In this process (workers <= 1) or a multiprocessing pool of ``workers`` processes."""

    name = "local"

    def __init__(self, workers: int = 1, start_method: str = "fork"):
        self.workers = max(1, int(workers))
        # fork: pybullet workers start instantly; spawn: for callers that have run torch
        # (OpenMP thread pools do not survive a fork).
        self.start_method = start_method

    def __enter__(self) -> "LocalBackend":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def map(self, fn: Callable, items: Iterable) -> Iterator[Outcome]:
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            for i, item in enumerate(items):
                yield _call(fn, i, item)
            return
        pool = mp.get_context(self.start_method).Pool(min(self.workers, len(items)))
        try:
            yield from pool.imap_unordered(_call_pair, ((fn, p) for p in enumerate(items)), chunksize=1)
        except BaseException:  # an abandoned iteration or Ctrl-C: stop the workers now
            pool.terminate()
            raise
        else:  # let idle workers exit on their own (a SIGTERM makes a forked Ray driver print stack dumps)
            pool.close()
        finally:
            pool.join()


def _on_this_machine(address: str | None) -> bool:
    """No address (a private local Ray) or a loopback head (`ray start --head --node-ip-address 127.0.0.1`)."""
    if not address:
        return True
    host = address.split("://", 1)[-1].rpartition(":")[0]
    return host in ("127.0.0.1", "localhost", "::1")


def import_ray(local: bool = True):
    """``import ray`` with a clear message when the extra is missing.

    ``local``: a Ray started here binds to the loopback interface only (Ray's own switch for
    single-machine use; read when ray is first imported, so set before the import).
    """
    if local and "ray" not in sys.modules:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError as e:
        raise BackendError(RAY_EXTRA_HINT) from e
    return ray


def check_address(address: str, timeout_s: float = 5.0) -> None:
    """BackendError unless a Ray head answers at ``address`` ("HOST:PORT" or "auto").

    Ray itself retries an unreachable head for minutes; a plain TCP connect says so in seconds.
    """
    if address == "auto":
        return
    host, _, port = address.split("://", 1)[-1].rpartition(":")
    if not host or not port.isdigit():
        raise BackendError(f"--address must be HOST:PORT of a Ray head (e.g. 10.0.0.1:6379) or 'auto', got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise BackendError(f"no Ray head answers at {address} ({e}); start one there with "
                           f"`ray start --head --port {port}` (docs/cluster.md)") from e


def _fingerprint_probe():
    """The function that hashes a kgn_viz tree, built here so cloudpickle ships it by value:
    a node with other (older) kgn_viz code may not have it under any module name."""

    def probe(root=None) -> tuple[str, str]:
        import hashlib
        import importlib.util
        from pathlib import Path

        if root is None:
            spec = importlib.util.find_spec("kgn_viz")
            if spec is None or not spec.origin:
                return "", "kgn_viz not importable"
            root = Path(spec.origin).parent
        h = hashlib.sha256()
        for f in sorted(Path(root).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
        return h.hexdigest()[:16], str(root)

    return probe


def package_fingerprint() -> str:
    """sha256 of kgn_viz's source files: equal on two machines iff they run the same code."""
    return _fingerprint_probe()(Path(__file__).resolve().parents[1])[0]  # the kgn_viz package folder


def check_same_package(expected: str | None = None, timeout_s: float = 120.0) -> int:
    """BackendError unless every alive Ray node runs the kgn_viz this process runs.

    One task pinned to each node returns that node's ``package_fingerprint``; a node with
    other code would fail scenes one by one with confusing errors (or, worse, write other
    data), so the command stops first and names the nodes. Returns the number of nodes.
    """
    ray = import_ray(local=False)
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    expected = expected or package_fingerprint()
    probe = ray.remote(num_cpus=0)(_fingerprint_probe())
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    refs = [probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote()
            for n in nodes]
    try:
        found = ray.get(refs, timeout=timeout_s)
    except ray.exceptions.RayError as e:
        raise BackendError(f"cannot import kgn_viz on every Ray node ({type(e).__name__}: {e}); "
                           "install it on each node (docs/cluster.md)") from e
    bad = [f"{n['NodeManagerAddress']} ({path}, {fp})" for n, (fp, path) in zip(nodes, found) if fp != expected]
    if bad:
        raise BackendError(f"these Ray nodes run another kgn-viz than this one ({expected}): {', '.join(bad)}; "
                           "install the same commit on every node and restart its `ray start` (docs/cluster.md)")
    return len(nodes)


def start_ray(workers: int = 1, address: str | None = None) -> bool:
    """Start a local Ray with ``workers`` CPUs, or join the cluster at ``address``.

    Returns whether this call started (and so should shut down) Ray; a Ray already running
    in this process (a test fixture, a notebook) is reused as it is.
    """
    import logging

    ray = import_ray(local=_on_this_machine(address))
    if address:
        check_address(address)
    if ray.is_initialized():
        return False
    common = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
    try:
        if address:
            ray.init(address=address, **common)
        else:
            ray.init(address="local", num_cpus=max(1, int(workers)), **common)
    except (ConnectionError, RuntimeError, ValueError) as e:
        where = f"the Ray cluster at {address}" if address else "a local Ray"
        raise BackendError(f"cannot start {where}: {e}") from e
    if address:  # a local Ray runs this interpreter's kgn_viz; a cluster's nodes may not
        try:
            check_same_package()
        except BackendError:
            ray.shutdown()
            raise
    return True


class RayBackend:
    """Each item is one Ray task (1 CPU); results stream back as tasks finish.

    At most ``in_flight`` tasks are submitted at a time (a few per cluster CPU), so a
    10,000-scene job does not put 10,000 task specs in the scheduler at once.
    """

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None):
        self.workers, self.address = workers, address
        self._owned = False
        import_ray(local=_on_this_machine(address))  # a missing extra fails here, before any output is written

    def __enter__(self) -> "RayBackend":
        self._owned = start_ray(self.workers, self.address)
        return self

    def __exit__(self, *exc) -> None:
        if self._owned:
            import_ray().shutdown()
            self._owned = False

    def map(self, fn: Callable, items: Iterable) -> Iterator[Outcome]:
        ray = import_ray(local=_on_this_machine(self.address))
        items = list(items)
        task = ray.remote(num_cpus=1, max_retries=0)(_call)
        fn_ref = ray.put(fn)
        in_flight_max = max(4, 4 * int(ray.cluster_resources().get("CPU", 1)))
        pending: dict = {}
        nxt = 0
        while nxt < len(items) or pending:
            while nxt < len(items) and len(pending) < in_flight_max:
                pending[task.remote(fn_ref, nxt, items[nxt])] = nxt
                nxt += 1
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as e:  # the worker died (crash, node lost), not fn raising
                    yield Outcome(i, items[i], error=f"{type(e).__name__}: {e}")


def make_backend(name: str, workers: int = 1, address: str | None = None, start_method: str = "fork"):
    """The backend named by ``--backend`` (use it as a context manager)."""
    if name == "local":
        if address:
            raise ValueError("--address joins a Ray cluster; use it with --backend ray")
        return LocalBackend(workers, start_method)
    if name == "ray":
        return RayBackend(workers, address)
    raise ValueError(f"--backend must be one of {BACKENDS}, got {name!r}")
