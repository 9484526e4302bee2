"""How the fitted action units move when a rigid, neutral head only turns.

Each target photo's own fitted mask, textured from the photo, is rendered by the profile
view (orthographic, with its head) turned from ``-yaw`` to ``+yaw`` degrees and nothing
else: no expression, no roll, no nod. The renders are tracked as one video by MediaPipe
and fitted by the pose method, as a user's clip would be. Whatever a unit does across
the sweep is then what turning alone makes of it.

For each unit, over each photo's sweep, the least-squares fit of its change from the
most frontal frame on ``sin(yaw)`` (one-sided: the two sides of the face opposite) and
``1 - cos(yaw)`` (both ways alike), with ``yaw`` the fitted one, radians. Printed: each
unit's median coefficients over the photos, their range, and on how many photos each
has the median's sign; then the fitted yaw's gain on the rendered one and how far the
fitted roll drifts (the render has none).

Usage (from the project root)::

    .venv/bin/python tools/yaw_bias.py [--photos NAME ...] [--yaw 40] [--steps 41]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
PHOTOS = ("audrey.jpg", "obama4_crop.jpg", "SeanConnery.jpg", "cage.jpg", "walter2_crop.jpg",
          "terminator_crop.jpg", "single_face.jpg", "lenna.png", "breakingbad.jpg",
          "joconde.jpg", "openface_sample1.jpg", "openface_sample3.jpg", "lfpw_0001.png",
          "lfpw_0002.png")


def facemime(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "facemime", *args, "--quiet"], check=True,
                   stdout=subprocess.DEVNULL)


def render_sweep(photo: Path, folder: Path, yaws: np.ndarray) -> None:
    """The photo's rest mask turned by each of ``yaws`` (degrees), as numbered PNGs.

    Raises facemime's InputError where the photo shows no face.
    """
    from facemime.model import load_candide
    from facemime.render.compose import ViewSettings, profile_frame, profile_view
    from facemime.retarget.target import Target

    model = load_candide()
    target = Target.from_photo(photo, model)
    rest = model.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    triangles = model.oriented_triangles()
    folder.mkdir(parents=True, exist_ok=True)
    for i, yaw in enumerate(yaws):
        settings = ViewSettings(size=512, renderer="cpu", yaw=float(yaw))
        view = profile_view(target, rest, triangles, settings,
                            profile_frame(rest, settings.yaw, 512), rest=rest)
        Image.fromarray(view).save(folder / f"{i:03d}.png")


def sweep_terms(perf_path: Path) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """({unit: (2,) coefficients on sin(yaw), 1 - cos(yaw)}, fitted yaw, fitted roll)."""
    from facemime.performance import Performance

    p = Performance.load(perf_path)
    ok = p.success
    yaw, roll, actions = p.rotation[ok, 0], p.rotation[ok, 2], p.actions[ok]
    front = int(np.argmin(np.abs(yaw)))
    y = np.radians(yaw)
    basis = np.column_stack([np.sin(y), 1 - np.cos(y)])
    terms = {u: np.linalg.lstsq(basis, actions[:, k] - actions[front, k], rcond=None)[0]
             for k, u in enumerate(p.action_unit_ids)}
    return terms, yaw, roll


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", nargs="+", default=list(PHOTOS))
    parser.add_argument("--yaw", type=float, default=40.0, help="largest turn, degrees")
    parser.add_argument("--steps", type=int, default=41)
    args = parser.parse_args()
    from facemime.errors import InputError

    # The shared models, for the renders here and the tracking and fits it runs.
    os.environ.setdefault("FACEMIME_CANDIDE", str(SHARED / "models" / "candide3.wfm"))
    os.environ.setdefault("FACEMIME_LANDMARKER",
                          str(SHARED / "models" / "face_landmarker.task"))
    yaws = np.linspace(-args.yaw, args.yaw, args.steps)
    per_photo, gains, drifts = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.photos:
            photo = SHARED / "data" / "images" / name
            if not photo.is_file():
                print(f"skipped {name}: not in {photo.parent}", file=sys.stderr)
                continue
            folder = Path(tmp) / Path(name).stem
            try:
                render_sweep(photo, folder, yaws)
            except InputError as exc:
                print(f"skipped {name}: {exc}", file=sys.stderr)
                continue
            track, perf = folder.with_suffix(".npz"), folder.with_suffix(".json")
            facemime("track", str(folder), "-o", str(track), "--fps", "10")
            facemime("fit", str(track), "-o", str(perf))
            terms, fitted, roll = sweep_terms(perf)
            per_photo.append(terms)
            gains.append(float(np.polyfit(yaws[:len(fitted)], fitted, 1)[0]))
            drifts.append(float(np.ptp(roll)))
            print(f"{name}: fitted yaw {fitted.min():+.1f} to {fitted.max():+.1f}, "
                  f"roll range {np.ptp(roll):.1f}", file=sys.stderr)
    if not per_photo:
        print("no photo found", file=sys.stderr)
        return 1
    n = len(per_photo)
    print(f"{n} photos, rendered yaw -{args.yaw:g} to +{args.yaw:g} degrees; "
          "coefficients in the unit's own scale per unit of sin(yaw) and of 1 - cos(yaw)")
    print(f"{'unit':6s} {'sin median':>11s} {'range':>18s} {'same sign':>9s}   "
          f"{'1-cos median':>12s} {'range':>18s} {'same sign':>9s}")
    for unit in per_photo[0]:
        c = np.array([t[unit] for t in per_photo])
        cells = []
        for j in range(2):
            med = float(np.median(c[:, j]))
            same = int(np.sum(np.sign(c[:, j]) == np.sign(med)))
            cells.append(f"{med:+11.4f} {c[:, j].min():+8.4f}..{c[:, j].max():+8.4f} "
                         f"{same:4d}/{n:<4d}")
        print(f"{unit:6s} {cells[0]}   {cells[1]}")
    print(f"fitted yaw over rendered: median {np.median(gains):.2f} "
          f"(range {min(gains):.2f}-{max(gains):.2f}); fitted roll drifts by a median "
          f"{np.median(drifts):.1f} degrees over the sweep (rendered: none)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
