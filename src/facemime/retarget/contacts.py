"""Retargeting with contacts: closures carry over as closures, whatever the two faces.

Adding the driver's action units to a target (``g = g0 + S sigma_t + A alpha``) moves the
target's vertices by the driver's displacements. That is right for most of a face, and
wrong where two parts of it meet. A blink closes the driver's lids; the same lid travel on
a target with taller eyes leaves them half open, and on smaller eyes pushes the upper lid
through the lower. Lips that touch on the driver stay apart on a target whose photo was
fitted with parted lips, or cross. A smile lifts the corners by the driver's millimetres,
not in proportion to the target's mouth.

So three measures are transferred as what they are, not as displacements, each from the
driver's fitted mask to the target's, both in model coordinates (y up, frontal):

eyes
    The **closure fraction** of each eye, ``c = 1 - aperture / rest aperture`` (the mean
    gap between the upper and lower lid margins over three vertex pairs), relative to the
    driver's own neutral. The target's upper lid is then placed so that its aperture is
    ``(1 - c r)`` times its own rest aperture, never negative, with ``r`` how much wider
    the photo's visible opening is than its mask's (:func:`lid_ratio`): a closed driver
    eye closes the target's; a wide one opens it by the same fraction of the mask's
    (at most :data:`MAX_WIDENING`).
lips
    The **inner-lip gap** at three pairs along the mouth (the midline and either side).
    Up to the driver's own closed level (its neutral's gap) and a margin the target's
    lips touch exactly; beyond it the driver's gap is transferred as a displacement
    (mouth openings are of a size on all faces), catching up smoothly from the touch to
    the driver's whole gap (:data:`CATCH_UP`); they never cross. A photo
    fitted with parted lips (a smile showing teeth) closes first as it opened: its own
    opening units (:data:`OPENERS`: the jaw, the upper lip) are taken back in proportion
    to how much of their opening must close, so the jaw and chin rise with the lower lip
    and the upper lip comes down, instead of one lip stretching over the gap. The rest,
    exact, moves the target's lower inner-lip vertex of each pair.
corners
    The **lift of each lip corner** above the lips' midline, relative to the driver's
    neutral, scaled by the ratio of the two mouths' widths.

Each correction is exact because it ends with a unit that moves only the measured vertices in
y (the upper lids' FAP19/FAP20, the lower inner lip's FAP5/FAP10/FAP11, the outer corners'
FAP59/FAP60), added on top of the driver's units: the rest of the face keeps the driver's
motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import vertices as named
from ..model.candide import CandideModel
from ..tracking.track import LEFT_LIDS, RIGHT_LIDS

__all__ = ["ContactGeometry", "EYES", "LIP_PAIRS", "CORNERS", "OPENERS", "TOUCH",
           "TOUCH_MARGIN", "CATCH_UP",
           "contact_geometry", "eye_apertures", "lip_gaps", "corner_lifts", "mouth_width",
           "lid_ratio", "contact_alpha"]


def _lid_pairs(eye: named.Eye) -> tuple[tuple[int, int], ...]:
    """An eye's (upper, lower) lid margin pairs, one a column, the middle column first
    (then the others outer to inner: the order of the sum that averages them)."""
    pairs = tuple(zip(eye.upper, eye.lower, strict=True))
    middle = len(pairs) // 2
    return (pairs[middle], *pairs[:middle], *pairs[middle + 1:])


#: Per eye (the subject's left, right): the upper-lid unit and the (upper, lower) lid
#: margin vertex pairs whose mean gap is the aperture.
EYES = (("FAP19", _lid_pairs(named.EYES[0])), ("FAP20", _lid_pairs(named.EYES[1])))
#: Inner-lip (upper, lower) vertex pairs, each with the unit raising its lower vertex.
LIP_PAIRS = ((named.INNER_LIP_MIDLINE, "FAP5"), (named.INNER_LIP_LEFT, "FAP10"),
             (named.INNER_LIP_RIGHT, "FAP11"))
#: The units with which a photo's fit parts its lips (jaw drop, upper lip raiser): a
#: target whose rest has them positive closes its lips by taking them back first.
OPENERS = ("AUV11", "AUV0")
#: The outer lip corners (the subject's left, right), each with its raising unit.
CORNERS = ((named.MOUTH_CORNERS[0], "FAP59"), (named.MOUTH_CORNERS[1], "FAP60"))
#: Largest inner-lip gap (model units, about 0.03 of the eye-corner distance) of a
#: driver's lips at rest that still counts as closed: where the tracked lips touch, the
#: fitted mask's widest pair stays apart by up to this much (its 90th percentile there was
#: 0.005 to 0.030 on seven shared clips).
TOUCH = 0.03
#: How far past its closed level (its neutral's gap, up to :data:`TOUCH`) a driver's
#: inner-lip gap may be and the lips still count as touching (model units): chosen, a
#: third of :data:`TOUCH`.
TOUCH_MARGIN = 0.01
#: How fast an opening lip pair catches up with the driver's full gap (model units): past
#: the touching level ``t0`` (the closed level and :data:`TOUCH_MARGIN`) the target's
#: gap is ``gap - t0 exp(-(gap - t0) / CATCH_UP)``, so a slight parting of the driver's
#: lips parts the target's, and a wide one is carried whole. The driver's closed level is
#: where its fitted lips stop closing (a floor), not an offset of every opening: past the
#: floor the fit's gap follows the tracked lips'. Chosen, :data:`TOUCH`: the catch-up
#: is 95% done three of these past the touch, and its slope there at most 2.3.
CATCH_UP = 0.03
#: Rest apertures below this (model units) are taken as an eye shut at rest: no transfer.
MIN_APERTURE = 0.01
#: Widest opening transferred, as a fraction of the rest aperture: a driver resting with
#: narrowed eyes (the rest aperture small) would otherwise open a target's lids past
#: their crease.
MAX_WIDENING = 0.5


def eye_apertures(g: np.ndarray) -> np.ndarray:
    """(..., 2) mean lid gap of each eye (left, right), model units (y up).

    Parameters
    ----------
    g : (..., V, 3) array_like
        Masks in model coordinates.
    """
    g = np.asarray(g, dtype=np.float64)
    out = [np.mean([g[..., up, 1] - g[..., low, 1] for up, low in pairs], axis=0)
           for _, pairs in EYES]
    return np.stack(out, axis=-1)


def lip_gaps(g: np.ndarray) -> np.ndarray:
    """(..., 3) inner-lip gap at each of :data:`LIP_PAIRS`, model units (negative: crossed)."""
    g = np.asarray(g, dtype=np.float64)
    return np.stack([g[..., up, 1] - g[..., low, 1] for (up, low), _ in LIP_PAIRS], axis=-1)


def corner_lifts(g: np.ndarray) -> np.ndarray:
    """(..., 2) height of each outer lip corner above the inner lips' midline, model units."""
    g = np.asarray(g, dtype=np.float64)
    upper, lower = named.INNER_LIP_MIDLINE
    middle = 0.5 * (g[..., upper, 1] + g[..., lower, 1])
    return np.stack([g[..., v, 1] - middle for v, _ in CORNERS], axis=-1)


