"""Running a batch on this machine: worker processes, one input each at a time.

:func:`run_batch` keeps ``jobs`` worker processes (started once, and again after
:data:`RECYCLE` inputs so that memory stays flat however many inputs there are), hands
each an input at a time and writes the manifest after every input. A worker that dies
(a crash, a MediaPipe abort, SIGKILL) costs only its input, which is tried again up to
``retries`` times on a fresh worker and then recorded as failed; the batch goes on.

The manifest (``manifest.csv``, and ``manifest.parquet`` where pyarrow is installed) has a
row an input: ``input, name, size, sha256, status, attempts, frames, face_frames,
seconds_track, seconds_fit, seconds_export, error, facemime, candide_sha256,
landmarker_sha256``; ``status`` is ``done``, ``failed``, ``no face`` or ``skipped`` (done
by an earlier run: its input unchanged and its outputs there). A rerun does only what is
left; ``force`` redoes everything.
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
from pathlib import Path

from .. import __version__
from ..io import atomic_output
from .inputs import BatchInput
from .steps import content_hash, outputs_of, run_steps

__all__ = ["MANIFEST_COLUMNS", "RECYCLE", "run_batch", "read_manifest", "BatchReport",
           "default_jobs"]

log = logging.getLogger(__name__)

MANIFEST_COLUMNS = ("input", "name", "size", "sha256", "status", "attempts", "frames",
                    "face_frames", "seconds_track", "seconds_fit", "seconds_export", "error",
                    "facemime", "candide_sha256", "landmarker_sha256")
#: A worker is replaced after this many inputs (memory flat in the number of inputs).
RECYCLE = 50
_COMPLETE = {"done", "skipped"}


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
    job: tuple | None = None  # (index, started)


@dataclass
class BatchReport:
    """The rows of a batch, in the inputs' order, and how long it took."""

    rows: list[dict]
    seconds: float
    counts: dict[str, int] = field(default_factory=dict)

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


def _row(item: BatchInput, versions: dict) -> dict:
    row = {"input": str(item.path), "name": item.name, "size": "", "sha256": "",
           "status": "", "attempts": 0, "frames": 0, "face_frames": 0, "seconds_track": "",
           "seconds_fit": "", "seconds_export": "", "error": "", **versions}
    if item.path.is_file():
        row["size"] = item.path.stat().st_size
        row["sha256"] = content_hash(item.path)
    return row


def _is_complete(row: dict, before: dict | None, outdir: Path, name: str,
                 steps: tuple[str, ...]) -> bool:
    if before is None or before.get("status") not in _COMPLETE:
        return False
    if str(before.get("size")) != str(row["size"]) or before.get("sha256") != row["sha256"]:
        return False
    return all(p.is_file() for p in outputs_of(outdir, name, steps).values())


def run_batch(inputs: list[BatchInput], outdir: Path, steps: tuple[str, ...], *,
              jobs: int = 1, retries: int = 1, force: bool = False,
              model_path: str | None = None, landmarker: str | None = None,
              versions: dict | None = None,
              progress: Callable[[dict, int, int], None] | None = None) -> BatchReport:
    """Run ``steps`` on every input with ``jobs`` workers (see the module's documentation).

    Parameters
    ----------
    inputs : list of BatchInput
    outdir : Path
        Created if missing; outputs go to ``outdir / name + suffix``.
    steps : tuple of str
        As :func:`~.steps.parse_steps` gives them.
    jobs : int
        Worker processes.
    retries : int
        Times an input whose worker died is tried again.
    force : bool
        Redo inputs an earlier run completed.
    model_path, landmarker : str, optional
        CANDIDE-3 and the landmarker, resolved once by the caller.
    versions : dict, optional
        ``facemime``, ``candide_sha256``, ``landmarker_sha256`` for every row.
    progress : callable, optional
        ``progress(row, done, total)`` after each input.

    Returns
    -------
    BatchReport
    """
    start_time = time.perf_counter()
    outdir.mkdir(parents=True, exist_ok=True)
    versions = {"facemime": __version__, **(versions or {})}
    before = {} if force else read_manifest(outdir / "manifest.csv")
    rows = [_row(item, versions) for item in inputs]
    pending: deque[int] = deque()
    finished = 0
    for k, item in enumerate(inputs):
        previous = before.get(item.name)
        if previous is not None and _is_complete(rows[k], previous, outdir, item.name,
                                                 steps):
            rows[k].update({c: previous[c] for c in MANIFEST_COLUMNS if c in previous})
            rows[k].update(status="skipped", **versions)
            finished += 1
            if progress is not None:
                progress(rows[k], finished, len(inputs))
        else:
            pending.append(k)
    context = multiprocessing.get_context("spawn")
    workers = [_start(context) for _ in range(max(1, min(jobs, len(pending))))] \
        if pending else []
    job = {"outdir": str(outdir), "steps": steps, "model_path": model_path,
           "landmarker": landmarker}
    try:
        while pending or any(w.job for w in workers):
            for w in workers:
                if w.job is None and pending:
                    k = pending.popleft()
                    rows[k]["attempts"] = int(rows[k]["attempts"]) + 1
                    w.conn.send({**job, "path": str(inputs[k].path), "name": inputs[k].name})
                    w.job = (k, time.perf_counter())
            busy = [w for w in workers if w.job]
            ready = multiprocessing.connection.wait(
                [w.conn for w in busy] + [w.process.sentinel for w in busy])
            for i, w in enumerate(list(workers)):
                if w.job is None or (w.conn not in ready and w.process.sentinel not in ready):
                    continue
                k, _ = w.job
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
                    if int(rows[k]["attempts"]) <= retries:
                        log.warning("%s: its worker died (exit %s); trying again",
                                    inputs[k].path, code)
                        pending.appendleft(k)
                        continue
                    result = {"status": "failed", "frames": 0, "face_frames": 0,
                              "seconds": {}, "error": f"the worker died (exit {code}) "
                              f"{rows[k]['attempts']} times"}
                _record(rows[k], result)
                finished += 1
                w.done += 1
                if w.done >= RECYCLE:
                    _stop(w)
                    workers[i] = _start(context)
                _write_manifest(outdir, rows)
                if progress is not None:
                    progress(rows[k], finished, len(inputs))
    finally:
        for w in workers:
            if w.job is not None:
                w.process.kill()
            _stop(w)
    _write_manifest(outdir, rows, parquet=True)
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    return BatchReport(rows, time.perf_counter() - start_time, counts)


def _record(row: dict, result: dict) -> None:
    seconds = result.get("seconds", {})
    export = sum(v for s, v in seconds.items() if s.startswith("export:"))
    row.update(status=result["status"], frames=result["frames"],
               face_frames=result["face_frames"], error=result["error"],
               seconds_track=seconds.get("track", ""), seconds_fit=seconds.get("fit", ""),
               seconds_export=round(export, 3) if export else "")


def default_jobs() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)

