"""Choosing neutral frames: frontal, and at rest, judged region by region.

The shape units say who the person is and are fitted where the face is at rest and
frontal; the action units of every frame are taken relative to a neutral reference.
Both need frames without expression, and MediaPipe's blendshape scores say how much
of each expression a frame shows.

The paper method takes one frame (:func:`choose_neutral_frame`): among the frames
whose head is within ``max_angle_deg`` of frontal by MediaPipe's transformation matrix,
the one with the least expression, the sum of the blendshape scores
(:func:`expression_scores`; ``_neutral`` and gaze excluded, jaw and mouth counted twice).

The pose method judges each region of the face on its own (:func:`estimate_neutral`),
because many clips have no frame where the whole face rests: the mouth rests while the
eyes blink, the eyes rest while the speaker smiles. The regions and their cues are the
rows of ``data/neutral_regions.toml``:

- ``mouth``: the ``jaw*`` and ``mouth*`` blendshapes, the inner-lip gap (landmarks
  13-14 over the outer-eye-corner distance 33-263) and the chin's drop (1-152);
- ``eyes``: ``eyeBlink*``, ``eyeWide*``, ``eyeSquint*`` and the lids' opening against
  the clip's usual one;
- ``brows``: ``brow*``, ``cheek*``, ``nose*`` and the brows' height over the eyes
  against the clip's median (:func:`landmark_cues`).

MediaPipe's scores never rest exactly at 0 and people differ (one rests with a squint of
0.1, another of 0.6), so a frame's region score is relative to the clip's own
distribution: the sum, over the region's cues, of each cue's excess over its 10th
percentile among the frontal frames (:data:`BASELINE_PERCENTILE`), times the cue's
weight (:func:`region_scores`). A frame is a rest of the region (``ok``) if, besides, it
is absolutely near rest: every cue within its limit (jaw open at most 0.15, smile 0.25,
lips apart 4% of the eye-corner distance, blink 0.5, ...) and the score within
:data:`SCORE_LIMIT`. Frames the fit could not follow, where a hand or a microphone
covers the face (:func:`occluded_frames`: a residual far above the clip's own, or a low
confidence), and frames turned away from the camera are never a rest.

Each region takes up to ``count`` rest frames, the lowest scores first, at least
``min_gap`` frames apart, within :data:`REST_TOLERANCE` of the best, among its rests if
it has any: frontal ones first, else those turned up to :data:`WIDE_ANGLE_DEG`
(:func:`rest_frames`). The identity (shape units) is fitted on frontal frames that rest
in every region, the lowest total score first (:func:`identity_frames`), or, where no
frame does, on the most neutral ones, and the report says so
(:func:`neutrality_problems`). Each action unit's neutral reference is the median of
its fitted values over its region's rest frames (:func:`reference_actions`).
"""

from __future__ import annotations

import fnmatch
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np

from ..data import DataError, as_number, as_table, as_text, check_keys, load_data
from ..performance import RegionNeutrality

__all__ = ["head_angles", "expression_scores", "choose_neutral_frame", "frontal_frames",
           "RegionTable", "load_region_table", "region_table_from_data", "LANDMARK_CUES",
           "landmark_cues", "NeutralCues", "neutral_cues", "region_scores",
           "occluded_frames", "spaced_best", "rest_frames", "NeutralEstimate",
           "estimate_neutral", "given_neutral", "identity_frames", "reference_actions",
           "region_report", "neutrality_problems",
           "BASELINE_PERCENTILE", "SCORE_LIMIT", "REST_TOLERANCE", "OCCLUSION_SPREADS",
           "WIDE_ANGLE_DEG"]


def head_angles(transform: np.ndarray) -> np.ndarray:
    """Yaw, pitch and roll in degrees from facial transformation matrices.

    The rotation part is read as ``R = Rz(roll) Ry(yaw) Rx(pitch)``.

    Parameters
    ----------
    transform : (..., 4, 4) array_like

    Returns
    -------
    (..., 3) ndarray
        ``yaw, pitch, roll`` in degrees (NaN where the matrix is NaN).
    """
    r = np.asarray(transform, dtype=np.float64)[..., :3, :3]
    yaw = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    pitch = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    roll = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.degrees(np.stack([yaw, pitch, roll], axis=-1))


#: Weight of the jaw and mouth scores in :func:`expression_scores`.
MOUTH_WEIGHT = 2.0


