"""Retargeting: another person's face, driven by a performance.

A :class:`Target` is a photo of a face, preferably neutral, with its own CANDIDE-3 fit:
shape units (who it is), scale, head rotation and translation (where it is in the photo),
and the
fitted 2D position of every vertex, which serves as the texture coordinates into the
photo. Each frame the target's mask is

    g = g0 + S sigma_target + A alpha_driver                                (Eq. 5)

so the target keeps its identity and the driver lends the expression. The driver's
action units are taken relative to its own neutral frame, so that a driver whose
neutral face has, say, a slightly open mouth does not leave the target's open.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .._arrays import readonly
from ..errors import InputError, NoFaceError
from ..model.candide import CandideModel, model_to_image
from ..performance import Performance
from .contacts import lid_ratio

__all__ = ["Target", "target_photo", "self_frame", "relative_actions", "relative_gaze", "rest_gaze",
           "ease_over", "ease_low_confidence", "fill_missing", "model_to_image"]

log = logging.getLogger(__name__)

def target_photo(path: str | os.PathLike[str]) -> Path:
    """``path`` of a target photo, checked before any work: it must be a file.

    Raises
    ------
    InputError
        If there is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"target photo {str(path)!r} does not exist")
    return path


#: Blendshapes that show an expression when strong (a smile, an open or rounded or
#: down-turned mouth). Squint and brow scores are left out: many neutral photos have
#: them high (measured on the shared target photos: up to 0.74).
EXPRESSIVE_BLENDSHAPES = ("mouthSmileLeft", "mouthSmileRight", "jawOpen", "mouthFunnel",
                          "mouthPucker", "mouthFrownLeft", "mouthFrownRight")
#: Score of any of them above which a target photo is reported as not neutral.
NON_NEUTRAL_SCORE = 0.45


