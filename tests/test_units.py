"""The default unit set earns its place on real faces: no unit dead, none held at a bound."""

from __future__ import annotations

import numpy as np
import pytest

from facemime.data import parse_data
from facemime.errors import DataError
from facemime.fitting import fit
from facemime.fitting.activity import (
    DEAD_RANGE,
    PINNED_SHARE,
    UnitActivity,
    unit_activity,
    unit_sizes,
)
from facemime.fitting.pose import UnitSet, load_unit_set, unit_set_from_data

#: Clips with smiles (default, single_face), blinks (bbaf2n, al_pacino), speech and head
#: motion (bill_clinton), and a long interview (2015-10-15-15-14).
CLIPS = ("default.wmv", "single_face.mp4", "grid/bbaf2n.mpg",
         "ytc_0188_03_021_al_pacino.avi", "ytc_0417_02_003_bill_clinton.avi",
         "2015-10-15-15-14.avi")


def test_activity_measures_range_and_bounds(candide):
    units = UnitSet(("AUV11", "FAP59"), np.array([-0.5, -0.1]), np.array([1.0, 0.1]),
                    np.array([0.02, 0.2]))
    sizes = unit_sizes(candide, units.ids)
    eye = np.linalg.norm(candide.vertices[20] - candide.vertices[53])
    assert sizes == pytest.approx([np.linalg.norm([0, -0.26, -0.1]) / eye, 1.0 / eye])
    rng = np.random.default_rng(0)
    actions = np.column_stack([rng.uniform(0.0, 0.5, 1000), np.full(1000, -0.1)])
    actions[:100, 0] = -0.5  # 10% at the lower bound
    out = unit_activity(actions, np.ones(1000, bool), units, sizes)
    assert [a.unit for a in out] == ["AUV11", "FAP59"]
    assert out[0].at_lower == pytest.approx(0.1) and out[0].pinned and not out[0].dead
    assert out[0].extent == pytest.approx((out[0].high - out[0].low) * sizes[0])
    assert out[1].dead and out[1].at_lower == 1.0 and out[1].extent == 0.0
    with pytest.raises(ValueError):
        unit_activity(actions, np.zeros(1000, bool), units, sizes)


def test_unit_file_rows_read_and_errors_name_the_key():
    data = parse_data('# a comment\n[units]\n'
                      'AUV11 = { lower = -0.5, upper = 1.3, penalty = 0.02, why = "jaw drop" }\n'
                      'FAP5 = { lower = -1, upper = 1, penalty = 0, why = "integers too" }\n',
                      "x.toml")
    units = unit_set_from_data(data, "x.toml")
    assert units.ids == ("AUV11", "FAP5") and units.reasons == ("jaw drop", "integers too")
    assert units.lower.tolist() == [-0.5, -1.0] and units.upper.tolist() == [1.3, 1.0]
    assert units.penalty.tolist() == [0.02, 0.0]
    with pytest.raises(DataError, match=r"^x\.toml: units\.AUV6: lacks upper, penalty"):
        unit_set_from_data({"units": {"AUV6": {"lower": -1.0, "why": "short"}}}, "x.toml")
    with pytest.raises(DataError, match=r"^x\.toml: units\.AUV6\.lower: must be a number"):
        unit_set_from_data({"units": {"AUV6": {"lower": "-1", "upper": 1, "penalty": 0,
                                               "why": "a string"}}}, "x.toml")
    with pytest.raises(DataError, match=r"^x\.toml: units\.AUV6\.why: must be a non-empty"):
        unit_set_from_data({"units": {"AUV6": {"lower": -1, "upper": 1, "penalty": 0,
                                               "why": ""}}}, "x.toml")
    with pytest.raises(DataError, match=r"^x\.toml: lacks units"):
        unit_set_from_data({}, "x.toml")


@pytest.mark.slow
def test_no_default_unit_is_dead_or_pinned_on_real_clips(candide, shared_track):
    """On six shared clips (tools/unit_activity.py runs all 15 for the docs): no unit
    of the default set is at a bound in more than 5% of any clip's frames, each moves
    its vertex by 1% of the eye-corner distance on at least two of them, and the
    smile's outer corners move on both smiling clips (measured: 1.2-1.6% on default,
    1.5% on single_face for FAP59)."""
    units = load_unit_set()
    sizes = unit_sizes(candide, units.ids)
    table: dict[str, list[UnitActivity]] = {}
    for clip in CLIPS:
        tracked = shared_track(clip)
        actions = fit(tracked, candide, action_units=units, smoothing="none").actions
        table[clip] = unit_activity(actions, tracked.success, units, sizes)
    pinned = [(clip, a.unit, max(a.at_lower, a.at_upper)) for clip, rows in table.items()
              for a in rows if a.pinned]
    assert not pinned, f"held at a bound in more than {PINNED_SHARE:.0%} of frames: {pinned}"
    live = {u: sum(not rows[k].dead for rows in table.values())
            for k, u in enumerate(units.ids)}
    dead = [u for u, count in live.items() if count < 2]
    assert not dead, f"moving less than {DEAD_RANGE:.0%} on all but one clip: {dead}"
    for clip in ("default.wmv", "single_face.mp4"):
        corners = [a for a in table[clip] if a.unit == "FAP59"]
        assert corners[0].extent > 0.01, (clip, corners)