def expression_scores(blendshapes: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n,) weighted sum of the expression blendshape scores of each frame.

    ``_neutral`` and the eight gaze scores (``eyeLookDown/In/Out/UpLeft/Right``) are
    left out: where a person looks is no expression, and the gaze scores are large
    enough (3 to 4 together) to outweigh an open mouth. The ``jaw*`` and ``mouth*``
    scores count :data:`MOUTH_WEIGHT` times: a mouth left open in the neutral frame
    biases every frame's mouth units, while the small resting eye scores (squint,
    blink) of most people say little. On the GRID clip ``id2_vcd_swwp2s`` this moves
    the choice from frame 0 (jawOpen 0.30) into the closing silence (jawOpen 0.07).
    """
    b = np.asarray(blendshapes, dtype=np.float64)
    weight = np.array([0.0 if name == "_neutral" or name.startswith("eyeLook") else
                       MOUTH_WEIGHT if name.startswith(("jaw", "mouth")) else 1.0
                       for name in names])
    return b @ weight


def frontal_frames(success: np.ndarray, transform: np.ndarray, max_angle_deg: float,
                   at_least: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Frames frontal enough to be neutral, and every frame's angle from frontal.

    Frames with a face whose |yaw| and |pitch| (by MediaPipe's matrix) are within
    ``max_angle_deg``; if fewer than ``at_least`` are, the most frontal third of the
    frames with a matrix joins them; if none has a matrix, every frame with a face.

    Returns
    -------
    frontal : (n,) ndarray of bool
    angles : (n,) ndarray
        Larger of |yaw| and |pitch| in degrees; inf without a face or matrix.

    Raises
    ------
    ValueError
        If no frame has a face.
    """
    ok = np.asarray(success, dtype=bool)
    if not ok.any():
        raise ValueError("no frame has a face to take as neutral")
    angles = np.abs(head_angles(transform)[:, :2]).max(axis=1)
    angles = np.where(ok & np.isfinite(angles), angles, np.inf)
    known = np.isfinite(angles)  # frames with a face and a transformation matrix
    frontal = angles <= max_angle_deg
    if frontal.sum() < min(at_least, known.sum()) or not frontal.any():
        frontal = frontal | (known & (angles <= np.quantile(angles[known], 1 / 3))
                             if known.any() else ok)
    return frontal, angles


def choose_neutral_frame(
    success: np.ndarray,
    blendshapes: np.ndarray,
    names: tuple[str, ...],
    transform: np.ndarray,
    *,
    max_angle_deg: float = 12.0,
) -> int:
    """The frame to fit the shape units on (the paper method).

    Parameters
    ----------
    success : (n,) array_like of bool
    blendshapes : (n, 52) array_like
    names : tuple of str
    transform : (n, 4, 4) array_like
    max_angle_deg : float, default 12
        Largest |yaw| and |pitch| of a frame that counts as frontal. If no frame is
        frontal, the most frontal third of the frames is searched instead.

    Returns
    -------
    int
        Index of the chosen frame.

    Raises
    ------
    ValueError
        If no frame has a face.
    """
    ok = np.asarray(success, dtype=bool)
    frontal, angles = frontal_frames(ok, transform, max_angle_deg)
    score = expression_scores(blendshapes, names)
    score = np.where(frontal & np.isfinite(score), score, np.inf)
    if not np.isfinite(score).any():  # no blendshapes: the most frontal frame with a face
        faces = np.flatnonzero(ok)
        return int(faces[np.argmin(angles[faces])])
    return int(np.argmin(score))


# -- the regions --------------------------------------------------------------------
_CUE_KEYS = ("region", "cue", "weight", "limit")


@dataclass(frozen=True)
class RegionTable:
    """The face's regions, their cues and their action units (``data/neutral_regions.toml``).

    Attributes
    ----------
    regions : tuple of str
        In the file's order (``mouth``, ``eyes``, ``brows``).
    cues : tuple of (str, str, float, float)
        ``(region, pattern, weight, limit)`` in the file's order; ``limit`` is inf for
        a cue without one.
    units : dict
        Action unit id to region.
    """

    regions: tuple[str, ...]
    cues: tuple[tuple[str, str, float, float], ...]
    units: dict = field(default_factory=dict)

    def rule(self, name: str) -> tuple[str, str, float, float] | None:
        """The row naming ``name`` exactly, else the first whose pattern matches, or None."""
        exact = [row for row in self.cues if row[1] == name]
        for row in exact or self.cues:
            if fnmatch.fnmatchcase(name, row[1]):
                return row
        return None

    def unit_region(self, unit: str) -> str | None:
        """The region of an action unit id, or None for a unit no row lists."""
        return self.units.get(unit)


