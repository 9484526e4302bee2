"""How closed a rendered target's eyes look, against the closure the driver asks for.

For each photo, a driver that only closes its eyes (the photo's own rest mask with its
lids closed by "Eyes closed", AUV6, to a fraction ``c`` of their gap, nothing else) is
carried onto the photo through the contacts (:func:`facemime.retarget.contacts.contact_alpha`, as
``animate`` carries any driver), drawn by the front view (CPU renderer, 512 px) and read
back by MediaPipe as the judge reads a rendered video: the mean of both eyes'
``1 - aperture / aperture at c = 0`` (:func:`facemime.judge.eye_aperture`). A faithful
render reads ``c`` at every ``c``; the judge counts an eye as closed above 0.6.

Usage (from the project root)::

    .venv/bin/python tools/lid_response.py [--photos NAME ...] [--steps 11]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
PHOTOS = ("audrey.jpg", "obama4_crop.jpg", "SeanConnery.jpg", "walter2_crop.jpg",
          "cage.jpg", "single_face.jpg")


def closed_driver(model, rest: np.ndarray, closures: np.ndarray) -> np.ndarray:
    """(n, V, 3) the rest mask ``rest`` with its eyes closed to each of ``closures`` (n,)
    of its lid gap (the mean of both eyes), by "Eyes closed" (AUV6), as the fit closes a
    blinking driver's."""
    from facemime.retarget.contacts import eye_apertures

    unit = model.action_units[model.action_unit_index("AUV6")]
    gap = eye_apertures(rest[None])[0].mean()
    per_unit = gap - eye_apertures((rest + unit)[None])[0].mean()
    amounts = np.asarray(closures, dtype=np.float64) * gap / per_unit
    return rest[None] + amounts[:, None, None] * unit[None]


def response(photo: Path, closures: np.ndarray, landmarker) -> tuple[np.ndarray, np.ndarray]:
    """(MediaPipe's reading at each of ``closures``, the photo's lid ratio (2,)).

    Raises facemime's InputError where the photo shows no face.
    """
    from facemime.judge import eye_aperture
    from facemime.model import load_candide
    from facemime.render.compose import ViewSettings, front_view
    from facemime.retarget.contacts import contact_alpha
    from facemime.retarget.target import Target

    model = load_candide()
    target = Target.from_photo(photo, model)
    rest = model.deform(sigma=target.shape_units, alpha=target.rest_alpha)
    driver = closed_driver(model, rest, closures)
    # The target is the driver's own face here: its masks are the driver's, before the
    # contacts correct them.
    correction = contact_alpha(model, driver, rest, driver, rest,
                               target_lids=target.lid_ratio, target_alpha=target.rest_alpha)
    triangles = model.oriented_triangles()
    settings = ViewSettings(size=512, renderer="cpu")
    apertures = []
    for g in driver + np.einsum("nk,kvc->nvc", correction, model.action_units):
        faces = landmarker.detect(front_view(target, g, triangles, settings, rest=rest))
        if not faces:
            apertures.append(np.nan)
            continue
        points = faces[0].landmarks[None]
        apertures.append(float(np.mean([eye_aperture(points, e)[0]
                                        for e in ("right", "left")])))
    a = np.array(apertures)
    return 1.0 - a / a[0], target.lid_ratio


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", nargs="+", default=list(PHOTOS))
    parser.add_argument("--steps", type=int, default=11, help="closures from 0 to 1")
    args = parser.parse_args()
    os.environ.setdefault("FACEMIME_CANDIDE", str(SHARED / "models" / "candide3.wfm"))
    os.environ.setdefault("FACEMIME_LANDMARKER",
                          str(SHARED / "models" / "face_landmarker.task"))
    from facemime.errors import InputError
    from facemime.tracking.tracker import Landmarker

    closures = np.linspace(0.0, 1.0, args.steps)
    print("photo".ljust(20) + "lid ratio  " + " ".join(f"{c:5.2f}" for c in closures))
    found = 0
    with Landmarker(os.environ["FACEMIME_LANDMARKER"], video=False, num_faces=1) as mp:
        for name in args.photos:
            photo = SHARED / "data" / "images" / name
            if not photo.is_file():
                print(f"skipped {name}: not in {photo.parent}", file=sys.stderr)
                continue
            try:
                read, ratio = response(photo, closures, mp)
            except InputError as exc:
                print(f"skipped {name}: {exc}", file=sys.stderr)
                continue
            found += 1
            print(name.ljust(20) + f"{ratio.mean():9.2f}  "
                  + " ".join(f"{x:5.2f}" for x in read))
    if not found:
        print("no photo found", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
