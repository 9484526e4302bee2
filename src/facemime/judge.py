"""An independent judge of an animation: the driver and the rendered target, both tracked.

The fit's own residual says how well CANDIDE-3 follows the driver's landmarks; it cannot
say whether the *animated face* looks like it does the same thing. A viewer judges
that from the picture, so the judge does too: the rendered target video is tracked
again with MediaPipe's FaceLandmarker (an observer that knows nothing of CANDIDE-3),
and the same measures are taken on the driver's track and on the target's, frame by
frame.

Measures (per frame, from the 478 landmarks in pixels)
------------------------------------------------------
All vertical quantities are taken along the face's own *down* axis, the unit vector
``d`` perpendicular to the line from the eye corner 33 to the eye corner 263 (image
``x`` right, ``y`` down: ``e = p263 - p33``, ``d = (-e_y, e_x) / |e|``), so head roll
does not leak into them; lengths are divided by the eye-corner distance ``D = |e|``,
so the face's size in the frame does not either.

- Eye aperture of each eye: the mean over three lid pairs (upper, lower) of
  ``(p_lower - p_upper) . d``, over the eye's width (its two corners' distance).
  Eye closure ``c = 1 - a / a_rest``: 0 at rest, about 1 closed (a little more where
  the landmarker lets the lids cross).
- Inner-lip gap ``(p14 - p13) . d / D``: positive when the lips part, negative when the
  upper inner-lip point lies below the lower one (the lips cross).
- Lip-corner lift ``(mean(p13, p14) - mean(p61, p291)) . d / D``: how far the mouth
  corners sit above the lip line; positive when they rise above it (a smile).

Every measure is made relative to the clip's own rest, the median over the frames with
a face, so that a target whose photo smiles a little, or a driver whose eyes are
narrow, starts from zero like everyone else. The raw lip gap is kept too, for "the lips
touch", which is a state, not a change.

MediaPipe's blendshape scores are taken as they are: ``jawOpen``, ``mouthSmile`` (the
sum ``mouthSmileLeft + mouthSmileRight``, 0 to 2), ``eyeBlink`` (``eyeBlinkLeft +
eyeBlinkRight``, 0 to 2) and ``browInnerUp``.

Comparison
----------
Over the frames where both tracks found a face, for every measure: Pearson's ``r`` and
the gain, the least-squares slope of the target on the driver, both centred,
``gain = sum(dx dy) / sum(dx^2)`` (1: the target moves as much as the driver;
``gain = r * sd_target / sd_driver``). Hit rates of three states the viewer sees at
once: of the driver's frames with closed eyes (mean closure > ``closed_eyes``, 0.6) the
fraction where the target's are closed too; of the driver's frames with touching lips
(raw inner-lip gap <= ``lips_touch``, 0.015 eye distances) the fraction where the
target's touch; of the driver's smiling frames (``mouthSmile / 2 > smile``, 0.5) the
fraction where the target smiles. And the frames where the target's lips cross
(raw gap < ``-lips_cross``, 0.01 eye distances), which no real mouth does.

The two lip thresholds were read off the raw inner-lip gap of 15 shared clips (4,187
frames tracked by MediaPipe, ``../shared/data/videos``): closed mouths form one mode at
0.007 +- 0.004 eye distances that ends by 0.015, above which the density is flat
(parting lips); the smallest gap of any real mouth was -0.006, so crossing by more than
0.01 is the mask's doing, not the landmarker's noise.

Limits of the observer: MediaPipe judges the rendered face by its own prior. On some
targets (a beard, a small face in the frame) it reads a drawn open mouth as closed, so
a low figure on one target is a reason to look at the frames, not yet a verdict.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ._arrays import readonly
from .fitting.gaze import gaze_angles
from .tracking.track import LEFT_LIDS, MOUTH_OPENING, N_LANDMARKS, RIGHT_LIDS, Track

__all__ = [
    "MEASURES",
    "Agreement",
    "FaceMeasures",
    "HitRate",
    "Judgement",
    "Thresholds",
    "agreement",
    "compare",
    "corner_lift",
    "down_axis",
    "eye_aperture",
    "eye_distance",
    "face_measures",
    "format_judgement",
    "format_summary",
    "hit_rate",
    "judge_animation",
    "lip_gap",
    "relative_to_rest",
    "rest_value",
    "track_measures",
]

# MediaPipe FaceLandmarker indices. "Right" and "left" are the subject's own: the
# subject's right eye is on the image's left.
EYE_LINE = (33, 263)  # outer corners of the right and left eye: the face's horizontal
RIGHT_EYE_CORNERS = (33, 133)  # outer, inner
LEFT_EYE_CORNERS = (362, 263)  # inner, outer
INNER_LIPS = (13, 14)  # upper and lower inner-lip midpoints
LIP_CORNERS = (61, 291)  # the mouth's corners, right and left

#: Names of the compared measures, in table order.
MEASURES = ("eye_closure", "eye_closure_right", "eye_closure_left", "corner_lift",
            "lip_gap", "jaw_open", "mouth_smile", "eye_blink", "brow_inner_up", "gaze_yaw",
            "gaze_pitch")

_LABELS = {
    "eye_closure": "eye closure (mean)",
    "eye_closure_right": "eye closure, right",
    "eye_closure_left": "eye closure, left",
    "corner_lift": "lip-corner lift",
    "lip_gap": "inner-lip gap",
    "jaw_open": "jawOpen",
    "mouth_smile": "mouthSmile (L+R)",
    "eye_blink": "eyeBlink (L+R)",
    "brow_inner_up": "browInnerUp",
    "gaze_yaw": "gaze yaw (deg)",
    "gaze_pitch": "gaze pitch (deg)",
}

_BLENDSHAPES = {
    "jaw_open": ("jawOpen",),
    "mouth_smile": ("mouthSmileLeft", "mouthSmileRight"),
    "eye_blink": ("eyeBlinkLeft", "eyeBlinkRight"),
    "brow_inner_up": ("browInnerUp",),
}


def _check_landmarks(landmarks: np.ndarray) -> np.ndarray:
    points = np.asarray(landmarks, dtype=np.float64)
    if points.ndim != 3 or points.shape[1] != N_LANDMARKS or points.shape[2] not in (2, 3):
        raise ValueError(f"landmarks must have shape (n, {N_LANDMARKS}, 2 or 3), "
                         f"got {points.shape}")
    return points[..., :2]


def eye_distance(landmarks: np.ndarray) -> np.ndarray:
    """Distance between the outer eye corners (33 and 263).

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels (only x and y are used).

    Returns
    -------
    (n,) ndarray
        Pixels; NaN where the landmarks are.
    """
    p = _check_landmarks(landmarks)
    return np.linalg.norm(p[:, EYE_LINE[1]] - p[:, EYE_LINE[0]], axis=-1)


def down_axis(landmarks: np.ndarray) -> np.ndarray:
    """The face's unit *down* vector in the image, perpendicular to the eye line.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels.

    Returns
    -------
    (n, 2) ndarray
        ``(-e_y, e_x) / |e|`` with ``e = p263 - p33``: ``(0, 1)`` for an upright face.
    """
    p = _check_landmarks(landmarks)
    e = p[:, EYE_LINE[1]] - p[:, EYE_LINE[0]]
    return np.stack([-e[:, 1], e[:, 0]], axis=-1) / np.linalg.norm(e, axis=-1)[:, None]


def _along(points: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(n,) projection of (n, 2) points on (n, 2) unit axes."""
    return np.einsum("ni,ni->n", points, axis)


