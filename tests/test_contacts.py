"""Retargeting with contacts: eyes close, lips touch and never cross, smiles scale."""

from __future__ import annotations

import numpy as np
import pytest

import factories
from conftest import shared_file
from facemime.performance import Performance
from facemime.retarget.animate import target_meshes
from facemime.retarget.contacts import (
    CATCH_UP,
    TOUCH_MARGIN,
    contact_alpha,
    contact_geometry,
    corner_lifts,
    eye_apertures,
    lip_gaps,
    mouth_width,
)
from facemime.retarget.target import Target


def scripted(model, units: tuple[str, ...], actions: np.ndarray, sigma: np.ndarray
             ) -> Performance:
    """A driver performance with the given units (frame 0 is its neutral)."""
    return factories.performance(
        model, len(actions), units=units, actions=actions, shape_units=sigma, method="script",
        source={"path": "test", "frames": len(actions), "fps": 25.0, "width": 0, "height": 0},
        scale=np.ones(len(actions)))


def synthetic_target(model, sigma: np.ndarray, rest: dict[str, float] | None = None
                     ) -> Target:
    rest_alpha = model.full_alpha(tuple(rest or ()), np.array(list((rest or {}).values())))
    return Target("synthetic", np.zeros((8, 8, 3), np.uint8), sigma, 100.0, np.zeros(3),
                  np.zeros(2), np.zeros((model.n_vertices, 2)), rest_alpha)


def sigma_of(model, **units: float) -> np.ndarray:
    sigma = np.zeros(model.n_shape_units)
    for name, value in units.items():
        sigma[model.shape_unit_ids.index(name)] = value
    return sigma


def test_measures_are_linear_and_the_geometry_is_the_units_own(candide):
    """The measures are linear in alpha, so one unit step moves each by its geometry."""
    geo = contact_geometry(candide)
    rest = candide.deform()
    for uid, index, measure, expected in (("FAP19", 0, eye_apertures, geo.eye[0]),
                                          ("FAP10", 1, lip_gaps, geo.lip[1]),
                                          ("FAP60", 1, corner_lifts, geo.corner[1])):
        moved = candide.deform(alpha=candide.full_alpha([uid], np.array([0.01])))
        assert (measure(moved) - measure(rest))[index] == pytest.approx(0.01 * expected)
    assert np.all(geo.eye < 0) and np.all(geo.lip < 0) and np.all(geo.corner > 0)
    # The mean mask: eyes open, lips closed.
    assert np.all(eye_apertures(rest) > 0.05) and np.allclose(lip_gaps(rest), 0.0)


def test_a_closed_driver_eye_closes_a_taller_target_eye(candide):
    """A driver with small eyes blinks fully; the target's eyes are much taller (SU4):
    its lids close by the same fraction, exactly, instead of by the same travel."""
    small = sigma_of(candide, SU4=-0.3)
    per_unit = eye_apertures(candide.action_units[candide.action_unit_index("AUV6")])[0]
    shut = -eye_apertures(candide.deform(sigma=small))[0] / per_unit
    driver = scripted(candide, ("AUV6", "FAP19"),
                      np.array([[0.0, 0.0], [0.5 * shut, 0.0], [shut, 0.0], [0.0, 0.03]]),
                      small)
    target = synthetic_target(candide, sigma_of(candide, SU4=0.6))
    d = candide.deform(sigma=driver.shape_units,
                       alpha=candide.full_alpha(driver.action_unit_ids, driver.actions))
    closure = 1 - eye_apertures(d) / eye_apertures(d[0])
    assert closure[2] == pytest.approx([1.0, 1.0], abs=1e-9)  # the driver's blink
    plain = target_meshes(driver, candide, target, contacts=False)
    fixed = target_meshes(driver, candide, target)
    rest = eye_apertures(fixed[0])
    assert np.all(1 - eye_apertures(plain[2]) / rest < 0.5)  # the bare travel: half open
    np.testing.assert_allclose(1 - eye_apertures(fixed) / rest, np.clip(closure, 0, None),
                               atol=1e-9)
    # A wink: one eye only, and the other stays at rest.
    assert closure[3, 0] > 0.2 and abs(closure[3, 1]) < 1e-9
    np.testing.assert_allclose(eye_apertures(fixed[3]), [(1 - closure[3, 0]) * rest[0],
                                                         rest[1]], atol=1e-9)


