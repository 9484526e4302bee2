"""Tests of model resolution (CANDIDE-3, face landmarker), downloads, `facemime models`, io."""

from __future__ import annotations

import hashlib
import http.server
import logging
import os
import shutil
import socket
import threading
import zipfile
from pathlib import Path

import pytest

from facemime import cli
from facemime.errors import InputError, ModelError, ModelNotFoundError, OutputError
from facemime.io import atomic_output, check_writable
from facemime.model import files as models

ROOT = Path(__file__).resolve().parents[1]
CANDIDE_SHA = "1c45d6cb16856058bacfb5a67474f2263ee906290b42ed306c8957576da13aba"
LANDMARKER_SHA = "64184e229b263107bc2b804c6625db1341ff2bb731874b0bcc2fe6544e0bc9ff"
ENV_VARS = ("FACEMIME_CANDIDE", "FACEMIME_LANDMARKER", "FACEMIME_CACHE_DIR",
            "FACEMIME_CANDIDE_URL", "FACEMIME_LANDMARKER_URL")


def _candide_path() -> Path:
    path = Path(os.environ.get("FACEMIME_CANDIDE") or "../shared/models/candide3.wfm")
    return path if path.is_absolute() else ROOT / path


def _landmarker_path() -> Path | None:
    """The bundle FACEMIME_LANDMARKER names (as make test sets it), else ../shared's."""
    path = Path(os.environ.get("FACEMIME_LANDMARKER")
                or "../shared/models/face_landmarker.task")
    path = path if path.is_absolute() else ROOT / path
    return path if path.is_file() else None


CANDIDE = _candide_path()
LANDMARKER = _landmarker_path()


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _dead_url(name: str) -> str:
    """A URL on 127.0.0.1 at a port where nothing listens."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/{name}"


@pytest.fixture(scope="module")
def candide_bytes() -> bytes:
    """The official CANDIDE-3 file's bytes (skips if it is missing)."""
    if not CANDIDE.is_file():
        pytest.skip(f"CANDIDE-3 model not found at {CANDIDE} (set FACEMIME_CANDIDE)")
    data = CANDIDE.read_bytes()
    assert _sha(data) == CANDIDE_SHA, f"{CANDIDE} is not the official CANDIDE-3.1.6"
    return data


@pytest.fixture
def candide(tmp_path: Path, candide_bytes: bytes) -> Path:
    """A private copy of the official CANDIDE-3 file in tmp_path."""
    path = tmp_path / "models" / "candide3.wfm"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(candide_bytes)
    return path


@pytest.fixture
def landmarker() -> Path:
    """Google's face landmarker bundle, read in place (skips if missing)."""
    if LANDMARKER is None:
        pytest.skip("face_landmarker.task not found: set FACEMIME_LANDMARKER "
                    "(../shared/models/face_landmarker.task)")
    return LANDMARKER


@pytest.fixture
def cache(tmp_path: Path) -> Path:
    """The (not yet created) cache folder FACEMIME_CACHE_DIR points at."""
    return tmp_path / "cache"


@pytest.fixture(autouse=True)
def clean_env(monkeypatch: pytest.MonkeyPatch, cache: Path):
    """Clear the facemime variables, point the cache at tmp_path, keep downloads local."""
    for name in ENV_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("FACEMIME_CACHE_DIR", str(cache))
    # A safety net: a test that forgets to set a URL must never reach the internet.
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", _dead_url("candide3.wfm"))
    monkeypatch.setenv("FACEMIME_LANDMARKER_URL", _dead_url("face_landmarker.task"))
    logger = logging.getLogger("facemime")
    saved = (logger.handlers[:], logger.propagate, logger.level)
    yield
    # cli.main() installs its own handler on the "facemime" logger; undo that.
    logger.handlers[:], logger.propagate, logger.level = saved


