"""A sheet of a laugh and looks to either side, front and profile, on several targets.

Run from the project root::

    .venv/bin/python tools/look_sheet.py --laugh default.wmv --looks CLIP \\
        --targets audrey.jpg obama4_crop.jpg SeanConnery.jpg -o sheet.png \\
        [--before SRC]

Each driver (a shared video) is fitted once; its laugh is the frame with the widest
smile and open mouth (the fit's corner raise and jaw drop), its looks the frames where
its gaze, relative to its rest, turns furthest to the subject's left and right. Each row
is one target at one of those frames: ``animate --still`` (the driver cell, front and
profile). With ``--before SRC`` (a ``src`` folder of another checkout, e.g. from ``git
worktree add``), the same frames are rendered by that code too, beside.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _sheets import stack
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


def run(src: Path, *args: str) -> None:
    env = dict(os.environ, PYTHONPATH=str(src))
    env.setdefault("FACEMIME_CANDIDE", str(SHARED / "models" / "candide3.wfm"))
    env.setdefault("FACEMIME_LANDMARKER", str(SHARED / "models" / "face_landmarker.task"))
    subprocess.run([sys.executable, "-m", "facemime", *args, "--quiet"], env=env, check=True)


def peaks(perf_path: Path, laugh: bool) -> dict[str, int]:
    from facemime.performance import Performance
    from facemime.performance.series import relative_actions, relative_gaze

    p = Performance.load(perf_path)
    ok = p.success
    if laugh:
        rel = relative_actions(p)
        ids = p.action_unit_ids
        score = sum(rel[:, ids.index(u)] for u in ("FAP59", "FAP60") if u in ids) * 20
        score = score + rel[:, ids.index("AUV11")]
        return {"laugh": int(np.nanargmax(np.where(ok, score, -np.inf)))}
    yaw = relative_gaze(p)[:, :, 0].mean(axis=1)
    return {"looks left": int(np.nanargmax(np.where(ok, yaw, -np.inf))),
            "looks right": int(np.nanargmin(np.where(ok, yaw, np.inf)))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laugh", default="default.wmv")
    parser.add_argument("--looks", default="ytc_0417_02_003_bill_clinton.avi")
    parser.add_argument("--targets", nargs="+",
                        default=["audrey.jpg", "obama4_crop.jpg", "SeanConnery.jpg"])
    parser.add_argument("--before", type=Path, help="another checkout's src folder")
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("-o", "--output", type=Path, required=True)
    args = parser.parse_args()
    versions = [("after", ROOT / "src")] + ([("before", args.before)] if args.before else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for clip, laugh in ((args.laugh, True), (args.looks, False)):
            video = SHARED / "data" / "videos" / clip
            fits = {}
            for name, src in versions:
                fits[name] = work / f"{name}_{Path(clip).stem}.json"
                run(src, "fit", str(video), "-o", str(fits[name]), "--vertices")
            for label, frame in peaks(fits["after"], laugh).items():
                for target in args.targets:
                    cells = []
                    for name, src in versions:
                        out = work / f"{name}_{Path(clip).stem}_{frame}_{target}.png"
                        photo = SHARED / "data" / "images" / target
                        run(src, "animate", str(fits[name]), "--target", str(photo),
                            "--still", str(frame), "--size", str(args.size), "-o", str(out))
                        cells.append(Image.open(out).convert("RGB"))
                    row = stack(cells, across=True)
                    ImageDraw.Draw(row).text((4, row.height - 14),
                                             f"{clip} {label} (frame {frame}) -> {target}; "
                                             + " | ".join(n for n, _ in versions),
                                             fill=(255, 255, 0))
                    rows.append(row)
    stack(rows).save(args.output)
    print(f"{len(rows)} rows -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