def eye_aperture(landmarks: np.ndarray, eye: str) -> np.ndarray:
    """Lid gap of one eye over its width, the mean of three lid pairs.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels.
    eye : {"right", "left"}
        The subject's own eye (``right`` is on the image's left).

    Returns
    -------
    (n,) ndarray
        Mean of ``(p_lower - p_upper) . d`` over the pairs of :data:`RIGHT_LIDS` or
        :data:`LEFT_LIDS`, over the distance of the eye's corners; dimensionless, about
        0.3 for an open eye, about 0 closed (negative where the lids cross).
    """
    if eye not in ("right", "left"):
        raise ValueError(f"eye must be 'right' or 'left', got {eye!r}")
    lids, corners = ((RIGHT_LIDS, RIGHT_EYE_CORNERS) if eye == "right"
                     else (LEFT_LIDS, LEFT_EYE_CORNERS))
    p = _check_landmarks(landmarks)
    d = down_axis(p)
    upper = [u for u, _ in lids]
    lower = [v for _, v in lids]
    gaps = np.einsum("npi,ni->np", p[:, lower] - p[:, upper], d).mean(axis=1)
    width = np.linalg.norm(p[:, corners[1]] - p[:, corners[0]], axis=-1)
    return gaps / width


def lip_gap(landmarks: np.ndarray) -> np.ndarray:
    """Signed inner-lip gap, 13 to 14 along the face's down axis, over the eye distance.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels.

    Returns
    -------
    (n,) ndarray
        ``(p14 - p13) . d / D``, eye distances: about 0.007 with the lips closed,
        0.1 to 0.3 open, negative where the upper lip lies below the lower one.
    """
    p = _check_landmarks(landmarks)
    upper, lower = INNER_LIPS
    return _along(p[:, lower] - p[:, upper], down_axis(p)) / eye_distance(p)


