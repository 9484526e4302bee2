"""Running a batch: its ledger (rows, manifest, resuming) and this machine's workers.

:func:`run_batch` keeps ``jobs`` worker processes (started once, and again after
:data:`RECYCLE` inputs so that memory stays flat however many inputs there are) and
hands each an input at a time; with ``ray`` it sends the inputs to a Ray cluster instead
(:mod:`.cluster`). A worker that dies (a crash, a MediaPipe abort, SIGKILL) costs only
its input, which is tried again up to ``retries`` times on a fresh worker and then
recorded as failed; the batch goes on.

The manifest (``manifest.csv``, and ``manifest.parquet`` where pyarrow is installed),
rewritten at most every :data:`MANIFEST_EVERY` seconds and at the end, has a row an
input: ``input, name, size, mtime_ns, sha256, status, attempts, frames, face_frames,
seconds_track, seconds_fit, seconds_export, error, host, pid, started, ended, facemime,
candide_sha256, landmarker_sha256``; ``status`` is ``done``, ``failed``, ``no face`` or
``skipped`` (done by an earlier run: its input unchanged and its outputs there);
``started`` and ``ended`` are ISO 8601 UTC. A rerun does only what is left (an input
whose size and modification time are unchanged keeps its hash without being read again,
unless ``rehash``); ``force`` redoes everything.
"""

from __future__ import annotations

import csv
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from .. import __version__
from ..io import atomic_output
from .inputs import BatchInput
from .steps import content_hash, outputs_of, run_steps

__all__ = ["MANIFEST_COLUMNS", "RECYCLE", "MANIFEST_EVERY", "run_batch", "read_manifest",
           "BatchReport", "Ledger", "died", "default_jobs"]

log = logging.getLogger(__name__)

MANIFEST_COLUMNS = ("input", "name", "size", "mtime_ns", "sha256", "status", "attempts",
                    "frames", "face_frames", "seconds_track", "seconds_fit",
                    "seconds_export", "error", "host", "pid", "started", "ended",
                    "facemime", "candide_sha256", "landmarker_sha256")
#: A worker is replaced after this many inputs (memory flat in the number of inputs).
RECYCLE = 50
#: Seconds between rewrites of the manifest while a batch runs (it is written at the end
#: too); a corpus of thousands then costs no more than one write a second.
MANIFEST_EVERY = 1.0
_COMPLETE = {"done", "skipped"}
#: A skipped row's columns read now, not copied from the run that did it.
_THIS_RUN = {"input", "size", "mtime_ns", "sha256"}


def read_manifest(path: Path) -> dict[str, dict]:
    """An earlier run's rows by name ({} where there is none or it cannot be read)."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            return {row["name"]: row for row in csv.DictReader(f)}
    except (OSError, KeyError, csv.Error):
        return {}


def _write_manifest(outdir: Path, rows: list[dict], *, parquet: bool = False) -> None:
    path = outdir / "manifest.csv"
    with atomic_output(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, MANIFEST_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    if parquet:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return
        table = pa.table({c: [str(r.get(c, "")) for r in rows] for c in MANIFEST_COLUMNS})
        with atomic_output(outdir / "manifest.parquet") as tmp:
            pq.write_table(table, tmp)


def _worker(conn) -> None:
    """A worker process: run each input it is sent until it is sent None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the batch
    while True:
        job = conn.recv()
        if job is None:
            return
        conn.send(run_steps(**job))


@dataclass
class _Worker:
    process: multiprocessing.process.BaseProcess
    conn: multiprocessing.connection.Connection
    done: int = 0
    job: int | None = None  # the input it runs


@dataclass
class BatchReport:
    """The rows of a batch, in the inputs' order, and how long it took."""

    rows: list[dict]
    seconds: float
    counts: dict[str, int] = field(default_factory=dict)
    #: Each input run: ``input`` (its index), ``started``, ``ended`` (seconds since the
    #: epoch, on the machine that ran it), ``host``, ``pid``, and on Ray ``fetched``
    #: (whether it copied the models to its node).
    spans: list[dict] = field(default_factory=list)

    def summary(self) -> str:
        parts = [f"{n} {status}" for status, n in sorted(self.counts.items())]
        frames = sum(int(r.get("frames") or 0) for r in self.rows
                     if r.get("status") == "done")
        return (f"{len(self.rows)} inputs: {', '.join(parts)}; {frames} frames in "
                f"{self.seconds:.1f} s")


def _start(context) -> _Worker:
    parent, child = context.Pipe()
    process = context.Process(target=_worker, args=(child,), daemon=True,
                              name="facemime-batch-worker")
    process.start()
    child.close()
    return _Worker(process, parent)


def _stop(worker: _Worker) -> None:
    try:
        worker.conn.send(None)
    except OSError:
        pass
    worker.process.join(timeout=5)
    if worker.process.is_alive():
        worker.process.kill()
        worker.process.join()
    worker.conn.close()


