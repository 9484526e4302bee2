"""The steps a batch runs on one input, in a worker process: track, fit, export.

:func:`run_steps` does the steps asked for (``track``, ``fit``, ``export:csv``,
``export:glb``, ``export:livelink``) on one input and returns its manifest row's fields;
every output is written atomically, so a worker killed mid-way leaves nothing half
written. Errors facemime knows (an unreadable video, no face), and any other exception
(``Type: message``), are the row's status and one-line error; only a worker's death is
tried again.
"""

from __future__ import annotations

import hashlib
import os
import socket
import time
from pathlib import Path

from ..errors import FacemimeError, NoFaceError, UsageError

__all__ = ["STEPS", "parse_steps", "outputs_of", "run_steps", "failure", "content_hash"]

#: The steps, in the order they run, and the suffix of what each writes.
STEPS = {"track": ".npz", "fit": ".json", "export:csv": ".csv", "export:glb": ".glb",
         "export:livelink": ".livelink.csv"}


def parse_steps(text: str) -> tuple[str, ...]:
    """``track,fit,export:csv`` as a tuple in running order (fit needs track).

    Raises
    ------
    UsageError
        For an unknown step.
    """
    asked = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in asked if s not in STEPS]
    if unknown or not asked:
        raise UsageError(f"unknown step {unknown[0]!r}; steps are {', '.join(STEPS)}"
                         if unknown else "--steps names no step")
    wanted = set(asked)
    if wanted & {"export:csv", "export:glb", "export:livelink"}:
        wanted.add("fit")
    if "fit" in wanted:
        wanted.add("track")
    return tuple(s for s in STEPS if s in wanted)


def outputs_of(outdir: Path, name: str, steps: tuple[str, ...]) -> dict[str, Path]:
    """Step to the file it writes for the input ``name``."""
    return {s: outdir / f"{name}{STEPS[s]}" for s in steps}


def content_hash(path: Path, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def run_steps(path: str, name: str, outdir: str, steps: tuple[str, ...],
              model_path: str | None, landmarker: str | None) -> dict:
    """Run ``steps`` on one input; the fields of its manifest row.

    Returns
    -------
    dict
        ``status`` (``done``, ``failed`` or ``no face``), ``frames``, ``face_frames``,
        ``seconds`` (step to seconds), ``error`` (one line, or ``""``), and where and
        when it ran: ``host``, ``pid``, ``started`` and ``ended`` (seconds since the
        epoch).
    """
    from ..io.memory import release_free_memory

    row: dict = {"status": "done", "frames": 0, "face_frames": 0, "seconds": {},
                 "error": "", "host": socket.gethostname(), "pid": os.getpid(),
                 "started": time.time()}
    outputs = outputs_of(Path(outdir), name, steps)
    try:
        if not os.path.isfile(path):
            raise FacemimeError(f"no such file: {path!r}")
        for out in outputs.values():
            out.parent.mkdir(parents=True, exist_ok=True)
        _steps(path, steps, outputs, model_path, landmarker, row)
    except NoFaceError as exc:
        row.update(status="no face", error=str(exc))
    except FacemimeError as exc:
        row.update(status="failed", error=str(exc).splitlines()[0] if str(exc) else
                   type(exc).__name__)
    except Exception as exc:
        text = str(exc).strip().splitlines()
        row.update(status="failed", error=f"{type(exc).__name__}: {text[0] if text else ''}"
                   .rstrip(": "))
    finally:
        release_free_memory()
        row["ended"] = time.time()
    return row


def failure(error: str, *, started: float | None = None) -> dict:
    """The fields of an input that failed before its steps ran (as :func:`run_steps`)."""
    now = time.time()
    return {"status": "failed", "frames": 0, "face_frames": 0, "seconds": {},
            "error": error, "host": socket.gethostname(), "pid": os.getpid(),
            "started": now if started is None else started, "ended": now}


def _timed(row: dict, step: str, start: float) -> None:
    row["seconds"][step] = round(time.perf_counter() - start, 3)


def _steps(path, steps, outputs, model_path, landmarker, row) -> None:
    from ..export.csvfile import write_csv
    from ..fitting import fit
    from ..model.files import load_candide
    from ..tracking.tracker import track

    start = time.perf_counter()
    tracked = track(path, landmarker=landmarker)
    row["frames"], row["face_frames"] = tracked.n_frames, int(tracked.success.sum())
    tracked.save(outputs["track"])
    _timed(row, "track", start)
    if "fit" not in steps:
        return
    start = time.perf_counter()
    model = load_candide(model_path)
    performance = fit(tracked, model)
    del tracked
    performance.save(outputs["fit"])
    _timed(row, "fit", start)
    for step in steps:
        if not step.startswith("export:"):
            continue
        start = time.perf_counter()
        if step == "export:csv":
            write_csv(outputs[step], performance)
        elif step == "export:livelink":
            from ..export.livelink import write_livelink

            write_livelink(outputs[step], performance)
        else:
            from ..export.gltf import write_gltf

            write_gltf(outputs[step], performance, model)
        _timed(row, step, start)
