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
from ..io import existing_file
from ..model.candide import CandideModel
from ..performance import Performance
from .contacts import lid_ratio

__all__ = ["Target", "target_photo", "self_frame", "SELF_MAX_TURN"]

log = logging.getLogger(__name__)

def target_photo(path: str | os.PathLike[str]) -> Path:
    """``path`` of a target photo, checked before any work: it must be a file.

    Raises
    ------
    InputError
        If there is no such file.
    """
    return existing_file(path, "target photo")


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
    lips : (20, 2) ndarray or None
        The photo's mouth opening where its lips are parted (a smile showing teeth),
        MediaPipe's inner-lip contour in pixels (:func:`facemime.render.lips.parted_lips`):
        the texture has it painted over with lip, so lips that close do not carry the
        teeth. None where the lips touch or the landmarks are not known.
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
    lips: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.lips is not None:
            object.__setattr__(self, "lips", readonly(self.lips, np.float64))
            if self.lips.ndim != 2 or self.lips.shape[1] != 2 or len(self.lips) < 3:
                raise ValueError(f"lips must be a (k, 2) polygon, got {self.lips.shape}")
        if self.iris is not None:
            object.__setattr__(self, "iris", readonly(self.iris, np.float64))
            if self.iris.shape != (2, 3):
                raise ValueError(f"iris must be (2, 3): (x, y, r) of each eye, got "
                                 f"{self.iris.shape}")
        ratio = readonly(np.ones(2) if self.lid_ratio is None else self.lid_ratio, np.float64)
        if ratio.shape != (2,):
            raise ValueError(f"lid_ratio must be (left, right), got {ratio.shape}")
        object.__setattr__(self, "lid_ratio", ratio)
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
        """A target from one fitted frame and its image.

        ``landmarks`` (478, 2 or 3), MediaPipe's in that frame, give the lids' ratio;
        ``driver_frame``: the performance is the driver's own, and ``frame`` the one its
        head motion is measured from.
        """
        if not performance.success[frame]:
            raise ValueError(f"frame {frame} of the performance has no fit")
        from ..fitting.result import image_vertices

        uv = (performance.vertices_2d[frame] if performance.vertices_2d is not None
              else image_vertices(performance, model, slice(frame, frame + 1))[0])
        ratio = iris = lips = None
        if landmarks is not None and np.isfinite(landmarks).all():
            ratio = lid_ratio(landmarks, uv)
            if len(landmarks) >= 478:
                from ..render.gaze import iris_circles
                from ..render.lips import parted_lips

                iris = iris_circles(landmarks)
                lips = parted_lips(landmarks)
        return cls(
            name=name,
            image=image,
            shape_units=performance.shape_units,
            scale=float(performance.scale[frame]),
            rotation=performance.rotation[frame],
            translation=performance.translation[frame],
            uv=uv,
            rest_alpha=model.full_alpha(performance.action_unit_ids,
                                        performance.actions[frame]),
            lid_ratio=ratio,
            driver_frame=int(frame) if driver_frame else None,
            iris=iris,
            lips=lips,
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
