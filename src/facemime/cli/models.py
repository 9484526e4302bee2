"""``facemime models``: where CANDIDE-3 and the face landmarker come from, and checks."""

from __future__ import annotations

import argparse

from ..errors import FacemimeError
from .common import EXIT_OK


def add_parsers(sub, common: argparse.ArgumentParser) -> None:
    """Register ``models``."""
    p = sub.add_parser("models", parents=[common], help="where the models come from, and checks",
                       description="Find CANDIDE-3 and the face landmarker, check them, and say "
                                   "where each came from.")
    p.add_argument("--no-download", action="store_true",
                   help="do not download a missing model")
    p.set_defaults(run=run_models)


def _candide(args: argparse.Namespace) -> None:
    from ..model.files import resolve_candide
    from ..model.wfm import read_wfm

    found = resolve_candide(args.candide, download=not args.no_download)
    model = read_wfm(found.path)
    official = "official 3.1.6" if found.official else "not the official 3.1.6 file"
    print(f"CANDIDE-3 {model.version or '?'}: {found.path} (from {found.origin})")
    print(f"  sha256 {found.sha256} ({official})")
    print(f"  {model.summary()}")


def _landmarker(args: argparse.Namespace) -> None:
    from ..model.files import describe_landmarker, resolve_landmarker

    found = resolve_landmarker(args.landmarker, download=not args.no_download)
    official = "Google's float16 v1" if found.official else "not Google's published file"
    print(f"face landmarker: {found.path} (from {found.origin})")
    print(f"  sha256 {found.sha256} ({official})")
    print(f"  {describe_landmarker(found)}")


def run_models(args: argparse.Namespace) -> int:
    """Report both models; the first that is not available is the error."""
    failures: list[FacemimeError] = []
    for name, report in (("CANDIDE-3", _candide), ("face landmarker", _landmarker)):
        try:
            report(args)
        except FacemimeError as exc:
            print(f"{name}: not available: {exc}")
            failures.append(exc)
    if failures:
        raise failures[0]
    return EXIT_OK