def region_table_from_data(data: Mapping[str, Any], file: str = "<regions>"
                           ) -> RegionTable:
    """A region table from the tables of a file like ``data/neutral_regions.toml``.

    Parameters
    ----------
    data : mapping
        ``cues``: an array of ``{ region, cue, weight, limit }`` (``limit = inf``: none);
        ``units``: a table of region name to the array of its action unit ids.
    file : str
        The file's name, for the error message.

    Raises
    ------
    DataError
        Naming the key that is missing, unknown or of the wrong type, or a unit listed
        in two regions.
    """
    check_keys(data, file, "", required=("cues", "units"))
    if not isinstance(data["cues"], list):
        raise DataError("must be an array of cues", file=file, key="cues")
    regions: list[str] = []
    cues = []
    for i, row in enumerate(data["cues"]):
        key = f"cues[{i}]"
        check_keys(as_table(row, file, key), file, key, required=_CUE_KEYS)
        region, cue = (as_text(row[k], file, f"{key}.{k}") for k in _CUE_KEYS[:2])
        weight, limit = (as_number(row[k], file, f"{key}.{k}") for k in _CUE_KEYS[2:])
        cues.append((region, cue, weight, limit))
        if region not in regions:
            regions.append(region)
    units: dict[str, str] = {}
    for region, ids in as_table(data["units"], file, "units").items():
        key = f"units.{region}"
        if not isinstance(ids, list):
            raise DataError("must be an array of action unit ids", file=file, key=key)
        for j, unit in enumerate(ids):
            as_text(unit, file, f"{key}[{j}]")
            if unit in units:
                raise DataError(f"{unit} is in region {units[unit]} too", file=file, key=key)
            units[unit] = region
        if region not in regions:
            regions.append(region)
    return RegionTable(tuple(regions), tuple(cues), units)


@cache
def load_region_table() -> RegionTable:
    """The regions shipped in ``facemime/data/neutral_regions.toml``."""
    return region_table_from_data(load_data("neutral_regions"), "neutral_regions.toml")


# -- the cues of every frame --------------------------------------------------------
#: Cues measured on the landmarks, in :func:`landmark_cues`' order.
LANDMARK_CUES = ("lip_gap", "jaw_drop", "eye_open", "brow_height")
_LIPS = (13, 14)  # inner edges of the upper and lower lip, on the midline
_JAW = (1, 152)  # nose tip, chin
#: The lids' usual opening is this percentile of the clip's: eyes are open most of the
#: time, and a clip with many blinks or a sleepy stretch would pull a median shut.
EYE_OPEN_PERCENTILE = 75.0
_OUTER_EYE_CORNERS = (33, 263)  # right, left
_LIDS = ((159, 145, 33, 133), (386, 374, 263, 362))  # upper lid, lower lid, corners
_BROWS = ((105, 33, 133), (334, 263, 362))  # brow middle, the eye's corners


class _Float64Points:
    """(n, L, d) landmarks read as float64 only where indexed: the cues use a few of
    MediaPipe's 478 points, and a long track in float64 would cost 12 KB a frame."""

    def __init__(self, points: np.ndarray):
        self.points = points
        self.shape = points.shape

    def __getitem__(self, key: Any) -> np.ndarray:
        return np.asarray(self.points[key], dtype=np.float64)


def _distance(points: np.ndarray | _Float64Points, a: int, b: int) -> np.ndarray:
    return np.linalg.norm(points[:, a, :2] - points[:, b, :2], axis=-1)


def _from_median(values: np.ndarray, frames: np.ndarray, signed: bool = False,
                 percentile: float = 50.0) -> np.ndarray:
    """|values / their median (or other percentile) over ``frames`` - 1| (signed: without
    the bars; NaN without one)."""
    known = values[frames][np.isfinite(values[frames])]
    mid = np.percentile(known, percentile) if len(known) else np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        out = values / mid - 1.0
    return out if signed else np.abs(out)