def mouth_width(g: np.ndarray) -> np.ndarray:
    """(...) distance between the outer lip corners, model units."""
    g = np.asarray(g, dtype=np.float64)
    return np.linalg.norm(g[..., CORNERS[0][0], :] - g[..., CORNERS[1][0], :], axis=-1)


@dataclass(frozen=True)
class ContactGeometry:
    """How much each correcting unit moves its measure, per unit of coefficient.

    Attributes
    ----------
    eye : (2,) ndarray
        Change of each eye's aperture per unit of its upper-lid unit (negative: closing).
    lip : (3,) ndarray
        Change of each lip pair's gap per unit of its lower-lip unit.
    corner : (2,) ndarray
        Change of each corner's lift per unit of its raising unit.
    """

    eye: np.ndarray
    lip: np.ndarray
    corner: np.ndarray


def contact_geometry(model: CandideModel) -> ContactGeometry:
    """The measures' derivatives in the correcting units (they are linear in alpha)."""
    def unit(uid: str) -> np.ndarray:
        return model.action_units[model.action_unit_index(uid)]

    eye = np.array([eye_apertures(unit(uid))[i] for i, (uid, _) in enumerate(EYES)])
    lip = np.array([lip_gaps(unit(uid))[i] for i, (_, uid) in enumerate(LIP_PAIRS)])
    corner = np.array([corner_lifts(unit(uid))[i] for i, (_, uid) in enumerate(CORNERS)])
    if np.any(np.abs(eye) < 1e-9) or np.any(np.abs(lip) < 1e-9) or np.any(
            np.abs(corner) < 1e-9):
        raise ValueError("the model's contact units do not move the contact vertices")
    return ContactGeometry(eye, lip, corner)


