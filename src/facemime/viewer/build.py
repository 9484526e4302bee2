"""Building the web viewer's folder: the page, the face, the curves and the driver video.

:func:`build_view` writes ``index.html`` and ``viewer.js`` (three.js and the page's code,
bundled by ``make viewer`` from ``js/viewer.js`` and the project's ``package.json`` into
this package's ``static/``), ``face.glb`` (the glTF export), ``data.json`` (times and
action-unit curves for the plot) and ``driver.mp4`` (the driver video, transcoded to
H.264 where a browser could not play it). Nothing is fetched from elsewhere: the page
works offline.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import FacemimeError, OutputError
from ..io.files import _umask, existing_file
from ..model.candide import CandideModel
from ..performance import Performance, find_source, names_a_video
from ..retarget.target import Target

__all__ = ["VIEW_FORMAT", "MARKER", "build_view", "view_data", "viewer_script",
           "browser_playable", "driver_video", "find_driver", "ViewerNotBuiltError"]

log = logging.getLogger(__name__)

VIEW_FORMAT = "facemime.view/1"
#: A file in the folder that says it was made by :func:`build_view` (and may be replaced).
MARKER = ".facemime-view"


class ViewerNotBuiltError(FacemimeError):
    """The viewer's JavaScript bundle is not in the package (``make viewer`` builds it)."""


def viewer_script() -> Path:
    """The bundled ``viewer.js`` in the package's static files.

    Raises
    ------
    ViewerNotBuiltError
        If it has not been built (it needs npm: ``make viewer``).
    """
    path = Path(str(resources.files("facemime.viewer") / "static" / "viewer.js"))
    if not path.is_file():
        raise ViewerNotBuiltError(
            f"this facemime has no viewer JavaScript ({path} is missing): it was built "
            "without npm; install a wheel made by 'make dist', or run 'make viewer' in a "
            "source folder")
    return path


def driver_video(path: str | os.PathLike[str]) -> Path:
    """``path`` of a driver video to show, checked before any work: it must be a file.

    Raises
    ------
    InputError
        If there is no such file.
    """
    return existing_file(path, "driver video")


def find_driver(performance: Performance, beside: str | os.PathLike[str],
                driver: str | os.PathLike[str] | None = None) -> Path | None:
    """The driver video to show beside a performance.

    Parameters
    ----------
    performance : Performance
    beside : path-like
        The performance's ``PERF.json``: its source video is looked for as written,
        then beside it (:func:`~facemime.performance.find_source`).
    driver : path-like, optional
        The video to show instead (checked by :func:`driver_video`).

    Returns
    -------
    Path or None
        None where the source video is in neither place (with a warning).
    """
    if driver is not None:
        return driver_video(driver)
    found = find_source(performance.source, beside=beside)
    if found is None and names_a_video(performance.source):
        log.warning("the driver video %s is not there (nor beside %s): showing the face "
                    "only (--driver VIDEO names it)", performance.source["path"],
                    os.fspath(beside))
    return found


def browser_playable(path: str | os.PathLike[str]) -> bool:
    """Whether a browser plays ``path`` as it is: an MP4 of H.264 in yuv420p (or none)."""
    import av

    if Path(path).suffix.lower() not in (".mp4", ".m4v"):
        return False
    try:
        with av.open(str(path)) as container:
            streams = container.streams.video
            if not streams:
                return False
            context = streams[0].codec_context
            return context.name == "h264" and str(context.pix_fmt) == "yuv420p"
    except (av.error.FFmpegError, OSError):
        return False


def _transcode(source: Path, out: Path, fps: float) -> None:
    """Re-encode a video as H.264 / yuv420p / faststart MP4 (every frame, in order)."""
    from ..io.video import VideoWriter
    from ..tracking.frames import open_frames

    with VideoWriter(out, fps=fps, crf=23) as video:
        for frame in open_frames(source):
            video.write(frame.image)


#: The panels of the page's plot for ARKit's channels, by the start of their names.
ARKIT_GROUPS = (("mouth", ("jaw", "mouth", "tongue")), ("eyes", ("eye",)),
                ("brows", ("brow",)), ("cheeks and nose", ("cheek", "nose")))


def unit_groups(unit_ids: tuple[str, ...]) -> list[dict]:
    """The plot's panels for CANDIDE units: the face regions of
    ``data/neutral_regions.toml`` (mouth, eyes, brows), then any other."""
    from ..fitting.neutral import load_region_table

    table = load_region_table()
    regions: dict[str, list[int]] = {}
    for k, unit in enumerate(unit_ids):
        regions.setdefault(table.unit_region(unit) or "other", []).append(k)
    return [{"name": name, "units": units} for name, units in regions.items()]


def channel_groups(names: tuple[str, ...]) -> list[dict]:
    """The plot's panels for ARKit's channels (:data:`ARKIT_GROUPS`)."""
    out = []
    for group, starts in ARKIT_GROUPS:
        units = [k for k, n in enumerate(names) if n.startswith(starts)]
        if units:
            out.append({"name": group, "units": units})
    return out


