"""A live 3D view of a rig that draws in the browser (three.js, WebGL 2) as an anywidget.

The rest mesh, its faces, skinning influences, the rest transforms and the parents go to the
browser once; each pose sends only its angles, ``(n, 3)`` degrees, and the browser computes the
bone matrices itself (forward kinematics as :func:`forward_kinematics`, ``js/src/fk.js``), or
the bone matrices themselves (``T`` given to :meth:`LiveView.update`).  The GPU skins (linear
blend or dual quaternion).  Sliders linked with :meth:`LiveView.link_pose_sliders` pose the view
in the browser, without a round trip to the kernel.  A baked clip (bone matrices at a frame
rate) plays in the browser at the display rate.  Goals can be dragged with the mouse; the drags
come back as :attr:`LiveView.drag`.

three.js is bundled with the package (``static/live.js``, built from ``js/`` in the repository);
nothing is fetched from the network.  The bundle travels once per kernel, in one shared runtime
widget; each view carries only a small loader, so a notebook saved with its widget state does not
grow by the bundle per view.  No pyvista or VTK is imported here.
"""

from __future__ import annotations

import copy
import hashlib
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import anywidget
import ipywidgets
import numpy as np
import traitlets as t
from numpy.typing import ArrayLike

from .._validate import as_array, as_index_array
from ..animation import Animation
from ..errors import KinlabTypeError, KinlabValueError
from ..kinematics import forward_kinematics
from ..rig import Rig
from ..skeleton import Skeleton
from .look import (
    CAMERA_DIRECTION,
    COLORINGS,
    PATH_SAMPLES,
    SKINNING_METHODS,
    Clip,
    bone_face_colors,
    bone_shape,
    camera_state,
    check_clip,
    key_times,
    look_state,
    mesh_colors,
    outward_faces,
    path_times,
    vertex_normals,
)

__all__ = ["MAX_INFLUENCES", "LiveView", "column_major", "skin_influences"]

STATIC = Path(__file__).parent / "static"
MAX_INFLUENCES = 24  # bones per vertex the shader blends (six groups of four attributes)


class _Runtime(ipywidgets.Widget):
    """A model-only widget holding the three.js bundle; one per kernel, shared by every view."""

    code = t.Unicode().tag(sync=True)


_RUNTIME: list[_Runtime] = []
_RUNTIME_LOCK = threading.Lock()


def _runtime() -> _Runtime:
    with _RUNTIME_LOCK:
        if not _RUNTIME or _RUNTIME[0].comm is None:  # closed (ipywidgets.Widget.close_all): a new one
            _RUNTIME[:] = [_Runtime(code=(STATIC / "live.js").read_text(encoding="utf-8"))]
        return _RUNTIME[0]


def column_major(T: np.ndarray) -> bytes:
    """Bone matrices for the browser: (..., 4, 4) -> bytes of (..., 16) float32, column-major."""
    return np.ascontiguousarray(np.swapaxes(T, -1, -2), dtype=np.float32).tobytes()