def landmark_cues(landmarks: np.ndarray, frames: np.ndarray | None = None) -> np.ndarray:
    """(n, 4) the landmark cues of each frame: ``lip_gap, jaw_drop, eye_open, brow_height``.

    Parameters
    ----------
    landmarks : (n, 478, 2 or 3) array_like
        MediaPipe's landmarks, pixels (only x and y are used); NaN in failed frames.
    frames : (n,) array_like of bool, optional
        Frames whose median is the clip's rest for ``jaw_drop``, ``eye_open`` and
        ``brow_height`` (default: every frame with landmarks).

    Returns
    -------
    (n, 4) ndarray
        ``lip_gap``: distance between the inner lips' midpoints (landmarks 13, 14) over
        the outer eye corners' (33, 263); ``jaw_drop``: the nose tip's distance from the
        chin (1, 152; in 3D where the landmarks have z, so that a nod does not shorten
        it) over the eye corners', as a fraction above (+) or below (-) its median over
        ``frames``; ``eye_open``: the lids' gap over the eye's width (159-145 / 33-133
        and 386-374 / 263-362, the mean of the two eyes) as a fraction away from its
        :data:`EYE_OPEN_PERCENTILE` percentile over ``frames`` (0 at the clip's usual
        opening, 1 for closed lids); ``brow_height``: the brows' middles (105, 334) over the
        midpoints of their eyes' corners, over 33-263, as a fraction away from its
        median. NaN where the landmarks are NaN or degenerate.
    """
    raw = np.asarray(landmarks)
    p = _Float64Points(raw)
    with np.errstate(invalid="ignore", divide="ignore"):
        eyes = _distance(p, *_OUTER_EYE_CORNERS)
        eyes = np.where(eyes > 0, eyes, np.nan)
        gap = _distance(p, *_LIPS) / eyes
        opening = np.mean([_distance(p, up, low) / _distance(p, c0, c1)
                           for up, low, c0, c1 in _LIDS], axis=0)
        height = np.mean([np.linalg.norm(p[:, brow, :2] - 0.5 * (p[:, c0, :2] + p[:, c1, :2]),
                                         axis=-1) for brow, c0, c1 in _BROWS], axis=0) / eyes
        d = p if raw.shape[-1] == 3 else _Float64Points(
            np.concatenate([raw, np.zeros_like(raw[..., :1])], -1))
        jaw = (np.linalg.norm(d[:, _JAW[0]] - d[:, _JAW[1]], axis=-1)
               / np.linalg.norm(d[:, _OUTER_EYE_CORNERS[0]] - d[:, _OUTER_EYE_CORNERS[1]],
                                axis=-1))
    use = np.isfinite(gap) if frames is None else np.asarray(frames, bool)
    return np.column_stack([gap, _from_median(jaw, use, signed=True),
                            _from_median(opening, use, percentile=EYE_OPEN_PERCENTILE),
                            _from_median(height, use)])


@dataclass(frozen=True, eq=False)
class NeutralCues:
    """Every frame's expression cues, each belonging to a region.

    Attributes
    ----------
    names : tuple of str, length C
        Blendshape names and landmark cues (:data:`LANDMARK_CUES`).
    regions : tuple of str, length C
        The region of each cue.
    weight, limit : (C,) ndarray
        Weight in the region's score; the most a rest frame may show (inf: no limit).
    values : (n, C) ndarray
        Blendshape scores in [0, 1], landmark cues as :func:`landmark_cues` gives them;
        NaN where unknown.
    region_names : tuple of str
        The regions, in the table's order.
    """

    names: tuple[str, ...]
    regions: tuple[str, ...]
    weight: np.ndarray
    limit: np.ndarray
    values: np.ndarray
    region_names: tuple[str, ...]

    def of(self, region: str) -> np.ndarray:
        """(C,) bool: the cues of one region."""
        return np.array([r == region for r in self.regions], dtype=bool)


