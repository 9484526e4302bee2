"""Measure the coefficients of data/arkit.toml's [fit] rows against MediaPipe's scores.

For each channel the fit computes, its terms' signs are held (they say which way of a
CANDIDE unit the channel is, from FACS) and their magnitudes are measured: the
non-negative least-squares fit of MediaPipe's neutral-calibrated score of the channel
(``facemime.channels.mediapipe_channels``) on ``sign * (unit - reference)`` of each
term (the channel being their sum, clipped), every clip weighted alike. A term the
fit gives 0 is dropped from the row.

Prints the new [fit] rows (to paste into the file), then each channel's correlation
with MediaPipe's score pooled over the clips: with the file's coefficients, with the new
ones, and leave-one-clip-out (the coefficients measured without the clip they are
judged on), and per clip for the headline channels.

Usage::

    python tools/arkit_gains.py PERF.json [PERF.json ...]

(the performances of the shared clips, from ``facemime fit``, with MediaPipe's scores).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from facemime.channels import (
    ARKIT_NAMES,
    fit_channels,
    load_channel_map,
    mediapipe_channels,
)
from facemime.performance import Performance

HEADLINE = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight",
            "browInnerUp", "mouthPucker")


def features(p: Performance, terms: dict[str, float]) -> np.ndarray:
    """(n, T) ``sign * (unit - reference)`` of each term; 0 for absent units."""
    relative = np.nan_to_num(p.actions - p.reference_actions)
    cols = [np.sign(c) * relative[:, p.action_unit_ids.index(u)]
            if u in p.action_unit_ids else np.zeros(p.n_frames) for u, c in terms.items()]
    return np.column_stack(cols)


def solve(parts: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Magnitudes, every clip weighted alike (rows scaled by 1 / sqrt(frames))."""
    x = np.concatenate([f / np.sqrt(len(f)) for f, _ in parts])
    y = np.concatenate([t / np.sqrt(len(t)) for _, t in parts])
    w, _ = nnls(x, y)
    return w


def r_of(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("performances", nargs="+", type=Path)
    args = parser.parse_args()
    table = load_channel_map()
    clips = []
    for path in args.performances:
        p = Performance.load(path)
        ok = p.success
        clips.append((path.stem, p, ok, mediapipe_channels(p)[ok], fit_channels(p)[ok]))
    rows, report = [], []
    for name in ARKIT_NAMES:
        terms = table.terms.get(name)
        if terms is None:
            continue
        c = ARKIT_NAMES.index(name)
        parts = [(features(p, terms)[ok], mp[:, c]) for _, p, ok, mp, _ in clips]
        w = solve(parts)
        new = {u: float(np.sign(v) * m) for (u, v), m in zip(terms.items(), w, strict=True)
               if m > 0}
        held_out = []
        for k in range(len(parts)):
            wk = solve(parts[:k] + parts[k + 1:])
            held_out.append(parts[k][0] @ wk)
        target = np.concatenate([t for _, t in parts])
        old = np.concatenate([fc[:, c] for *_, fc in clips])
        fitted = np.clip(np.concatenate([f @ w for f, _ in parts]), 0, 1)
        loo = np.clip(np.concatenate(held_out), 0, 1)
        report.append(f"{name:20s} r file {r_of(old, target):5.2f}  new {r_of(fitted, target):5.2f}"
                      f"  leave-one-clip-out {r_of(loo, target):5.2f}")
        text = ", ".join(f"{u} = {v:.3g}" for u, v in new.items()) or "(none)"
        rows.append(f"{name}: {{ {text} }}")
    print("[fit] terms measured:")
    print("\n".join(rows))
    print("\ncorrelation with MediaPipe's calibrated scores, pooled over "
          f"{len(clips)} clips:")
    print("\n".join(report))
    print("\nper clip, the file's coefficients:")
    for stem, _, _, mp, fc in clips:
        cells = [f"{h[:12]} {r_of(fc[:, ARKIT_NAMES.index(h)], mp[:, ARKIT_NAMES.index(h)]):5.2f}"
                 for h in HEADLINE]
        print(f"  {stem[:24]:24s} " + "  ".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
