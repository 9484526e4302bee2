"""Finding the model files facemime needs, and checking them.

Neither model ships inside facemime.

CANDIDE-3 (``candide3.wfm``, J. Ahlberg, Linkoping University) is not redistributed
because its terms of use are unstated. It is resolved, in this order, from

1. an explicit path (the ``--candide`` flag),
2. the ``FACEMIME_CANDIDE`` environment variable,
3. the user cache (``candide3.wfm`` in :func:`cache_dir`),
4. a download from the official CANDIDE site (``FACEMIME_CANDIDE_URL`` overrides the
   address), stored in the cache only after its sha256 and its contents check out.

Google's MediaPipe face landmarker (``face_landmarker.task``, Apache-2.0) is resolved
the same way: from

1. an explicit path (``--landmarker``),
2. the ``FACEMIME_LANDMARKER`` environment variable,
3. the user cache (``face_landmarker.task`` in :func:`cache_dir`),
4. a download from Google's published address (``FACEMIME_LANDMARKER_URL`` overrides
   it), stored in the cache only after its sha256 and its members check out.

The cache folder is ``FACEMIME_CACHE_DIR`` if set, else the platform's user cache
folder for ``facemime``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import urllib.error
import urllib.request
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..errors import InputError, ModelError, ModelNotFoundError, OutputError
from ..io import atomic_output
from .candide import CandideModel

__all__ = [
    "CANDIDE_SHA256",
    "LANDMARKER_SHA256",
    "ModelFile",
    "cache_dir",
    "resolve_candide",
    "resolve_landmarker",
    "load_candide",
    "describe_landmarker",
]

log = logging.getLogger(__name__)

CANDIDE_FILENAME = "candide3.wfm"
CANDIDE_SHA256 = "1c45d6cb16856058bacfb5a67474f2263ee906290b42ed306c8957576da13aba"
CANDIDE_URL = "http://www.icg.isy.liu.se/candide/candide3.wfm"
#: What the official CANDIDE-3.1.6 holds: checked on every download.
CANDIDE_COUNTS = {"vertices": 113, "triangles": 184, "action_units": 65, "shape_units": 14}

LANDMARKER_FILENAME = "face_landmarker.task"
LANDMARKER_SHA256 = "64184e229b263107bc2b804c6625db1341ff2bb731874b0bcc2fe6544e0bc9ff"
LANDMARKER_URL = (
    "https://storage.googleapis.com/mediapipe-models/face_landmarker/"
    "face_landmarker/float16/1/face_landmarker.task"
)
#: The files a face landmarker ``.task`` bundle must hold.
LANDMARKER_MEMBERS = (
    "face_detector.tflite",
    "face_landmarks_detector.tflite",
    "face_blendshapes.tflite",
    "geometry_pipeline_metadata_landmarks.binarypb",
)

DOWNLOAD_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class ModelFile:
    """A model file that was found, and how.

    Attributes
    ----------
    path : Path
        Where the file is.
    origin : str
        ``flag``, ``environment``, ``cache`` or ``download``.
    sha256 : str
        Checksum of its bytes.
    official : bool
        Whether the checksum is the official file's.
    """

    path: Path
    origin: str
    sha256: str
    official: bool


def cache_dir() -> Path:
    """The folder where downloaded models are kept (not created here)."""
    env = os.environ.get("FACEMIME_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("facemime", appauthor=False))


def sha256_of(path: Path) -> str:
    """Hex sha256 of a file's bytes (remembered while the file's size and time stay)."""
    st = Path(path).stat()
    return _sha256(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=32)
def _sha256(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _existing(path: str | os.PathLike[str], what: str, origin: str) -> Path:
    p = Path(path).expanduser()
    if not p.is_file():
        source = {"flag": "", "environment": f" (from ${what})"}.get(origin, "")
        state = "is a folder, not a file" if p.is_dir() else "does not exist"
        raise InputError(f"model file {str(p)!r}{source} {state}")
    return p


def _download(url: str, destination: Path, *, sha256: str, check: Callable[[Path], object]
              ) -> Path:
    """Fetch ``url`` into ``destination`` after checking sha256 and contents.

    Nothing is left in the cache unless both checks pass.
    """
    try:
        destination.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the model cache folder "
                          f"{str(destination.parent)!r}: {exc.strerror or exc}") from exc
    log.info("downloading %s", url)
    with atomic_output(destination) as tmp:
        try:
            with urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT_S) as response:
                with open(tmp, "wb") as out:
                    shutil.copyfileobj(response, out)
        except (urllib.error.URLError, OSError, ValueError) as exc:
            reason = (f"HTTP {exc.code} {exc.reason}" if isinstance(exc, urllib.error.HTTPError)
                      else getattr(exc, "reason", None) or exc)
            raise ModelNotFoundError(f"cannot download {url}: {reason}") from exc
        got = sha256_of(Path(tmp))
        if got != sha256:
            raise ModelError(f"download from {url} has sha256 {got}, expected {sha256}; not kept")
        try:
            check(Path(tmp))
        except ModelError as exc:
            raise ModelError(f"download from {url} is not usable ({exc.args[0]}); not kept"
                             ) from exc
    return destination


def _check_candide_contents(path: Path) -> CandideModel:
    from .wfm import read_wfm

    model = read_wfm(path)
    counts = {
        "vertices": model.n_vertices,
        "triangles": model.n_triangles,
        "action_units": model.n_action_units,
        "shape_units": model.n_shape_units,
    }
    if counts != CANDIDE_COUNTS:
        expected = CandideModel.summary_of(**CANDIDE_COUNTS)
        raise ModelError(f"the file is not CANDIDE-3.1.6: it has {model.summary()}, "
                         f"expected {expected}")
    return model


def resolve_candide(path: str | os.PathLike[str] | None = None, *, download: bool = True
                    ) -> ModelFile:
    """Find ``candide3.wfm``: flag, then environment, then cache, then download.

    Parameters
    ----------
    path : path-like, optional
        An explicit file (the ``--candide`` flag); it must exist.
    download : bool, default True
        Whether to fetch the file from the official site when no copy is found.

    Returns
    -------
    ModelFile

    Raises
    ------
    InputError
        If an explicit or environment path does not exist.
    ModelNotFoundError
        If no copy is found and it cannot be downloaded.
    ModelError
        If a download fails its checks.
    """
    if path is not None:
        found, origin = _existing(path, "candide", "flag"), "flag"
    elif os.environ.get("FACEMIME_CANDIDE"):
        found = _existing(os.environ["FACEMIME_CANDIDE"], "FACEMIME_CANDIDE", "environment")
        origin = "environment"
    else:
        cached = cache_dir() / CANDIDE_FILENAME
        if cached.is_file():
            found, origin = cached, "cache"
        elif not download:
            raise ModelNotFoundError(_candide_help("no copy in the cache and downloads are off"))
        else:
            url = os.environ.get("FACEMIME_CANDIDE_URL") or CANDIDE_URL
            try:
                found = _download(url, cached, sha256=CANDIDE_SHA256,
                                  check=_check_candide_contents)
            except ModelNotFoundError as exc:
                raise ModelNotFoundError(_candide_help(str(exc))) from exc
            origin = "download"
    digest = sha256_of(found)
    return ModelFile(found, origin, digest, digest == CANDIDE_SHA256)


def _candide_help(reason: str) -> str:
    return (
        f"CANDIDE-3 model not found ({reason}); download candide3.wfm from the CANDIDE "
        "site and pass --candide PATH or set FACEMIME_CANDIDE"
    )


def load_candide(path: str | os.PathLike[str] | None = None, *, download: bool = True
                 ) -> CandideModel:
    """Find, read and check the CANDIDE-3 model.

    Parameters
    ----------
    path : path-like, optional
        An explicit ``.wfm`` file; else see :func:`resolve_candide`.
    download : bool, default True
        Whether a missing model may be downloaded.

    Returns
    -------
    CandideModel
        The model; a file whose checksum is not the official 3.1.6 one is accepted
        (a user's edited mask) with a logged warning, as long as it parses.
    """
    from .wfm import read_wfm

    found = resolve_candide(path, download=download)
    model = read_wfm(found.path)
    if not found.official:
        log.warning("%s is not the official CANDIDE-3.1.6 (sha256 %s)", found.path, found.sha256)
    return model


def check_landmarker_bundle(path: Path) -> list[str]:
    """Check that ``path`` is a face landmarker ``.task`` bundle; return its members.

    Raises
    ------
    ModelError
        If it is not a zip bundle holding the face detector, landmark and blendshape
        models.
    """
    try:
        with zipfile.ZipFile(path) as bundle:
            names = bundle.namelist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise ModelError(f"{path} is not a MediaPipe .task bundle: {exc}") from exc
    missing = [m for m in LANDMARKER_MEMBERS if m not in names]
    if missing:
        raise ModelError(f"{path} is not a face landmarker bundle: it lacks {', '.join(missing)}")
    return names


def resolve_landmarker(path: str | os.PathLike[str] | None = None, *, download: bool = True
                       ) -> ModelFile:
    """Find ``face_landmarker.task``: flag, then environment, then cache, then download.

    Parameters
    ----------
    path : path-like, optional
        An explicit file (the ``--landmarker`` flag).
    download : bool, default True
        Whether to fetch it from Google's address when nothing else has it.

    Returns
    -------
    ModelFile

    Raises
    ------
    InputError, ModelNotFoundError, ModelError
        As for :func:`resolve_candide`; also when the file is not a landmarker bundle.
    """
    if path is not None:
        found, origin = _existing(path, "landmarker", "flag"), "flag"
    elif os.environ.get("FACEMIME_LANDMARKER"):
        found = _existing(os.environ["FACEMIME_LANDMARKER"], "FACEMIME_LANDMARKER", "environment")
        origin = "environment"
    else:
        cached = cache_dir() / LANDMARKER_FILENAME
        if cached.is_file():
            found, origin = cached, "cache"
        elif not download:
            raise ModelNotFoundError(
                "face landmarker model not found (no copy in the cache and downloads are "
                "off); pass --landmarker PATH or set FACEMIME_LANDMARKER"
            )
        else:
            url = os.environ.get("FACEMIME_LANDMARKER_URL") or LANDMARKER_URL
            found = _download(url, cached, sha256=LANDMARKER_SHA256,
                              check=check_landmarker_bundle)
            origin = "download"
    check_landmarker_bundle(found)
    digest = sha256_of(found)
    return ModelFile(found, origin, digest, digest == LANDMARKER_SHA256)


def describe_landmarker(found: ModelFile) -> str:
    """One line of what a landmarker bundle holds, for ``facemime models``."""
    members = check_landmarker_bundle(found.path)
    models = [m for m in members if m.endswith(".tflite")]
    return (
        f"478 landmarks, 52 blendshapes, head pose; {len(models)} networks "
        f"({', '.join(sorted(models))})"
    )
