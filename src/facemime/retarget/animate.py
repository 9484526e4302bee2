"""``facemime animate``: other faces making the driver's expressions, frame by frame.

:func:`animation_frames` turns a :class:`~facemime.performance.Performance` and one or
more :class:`~facemime.retarget.target.Target` faces into video frames: a grid of the driver
frame (with its fitted mesh) and each target's views, labelled; :func:`write_animation`
writes them as an MP4 or one still. :func:`demo_performance` is the scripted sequence of
``facemime demo``.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._checks import frame_number
from ..errors import OptionError
from ..fitting.result import image_vertices
from ..model.candide import (
    CandideModel,
    euler_degrees,
    relative_rotation,
    rotation_matrix_degrees,
)
from ..performance import SCRIPTED, Performance
from ..performance.series import ease_low_confidence, fill_missing, relative_actions, relative_gaze
from ..render import get_renderer
from ..render.compose import (
    BACKGROUND,
    ViewSettings,
    fit_into,
    front_view,
    grid,
    profile_frame,
    profile_view,
)
from ..render.draw import draw_mesh
from ..render.mouth import LOOP
from ..tracking.tracker import ProgressCallback
from .contacts import contact_alpha
from .target import Target

__all__ = ["AnimationOptions", "animation_frames", "write_animation", "check_animation_output",
           "target_meshes", "target_actions", "demo_performance", "VIEWS", "VIDEO_PRESET"]

#: The views of each target: straight on, and turned by ``ViewSettings.yaw``.
VIEWS = ("front", "profile")

#: x264 preset of the animation's MP4. Encoding runs beside the rendering, on the
#: same cores: ``superfast`` takes about a third less time a frame than ``veryfast``
#: (8.9 against 13.2 ms of CPU for 1536x512 frames on the machine this was tuned
#: on) for files about twice as large at the same quality (crf).
VIDEO_PRESET = "superfast"


@dataclass(frozen=True)
class AnimationOptions:
    """What an animation shows.

    Attributes
    ----------
    views : tuple of str
        ``front``, ``profile`` or both (:data:`VIEWS`), per target; text is read as a
        comma-separated list (``"front,profile"``).
    settings : ViewSettings
        Size, profile yaw, lighting, antialiasing.
    driver : bool
        Show the driver frame as the first cell.
    overlay : bool
        Draw the fitted mesh over the driver frame.
    head_motion : bool
        Move the targets' heads with the driver's (rotation, scale, translation) in the
        front view.
    contacts : bool
        Carry closures over as closures (:func:`target_meshes`).
    gaze : bool
        Move the targets' irises where the driver looks (where the performance has gaze
        and the photo's irises are known).

    Raises
    ------
    OptionError
        If ``views`` names no view, or one that is not in :data:`VIEWS`.
    """

    views: tuple[str, ...] = VIEWS
    settings: ViewSettings = ViewSettings()
    driver: bool = True
    overlay: bool = True
    head_motion: bool = False
    contacts: bool = True
    gaze: bool = True

    def __post_init__(self) -> None:
        views = self.views
        if isinstance(views, str):
            views = tuple(v.strip() for v in views.split(",") if v.strip())
        views = tuple(views)
        if not views or any(v not in VIEWS for v in views):
            raise OptionError("{0} must be {choices} or {both}, got {value!r}", "views",
                              choices=", ".join(VIEWS), both=",".join(VIEWS),
                              value=self.views)
        object.__setattr__(self, "views", views)


def target_meshes(performance: Performance, model: CandideModel, target: Target, *,
                  contacts: bool = True, frames: slice | None = None) -> np.ndarray:
    """Per-frame target masks (Eq. 5), with the contacts carried over.

    Parameters
    ----------
    performance : Performance
    model : CandideModel
    target : Target
    contacts : bool, default True
        Transfer the eyes' closure fractions, the lips' touching and the corners' lift
        in proportion to the mouth (:func:`facemime.retarget.contacts.contact_alpha`) instead of
        the bare displacements.
    frames : slice, optional
        Only these frames (each frame's mask depends on the others only through the
        filled gaps, which are filled over the whole performance first).

    Returns
    -------
    (n, V, 3) ndarray
        ``g0 + S sigma_target + A alpha``, with ``alpha`` the target photo's own action
        units plus the driver's relative to its neutral, and the contact corrections;
        frames without a face hold the last expression for a second, then ease back to
        neutral.
    """
    actions = driver_motion(performance)
    return _masks(performance, model, target, actions if frames is None else actions[frames],
                  contacts)


def driver_motion(performance: Performance) -> np.ndarray:
    """(n, K) the driver's action units relative to its neutral, gaps filled
    (:func:`~facemime.performance.series.fill_missing`): what a target adds to its face."""
    return fill_missing(relative_actions(performance), performance.success, performance.time)


def target_actions(performance: Performance, model: CandideModel, target: Target, *,
                   contacts: bool = True) -> tuple[tuple[str, ...], np.ndarray]:
    """The target's action units at every frame, as :func:`animation_frames` draws them.

    Parameters
    ----------
    performance : Performance
        The driver; its frames of low confidence are eased over, as ``animate`` does.
    model : CandideModel
    target : Target
    contacts : bool, default True
        With the contact corrections (:func:`target_meshes`).

    Returns
    -------
    unit_ids : tuple of str, length J
        The performance's units, then the model's other units that move the target
        anywhere (its photo's own rest units and the contacts' lids, lips and corners),
        in the model's order.
    alpha : (n, J) ndarray
        Their coefficients, CANDIDE's units: ``g0 + S sigma_target + A alpha`` is the
        target's mask in each frame (frames without a face filled as the animation
        fills them).
    """
    performance = ease_low_confidence(performance)
    motion = driver_motion(performance)
    alpha = np.concatenate([_alpha(performance, model, target, motion[i:i + MASK_CHUNK], contacts)
                            for i in range(0, max(len(motion), 1), MASK_CHUNK)])
    listed = [model.action_unit_index(u) for u in performance.action_unit_ids]
    others = [int(k) for k in np.flatnonzero(np.any(alpha != 0.0, axis=0)) if k not in listed]
    keep = listed + others
    return tuple(model.action_unit_ids[k] for k in keep), alpha[:, keep]


def _alpha(performance: Performance, model: CandideModel, target: Target,
           actions: np.ndarray, contacts: bool) -> np.ndarray:
    """(m, K) the target's units over all the model's for frames whose driver motion is
    ``actions`` (m, J): its rest units, the motion, and the contacts' corrections."""
    alpha = target.rest_alpha + model.full_alpha(performance.action_unit_ids, actions)
    if not contacts or not performance.success.any():
        return alpha
    g = model.deform(sigma=target.shape_units, alpha=alpha)
    neutral = np.nan_to_num(performance.reference_actions)
    ids = performance.action_unit_ids
    driver_rest = model.deform(sigma=performance.shape_units,
                               alpha=model.full_alpha(ids, neutral))
    driver = model.deform(sigma=performance.shape_units,
                          alpha=model.full_alpha(ids, neutral + actions))
    rest = model.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    return alpha + contact_alpha(model, g, rest, driver, driver_rest,
                                 target_lids=target.lid_ratio, target_alpha=target.rest_alpha)


