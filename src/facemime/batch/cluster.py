"""Running a batch on Ray: one task an input, on a local cluster or on many machines.

:func:`run_on_ray` takes the same :class:`~.runner.Ledger` as the local workers and sends
each pending input to Ray as one task (not Ray Data: a video's frames must stay in order
for tracking), one CPU each. What is the same as a local batch: the manifest, resuming,
the statuses, the one-line errors and the retries. A task whose worker process or node
dies (a crash, a MediaPipe abort, SIGKILL, a lost machine) is submitted again up to
``retries`` times, then recorded as failed; Ray's own retries are off so that ``attempts``
counts every try.

The models go to each node once: the driver puts the landmarker's and CANDIDE-3's bytes
in Ray's object store, and the first task on a node writes them to that node's cache
(``<cache>/by-sha256/<sha256><suffix>``, under a file lock); later tasks there find them
by their hash. Inputs and the output folder must be at the same path on every node (a
shared filesystem); a task that cannot see its input says so, with its node.

``ray`` is the optional extra ``facemime[ray]``; :func:`require_ray` says how to install
it.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
from pathlib import Path

from ..errors import UsageError
from ..io import atomic_output
from .runner import RECYCLE, Ledger, died

__all__ = ["run_on_ray", "require_ray", "local_only", "check_address", "node_models", "run_input",
           "LOCAL_OBJECT_STORE"]

log = logging.getLogger(__name__)

#: Tasks submitted at a time, per CPU of the cluster (the rest wait on the driver).
IN_FLIGHT = 2
#: The file in the output folder that tells a task it sees the driver's filesystem.
MARKER = ".facemime-batch"
#: Bytes of object store a local cluster (``--ray auto``) starts with: the models and the
#: tasks' small results, not Ray's default of 30% of the memory.
LOCAL_OBJECT_STORE = 128 * 2**20


def require_ray(*, load: bool = True):
    """The ``ray`` module (``load=False``: only check that it is installed).

    Raises
    ------
    UsageError
        Where Ray is not installed, with the command that installs it.
    """
    import importlib
    import importlib.util

    message = "--ray needs Ray, which is not installed: pip install 'facemime[ray]'"
    try:
        found = importlib.util.find_spec("ray") is not None
    except (ImportError, ValueError):
        found = False
    if not found:
        raise UsageError(message)
    if not load:
        return None
    try:
        return importlib.import_module("ray")
    except ImportError as exc:
        raise UsageError(message) from exc


def local_only() -> None:
    """Keep a local cluster (``--ray auto``) on this machine: loopback, no usage report.

    Ray's node address is the machine's outward one unless cluster mode is off
    (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, its switch for single-machine use); then
    every server of the cluster binds 127.0.0.1. Ray reads it when first imported, so
    this runs before that; a user's own settings of either variable are kept.
    """
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


def node_models(models: dict[str, tuple[str, str, list]], cache: str | None
                ) -> tuple[dict[str, str], bool]:
    """This node's copies of the models, written from the object store where missing.

    Parameters
    ----------
    models : dict
        Role (``landmarker``, ``candide``) to ``(sha256, suffix, [object ref])``; the ref
        sits in a list so that Ray hands it over unresolved and the bytes are fetched only
        by a node that lacks them.
    cache : str, optional
        The folder for them; default this node's facemime cache.

    Returns
    -------
    paths : dict
        Role to the model's path on this node.
    fetched : bool
        Whether this call fetched any model from the object store.
    """
    import ray

    from ..model.files import cache_dir, sha256_of

    folder = (Path(cache) if cache else cache_dir()) / "by-sha256"
    folder.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = {}
    fetched = False
    with open(folder / ".lock", "a+b") as lock:
        _lock(lock)
        for role, (sha256, suffix, ref) in models.items():
            path = folder / f"{sha256}{suffix}"
            if not path.is_file() or sha256_of(path) != sha256:
                with atomic_output(path) as tmp:
                    Path(tmp).write_bytes(ray.get(ref[0]))
                fetched = True
            paths[role] = str(path)
    return paths, fetched


def _lock(f) -> None:
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: tasks may fetch a model twice
        return
    fcntl.flock(f.fileno(), fcntl.LOCK_EX)


def run_input(job: dict, models: dict, cache: str | None, token: str) -> dict:
    """One Ray task: the input's manifest fields, as :func:`~.steps.run_steps` gives them.

    Parameters
    ----------
    job : dict
        :meth:`~.runner.Ledger.job` of the input.
    models : dict
        As :func:`node_models` takes them.
    cache : str, optional
        The node's model cache folder.
    token : str
        What the driver wrote into :data:`MARKER` in the output folder: a node that
        reads something else there does not share the driver's filesystem.

    Returns
    -------
    dict
        The fields of :func:`~.steps.run_steps`, with ``started`` and ``fetched``
        (whether this task copied a model to its node).
    """
    from .steps import failure, run_steps

    started = time.time()
    host = socket.gethostname()
    unseen = None
    try:
        seen = (Path(job["outdir"]) / MARKER).read_text(encoding="utf-8")
    except OSError:
        seen = None
    if seen != token:
        unseen = f"the output folder {job['outdir']!r}"
    elif not os.path.isfile(job["path"]) and not os.path.isdir(os.path.dirname(job["path"])
                                                               or "."):
        unseen = repr(job["path"])  # a file missing from its folder: run_steps says so
    if unseen is not None:
        return failure(f"{unseen} is not visible on node {host} (a batch on Ray needs its "
                       "inputs and output folder on a filesystem every node mounts at the "
                       "same path)", started=started)
    try:
        paths, fetched = node_models(models, cache)
    except OSError as exc:  # OutputError too
        return failure(f"cannot copy the models into node {host}'s cache: {exc}",
                       started=started)
    result = run_steps(**job, model_path=paths.get("candide"), landmarker=paths["landmarker"])
    result.update(started=started, fetched=fetched)
    return result


def _model_refs(ray, model_path: str | None, landmarker: str | None) -> dict:
    from ..model.files import sha256_of

    models = {}
    for role, path in (("landmarker", landmarker), ("candide", model_path)):
        if path is None:
            continue
        data = Path(path).read_bytes()
        models[role] = (sha256_of(Path(path)), Path(path).suffix, [ray.put(data)])
    return models


def _connect(ray, address: str, jobs: int) -> bool:
    """Start (``auto``) or join a cluster; whether this call started Ray here.

    Where this process is already connected to Ray (a caller's own ``ray.init``), that
    cluster is used as it is and ``address`` and ``jobs`` are not looked at.
    """
    if ray.is_initialized():
        return False
    if address != "auto":
        check_address(address)
    main = threading.current_thread() is threading.main_thread()
    handler = signal.getsignal(signal.SIGTERM) if main else None  # ray.init replaces it
    options = {"include_dashboard": False, "log_to_driver": False,
               "logging_level": logging.WARNING}
    try:
        if address == "auto":
            ray.init(address="local", num_cpus=jobs, object_store_memory=LOCAL_OBJECT_STORE,
                     **options)
        else:
            ray.init(address=address, **options)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        raise UsageError(f"cannot join the Ray cluster at {address!r}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from exc
    finally:
        if main and (callable(handler) or handler in (signal.SIG_DFL, signal.SIG_IGN)):
            signal.signal(signal.SIGTERM, handler)
    return True


def check_address(address: str, timeout: float = 10.0) -> None:
    """Refuse an address where nothing answers (Ray itself would wait for ever).

    Raises
    ------
    UsageError
        Where ``HOST:PORT`` (after any ``ray://``) refuses or does not answer in
        ``timeout`` seconds.
    """
    where = address.split("://", 1)[-1]
    host, _, port = where.rpartition(":")
    if not host or not port.isdigit():
        raise UsageError(f"--ray {address!r}: give 'auto' or a cluster's HOST:PORT "
                         "(HOST:6379, ray://HOST:10001)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise UsageError(f"cannot join the Ray cluster at {address!r}: nothing answers "
                         f"there ({exc.strerror or type(exc).__name__})") from exc


def _why(exc: BaseException) -> str:
    """A Ray failure's one line: what died, or the task's own error."""
    import ray.exceptions as rex

    if isinstance(exc, rex.NodeDiedError):
        return "its node died"
    if isinstance(exc, rex.WorkerCrashedError):
        return "the worker died"
    if isinstance(exc, rex.RayTaskError):
        cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc
        text = str(cause).strip().splitlines()
        return f"the task failed ({type(cause).__name__}: {text[-1] if text else ''})"
    return f"Ray failed ({type(exc).__name__})"


def run_on_ray(ledger: Ledger, address: str, *, jobs: int, retries: int,
               model_path: str | None, landmarker: str | None, cache: str | None = None
               ) -> None:
    """Run the ledger's pending inputs as Ray tasks, recording each result.

    At most :data:`IN_FLIGHT` tasks a CPU of the cluster are submitted at a time (the
    driver's work per result stays constant however long the corpus), largest input
    first; an input whose worker or node died goes to the front of the queue.

    Parameters
    ----------
    ledger : Ledger
    address : str
        ``auto`` starts a local cluster of ``jobs`` CPUs (shut down at the end); anything
        else is an existing cluster's address (``HOST:6379``, ``ray://HOST:10001``).
    jobs : int
        The local cluster's CPUs (``auto`` only; a cluster's own size decides otherwise).
    retries : int
        Times an input whose worker or node died is submitted again.
    model_path, landmarker : str, optional
        CANDIDE-3 and the landmarker on this machine (default: resolved here as
        everywhere, flag, environment, cache); sent to each node once.
    cache : str, optional
        The nodes' model cache folder (default: each node's facemime cache).

    Raises
    ------
    UsageError
        Where Ray is not installed or the cluster cannot be joined; nothing is recorded
        then.
    """
    from ..model.files import resolve_candide, resolve_landmarker

    if not ledger.pending:
        return
    landmarker = landmarker or str(resolve_landmarker(None).path)
    if model_path is None and "fit" in ledger.steps:
        model_path = str(resolve_candide(None).path)
    if address == "auto":
        local_only()
    ray = require_ray()
    started_here = _connect(ray, address, jobs)
    ledger.started = True
    running: dict = {}
    try:
        token = _mark(ledger.outdir)
        models = _model_refs(ray, model_path, landmarker)
        task = ray.remote(num_cpus=1, max_retries=0, max_calls=RECYCLE)(run_input)
        limit = max(2, int(IN_FLIGHT * ray.cluster_resources().get("CPU", jobs)))
        pending = ledger.pending
        while pending or running:
            while pending and len(running) < limit:
                k = pending.popleft()
                ledger.attempt(k)
                running[task.remote(ledger.job(k), models, cache, token)] = k
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                k = running.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    why = _why(exc)
                    attempts = int(ledger.rows[k]["attempts"])
                    if attempts <= retries:
                        log.warning("%s: %s; trying again", ledger.inputs[k].path, why)
                        pending.appendleft(k)
                        continue
                    result = died(attempts, why)
                ledger.record(k, result)
    finally:
        try:
            for ref in running:
                try:
                    ray.cancel(ref, force=True)
                except ray.exceptions.RayError as exc:  # a task already gone
                    log.debug("cancel: %s", exc)
        finally:
            if started_here:
                ray.shutdown()


def _mark(outdir: Path) -> str:
    """Write :data:`MARKER` into the output folder; the token it holds."""
    token = uuid.uuid4().hex
    (outdir / MARKER).write_text(token, encoding="utf-8")
    return token