class Server:
    """A local HTTP server over a folder, counting the requests it gets."""

    def __init__(self, root: Path):
        self.root = root
        self.requests: list[str] = []
        server = self

        class Handler(http.server.SimpleHTTPRequestHandler):
            def __init__(self, *args, **kwargs):
                super().__init__(*args, directory=str(root), **kwargs)

            def do_GET(self):
                server.requests.append(self.path)
                super().do_GET()

            def log_message(self, format, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever,
                                       kwargs={"poll_interval": 0.02}, daemon=True)
        self.thread.start()

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/{name}"

    def put(self, name: str, data: bytes) -> str:
        (self.root / name).write_bytes(data)
        return self.url(name)

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def server(tmp_path: Path):
    """A running local HTTP server serving tmp_path/'served'; shut down afterwards."""
    root = tmp_path / "served"
    root.mkdir()
    srv = Server(root)
    try:
        yield srv
    finally:
        srv.close()


def _edited(data: bytes, old: bytes, new: bytes) -> bytes:
    assert data.count(old) >= 1, old
    return data.replace(old, new, 1)


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _with_extra_vertex(data: bytes) -> bytes:
    """The official text with a 114th vertex: parses, but the counts are wrong."""
    lines = _lines(data)
    i = lines.index(b"# VERTEX LIST:")
    assert lines[i + 1].strip() == b"113"
    lines[i + 1] = b"114"
    lines.insert(i + 2 + 113, b"0.000000    0.000000    0.000000")
    return b"\n".join(lines)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


# -- resolve_candide ---------------------------------------------------------------------


def test_candide_flag_wins_over_environment(monkeypatch, candide, tmp_path):
    """An explicit path is used even when FACEMIME_CANDIDE names another file."""
    other = tmp_path / "other.wfm"
    shutil.copy(candide, other)
    monkeypatch.setenv("FACEMIME_CANDIDE", str(other))
    found = models.resolve_candide(candide)
    assert found.path == candide
    assert found.origin == "flag"
    assert found.sha256 == CANDIDE_SHA
    assert found.official is True


def test_candide_environment_wins_over_cache(monkeypatch, candide, cache):
    """FACEMIME_CANDIDE is used before a copy in the cache."""
    cache.mkdir()
    (cache / "candide3.wfm").write_bytes(b"# not used\n")
    monkeypatch.setenv("FACEMIME_CANDIDE", str(candide))
    found = models.resolve_candide()
    assert (found.path, found.origin, found.official) == (candide, "environment", True)


def test_candide_cache_used_without_environment(monkeypatch, candide, cache, server):
    """With no flag and no FACEMIME_CANDIDE, the cached copy is used and nothing is fetched."""
    cache.mkdir()
    shutil.copy(candide, cache / "candide3.wfm")
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.url("candide3.wfm"))
    found = models.resolve_candide()
    assert (found.path, found.origin, found.official) == (cache / "candide3.wfm", "cache", True)
    assert server.requests == []


def test_candide_download_then_cache(monkeypatch, candide_bytes, cache, server):
    """Nothing local: download once into the cache (checked), then reuse it without a request."""
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.put("candide3.wfm", candide_bytes))
    found = models.resolve_candide()
    assert found.origin == "download"
    assert found.path == cache / "candide3.wfm"
    assert found.official is True
    assert server.requests == ["/candide3.wfm"]
    assert _leftovers(cache) == ["candide3.wfm"]
    assert _sha((cache / "candide3.wfm").read_bytes()) == CANDIDE_SHA

    again = models.resolve_candide()
    assert (again.origin, again.path, again.sha256) == ("cache", found.path, CANDIDE_SHA)
    assert len(server.requests) == 1


def test_candide_download_wrong_checksum(monkeypatch, candide_bytes, cache, server):
    """A download with one changed byte fails its sha256 check and leaves nothing in the cache."""
    changed = bytearray(candide_bytes)
    changed[len(changed) // 2] ^= 0x01
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.put("candide3.wfm", bytes(changed)))
    with pytest.raises(ModelError, match="sha256") as info:
        models.resolve_candide()
    assert not isinstance(info.value, ModelNotFoundError)
    assert _sha(bytes(changed)) in str(info.value)
    assert CANDIDE_SHA in str(info.value)
    assert server.requests == ["/candide3.wfm"]
    assert _leftovers(cache) == []