def _row(item: BatchInput, versions: dict, before: dict | None = None) -> dict:
    """An input's fresh row: its size, time and content hash (the hash of ``before``, an
    earlier run's row, where the file's size and modification time are unchanged)."""
    row = {"input": str(item.path), "name": item.name, "size": "", "mtime_ns": "",
           "sha256": "", "status": "", "attempts": 0, "frames": 0, "face_frames": 0,
           "seconds_track": "", "seconds_fit": "", "seconds_export": "", "error": "",
           "host": "", "pid": "", "started": "", "ended": "", **versions}
    if item.path.is_file():
        st = item.path.stat()
        row["size"], row["mtime_ns"] = st.st_size, st.st_mtime_ns
        if before is not None and before.get("sha256") and \
                str(before.get("size")) == str(st.st_size) and \
                str(before.get("mtime_ns")) == str(st.st_mtime_ns):
            row["sha256"] = before["sha256"]  # unchanged: not read again
        else:
            row["sha256"] = content_hash(item.path)
    return row


def _is_complete(row: dict, before: dict | None, outdir: Path, name: str,
                 steps: tuple[str, ...]) -> bool:
    if before is None or before.get("status") not in _COMPLETE:
        return False
    if str(before.get("size")) != str(row["size"]) or before.get("sha256") != row["sha256"]:
        return False
    return all(p.is_file() for p in outputs_of(outdir, name, steps).values())


class Ledger:
    """The rows of a batch and its manifest: what is left, and each result recorded.

    Shared by the local workers (:func:`run_batch`) and Ray (:mod:`.cluster`): both take
    ``pending`` (indices into ``inputs``, the largest file first), call :meth:`attempt`
    when an input starts and :meth:`record` with its result, and :meth:`close` at the
    end.
    """

    def __init__(self, inputs: list[BatchInput], outdir: Path, steps: tuple[str, ...], *,
                 force: bool, versions: dict | None,
                 progress: Callable[[dict, int, int], None] | None,
                 rehash: bool = False) -> None:
        self.start_time = time.perf_counter()
        self.inputs, self.outdir, self.steps = inputs, outdir, steps
        outdir.mkdir(parents=True, exist_ok=True)
        self.versions = {"facemime": __version__, **(versions or {})}
        self.progress = progress
        self.finished = 0
        #: Whether work began (a cluster joined): only then is the manifest rewritten.
        self.started = False
        self.spans: list[dict] = []
        self._written = 0.0
        before = {} if force else read_manifest(outdir / "manifest.csv")
        self.rows = [_row(item, self.versions, None if rehash else before.get(item.name))
                     for item in inputs]
        self.pending: deque[int] = deque()
        for k, item in enumerate(inputs):
            previous = before.get(item.name)
            if previous is not None and _is_complete(self.rows[k], previous, outdir,
                                                     item.name, steps):
                self.rows[k].update({c: previous[c] for c in MANIFEST_COLUMNS
                                     if c in previous and c not in _THIS_RUN})
                self.rows[k].update(status="skipped", **self.versions)
                self._done(k)
            elif not item.path.is_file():  # no worker needed to say so
                self.attempt(k)
                _record(self.rows[k], {"status": "failed", "frames": 0, "face_frames": 0,
                                       "error": f"no such file: {str(item.path)!r}"})
                self._done(k)
            else:
                self.pending.append(k)
        # the largest first, so that no long video starts last while the others idle
        self.pending = deque(sorted(self.pending, key=lambda k: -int(self.rows[k]["size"])))

    def job(self, k: int) -> dict:
        """The keyword arguments of :func:`~.steps.run_steps` for input ``k``, less the
        models."""
        return {"path": str(self.inputs[k].path), "name": self.inputs[k].name,
                "outdir": str(self.outdir), "steps": self.steps}

    def attempt(self, k: int) -> int:
        """Count a start of input ``k``; the attempts so far."""
        self.rows[k]["attempts"] = int(self.rows[k]["attempts"]) + 1
        return self.rows[k]["attempts"]

    def record(self, k: int, result: dict) -> None:
        """Input ``k``'s result (as :func:`~.steps.run_steps` gives it) into its row."""
        _record(self.rows[k], result)
        if "started" in result:
            self.spans.append({"input": k, **{key: result[key] for key in
                                              ("started", "ended", "host", "pid", "fetched")
                                              if key in result}})
        self._done(k)
        now = time.perf_counter()
        if now - self._written >= MANIFEST_EVERY:
            _write_manifest(self.outdir, self.rows)
            self._written = now

    def _done(self, k: int) -> None:
        self.finished += 1
        if self.progress is not None:
            self.progress(self.rows[k], self.finished, len(self.inputs))

    def close(self) -> BatchReport:
        """Write the manifest (and its Parquet copy); the batch's report."""
        _write_manifest(self.outdir, self.rows, parquet=True)
        counts: dict[str, int] = {}
        for row in self.rows:
            counts[row["status"]] = counts.get(row["status"], 0) + 1
        return BatchReport(self.rows, time.perf_counter() - self.start_time, counts,
                           self.spans)


def died(attempts: int, why: str) -> dict:
    """The result of an input whose worker died every time it was tried."""
    return {"status": "failed", "frames": 0, "face_frames": 0, "seconds": {},
            "error": f"{why} {attempts} time{'s' if attempts != 1 else ''}"}