def test_lips_touch_where_the_drivers_touch_and_never_cross(candide):
    """Whatever the driver does to its lips, the target's inner lips never cross; where
    the driver's touch (within TOUCH_MARGIN of its neutral's closed lips) the target's
    touch exactly, even when its photo was fitted with parted lips; open, the gap follows
    the driver's, catching up with all of it."""
    rng = np.random.default_rng(3)
    units = ("AUV11", "AUV0", "AUV9", "FAP4", "FAP5", "AUV2")
    actions = np.vstack([np.zeros(len(units)),
                         rng.uniform([-0.4, -0.3, -0.5, -0.03, -0.01, -0.5],
                                     [1.0, 1.0, 0.5, 0.04, 0.03, 1.0], (200, len(units)))])
    driver = scripted(candide, units, actions, np.zeros(candide.n_shape_units))
    target = synthetic_target(candide, sigma_of(candide, SU11=0.4), {"AUV11": 0.12})
    g = target_meshes(driver, candide, target)
    d = candide.deform(alpha=candide.full_alpha(units, actions))
    gap_t, gap_d = lip_gaps(g), lip_gaps(d)
    assert gap_t.min() >= -1e-12
    plain = lip_gaps(target_meshes(driver, candide, target, contacts=False))
    assert (plain < -0.01).any()  # without contacts the lips would cross
    touching = gap_d <= TOUCH_MARGIN  # the driver's neutral lips are closed (gap 0)
    assert touching.sum() > 50
    np.testing.assert_allclose(gap_t[touching], 0.0, atol=1e-12)
    # The driver's neutral lips touch, so the target's do, though its photo's are apart;
    # opened, the target's gap is the driver's, less the touch's margin fading out.
    assert lip_gaps(g[0]) == pytest.approx(0.0, abs=1e-12)
    photo = lip_gaps(candide.deform(sigma=target.shape_units, alpha=target.rest_alpha))
    assert np.all(photo > 0.02)
    apart = gap_d > TOUCH_MARGIN
    assert apart.sum() > 50
    caught = gap_d - TOUCH_MARGIN * np.exp(-(gap_d - TOUCH_MARGIN) / CATCH_UP)
    np.testing.assert_allclose(gap_t[apart], caught[apart], atol=1e-9)
    wide = gap_d > TOUCH_MARGIN + 5 * CATCH_UP
    assert wide.sum() > 20
    np.testing.assert_allclose(gap_t[wide], gap_d[wide], atol=0.01 * TOUCH_MARGIN)


def test_the_lips_part_continuously_and_in_order(candide):
    """The target's gap rises from 0 at the driver's touch without a step, never falls
    as the driver's opens, and is never wider than the driver's."""
    units = ("AUV11",)
    jaw = np.concatenate([[0.0], np.linspace(-0.2, 1.2, 400)])
    driver = scripted(candide, units, jaw[:, None], np.zeros(candide.n_shape_units))
    target = synthetic_target(candide, sigma_of(candide, SU11=-0.3), {})
    gap_t = lip_gaps(target_meshes(driver, candide, target))[1:, 0]
    gap_d = lip_gaps(candide.deform(alpha=candide.full_alpha(units, jaw[1:, None])))[:, 0]
    assert np.all(np.diff(gap_t) >= -1e-12)
    assert np.all(gap_t <= np.maximum(gap_d, 0.0) + 1e-12)
    step = np.abs(np.diff(gap_t)).max()
    assert step < 2.5 * np.abs(np.diff(gap_d)).max()
    assert gap_t[-1] == pytest.approx(gap_d[-1], abs=0.05 * TOUCH_MARGIN)


def _lower_lip_height(g: np.ndarray) -> np.ndarray:
    """(...) the lower lip's height on the midline: inner lower lip to the outer lower
    lip below it (CANDIDE-3 vertices 40 and 8), model units."""
    return g[..., 40, 1] - g[..., 8, 1]


def test_a_photo_with_parted_lips_closes_them_as_it_opened_them(candide):
    """A target photo fitted with its jaw dropped and upper lip raised (a smile with
    teeth): where the driver's lips touch, its lips touch exactly, and they close by
    taking back its own jaw drop and lip raise (the chin rises, the lower lip keeps its
    height); without its rest units the lower inner lip alone stretches over the gap."""
    units = ("AUV11",)
    driver = scripted(candide, units, np.array([[0.0], [0.0], [0.5]]),
                      np.zeros(candide.n_shape_units))
    rest_units = {"AUV11": 0.25, "AUV0": 0.4}
    target = synthetic_target(candide, np.zeros(candide.n_shape_units), rest_units)
    photo = candide.deform(alpha=target.rest_alpha)
    assert lip_gaps(photo).min() > 0.05
    g = target_meshes(driver, candide, target)
    np.testing.assert_allclose(lip_gaps(g[:2]), 0.0, atol=1e-12)
    closed = g[1]
    chin = 10  # CANDIDE-3's chin vertex (facemime.model.vertices.CHIN)
    assert closed[chin, 1] - photo[chin, 1] > 0.02  # the jaw closed: the chin rose
    assert _lower_lip_height(closed) == pytest.approx(_lower_lip_height(photo), rel=0.15)
    # The same contacts without the photo's units: the lower lip stretches over the gap.
    d = candide.deform(alpha=candide.full_alpha(units, driver.actions[1:2]))
    alpha = target.rest_alpha + contact_alpha(candide, photo[None], photo, d, d[0])[0]
    stretched = candide.deform(alpha=alpha)
    assert lip_gaps(stretched) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert _lower_lip_height(stretched) > 1.5 * _lower_lip_height(photo)
    # Opened by the driver, the target's mouth opens by the driver's opening.
    gap_d = lip_gaps(candide.deform(alpha=candide.full_alpha(units, driver.actions[2:])))[0]
    np.testing.assert_allclose(lip_gaps(g[2]), gap_d - TOUCH_MARGIN * np.exp(
        -(gap_d - TOUCH_MARGIN) / CATCH_UP), atol=1e-9)