def corner_lift(landmarks: np.ndarray) -> np.ndarray:
    """Height of the mouth corners above the lip line, over the eye distance.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels.

    Returns
    -------
    (n,) ndarray
        ``(mean(p13, p14) - mean(p61, p291)) . d / D``, eye distances: positive when the
        corners sit above the middle of the lips. The lip line is the mean of both inner
        lips, so a jaw drop, which lowers the lower lip by about twice as much as the
        corners, raises it a little too.
    """
    p = _check_landmarks(landmarks)
    line = p[:, list(INNER_LIPS)].mean(axis=1)
    corners = p[:, list(LIP_CORNERS)].mean(axis=1)
    return _along(line - corners, down_axis(p)) / eye_distance(p)


def rest_value(values: np.ndarray, success: np.ndarray) -> float:
    """The clip's rest of a measure: its median over the frames with a face.

    Parameters
    ----------
    values : (n,) array_like
        The measure per frame.
    success : (n,) array_like of bool
        Frames with a face.

    Returns
    -------
    float
        Median over the frames that have a face and a finite value; NaN if none has.
    """
    v = np.asarray(values, dtype=np.float64)
    keep = np.asarray(success, dtype=bool) & np.isfinite(v)
    return float(np.median(v[keep])) if keep.any() else math.nan


def relative_to_rest(values: np.ndarray, success: np.ndarray) -> np.ndarray:
    """A measure minus its rest (:func:`rest_value`); NaN on frames without a face.

    Parameters
    ----------
    values : (n,) array_like
        The measure per frame.
    success : (n,) array_like of bool
        Frames with a face.

    Returns
    -------
    (n,) ndarray
    """
    v = np.asarray(values, dtype=np.float64)
    out = v - rest_value(v, success)
    out[~np.asarray(success, dtype=bool)] = np.nan
    return out


def _closure(aperture: np.ndarray, success: np.ndarray) -> np.ndarray:
    """``1 - a / a_rest``: 0 at rest, 1 with the lids together; NaN without a face."""
    rest = rest_value(aperture, success)
    out = 1.0 - aperture / rest if rest > 0 else np.full_like(aperture, np.nan)
    out[~np.asarray(success, dtype=bool)] = np.nan
    return out


@dataclass(frozen=True, eq=False)
class FaceMeasures:
    """The judge's measures of one track, every frame.

    Attributes
    ----------
    success : (n,) ndarray of bool
        Frames with a face; every other array is NaN elsewhere.
    eye_closure_right, eye_closure_left, eye_closure : (n,) ndarray
        ``1 - aperture / rest aperture`` of the subject's right and left eye and their
        mean: 0 at rest, about 1 closed.
    lip_gap : (n,) ndarray
        Inner-lip gap (:func:`lip_gap`) minus its rest, eye distances.
    lip_gap_raw : (n,) ndarray
        Inner-lip gap itself, eye distances (for "the lips touch" and "the lips cross").
    corner_lift : (n,) ndarray
        Lip-corner lift (:func:`corner_lift`) minus its rest, eye distances.
    jaw_open, mouth_smile, eye_blink, brow_inner_up : (n,) ndarray
        MediaPipe's scores: ``jawOpen``, ``mouthSmileLeft + mouthSmileRight`` (0 to 2),
        ``eyeBlinkLeft + eyeBlinkRight`` (0 to 2), ``browInnerUp``.
    gaze_yaw, gaze_pitch : (n,) ndarray
        The eyes' mean gaze relative to the head (:func:`facemime.fitting.gaze.gaze_angles`
        with MediaPipe's head rotation), minus its rest, degrees; NaN without a head pose.
    """

    success: np.ndarray
    eye_closure_right: np.ndarray
    eye_closure_left: np.ndarray
    eye_closure: np.ndarray
    lip_gap: np.ndarray
    lip_gap_raw: np.ndarray
    corner_lift: np.ndarray
    jaw_open: np.ndarray
    mouth_smile: np.ndarray
    eye_blink: np.ndarray
    brow_inner_up: np.ndarray
    gaze_yaw: np.ndarray
    gaze_pitch: np.ndarray

    def __post_init__(self) -> None:
        n = np.shape(self.success)[0]
        for name in self.__dataclass_fields__:
            dtype = bool if name == "success" else np.float64
            value = readonly(getattr(self, name), dtype)
            if value.shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {value.shape}")
            object.__setattr__(self, name, value)

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.success.shape[0])

    def measure(self, name: str) -> np.ndarray:
        """(n,) values of one of :data:`MEASURES`."""
        if name not in MEASURES:
            raise KeyError(f"unknown measure {name!r}; expected one of {', '.join(MEASURES)}")
        return getattr(self, name)


