"""Views of an animated target, and the grid of views a video frame shows.

``front``
    The animated face composited back into the target photo: hair, neck and
    background stay, only the face moves, with a soft seam at the mask's edge. Where
    the jaw opens, the mouth's inside is filled dark.
``profile``
    The textured mask turned by a yaw angle on a plain background, lit.

Given the target's rest mask (``rest``), both views draw the eyes as an eyeball layer
under lids that slide over it, with a lash line along a closing lid
(:mod:`facemime.render.eyes`): the renderers see one mesh and the z-buffer resolves the
layers; the lash lines are blended into the finished view by the same numpy code
whichever renderer drew it.

All functions take the mask in model coordinates (``g0 + S sigma + A alpha``) and
return new uint8 images, drawn by the renderer :class:`ViewSettings` names. Where the
renderer can composite too (the GL one: ``render_over`` for the profile's background,
and on a GPU ``render_front`` for the seam and the mouth), that is done in its shaders,
with the same formulas as the numpy code here.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from .._checks import at_most, finite_number, one_of, positive_int
from ..model.candide import model_to_image, rotation_matrix, vertex_normals
from ..model.vertices import MOUTH_LOOP
from ..retarget.target import Target
from . import RENDERERS, Renderer, get_renderer
from .cpu import Clip, box_blur, coverage_mask, grown_mask, mesh_window
from .eyes import (
    EyeLayers,
    eye_layers,
    lash_colour,
    lash_overlays,
    lid_atlas,
    lid_edges,
    lid_skin,
    push_behind,
)
from .gaze import eye_openings, gaze_patches, gaze_texture, iris_shift, paste_patches
from .head import (
    BAND_CELL,
    collar_fill,
    ear_shading,
    head_band,
    head_colours,
    head_mesh,
    split_ears,
)
from .lips import SEAM_SHADE, face_image, lip_closure, seam_overlay
from .mouth import (
    LOOP,
    MOUTH_MODES,
    MouthMesh,
    atlas_regions,
    driver_fan,
    driver_mouth,
    lip_backs,
    lip_colour,
    mouth_interior,
    mouth_open,
    photo_tone,
    with_atlas,
)

if TYPE_CHECKING:
    from .gl import GLRenderer

__all__ = ["ViewSettings", "front_view", "profile_view", "profile_frame", "grid", "fit_into",
           "plain", "MOUTH_LOOP"]

MOUTH_COLOUR = (52, 18, 22)
BACKGROUND = (38, 40, 46)
LABEL_COLOUR = (235, 235, 235)


#: Largest view, pixels a side (a 4K frame's height is 2160): larger ones would take
#: gigabytes and minutes a frame.
MAX_SIZE = 4096
#: Most samples a pixel, each way.
MAX_SUPERSAMPLE = 4


@dataclass(frozen=True)
class ViewSettings:
    """How the views are drawn.

    Attributes
    ----------
    size : int
        Width and height of each view, pixels.
    yaw : float
        Profile turn in degrees (positive: the subject's left cheek towards the camera).
    light : bool
        Shade the profile view.
    supersample : int
        Antialiasing samples per pixel along each axis.
    renderer : str
        One of :data:`~facemime.render.RENDERERS`: ``auto``, ``gl`` or ``cpu`` (see
        :func:`facemime.render.get_renderer`).
    mouth : str
        How an open mouth's inside is drawn, one of
        :data:`~facemime.render.mouth.MOUTH_MODES`: ``synthetic`` (a cavity, teeth and
        a tongue, :mod:`facemime.render.mouth`), ``driver`` (in the front view, the
        driver's own, given as :func:`front_view`'s ``driver``) or ``dark`` (the opening
        filled with one colour, front view only).
    head : bool
        Close the mask into a head in the profile view: skull, temples and neck
        (:mod:`facemime.render.head`), with the rest mask.

    Raises
    ------
    OptionError
        For a size or supersampling that is not a positive integer, a yaw that is not a
        finite number, or an unknown renderer or mouth.
    """

    size: int = 512
    yaw: float = 70.0
    light: bool = True
    supersample: int = 2
    renderer: str = "cpu"
    mouth: str = "synthetic"
    head: bool = True

    def __post_init__(self) -> None:
        size = positive_int(self.size, "size")
        object.__setattr__(self, "size", at_most(size, MAX_SIZE, "size", "pixels a side"))
        object.__setattr__(self, "yaw", finite_number(self.yaw, "yaw"))
        k = positive_int(self.supersample, "supersample")
        object.__setattr__(self, "supersample", at_most(k, MAX_SUPERSAMPLE, "supersample",
                                                        "samples a pixel, each way"))
        one_of(self.renderer, RENDERERS, "renderer")
        one_of(self.mouth, MOUTH_MODES, "mouth")


def fit_into(width: int, height: int, size: int) -> tuple[float, float, float]:
    """Scale and offsets that fit a ``width x height`` image into a ``size`` square."""
    f = size / max(width, height)
    return f, (size - width * f) / 2, (size - height * f) / 2


def _resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(image).resize((width, height), Image.Resampling.LANCZOS))


@lru_cache(maxsize=8)
def plain(height: int, width: int) -> np.ndarray:
    """(height, width, 3) uint8 filled with :data:`BACKGROUND` (cached, read-only: copy it).

    Copying it is much faster than broadcasting the colour into a new array.
    """
    out = np.empty((height, width, 3), np.uint8)
    out[:] = BACKGROUND
    out.setflags(write=False)
    return out


@lru_cache(maxsize=16)
def _photo_at(target: Target, width: int, height: int) -> np.ndarray:
    """The target photo (:func:`face_image`) resized for a view, as float32 (cached: the
    same every frame)."""
    return _resize(np.asarray(face_image(target)), width, height).astype(np.float32)


@lru_cache(maxsize=16)
def _canvas_at(target: Target, width: int, height: int, size: int, x0: int, y0: int
               ) -> np.ndarray:
    """The resized photo placed on the background of a view (uint8, cached)."""
    canvas = plain(size, size).copy()
    canvas[y0:y0 + height, x0:x0 + width] = np.clip(np.rint(_photo_at(target, width, height)),
                                                    0, 255).astype(np.uint8)
    canvas.setflags(write=False)
    return canvas


#: Longest side of the photo as the profile view's texture, pixels (a larger photo is
#: scaled down: a 512-pixel view draws the face a few hundred pixels tall).
PROFILE_TEXTURE = 2048


@lru_cache(maxsize=16)
def _texture_scale(target: Target) -> float:
    """How much the profile view's texture is scaled from the photo (at most 1)."""
    return min(1.0, PROFILE_TEXTURE / max(target.image.shape[:2]))


@lru_cache(maxsize=16)
def _texture(target: Target) -> np.ndarray:
    """The profile view's texture: the photo, scaled by :func:`_texture_scale`."""
    f = _texture_scale(target)
    if f >= 1.0:
        return np.asarray(face_image(target), dtype=np.float32)
    h, w = target.image.shape[:2]
    return _photo_at(target, max(1, round(w * f)), max(1, round(h * f)))


def _profile_texture(target: Target, triangles: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The profile view's texture: the photo (:func:`_texture`), the mouth's atlas below
    it and the head's colour band below that (:func:`~facemime.render.head.head_band`);
    the atlas's placement (as :func:`~facemime.render.mouth.with_atlas`) and the band's
    top-left texel. Made once a target and mesh."""
    tri = np.ascontiguousarray(triangles, dtype=np.int64)
    return _profile_texture_of(target, tri.tobytes(), len(tri))


@lru_cache(maxsize=16)
def _profile_texture_of(target: Target, triangles: bytes, n: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tri = np.frombuffer(triangles, np.int64).reshape(n, 3)
    with_mouth, to_pixels = _with_mouth(target, None, None)
    colours = head_colours(target.image, target.uv, tri)
    band = head_band(colours)
    h, w = with_mouth.shape[:2]
    bh, bw = band.shape[:2]
    out = np.zeros((h + 4 + bh, max(w, bw), 3), np.float32)
    out[:h, :w] = with_mouth
    # The photo's part with any collar under the jaw painted over with skin: the head's
    # view sees the jaw's underside (at the texture's scale).
    f = _texture_scale(target)
    ph, pw = _texture(target).shape[:2]
    out[:ph, :pw] = collar_fill(out[:ph, :pw], target.uv * f, tri, colours)
    out[h + 4:, :bw] = band
    out.setflags(write=False)
    return out, to_pixels, np.array([0.0, h + 4.0])


@lru_cache(maxsize=16)
def _lips_of(target: Target) -> np.ndarray:
    """The mean colour of the photo's lips around its inner-lip loop."""
    return lip_colour(face_image(target), target.uv[list(LOOP)])


@lru_cache(maxsize=16)
def _openings(target: Target) -> list[np.ndarray] | None:
    """The photo's eye openings (photo pixels), for gaze; None where the photo's irises
    are not known."""
    return None if target.iris is None else eye_openings(target.uv)


def _look(texture: np.ndarray, target: Target, rest: np.ndarray | None,
          gaze: np.ndarray | None, f: float, *, reuse: bool = False) -> np.ndarray:
    """``texture`` (the photo scaled by ``f`` at its top left) with the irises moved by
    ``gaze`` (:mod:`facemime.render.gaze`), or itself where there is nothing to move.

    With ``reuse`` (the CPU renderer, which reads the texture only while it draws) the
    result is this thread's own copy of ``texture``, its eyes restored from the last
    call and rewritten: a frame does not copy the whole texture. The GL renderer keeps
    textures by identity, so it gets a new array each time.
    """
    openings, iris = _openings(target), target.iris
    if gaze is None or rest is None or openings is None or iris is None \
            or not np.isfinite(gaze).all():
        return texture
    shifts = iris_shift(gaze, rest, target.scale, target.rotation) * f
    if np.abs(shifts).max() < 0.05:
        return texture
    scaled = [o * f for o in openings]
    if not reuse:
        return gaze_texture(texture, scaled, iris * f, shifts)
    patches = gaze_patches(texture, scaled, iris * f, shifts)
    store: dict[int, list[Any]] | None = getattr(_SCRATCH, "copies", None)
    if store is None:
        store = _SCRATCH.copies = {}
    held = store.get(id(texture))
    if held is None or held[0] is not texture:
        if len(store) >= 4:
            store.clear()
        held = store[id(texture)] = [texture, np.array(texture, copy=True), []]
    base, copy, written = held
    for x0, y0, x1, y1 in written:  # the last frame's eyes back as they were
        copy[y0:y1, x0:x1] = base[y0:y1, x0:x1]
    paste_patches(copy, patches)
    held[2] = [box for box, _, _ in patches]
    return copy


#: Each thread's reusable copies of textures, for :func:`_look`.
_SCRATCH = threading.local()


@lru_cache(maxsize=16)
def _tone(target: Target) -> float:
    return photo_tone(target.image, target.uv)


@lru_cache(maxsize=16)
def _with_mouth(target: Target, width: int | None, height: int | None
                ) -> tuple[np.ndarray, np.ndarray]:
    """The view's texture (the photo, resized to ``width x height`` or full size) with
    the mouth's atlas below it, and the atlas's placement in it (cached)."""
    image = _texture(target) if width is None else _photo_at(target, width, height)
    texture, to_pixels = with_atlas(image, _tone(target))
    texture.setflags(write=False)
    return texture, to_pixels


def _draws_mouth(settings: ViewSettings, g: np.ndarray, rest: np.ndarray | None) -> bool:
    """Whether a view draws the mouth's inside: synthetic, with the rest mask, lips apart."""
    return settings.mouth != "dark" and rest is not None and mouth_open(g, rest)


def _add_mouth(vertices: np.ndarray, triangles: np.ndarray, uv: np.ndarray, g: np.ndarray,
               rest: np.ndarray, to_pixels: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, MouthMesh, int]:
    """The mesh to draw with the mouth's inside appended; the mouth's own mesh; and the
    index of its first triangle (those from it on are clipped to the opening,
    :func:`_opening_clip`)."""
    mouth = mouth_interior(g, rest)
    first = len(vertices)
    drawn = np.concatenate([triangles, lip_backs(triangles)])
    return (np.concatenate([vertices, mouth.vertices]),
            np.concatenate([drawn, mouth.triangles + first]),
            np.concatenate([uv, mouth.uv * to_pixels[0] + to_pixels[1]]), mouth, len(drawn))


def _opening_clip(screen: np.ndarray, first: int) -> Clip:
    """The mouth's inside (triangles ``first`` on) clipped to the projected inner-lip loop
    (:data:`~facemime.render.cpu.Clip`): the mask's vertices come first in ``screen``."""
    return first, np.asarray(screen, dtype=np.float64)[list(LOOP), :2]


@lru_cache(maxsize=16)
def _eyes_of(target: Target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the photo's lid skin starts (:func:`~facemime.render.eyes.lid_skin`), its
    lid patches (:func:`~facemime.render.eyes.lid_atlas`) and its lash colour
    (:func:`~facemime.render.eyes.lash_colour`): found once a target."""
    skin = lid_skin(target.image, target.uv)
    return (skin, lid_atlas(target.image, target.uv, skin),
            lash_colour(target.image, target.uv))


def _layered(target: Target, g: np.ndarray, triangles: np.ndarray, rest: np.ndarray | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, EyeLayers | None]:
    """(vertices, triangles, uv, layers) to draw: the eyes layered where ``rest`` is given."""
    if rest is None:
        return np.asarray(g, dtype=np.float64), triangles, target.uv, None
    layers = eye_layers(g, rest, triangles, target.uv, _eyes_of(target)[0])
    return layers.vertices, layers.triangles, layers.uv, layers


#: Gap between a texture and the lid atlas put beside it, texels.
_LID_GAP = 4
_LIDS: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
_LIDS_LOCK = threading.Lock()


def _with_lids(texture: np.ndarray, target: Target) -> tuple[np.ndarray, np.ndarray]:
    """``texture`` with the target's lid atlas to its right, and where the atlas starts
    (texels); the same array for the same texture (the GL renderer keeps textures by
    identity)."""
    atlas = _eyes_of(target)[1]
    with _LIDS_LOCK:
        held = _LIDS.get(id(texture))
        if held is not None and held[0] is texture and held[1] is atlas:
            return held[2], held[3]
    h, w = texture.shape[:2]
    ah, aw = atlas.shape[:2]
    out = np.zeros((max(h, ah), w + _LID_GAP + aw, texture.shape[2]), texture.dtype)
    out[:h, :w] = texture
    out[:ah, w + _LID_GAP:] = (atlas if texture.dtype != np.uint8
                               else np.clip(np.rint(atlas), 0, 255))
    out.setflags(write=False)
    at = np.array([w + _LID_GAP, 0.0])
    with _LIDS_LOCK:
        if len(_LIDS) >= 16:
            _LIDS.clear()
        _LIDS[id(texture)] = (texture, atlas, out, at)
    return out, at


def _lids_into(texture: np.ndarray, uv: np.ndarray, target: Target,
               layers: EyeLayers | None) -> tuple[np.ndarray, np.ndarray]:
    """The texture and uv to draw with: where closing lids take their texture from the
    lid atlas (:attr:`~facemime.render.eyes.EyeLayers.in_atlas`), the atlas beside the
    texture and those vertices' uv pointed into it; else both as given."""
    if layers is None or not layers.in_atlas.any():
        return texture, uv
    texture, at = _with_lids(texture, target)
    uv = np.array(uv, dtype=np.float64)
    mine = np.flatnonzero(layers.in_atlas)
    uv[mine] = layers.uv[mine] + at
    return texture, uv


def _blend_lashes(image: np.ndarray, screen: np.ndarray, target: Target,
                  layers: EyeLayers | None) -> None:
    """Soften the closing lids' edges (:func:`~facemime.render.eyes.lid_edges`), then
    blend their lash lines into ``image``, a view's own (h, w, 3) uint8 canvas, in place;
    ``screen`` is the layered mesh in its pixels."""
    if layers is None or not (layers.closure > 0).any():
        return
    h, w = image.shape[:2]
    for alpha, blurred, box in lid_edges(image, screen, layers):
        _blend(image, alpha, box, blurred)
    colour = _eyes_of(target)[2]
    for alpha, box in lash_overlays(screen, layers, w, h):
        _blend(image, alpha, box, colour)


def _blend(image: np.ndarray, alpha: np.ndarray, box: tuple[slice, slice],
           colour: np.ndarray) -> None:
    """Blend one colour (3,), or one a pixel (h, w, 3), into a uint8 canvas's ``box`` at
    opacities ``alpha`` (h, w), in place."""
    a = alpha[..., None].astype(np.float32)
    part = image[box].astype(np.float32) * (1 - a) + np.asarray(colour, np.float32) * a
    image[box] = np.clip(np.rint(part), 0, 255).astype(np.uint8)


def _blend_seam(image: np.ndarray, screen: np.ndarray, triangles: np.ndarray,
                target: Target, g: np.ndarray, rest: np.ndarray | None) -> None:
    """Blend the seam of lips closing from a parted photo (:mod:`facemime.render.lips`)
    into ``image``, a view's (h, w, 3) uint8 canvas, in place; ``screen`` is the drawn
    mesh in its pixels, the mask's vertices first."""
    if target.lips is None or rest is None:
        return
    h, w = image.shape[:2]
    seam = seam_overlay(screen, triangles, lip_closure(g, rest), w, h)
    if seam is None:
        return
    _blend(image, *seam, _lips_of(target) * SEAM_SHADE)


def _mouth_fill(screen: np.ndarray, width: int, height: int, k: int
                ) -> tuple[np.ndarray, tuple[slice, slice]]:
    """Coverage of the mouth opening (the polygon inside the inner lips), in its box.

    Parameters
    ----------
    screen : (V, 3) ndarray
        The mask in the pixels of a ``width x height`` image.
    width, height : int
    k : int
        Samples per pixel along each axis (a regular k x k grid).

    Returns
    -------
    coverage : (h, w) ndarray of float64
        The fraction of each pixel of the box inside the opening.
    box : (rows, columns) slices
        Where the box lies in the image; outside it the coverage is zero.
    """
    loop = screen[list(MOUTH_LOOP)]
    centre = loop.mean(axis=0, keepdims=True)
    pts = np.concatenate([loop, centre])
    n = len(MOUTH_LOOP)
    tris = np.array([[n, i, (i + 1) % n] for i in range(n)])
    x0, y0, x1, y1 = mesh_window(pts, width, height)
    x1, y1 = max(x1, x0), max(y1, y0)
    pts = pts.copy()
    pts[:, 0] -= x0
    pts[:, 1] -= y0
    pts[:, :2] *= k
    covered = coverage_mask(pts, tris, (x1 - x0) * k, (y1 - y0) * k, cull_back=False)
    return (covered.reshape(y1 - y0, k, x1 - x0, k).mean(axis=(1, 3)),
            (slice(y0, y1), slice(x0, x1)))


def _composite(photo: np.ndarray, window: tuple[np.ndarray, np.ndarray, tuple[int, int]],
               radius: int, mouth: np.ndarray, box: tuple[slice, slice]) -> np.ndarray:
    """The face blended into the photo with a soft seam, the mouth's opening filled.

    Parameters
    ----------
    photo : (h, w, 3) ndarray of float32
        The part of the photo to composite.
    window : (colour, coverage, (x0, y0))
        The face rendered (:func:`facemime.render.cpu.render_window`), colour
        premultiplied by coverage, and where it lies in the photo's part: inside it,
        at least ``2 * radius + 1`` pixels from its edges unless the photo ends there.
    radius : int
        Box blur radius of the seam, pixels.
    mouth : (mh, mw) ndarray
        Coverage of the mouth's opening in ``box`` (rows, columns slices).

    Returns
    -------
    (h, w, 3) ndarray of uint8
    """
    colour, coverage, (rx0, ry0) = window
    h, w = photo.shape[:2]
    cov = np.zeros((h, w), np.float32)
    rh, rw = coverage.shape
    inner = (slice(ry0, ry0 + rh), slice(rx0, rx0 + rw))
    cov[inner] = coverage
    alpha = np.clip((box_blur(cov, radius) - 0.5) * 2.0, 0, 1)
    alpha = np.minimum(alpha[inner], coverage)[..., None]
    # Blend where the face is rendered; around it alpha is 0 and the photo stays.
    c = coverage[..., None]
    face = np.divide(colour, c, out=np.zeros_like(colour), where=c > 0)
    part = photo.copy()
    part[inner] = photo[inner] * (1 - alpha) + face * alpha
    out = np.clip(np.rint(part), 0, 255).astype(np.uint8)
    # The mouth's inside, not the lips, filled dark (only in the opening's box).
    m = (mouth * (1 - cov[box]))[..., None]
    filled = part[box] * (1 - m) + np.array(MOUTH_COLOUR, np.float32) * m
    out[box] = np.clip(np.rint(filled), 0, 255).astype(np.uint8)
    return out


def front_view(target: Target, g: np.ndarray, triangles: np.ndarray,
               settings: ViewSettings, *, pose: tuple[float, np.ndarray, np.ndarray] | None = None,
               rest: np.ndarray | None = None, gaze: np.ndarray | None = None,
               driver: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The target photo with its face replaced by the animated mask.

    Parameters
    ----------
    target : Target
    g : (V, 3) array_like
        The animated mask, model coordinates.
    triangles : (T, 3) array_like of int
        Consistently wound (see :meth:`CandideModel.oriented_triangles`).
    settings : ViewSettings
    pose : (scale, rotation, translation), optional
        The head's pose in the photo (default: the target's own).
    rest : (V, 3) array_like, optional
        The target's rest mask (``g0 + S sigma + A alpha_rest``), model coordinates:
        the eyes are then drawn as the photo's eyeball under lids that close over it
        (:mod:`facemime.render.eyes`). Without it the eye openings deform with the mask.
    gaze : (2, 2) array_like, optional
        Each eye's ``(yaw, pitch)`` in degrees relative to the rest gaze (with ``rest``
        and the photo's irises known): the photo's iris moves in its eyeball layer
        (:mod:`facemime.render.gaze`).
    driver : (image, loop), optional
        With ``settings.mouth == "driver"``: the driver's frame and its fitted inner-lip
        loop in it ((8, 2) pixels, :data:`~facemime.render.mouth.LOOP`): its mouth's
        inside is drawn in the opening (:func:`~facemime.render.mouth.driver_mouth`).

    Returns
    -------
    (size, size, 3) ndarray of uint8
    """
    h, w = target.image.shape[:2]
    size, k = settings.size, settings.supersample
    f, ox, oy = fit_into(w, h, size)
    cw, ch = max(1, round(w * f)), max(1, round(h * f))
    photo = _photo_at(target, cw, ch)
    scale, rotation, translation = pose or (target.scale, target.rotation, target.translation)
    vertices, triangles, uv, layers = _layered(target, g, triangles, rest)
    uv = uv * f
    synthetic = _draws_mouth(settings, g, rest)
    texture, shading, clip_from = photo, None, None
    if synthetic and rest is not None:  # (synthetic needs the rest mask)
        texture, to_pixels = _with_mouth(target, cw, ch)
        n = len(vertices)
        vertices, triangles, uv, mouth, clip_from = _add_mouth(vertices, triangles, uv, g,
                                                               rest, to_pixels)
        shading = np.concatenate([np.ones(n), np.full(len(mouth.vertices), mouth.light)])
    texture, uv = _lids_into(texture, uv, target, layers)
    renderer = get_renderer(settings.renderer)
    texture = _look(texture, target, rest, gaze, f, reuse=renderer.name == "cpu")
    if synthetic and rest is not None and settings.mouth == "driver" and driver is not None:
        patch, fan_uv = driver_mouth(driver[0], driver[1], _lips_of(target))
        texture = np.array(texture, copy=True)
        rx0, ry0, rx1, ry1 = atlas_regions()["driver"]
        ax, ay = to_pixels[1].astype(int)  # where the atlas starts in the texture
        pad = (ry1 - ry0 - patch.shape[0]) // 2
        texture[ay + ry0 + pad:ay + ry0 + pad + patch.shape[0],
                ax + rx0 + pad:ax + rx0 + pad + patch.shape[1]] = patch
        fan, fan_tri = driver_fan(g, rest)
        first = len(vertices)
        vertices = np.concatenate([vertices, fan])
        triangles = np.concatenate([triangles, fan_tri + first])
        uv = np.concatenate([uv, fan_uv * to_pixels[0] + to_pixels[1]])
        shading = np.concatenate([shading, np.ones(len(fan))])
    screen = model_to_image(vertices, scale, rotation, translation)
    screen[:, :2] *= f
    screen[:, 2] *= f
    if layers is not None:
        screen = push_behind(screen, layers)
    clip = None if clip_from is None else _opening_clip(screen, clip_from)
    face_px = max(4.0, float(np.ptp(screen[:len(g), 0])))
    radius = max(1, int(face_px * 0.02))
    y0, x0 = int(round(oy)), int(round(ox))
    canvas = _canvas_at(target, cw, ch, size, x0, y0).copy()
    out = canvas[y0:y0 + ch, x0:x0 + cw]  # a view: the photo's place in the canvas
    # Composite only around the mask: the rest of the photo stays as it is.
    wx0, wy0 = (max(0, int(np.floor(screen[:, i].min())) - 2 * radius - 2) for i in (0, 1))
    wx1 = min(cw, int(np.ceil(screen[:, 0].max())) + 2 * radius + 2)
    wy1 = min(ch, int(np.ceil(screen[:, 1].max())) + 2 * radius + 2)
    if wx1 > wx0 and wy1 > wy0:
        win = (slice(wy0, wy1), slice(wx0, wx1))
        local = screen.copy()
        local[:, 0] -= wx0
        local[:, 1] -= wy0
        if synthetic:  # the opening is covered by the mouth's own mesh
            fill, box = np.zeros((0, 0)), (slice(0, 0), slice(0, 0))
        else:
            fill, box = _mouth_fill(local, wx1 - wx0, wy1 - wy0, k)
        if renderer.composite_in_shaders:  # the same, in shaders
            out[win] = cast("GLRenderer", renderer).render_front(screen, triangles, uv, texture,
                                             (wx0, wy0, wx1, wy1), radius=radius,
                                             shading=shading,
                                             mouth=fill, mouth_box=box,
                                             mouth_colour=MOUTH_COLOUR, supersample=k,
                                             clip=clip)
        else:
            colour, coverage, (rx0, ry0) = renderer.render_window(
                screen, triangles, uv, texture, cw, ch, shading=shading, supersample=k,
                clip=clip)
            out[win] = _composite(photo[win], (colour, coverage, (rx0 - wx0, ry0 - wy0)),
                                  radius, fill, box)
        _blend_lashes(out, screen, target, layers)
        _blend_seam(out, screen, triangles, target, g, rest)
    return canvas


#: How far below the chin a profile's framing reaches with the head drawn (model units:
#: the top of the neck shows, the rest runs out of the view).
NECK_SHOWN = 0.35


def profile_frame(g_neutral: np.ndarray, yaw: float, size: int, *,
                  triangles: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Scale and centre that frame the neutral mask turned by ``yaw`` in a square; given
    the mask's ``triangles``, its head too (:mod:`facemime.render.head`), down to
    :data:`NECK_SHOWN` below the chin."""
    r = rotation_matrix(np.radians(yaw), 0.0, 0.0)
    g_neutral = np.asarray(g_neutral, dtype=np.float64)
    if triangles is not None:
        head = head_mesh(g_neutral, g_neutral, triangles).vertices
        head = head[head[:, 1] >= g_neutral[:, 1].min() - NECK_SHOWN]
        g_neutral = np.concatenate([g_neutral, head])
    p = g_neutral @ r.T
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    scale = 0.85 * size / max(float((hi - lo).max()), 1e-9)
    return scale, 0.5 * (lo + hi)


def profile_view(target: Target, g: np.ndarray, triangles: np.ndarray,
                 settings: ViewSettings, framing: tuple[float, np.ndarray], *,
                 rest: np.ndarray | None = None, gaze: np.ndarray | None = None
                 ) -> np.ndarray:
    """The textured mask turned by ``settings.yaw`` on a plain background.

    Parameters
    ----------
    target : Target
    g : (V, 3) array_like
        The animated mask, model coordinates.
    triangles : (T, 3) array_like of int
        Consistently wound.
    settings : ViewSettings
    framing : (scale, centre)
        From :func:`profile_frame` of the neutral mask, so the view holds still.
    rest : (V, 3) array_like, optional
        The target's rest mask, model coordinates: the eyes close as in
        :func:`front_view`.
    gaze : (2, 2) array_like, optional
        As :func:`front_view`'s.

    Returns
    -------
    (size, size, 3) ndarray of uint8
    """
    size = settings.size
    r = rotation_matrix(np.radians(settings.yaw), 0.0, 0.0)
    vertices, drawn, uv, layers = _layered(target, g, triangles, rest)
    n_layered = len(vertices)
    tf = _texture_scale(target)
    uv = uv * tf
    texture, mouth, clip_from = _texture(target), None, None
    with_head = settings.head and rest is not None
    if with_head:
        texture, to_pixels, band_at = _profile_texture(target, triangles)
    if rest is not None and _draws_mouth(settings, g, rest):
        if not with_head:
            texture, to_pixels = _with_mouth(target, None, None)
        vertices, drawn, uv, mouth, clip_from = _add_mouth(vertices, drawn, uv, g, rest,
                                                           to_pixels)
    texture, uv = _lids_into(texture, uv, target, layers)
    renderer = get_renderer(settings.renderer)
    texture = _look(texture, target, rest, gaze, tf, reuse=renderer.name == "cpu")
    n_faced = len(vertices)
    head_drawn = ear_drawn = None
    if with_head and rest is not None:
        # The ear facing the view is drawn at the face's resolution (sharp edges), over
        # the skull and neck and under the face (:func:`_draw_behind`).
        skull, ear = split_ears(head_mesh(g, rest, triangles), r)
        vertices = np.concatenate([vertices, ear.vertices, skull.vertices])
        ear_drawn = ear.triangles + n_faced
        head_drawn = skull.triangles + n_faced + len(ear.vertices)
        uv = np.concatenate([uv, band_at + (ear.cell + 0.5) * BAND_CELL,
                             band_at + (skull.cell + 0.5) * BAND_CELL])
    p = vertices @ r.T
    scale, centre = framing
    screen = np.stack([(p[:, 0] - centre[0]) * scale + size / 2,
                       -(p[:, 1] - centre[1]) * scale + size / 2, p[:, 2] * scale], axis=1)
    if layers is not None:
        screen = push_behind(screen, layers)
    clip = None if clip_from is None else _opening_clip(screen, clip_from)
    shading = None
    if settings.light:
        # The whole masks' normals: the eyeball layer is lit as the rest eye would be.
        normals = vertex_normals(p[:len(g)], triangles)
        if layers is not None:
            rest_normals = vertex_normals(np.asarray(rest, dtype=np.float64) @ r.T, triangles)
            extra = np.where(layers.eyeball[:, None], rest_normals[layers.source],
                             normals[layers.source])
            w = layers.blend[:, None]  # the lash strip's row: between its column's two
            extra = (1 - w) * extra + w * normals[np.maximum(layers.toward, 0)]
            extra /= np.maximum(np.linalg.norm(extra, axis=1, keepdims=True), 1e-12)
            normals = np.concatenate([normals, extra])
        light = np.array([-0.35, 0.45, 0.82])
        light /= np.linalg.norm(light)
        shading = 0.45 + 0.55 * np.clip(normals @ light, 0.0, 1.0)
        shading = shading * 1.05
        if mouth is not None:  # its teeth and tongue lit, the cavity as drawn
            lit = 0.45 + 0.55 * np.clip(
                vertex_normals(p[n_layered:n_faced], mouth.triangles) @ light, 0.0, 1.0)
            shading = np.concatenate([shading, np.where(mouth.part == 0, 1.0, 1.05 * lit)])
        if head_drawn is not None and ear_drawn is not None:  # lit by their own normals
            n_ear = n_faced + len(ear.vertices)
            for part, tris, shade in ((p[n_faced:n_ear], ear_drawn - n_faced, ear_shading()),
                                      (p[n_ear:], head_drawn - n_ear, 1.0)):
                shading = np.concatenate([shading, shade * 1.05 * (0.45 + 0.55 * np.clip(
                    vertex_normals(part, tris) @ light, 0.0, 1.0))])
    if mouth is not None:  # and darker as the opening closes
        mouth_shade = np.full(len(mouth.vertices), mouth.light)
        extra = np.ones(len(p) - n_faced)
        factor = np.concatenate([np.ones(n_layered), mouth_shade, extra])
        shading = factor if shading is None else shading * factor
    out = plain(size, size).copy()  # outside the window nothing is covered
    if head_drawn is not None:
        _draw_behind(out, renderer, screen, drawn, head_drawn, uv, texture, shading,
                     settings.supersample, ear=ear_drawn, clip=clip)
    else:
        window, (x0, y0) = renderer.render_over(
            screen, drawn, uv, texture, size, size,
            background=BACKGROUND, shading=shading, supersample=settings.supersample,
            clip=clip)
        h, w = window.shape[:2]
        out[y0:y0 + h, x0:x0 + w] = window
    _blend_lashes(out, screen, target, layers)
    _blend_seam(out, screen, drawn, target, g, rest)
    return out


def _draw_behind(out: np.ndarray, renderer: Renderer, screen: np.ndarray, face: np.ndarray,
                 head: np.ndarray, uv: np.ndarray, texture: np.ndarray,
                 shading: np.ndarray | None, supersample: int,
                 ear: np.ndarray | None = None, clip: Clip | None = None) -> None:
    """Draw the head, then the ear, then the face over them, into ``out`` (a view's uint8
    canvas).

    The head lies behind the face wherever both are drawn, so painting it first and the
    face over it is what the z-buffer would show. Its colours are smooth (a band, lit),
    so it is drawn at :data:`HEAD_RESOLUTION` of the view's resolution and doubled back
    (bilinear): a quarter of the pixels, where it covers twice the face's area. The ear
    (``ear``: triangles of the vertices between the face's and the head's) has sharp
    edges: it is drawn at the view's resolution in a window of its own, so that the
    face's window stays the face's. ``clip`` goes to the face's pass.

    The mask's border is the skull's first ring, so the face's edge pixels are the
    skull's edge pixels too: each covers part of such a pixel, and painted one over the
    other they let the background through the rest (a thin dark line around the face).
    Under the face's edge the head is painted whole instead (its colour over its own
    coverage), as a z-buffer drawing both at once would show it.
    """
    size_y, size_x = out.shape[:2]
    f = HEAD_RESOLUTION
    n = int(head.min())  # the head's vertices come after the face's: each pass its own
    m = n if ear is None or not len(ear) else int(ear.min())  # the ear's lie between
    shade = (None, None, None) if shading is None else (shading[n:], shading[:m],
                                                        shading[m:n])
    small = np.asarray(screen, dtype=np.float64)[n:] * f
    hw, hh = max(1, int(np.ceil(size_x * f))), max(1, int(np.ceil(size_y * f)))
    head_colour, head_cover, (hx, hy) = renderer.render_window(
        small, head - n, uv[n:], texture, hw, hh, shading=shade[0], supersample=supersample)
    # The head over the (plain) background at its own resolution, doubled into the view.
    h, w = head_cover.shape
    whole = None  # the head painted whole, where it covers anything (view pixels)
    if head_cover.size:
        under = out[int(hy / f), int(hx / f)].astype(np.float32)  # the plain background
        flat = head_colour + under * (1 - head_cover[..., None])
        bx0, by0 = int(round(hx / f)), int(round(hy / f))
        big = _double(flat)[:size_y - by0, :size_x - bx0]
        out[by0:by0 + big.shape[0], bx0:bx0 + big.shape[1]] = np.clip(
            np.rint(big), 0, 255).astype(np.uint8)
        whole = (bx0, by0, head_cover, head_colour)
    passes = [(screen[:m], face, uv[:m], shade[1], False)]
    if ear is not None and m < n:
        passes.insert(0, (screen[m:n], np.asarray(ear) - m, uv[m:n], shade[2], True))
    for points, tris, coords, light, still in passes:
        if still:
            colour, coverage, (x0, y0) = _still_pass(
                points, tris, coords, texture, size_x, size_y, shading=light,
                supersample=supersample, renderer=renderer)
        else:
            colour, coverage, (x0, y0) = renderer.render_window(
                points, tris, coords, texture, size_x, size_y, shading=light,
                supersample=supersample, clip=clip)
        fh, fw = coverage.shape
        part = out[y0:y0 + fh, x0:x0 + fw].astype(np.float32)
        if whole is not None and not still:
            _head_whole(part, coverage, (x0, y0), whole)
        part *= 1 - coverage[..., None]
        part += colour
        out[y0:y0 + fh, x0:x0 + fw] = np.clip(np.rint(part), 0, 255).astype(np.uint8)


#: How many pixels beside the face's edge the head is painted whole (:func:`_head_whole`):
#: as far as the head's layer, doubled from half the view's resolution, fades.
HEAD_EDGE = 2


def _head_whole(part: np.ndarray, coverage: np.ndarray, at: tuple[int, int],
                whole: tuple[int, int, np.ndarray, np.ndarray]) -> None:
    """Under the face's edge (pixels it partly covers and those :data:`HEAD_EDGE`
    beside them, in its window ``part`` at ``at``), the head's own colour where it
    covers anything (see :func:`_draw_behind`): ``whole`` is the head's layer at half
    resolution (its left and top in the view, its coverage and premultiplied colour),
    looked up as :func:`_double` doubles it."""
    bx0, by0, cover, colour = whole
    near = grown_mask(coverage > 0, HEAD_EDGE, square=True) & (coverage < 1)
    ys, xs = np.nonzero(near)
    y, x = ys + at[1] - by0, xs + at[0] - bx0  # in the doubled layer
    h, w = cover.shape
    inside = (y >= 0) & (x >= 0) & (y < 2 * h) & (x < 2 * w)
    ys, xs, y, x = ys[inside], xs[inside], y[inside], x[inside]
    c = _doubled_at(cover[..., None], y, x)[:, 0]
    mine = c > 1e-3
    part[ys[mine], xs[mine]] = np.clip(
        _doubled_at(colour, y[mine], x[mine]) / c[mine, None], 0, 255)


def _doubled_at(planes: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(N, C) :func:`_double` of ``planes`` (h, w, C) at its pixels (``y``, ``x``), without
    doubling the rest."""
    h, w = planes.shape[:2]
    i, j = y // 2, x // 2
    ni = np.clip(i + np.where(y % 2 == 1, 1, -1), 0, h - 1)
    nj = np.clip(j + np.where(x % 2 == 1, 1, -1), 0, w - 1)
    p = np.asarray(planes, dtype=np.float32)
    return (0.5625 * p[i, j] + 0.1875 * (p[i, nj] + p[ni, j]) + 0.0625 * p[ni, nj])


_STILL: dict[bytes, tuple[np.ndarray, np.ndarray, tuple[int, int]]] = {}
_STILL_LOCK = threading.Lock()


def _still_pass(points: np.ndarray, triangles: np.ndarray, uv: np.ndarray,
                texture: np.ndarray, width: int, height: int, *,
                shading: np.ndarray | None, supersample: int, renderer: Renderer
                ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """``renderer.render_window`` of a part that is drawn the same from frame to frame
    (the ear: fixed to the rest mask, in a profile that holds still), remembered by what
    it draws (its screen positions, triangles, texture coordinates and the texels there,
    its shading, the view's size): drawn once, not every frame."""
    uv = np.asarray(uv, dtype=np.float64)
    h, w = texture.shape[:2]
    at = np.clip(np.rint(uv).astype(np.int64), 0, [w - 1, h - 1])
    parts = [renderer.name.encode(), np.asarray(points, np.float64).tobytes(),
             np.asarray(triangles, np.int64).tobytes(), uv.tobytes(),
             np.ascontiguousarray(texture[at[:, 1], at[:, 0]]).tobytes(),
             b"" if shading is None else np.asarray(shading, np.float64).tobytes(),
             np.array([width, height, supersample, h, w], np.int64).tobytes()]
    key = b"|".join(parts)
    with _STILL_LOCK:
        held = _STILL.get(key)
    if held is None:
        held = renderer.render_window(points, triangles, uv, texture, width, height,
                                      shading=shading, supersample=supersample)
        for array in held[:2]:
            array.setflags(write=False)
        with _STILL_LOCK:
            if len(_STILL) >= 8:
                _STILL.clear()
            _STILL[key] = held
    return held


#: The head's drawing resolution in a profile, as a fraction of the view's (doubled back,
#: :func:`_double`).
HEAD_RESOLUTION = 0.5


def _double(planes: np.ndarray) -> np.ndarray:
    """(2h, 2w, C) float32: bilinear doubling, pixel centres aligned (edges clamped)."""
    out = np.asarray(planes, dtype=np.float32)
    for axis in (0, 1):
        a = np.moveaxis(out, axis, 0)
        before = np.concatenate([a[:1], a[:-1]])  # each row's neighbour above, clamped
        after = np.concatenate([a[1:], a[-1:]])
        doubled = np.empty((2 * len(a), *a.shape[1:]), np.float32)
        doubled[0::2] = 0.75 * a + 0.25 * before
        doubled[1::2] = 0.75 * a + 0.25 * after
        out = np.moveaxis(doubled, 0, axis)
    return out


def grid(cells: list[np.ndarray], labels: list[str], *, columns: int | None = None
         ) -> np.ndarray:
    """Lay equal-sized views out in a grid, each labelled in its corner.

    Parameters
    ----------
    cells : list of (S, S, 3) ndarray of uint8
    labels : list of str
    columns : int, optional
        Default: all in one row.

    Returns
    -------
    (rows * S, columns * S, 3) ndarray of uint8 (even sizes, as H.264 wants).
    """
    from .draw import label_patch

    n = len(cells)
    columns = columns or n
    rows = -(-n // columns)
    s = cells[0].shape[0]
    out = plain(rows * s, columns * s).copy()
    for i, (cell, label) in enumerate(zip(cells, labels, strict=True)):
        r, c = divmod(i, columns)
        slot = out[r * s:(r + 1) * s, c * s:(c + 1) * s]
        slot[:] = cell
        patch, left, top = label_patch(label, s, LABEL_COLOUR)
        h, w = min(patch.shape[0], s - top), min(patch.shape[1], s - left)
        if h > 0 and w > 0:
            slot[top:top + h, left:left + w] = patch[:h, :w]
    return out
