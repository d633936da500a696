"""What the 3D views draw, independent of who draws it: the palette, the octahedral bone shape,
weight colours and heat maps, vertex normals, key paths, the camera, and :class:`View`, the
protocol that both backends implement.

Shared by the offscreen pictures (:mod:`.viz` and the widgets' ``PictureView``, pyvista) and the
live browser view (:mod:`.live`, three.js), so both show the same rig the same way.  The state
that the browser receives once (:func:`look_state`, :func:`camera_state`) is built here, so the
camera constants and colours exist once, in Python.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array
from ..animation import Animation
from ..errors import KinlabValueError
from ..kinematics import forward_kinematics
from ..skeleton import Skeleton
from ..skinning import SKINNING_METHODS as _SKINNING_METHODS
from ..skinning import vertex_normals  # re-exported: the views shade with it

__all__ = [
    "BACKGROUND", "BONE_COLORS", "CAMERA_DIRECTION", "CAMERA_FOV", "CAMERA_MARGIN", "CAMERA_UP", "COLORINGS",
    "EFFECTOR", "GOAL", "PATH", "PATH_SAMPLES", "SKIN", "SKINNING_METHODS", "Clip", "View",
    "bone_colors", "bone_face_colors", "bone_shape", "camera_position", "camera_state", "check_clip", "framing",
    "heat_colors", "key_times", "look_state", "mesh_colors", "path_times", "outward_faces", "vertex_normals",
    "weight_colors",
]  # fmt: skip

# One colour per weight column (bone), reused for bone pyramids and for blended weight colours.
BONE_COLORS = np.array(
    [
        [0.90, 0.33, 0.25],
        [0.25, 0.55, 0.90],
        [0.35, 0.75, 0.35],
        [0.95, 0.70, 0.20],
        [0.65, 0.40, 0.85],
        [0.20, 0.80, 0.80],
        [0.90, 0.45, 0.70],
        [0.55, 0.55, 0.30],
        [0.45, 0.30, 0.20],
        [0.30, 0.35, 0.60],
    ]
)
SKIN = (0.86, 0.80, 0.74)
BACKGROUND = (0.97, 0.97, 0.98)
GOAL = (0.85, 0.10, 0.10)
EFFECTOR = (0.10, 0.10, 0.10)
PATH = (0.2, 0.2, 0.6)
COLORINGS = ("skin", "weights", "heat")
SKINNING_METHODS = tuple(_SKINNING_METHODS)  # the names of kinlab.skinning.SKINNING_METHODS

# The camera every view starts from (and returns to on reset): perspective, CAMERA_FOV degrees
# across the narrower side, looking at the framed sphere from CAMERA_DIRECTION (up CAMERA_UP), far
# enough that the sphere's radius times CAMERA_MARGIN fits.  The browser receives them in
# :func:`camera_state`; nothing else holds a copy.
CAMERA_FOV = 30.0
CAMERA_DIRECTION = (0.55, 0.35, 1.0)
CAMERA_MARGIN = 1.1
CAMERA_UP = (0.0, 1.0, 0.0)
PATH_SAMPLES = 120  # points along each key path


def bone_colors(n: int) -> np.ndarray:
    """(n, 3) RGB in [0, 1]: the palette repeated, one colour per bone or weight column."""
    return BONE_COLORS[np.arange(n) % len(BONE_COLORS)]


def _dense(W: Any) -> np.ndarray:
    return W.toarray() if hasattr(W, "toarray") else as_array(W, "W", (None, None))


def weight_colors(W: ArrayLike) -> np.ndarray:
    """Blended bone colours ``W @ bone_colors(nw)``: (nv, nw) weights -> (nv, 3) RGB in [0, 1]."""
    W = _dense(W)
    return np.clip(W @ bone_colors(W.shape[1]), 0.0, 1.0)


def heat_colors(w: ArrayLike) -> np.ndarray:
    """Heat-map colours for weights in [0, 1]: (nv,) -> (nv, 3), dark blue -> white -> red."""
    stops = np.array(
        [[0.10, 0.15, 0.45], [0.30, 0.55, 0.90], [0.95, 0.95, 0.95], [0.98, 0.60, 0.25], [0.75, 0.05, 0.05]]
    )
    x = np.clip(np.asarray(w, float), 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[:, None]
    return stops[i] * (1 - f) + stops[i + 1] * f


def mesh_colors(coloring: str, W: Any, nv: int, column: int) -> np.ndarray:
    """(nv, 3) RGB in [0, 1] of a mesh coloured by ``coloring`` (one of :data:`COLORINGS`).

    W       (nv, nw) weights (dense or sparse) or None (then every coloring is plain skin)
    column  the weight column whose heat map "heat" shows (-1: a bone without weights, all zero)
    """
    if coloring == "skin" or W is None:
        return np.tile(SKIN, (nv, 1))
    if coloring == "weights":
        return weight_colors(W)
    w = np.zeros(nv) if column < 0 else np.asarray(W[:, column].toarray() if hasattr(W, "toarray") else W[:, column])
    return heat_colors(w.ravel())


def bone_shape() -> tuple[np.ndarray, np.ndarray]:
    """The classic octahedral bone for length 1 along +x: 6 points, 8 triangles.

    The four sides face +y, +z, -y, -z, so their colours show the bone's twist; +y is the side a
    positive bend (about z) swings the tip towards.
    """
    w = 0.09
    P = np.array([[0, 0, 0], [0.12, w, 0], [0.12, 0, w], [0.12, -w, 0], [0.12, 0, -w], [1, 0, 0]], float)
    ring = [1, 2, 3, 4]
    F = [[0, ring[(k + 1) % 4], ring[k]] for k in range(4)] + [[5, ring[k], ring[(k + 1) % 4]] for k in range(4)]
    return P, np.array(F)


def bone_face_colors(weight_index: np.ndarray) -> np.ndarray:
    """(n, 8, 3) face colours of the ``n`` bone pyramids: each bone in the colour of its weight
    column (bones without one: of their own index), the bend side (+y) bright, the other sides
    darker shades."""
    col = np.where(weight_index >= 0, weight_index, np.arange(len(weight_index)))
    base = bone_colors(col.max() + 1)[col]
    shade = np.array([1.0, 0.75, 0.45, 0.65])  # faces between +y/+z, +z/-y, -y/-z, -z/+y
    shade = np.concatenate([shade, shade])
    bright = np.array([1.0, 0.95, 0.55])
    side = base[:, None, :] * shade[None, :, None]
    side[:, [0, 3, 4, 7]] = 0.5 * side[:, [0, 3, 4, 7]] + 0.5 * bright  # the two faces touching +y
    return np.clip(side, 0, 1)


def framing(points: ArrayLike) -> tuple[np.ndarray, float]:
    """Centre (3,) and radius of the sphere the camera frames around ``points`` ((m, 3))."""
    P = np.asarray(points, float).reshape(-1, 3)
    if not len(P):
        P = np.zeros((1, 3))
    center = 0.5 * (P.min(0) + P.max(0))
    return center, max(float(np.linalg.norm(P - center, axis=1).max()), 1e-3)


def camera_state(points: ArrayLike, direction: ArrayLike = CAMERA_DIRECTION) -> dict[str, Any]:
    """The camera that frames ``points`` ((m, 3): bones, mesh, the bones along key paths): what
    both backends start from and reset to, as the browser receives it.

    direction  (3,) from the framed centre towards the camera (any nonzero length)
    returns    {"center": [x, y, z], "radius": r, "fov": degrees, "direction": unit [x, y, z],
               "margin": m, "up": [x, y, z]}; see :func:`camera_position`
    """
    center, radius = framing(points)
    direction = as_array(direction, "direction", (3,))
    if not np.linalg.norm(direction) > 0:
        raise KinlabValueError(f"direction: expected a nonzero (3,) vector towards the camera, got {direction}")
    direction = direction / np.linalg.norm(direction)
    return {
        "center": center.tolist(), "radius": radius, "fov": CAMERA_FOV, "direction": direction.tolist(),
        "margin": CAMERA_MARGIN, "up": list(CAMERA_UP),
    }  # fmt: skip


def camera_position(camera: dict[str, Any], aspect: float) -> np.ndarray:
    """(3,) where the camera of :func:`camera_state` stands for a picture ``aspect`` = width / height
    wide: the framed sphere (radius times margin) fits the narrower of the two fields of view."""
    half = np.arctan(np.tan(np.radians(camera["fov"] / 2)) * min(1.0, aspect))
    distance = camera["margin"] * camera["radius"] / np.sin(half)
    return np.asarray(camera["center"]) + distance * np.asarray(camera["direction"])


def look_state(radius: float) -> dict[str, Any]:
    """The palette as the browser receives it: RGB lists in [0, 1] and the scene's ``radius`` (the
    size of key markers follows it)."""
    return {"background": list(BACKGROUND), "goal": list(GOAL), "effector": list(EFFECTOR), "path": list(PATH),
            "radius": float(radius)}  # fmt: skip


def path_times(animation: Animation) -> np.ndarray:
    """(PATH_SAMPLES,) seconds where key paths are sampled: evenly spaced from the animation's
    start to its end (where the camera frames the bones too, when paths are drawn)."""
    if animation.duration > 0:
        return np.linspace(animation.start, animation.end, PATH_SAMPLES)
    return np.full(PATH_SAMPLES, float(animation.start))


def key_times(animation: Animation) -> np.ndarray:
    """(K,) seconds, increasing: the distinct key times of all bones (where key paths are marked)."""
    return np.array(sorted({t for b in animation.bones for t, _ in animation.keys(b)}), float)


@dataclass(frozen=True)
class Clip:
    """A clip as a view plays it, validated once (:func:`check_clip`), whichever backend draws it.

    T         (F, n, 4, 4) posed transforms of the F frames (what the view shows)
    poses     (F, n, 3) degrees the frames were baked from, or None for a clip of transforms
    fps       frames per second;  start: the time of frame 0, seconds
    captions  F lines shown over the frames, or None
    """

    T: np.ndarray
    poses: np.ndarray | None
    fps: float
    start: float
    captions: tuple[str, ...] | None

    @property
    def n_frames(self) -> int:
        return len(self.T)

    def frame_at(self, time: float) -> int:
        """The frame shown at ``time`` seconds: the nearest, held at both ends."""
        return int(np.clip(round((time - self.start) * self.fps), 0, self.n_frames - 1))


def _is_real(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def check_clip(
    skeleton: Skeleton,
    poses: ArrayLike | None,
    T: ArrayLike | None,
    fps: float,
    start: float = 0.0,
    captions: Sequence[str] | None = None,
) -> Clip:
    """The arguments of a view's ``bake`` as a :class:`Clip`, or a KinlabError naming the field.

    poses  (F, n, 3) degrees, or T (F, n, 4, 4) posed transforms (affine: bottom row 0 0 0 1;
           squash and stretch or a travelling root are fine): exactly one of the two
    """
    n = skeleton.n_bones
    if (poses is None) == (T is None):
        raise KinlabValueError("bake: expected exactly one of poses ((F, n, 3) degrees) and T ((F, n, 4, 4)), got "
                               + ("both" if poses is not None else "neither"))  # fmt: skip
    if poses is not None:
        poses = as_array(poses, "poses", (None, n, 3))
        T = forward_kinematics(skeleton, poses) if len(poses) else np.zeros((0, n, 4, 4))
    else:
        T = as_array(T, "T", (None, n, 4, 4))
        bad = np.argwhere(np.abs(T[..., 3, :] - (0.0, 0.0, 0.0, 1.0)).max(axis=-1) > 1e-9)
        if len(bad):
            f, b = bad[0]
            raise KinlabValueError(f"T[{f}, {b}]: expected an affine transform (bottom row 0 0 0 1), got bottom row "
                                   f"{T[f, b, 3].tolist()}")  # fmt: skip
    if not len(T):
        raise KinlabValueError("bake: expected at least one frame, got 0")
    if not _is_real(fps) or not 0 < fps < np.inf:
        raise KinlabValueError(f"fps: expected frames per second > 0, got {fps!r}")
    if not _is_real(start) or not np.isfinite(start):
        raise KinlabValueError(f"start: expected the time of the first frame in seconds, got {start!r}")
    if captions is not None:
        captions = tuple(str(c) for c in captions)
        if len(captions) != len(T):
            raise KinlabValueError(f"captions: expected one line per frame ({len(T)}), got {len(captions)}")
    return Clip(T, poses, float(fps), float(start), captions)


@runtime_checkable
class View(Protocol):
    """What a 3D view of a rig does, whoever draws it: :class:`~kinlab.notebook.live.LiveView` (the
    browser, three.js) and ``PictureView`` (pictures rendered by :class:`~kinlab.notebook.viz.Scene`
    in the kernel).  The widgets use views only through this protocol.

    Both are made as ``View(rig, *, size=(w, h), mesh=True, skeleton=True, shading="smooth",
    coloring="skin", bone=0, method="lbs", effectors=None, goals=None, paths=(), opacity=None,
    draggable=False)`` (the options of :class:`~kinlab.notebook.viz.Scene`).

    Traits (traitlets, observable and linkable):
    time       seconds: the clip time shown when a clip is baked (set by playback)
    playing    whether the baked clip plays;  loop: whether it starts again at its end
    solved     the ``seq`` of the newest drag request whose pose is shown
    drag       {"goal": k, "position": [x, y, z], "seq": s, "done": bool}: a goal dragged with the
               mouse (never set where goals cannot be dragged)
    draggable  whether goals can be dragged with the mouse
    orbit      the camera as the user turned it: {"position": [x, y, z], "target": [x, y, z],
               "up": [x, y, z]}, {} for the framing camera (:func:`camera_state`); setting it
               turns the view (``link_cameras`` links it between views)
    webgl      False when the view cannot draw (a browser without WebGL 2); the widget then shows
               pictures instead

    Attributes: ``baked`` the :class:`Clip` last baked (None before); ``skel`` the view's own copy
    of the rig's skeleton, posed as shown.
    """

    baked: Clip | None

    time: float
    playing: bool
    loop: bool
    solved: int
    drag: dict
    draggable: bool
    webgl: bool
    orbit: dict

    def update(
        self,
        xzx: ArrayLike | None = None,
        *,
        T: np.ndarray | None = None,
        goals: ArrayLike | None = None,
        coloring: str | None = None,
        bone: int | None = None,
        method: str | None = None,
        animation: Animation | None = None,
        weights: Any = None,
        solved: int | None = None,
    ) -> None:
        """Pose the view ((n, 3) degrees, or T (n, 4, 4)) and change what it shows; every argument
        is optional.  ``solved``: the drag request this pose answers (:attr:`solved` once shown)."""

    def bake(
        self,
        poses: ArrayLike | None = None,
        fps: float = 60.0,
        start: float = 0.0,
        captions: Sequence[str] | None = None,
        *,
        T: ArrayLike | None = None,
    ) -> None:
        """Show a clip of (F, n, 3) poses, or of (F, n, 4, 4) posed transforms ``T``, at ``fps``
        from ``start`` seconds, at :attr:`time` (:func:`check_clip` says what is accepted)."""

    def play(self, from_start: bool = True) -> None:
        """Play the baked clip (once unless :attr:`loop`)."""

    def link_clip(self, time: Any, play: Any) -> None:
        """Link a time slider's ``value`` to :attr:`time` and a toggle's ``value`` to :attr:`playing`."""

    def link_pose_sliders(self, sliders: Sequence[Any], slots: Sequence[tuple[int, int]]) -> None:
        """Slider ``k`` sets angle ``slots[k] = (bone, axis)`` of the shown pose and the view redraws;
        call again to drive other angles.  The kernel learns the values as sliders report them."""

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until the newest state is drawn or sent (for scripts and tests); False on timeout."""

    def observe(self, handler: Callable[[dict], None], names: Any = ...) -> None:
        """traitlets' observe."""

    def close(self) -> None:
        """Free the view (and its render thread or browser model)."""


