"""A sheet of a driver's peak frames beside the animated targets, to look at.

Run from the project root after ``benchmarks/bench_judge.py`` (which leaves, in its
``--out`` folder, ``DRIVER__TARGET.mp4`` renders and the driver tracks under ``tracks/``)::

    .venv/bin/python tools/peak_sheet.py /tmp/judge/default.wmv ... -o sheet.png

For each driver the frames where it peaks, by the judge's own measures of its track:
the widest laugh (corner lift plus inner-lip gap), the most closed eyes, the most raised
inner brows (MediaPipe's browInnerUp: sad brows) and lips pressed (the smallest inner-lip
gap with the corners not lifted); one row a peak, the driver's face cropped from its
video, then each target's rendered frame, labelled.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _sheets import stack
from PIL import Image, ImageDraw

from facemime.judge import track_measures
from facemime.tracking.frames import open_frames
from facemime.tracking.track import Track

ROOT = Path(__file__).resolve().parents[1]
VIDEOS = ROOT.parent / "shared" / "data" / "videos"
CELL = 220


def peaks(track: Track, frames: int) -> dict[str, int]:
    """Frame index of each peak expression of a track, among its first ``frames``."""
    m = track_measures(track)
    ok = m.success & (np.arange(track.n_frames) < frames)

    def best(score: np.ndarray) -> int:
        return int(np.nanargmax(np.where(ok, score, -np.inf)))

    return {
        "laugh": best(m.corner_lift + m.lip_gap),
        "closed eyes": best(m.eye_closure),
        "sad brows": best(m.brow_inner_up),
        "lips pressed": best(-m.lip_gap_raw - np.maximum(m.corner_lift, 0.0)),
    }


def frame_at(path: Path, index: int) -> np.ndarray:
    for i, frame in enumerate(open_frames(path)):
        if i == index:
            return frame.image
    raise IndexError(f"{path} has no frame {index}")


def face_crop(image: np.ndarray, points: np.ndarray | None) -> Image.Image:
    """A square crop around the face (its landmarks), or the whole frame."""
    picture = Image.fromarray(image)
    if points is not None and np.isfinite(points).all():
        lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
        centre, half = (lo + hi) / 2, 0.65 * float((hi - lo).max())
        box = tuple(int(round(v)) for v in (centre[0] - half, centre[1] - half,
                                           centre[0] + half, centre[1] + half))
        picture = picture.crop(box)
    return picture.resize((CELL, CELL), Image.LANCZOS)


def label(picture: Image.Image, text: str) -> Image.Image:
    draw = ImageDraw.Draw(picture)
    draw.rectangle((0, 0, CELL, 14), fill=(0, 0, 0))
    draw.text((3, 1), text, fill=(255, 255, 255))
    return picture


def sheet(judge_dir: Path, driver: str, targets: list[str]) -> Image.Image:
    stem = Path(driver).stem
    track = Track.load(judge_dir / "tracks" / f"{stem}.npz")
    targets = [Path(t).stem for t in targets]  # named as bench_judge names its outputs
    rendered = {t: Track.load(judge_dir / f"{stem}__{t}.npz") for t in targets}
    frames = min(r.n_frames for r in rendered.values())  # --max-frames cuts the renders
    rows = []
    for name, index in peaks(track, frames).items():
        cells = [label(face_crop(frame_at(VIDEOS / driver, index), track.landmarks[index]),
                       f"{stem} {index}: {name}")]
        for target in targets:
            video = judge_dir / f"{stem}__{target}.mp4"
            again = rendered[target]
            points = again.landmarks[index] if again.success[index] else None
            cells.append(label(face_crop(frame_at(video, index), points), target))
        rows.append(cells)
    out = Image.new("RGB", (CELL * len(rows[0]), CELL * len(rows)))
    for r, cells in enumerate(rows):
        for c, cell in enumerate(cells):
            out.paste(cell, (c * CELL, r * CELL))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("judge_dir", type=Path, help="bench_judge.py's --out folder")
    parser.add_argument("--drivers", nargs="+", required=True, help="as given to bench_judge")
    parser.add_argument("--targets", nargs="+", default=["audrey", "astronaut",
                                                         "SeanConnery", "obama4_crop", "self"])
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="SHEET.png")
    args = parser.parse_args()
    sheets = [sheet(args.judge_dir, d, args.targets) for d in args.drivers]
    stack(sheets).save(args.output)
    print(f"{args.output}: {len(sheets)} drivers x 4 peaks", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
