"""Exporting a performance to the formats other tools open.

One module per format, chosen from a plain table by the output's suffix:

- ``.glb``, ``.gltf``: glTF 2.0 morph-target animation (:mod:`facemime.export.gltf`);
- ``.csv``: OpenFace 2.2's table, one row a frame (:mod:`facemime.export.csvfile`), or
  the fit's own channels, or a Live Link Face take (:mod:`facemime.export.livelink`).

Onto the user's own character (``--rig``): :mod:`facemime.export.rig`.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import OptionError, UsageError
from ..io import check_writable
from ..model.candide import CandideModel
from ..performance import Performance
from ..retarget.target import Target

__all__ = ["export", "check_export_path", "EXPORT_SUFFIXES"]

#: Output suffixes and the format each writes.
EXPORT_SUFFIXES = {".glb": "glTF 2.0 binary", ".gltf": "glTF 2.0 with .bin (and .jpg) beside it",
                   ".csv": "CSV (OpenFace 2.2, facemime or Live Link Face)"}


def export(performance: Performance, path: str | os.PathLike[str], *,
           model: CandideModel | None = None, target: Target | None = None,
           head_motion: bool = False, relative: bool = False,
           contacts: bool = True) -> list[Path]:
    """Write a performance as glTF or CSV, by the suffix of ``path``.

    Parameters
    ----------
    performance : Performance
    path : path-like
        ``.glb``, ``.gltf`` or ``.csv``.
    model : CandideModel, optional
        Needed for glTF (the mesh and its morph targets).
    target : Target, optional
        glTF: the face (shape units, texture) to animate; default the bare mask.
    head_motion : bool, default False
        glTF: also animate the head's pose.
    relative : bool, default False
        glTF: weights relative to the driver's neutral frame, as ``animate`` uses them;
        with a target, its face as ``animate`` draws it (:func:`.gltf.build_gltf`).
    contacts : bool, default True
        glTF with a target and ``relative``: the contact corrections.

    Returns
    -------
    list of Path
        The files written (a ``.gltf`` comes with a ``.bin`` and maybe a ``.jpg``).

    Raises
    ------
    OutputError, UsageError
        As :func:`check_export_path`.
    UsageError
        For glTF without the model, or a performance whose units the model lacks.
    """
    path = check_export_path(path, target=target is not None, head_motion=head_motion,
                             relative=relative)
    if path.suffix.lower() == ".csv":
        from .csvfile import write_csv

        return [write_csv(path, performance)]
    if model is None:
        raise UsageError("glTF export needs the CANDIDE-3 model")
    from .gltf import write_gltf

    return write_gltf(path, performance, model, target=target, head_motion=head_motion,
                      relative=relative, contacts=contacts)


def check_export_path(path: str | os.PathLike[str], *, target: bool = False,
                      head_motion: bool = False, relative: bool = False) -> Path:
    """Check, before any work, an export's output and the options its format takes.

    Parameters
    ----------
    path : path-like
        The output: its suffix, one of :data:`EXPORT_SUFFIXES`, chooses the format.
    target, head_motion, relative : bool, default False
        Whether a target face, head motion or relative weights are asked for: glTF
        options, refused for CSV.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        If the output cannot be written (:func:`~facemime.io.check_writable`).
    UsageError
        For an unknown suffix.
    OptionError
        For glTF options with CSV output.
    """
    path = check_writable(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise UsageError(f"export output must end in {', '.join(EXPORT_SUFFIXES)}, "
                         f"got {str(path)!r}")
    if suffix == ".csv" and (target or head_motion or relative):
        raise OptionError("{0}, {1} and {2} apply to glTF output, not to CSV", "target",
                          "head_motion", "relative")
    return path