def test_candide_download_404(monkeypatch, cache, server):
    """A 404 from the server is ModelNotFoundError telling the user about --candide."""
    url = server.url("missing/candide3.wfm")
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", url)
    with pytest.raises(ModelNotFoundError) as info:
        models.resolve_candide()
    message = str(info.value)
    assert url in message
    assert "--candide" in message
    assert "FACEMIME_CANDIDE" in message
    assert server.requests == ["/missing/candide3.wfm"]
    assert _leftovers(cache) == []


def test_candide_download_unreachable(monkeypatch, cache):
    """A URL where nothing listens is ModelNotFoundError, with nothing left in the cache."""
    url = _dead_url("candide3.wfm")
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", url)
    with pytest.raises(ModelNotFoundError) as info:
        models.resolve_candide()
    assert url in str(info.value)
    assert "--candide" in str(info.value)
    assert _leftovers(cache) == []


def test_candide_no_download_nothing_cached(monkeypatch, candide_bytes, cache, server):
    """download=False with an empty cache raises ModelNotFoundError and makes no request."""
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.put("candide3.wfm", candide_bytes))
    with pytest.raises(ModelNotFoundError, match="FACEMIME_CANDIDE"):
        models.resolve_candide(download=False)
    assert server.requests == []
    assert not (cache / "candide3.wfm").exists()


def test_candide_download_wrong_contents(monkeypatch, candide_bytes, cache, server):
    """A parseable model with the expected checksum but wrong counts is not CANDIDE-3.1.6."""
    wrong = _with_extra_vertex(candide_bytes)
    monkeypatch.setattr(models, "CANDIDE_SHA256", _sha(wrong))
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.put("candide3.wfm", wrong))
    with pytest.raises(ModelError, match=r"not CANDIDE-3\.1\.6") as info:
        models.resolve_candide()
    assert "114 vertices" in str(info.value)
    assert "113 vertices" in str(info.value)
    assert server.requests == ["/candide3.wfm"]
    assert _leftovers(cache) == []


def test_candide_missing_flag_path(tmp_path):
    """An explicit path that does not exist is an InputError naming it."""
    missing = tmp_path / "nowhere" / "candide3.wfm"
    with pytest.raises(InputError, match="does not exist") as info:
        models.resolve_candide(missing)
    assert str(missing) in str(info.value)


def test_candide_missing_environment_path(monkeypatch, tmp_path, server):
    """A FACEMIME_CANDIDE that does not exist is an InputError naming it (no fallback)."""
    missing = tmp_path / "gone.wfm"
    monkeypatch.setenv("FACEMIME_CANDIDE", str(missing))
    monkeypatch.setenv("FACEMIME_CANDIDE_URL", server.url("candide3.wfm"))
    with pytest.raises(InputError) as info:
        models.resolve_candide()
    assert str(missing) in str(info.value)
    assert "FACEMIME_CANDIDE" in str(info.value)
    assert server.requests == []


def test_load_candide_edited_file_warns(candide_bytes, tmp_path, caplog):
    """A user-edited mask loads, with a warning that it is not the official file."""
    edited = _edited(candide_bytes, b"0.000000    1.061000    -0.371000",
                     b"0.000000    1.062000    -0.371000")
    path = tmp_path / "edited.wfm"
    path.write_bytes(edited)
    with caplog.at_level(logging.WARNING, logger="facemime.model.files"):
        model = models.load_candide(path)
    assert model.n_vertices == 113
    assert model.vertices[0, 1] == pytest.approx(1.062)
    assert model.sha256 == _sha(edited)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert "not the official CANDIDE-3.1.6" in warnings[0].getMessage()
    assert str(path) in warnings[0].getMessage()


