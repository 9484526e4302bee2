"""Write src/facemime/data/mediapipe_candide_dense.toml from the canonical face mesh.

Run from the project root with CANDIDE-3 and the landmarker bundle resolvable::

    FACEMIME_CANDIDE=../shared/models/candide3.wfm .venv/bin/python tools/derive_dense_table.py

The derivation is :func:`facemime.fitting.dense.derive_dense_table`; the test
``tests/test_pose.py`` checks that the shipped file is what it gives.
"""

from pathlib import Path

from facemime.fitting.correspondence import format_correspondences
from facemime.fitting.dense import MAX_DISTANCE, derive_dense_table
from facemime.model.files import load_candide, resolve_landmarker
from facemime.tracking.canonical import canonical_mesh

HEADER = f"""\
MediaPipe FaceLandmarker landmark -> CANDIDE-3 vertex: every vertex with a reliable
counterpart, for the pose method. Derived by facemime.fitting.dense (do not edit by hand;
tools/derive_dense_table.py writes it): the report's 24 points as they are, then each
other vertex's nearest landmark of MediaPipe's canonical face mesh, aligned to CANDIDE's
mean shape, within its region (lids, lips) and within {MAX_DISTANCE} eye-corner distances.

One row a point: {{ vertex = CANDIDE-3 vertex, landmark = MediaPipe landmark,
label = what the point is }}.
"Left" and "right" are the subject's own."""


def main() -> None:
    model = load_candide()
    mesh = canonical_mesh(resolve_landmarker(download=False).path)
    table = derive_dense_table(model, mesh)
    out = Path(__file__).resolve().parents[1] / "src/facemime/data/mediapipe_candide_dense.toml"
    out.write_text(format_correspondences(table, HEADER), encoding="utf-8")
    print(f"{out}: {len(table)} rows")


if __name__ == "__main__":
    main()
