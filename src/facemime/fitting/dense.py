"""The dense MediaPipe to CANDIDE-3 correspondence table, derived from the canonical mesh.

The pose method fits every CANDIDE-3 vertex that has a reliable MediaPipe counterpart,
not only the report's 24. The table ``mediapipe_candide_dense`` is derived here, once,
and shipped as a data file (``tools/derive_dense_table.py`` writes it with
:func:`~facemime.fitting.correspondence.format_correspondences`; a test checks that
the shipped file is what :func:`derive_dense_table` gives):

1. Align MediaPipe's canonical face mesh (:mod:`facemime.tracking.canonical`, centimetres) to
   CANDIDE's mean shape by the similarity transform that best maps the report's 24
   points (``mediapipe_candide_paper``) onto their vertices (:func:`similarity_fit`).
2. Keep the report's 24 pairs as they are (chosen and checked by hand).
3. Give every other vertex its nearest aligned canonical vertex, among the landmarks of
   its own region: the lids of an eye and the lips of a closed mouth lie on top of each
   other, so a vertex takes a landmark on its own side of the midline (or on it), and
   a vertex that CANDIDE's "eyes closed" unit moves down takes an upper-lid
   landmark, one that "jaw drop" moves down a lower-lip landmark, and so on
   (:func:`vertex_regions`, regions in ``data/mediapipe_regions.toml``).
4. Leave out the repeated copies of midline vertices (:func:`_duplicate`), and keep a
   pair only if the two points lie within :data:`MAX_DISTANCE` eye-corner
   distances of each other, each landmark used once (closest pair first).

Vertices on the top of the head and the forehead above MediaPipe's mesh have no
counterpart and stay out.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from typing import Any

import numpy as np

from ..data import DataError, as_indices, as_table, check_keys, load_data
from ..model.candide import CandideModel
from ..model.vertices import LEFT_EYE_CORNERS, OUTER_EYE_CORNERS
from ..tracking.canonical import CanonicalMesh
from .correspondence import Correspondences, load_correspondences

__all__ = ["DERIVED_WEIGHT", "MAX_DISTANCE", "REGIONS", "derive_dense_table", "load_regions",
           "regions_from_data", "row_weights", "similarity_fit", "vertex_regions"]

#: Weight of a derived pair in the pose fit, against 1 for the report's 24 pairs, which
#: were chosen by hand: a nearest canonical vertex is only near the point it stands for.
DERIVED_WEIGHT = 0.25

#: Largest distance of a kept pair after alignment, in eye-corner distances of the mean
#: shape (about 9 mm on an adult face).
MAX_DISTANCE = 0.06

#: The landmark regions of ``data/mediapipe_regions.toml`` (:func:`vertex_regions` gives
#: each vertex one of them, or ``face``).
REGIONS = ("upper_lid", "lower_lid", "eye_corners", "upper_lip", "lower_lip", "lip_corners")
_LEFT_OUTER, _RIGHT_OUTER = OUTER_EYE_CORNERS
_LEFT_INNER = LEFT_EYE_CORNERS[1]
_LID_REACH = 0.06  # model units from the corners' line: the lids, not the brow or cheek
_CORNER_UNITS = ("FAP6", "FAP7", "FAP53", "FAP54")


def regions_from_data(data: Mapping[str, Any], file: str = "mediapipe_regions.toml"
                      ) -> dict[str, tuple[int, ...]]:
    """The landmark regions of a file like ``data/mediapipe_regions.toml``, by name.

    Raises
    ------
    DataError
        If a region of :data:`REGIONS` is missing or another is named, a region is not an
        array of landmark indices, or a landmark is in two regions.
    """
    check_keys(data, file, "", required=("regions",))
    table = as_table(data["regions"], file, "regions")
    check_keys(table, file, "regions", required=REGIONS)
    regions = {name: as_indices(ids, file, f"regions.{name}") for name, ids in table.items()}
    owner: dict[int, str] = {}
    for name, ids in regions.items():
        for landmark in ids:
            if landmark in owner:
                raise DataError(f"landmark {landmark} is in {owner[landmark]} too", file=file,
                                key=f"regions.{name}")
            owner[landmark] = name
    return regions


@cache
def load_regions() -> dict[str, tuple[int, ...]]:
    """The landmark regions of ``data/mediapipe_regions.toml``, by name."""
    return regions_from_data(load_data("mediapipe_regions"))


def similarity_fit(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``target ~ s R source + t`` (rotation without reflection).

    Parameters
    ----------
    source, target : (N, 3) array_like
        Corresponding points.

    Returns
    -------
    s : float
    R : (3, 3) ndarray
    t : (3,) ndarray
    """
    x = np.asarray(source, dtype=np.float64)
    y = np.asarray(target, dtype=np.float64)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    u, sv, vt = np.linalg.svd(yc.T @ xc / len(x))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rotation = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / xc.var(axis=0).sum())
    return scale, rotation, my - scale * rotation @ mx