def neutral_cues(
    blendshapes: np.ndarray,
    names: tuple[str, ...],
    landmarks: np.ndarray | None = None,
    *,
    frames: np.ndarray | None = None,
    table: RegionTable | None = None,
) -> NeutralCues:
    """The cues of every frame that the region table names.

    Parameters
    ----------
    blendshapes : (n, B) array_like
        MediaPipe's blendshape scores; NaN in failed frames.
    names : tuple of str, length B
        Their names; those no row of the table matches are left out.
    landmarks : (n, 478, 2 or 3) array_like, optional
        For the landmark cues (left out without).
    frames : (n,) array_like of bool, optional
        The frames whose median is the clip's rest (:func:`landmark_cues`).
    table : RegionTable, optional
        Default: :func:`load_region_table`.

    Returns
    -------
    NeutralCues
    """
    table = load_region_table() if table is None else table
    b = np.asarray(blendshapes, dtype=np.float64)
    columns, rows = [], []
    for j, name in enumerate(names):
        rule = table.rule(name)
        if rule is not None and rule[1] not in LANDMARK_CUES:
            columns.append(b[:, j])
            rows.append((name, *rule))
    if landmarks is not None and np.asarray(landmarks).shape[1] > _JAW[1]:
        cues = landmark_cues(landmarks, frames)
        for j, name in enumerate(LANDMARK_CUES):
            rule = table.rule(name)
            if rule is not None:
                columns.append(cues[:, j])
                rows.append((name, *rule))
    n = len(b)
    values = np.column_stack(columns) if columns else np.zeros((n, 0))
    return NeutralCues(
        names=tuple(r[0] for r in rows), regions=tuple(r[1] for r in rows),
        weight=np.array([r[3] for r in rows], dtype=float),
        limit=np.array([r[4] for r in rows], dtype=float), values=values,
        region_names=table.regions)


#: Percentile of each cue over the candidate frames taken as the clip's rest of it.
BASELINE_PERCENTILE = 10.0
#: Highest region score (weighted excess over the clip's rest) of a rest frame.
SCORE_LIMIT = 0.5