def _touching_gap(driver_gap: np.ndarray, driver_rest: np.ndarray) -> np.ndarray:
    """The target's lip gaps: touching where the driver's touch, its opening beyond.

    The driver's lips are closed at ``closed = clip(driver_rest, 0, TOUCH)`` (its
    neutral's gap: the mouth's rest frames are chosen closed; a neutral whose lips are
    apart, where a clip has no closed mouth, still counts its opening beyond ``TOUCH``:
    the target's lips part as far as the driver's are seen to, not relative to a
    neutral that was never closed) and touch up to ``t0 = closed + TOUCH_MARGIN``. The
    target's gap is zero there, whatever the target photo's own gap (a smile with teeth
    closes too), and past it ``gap - t0 exp(-(gap - t0) / CATCH_UP)``: continuous at the
    touch, increasing, and the driver's whole gap once the lips are well apart.
    """
    t0 = np.clip(driver_rest, 0.0, TOUCH) + TOUCH_MARGIN
    over = np.asarray(driver_gap, dtype=np.float64) - t0
    caught = driver_gap - t0 * np.exp(-np.maximum(over, 0.0) / CATCH_UP)
    return np.where(over > 0.0, caught, 0.0)


def lid_ratio(landmarks: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(2,) how much wider each eye opens in a photo than its fitted mask's lids.

    The mask's lid vertices sit a little inside the visible opening (on the shared
    target photos MediaPipe's lids are 1.05 to 1.28 times as far apart), so closing the
    mask by the driver's fraction of the *mask's* aperture leaves the visible eye open
    by that much more. Both in the photo's pixels, so the head's pose cancels.

    Parameters
    ----------
    landmarks : (478, 2 or 3) array_like
        MediaPipe's landmarks in the photo, pixels.
    vertices : (V, 2) array_like
        The fitted mask's vertices in the photo (a target's ``uv``), pixels.

    Returns
    -------
    (2,) ndarray
        Left eye, right eye: MediaPipe's mean lid gap over the mask's, clipped to [1, 2];
        1 where either is degenerate.
    """
    lm = np.asarray(landmarks, dtype=np.float64)[:, :2]
    v = np.asarray(vertices, dtype=np.float64)[:, :2]
    out = np.ones(2)
    for i, ((_, pairs), lids) in enumerate(zip(EYES, (LEFT_LIDS, RIGHT_LIDS), strict=True)):
        seen = np.mean([np.linalg.norm(lm[up] - lm[low]) for up, low in lids])
        fitted = np.mean([np.linalg.norm(v[up] - v[low]) for up, low in pairs])
        if np.isfinite(seen) and np.isfinite(fitted) and fitted > 1e-6:
            out[i] = float(np.clip(seen / fitted, 1.0, 2.0))
    return out


def _closing_openers(model: CandideModel, gaps: np.ndarray, wanted: np.ndarray,
                     rest_alpha: np.ndarray) -> np.ndarray:
    """(n, K) the photo's own opening units taken back, to close its lips as it opened
    them: each of :data:`OPENERS` positive at rest by ``-phi`` of its rest value, ``phi =
    min(1, c / R)``, ``c`` the mean gap to close (current over wanted, model units) and
    ``R`` the mean gap those units open at rest."""
    out = np.zeros((len(gaps), model.n_action_units))
    rest_alpha = np.asarray(rest_alpha, dtype=np.float64)
    units = [model.action_unit_index(u) for u in OPENERS]
    amounts = np.maximum(rest_alpha[units], 0.0)
    opened = np.array([lip_gaps(model.action_units[i]).mean() for i in units])
    reach = float(np.sum(amounts * np.maximum(opened, 0.0)))
    if reach <= 1e-9:
        return out
    close = np.maximum(np.mean(gaps - wanted, axis=-1), 0.0)
    phi = np.minimum(close / reach, 1.0)
    out[:, units] = -phi[:, None] * amounts
    return out


def _corrected(model: CandideModel, g: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(n, V, 3) masks ``g`` with the corrections ``alpha`` (n, K) added (only the units
    they use)."""
    moved = np.flatnonzero(np.any(alpha, axis=0))
    return g + np.einsum("nk,kvc->nvc", alpha[:, moved], model.action_units[moved])