def test_a_smile_lifts_the_corners_in_proportion_to_the_mouth(candide):
    """The corner lift over the mouth width is the driver's, on a wider target mouth."""
    driver = scripted(candide, ("AUV14", "AUV2", "FAP59"),
                      np.array([[0.0, 0.0, 0.0], [-0.6, 0.5, 0.01], [-0.3, 0.2, 0.0]]),
                      sigma_of(candide, SU11=-0.3))
    target = synthetic_target(candide, sigma_of(candide, SU11=0.5))
    g = target_meshes(driver, candide, target)
    d = candide.deform(sigma=driver.shape_units,
                       alpha=candide.full_alpha(driver.action_unit_ids, driver.actions))
    lift_d = (corner_lifts(d) - corner_lifts(d[0])) / mouth_width(d[0])
    lift_t = (corner_lifts(g) - corner_lifts(g[0])) / mouth_width(g[0])
    assert lift_d[1].min() > 0.05
    np.testing.assert_allclose(lift_t, lift_d, atol=1e-9)
    plain = target_meshes(driver, candide, target, contacts=False)
    lift_p = (corner_lifts(plain) - corner_lifts(plain[0])) / mouth_width(plain[0])
    assert np.all(lift_p[1] < 0.8 * lift_d[1])  # the bare travel: less on a wider mouth


def test_corrections_touch_only_their_units(candide):
    """The contact corrections change the correcting units only, and nothing at rest."""
    g = candide.deform()
    out = contact_alpha(candide, g[None], g, g[None], g)
    assert np.allclose(out, 0.0)
    moved = candide.deform(alpha=candide.full_alpha(["AUV6", "AUV11"], np.array([0.7, -0.3])))
    out = contact_alpha(candide, moved[None], g, g[None], g)
    used = {candide.action_unit_ids[k] for k in np.flatnonzero(np.abs(out[0]) > 1e-12)}
    assert used <= {"FAP19", "FAP20", "FAP5", "FAP10", "FAP11", "FAP59", "FAP60"}
    assert {"FAP19", "FAP20", "FAP5"} <= used


def test_real_driver_onto_a_photo(candide, landmarker_path):
    """A real driver (GRID bbaf2n: blinks and speech) onto audrey.jpg: the target's eyes
    close where the driver's tracked eyes do and its lips never cross (bounds measured:
    closure at the driver's closed frames 0.89, without contacts 0.70; 40 crossed
    frames without contacts, none with them)."""
    from facemime.fitting import fit
    from facemime.tracking.tracker import track

    clip = shared_file("data", "videos", "grid", "bbaf2n.mpg")
    photo = shared_file("data", "images", "audrey.jpg")
    tracked = track(clip, landmarker=landmarker_path)
    perf = fit(tracked, candide)
    target = Target.from_photo(photo, candide, landmarker=landmarker_path)
    rest = candide.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    lm = tracked.landmarks
    aperture = ((lm[:, 374, 1] - lm[:, 386, 1]) + (lm[:, 145, 1] - lm[:, 159, 1])) / 2
    closed = 1 - aperture / np.median(aperture) > 0.6
    assert closed.sum() >= 5
    results = {}
    for contacts in (False, True):
        g = target_meshes(perf, candide, target, contacts=contacts)
        closure = 1 - eye_apertures(g).mean(axis=1) / eye_apertures(rest).mean()
        results[contacts] = (np.median(closure[closed]), int((lip_gaps(g) < -1e-9).any(
            axis=1).sum()))
    assert results[True][0] > 0.8 and results[True][0] > results[False][0] + 0.1, results
    assert results[True][1] == 0 and results[False][1] > 0, results


