"""Run inside Blender: import a facemime glTF and write what Blender plays back as JSON.

Usage (headless, no user settings or add-ons but the bundled ones)::

    blender -b --factory-startup --python-exit-code 1 --python tests/blender_probe.py -- \
        IN.glb OUT.json [--frames F1,F2,..] [--plain] [--shading SMOOTH|FLAT|NORMALS]

The scene starts empty. By default the file is imported with docs/blender.md's recipe,
its ``import_facemime`` function taken from that page and run as it stands (the source's
frame rate set before the import, the frame range after it); with ``--plain`` it is
imported as File > Import does with Blender's defaults (24 fps, frames 1-250). The JSON
holds the scene's range and rate, its ``facemime`` custom property, each shape key's
slider range, and at every frame asked (default: the scene's range) each shape key's
value, each mesh object's world matrix and each pose bone's (Blender's axes, Z up), for
tests/test_blender.py to compare.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import bpy  # type: ignore[import-not-found]

DOCS = Path(__file__).resolve().parents[1] / "docs" / "blender.md"


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="blender_probe")
    parser.add_argument("gltf")
    parser.add_argument("out")
    parser.add_argument("--frames", default="")
    parser.add_argument("--plain", action="store_true")
    parser.add_argument("--shading", default="SMOOTH")
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    return parser.parse_args(argv)


def recipe() -> Callable[..., None]:
    """``import_facemime`` from the Python block of docs/blender.md (its call left out)."""
    text = DOCS.read_text(encoding="utf-8")
    block = re.search(r"```python\n(.*?)```", text, re.S)
    if block is None or "def import_facemime" not in block.group(1):
        raise SystemExit(f"no import_facemime recipe in {DOCS}")
    code = "\n".join(line for line in block.group(1).splitlines()
                     if not line.startswith("import_facemime("))
    namespace: dict = {}
    exec(compile(code, str(DOCS), "exec"), namespace)
    return namespace["import_facemime"]


def main() -> None:
    args = arguments()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if args.plain:
        bpy.ops.import_scene.gltf(filepath=args.gltf, import_shading=args.shading)
    else:
        recipe()(args.gltf, shading=args.shading)
    facemime = scene.get("facemime")
    meshes = [o for o in scene.objects if o.type == "MESH"]
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    keyed = [o for o in meshes if o.data.shape_keys is not None]
    blocks = [kb for o in keyed for kb in o.data.shape_keys.key_blocks[1:]]  # not Basis
    frames = ([float(f) for f in args.frames.split(",")] if args.frames
              else [float(f) for f in range(scene.frame_start, scene.frame_end + 1)])
    samples = []
    for frame in frames:
        whole = int(frame // 1)
        scene.frame_set(whole, subframe=frame - whole)
        samples.append({
            "frame": frame,
            "keys": {kb.name: kb.value for kb in blocks},
            "matrix_world": {o.name: [list(row) for row in o.matrix_world] for o in meshes},
            "bones": {f"{a.name}/{b.name}": [list(row) for row in a.matrix_world @ b.matrix]
                      for a in armatures for b in a.pose.bones},
        })
    report = {
        "blender": bpy.app.version_string,
        "fps": scene.render.fps, "fps_base": scene.render.fps_base,
        "frame_start": scene.frame_start, "frame_end": scene.frame_end,
        "extras": facemime.to_dict() if facemime is not None else None,
        "objects": [o.name for o in meshes],
        "sliders": {kb.name: [kb.slider_min, kb.slider_max] for kb in blocks},
        "samples": samples,
    }
    with open(args.out, "w") as f:
        json.dump(report, f)


main()