def _masks(performance: Performance, model: CandideModel, target: Target,
           actions: np.ndarray, contacts: bool) -> np.ndarray:
    """The target's masks for frames whose driver motion is ``actions`` (m, K)."""
    return model.deform(sigma=target.shape_units,
                        alpha=_alpha(performance, model, target, actions, contacts))


class _MaskChunks:
    """A target's masks, made :data:`MASK_CHUNK` frames at a time as the frames are drawn:
    a long video keeps a few chunks of masks, not one for every frame."""

    def __init__(self, performance: Performance, model: CandideModel, target: Target,
                 motion: np.ndarray, contacts: bool):
        self._args = (performance, model, target)
        self._motion, self._contacts = motion, contacts
        self._held: dict[int, np.ndarray] = {}
        self._lock = threading.Lock()

    def __getitem__(self, i: int) -> np.ndarray:
        k = i // MASK_CHUNK
        with self._lock:
            chunk = self._held.get(k)
            if chunk is None:
                rows = slice(k * MASK_CHUNK, (k + 1) * MASK_CHUNK)
                chunk = _masks(*self._args, self._motion[rows], self._contacts)
                self._held[k] = chunk
                for old in [c for c in self._held if c < k - 1]:
                    del self._held[old]  # frames are drawn in order, a few at a time
        return chunk[i - k * MASK_CHUNK]


#: Frames of masks made at a time (:class:`_MaskChunks`).
MASK_CHUNK = 128