@dataclass(frozen=True, eq=False)
class Target:
    """A face to animate: a photo and its CANDIDE-3 fit.

    Attributes
    ----------
    name : str
        A label (the photo's file name).
    image : (H, W, 3) ndarray of uint8
        The photo.
    shape_units : (L,) ndarray
        ``sigma`` of the target.
    scale : float
        Pixels per model unit in the photo.
    rotation : (3,) ndarray
        ``[yaw, pitch, roll]`` of the head in the photo, degrees, the convention of
        :class:`~facemime.performance.Performance` (the pose method's fit of the photo).
    translation : (2,) ndarray
        Image position of the model origin, pixels.
    uv : (V, 2) ndarray
        Each vertex's fitted position in the photo, pixels: the texture coordinates.
    rest_alpha : (K,) ndarray
        The action units fitted on the photo itself (its own expression), over all the
        model's units: the animation adds the driver's to these, so that at rest the
        mask lies exactly on the photo.
    lid_ratio : (2,) ndarray
        The photo's visible lid gap over its mask's, left and right eye
        (:func:`facemime.retarget.contacts.lid_ratio`; 1 where the photo's landmarks are not
        known): eyes close by the driver's fraction of what is seen.
    driver_frame : int or None
        For the driver's own face (``--target self``), the driver's frame the photo is:
        its head motion is measured from there (else from the driver's neutral frame).
    iris : (2, 3) ndarray or None
        Each iris's ``(x, y, radius)`` in the photo, pixels, left eye then right
        (MediaPipe's iris points; :func:`facemime.render.gaze.iris_circles`): the
        animation moves it where the driver looks. None where they are not known.
    """

    name: str
    image: np.ndarray
    shape_units: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    uv: np.ndarray
    rest_alpha: np.ndarray
    lid_ratio: np.ndarray | None = None
    driver_frame: int | None = None
    iris: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.iris is not None:
            object.__setattr__(self, "iris", readonly(self.iris, np.float64))
            if self.iris.shape != (2, 3):
                raise ValueError(f"iris must be (2, 3): (x, y, r) of each eye, got "
                                 f"{self.iris.shape}")
        ratio = np.ones(2) if self.lid_ratio is None else self.lid_ratio
        object.__setattr__(self, "lid_ratio", readonly(ratio, np.float64))
        if self.lid_ratio.shape != (2,):
            raise ValueError(f"lid_ratio must be (left, right), got {self.lid_ratio.shape}")
        object.__setattr__(self, "rest_alpha", readonly(self.rest_alpha, np.float64))
        object.__setattr__(self, "image", readonly(self.image, np.uint8))
        object.__setattr__(self, "shape_units", readonly(self.shape_units, np.float64))
        object.__setattr__(self, "translation",
                           readonly(np.asarray(self.translation, np.float64)[:2], np.float64))
        object.__setattr__(self, "rotation", readonly(self.rotation, np.float64))
        if self.rotation.shape != (3,):
            raise ValueError(f"rotation must be [yaw, pitch, roll], got {self.rotation.shape}")
        object.__setattr__(self, "uv", readonly(self.uv, np.float64))

    @classmethod
    def from_performance(cls, performance: Performance, image: np.ndarray, frame: int,
                         name: str, model: CandideModel, *,
                         landmarks: np.ndarray | None = None,
                         driver_frame: bool = False) -> Target:
        """A target from one fitted frame (``vertices_2d`` needed) and its image.

        ``landmarks`` (478, 2 or 3), MediaPipe's in that frame, give the lids' ratio;
        ``driver_frame``: the performance is the driver's own, and ``frame`` the one its
        head motion is measured from.
        """
        if performance.vertices_2d is None or not performance.success[frame]:
            raise ValueError(f"frame {frame} of the performance has no fitted vertices")
        ratio = iris = None
        if landmarks is not None and np.isfinite(landmarks).all():
            ratio = lid_ratio(landmarks, performance.vertices_2d[frame])
            if len(landmarks) >= 478:
                from ..render.gaze import iris_circles

                iris = iris_circles(landmarks)
        return cls(
            name=name,
            image=image,
            shape_units=performance.shape_units,
            scale=float(performance.scale[frame]),
            rotation=performance.rotation[frame],
            translation=performance.translation[frame],
            uv=performance.vertices_2d[frame],
            rest_alpha=model.full_alpha(performance.action_unit_ids,
                                        performance.actions[frame]),
            lid_ratio=ratio,
            driver_frame=int(frame) if driver_frame else None,
            iris=iris,
        )

    @classmethod
    def from_image(cls, image: np.ndarray, name: str, model: CandideModel, *,
                   landmarker: str | os.PathLike[str] | None = None) -> Target:
        """A target from an RGB array (e.g. a picture shipped inside a package)."""
        import tempfile

        from PIL import Image

        with tempfile.TemporaryDirectory(prefix="facemime-") as folder:
            path = Path(folder) / f"{Path(name).stem or 'target'}.png"
            Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
            target = cls.from_photo(path, model, landmarker=landmarker)
        return replace(target, name=name)

    @classmethod
    def from_photo(cls, path: str | os.PathLike[str], model: CandideModel, *,
                   landmarker: str | os.PathLike[str] | None = None) -> Target:
        """Track a photo (IMAGE mode), fit its shape units and pose.

        Several faces: the largest is taken, with a warning. A visibly non-neutral
        face (by its blendshape scores) is accepted with a warning.

        Raises
        ------
        InputError
            If the photo cannot be read or holds no face (exit code 2, naming the file).
        """
        from ..fitting import fit
        from ..tracking.frames import open_frames
        from ..tracking.tracker import FaceCounter, track

        path = target_photo(path)
        reader = open_frames(path)
        if not reader.info.is_still:
            raise InputError(f"target {str(path)!r} must be a photo, not a "
                             f"{reader.info.kind}")
        image = next(iter(reader)).image
        try:
            tracked = track(reader, landmarker=landmarker)
        except NoFaceError:
            raise InputError(f"target photo {str(path)!r} shows no face") from None
        from ..model.files import resolve_landmarker

        counter = FaceCounter(resolve_landmarker(landmarker).path)
        try:
            faces = counter.count(image)
        finally:
            counter.close()
        if faces > 1:
            log.warning("%s shows %d faces: animating the largest", path.name, faces)
        names = tracked.blendshape_names
        strong = [(float(tracked.blendshapes[0, names.index(n)]), n)
                  for n in EXPRESSIVE_BLENDSHAPES if n in names]
        score, channel = max(strong, default=(0.0, ""))
        if score > NON_NEUTRAL_SCORE:
            log.warning("%s does not look neutral (%s %.2f): the animation starts from its "
                        "expression", path.name, channel, score)
        performance = fit(tracked, model, neutral_frame=0, vertices=True)
        return cls.from_performance(performance, image, 0, path.name, model,
                                    landmarks=tracked.landmarks[0])


#: Largest |yaw| and |pitch| (degrees) of a frame ``--target self`` may take as its photo
#: (the pose method's frontal frames are within 12; a clip's mouth may rest only in
#: frames turned up to 30).
SELF_MAX_TURN = 15.0


def self_frame(performance: Performance) -> int:
    """The driver's own frame to animate as a target (``--target self``).

    Its texture is the face every frame shows, so its lips should be closed and its eyes
    open, and it should face the camera: the first of the mouth's rest frames within
    :data:`SELF_MAX_TURN` of frontal that is also one of the eyes' (the neutrality
    report of the pose method), else the mouth's first such, else the neutral frame.
    The identity frames may have parted lips where a clip rests nowhere (Bill Clinton's
    most neutral frame is open by 0.12 model units): closing that mouth would still show
    the dark inside the photo's lips.
    """
    report = performance.neutrality
    mouth = report.get("mouth")
    if mouth is None or not mouth.ok or not mouth.frames:
        return performance.neutral_frame
    eyes = report.get("eyes")
    rested = set(eyes.frames) if eyes is not None and eyes.ok else set()
    turn = np.abs(np.asarray(performance.rotation, dtype=np.float64)[:, :2]).max(axis=1)
    usable = [f for f in mouth.frames if 0 <= f < performance.n_frames
              and performance.success[f] and turn[f] <= SELF_MAX_TURN]
    if not usable:
        return performance.neutral_frame
    both = [f for f in usable if f in rested]
    return both[0] if both else usable[0]


