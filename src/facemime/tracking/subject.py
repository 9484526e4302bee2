"""Following one subject when several faces are in view.

The subject is the largest face when it is first seen (a face seen in only one or two
frames and then lost is forgotten: detectors see faces in clouds). After that, a face counts as
the subject only if it is where the subject was: its centre within a tolerance that
grows with the time since the subject was last seen (people move while hidden), and
its size within a factor of the subject's. A face elsewhere is someone else, and the
frame is a miss rather than a jump to another person.

Only after the subject has been gone for :attr:`SubjectFollower.reacquire_after_s`
seconds, and only when exactly one face of a similar size is in view, is that face
taken as the subject come back.

All positions are pixels; boxes are ``(x0, y0, x1, y1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["face_boxes", "SubjectFollower"]


def face_boxes(points: np.ndarray) -> np.ndarray:
    """Bounding boxes of faces.

    Parameters
    ----------
    points : (..., P, 2 or 3) array_like
        Landmarks in pixels (only x and y are used).

    Returns
    -------
    (..., 4) ndarray
        ``x0, y0, x1, y1`` of each face.
    """
    p = np.asarray(points, dtype=np.float64)[..., :2]
    return np.concatenate([p.min(axis=-2), p.max(axis=-2)], axis=-1)


def _size(box) -> float:
    """Geometric mean of a box's width and height, pixels."""
    return math.sqrt(max(box[2] - box[0], 1e-6) * max(box[3] - box[1], 1e-6))


@dataclass
class SubjectFollower:
    """Chooses, frame after frame, which detected face is the subject.

    Parameters
    ----------
    base_tolerance : float, default 0.6
        Largest centre displacement, in face sizes, between consecutive sightings.
    tolerance_per_s : float, default 0.5
        Added tolerance per second the subject was not seen.
    max_tolerance : float, default 1.5
        Cap on the tolerance, in face sizes.
    max_size_ratio : float, default 2.0
        A face more than this factor larger or smaller than the subject is not it.
    reacquire_after_s : float, default 2.0
        After this long without the subject, a lone face of similar size is taken as
        the subject returning.
    confirm_frames : int, default 3
        A subject seen in fewer frames than this is tentative: a false detection
        (a face in the clouds) gives way to any other face, and is forgotten once
        lost for ``forget_s``.
    forget_s : float, default 0.25
        How long a tentative subject is kept after it was last seen.
    """

    base_tolerance: float = 0.6
    tolerance_per_s: float = 0.5
    max_tolerance: float = 1.5
    max_size_ratio: float = 2.0
    reacquire_after_s: float = 2.0
    confirm_frames: int = 3
    forget_s: float = 0.25
    box: tuple[float, float, float, float] | None = None
    last_seen: float = -np.inf
    sightings: int = 0

    @property
    def has_subject(self) -> bool:
        """Whether a subject has been chosen."""
        return self.box is not None

    def match(self, boxes: np.ndarray, time: float) -> int | None:
        """Which of ``boxes`` is the subject at ``time``, without updating the state.

        Parameters
        ----------
        boxes : (M, 4) array_like
            Faces in view.
        time : float
            Seconds.

        Returns
        -------
        int or None
            Index into ``boxes``, or None if none is the subject.
        """
        rows = np.asarray(boxes, dtype=np.float64).reshape(-1, 4).tolist()
        if not rows:
            return None
        sizes = [_size(b) for b in rows]
        gap = max(0.0, time - self.last_seen)
        tentative = self.sightings < self.confirm_frames
        if self.box is None or (tentative and gap > self.forget_s):
            return sizes.index(max(sizes))
        best, best_distance = None, math.inf
        for i, row in enumerate(rows):
            similar, distance = self._compare(row, gap)
            if similar and distance <= self._tolerance(gap) and distance < best_distance:
                best, best_distance = i, distance
        if best is not None:
            return best
        if tentative:  # not yet confirmed: a clearly different face replaces it
            return sizes.index(max(sizes))
        if gap >= self.reacquire_after_s and len(rows) == 1 and self._compare(rows[0], gap)[0]:
            return 0
        return None

    def _tolerance(self, gap: float) -> float:
        return min(self.max_tolerance, self.base_tolerance + self.tolerance_per_s * gap)

    def _compare(self, row: list[float], gap: float) -> tuple[bool, float]:
        """(similar size?, centre distance in subject face sizes) of a box to the subject."""
        assert self.box is not None
        x0, y0, x1, y1 = self.box
        size = _size((x0, y0, x1, y1))
        ratio = _size(row) / size
        similar = 1.0 / self.max_size_ratio <= ratio <= self.max_size_ratio
        dx = 0.5 * (row[0] + row[2] - x0 - x1)
        dy = 0.5 * (row[1] + row[3] - y0 - y1)
        return similar, math.hypot(dx, dy) / size

    def update(self, box: np.ndarray, time: float) -> None:
        """Record that the subject was seen in ``box`` at ``time``."""
        row = np.asarray(box, dtype=np.float64).reshape(4).tolist()
        same = self.box is not None and self._continues(row, time)
        self.sightings = self.sightings + 1 if same else 1
        self.box = tuple(row)
        self.last_seen = float(time)

    def _continues(self, row: list[float], time: float) -> bool:
        """Whether ``row`` at ``time`` is the current subject seen again."""
        gap = max(0.0, time - self.last_seen)
        if self.sightings < self.confirm_frames and gap > self.forget_s:
            return False
        similar, distance = self._compare(row, gap)
        return (similar and distance <= self._tolerance(gap)) or gap >= self.reacquire_after_s

    def choose(self, boxes: np.ndarray, time: float) -> int | None:
        """:meth:`match`, then :meth:`update` with the chosen face."""
        i = self.match(boxes, time)
        if i is not None:
            self.update(np.asarray(boxes, dtype=np.float64).reshape(-1, 4)[i], time)
        return i