def test_load_candide_official_no_warning(candide, caplog):
    """The official file loads with no warning."""
    with caplog.at_level(logging.WARNING, logger="facemime.model.files"):
        model = models.load_candide(candide)
    assert model.summary() == "113 vertices, 184 triangles, 65 animation units, 14 shape units"
    assert [r for r in caplog.records if r.levelno >= logging.WARNING] == []


# -- resolve_landmarker ------------------------------------------------------------------


def test_landmarker_flag_wins(monkeypatch, landmarker, tmp_path):
    """An explicit landmarker path wins over FACEMIME_LANDMARKER."""
    copy = tmp_path / "mine.task"
    shutil.copy(landmarker, copy)
    monkeypatch.setenv("FACEMIME_LANDMARKER", str(landmarker))
    found = models.resolve_landmarker(copy)
    assert (found.path, found.origin, found.sha256, found.official) == (
        copy, "flag", LANDMARKER_SHA, True)


def test_landmarker_environment(monkeypatch, landmarker, cache, tmp_path):
    """FACEMIME_LANDMARKER wins over a copy in the cache."""
    cache.mkdir()
    shutil.copy(landmarker, cache / "face_landmarker.task")
    copy = tmp_path / "env.task"
    shutil.copy(landmarker, copy)
    monkeypatch.setenv("FACEMIME_LANDMARKER", str(copy))
    found = models.resolve_landmarker()
    assert (found.path, found.origin, found.official) == (copy, "environment", True)


def test_landmarker_cache(monkeypatch, landmarker, cache, server):
    """With no flag and no environment, the cached copy is used: no request is made."""
    cache.mkdir()
    shutil.copy(landmarker, cache / "face_landmarker.task")
    monkeypatch.setenv("FACEMIME_LANDMARKER_URL", server.url("face_landmarker.task"))
    found = models.resolve_landmarker()
    assert (found.origin, found.path) == ("cache", cache / "face_landmarker.task")
    assert (found.sha256, found.official) == (LANDMARKER_SHA, True)
    assert server.requests == []


def test_landmarker_download_then_cache(monkeypatch, landmarker, cache, server):
    """Found nowhere, the bundle is downloaded into the cache, then reused."""
    monkeypatch.setenv("FACEMIME_LANDMARKER_URL",
                       server.put("face_landmarker.task", landmarker.read_bytes()))
    found = models.resolve_landmarker()
    assert found.origin == "download"
    assert found.path == cache / "face_landmarker.task"
    assert (found.sha256, found.official) == (LANDMARKER_SHA, True)
    assert _leftovers(cache) == ["face_landmarker.task"]
    assert server.requests == ["/face_landmarker.task"]
    again = models.resolve_landmarker()
    assert (again.origin, again.path) == ("cache", found.path)
    assert len(server.requests) == 1


def test_landmarker_no_download(monkeypatch, cache, server):
    """Found nowhere and with downloads off: ModelNotFoundError and no request."""
    monkeypatch.setenv("FACEMIME_LANDMARKER_URL", server.url("face_landmarker.task"))
    with pytest.raises(ModelNotFoundError, match="--landmarker"):
        models.resolve_landmarker(download=False)
    assert server.requests == []


def test_landmarker_not_a_zip(tmp_path):
    """A file that is not a zip bundle is a ModelError."""
    path = tmp_path / "fake.task"
    path.write_bytes(b"this is not a zip file\n" * 10)
    with pytest.raises(ModelError, match="not a MediaPipe .task bundle") as info:
        models.resolve_landmarker(path)
    assert str(path) in str(info.value)


def test_landmarker_zip_missing_members(tmp_path):
    """A zip without the landmarker's networks is a ModelError listing what is missing."""
    path = tmp_path / "partial.task"
    with zipfile.ZipFile(path, "w") as bundle:
        bundle.writestr("face_detector.tflite", b"x")
        bundle.writestr("readme.txt", b"y")
    with pytest.raises(ModelError, match="not a face landmarker bundle") as info:
        models.resolve_landmarker(path)
    message = str(info.value)
    for member in ("face_landmarks_detector.tflite", "face_blendshapes.tflite",
                   "geometry_pipeline_metadata_landmarks.binarypb"):
        assert member in message
    assert "face_detector.tflite" not in message