class _DriverMesh:
    """The driver's fitted mesh in frame ``i`` (``[i]``: (V, 2) pixels, NaN without a
    face): the fit's where it kept them, else posed when a frame is drawn."""

    def __init__(self, performance: Performance, model: CandideModel):
        self._performance, self._model = performance, model

    def __getitem__(self, i: int) -> np.ndarray:
        kept = self._performance.vertices_2d
        if kept is not None:
            return kept[i]
        return image_vertices(self._performance, self._model, slice(i, i + 1))[0]


def _driver_cell(image: np.ndarray, mesh: np.ndarray | None, triangles: np.ndarray,
                 size: int) -> np.ndarray:
    from PIL import Image

    h, w = image.shape[:2]
    f, ox, oy = fit_into(w, h, size)
    shape = (max(1, round(w * f)), max(1, round(h * f)))
    if mesh is not None and np.isfinite(mesh).all():
        small = draw_mesh(image, mesh, triangles, size=shape)
    else:
        small = np.asarray(Image.fromarray(image).resize(shape, Image.Resampling.BILINEAR))
    cell = np.zeros((size, size, 3), np.uint8)
    y0, x0 = int(round(oy)), int(round(ox))
    cell[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
    return cell


def _head_pose(performance: Performance, target: Target, i: int
               ) -> tuple[float, np.ndarray, np.ndarray]:
    k = performance.neutral_frame if target.driver_frame is None else target.driver_frame
    if not performance.success[i]:
        return target.scale, target.rotation, target.translation
    ratio = performance.scale[i] / performance.scale[k]
    # The driver's motion since its neutral frame, then the photo's own pose.
    moved = relative_rotation(performance.rotation[i], performance.rotation[k])
    rotation = euler_degrees(moved @ rotation_matrix_degrees(target.rotation))
    shift = (performance.translation[i, :2] - performance.translation[k, :2]) * (
        target.scale / performance.scale[k])
    return target.scale * ratio, rotation, target.translation + shift


def animation_frames(
    performance: Performance,
    targets: list[Target],
    model: CandideModel,
    options: AnimationOptions = AnimationOptions(),
    *,
    driver_images: Iterable[np.ndarray] | None = None,
    frames: Iterable[int] | None = None,
) -> Iterator[np.ndarray]:
    """The frames of the animation, one grid image per driver frame.

    Parameters
    ----------
    performance : Performance
        The driver; its frames of low confidence are eased over
        (:func:`~facemime.performance.series.ease_low_confidence`).
    targets : list of Target
    model : CandideModel
    options : AnimationOptions
    driver_images : iterable of (H, W, 3) uint8, optional
        The driver's frames, in order (needed for the driver cell).
    frames : iterable of int, optional
        Only these frame indices (ascending), e.g. one still.

    Yields
    ------
    (H, W, 3) ndarray of uint8
        Sizes are multiples of ``options.settings.size``.
    """
    settings = options.settings
    triangles = model.oriented_triangles()
    performance = ease_low_confidence(performance)
    motion = driver_motion(performance)
    meshes = [_MaskChunks(performance, model, t, motion, options.contacts) for t in targets]
    rests = [model.deform(sigma=t.shape_units, alpha=t.rest_alpha) for t in targets]
    framing = [profile_frame(rest, settings.yaw, settings.size,
                             triangles=triangles if settings.head else None) for rest in rests]
    gaze = relative_gaze(performance) if options.gaze else None
    show_driver = options.driver and driver_images is not None
    mouths = settings.mouth == "driver" and driver_images is not None
    driver_mesh = _DriverMesh(performance, model) if (show_driver and options.overlay) \
        or mouths else None
    wanted = None if frames is None else set(frames)
    images = iter(driver_images) if driver_images is not None and (show_driver or mouths) \
        else None

    def render(i: int, image: np.ndarray | None) -> np.ndarray:
        cells, labels = [], []
        missing = not performance.success[i]
        if show_driver:
            if image is None:  # the driver's frames ran out before its performance
                cell = np.empty((settings.size, settings.size, 3), np.uint8)
                cell[:] = BACKGROUND
                cells.append(cell)
                labels.append("driver (no frame)")
            else:
                cells.append(_driver_cell(image, None if driver_mesh is None or not options.overlay
                                          else driver_mesh[i], model.triangles, settings.size))
                labels.append("driver (no face: holding)" if missing else "driver")
        look = None if gaze is None else gaze[i]
        mouth = None
        if mouths and image is not None and driver_mesh is not None and not missing \
                and np.isfinite(driver_mesh[i]).all():
            mouth = (image, driver_mesh[i][list(LOOP)])
        for t, target, g in zip(range(len(targets)), targets, meshes, strict=True):
            for view in options.views:
                if view == "front":
                    pose = _head_pose(performance, target, i) if options.head_motion else None
                    cells.append(front_view(target, g[i], triangles, settings, pose=pose,
                                            rest=rests[t], gaze=look, driver=mouth))
                else:
                    cells.append(profile_view(target, g[i], triangles, settings, framing[t],
                                              rest=rests[t], gaze=look))
                labels.append(f"{target.name} {view}" + (" (no driver face)" if missing else ""))
        return grid(cells, labels)

    # Frames are made on every core, a few ahead, and yielded in order: numpy releases
    # the GIL, and the GL renderer queues its calls on a thread of its own, so one
    # frame's compositing overlaps the next one's rendering.
    get_renderer(settings.renderer)  # created here, once, not in a race between workers
    workers = os.cpu_count() or 1
    if workers == 1:
        for i in range(performance.n_frames):
            image = next(images, None) if images is not None else None
            if wanted is None or i in wanted:
                yield render(i, image)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending: deque = deque()
        for i in range(performance.n_frames):
            image = next(images, None) if images is not None else None
            if wanted is not None and i not in wanted:
                continue
            pending.append(pool.submit(render, i, image))
            if len(pending) > 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def _even(options: AnimationOptions) -> AnimationOptions:
    """The options with each view's size rounded up to even (H.264 in yuv420p)."""
    size = options.settings.size
    if size % 2 == 0:
        return options
    return dataclasses.replace(options, settings=dataclasses.replace(options.settings,
                                                                     size=size + 1))


def check_animation_output(output: str | os.PathLike[str], *, still: int | None = None
                           ) -> Path:
    """Check, before any work, an animation's output: an MP4, or the PNG of a still.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        If the output cannot be written.
    OptionError
        If it does not end in ``.mp4`` (``.png`` with ``still``), or ``still`` is not a
        frame number.
    """
    from ..io import check_writable

    output = check_writable(output)
    suffix = output.suffix.lower()
    if still is not None:
        frame_number(still, "still")
        if suffix != ".png":
            raise OptionError("with {0} the output must end in .png, got {value!r}", "still",
                              value=str(output))
    elif suffix != ".mp4":
        raise OptionError("animate output must end in .mp4 (or .png with {0}), got {value!r}",
                          "still", value=str(output))
    return output


def write_animation(
    performance: Performance,
    targets: list[Target],
    model: CandideModel,
    options: AnimationOptions,
    output: str | os.PathLike[str],
    *,
    driver_frames: str | os.PathLike[str] | None = None,
    still: int | None = None,
    frames_dir: str | os.PathLike[str] | None = None,
    fps: float | None = None,
    progress: ProgressCallback | None = None,
) -> Path:
    """Render the animation and write it as an MP4 (and PNG frames), or one still PNG.

    Parameters
    ----------
    performance : Performance
        The driver.
    targets : list of Target
    model : CandideModel
    options : AnimationOptions
        What it shows; each view's size is rounded up to even.
    output : path-like
        The MP4 (H.264, at the driver's frame rate, default 25), or the PNG of ``still``;
        written whole or not at all.
    driver_frames : path-like, optional
        The driver's video (or frames), for the driver cell and ``mouth='driver'``.
    still : int, optional
        Write this frame only, as a PNG.
    frames_dir : path-like, optional
        An existing folder to write every frame into as ``frame_000000.png``, ...
    fps : float, optional
        Frame rate of ``driver_frames`` where it is an image sequence.
    progress : callable, optional
        ``progress(done, total)`` after each video frame.

    Returns
    -------
    Path

    Raises
    ------
    OptionError
        For ``mouth='driver'`` without the driver's frames, or a still out of range.
    UsageError
        For a renderer that is not available.
    """
    from PIL import Image

    from ..io import atomic_output
    from ..io.video import VideoWriter
    from ..tracking.frames import open_frames

    options = _even(options)
    output = Path(output)
    settings = options.settings
    get_renderer(settings.renderer)  # fail early if a named renderer is missing
    if settings.mouth == "driver" and driver_frames is None:
        raise OptionError("{0} driver needs the driver's frames: give its video (or a "
                          "PERF.json whose source video is there)", "mouth")
    if still is not None:
        still = frame_number(still, "still")
        if still >= performance.n_frames:
            raise OptionError("{0} {value} is out of range: the driver has {n} frames",
                              "still", value=still, n=performance.n_frames)
    driver_images = None
    if (options.driver or settings.mouth == "driver") and driver_frames is not None:
        driver_images = (f.image for f in open_frames(driver_frames, fps=fps))
    if still is not None:
        image = next(animation_frames(performance, targets, model, options,
                                      driver_images=driver_images, frames=[still]))
        with atomic_output(output) as tmp:
            Image.fromarray(image).save(tmp, format="PNG")
        return output
    folder = None if frames_dir is None else Path(frames_dir)
    with VideoWriter(output, fps=performance.source.get("fps") or 25.0,
                     preset=VIDEO_PRESET) as video:
        frames = animation_frames(performance, targets, model, options,
                                  driver_images=driver_images)
        for i, image in enumerate(frames):
            video.write(image)
            if folder is not None:
                Image.fromarray(image).save(folder / f"frame_{i:06d}.png")
            if progress is not None:
                progress(i + 1, performance.n_frames)
    return output


def demo_performance(model: CandideModel, *, fps: float = 25.0) -> Performance:
    """A scripted performance: neutral, surprise, smile, then speech (about 8 s).

    Surprise raises the brows and upper lids and drops the jaw; the smile raises and
    stretches the lip corners; speech opens and closes the jaw at syllable rate.
    """
    units = ("AUV11", "AUV5", "AUV10", "AUV2", "AUV0", "AUV14", "AUV3",
             "FAP31", "FAP32", "FAP12", "FAP13", "FAP53", "FAP54")
    poses = {
        "neutral": {},
        "surprise": {"AUV11": 0.75, "AUV5": 1.0, "AUV10": 1.0, "FAP31": 0.12, "FAP32": 0.12},
        "smile": {"AUV2": 0.8, "AUV0": 0.25, "FAP12": 0.06, "FAP13": 0.06, "FAP53": 0.04,
                  "FAP54": 0.04, "AUV11": 0.08},
    }
    script = [("neutral", 1.0), ("surprise", 1.8), ("neutral", 1.0), ("smile", 1.8),
              ("neutral", 0.6)]
    rows: list[np.ndarray] = []
    previous = np.zeros(len(units))
    for name, seconds in script:
        goal = np.array([poses[name].get(u, 0.0) for u in units])
        n = int(round(seconds * fps))
        for j in range(n):
            x = min(1.0, j / (0.3 * fps))  # ease in over 0.3 s, then hold
            rows.append(previous + (goal - previous) * (3 * x * x - 2 * x ** 3))
        previous = goal
    speech = int(round(2.4 * fps))
    for j in range(speech):
        t = j / fps
        row = np.zeros(len(units))
        row[0] = 0.35 * max(0.0, np.sin(2 * np.pi * 3.2 * t)) ** 0.8  # AUV11, ~3 syllables/s
        row[3] = 0.15 * max(0.0, np.sin(2 * np.pi * 1.1 * t))  # AUV2
        rows.append(row)
    rows.append(np.zeros(len(units)))
    actions = np.array(rows)
    n = len(actions)
    return Performance(
        source={"path": SCRIPTED, "frames": n, "fps": fps, "width": 0, "height": 0},
        model={"name": "CANDIDE-3", "version": model.version, "sha256": model.sha256},
        method="script",
        neutral_frame=0,
        neutral_frame_chosen="given",
        shape_unit_ids=model.shape_unit_ids,
        shape_unit_names=model.shape_unit_names,
        shape_units=np.zeros(model.n_shape_units),
        shape_units_fitted=(),
        action_unit_ids=units,
        action_unit_names=tuple(model.action_unit_names[model.action_unit_index(u)]
                                for u in units),
        time=np.arange(n) / fps,
        success=np.ones(n, bool),
        scale=np.ones(n),
        rotation=np.zeros((n, 3)),
        translation=np.zeros((n, 2)),
        actions=actions,
        residual=np.zeros(n),
        eye_distance=np.ones(n),
    )