def _blendshape_scores(blendshapes: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    scores = np.asarray(blendshapes, dtype=np.float64)
    index = {str(name): k for k, name in enumerate(names)}
    missing = [b for parts in _BLENDSHAPES.values() for b in parts if b not in index]
    if missing:
        raise ValueError(f"blendshape_names lacks {', '.join(missing)}")
    return {key: scores[:, [index[b] for b in parts]].sum(axis=1)
            for key, parts in _BLENDSHAPES.items()}


def face_measures(landmarks: np.ndarray, success: np.ndarray, blendshapes: np.ndarray,
                  blendshape_names: Sequence[str], *, rotation: np.ndarray | None = None
                  ) -> FaceMeasures:
    """Every measure of one track, each relative to the track's own rest.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe landmarks, pixels; anything (NaN) where ``success`` is False.
    success : (n,) array_like of bool
        Frames with a face.
    blendshapes : (n, B) array_like
        MediaPipe blendshape scores, [0, 1].
    blendshape_names : sequence of str, length B
        Their names; must hold those of :class:`FaceMeasures`.
    rotation : (n, 3, 3) array_like, optional
        The head's rotation in each frame (MediaPipe's, :func:`track_measures`), for
        the gaze; without it the gaze is NaN.

    Returns
    -------
    FaceMeasures
    """
    p = _check_landmarks(landmarks)
    ok = np.asarray(success, dtype=bool)
    if ok.shape != (p.shape[0],):
        raise ValueError(f"success must have shape ({p.shape[0]},), got {ok.shape}")
    scores = _blendshape_scores(blendshapes, blendshape_names)
    if next(iter(scores.values())).shape != ok.shape:
        raise ValueError(f"blendshapes must have {p.shape[0]} frames, "
                         f"got {np.shape(blendshapes)[0]}")
    with np.errstate(invalid="ignore", divide="ignore"):
        right = _closure(eye_aperture(p, "right"), ok)
        left = _closure(eye_aperture(p, "left"), ok)
        raw = lip_gap(p)
        lift = corner_lift(p)
    raw[~ok] = np.nan
    for value in scores.values():
        value[~ok] = np.nan
    gaze = np.full((len(ok), 2), np.nan)
    if rotation is not None:
        with np.errstate(invalid="ignore"):
            gaze = gaze_angles(p, rotation).mean(axis=1)
    gaze[~ok] = np.nan
    return FaceMeasures(success=ok, eye_closure_right=right, eye_closure_left=left,
                        eye_closure=(right + left) / 2.0, lip_gap=relative_to_rest(raw, ok),
                        lip_gap_raw=raw, corner_lift=relative_to_rest(lift, ok),
                        gaze_yaw=relative_to_rest(gaze[:, 0], ok),
                        gaze_pitch=relative_to_rest(gaze[:, 1], ok), **scores)


#: Teeth, in the judge's eyes: pixels inside the inner lips at least this bright against
#: the face's brightest tenth (its landmarks' 90th percentile of luma) and at most this
#: saturated ((max - min) / max of RGB: lips are red, the mouth's inside dark).
TEETH_LUMA, TEETH_SATURATION = 0.8, 0.35
#: A frame shows its teeth when this share of its opening is teeth (and the opening is
#: at least :data:`TEETH_MIN_PIXELS` pixels).
TEETH_SHOWN, TEETH_MIN_PIXELS = 0.15, 30


def teeth_share(image: np.ndarray, landmarks: np.ndarray) -> float:
    """The share of a frame's mouth opening that is teeth (see :data:`TEETH_LUMA`).

    Parameters
    ----------
    image : (H, W, 3) array_like of uint8
    landmarks : (478, 2 or 3) array_like
        MediaPipe's, pixels.

    Returns
    -------
    float
        In [0, 1]; NaN where the opening holds fewer than :data:`TEETH_MIN_PIXELS`
        pixels or the landmarks are not finite.
    """
    from PIL import Image, ImageDraw

    p = np.asarray(landmarks, dtype=np.float64)[:, :2]
    if not np.isfinite(p).all():
        return math.nan
    img = np.asarray(image)
    h, w = img.shape[:2]
    loop = p[list(MOUTH_OPENING)]
    x0, y0 = np.floor(loop.min(axis=0)).astype(int)
    x1, y1 = np.ceil(loop.max(axis=0)).astype(int) + 1
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    if x1 <= x0 or y1 <= y0:
        return math.nan
    canvas = Image.new("1", (x1 - x0, y1 - y0))
    ImageDraw.Draw(canvas).polygon([tuple(q) for q in loop - [x0, y0]], fill=1)
    inside = np.asarray(canvas, dtype=bool)
    if inside.sum() < TEETH_MIN_PIXELS:
        return math.nan
    rgb = img[y0:y1, x0:x1][inside].astype(np.float64)
    luma = rgb @ np.array([0.299, 0.587, 0.114])
    face = img[np.clip(p[:, 1].astype(int), 0, h - 1),
               np.clip(p[:, 0].astype(int), 0, w - 1)].astype(np.float64)
    bright = np.percentile(face @ np.array([0.299, 0.587, 0.114]), 90)
    top = rgb.max(axis=1)
    saturation = (top - rgb.min(axis=1)) / np.maximum(top, 1.0)
    return float(((luma >= TEETH_LUMA * bright) & (saturation <= TEETH_SATURATION)).mean())


def teeth_track(frames: Iterable[np.ndarray], track: Track) -> np.ndarray:
    """(n,) :func:`teeth_share` of each of a track's frames (NaN without a face).

    ``frames`` are the video's images in order; frames past the track's end are not read.
    """
    out = np.full(track.n_frames, np.nan)
    for i, image in enumerate(frames):
        if i >= track.n_frames:
            break
        if track.success[i]:
            out[i] = teeth_share(image, track.landmarks[i])
    return out


def teeth_hit(driver: np.ndarray, target: np.ndarray, target_face: np.ndarray) -> HitRate:
    """Of the driver's frames that show teeth (:func:`teeth_track`), the share where the
    target shows them too; a target frame with a face but no opening shows none."""
    with np.errstate(invalid="ignore"):
        d = np.asarray(driver) > TEETH_SHOWN
        t = np.nan_to_num(np.asarray(target, dtype=np.float64), nan=0.0) > TEETH_SHOWN
    valid = np.isfinite(driver) & np.asarray(target_face, dtype=bool)
    return hit_rate(d, t, valid, name="teeth")


def track_measures(track: Track) -> FaceMeasures:
    """:func:`face_measures` of a :class:`~facemime.tracking.track.Track`, the gaze with
    MediaPipe's own head rotation."""
    from .fitting import mediapipe_rotation

    return face_measures(track.landmarks, track.success, track.blendshapes,
                         track.blendshape_names, rotation=mediapipe_rotation(track.transform))


@dataclass(frozen=True)
class Agreement:
    """How one measure of the target follows the driver's.

    Attributes
    ----------
    name : str
        One of :data:`MEASURES`.
    r : float
        Pearson's correlation over the frames compared; NaN with fewer than 3 frames or
        a constant series.
    gain : float
        Least-squares slope of the target on the driver, both centred,
        ``sum(dx dy) / sum(dx^2)``; NaN where ``r`` is.
    driver_sd, target_sd : float
        Standard deviations over those frames, in the measure's unit.
    n_frames : int
        Frames compared: both have a face and a finite value.
    """

    name: str
    r: float
    gain: float
    driver_sd: float
    target_sd: float
    n_frames: int


def _constant(values: np.ndarray, sum_squares: float) -> bool:
    """Whether a series' centred sum of squares is rounding error of its values."""
    return sum_squares <= values.size * (1e-9 * float(np.abs(values).max())) ** 2


def agreement(driver: np.ndarray, target: np.ndarray, *, name: str = "") -> Agreement:
    """Pearson's r and the gain of ``target`` on ``driver`` over their finite frames.

    Parameters
    ----------
    driver, target : (n,) array_like
        One measure per frame; NaN where a track has no face.
    name : str, optional
        The measure's name, kept in the result.

    Returns
    -------
    Agreement
    """
    x = np.asarray(driver, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"driver and target must be (n,) arrays of one length, got "
                         f"{x.shape} and {y.shape}")
    keep = np.isfinite(x) & np.isfinite(y)
    n = int(keep.sum())
    if n == 0:
        return Agreement(name, math.nan, math.nan, math.nan, math.nan, 0)
    dx = x[keep] - x[keep].mean()
    dy = y[keep] - y[keep].mean()
    sxx, syy, sxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    varies_x = n >= 3 and not _constant(x[keep], sxx)
    varies_y = varies_x and not _constant(y[keep], syy)
    gain = sxy / sxx if varies_x else math.nan
    r = sxy / math.sqrt(sxx * syy) if varies_y else math.nan
    return Agreement(name, r, gain, math.sqrt(sxx / n), math.sqrt(syy / n), n)


@dataclass(frozen=True)
class HitRate:
    """How often the target is in a state when the driver is.

    Attributes
    ----------
    name : str
        ``closed_eyes``, ``lips_touch`` or ``smile``.
    rate : float
        ``hits / n_frames``; NaN where the driver is never in the state.
    hits : int
        Of those frames, the ones where the target is in the state too.
    n_frames : int
        Frames where the driver is in the state (and both have a face).
    """

    name: str
    rate: float
    hits: int
    n_frames: int


def hit_rate(driver_state: np.ndarray, target_state: np.ndarray, valid: np.ndarray, *,
             name: str = "") -> HitRate:
    """Of the valid frames where the driver is in a state, the fraction the target is.

    Parameters
    ----------
    driver_state, target_state, valid : (n,) array_like of bool
        The state in each track, and the frames to count (both have a face).
    name : str, optional
        The state's name, kept in the result.

    Returns
    -------
    HitRate
    """
    d = np.asarray(driver_state, dtype=bool)
    t = np.asarray(target_state, dtype=bool)
    v = np.asarray(valid, dtype=bool)
    if not d.shape == t.shape == v.shape:
        raise ValueError(f"states must have one shape, got {d.shape}, {t.shape}, {v.shape}")
    n = int((d & v).sum())
    hits = int((d & t & v).sum())
    return HitRate(name, hits / n if n else math.nan, hits, n)


@dataclass(frozen=True)
class Thresholds:
    """The states the hit rates count, and crossed lips.

    Attributes
    ----------
    closed_eyes : float
        Mean eye closure above which the eyes count as closed (default 0.6).
    lips_touch : float
        Raw inner-lip gap, eye distances, at or below which the lips touch (default
        0.015: the top of real closed mouths, see the module notes). Crossed lips touch.
    smile : float
        ``mouthSmile / 2`` (the mean of left and right) above which a face smiles
        (default 0.5).
    lips_cross : float
        Raw inner-lip gap below ``-lips_cross``, eye distances, counts as crossed lips
        (default 0.01: beyond the landmarker's noise on real closed mouths).
    """

    closed_eyes: float = 0.6
    lips_touch: float = 0.015
    smile: float = 0.5
    lips_cross: float = 0.01


@dataclass(frozen=True)
class Judgement:
    """How the target follows the driver, as a second observer sees them.

    Attributes
    ----------
    agreements : tuple of Agreement
        One per :data:`MEASURES`, in that order.
    hits : tuple of HitRate
        ``closed_eyes``, ``lips_touch``, ``smile``.
    lip_cross_frames : int
        Frames (where the target has a face) with the target's inner lips crossed:
        raw gap < ``-thresholds.lips_cross``.
    driver_lip_cross_frames : int
        The same count on the driver, for scale (a real mouth should give 0).
    n_frames : int
        Frames of each track.
    n_driver_face, n_target_face, n_both : int
        Frames with a face in the driver, in the target, in both.
    thresholds : Thresholds
        As used.
    """

    agreements: tuple[Agreement, ...]
    hits: tuple[HitRate, ...]
    lip_cross_frames: int
    driver_lip_cross_frames: int
    n_frames: int
    n_driver_face: int
    n_target_face: int
    n_both: int
    thresholds: Thresholds = Thresholds()

    def agreement(self, name: str) -> Agreement:
        """The :class:`Agreement` of one of :data:`MEASURES`."""
        for a in self.agreements:
            if a.name == name:
                return a
        raise KeyError(f"unknown measure {name!r}; expected one of {', '.join(MEASURES)}")

    def hit(self, name: str) -> HitRate:
        """The :class:`HitRate` of ``closed_eyes``, ``lips_touch`` or ``smile``."""
        for h in self.hits:
            if h.name == name:
                return h
        raise KeyError(f"unknown state {name!r}; expected closed_eyes, lips_touch or smile")


def compare(driver: FaceMeasures, target: FaceMeasures, *,
            thresholds: Thresholds | None = None) -> Judgement:
    """Compare the measures of two tracks of the same frames.

    Parameters
    ----------
    driver, target : FaceMeasures
        Of the same number of frames, frame ``i`` of one showing frame ``i`` of the other.
    thresholds : Thresholds, optional
        The states counted by the hit rates, and crossed lips (default ``Thresholds()``).

    Returns
    -------
    Judgement

    Raises
    ------
    ValueError
        If the tracks differ in length.
    """
    if driver.n_frames != target.n_frames:
        raise ValueError(f"driver and target must have the same frames, got "
                         f"{driver.n_frames} and {target.n_frames}")
    both = driver.success & target.success
    agreements = tuple(agreement(np.where(both, driver.measure(m), np.nan),
                                 np.where(both, target.measure(m), np.nan), name=m)
                       for m in MEASURES)
    t = Thresholds() if thresholds is None else thresholds
    with np.errstate(invalid="ignore"):
        states = {
            "closed_eyes": (driver.eye_closure > t.closed_eyes,
                            target.eye_closure > t.closed_eyes),
            "lips_touch": (driver.lip_gap_raw <= t.lips_touch,
                           target.lip_gap_raw <= t.lips_touch),
            "smile": (driver.mouth_smile / 2 > t.smile, target.mouth_smile / 2 > t.smile),
        }
        crossed_target = int((target.lip_gap_raw < -t.lips_cross).sum())
        crossed_driver = int((driver.lip_gap_raw < -t.lips_cross).sum())
    hits = tuple(hit_rate(d, g, both, name=k) for k, (d, g) in states.items())
    return Judgement(
        agreements=agreements, hits=hits, lip_cross_frames=crossed_target,
        driver_lip_cross_frames=crossed_driver, n_frames=driver.n_frames,
        n_driver_face=int(driver.success.sum()), n_target_face=int(target.success.sum()),
        n_both=int(both.sum()), thresholds=t)


def judge_animation(driver_track: Track, target_track: Track, *,
                    thresholds: Thresholds | None = None) -> Judgement:
    """Judge an animation: the driver's track against the rendered target's.

    Parameters
    ----------
    driver_track : Track
        MediaPipe's track of the driving video.
    target_track : Track
        MediaPipe's track of the rendered animation of one target (``facemime animate
        DRIVER --target PHOTO --views front --no-driver``, then ``facemime track``): one
        frame per driver frame.
    thresholds : Thresholds, optional
        The states counted by the hit rates (default ``Thresholds()``).

    Returns
    -------
    Judgement

    Raises
    ------
    ValueError
        If the tracks differ in length.
    """
    if driver_track.n_frames != target_track.n_frames:
        raise ValueError(f"the animation must have the driver's frames: driver "
                         f"{driver_track.n_frames}, animation {target_track.n_frames}")
    return compare(track_measures(driver_track), track_measures(target_track),
                   thresholds=thresholds)


def _number(value: float, digits: int = 2) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.{digits}f}"