# -- facemime models ---------------------------------------------------------------------


def test_cli_models(monkeypatch, candide, landmarker, capsys):
    """`facemime models` reports both models, their origins and checksums, and exits 0."""
    monkeypatch.setenv("FACEMIME_CANDIDE", str(candide))
    monkeypatch.setenv("FACEMIME_LANDMARKER", str(landmarker))
    assert cli.main(["models"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    lines = out.splitlines()
    assert any("113 vertices, 184 triangles, 65 animation units, 14 shape units" in line
               for line in lines)
    assert any(CANDIDE_SHA in line and "official 3.1.6" in line for line in lines)
    assert any(str(candide) in line and "environment" in line for line in lines)
    assert any(line.startswith("face landmarker: ") and str(landmarker) in line
               and "(from environment)" in line for line in lines)
    assert any(LANDMARKER_SHA in line for line in lines)


def test_cli_models_missing_candide(monkeypatch, landmarker, tmp_path, capsys):
    """A missing FACEMIME_CANDIDE makes `facemime models` exit 2 with one error line."""
    missing = tmp_path / "missing.wfm"
    monkeypatch.setenv("FACEMIME_CANDIDE", str(missing))
    monkeypatch.setenv("FACEMIME_LANDMARKER", str(landmarker))
    assert cli.main(["models"]) == 2
    out, err = capsys.readouterr()
    assert len(err.splitlines()) == 1
    assert err.startswith("facemime: error: ")
    assert err.endswith("\n")
    assert str(missing) in err
    assert f"face landmarker: {landmarker} (from environment)" in out


def test_cli_models_garbled_candide(monkeypatch, candide_bytes, landmarker, tmp_path, capsys):
    """A garbled --candide file makes `facemime models` exit 2 with one line naming the line."""
    monkeypatch.setenv("FACEMIME_LANDMARKER", str(landmarker))
    lines = _lines(candide_bytes)
    number = lines.index(b"# VERTEX LIST:") + 3  # 1-based: the second vertex
    lines[number - 1] = b"0.174000    zero    -0.024000"
    path = tmp_path / "garbled.wfm"
    path.write_bytes(b"\n".join(lines))
    assert cli.main(["models", "--candide", str(path)]) == 2
    _, err = capsys.readouterr()
    assert len(err.splitlines()) == 1
    assert err.startswith("facemime: error: ")
    assert f"{path}:{number}:" in err
    assert "'zero'" in err


# -- io ----------------------------------------------------------------------------------


def test_atomic_output_error_leaves_nothing(tmp_path):
    """An exception inside atomic_output leaves neither the target nor a temporary file."""
    target = tmp_path / "out.npz"
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_output(target) as tmp:
            assert Path(tmp).parent == tmp_path
            assert tmp.endswith(".npz")
            Path(tmp).write_bytes(b"half")
            raise RuntimeError("boom")
    assert not target.exists()
    assert _leftovers(tmp_path) == []


def test_atomic_output_success(tmp_path):
    """On success the target holds what was written and no temporary file remains."""
    target = tmp_path / "out.txt"
    with atomic_output(target) as tmp:
        Path(tmp).write_text("hello\n")
        assert not target.exists()
    assert target.read_text() == "hello\n"
    assert _leftovers(tmp_path) == ["out.txt"]


def test_check_writable_missing_folder(tmp_path):
    """check_writable on a file in a missing folder raises OutputError naming the folder."""
    folder = tmp_path / "no" / "such"
    with pytest.raises(OutputError, match="does not exist") as info:
        check_writable(folder / "out.npz")
    assert str(folder) in str(info.value)