def skin_influences(W: Any, weight_index: np.ndarray, cap: int = MAX_INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex (bone, weight) pairs for the GPU: the nonzero weights of each row, largest first.

    W             (nv, nw) weights (dense or sparse), used as given (negative ones too)
    weight_index  (n,) the weight column of each bone (-1: none); columns no bone uses are left
                  out (their transform is zero in linear blend skinning)
    returns       bones (nv, k) uint16 and weights (nv, k) float32, k a multiple of 4 (at least
                  4) and at most ``cap``; unused slots have weight 0.  Slot 0 holds the vertex's
                  most weighted bone (the sign pivot of dual quaternion skinning).  A vertex with
                  more than ``cap`` nonzero weights keeps its ``cap`` largest.
    """
    W = W.toarray() if hasattr(W, "toarray") else np.asarray(W, float)
    bone_of_column = np.full(W.shape[1], -1)
    has = weight_index >= 0
    bone_of_column[weight_index[has]] = np.flatnonzero(has)
    usable = (W != 0) & (bone_of_column >= 0)[None, :]
    k = int(min(max(-(-int(usable.sum(axis=1).max(initial=1)) // 4) * 4, 4), cap))
    order = np.argsort(np.where(usable, -W, np.inf), axis=1, kind="stable")[:, :k]
    keep = np.take_along_axis(usable, order, axis=1)
    bones = np.zeros((len(W), k), np.uint16)  # k may exceed the number of columns: padded
    weights = np.zeros((len(W), k), np.float32)
    m = order.shape[1]
    weights[:, :m] = np.where(keep, np.take_along_axis(W, order, axis=1), 0.0)
    bones[:, :m] = np.where(keep, bone_of_column[order], 0)
    return bones, weights


def _f32(a: ArrayLike) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float32).tobytes()


def _f64(a: ArrayLike) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def _bytes_from_json(value: Any, widget: ipywidgets.Widget) -> bytes:
    """A binary buffer from the browser (a memoryview) as the bytes a ``Bytes`` trait holds."""
    return bytes(value)


def _bone_ends(skel: Skeleton, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posed tails and tips, each (..., n, 3), read from posed transforms T (..., n, 4, 4) that the
    view computed itself (so not validated again): ``T[i] · rest_T[i]`` applied to the canonical
    tail (the origin) and tip ``(length, 0, 0)``."""
    M = T @ skel.rest_T
    tails = M[..., :3, 3]
    return tails, tails + M[..., :3, 0] * skel.length[:, None]


class LiveView(anywidget.AnyWidget):
    """A rig drawn live in the browser: orbit (left drag), pan (right drag), zoom (wheel), reset (⟲).

    rig        the rig to draw (its skeleton is not modified)
    mesh       draw the skinned mesh (when the rig has one)
    skeleton   draw the bones as pyramids (coloured per bone, bright on the +y bend side) and joints
    shading    "smooth" or "flat" mesh shading
    coloring   "skin", "weights" (blended bone colours) or "heat" (one bone's weights, see ``bone``)
    method     "lbs" or "dqs" skinning (both on the GPU)
    effectors  bone indices whose tips are end effectors (default ``rig.ik_bones``)
    goals      (k, 3) goal positions, one per effector, joined to them by lines; None for none
    paths      bone indices whose tip paths over the animation are drawn (keys marked)
    size       (width, height) pixels at most; the view scales down to the width available
    draggable  goals can be dragged with the mouse (the browser reports drags in :attr:`drag`)

    :attr:`pose` holds the angles shown, ``(n, 3)`` float64 degrees as bytes (:attr:`xzx` as an
    array): the kernel sets it with :meth:`update`, and sliders linked by
    :meth:`link_pose_sliders` change it in the browser, which reports it back.  The element carries
    ``data-kinlab-frame``, a counter bumped each time a new pose is drawn.

    :attr:`orbit` is the camera as turned (see :class:`~kinlab.notebook.look.View`): the browser
    writes it while the user turns the view (at most 20 times a second, and when the drag ends) and
    clears it on reset; setting it turns the view (:func:`~kinlab.notebook.widgets.link_cameras`).
    """

    _esm = (STATIC / "loader.js").read_text(encoding="utf-8")
    _runtime = t.Instance(_Runtime).tag(sync=True, **ipywidgets.widget_serialization)
    _bundle_hash = t.Unicode().tag(sync=True)
    view_id = t.Unicode().tag(sync=True)  # the model id, on the element as data-kinlab-id (tests find views by it)
    size = t.List(t.Int(), [800, 600]).tag(sync=True)
    look = t.Dict().tag(sync=True)
    mesh = t.Dict().tag(sync=True)
    skeleton = t.Dict().tag(sync=True)
    camera = t.Dict().tag(sync=True)
    orbit = t.Dict().tag(sync=True)  # the camera as turned {"position", "target", "up"}: see look.View
    pose = t.Bytes().tag(sync=True, echo_update=False, from_json=_bytes_from_json)  # (n, 3) float64 angles, degrees
    pose_links = t.List().tag(sync=True, **ipywidgets.widget_serialization)  # [[slider, bone, axis], ...]
    matrices = t.Bytes().tag(sync=True)  # (n, 16) float32 transforms that are not FK of `pose`; b"" when they are
    pose_id = t.Int(0).tag(sync=True)  # bumped with each pose the kernel sends
    method = t.Unicode("lbs").tag(sync=True)
    colors = t.Bytes().tag(sync=True)
    effectors = t.List(t.Int()).tag(sync=True)
    goals = t.Bytes().tag(sync=True)
    draggable = t.Bool(False).tag(sync=True)
    drag = t.Dict().tag(sync=True, echo_update=False)
    solved = t.Int(0).tag(sync=True)
    paths = t.Dict().tag(sync=True)
    clip = t.Dict().tag(sync=True)
    source = t.Unicode("pose").tag(sync=True)
    time = t.Float(0.0).tag(sync=True, echo_update=False)
    playing = t.Bool(False).tag(sync=True)
    loop = t.Bool(True).tag(sync=True)
    webgl = t.Bool(True).tag(sync=True, echo_update=False)
    antialias = t.Bool(False).tag(sync=True)  # MSAA: smoother edges, several times the cost in software WebGL

    def __init__(
        self,
        rig: Rig,
        *,
        mesh: bool = True,
        skeleton: bool = True,
        shading: str = "smooth",
        coloring: str = "skin",
        bone: int = 0,
        method: str = "lbs",
        effectors: Sequence[int] | None = None,
        goals: ArrayLike | None = None,
        paths: Sequence[int] = (),
        size: tuple[int, int] = (800, 600),
        opacity: float | None = None,
        draggable: bool = False,
    ) -> None:
        if not isinstance(rig, Rig):
            raise KinlabTypeError(f"rig: expected a kinlab.Rig, got {type(rig).__name__}")
        if shading not in ("smooth", "flat"):
            raise KinlabValueError(f"shading: expected 'smooth' or 'flat', got {shading!r}")
        runtime = _runtime()
        super().__init__(_runtime=runtime, _bundle_hash=hashlib.sha256(runtime.code.encode()).hexdigest()[:16])
        self.rig = rig
        self.skel = rig.skeleton.copy()  # validated once, by the Skeleton; the view's own pose
        n = self.skel.n_bones
        self._lock = threading.RLock()  # updates come from comm threads and solver threads alike
        self._effectors = as_index_array(rig.ik_bones if effectors is None else effectors, "effectors", n)
        self._paths = as_index_array(list(paths), "paths", n)
        self._links: list[tuple[ipywidgets.Widget, int, int]] = []
        self.baked: Clip | None = None  # the clip last baked
        self._coloring, self._bone = "skin", 0
        self._shading, self._opacity = shading, 1.0 if opacity is None else float(opacity)
        self._has_mesh = mesh and rig.vertices is not None and rig.faces is not None
        if self._has_mesh:  # a closed mesh wound outwards lets the browser skip back faces (half the pixels)
            outward = outward_faces(rig.vertices, rig.faces)
            self._closed = outward is not None
            self._faces = outward if self._closed else rig.faces
            self._rest_normals = vertex_normals(rig.vertices, self._faces)
        self.observe(self._on_browser_pose, "pose")
        with self.hold_sync():
            self.view_id = self.model_id
            self.size = [int(size[0]), int(size[1])]
            self.draggable = bool(draggable)
            self.effectors = self._effectors.tolist()
            self.skeleton = self._skeleton_state(skeleton)
            if self._has_mesh:
                self.mesh = self._mesh_state(rig.weights)
            T = forward_kinematics(self.skel)  # the one FK of the first pose: framing and what is shown
            anim = rig.animation
            Ta = self._set_paths(anim) if len(self._paths) and anim is not None and anim.n_keys else None
            self.camera = self._frame(T, Ta)
            self.look = look_state(self.camera["radius"])
            self._send_pose(self.skel.xzx)
            self.update(goals=goals, coloring=coloring, bone=bone, method=method)

    # -- state sent once ----------------------------------------------------------------------

    def _skeleton_state(self, draw_bones: bool) -> dict[str, Any]:
        skel, n = self.skel, self.skel.n_bones
        state: dict[str, Any] = {
            "n_bones": n,
            "parents": np.ascontiguousarray(skel.parent, dtype=np.int32).tobytes(),
            "rest": _f64(np.swapaxes(skel.rest_T, -1, -2)),  # (n, 16) column-major, as the browser's FK takes them
            "rest_inverse": _f64(np.swapaxes(np.linalg.inv(skel.rest_T), -1, -2)),
            "lengths": _f64(skel.length),
        }
        if draw_bones:
            P, F = bone_shape()
            P = np.concatenate([P * skel.length[:, None, None], np.ones((n, 6, 1))], axis=-1)  # (n, 6, 4)
            P = np.einsum("nij,nkj->nki", skel.rest_T, P)[..., :3]  # in rest space, posed by T[i]
            state["bone_positions"] = _f32(P[:, F].reshape(-1, 3))  # (n * 8 faces * 3 corners, 3)
            face = np.repeat(bone_face_colors(skel.weight_index), 3, axis=1)  # (n, 24, 3)
            state["bone_colors"] = (face.reshape(-1, 3) * 255).astype(np.uint8).tobytes()
            state["bone_of_vertex"] = np.repeat(np.arange(n, dtype=np.uint16), 24).tobytes()
        return state

    def _mesh_state(self, W: Any) -> dict[str, Any]:
        rig = self.rig
        nv = len(rig.vertices)
        if W is None:  # no weights: the mesh stays at rest (the browser's bone n is the identity)
            bones, weights = np.zeros((nv, 4), np.uint16), np.zeros((nv, 4), np.float32)
            bones[:, 0], weights[:, 0] = self.skel.n_bones, 1.0
        else:
            bones, weights = skin_influences(W, self.skel.weight_index)
        return {
            "positions": _f32(rig.vertices),
            "normals": _f32(self._rest_normals),
            "faces": np.ascontiguousarray(self._faces, dtype=np.uint32).tobytes(),
            "closed": self._closed,
            "influences": int(bones.shape[1]),
            "influence_bones": bones.tobytes(),
            "influence_weights": weights.tobytes(),
            "shading": self._shading,
            "opacity": self._opacity,
        }

    def _frame(self, T: np.ndarray, T_paths: np.ndarray | None) -> dict[str, Any]:
        """Camera framing of the bones posed by T (n, 4, 4), the rest mesh and, with paths, the
        animation's reach (T_paths: (m, n, 4, 4), the paths' samples)."""
        pts = [np.vstack(_bone_ends(self.skel, T))]
        if self._has_mesh:
            pts.append(self.rig.vertices)
        if T_paths is not None:
            pts += [np.vstack(_bone_ends(self.skel, T_paths)).reshape(-1, 3)]
        return camera_state(np.vstack(pts))

    @t.validate("orbit")
    def _check_orbit(self, proposal: t.Bunch) -> dict[str, list[float]]:
        # the browser turns the camera to what it is given: a camera it cannot stand is refused here
        orbit = dict(proposal["value"])
        if not orbit:
            return orbit
        if sorted(orbit) != ["position", "target", "up"]:
            raise KinlabValueError(f"orbit: expected {{}} or keys 'position', 'target' and 'up', got {sorted(orbit)}")
        position, target, up = (as_array(orbit[k], f"orbit[{k!r}]", (3,)) for k in ("position", "target", "up"))
        if not np.linalg.norm(up) > 0 or not np.linalg.norm(position - target) > 0:
            raise KinlabValueError("orbit: expected a nonzero 'up' and a 'position' apart from the 'target'")
        return {"position": position.tolist(), "target": target.tolist(), "up": up.tolist()}

    # -- updates ------------------------------------------------------------------------------

    @property
    def xzx(self) -> np.ndarray:
        """(n, 3) the angles shown (degrees), as the kernel last heard of them: a copy."""
        with self._lock:
            return self.skel.xzx.copy()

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
        """Pose the view and change what is shown; every argument is optional (as ``Scene.update``).

        xzx        (n, 3) pose angles, degrees: the browser computes the bone matrices.  A pose
                   the browser already shows (the sliders linked by :meth:`link_pose_sliders`
                   put it there) is not sent again.
        T          (n, 4, 4) posed transforms instead, sent as they are (``xzx`` then only
                   records the pose in the kernel)
        goals      (k, 3) goal positions of the effectors
        coloring   "skin", "weights" or "heat";  bone: the bone whose heat map is shown
        method     "lbs" or "dqs"
        animation  an :class:`~kinlab.Animation` whose tip paths (``paths`` bones) are drawn
        weights    (nv, nw) new skinning weights (dense or sparse) for the mesh
        solved     the drag request (:attr:`drag` ``seq``) this pose answers
        """
        n = self.skel.n_bones
        with self._lock, self.hold_sync():
            if method is not None:
                if method not in SKINNING_METHODS:
                    raise KinlabValueError(f"method: expected one of {SKINNING_METHODS}, got {method!r}")
                self.method = method
            if xzx is not None:
                a = as_array(xzx, "xzx", (n, 3))
                self.skel.xzx = a
                if T is None and (self.matrices or not np.array_equal(a, self._in_browser())):
                    self._send_pose(a)
            if T is not None:
                self.matrices = column_major(as_array(T, "T", (n, 4, 4)))
                self.pose_id += 1
                self.source = "pose"
            if goals is not None:
                self.goals = _f32(as_array(goals, "goals", (len(self._effectors), 3)))
            if weights is not None and self._has_mesh:
                self.rig = _with_weights(self.rig, weights)
                self.mesh = self._mesh_state(weights)
                coloring = self._coloring if coloring is None else coloring
            if coloring is not None or bone is not None:
                self._color(self._coloring if coloring is None else coloring, self._bone if bone is None else bone)
            if animation is not None and len(self._paths):
                self._set_paths(animation)
            if solved is not None:
                self.solved = int(solved)

    def _send_pose(self, a: np.ndarray) -> None:
        """Send angles a (n, 3) validated: the browser shows their FK (with the lock held)."""
        self.pose = _f64(a)
        self.matrices = b""
        self.pose_id += 1
        self.source = "pose"

    def _in_browser(self) -> np.ndarray:
        """(n, 3) the angles the browser shows or is about to: the last pose it has, with the
        linked sliders' values (which reach the browser by themselves) in their slots."""
        a = np.frombuffer(self.pose, np.float64).reshape(-1, 3).copy()
        for slider, b, k in self._links:
            a[b, k] = slider.value
        return a

    def link_pose_sliders(self, sliders: Sequence[ipywidgets.Widget], slots: Sequence[tuple[int, int]]) -> None:
        """Let sliders pose the view in the browser, as :func:`ipywidgets.jslink` links values:
        slider ``j`` sets angle ``slots[j] = (bone, axis)`` (axis 0, 1, 2: θ1, θ2, θ3, degrees)
        as it moves, the view draws without asking the kernel, and the kernel hears of the angle
        afterwards (:attr:`xzx`, :attr:`pose`).  A call replaces the links made before (none:
        ``link_pose_sliders([], [])``).

        Link a slider to its new angle before moving it there: a value set while the slider is
        linked poses that angle, in the kernel and in the browser.

        sliders  ipywidgets with a float ``value`` (FloatSlider, FloatText, ...)
        slots    one (bone, axis) per slider
        """
        sliders, slots = list(sliders), [tuple(s) for s in slots]
        if len(sliders) != len(slots):
            raise KinlabValueError(f"slots: expected one (bone, axis) per slider ({len(sliders)}), got {len(slots)}")
        for j, s in enumerate(sliders):
            if not isinstance(s, ipywidgets.Widget) or not isinstance(s.traits().get("value"), t.Float):
                raise KinlabTypeError(f"sliders[{j}]: expected an ipywidgets widget with a float value, got {s!r}")
        n = self.skel.n_bones
        for j, slot in enumerate(slots):
            if len(slot) != 2 or not all(isinstance(v, (int, np.integer)) for v in slot):
                raise KinlabTypeError(f"slots[{j}]: expected a (bone, axis) pair of ints, got {slot!r}")
            if not (0 <= slot[0] < n and 0 <= slot[1] < 3):
                raise KinlabValueError(f"slots[{j}]: expected a bone in [0, {n}) and an axis in [0, 3), got {slot}")
        with self._lock:
            for slider, _, _ in self._links:
                slider.unobserve(self._on_linked_slider, "value")
            self._links = [(s, int(b), int(k)) for s, (b, k) in zip(sliders, slots, strict=True)]
            for slider in sliders:
                slider.observe(self._on_linked_slider, "value")
            self.pose_links = [[s, b, k] for s, b, k in self._links]

    def _on_linked_slider(self, change: dict[str, Any]) -> None:
        # the kernel's copy of the pose follows the slider (the browser moved it, or the kernel did)
        with self._lock:
            for slider, b, k in self._links:
                if slider is change["owner"]:
                    self.skel.xzx[b, k] = float(change["new"])

    def _on_browser_pose(self, change: dict[str, Any]) -> None:
        a = np.frombuffer(change["new"], np.float64)
        if a.size == self.skel.xzx.size:  # the browser's pose, after its linked sliders moved
            with self._lock:
                self.skel.xzx = a.reshape(-1, 3)

    def _color(self, coloring: str, bone: int) -> None:
        if coloring not in COLORINGS:
            raise KinlabValueError(f"coloring: expected one of {COLORINGS}, got {coloring!r}")
        if not 0 <= int(bone) < self.skel.n_bones:
            raise KinlabValueError(f"bone: expected an index in [0, {self.skel.n_bones}), got {bone}")
        if (coloring, int(bone)) == (self._coloring, self._bone) and self.colors:
            return  # colours are sent once per choice
        self._coloring, self._bone = coloring, int(bone)
        if self._has_mesh:
            rgb = mesh_colors(coloring, self.rig.weights, len(self.rig.vertices), int(self.skel.weight_index[bone]))
            self.colors = (rgb * 255).astype(np.uint8).tobytes()

    def _set_paths(self, animation: Animation) -> np.ndarray:
        """Send the tip paths of ``animation`` (with its keys marked); returns the FK of its
        samples, (m, n, 4, 4)."""
        m = PATH_SAMPLES
        T = forward_kinematics(self.skel, animation.sample(path_times(animation)))
        P = _bone_ends(self.skel, T)[1][:, self._paths]  # (m, k, 3)
        key_t = key_times(animation)
        keys = np.zeros((0, 3))
        if len(key_t):
            Tk = forward_kinematics(self.skel, animation.sample(key_t))
            keys = _bone_ends(self.skel, Tk)[1][:, self._paths].reshape(-1, 3)
        self.paths = {"points": _f32(np.swapaxes(P, 0, 1).reshape(-1, 3)), "samples": m, "keys": _f32(keys)}
        return T

    def bake(
        self,
        poses: ArrayLike | None = None,
        fps: float = 60.0,
        start: float = 0.0,
        captions: Sequence[str] | None = None,
        *,
        T: ArrayLike | None = None,
    ) -> None:
        """Send a clip that the browser plays at the display rate (:attr:`playing`, :attr:`time`,
        :attr:`loop`, :meth:`link_clip`) and shows at :attr:`time` when paused; kept in :attr:`baked`.

        poses     (F, n, 3) angles, degrees, one pose per frame (sent as their forward kinematics)
        T         (F, n, 4, 4) posed transforms instead, sent as they are: for what angles cannot
                  say, such as a root that travels (:func:`~kinlab.posed_transforms` of a mocap
                  clip) or squash and stretch.  Give exactly one of ``poses`` and ``T``.
        fps       frames per second (> 0);  start: the time of frame 0, seconds
        captions  F lines, one per frame, shown over the view
        """
        clip = check_clip(self.skel, poses, T, fps, start, captions)
        state = {"matrices": column_major(clip.T), "n_frames": clip.n_frames, "fps": clip.fps, "start": clip.start}
        if clip.captions is not None:
            state["captions"] = list(clip.captions)
        with self._lock, self.hold_sync():
            self.baked = clip
            self.clip = state
            self.source = "clip"

    def bake_animation(self, animation: Animation, fps: float = 60.0) -> None:
        """Bake ``animation`` from its start to its end at ``fps`` (see :meth:`bake`)."""
        n = max(round(animation.duration * fps) + 1, 1)
        self.bake(animation.sample(animation.start + np.arange(n) / fps), fps, animation.start)

    def frame(self, points: ArrayLike | None = None, *, direction: ArrayLike = CAMERA_DIRECTION) -> None:
        """Aim the framing camera (the one ⟲ returns to) at ``points`` and show it: a camera the
        user turned is let go (:attr:`orbit` is cleared).

        points     (m, 3) what must be in view; None: the bones over every frame of the clip last
                   baked (the pose shown when none is) and the rest mesh
        direction  (3,) from the framed centre towards the camera (default
                   :data:`~kinlab.notebook.look.CAMERA_DIRECTION`)
        """
        if points is None:
            T = forward_kinematics(self.skel)[None] if self.baked is None else self.baked.T
            pts = [np.vstack(_bone_ends(self.skel, T)).reshape(-1, 3)]
            if self._has_mesh:
                pts.append(self.rig.vertices)
            points = np.vstack(pts)
        points = as_array(points, "points", (None, 3))
        camera = camera_state(points, direction)
        with self._lock, self.hold_sync():
            self.orbit = {}
            self.camera = camera
            self.look = look_state(camera["radius"])

    def play(self, from_start: bool = True) -> None:
        """Play the baked clip in the browser (once, unless :attr:`loop`)."""
        with self._lock, self.hold_sync():
            if from_start:
                self.time = float(self.clip.get("start", 0.0))
            self.source = "clip"
            self.playing = True

    def link_clip(self, time: ipywidgets.Widget, play: ipywidgets.Widget) -> None:
        """Link ``time.value`` to :attr:`time` and ``play.value`` to :attr:`playing` in the browser
        (the browser plays and scrubs the baked clip without the kernel)."""
        self._clip_links = [ipywidgets.jslink((time, "value"), (self, "time")),
                            ipywidgets.jslink((play, "value"), (self, "playing"))]  # fmt: skip

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until an update that another thread is making has been sent (the browser draws
        each one as it arrives); False when that takes longer than ``timeout`` seconds."""
        if not self._lock.acquire(timeout=timeout):
            return False
        self._lock.release()
        return True


def _with_weights(rig: Rig, weights: Any) -> Rig:
    """A shallow copy of ``rig`` with other weights: the caller's rig keeps its own."""
    rig = copy.copy(rig)
    rig.weights = weights
    return rig
