"""Shared fixtures: the real models and media in ../shared, skipped where missing."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEMIME_SHARED", ROOT.parent / "shared"))
VIDEOS = SHARED / "data" / "videos"
IMAGES = SHARED / "data" / "images"

# make test sets FACEMIME_CANDIDE and FACEMIME_LANDMARKER relative to the project root:
# pin them absolute, so tests that change folder still find them.
for _name in ("FACEMIME_CANDIDE", "FACEMIME_LANDMARKER"):
    if os.environ.get(_name) and not Path(os.environ[_name]).is_absolute():
        os.environ[_name] = str((ROOT / os.environ[_name]).resolve())

#: Fixtures that run the landmarker over a whole shared video (or use what it gave): a
#: test that asks for one is marked ``slow`` (``make test-fast`` leaves those out).
VIDEO_FIXTURES = frozenset({"shared_track", "video_default", "grid_clip", "grid_perf",
                            "grid_track", "clip_tracks", "default_track", "default_perf",
                            "real"})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if VIDEO_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


def shared_file(*parts: str) -> Path:
    """A file under ../shared, or skip the test saying which is missing."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared test data missing: {path} (see ../shared/README.md)")
    return path


def descendants(pid: int) -> list[int]:
    """The processes below ``pid``, children first (Linux /proc)."""
    found, todo = [], [pid]
    while todo:
        kids = []
        for path in Path(f"/proc/{todo.pop(0)}/task").glob("*/children"):  # every thread's
            try:
                kids += [int(p) for p in path.read_text().split()]
            except OSError:  # it ended meanwhile
                continue
        found += kids
        todo += kids
    return found


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def kill_when_busy(proc, command_line: bytes, *, cpu_seconds: float = 4.0,
                   timeout: float = 150.0) -> int | None:
    """SIGKILL the first process below ``proc`` whose command line starts with or holds
    ``command_line`` once it has used ``cpu_seconds`` (its imports done, at work); its
    pid, or None if none did within ``timeout`` seconds or ``proc`` ended first."""
    import signal
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        for child in descendants(proc.pid):
            try:
                busy = command_line in Path(f"/proc/{child}/cmdline").read_bytes() and \
                    _cpu_seconds(child) > cpu_seconds
            except OSError:
                continue
            if busy:
                os.kill(child, signal.SIGKILL)
                return child
    return None


def one_error_line(err: str) -> str:
    """The one line a failed command leaves on stderr, as a terminal shows it.

    Fails the test unless stderr holds exactly one line starting 'facemime: error: '
    (progress bars, overwritten with carriage returns, do not count) and no traceback.
    """
    lines = [line.split("\r")[-1] for line in err.split("\n")]
    lines = [line for line in lines if line.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got: {err!r}"
    assert lines[0].startswith("facemime: error: ")
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="session")
def candide_path() -> Path:
    """The official CANDIDE-3.1.6 file named by FACEMIME_CANDIDE."""
    env = os.environ.get("FACEMIME_CANDIDE")
    path = Path(env) if env else SHARED / "models" / "candide3.wfm"
    if not path.is_file():
        pytest.skip(f"CANDIDE-3 model not found at {path}: set FACEMIME_CANDIDE")
    return path


@pytest.fixture(scope="session")
def candide(candide_path):
    """The official model, read once."""
    from facemime.model.wfm import read_wfm

    return read_wfm(candide_path)


@pytest.fixture(scope="session")
def landmarker_path() -> Path:
    """The MediaPipe face landmarker bundle, or skip."""
    from facemime.errors import FacemimeError
    from facemime.model.files import resolve_landmarker

    try:
        return resolve_landmarker(download=False).path
    except FacemimeError as exc:
        pytest.skip(f"face landmarker model not available: {exc}")


@pytest.fixture(scope="session")
def video_default() -> Path:
    """OpenFace's default.wmv: 288 frames, 15 fps, 640x480, one man talking."""
    return shared_file("data", "videos", "default.wmv")


@pytest.fixture(scope="session")
def shared_track(landmarker_path):
    """``shared_track("grid/bbaf2n.mpg")``: a shared video tracked once a session.

    Skips where the video is missing. Tests that only read a track share it instead of
    running the landmarker over the same clip again.
    """
    from facemime.tracking.tracker import track

    tracks: dict[str, object] = {}

    def get(clip: str):
        if clip not in tracks:
            tracks[clip] = track(shared_file("data", "videos", *clip.split("/")),
                                 landmarker=landmarker_path)
        return tracks[clip]

    return get


@pytest.fixture(scope="session")
def audrey(candide, landmarker_path):
    """audrey.jpg as a target (the landmarker fits it)."""
    from facemime.retarget.target import Target

    return Target.from_photo(shared_file("data", "images", "audrey.jpg"), candide,
                             landmarker=landmarker_path)


def available_renderers() -> list[str]:
    """``cpu``, and ``gl`` where an OpenGL context can be made."""
    from facemime.errors import UsageError
    from facemime.render import get_renderer

    names = ["cpu"]
    try:
        get_renderer("gl")
        names.append("gl")
    except UsageError:
        pass
    return names


@pytest.fixture(params=["cpu", "gl"])
def renderer(request):
    """Each renderer in turn; ``gl`` skipped where there is no OpenGL context."""
    if request.param not in available_renderers():
        pytest.skip("no OpenGL context here; .ci/run installs Mesa's EGL")
    return request.param


CHROMIUM = Path("/usr/bin/chromium")
#: How the viewer and preview tests start Debian's Chromium: headless, and nothing that
#: would reach for the network this machine does not have.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """A persistent Chromium context with a fresh profile (Playwright), or skip."""
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} missing: apt-get install chromium (.ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install playwright")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_api.sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=FLAGS,
            viewport={"width": 1100, "height": 800})
        yield context
        context.close()