def _hit_text(hit: HitRate | None) -> str:
    if hit is None:
        return ""
    return "n/a (0 frames)" if hit.n_frames == 0 else \
        f"{hit.rate:.2f} ({hit.hits}/{hit.n_frames})"


_HIT_OF = {"eye_closure": "closed_eyes", "lip_gap": "lips_touch", "mouth_smile": "smile"}


def format_judgement(judgement: Judgement, title: str = "") -> str:
    """One Markdown table of a judgement: a row per measure.

    Parameters
    ----------
    judgement : Judgement
    title : str, optional
        A heading line, e.g. ``"default.wmv -> audrey.jpg"``.

    Returns
    -------
    str
        Markdown: the heading, a line of frame counts and thresholds, and the table
        (r, gain, standard deviations, frames compared, and the hit rate of the state
        that goes with the measure), then the crossed-lips count.
    """
    t = judgement.thresholds
    lines = [f"### {title}", ""] if title else []
    lines.append(
        f"frames {judgement.n_frames}; face in driver {judgement.n_driver_face}, target "
        f"{judgement.n_target_face}, both {judgement.n_both}. Hits: closed eyes = closure "
        f"> {t.closed_eyes}, lips touch = gap <= {t.lips_touch} eye distances, smile = "
        f"mouthSmile/2 > {t.smile}.")
    lines += ["", "| measure | r | gain | driver SD | target SD | frames | hit rate |",
              "|---|---:|---:|---:|---:|---:|---|"]
    for a in judgement.agreements:
        hit = judgement.hit(_HIT_OF[a.name]) if a.name in _HIT_OF else None
        lines.append(f"| {_LABELS[a.name]} | {_number(a.r)} | {_number(a.gain)} | "
                     f"{_number(a.driver_sd, 3)} | {_number(a.target_sd, 3)} | {a.n_frames} | "
                     f"{_hit_text(hit)} |")
    lines.append(f"| lips crossed (gap < -{t.lips_cross}) | | | "
                 f"{judgement.driver_lip_cross_frames} frames | "
                 f"{judgement.lip_cross_frames} frames | {judgement.n_frames} | |")
    return "\n".join(lines) + "\n"