def contact_alpha(model: CandideModel, target_g: np.ndarray, target_rest: np.ndarray,
                  driver_g: np.ndarray, driver_rest: np.ndarray, *,
                  target_lids: np.ndarray | None = None,
                  target_alpha: np.ndarray | None = None) -> np.ndarray:
    """Corrections to the target's action units that carry the contacts over.

    Parameters
    ----------
    model : CandideModel
    target_g : (n, V, 3) array_like
        The target's masks with the driver's (relative) units added, model coordinates.
    target_rest : (V, 3) array_like
        The target's rest mask (its photo's fit).
    driver_g : (n, V, 3) array_like
        The driver's fitted masks (its shape units and its units), model coordinates.
    driver_rest : (V, 3) array_like
        The driver's neutral mask (its shape units and its neutral reference units).
    target_lids : (2,) array_like, optional
        The target photo's visible lid gap over its mask's (:func:`lid_ratio`, default
        1): the lids close by the driver's fraction of the *visible* aperture, ``a_rest
        - c * ratio * a_rest``, shut from ``c = 1 / ratio`` on; they open (``c < 0``)
        by the driver's fraction of the mask's, at most :data:`MAX_WIDENING`.
    target_alpha : (K,) array_like, optional
        The target's rest action units over all the model's units (its photo's fit):
        where they part its lips (:data:`OPENERS`), the lips close first by taking them
        back. Without them the lower inner lip alone closes the gap.

    Returns
    -------
    (n, K) ndarray
        To add to the target's alpha over all the model's units (nonzero only on the
        correcting units): its lids at the driver's closure fraction, its lips touching
        where the driver's touch and never crossed, its corners lifted in proportion to
        its mouth width.
    """
    geo = contact_geometry(model)
    tg, tr = np.asarray(target_g, np.float64), np.asarray(target_rest, np.float64)
    dg, dr = np.asarray(driver_g, np.float64), np.asarray(driver_rest, np.float64)
    out = np.zeros((len(tg), model.n_action_units))

    d_rest = eye_apertures(dr)
    t_rest = eye_apertures(tr)
    closure = 1.0 - eye_apertures(dg) / np.where(d_rest > MIN_APERTURE, d_rest, np.nan)
    ratio = np.ones(2) if target_lids is None else np.asarray(target_lids, np.float64)
    closure = np.clip(closure, -MAX_WIDENING, 1.0)
    seen = np.where(closure > 0, closure * ratio, closure)  # opening: the mask's fraction
    wanted = np.maximum((1.0 - seen) * t_rest, 0.0)
    shift = (wanted - eye_apertures(tg)) / geo.eye
    for i, (uid, _) in enumerate(EYES):
        ok = np.isfinite(shift[:, i]) & (d_rest[i] > MIN_APERTURE) & (t_rest[i] > MIN_APERTURE)
        out[ok, model.action_unit_index(uid)] += shift[ok, i]

    wanted = _touching_gap(lip_gaps(dg), lip_gaps(dr))
    if target_alpha is not None:
        out += _closing_openers(model, lip_gaps(tg), wanted, target_alpha)
    shift = (wanted - lip_gaps(_corrected(model, tg, out))) / geo.lip
    for i, (_, uid) in enumerate(LIP_PAIRS):
        out[:, model.action_unit_index(uid)] += np.nan_to_num(shift[:, i])

    # The lips' correction moved the midline the lifts are measured from: measure them
    # on the mask as corrected so far.
    tg = _corrected(model, tg, out)
    widths = float(mouth_width(tr) / max(float(mouth_width(dr)), 1e-9))
    wanted = corner_lifts(tr) + (corner_lifts(dg) - corner_lifts(dr)) * widths
    shift = (wanted - corner_lifts(tg)) / geo.corner
    for i, (_, uid) in enumerate(CORNERS):
        out[:, model.action_unit_index(uid)] += np.nan_to_num(shift[:, i])
    return out