def vertex_regions(model: CandideModel) -> list[str]:
    """The landmark region each CANDIDE-3 vertex may match, from its action units.

    ``lip_corners``: moved by the MPEG-4 lip-corner units (FAP 6, 7, 53, 54);
    ``upper_lid`` / ``lower_lid``: moved down / up by "Eyes closed" (AUV6), or lying
    between an eye's corners within :data:`_LID_REACH` above / below their line;
    ``lower_lip``: moved down by "Jaw drop" (AUV11) above the chin; ``upper_lip``: moved
    up by "Upper lip raiser" (AUV0); ``face`` for every other vertex.
    """
    def dy(unit: str) -> np.ndarray:
        return model.action_units[model.action_unit_index(unit)][:, 1]

    corners = set()
    for unit in _CORNER_UNITS:
        if unit in model.action_unit_ids:
            moved = np.abs(model.action_units[model.action_unit_index(unit)]).sum(axis=1)
            corners.update(np.flatnonzero(moved > 0).tolist())
    x, y = model.vertices[:, 0], model.vertices[:, 1]
    mouth = (y < -0.3) & (y > -0.56)
    # Between an eye's corners and near their line: the lid margins, whether or not
    # "Eyes closed" moves them (CANDIDE-3 keeps an older, unmoved outline of each eye).
    outer, inner = model.vertices[_LEFT_OUTER], model.vertices[_LEFT_INNER]
    in_eye = ((np.abs(x) > inner[0] + 1e-6) & (np.abs(x) < outer[0] - 1e-6)
              & (np.abs(y - outer[1]) < _LID_REACH))
    regions = []
    for v in range(model.n_vertices):
        if v in corners:
            regions.append("lip_corners")
        elif dy("AUV6")[v] < 0 or (in_eye[v] and y[v] > outer[1]):
            regions.append("upper_lid")
        elif dy("AUV6")[v] > 0 or (in_eye[v] and y[v] < outer[1]):
            regions.append("lower_lid")
        elif mouth[v] and dy("AUV11")[v] < -0.1:
            regions.append("lower_lip")
        elif mouth[v] and dy("AUV0")[v] > 0:
            regions.append("upper_lip")
        else:
            regions.append("face")
    return regions


def _duplicate(vertices: np.ndarray, regions: list[str], v: int) -> bool:
    """Whether an earlier vertex of the same region lies where ``v`` does.

    CANDIDE-3 repeats some midline vertices (one copy a half of the mask); a copy adds
    nothing to a fit. Coincident vertices of different regions (the upper and lower
    lip of a closed mouth) are not copies.
    """
    same = np.linalg.norm(vertices[:v] - vertices[v], axis=1) < 1e-9
    return any(regions[u] == regions[v] for u in np.flatnonzero(same))