_SUMMARY = (
    ("eye r", lambda j: _number(j.agreement("eye_closure").r)),
    ("eye gain", lambda j: _number(j.agreement("eye_closure").gain)),
    ("eye hit", lambda j: _number(j.hit("closed_eyes").rate)),
    ("lift r", lambda j: _number(j.agreement("corner_lift").r)),
    ("lift gain", lambda j: _number(j.agreement("corner_lift").gain)),
    ("gap r", lambda j: _number(j.agreement("lip_gap").r)),
    ("gap gain", lambda j: _number(j.agreement("lip_gap").gain)),
    ("touch hit", lambda j: _number(j.hit("lips_touch").rate)),
    ("smile hit", lambda j: _number(j.hit("smile").rate)),
    ("crossed", lambda j: str(j.lip_cross_frames)),
    ("jawOpen r", lambda j: _number(j.agreement("jaw_open").r)),
    ("mouthSmile r", lambda j: _number(j.agreement("mouth_smile").r)),
    ("eyeBlink r", lambda j: _number(j.agreement("eye_blink").r)),
    ("browInnerUp r", lambda j: _number(j.agreement("brow_inner_up").r)),
    ("gaze yaw r", lambda j: _number(j.agreement("gaze_yaw").r)),
    ("gaze yaw gain", lambda j: _number(j.agreement("gaze_yaw").gain)),
)


def format_summary(judgements: Mapping[str, Judgement]) -> str:
    """A Markdown table of the key figures, one row per pair.

    Parameters
    ----------
    judgements : mapping of str to Judgement
        By pair name, e.g. ``"default.wmv -> audrey.jpg"``, in row order.

    Returns
    -------
    str
        Columns: eye closure r, gain and hit rate; lip-corner lift r and gain; inner-lip
        gap r and gain; lips-touch and smile hit rates; frames with crossed lips on the
        target; r of jawOpen, mouthSmile, eyeBlink and browInnerUp; the gaze yaw's r and
        gain. ``n/a`` where a figure has no frames.
    """
    head = "| pair | frames | " + " | ".join(name for name, _ in _SUMMARY) + " |"
    rule = "|---|---:|" + "---:|" * len(_SUMMARY)
    rows = [f"| {pair} | {j.n_both} | " + " | ".join(f(j) for _, f in _SUMMARY) + " |"
            for pair, j in judgements.items()]
    return "\n".join([head, rule, *rows]) + "\n"