def view_data(performance: Performance, *, video: str | None, title: str,
              relative: bool = False, channels=None,
              units: tuple[tuple[str, ...], tuple[str, ...], np.ndarray] | None = None) -> dict:
    """The ``data.json`` of the page: times, the curves, their names and their panels.

    The curves are the morph weights of the mask's units; or ``units``' (ids, names,
    (n, J) weights: a target's, :func:`facemime.retarget.animate.target_actions`); or
    with ``channels`` (:class:`~facemime.channels.Channels`, a rig's) those channels,
    gaps filled.
    """
    from ..export.gltf import weight_track

    if channels is None:
        if units is None:
            ids, names = performance.action_unit_ids, performance.action_unit_names
            weights = weight_track(performance, relative=relative)
        else:
            ids, names, weights = units
        units_ = [{"id": u, "name": n} for u, n in zip(ids, names, strict=True)]
        groups = unit_groups(ids)
    else:
        weights = channels.filled()
        units_ = [{"id": n, "name": ""} for n in channels.names]
        groups = channel_groups(channels.names)
    return {
        "format": VIEW_FORMAT,
        "title": title,
        "fps": float(performance.source.get("fps") or 25.0),
        "time": np.round(performance.time, 6).tolist(),
        "offset": float(performance.time[0]),
        "success": np.asarray(performance.success, bool).tolist(),
        "units": units_,
        "groups": groups,
        "weights": (np.round(weights, 5) + 0.0).tolist(),
        "glb": "face.glb",
        "video": video,
    }


def _write_rig(path: Path, performance: Performance, rig: str | os.PathLike[str],
               target_map: dict[str, str] | None, source: str, head_motion: bool):
    """Write the animated rig as ``face.glb``; its channels, for the curves."""
    from ..channels import arkit_channels
    from ..export.rig import animate_rig, read_rig, write_rig

    found = read_rig(rig)
    animate_rig(found, performance, source=source, target_map=target_map,
                head_motion=head_motion)
    write_rig(found, path)
    return arkit_channels(performance, source)


def build_view(folder: str | os.PathLike[str] | None, performance: Performance,
               model: CandideModel, *, target: Target | None = None,
               driver: str | os.PathLike[str] | None = None, head_motion: bool = False,
               relative: bool = False, rig: str | os.PathLike[str] | None = None,
               target_map: dict[str, str] | None = None, channels: str = "fit") -> Path:
    """Write the viewer's folder for a performance.

    Parameters
    ----------
    folder : path-like or None
        Where to put it: a new folder, or one a previous call made (it is replaced).
        None: a new temporary folder (the caller removes it).
    performance : Performance
    model : CandideModel
    target : Target, optional
        The face to animate (default: the bare mask).
    driver : path-like, optional
        The driver video, shown beside the face; copied if a browser plays it,
        transcoded to H.264 MP4 otherwise.
    head_motion : bool, default False
        Move the face's head as the driver's moves.
    relative : bool, default False
        Action units relative to the driver's neutral frame, as ``animate`` uses them;
        with a target, its face as ``animate`` draws it (contacts included).
    rig : path-like, optional
        The user's character (``.glb``, ``.gltf``, ``.vrm``) to show instead of the mask,
        animated as ``facemime export --rig`` animates it (:mod:`facemime.export.rig`);
        the curves are then its ARKit channels.
    target_map : dict, optional
        With ``rig``: rig target names to ARKit channels.
    channels : {'fit', 'mediapipe', 'blend'}
        With ``rig``: where the channels come from.

    Returns
    -------
    Path
        The folder, complete: it is built beside under a temporary name and renamed.

    Raises
    ------
    ViewerNotBuiltError
        If the viewer's JavaScript has not been built.
    InputError
        If the driver video is missing.
    OutputError
        If ``folder`` exists and was not made by this function.
    """
    from ..export.gltf import write_gltf

    script = viewer_script()
    if driver is not None:
        driver = driver_video(driver)
    final = None if folder is None else Path(folder)
    if final is not None:
        if final.exists() and not (final / MARKER).is_file():
            if not final.is_dir() or any(final.iterdir()):
                raise OutputError(f"{str(final)!r} exists and is not a facemime view folder: "
                                  "choose a new folder")
        parent = final.parent if str(final.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"output folder {str(parent)!r} does not exist")
        work = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".part", dir=parent))
    else:
        work = Path(tempfile.mkdtemp(prefix="facemime-view-"))
    try:
        shutil.copyfile(Path(str(resources.files("facemime.viewer") / "index.html")),
                        work / "index.html")
        shutil.copyfile(script, work / "viewer.js")
        legal = script.with_name("viewer.js.LEGAL.txt")
        if legal.is_file():  # the licences of what the bundle holds (three.js)
            shutil.copyfile(legal, work / "viewer.js.LEGAL.txt")
        driven = track = None
        if rig is None and target is not None and relative:
            from ..retarget.animate import target_actions

            ids, alpha = target_actions(performance, model, target)
            track = ids, tuple(model.action_unit_names[model.action_unit_index(u)]
                               for u in ids), alpha
        if rig is None:
            write_gltf(work / "face.glb", performance, model, target=target,
                       head_motion=head_motion, relative=relative)
        else:
            driven = _write_rig(work / "face.glb", performance, rig, target_map, channels,
                                head_motion)
        video = None
        if driver is not None:
            video = "driver.mp4"
            if browser_playable(driver):
                shutil.copyfile(driver, work / video)
            else:
                log.info("transcoding %s to H.264 for the browser", driver)
                _transcode(Path(driver), work / video,
                           float(performance.source.get("fps") or 25.0))
        name = Path(str(performance.source.get("path") or "performance")).name
        face = target.name if target is not None else Path(rig).name if rig else None
        title = name + (f" \u2192 {face}" if face else "")
        with open(work / "data.json", "w", encoding="utf-8") as f:
            json.dump(view_data(performance, video=video, title=title, relative=relative,
                                channels=driven, units=track), f, separators=(",", ":"),
                      allow_nan=False)
        (work / MARKER).write_text("made by facemime view; may be replaced by it\n")
        os.chmod(work, 0o777 & ~_umask())  # mkdtemp made it private
        if final is None:
            return work
        if final.exists():
            shutil.rmtree(final)
        os.replace(work, final)
        return final
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