def outward_faces(V: np.ndarray, F: np.ndarray) -> np.ndarray | None:
    """The faces of a closed mesh wound consistently, counter-clockwise seen from outside (so a
    renderer may skip back faces); None when the mesh is not closed (some edge is not shared by
    exactly two faces), where back faces must be drawn.

    V  (nv, 3) positions; F  (nf, 3) triangle vertex indices
    returns  (nf, 3) the same triangles, some with two corners swapped
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, connected_components

    nf = len(F)
    directed = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # edge e of face e // 3
    key = np.sort(directed, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    k = key[order]
    if nf == 0 or len(k) % 2 or not (k[0::2] == k[1::2]).all() or (len(k) > 2 and (k[2::2] == k[1:-1:2]).all(1).any()):
        return None
    a, b = order[0::2], order[1::2]  # the two sides of each edge
    fa, fb = a // 3, b // 3
    # the two faces agree when they run through their shared edge in opposite directions
    flip = (directed[a] == directed[b]).all(axis=1).astype(np.int8)
    G = coo_matrix((np.r_[flip, flip] + 1, (np.r_[fa, fb], np.r_[fb, fa])), shape=(nf, nf)).tocsr()
    n_parts, part = connected_components(G, directed=False)
    pred = np.arange(nf)
    for p in range(n_parts):
        root = int(np.argmax(part == p))
        seen, pr = breadth_first_order(G, root, directed=False, return_predecessors=True)
        pred[seen[1:]] = pr[seen[1:]]
    # parity of flips along each face's tree path to its root, by pointer jumping
    acc = np.where(pred == np.arange(nf), 0, np.asarray(G[np.arange(nf), pred]).ravel() - 1).astype(np.int8)
    while (pred != pred[pred]).any():
        acc ^= acc[pred]
        pred = pred[pred]
    out = F.copy()
    out[acc == 1] = out[acc == 1][:, [0, 2, 1]]
    P = V[out]
    volume = np.bincount(part, weights=np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])), minlength=n_parts)
    inward = volume[part] < 0
    out[inward] = out[inward][:, [0, 2, 1]]
    return out