def region_scores(cues: NeutralCues, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every frame's score and rest flag in each region.

    ``score = sum_c weight_c * max(0, value_c - rest_c)`` over the region's cues, with
    ``rest_c`` the cue's :data:`BASELINE_PERCENTILE` percentile over the ``candidates``:
    0 where the region is at the clip's own rest, about the strength of the expression
    otherwise. A frame rests in the region (``ok``) if every cue is within its absolute
    limit and the score within :data:`SCORE_LIMIT`. Unknown (NaN) cues count as rest.

    Parameters
    ----------
    cues : NeutralCues
    candidates : (n,) array_like of bool
        Frames that may be neutral (frontal, with a face, not occluded).

    Returns
    -------
    scores : (n, R) ndarray
        One column per region of ``cues.region_names``.
    ok : (n, R) ndarray of bool
    """
    v = cues.values
    use = np.asarray(candidates, bool) & np.isfinite(v).any(axis=1)
    rest = np.zeros(v.shape[1])
    if use.any() and v.shape[1]:
        with warnings.catch_warnings():  # a cue unknown in every frame: its rest is 0
            warnings.simplefilter("ignore", RuntimeWarning)
            rest = np.nan_to_num(np.nanpercentile(v[use], BASELINE_PERCENTILE, axis=0))
    excess = np.nan_to_num(np.clip(v - rest, 0.0, None) * cues.weight)
    within = ~(v > cues.limit)  # NaN compares False: unknown counts as within
    scores = np.column_stack([excess[:, cues.of(r)].sum(axis=1) for r in cues.region_names])
    ok = np.column_stack([within[:, cues.of(r)].all(axis=1) for r in cues.region_names])
    return scores, ok & (scores <= SCORE_LIMIT)


# -- frames that may not be neutral -------------------------------------------------
#: A frame is occluded if its residual exceeds the clip's median by this many spreads.
OCCLUSION_SPREADS = 4.0
#: Least spread of the residual, as a fraction of its median (steady clips have tiny MADs):
#: with 4 spreads, a frame is occluded at 1.4 times the median residual or more.
MIN_SPREAD = 0.1


def occluded_frames(normalised_residual: np.ndarray, confidence: np.ndarray, *,
                    low_confidence: float = 0.5) -> np.ndarray:
    """(n,) bool: fitted frames the fit could not follow, such as a hand over the mouth.

    A frame whose residual (over the eye-corner distance) lies more than
    :data:`OCCLUSION_SPREADS` robust spreads above the clip's median (the spread is
    1.4826 times the median absolute deviation, at least :data:`MIN_SPREAD` of the
    median), or whose confidence is below ``low_confidence``: MediaPipe still places
    every landmark on a covered face, but the points no longer make a face the mask
    can take.

    Parameters
    ----------
    normalised_residual : (n,) array_like
        NaN on frames without a fit.
    confidence : (n,) array_like
        In [0, 1].
    low_confidence : float, default 0.5
    """
    q = np.asarray(normalised_residual, dtype=np.float64)
    fitted = np.isfinite(q)
    low = fitted & (np.asarray(confidence, dtype=np.float64) < low_confidence)
    if fitted.sum() < 3:
        return low
    mid = np.median(q[fitted])
    spread = max(1.4826 * np.median(np.abs(q[fitted] - mid)), MIN_SPREAD * mid)
    with np.errstate(invalid="ignore"):
        return low | (fitted & (q > mid + OCCLUSION_SPREADS * spread))


# -- choosing the frames ------------------------------------------------------------
#: A region's rest frames score at most this much above its best.
REST_TOLERANCE = 0.1
#: Largest |yaw| and |pitch| of a region's rest frames where no frontal frame rests there.
WIDE_ANGLE_DEG = 30.0


def spaced_best(score: np.ndarray, allowed: np.ndarray, count: int, min_gap: int = 1,
                tolerance: float = np.inf) -> np.ndarray:
    """Up to ``count`` allowed frames, the lowest ``score`` first, ``min_gap`` apart.

    Frames are taken in order of score (ties: the earlier frame), skipping any within
    ``min_gap`` frames of one already taken, and stopping at the first whose score is
    more than ``tolerance`` above the best.

    Returns
    -------
    (m,) ndarray of int
        Best first; empty if no frame is allowed.
    """
    s = np.asarray(score, dtype=np.float64)
    frames = np.flatnonzero(np.asarray(allowed, bool) & np.isfinite(s))
    order = frames[np.argsort(s[frames], kind="stable")]
    chosen: list[int] = []
    for frame in order:
        if s[frame] > s[order[0]] + tolerance or len(chosen) == count:
            break
        if all(abs(frame - c) >= max(min_gap, 1) for c in chosen):
            chosen.append(int(frame))
    return np.array(chosen, dtype=np.int64)


def rest_frames(scores: np.ndarray, ok: np.ndarray, candidates: np.ndarray, *,
                wider: np.ndarray | None = None, count: int = 5, min_gap: int = 1
                ) -> list[np.ndarray]:
    """Each region's rest frames: its rests if it has any, else its most neutral frames.

    The rests among the ``candidates`` (the frontal frames) if there are any, else the
    rests among the ``wider`` frames (turned further), else the most neutral candidates.

    Parameters
    ----------
    scores, ok : (n, R) array_like
        From :func:`region_scores`.
    candidates : (n,) array_like of bool
    wider : (n,) array_like of bool, optional
        Frames to look among where no candidate rests in a region.
    count, min_gap : int
        See :func:`spaced_best`; within :data:`REST_TOLERANCE` of the best.

    Returns
    -------
    list of (m,) ndarray of int
        One per region, best first; empty only without candidates.
    """
    cand = np.asarray(candidates, bool)
    wide = cand if wider is None else np.asarray(wider, bool)
    out = []
    for r in range(scores.shape[1]):
        for allowed in (cand & ok[:, r], wide & ok[:, r], cand):
            if allowed.any():
                out.append(spaced_best(scores[:, r], allowed, count, min_gap, REST_TOLERANCE))
                break
        else:
            out.append(np.zeros(0, dtype=np.int64))
    return out


def identity_frames(scores: np.ndarray, ok: np.ndarray, candidates: np.ndarray, *,
                    count: int = 5, min_gap: int = 1) -> tuple[np.ndarray, bool]:
    """Frames for the shape units: at rest in every region, the lowest total score first.

    Where no candidate rests in every region, the frames out of rest in the fewest
    regions, the lowest total score first, within :data:`REST_TOLERANCE`.

    Returns
    -------
    frames : (m,) ndarray of int
        Best first.
    neutral : bool
        Whether they rest in every region.
    """
    cand = np.asarray(candidates, bool)
    total = scores.sum(axis=1)
    full = cand & ok.all(axis=1)
    if full.any():
        return spaced_best(total, full, count, min_gap), True
    out_of_rest = (~ok).sum(axis=1)
    key = out_of_rest * (1.0 + np.max(total[cand], initial=0.0)) + total
    return spaced_best(key, cand, count, min_gap, REST_TOLERANCE), False


def region_report(frames: np.ndarray, scores: np.ndarray, ok: np.ndarray,
                  cues: NeutralCues, which: np.ndarray) -> RegionNeutrality:
    """How neutral ``frames`` are, in the region whose cues ``which`` marks.

    Parameters
    ----------
    frames : (m,) array_like of int
    scores : (n,) array_like
        The region's score of every frame.
    ok : (n,) array_like of bool
        Whether each frame rests in the region.
    cues : NeutralCues
    which : (C,) array_like of bool
        The region's cues (all of them for the whole face).

    Returns
    -------
    RegionNeutrality
        Its ``cue`` is the one nearest its limit (the highest median over the frames
        over the limit), among those with a limit.
    """
    frames = np.asarray(frames, dtype=np.int64)
    limited = np.flatnonzero(np.asarray(which, bool) & np.isfinite(cues.limit))
    cue, value, limit = "", float("nan"), float("inf")
    if len(frames) and len(limited):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            median = np.nanmedian(cues.values[np.ix_(frames, limited)], axis=0)
        ratio = np.nan_to_num(median / cues.limit[limited], nan=-np.inf)
        j = int(np.argmax(ratio))
        cue, value, limit = cues.names[limited[j]], float(median[j]), float(cues.limit[limited[j]])
    return RegionNeutrality(
        frames=tuple(int(f) for f in frames),
        scores=tuple(float(s) for s in np.asarray(scores)[frames]),
        ok=bool(len(frames)) and bool(np.asarray(ok)[frames].all()),
        cue=cue, value=value, limit=limit)


@dataclass(frozen=True, eq=False)
class NeutralEstimate:
    """Where a clip's face rests: each region's rest frames and the identity frames.

    Attributes
    ----------
    identity : (m,) ndarray of int
        Frames for the shape units, best first (``identity[0]`` is the most neutral).
    rest : dict
        Region name to its rest frames, (k,) ndarray of int, best first.
    report : dict
        Region name to :class:`~facemime.performance.RegionNeutrality`, and ``face``
        for the identity frames.
    cues : NeutralCues
    scores : (n, R) ndarray
        Every frame's score in each region (``cues.region_names``); inf for frames that
        may not be neutral (turned beyond ``wide_angle_deg``, occluded, no face).
    ok : (n, R) ndarray of bool
    candidates : (n,) ndarray of bool
        Frames that may be neutral: a face, frontal, not occluded.
    """

    identity: np.ndarray
    rest: dict
    report: dict
    cues: NeutralCues
    scores: np.ndarray
    ok: np.ndarray
    candidates: np.ndarray


def estimate_neutral(
    success: np.ndarray,
    blendshapes: np.ndarray,
    names: tuple[str, ...],
    landmarks: np.ndarray | None,
    transform: np.ndarray,
    *,
    count: int = 5,
    min_gap: int = 1,
    max_angle_deg: float = 12.0,
    wide_angle_deg: float = WIDE_ANGLE_DEG,
    exclude: np.ndarray | None = None,
    table: RegionTable | None = None,
) -> NeutralEstimate:
    """Each region's rest frames and the identity frames of a clip.

    Parameters
    ----------
    success : (n,) array_like of bool
    blendshapes : (n, B) array_like
        MediaPipe's scores; NaN in failed frames.
    names : tuple of str, length B
    landmarks : (n, 478, 2 or 3) array_like or None
        For the landmark cues (pixels).
    transform : (n, 4, 4) array_like
        MediaPipe's matrices, for the frontal test (:func:`frontal_frames`).
    count : int, default 5
        Most frames per region and for the identity.
    min_gap : int, default 1
        Least distance in frames between two frames of a region.
    max_angle_deg : float, default 12
        Largest |yaw| and |pitch| of a frontal frame (:func:`frontal_frames`): the
        identity frames are frontal, and so are the rest frames where a frontal frame
        rests in the region.
    wide_angle_deg : float, default :data:`WIDE_ANGLE_DEG`
        Where no frontal frame rests in a region, its rests among the frames turned up
        to this much (the pose method's action units hold to 60 degrees).
    exclude : (n,) array_like of bool, optional
        Frames that may not be neutral (:func:`occluded_frames`); ignored where it would
        leave no frontal frame.
    table : RegionTable, optional

    Returns
    -------
    NeutralEstimate

    Raises
    ------
    ValueError
        If no frame has a face, or ``count`` is below 1.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    frontal, angles = frontal_frames(success, transform, max_angle_deg, at_least=count)
    usable = np.ones(len(frontal), bool) if exclude is None else ~np.asarray(exclude, bool)
    candidates = frontal & usable if (frontal & usable).any() else frontal
    wider = candidates | (usable & (angles <= wide_angle_deg))
    cues = neutral_cues(blendshapes, names, landmarks, frames=candidates, table=table)
    scores, ok = region_scores(cues, candidates)
    scores = np.where(wider[:, None], scores, np.inf)
    ok &= wider[:, None]
    regions = cues.region_names
    rest = dict(zip(regions, rest_frames(scores, ok, candidates, wider=wider, count=count,
                                         min_gap=min_gap), strict=True))
    identity, _ = identity_frames(np.where(candidates[:, None], scores, np.inf),
                                  ok & candidates[:, None], candidates, count=count,
                                  min_gap=min_gap)
    report = {r: region_report(rest[r], scores[:, i], ok[:, i], cues, cues.of(r))
              for i, r in enumerate(regions)}
    report["face"] = region_report(identity, scores.sum(axis=1), np.asarray(ok.all(axis=1)), cues,
                                   _unrested_cues(cues, ok, identity))
    return NeutralEstimate(identity=identity, rest=rest, report=report, cues=cues,
                           scores=scores, ok=ok, candidates=candidates)


def _unrested_cues(cues: NeutralCues, ok: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(C,) bool: the cues of the regions not at rest on every one of ``frames`` (all the
    cues if every region is)."""
    frames = np.asarray(frames, dtype=np.int64)
    out = np.zeros(len(cues.names), dtype=bool)
    for i, region in enumerate(cues.region_names):
        if len(frames) and not ok[frames, i].all():
            out |= cues.of(region)
    return out if out.any() else np.ones(len(cues.names), dtype=bool)


def given_neutral(frames, n: int, blendshapes, names, landmarks,
                  table: RegionTable | None = None) -> NeutralEstimate:
    """The estimate for neutral frames given by the user: those frames for every region.

    The report says how neutral they are, judged against the clip (every frame with a
    face as candidate).
    """
    frames = np.asarray(frames, dtype=np.int64)
    b = np.asarray(blendshapes, dtype=np.float64)
    faces = np.asarray(np.isfinite(b).all(axis=1)) if b.shape[1] else np.ones(n, bool)
    cues = neutral_cues(b, names, landmarks, frames=faces, table=table)
    scores, ok = region_scores(cues, faces)
    regions = cues.region_names
    report = {r: region_report(frames, scores[:, i], ok[:, i], cues, cues.of(r))
              for i, r in enumerate(regions)}
    report["face"] = region_report(frames, scores.sum(axis=1), np.asarray(ok.all(axis=1)), cues,
                                   _unrested_cues(cues, ok, frames))
    return NeutralEstimate(identity=frames, rest=dict.fromkeys(regions, frames), report=report,
                           cues=cues, scores=scores, ok=ok, candidates=faces)


def reference_actions(actions: np.ndarray, unit_ids: tuple[str, ...], rest: dict,
                      fallback: np.ndarray | Sequence[int],
                      table: RegionTable | None = None) -> np.ndarray:
    """(K,) each action unit's neutral reference: its median over its region's rest frames.

    Parameters
    ----------
    actions : (n, K) array_like
        Fitted action units (NaN on failed frames).
    unit_ids : tuple of str, length K
    rest : dict
        Region name to its rest frames.
    fallback : (m,) array_like of int
        Frames for units no region lists, or whose region has no rest frames (the
        identity frames).
    table : RegionTable, optional

    Returns
    -------
    (K,) ndarray
        0 for a unit without a finite value on its frames.
    """
    table = load_region_table() if table is None else table
    a = np.asarray(actions, dtype=np.float64)
    out = np.zeros(len(unit_ids))
    for k, unit in enumerate(unit_ids):
        frames = rest.get(table.unit_region(unit), ())
        frames = np.asarray(frames if len(frames) else fallback, dtype=np.int64)
        column = a[frames, k] if len(frames) else np.array([])
        if np.isfinite(column).any():
            out[k] = float(np.nanmedian(column))
    return out


def neutrality_problems(report: dict) -> list[str]:
    """One line for each region of ``report`` (and the identity) that found no rest."""
    lines = []
    for region, r in report.items():
        if r.ok or not r.frames:
            continue
        if r.cue and r.value > r.limit:
            why = f"{r.cue} {r.value:.2f}, above its limit {r.limit:g}"
        else:
            why = f"{r.scores[0]:.2f} above the clip's rest, more than {SCORE_LIMIT:g}"
        if region == "face":
            lines.append(f"no frame is neutral in every region: the shape units are fitted "
                         f"on the most neutral ({', '.join(map(str, r.frames))}: {why})")
        else:
            lines.append(f"no neutral {region} in any frame: its action units are taken "
                         f"relative to the most neutral (frame {r.frames[0]}: {why})")
    return lines