def relative_actions(performance: Performance) -> np.ndarray:
    """(n, K) action units minus the driver's neutral reference.

    The reference is :attr:`Performance.reference_actions`: each unit's value at rest,
    taken by the pose method from its region's rest frames (the mouth units from frames
    where the mouth rests, the lids' from frames where the eyes do); for files written
    before it, and the paper method, the neutral frame's action units.
    """
    return performance.actions - performance.reference_actions


def rest_gaze(performance: Performance) -> np.ndarray:
    """(2, 2) the driver's gaze at rest, degrees: the median over its eyes' neutral frames
    (all fitted frames where the fit named none); NaN without gaze."""
    if performance.gaze is None:
        return np.full((2, 2), np.nan)
    region = performance.neutrality.get("eyes")
    frames = [f for f in (region.frames if region is not None else ())
              if 0 <= f < performance.n_frames and performance.success[f]]
    rows = performance.gaze[frames] if frames else performance.gaze[performance.success]
    if not np.isfinite(rows).any():
        return np.full((2, 2), np.nan)
    with np.errstate(all="ignore"):
        return np.nanmedian(rows, axis=0)


def relative_gaze(performance: Performance) -> np.ndarray | None:
    """(n, 2, 2) the driver's gaze relative to its rest (:func:`rest_gaze`), degrees, frames
    without a face held a second and eased back (:func:`fill_missing`); None without
    gaze."""
    if performance.gaze is None:
        return None
    n = performance.n_frames
    relative = (performance.gaze - rest_gaze(performance)).reshape(n, 4)
    ok = performance.success & np.isfinite(relative).all(axis=1)
    return fill_missing(relative, ok, performance.time).reshape(n, 2, 2)


def ease_low_confidence(performance: Performance) -> Performance:
    """The performance with its frames of low confidence eased over.

    Action units, rotation, scale and translation of the frames the fit marks
    (``Performance.low_confidence``) are replaced by straight lines between the good
    frames around them (:func:`ease_over`), so that a bad frame does not jerk a target
    or an exported head; they stay marked. Animation and glTF export use this; the CSV
    export keeps the fitted values, with their confidence, for analysis.
    """
    bad = performance.low_confidence
    if not bad.any():
        return performance
    from dataclasses import replace

    p = performance
    return replace(p, actions=ease_over(p.actions, bad), rotation=ease_over(p.rotation, bad),
                   translation=ease_over(p.translation, bad),
                   scale=ease_over(p.scale[:, None], bad)[:, 0])


def ease_over(values: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """Replace the ``bad`` frames by a straight line between the good frames around them.

    Parameters
    ----------
    values : (n, K) array_like
    bad : (n,) array_like of bool
        Frames to ease over. A run of them at the start or the end takes the nearest
        good frame's values; NaN frames (no face) are neither good nor replaced.

    Returns
    -------
    (n, K) ndarray
    """
    v = np.array(values, dtype=np.float64)
    bad = np.asarray(bad, dtype=bool)
    good = ~bad & np.isfinite(v).all(axis=1)
    if not bad.any() or not good.any():
        return v
    frames = np.arange(len(v))
    for k in range(v.shape[1]):
        v[bad, k] = np.interp(frames[bad], frames[good], v[good, k])
    return v


def fill_missing(values: np.ndarray, success: np.ndarray, time: np.ndarray, *,
                 hold_s: float = 1.0, ease_s: float = 0.5) -> np.ndarray:
    """Fill frames without a face: hold the last values, then ease back to zero.

    Parameters
    ----------
    values : (n, K) array_like
        Per-frame values (e.g. relative action units), NaN where missing.
    success : (n,) array_like of bool
    time : (n,) array_like
        Seconds.
    hold_s : float, default 1.0
        How long the last values are held.
    ease_s : float, default 0.5
        How long they then take to ease (smoothly) to zero, the neutral face.

    Returns
    -------
    (n, K) ndarray
        No NaN; frames before the first face are zero.
    """
    v = np.array(values, dtype=np.float64)
    ok = np.asarray(success, dtype=bool) & np.isfinite(v).all(axis=1)
    t = np.asarray(time, dtype=np.float64)
    last = np.zeros(v.shape[1])
    last_time = -np.inf
    for i in range(len(v)):
        if ok[i]:
            last, last_time = v[i], t[i]
            continue
        gap = t[i] - last_time
        if not np.isfinite(gap):
            v[i] = 0.0
            continue
        x = np.clip((gap - hold_s) / max(ease_s, 1e-9), 0.0, 1.0)
        v[i] = last * (1.0 - (3 * x * x - 2 * x ** 3))  # smoothstep down to neutral
    return v