def test_self_target_takes_a_closed_mouth_frame(candide):
    """--target self animates the driver's own frame: one of the mouth's rest frames (lips
    closed) that the eyes rest in too, else the mouth's first, else the neutral frame."""
    import dataclasses

    from facemime.performance import RegionNeutrality
    from facemime.retarget.target import self_frame

    perf = dataclasses.replace(
        scripted(candide, ("AUV11",), np.zeros((10, 1)), np.zeros(candide.n_shape_units)),
        neutral_frame=2)
    assert self_frame(perf) == 2  # no report: the neutral frame
    mouth = RegionNeutrality(frames=(7, 5, 4), scores=(0.1, 0.2, 0.3), ok=True)
    eyes = RegionNeutrality(frames=(4, 5), scores=(0.0, 0.1), ok=True)
    assert self_frame(dataclasses.replace(perf, neutrality={"mouth": mouth,
                                                            "eyes": eyes})) == 5
    assert self_frame(dataclasses.replace(perf, neutrality={"mouth": mouth})) == 7
    open_mouth = dataclasses.replace(mouth, ok=False)
    assert self_frame(dataclasses.replace(perf, neutrality={"mouth": open_mouth})) == 2
    turned = perf.rotation.copy()
    turned[5, 0] = 25.0  # frame 5 turned 25 degrees: the next frame at rest in both
    both = {"mouth": mouth, "eyes": eyes}
    assert self_frame(dataclasses.replace(perf, rotation=turned, neutrality=both)) == 4


def test_wide_eyes_open_by_at_most_half_and_the_strip_stays_below_the_crease(candide):
    """A driver whose eyes rest narrowed and then open wide (closure -1) opens the target's
    lids by at most MAX_WIDENING of their rest aperture; and a raised lid thins the lash
    strip, so its row never passes the crease."""
    from facemime.render.eyes import eye_layers, load_eyes
    from facemime.retarget.contacts import MAX_WIDENING

    rest = candide.deform()
    narrow = candide.deform(alpha=candide.full_alpha(["AUV6"], np.array([0.7])))
    alpha = contact_alpha(candide, rest[None], rest, rest[None], narrow,
                          target_lids=np.array([1.3, 1.3]))
    wide = rest + np.einsum("k,kvc->vc", alpha[0], candide.action_units)
    np.testing.assert_allclose(eye_apertures(wide), (1 + MAX_WIDENING) * eye_apertures(rest))
    uv = rest[:, :2] * [200, -200] + [300, 300]
    creases = [v for eye in load_eyes() for v in eye.crease]
    margins = [v for eye in load_eyes() for v in eye.upper]
    for wide_open in (-0.2, -0.4):  # at -0.4 CANDIDE's own margin passes its crease
        raised = candide.deform(alpha=candide.full_alpha(["AUV6"], np.array([wide_open])))
        layers = eye_layers(raised, rest, candide.oriented_triangles(), uv)
        rows = layers.vertices[layers.n_mask:][layers.blend > 0]
        top = np.maximum(raised[creases, 1], raised[margins, 1])
        assert np.all(rows[:, 1] <= top + 1e-12), (wide_open, rows[:, 1], top)
        assert np.all(rows[:, 1] >= raised[margins, 1] - 1e-12)


def test_lids_close_by_the_fraction_of_what_is_seen(candide):
    """A photo whose visible lids (MediaPipe's) open 1.25 times as wide as its mask's: the
    ratio is measured from the landmarks and the fitted vertices, and the mask closes by
    the driver's fraction of the visible opening, so it is shut from c = 0.8 on."""
    from facemime.retarget.contacts import EYES, lid_ratio
    from facemime.tracking.track import LEFT_LIDS, RIGHT_LIDS

    rng = np.random.default_rng(11)
    vertices = rng.uniform(0, 400, (candide.n_vertices, 2))
    landmarks = np.full((478, 3), 200.0)
    for (_, pairs), lids, r in zip(EYES, (LEFT_LIDS, RIGHT_LIDS), (1.25, 1.6), strict=True):
        for (up, low), (lm_up, lm_low) in zip(pairs, lids, strict=True):
            landmarks[lm_up, :2] = vertices[up]
            landmarks[lm_low, :2] = vertices[up] + r * (vertices[low] - vertices[up])
    np.testing.assert_allclose(lid_ratio(landmarks, vertices), [1.25, 1.6])
    assert lid_ratio(np.full((478, 3), np.nan), vertices).tolist() == [1.0, 1.0]

    rest = candide.deform()
    per_unit = eye_apertures(candide.action_units[candide.action_unit_index("AUV6")])[0]
    for c in (0.4, 0.8, 0.95):
        shut = candide.deform(alpha=candide.full_alpha(
            ["AUV6"], np.array([-c * eye_apertures(rest)[0] / per_unit])))
        alpha = contact_alpha(candide, rest[None], rest, shut[None], rest,
                              target_lids=np.array([1.25, 1.25]))
        seen = eye_apertures(rest + np.einsum("k,kvc->vc", alpha[0], candide.action_units))
        np.testing.assert_allclose(seen, max(0.0, 1 - 1.25 * c) * eye_apertures(rest),
                                   atol=1e-9)