def _sides(x: np.ndarray | float) -> np.ndarray:
    """-1, 0, +1: right of, on, or left of the midline (x = 0)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x > 1e-3, 1, np.where(x < -1e-3, -1, 0))


def _side(x: float) -> str:
    return "left" if x > 1e-6 else "right" if x < -1e-6 else "midline"


def _zone(x: float, y: float) -> str:
    """A rough name for where a point of the mean shape lies (model units)."""
    x = abs(x)
    if y > 0.45:
        return "forehead"
    if y > 0.24:
        return "brow"
    if y > 0.05:
        return "nose bridge" if x <= 0.1 else "eye socket" if x < 0.45 else "temple"
    if y > -0.3:
        return "nose" if x < 0.2 else "cheek"
    if y > -0.56:
        return "mouth surround" if x < 0.3 else "cheek"
    return "chin" if x < 0.25 else "jaw"


def derive_dense_table(model: CandideModel, mesh: CanonicalMesh) -> Correspondences:
    """Derive ``mediapipe_candide_dense`` (see the module's description).

    Parameters
    ----------
    model : CandideModel
    mesh : CanonicalMesh

    Returns
    -------
    Correspondences
        Rows sorted by vertex; each label says where the point is and, for the
        derived rows, its distance after alignment in eye-corner distances.
    """
    paper = load_correspondences("mediapipe_candide_paper")
    scale, rotation, shift = similarity_fit(mesh.vertices[paper.landmarks],
                                            model.vertices[paper.vertices])
    aligned = scale * mesh.vertices @ rotation.T + shift
    eye = float(np.linalg.norm(model.vertices[_LEFT_OUTER] - model.vertices[_RIGHT_OUTER]))
    regions = load_regions()
    kept = {int(v): (int(lm), label) for v, lm, label in
            zip(paper.vertices, paper.landmarks, paper.labels, strict=True)}
    used = set(paper.landmarks.tolist())

    special = {name: np.array(ids) for name, ids in regions.items()}
    everything_special = np.concatenate(list(special.values()))
    face = np.setdiff1d(np.arange(len(mesh.vertices)), everything_special)
    allowed = {"face": face, **special}
    allowed["upper_lid"] = np.concatenate([special["upper_lid"], special["eye_corners"]])
    allowed["lower_lid"] = np.concatenate([special["lower_lid"], special["eye_corners"]])

    region_of = vertex_regions(model)
    candidates = []  # (distance, vertex, landmark, region)
    for v, region in enumerate(region_of):
        if v in kept or _duplicate(model.vertices, region_of, v):
            continue
        ids = allowed[region]
        ids = ids[_sides(mesh.vertices[ids, 0]) == _sides(model.vertices[v, 0])]
        d = np.linalg.norm(aligned[ids] - model.vertices[v], axis=1) / eye
        for j in np.argsort(d):
            if d[j] > MAX_DISTANCE:
                break
            candidates.append((float(d[j]), v, int(ids[j]), region))
    candidates.sort()
    for distance, v, landmark, region in candidates:
        if v in kept or landmark in used:
            continue
        x, y = model.vertices[v, :2]
        where = (_zone(x, y) if region == "face" else
                 region.replace("_", " ").replace("lip corners", "lip corner"))
        label = f"{_side(x)} {where}, nearest at {distance:.3f}"
        kept[v] = (landmark, label)
        used.add(landmark)
    vertices = np.array(sorted(kept))
    return Correspondences(
        "mediapipe_candide_dense",
        vertices,
        np.array([kept[v][0] for v in vertices]),
        tuple(kept[v][1] for v in vertices),
    )


def row_weights(table: Correspondences) -> np.ndarray:
    """(N,) weight of each row: 1 for the report's 24 pairs, :data:`DERIVED_WEIGHT` else.

    Tables other than the dense one weigh every row 1.
    """
    if table.name != "mediapipe_candide_dense":
        return np.ones(len(table))
    paper = load_correspondences("mediapipe_candide_paper")
    hand = set(zip(paper.vertices.tolist(), paper.landmarks.tolist(), strict=True))
    return np.array([1.0 if (int(v), int(lm)) in hand else DERIVED_WEIGHT
                     for v, lm in zip(table.vertices, table.landmarks, strict=True)])