def run_batch(inputs: list[BatchInput], outdir: Path, steps: tuple[str, ...], *,
              jobs: int = 1, retries: int = 1, force: bool = False, rehash: bool = False,
              model_path: str | None = None, landmarker: str | None = None,
              versions: dict | None = None,
              progress: Callable[[dict, int, int], None] | None = None,
              ray: str | None = None, ray_options: dict | None = None) -> BatchReport:
    """Run ``steps`` on every input with ``jobs`` workers (see the module's documentation).

    Parameters
    ----------
    inputs : list of BatchInput
    outdir : Path
        Created if missing; outputs go to ``outdir / name + suffix``.
    steps : tuple of str
        As :func:`~.steps.parse_steps` gives them.
    jobs : int
        Worker processes (with ``ray="auto"``, the CPUs of the local cluster).
    retries : int
        Times an input whose worker died is tried again.
    force : bool
        Redo inputs an earlier run completed.
    rehash : bool
        Read every input to hash it, also those whose size and modification time the
        earlier run's manifest has unchanged (their hash is taken from it otherwise).
    model_path, landmarker : str, optional
        CANDIDE-3 and the landmarker, resolved once by the caller.
    versions : dict, optional
        ``facemime``, ``candide_sha256``, ``landmarker_sha256`` for every row.
    progress : callable, optional
        ``progress(row, done, total)`` after each input.
    ray : str, optional
        Run on Ray instead of local workers: ``"auto"`` starts a local cluster, anything
        else is the address of one to join (see :mod:`.cluster`).
    ray_options : dict, optional
        More keyword arguments of :func:`.cluster.run_on_ray`.

    Returns
    -------
    BatchReport
    """
    ledger = Ledger(inputs, outdir, steps, force=force, versions=versions,
                    progress=progress, rehash=rehash)
    if ray is not None:
        from .cluster import run_on_ray

        try:
            run_on_ray(ledger, ray, jobs=jobs, retries=retries, model_path=model_path,
                       landmarker=landmarker, **(ray_options or {}))
        except BaseException:
            if ledger.started:  # a cluster that could not be joined leaves the manifest
                ledger.close()
            raise
        return ledger.close()
    ledger.started = True
    try:
        _run_local(ledger, jobs=jobs, retries=retries, model_path=model_path,
                   landmarker=landmarker)
    finally:
        report = ledger.close()
    return report


def _run_local(ledger: Ledger, *, jobs: int, retries: int, model_path: str | None,
               landmarker: str | None) -> None:
    pending = ledger.pending
    context = multiprocessing.get_context("spawn")
    workers = [_start(context) for _ in range(max(1, min(jobs, len(pending))))] \
        if pending else []
    models = {"model_path": model_path, "landmarker": landmarker}
    try:
        while pending or any(w.job is not None for w in workers):
            for w in workers:
                if w.job is None and pending:
                    k = pending.popleft()
                    ledger.attempt(k)
                    w.conn.send({**ledger.job(k), **models})
                    w.job = k
            busy = [w for w in workers if w.job is not None]
            ready = multiprocessing.connection.wait(
                [w.conn for w in busy] + [w.process.sentinel for w in busy])
            for i, w in enumerate(list(workers)):
                if w.job is None or (w.conn not in ready and w.process.sentinel not in ready):
                    continue
                k = w.job
                result = None
                try:
                    if w.conn.poll():
                        result = w.conn.recv()
                except (EOFError, OSError):
                    result = None
                w.job = None
                if result is None:  # the worker died with the input
                    code = w.process.exitcode if w.process.exitcode is not None else -1
                    _stop(w)
                    workers[i] = _start(context)
                    attempts = int(ledger.rows[k]["attempts"])
                    if attempts <= retries:
                        log.warning("%s: its worker died (exit %s); trying again",
                                    ledger.inputs[k].path, code)
                        pending.appendleft(k)
                        continue
                    ledger.record(k, died(attempts, f"the worker died (exit {code})"))
                    continue  # its replacement has done nothing yet
                ledger.record(k, result)
                w.done += 1
                if w.done >= RECYCLE:
                    _stop(w)
                    workers[i] = _start(context)
    finally:
        for w in workers:
            if w.job is not None:
                w.process.kill()
            _stop(w)


def _record(row: dict, result: dict) -> None:
    seconds = result.get("seconds", {})
    export = sum(v for s, v in seconds.items() if s.startswith("export:"))
    row.update(status=result["status"], frames=result["frames"], host=result.get("host", ""),
               face_frames=result["face_frames"], error=result["error"],
               seconds_track=seconds.get("track", ""), seconds_fit=seconds.get("fit", ""),
               seconds_export=round(export, 3) if export else "")
    if "started" in result:
        row.update(pid=result.get("pid", ""), started=_utc(result["started"]),
                   ended=_utc(result.get("ended", result["started"])))


def _utc(seconds: float) -> str:
    """Seconds since the epoch as ISO 8601 UTC to the millisecond (pandas reads it)."""
    return datetime.fromtimestamp(seconds, timezone.utc).isoformat(timespec="milliseconds")


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)

