"""Notebook widgets (ipywidgets 8) that pose, animate and inspect rigs with a live 3D view.

Each 3D view is a :class:`~kinlab.notebook.viz.Scene` owned by a :class:`RenderThread`: VTK may only draw
on the thread that made its OpenGL context, while widget callbacks can arrive on any thread (in
JupyterLab 4.6 with ipykernel 7, comms may run on a subshell thread).  Callbacks only post the
newest state to the render thread's mailbox; the render thread draws the newest state it finds
and sends the picture to an ``ipywidgets.Image``, so fast slider moves never queue stale frames.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Callable
from typing import Any

import ipywidgets as W
import numpy as np

from ..animation import INTERPOLATIONS, Animation
from ..errors import KinlabError
from ..ik.solver import solve_ik
from ..ik.textbook import end_effectors_objective_and_gradient, projected_gradient_descent
from ..kinematics import tips
from ..rig import Rig
from ..weights import automatic_weights
from .viz import Scene, import_pyvista, own_by_cell

__all__ = ["IKWidget", "PoseWidget", "RenderThread", "TimelineWidget", "WeightsWidget"]

_LABELS = {"linear": "linear", "catmull_rom": "Catmull-Rom", "tcb": "TCB"}


class RenderThread:
    """A thread that owns one Scene and draws the newest state posted to it.

    make_scene  called on the render thread to build the Scene
    on_frame    called on the render thread with each encoded picture (bytes)
    on_error    called with a message when an update fails (the thread keeps running)
    """

    def __init__(
        self,
        make_scene: Callable[[], Scene],
        on_frame: Callable[[bytes], None],
        on_error: Callable[[str], None] | None = None,
        fmt: str = "jpeg",
    ) -> None:
        self._cond = threading.Condition()
        self._pending: dict[str, Any] = {}
        self._posted = 0.0  # perf_counter time of the newest post not yet drawn
        self._has_pending = False
        self._busy = True  # building the scene and drawing the first frame
        self._stop = False
        self._on_frame, self._on_error, self._fmt = on_frame, on_error, fmt
        self.frames = 0
        self.latencies: list[float] = []  # seconds from the newest post to its frame being sent
        self.scene: Scene | None = None
        self._thread = threading.Thread(target=self._run, args=(make_scene,), name="kinlab-render", daemon=True)
        self._thread.start()

    def post(self, **state: Any) -> None:
        """Ask for a frame with ``state`` (keyword arguments of :meth:`Scene.update`); never blocks.

        Posts that arrive while a frame is being drawn are merged, newest value per key.  A
        ``compute`` entry is a function run on the render thread before drawing whose returned
        dict joins the state: slow work (an IK solve) is coalesced like the frames it feeds.  An
        ``after`` entry runs once the picture is sent (secondary views, such as plots).
        """
        with self._cond:
            self._pending.update(state)
            self._posted = time.perf_counter()
            self._has_pending = True
            self._cond.notify_all()

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until every posted state is drawn; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (self._has_pending or self._busy) and not self._stop:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout: float = 10.0) -> None:
        """Stop the thread; it closes its Scene (and OpenGL context) on the way out."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self, make_scene: Callable[[], Scene]) -> None:
        try:
            self.scene = make_scene()
            self._draw({}, time.perf_counter())
        except Exception as exc:  # the widget shows it; a dead thread would only hang the view
            self._report(exc)
        with self._cond:
            self._busy = False
            self._cond.notify_all()
        try:
            while self.scene is not None:
                with self._cond:
                    while not self._has_pending and not self._stop:
                        self._cond.wait()
                    if self._stop:
                        break
                    state, posted = self._pending, self._posted
                    self._pending, self._has_pending, self._busy = {}, False, True
                try:
                    self._draw(state, posted)
                except Exception as exc:
                    self._report(exc)
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
        finally:
            if self.scene is not None:
                self.scene.close()
            with self._cond:
                self._stop = True
                self._cond.notify_all()

    def _draw(self, state: dict[str, Any], posted: float) -> None:
        compute, after = state.pop("compute", None), state.pop("after", None)
        if compute is not None:
            state.update(compute())
        self.scene.update(**state)
        self._on_frame(self.scene.encode(self._fmt))
        self.frames += 1
        self.latencies.append(time.perf_counter() - posted)
        if after is not None:
            after()

    def _report(self, exc: Exception) -> None:
        if self._on_error is not None:
            self._on_error(f"{type(exc).__name__}: {exc}")


class _RigView(W.VBox):
    """Base of the widgets: a rig, a 3D image fed by a RenderThread, a status line."""

    def __init__(self, rig: Rig, size: tuple[int, int], scene_options: dict[str, Any]) -> None:
        if not isinstance(rig, Rig):
            raise KinlabError(f"rig: expected a kinlab.Rig, got {type(rig).__name__}")
        self.rig = rig
        self.status = W.HTML("")
        import_pyvista()  # import it here, before any render thread needs it
        self._views: list[tuple[W.Image, RenderThread]] = []
        self.image, self.renderer = self._add_view(size, scene_options)
        super().__init__()
        self.add_class("kinlab-widget")  # the browser test finds widgets, views and drive sliders by class
        own_by_cell(self)

    def _add_view(self, size: tuple[int, int], scene_options: dict[str, Any]) -> tuple[W.Image, RenderThread]:
        """A 3D picture and the render thread that feeds it."""
        image = W.Image(format="jpeg", width=size[0], height=size[1], layout=W.Layout(border="1px solid #ddd"))
        image.add_class("kinlab-view")
        rig = self.rig

        def show(data: bytes) -> None:
            image.value = data

        renderer = RenderThread(
            lambda: Scene(rig, window_size=size, cell_owned=False, **scene_options), show, self._set_error
        )
        self._views.append((image, renderer))
        return image, renderer

    def _post(self, **state: Any) -> None:
        """The same state to every view."""
        for _, renderer in self._views:
            renderer.post(**state)

    def _set_error(self, message: str) -> None:
        self.status.value = f"<span class='kinlab-error' style='color:#b00'>{message}</span>"

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until every view shows the newest state (for scripts and tests)."""
        return all(renderer.wait(timeout) for _, renderer in self._views)

    def close(self) -> None:
        for _, renderer in self._views:
            renderer.close()
        super().close()


def _angle_slider(label: str) -> W.FloatSlider:
    return W.FloatSlider(
        description=label,
        min=-180,
        max=180,
        step=1,
        readout_format=".0f",
        continuous_update=True,
        layout=W.Layout(width="360px"),
    )


def _limited(slider: W.FloatSlider, lo: float, hi: float, value: float) -> None:
    """Set a slider's range to a joint limit (clipped to ±180 degrees) and its value inside it."""
    lo, hi = max(float(lo), -180.0), min(float(hi), 180.0)
    slider.min, slider.max = -180.0, 180.0  # widen first so that min <= max holds at every step
    slider.value = float(np.clip(value, lo, hi))
    slider.min, slider.max = lo, hi if hi > lo else lo + 1e-9
    slider.disabled = bool(hi <= lo)


class PoseWidget(_RigView):
    """Pose a rig by hand: a bone picker, its three Euler angles (degrees, within the joint
    limits), reset, LBS/DQS, and a live view of skeleton and skinned mesh.

    ``pose`` is the current (n, 3) pose.
    """

    def __init__(self, rig: Rig, *, size: tuple[int, int] = (800, 600), **scene_options: Any) -> None:
        super().__init__(rig, size, scene_options)
        skel = rig.skeleton
        self.pose = skel.xzx.copy()
        free = skel.xzx_max > skel.xzx_min  # (n, 3) angles that may move
        first = int(np.flatnonzero(free.any(axis=1))[0]) if free.any() else 0
        self.bone = W.Dropdown(description="bone", options=[(nm, i) for i, nm in enumerate(skel.names)], value=first)
        self.sliders = [_angle_slider(s) for s in ("θ1 twist", "θ2 bend", "θ3 twist")]
        self.sliders[int(np.argmax(free[first]))].add_class("kinlab-drive")
        self.method = W.ToggleButtons(options=[("LBS", "lbs"), ("DQS", "dqs")], value="lbs")
        self.reset = W.Button(description="reset pose", icon="undo")
        self._syncing = False
        self.bone.observe(lambda _: self._show_bone(), "value")
        for k, s in enumerate(self.sliders):
            s.observe(lambda ch, k=k: self._on_angle(k, ch["new"]), "value")
        self.method.observe(lambda ch: self.renderer.post(method=ch["new"]), "value")
        self.reset.on_click(lambda _: self.set_pose(np.zeros_like(self.pose)))
        self._show_bone()
        controls = W.VBox([self.bone, *self.sliders, W.HBox([self.method, self.reset])])
        self.children = [W.HBox([self.image, controls]), self.status]

    def set_pose(self, xzx: np.ndarray) -> None:
        """Show pose ``xzx`` ((n, 3) degrees, clamped to the joint limits)."""
        self.pose = self.rig.skeleton.clamp(xzx)
        self._show_bone()
        self.renderer.post(xzx=self.pose.copy())

    def _show_bone(self) -> None:
        b, skel = self.bone.value, self.rig.skeleton
        self._syncing = True
        try:
            for k, s in enumerate(self.sliders):
                _limited(s, skel.xzx_min[b, k], skel.xzx_max[b, k], self.pose[b, k])
        finally:
            self._syncing = False

    def _on_angle(self, k: int, value: float) -> None:
        if self._syncing:
            return
        self.pose[self.bone.value, k] = value
        self.renderer.post(xzx=self.pose.copy())


def _figure_png(draw: Callable[[Any], None], size: tuple[float, float] = (5.2, 2.6)) -> bytes:
    """A matplotlib figure drawn by ``draw(ax)`` as PNG bytes (Agg, no pyplot: thread-safe)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=90)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(left=0.16, right=0.97, bottom=0.2, top=0.88)  # fixed: layout engines cost ~10x
    draw(fig.add_subplot())
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


class TimelineWidget(_RigView):
    """Play and edit a rig's keyframed animation.

    Play/pause/loop and a time scrubber; interpolation (linear, Catmull-Rom, TCB with tension,
    continuity, bias); a plot of the chosen bone's three angles over time with its keys; and key
    editing for that bone: set a key at the current time from the angle sliders, move the chosen
    key to the current time, or delete it.  ``animation`` is the edited :class:`Animation`.
    """

    def __init__(
        self, rig: Rig, *, fps: float = 24.0, size: tuple[int, int] = (800, 600), **scene_options: Any
    ) -> None:
        scene_options.setdefault("paths", rig.ik_bones)
        super().__init__(rig, size, scene_options)
        self.animation: Animation = rig.animation.copy()
        anim, skel = self.animation, rig.skeleton
        self.fps = fps
        end = max(anim.end, anim.start + 1.0)
        self.time = W.FloatSlider(
            description="t (s)", min=anim.start, max=end, step=1 / fps, readout_format=".2f",
            continuous_update=True, layout=W.Layout(width="480px"),
        )  # fmt: skip
        self.time.add_class("kinlab-drive")
        self.play = W.Play(min=0, max=round((end - anim.start) * fps), interval=round(1000 / fps), repeat=True)
        self.play.observe(lambda ch: setattr(self.time, "value", anim.start + ch["new"] / fps), "value")
        self.interpolation = W.ToggleButtons(
            options=[(_LABELS[k], k) for k in INTERPOLATIONS], value=anim.interpolation
        )
        self.tcb = [
            W.FloatSlider(description=nm, min=-1, max=1, step=0.05, value=v, continuous_update=False)
            for nm, v in (("tension", anim.tension), ("continuity", anim.continuity), ("bias", anim.bias))
        ]
        animated = anim.bones or list(range(skel.n_bones))
        self.bone = W.Dropdown(description="bone", options=[(skel.names[b], b) for b in range(skel.n_bones)])
        self.bone.value = animated[0]
        self.key = W.Dropdown(description="key at")
        self.angles = [_angle_slider(s) for s in ("θ1", "θ2", "θ3")]
        self.set_key = W.Button(description="set key at t", icon="plus")
        self.move_key = W.Button(description="move key to t", icon="arrows-h")
        self.delete_key = W.Button(description="delete key", icon="trash")
        self.plot = W.Image(format="png")
        self._syncing = False

        self.time.observe(lambda _: self._on_time(), "value")
        self.interpolation.observe(lambda _: self._on_curve(), "value")
        for s in self.tcb:
            s.observe(lambda _: self._on_curve(), "value")
        self.bone.observe(lambda _: self._on_bone(), "value")
        self.key.observe(self._on_key, "value")
        self.set_key.on_click(lambda _: self._edit("set"))
        self.move_key.on_click(lambda _: self._edit("move"))
        self.delete_key.on_click(lambda _: self._edit("delete"))

        self._tcb_box = W.HBox(self.tcb)
        self._on_bone()
        self._on_curve()
        transport = W.HBox([self.play, self.time])
        keys = W.VBox(
            [W.HBox([self.bone, self.key]), *self.angles, W.HBox([self.set_key, self.move_key, self.delete_key])]
        )
        self.children = [
            W.HBox([self.image, W.VBox([self.plot, keys])]),
            W.HBox([*transport.children, self.interpolation]),
            self._tcb_box,
            self.status,
        ]

    def _on_curve(self) -> None:
        t, c, b = (s.value for s in self.tcb)
        self._tcb_box.layout.display = "" if self.interpolation.value == "tcb" else "none"
        self.animation = self.animation.copy(interpolation=self.interpolation.value, tension=t, continuity=c, bias=b)
        self._changed()

    def _on_bone(self) -> None:
        self._refresh_keys()
        self._show_angles()
        self._draw_plot()

    def _refresh_keys(self, select: float | None = None) -> None:
        keys = self.animation.keys(self.bone.value)
        near = self.time.value if select is None else select
        self._syncing = True  # listing keys must not move the time cursor
        try:
            self.key.options = [(f"{t:g} s", t) for t, _ in keys]
            self.key.value = min((t for t, _ in keys), key=lambda t: abs(t - near)) if keys else None
        finally:
            self._syncing = False

    def _on_key(self, change: dict) -> None:
        """Choosing a key moves the time cursor to it."""
        if not self._syncing and change["new"] is not None:
            self.time.value = float(np.clip(change["new"], self.time.min, self.time.max))

    def _show_angles(self) -> None:
        b, skel = self.bone.value, self.rig.skeleton
        value = self.animation.sample(self.time.value)[b]
        for k, s in enumerate(self.angles):
            _limited(s, skel.xzx_min[b, k], skel.xzx_max[b, k], value[k])

    def _on_time(self) -> None:
        self._show_angles()
        self.renderer.post(xzx=self.animation.sample(self.time.value))

    def _edit(self, action: str) -> None:
        b, t = self.bone.value, float(self.time.value)
        try:
            if action == "set":
                self.animation.set_key(b, t, [s.value for s in self.angles])
            elif self.key.value is not None:
                old = self.key.value
                value = dict((k, v) for k, v in self.animation.keys(b))[old]
                self.animation.remove_key(b, old)
                if action == "move":
                    self.animation.set_key(b, t, value)
        except KinlabError as exc:
            self._set_error(str(exc))
            return
        self._refresh_keys(select=t)
        self._changed()

    def _changed(self) -> None:
        self._draw_plot()
        self.renderer.post(xzx=self.animation.sample(self.time.value), animation=self.animation)

    def _draw_plot(self) -> None:
        anim, b = self.animation, self.bone.value
        t = np.linspace(self.time.min, self.time.max, 200)
        values = anim.sample(t)[:, b]  # (200, 3)
        keys = anim.keys(b)

        def draw(ax: Any) -> None:
            for k, (label, color) in enumerate(zip(("θ1", "θ2", "θ3"), ("#d55e00", "#0072b2", "#009e73"), strict=True)):
                ax.plot(t, values[:, k], color=color, label=label)
                if keys:
                    ax.plot([kt for kt, _ in keys], [v[k] for _, v in keys], "o", color=color, ms=5)
            ax.set_xlabel("t (s)")
            ax.set_ylabel("degrees")
            ax.set_title(f"{self.rig.skeleton.names[b]}: {_LABELS[anim.interpolation]}", fontsize=10)
            ax.legend(loc="best", fontsize=8)
            ax.grid(alpha=0.3)

        self.plot.value = _figure_png(draw)


class IKWidget(_RigView):
    """Drag goals and watch IK pose the rig.

    One goal per end effector (bones ``bones``, default ``rig.ik_bones``), moved with x/y/z
    sliders; the rig is re-solved from its current pose after every move.  The solver is
    :func:`solve_ik` (default: fast enough to follow a drag) or the textbook projected gradient
    descent (SPEC; ``iterations`` steps).
    "replay" animates the last solve's iterations; the plot shows its energy per iteration.
    """

    def __init__(
        self, rig: Rig, bones: Any = None, *, size: tuple[int, int] = (800, 600), **scene_options: Any
    ) -> None:
        skel = rig.skeleton
        self.bones = [int(b) for b in (rig.ik_bones if bones is None else bones)]
        if not self.bones:
            raise KinlabError("bones: expected at least one end-effector bone (the rig has no ik_bones)")
        self.pose = skel.xzx.copy()
        self.goals = tips(skel, self.bones).copy()  # (k, 3) start at the current tips
        super().__init__(rig, size, dict(scene_options, effectors=self.bones, goals=self.goals))
        reach = float(skel.length.sum())
        center = self.goals.mean(axis=0)
        self.goal = W.Dropdown(description="goal", options=[(skel.names[b], k) for k, b in enumerate(self.bones)])
        self.xyz = [
            W.FloatSlider(
                description=c, min=round(center[i] - reach, 2), max=round(center[i] + reach, 2), step=0.01,
                readout_format=".2f", continuous_update=True, layout=W.Layout(width="360px"),
            )
            for i, c in enumerate("xyz")
        ]  # fmt: skip
        self.xyz[0].add_class("kinlab-drive")
        self.solver = W.ToggleButtons(
            options=[("solve_ik", "solve_ik"), ("gradient descent", "pgd")], value="solve_ik", description="solver"
        )
        self.iterations = W.IntSlider(description="iterations", min=1, max=500, value=50)
        self.replay = W.Button(description="replay iterations", icon="play")
        self.counter = W.HTML("")
        self.plot = W.Image(format="png")
        self._history: list[tuple[np.ndarray, float]] = []
        self._syncing = False
        self.goal.observe(lambda _: self._show_goal(), "value")
        for i, sl in enumerate(self.xyz):
            sl.observe(lambda ch, i=i: self._on_goal(i, ch["new"]), "value")
        self.replay.on_click(lambda _: threading.Thread(target=self._replay, daemon=True).start())
        self._show_goal()
        controls = W.VBox([self.goal, *self.xyz, self.solver, self.iterations, self.replay, self.counter, self.plot])
        self.children = [W.HBox([self.image, controls]), self.status]

    def _show_goal(self) -> None:
        self._syncing = True
        try:
            for i, sl in enumerate(self.xyz):
                sl.value = float(np.clip(self.goals[self.goal.value, i], sl.min, sl.max))
        finally:
            self._syncing = False

    def _on_goal(self, i: int, value: float) -> None:
        if self._syncing:
            return
        self.goals[self.goal.value, i] = value
        goals = self.goals.copy()
        self.renderer.post(goals=goals, compute=lambda: {"xzx": self.solve(goals)}, after=self._draw_plot)

    def solve(self, goals: np.ndarray) -> np.ndarray:
        """Solve for ``goals`` ((k, 3)) from the current pose with the chosen solver; returns the pose."""
        skel, start = self.rig.skeleton, self.pose.copy()
        history = [(start, np.nan)]
        if self.solver.value == "pgd":
            f, grad_f, proj = end_effectors_objective_and_gradient(skel, self.bones, goals.ravel())
            history[0] = (start, f(start.ravel()))
            a = projected_gradient_descent(
                f, grad_f, proj, self.iterations.value, start.ravel(),
                callback=lambda it, z, e: history.append((z.reshape(-1, 3).copy(), e)),
            )  # fmt: skip
            pose = a.reshape(-1, 3)
        else:
            res = solve_ik(
                skel, goals, self.bones, a0=start, max_iters=self.iterations.value,
                callback=lambda it, a, e: history.append((np.array(a).reshape(-1, 3), e)),
            )  # fmt: skip
            pose = res.angles
        self.pose, self._history = pose, history
        energy = history[-1][1] if len(history) > 1 else float("nan")
        self.counter.value = f"{len(history) - 1} iterations, E = {energy:.3g}"
        return pose

    def _replay(self) -> None:
        """Show the last solve's iterations one after another (each drawn, none skipped)."""
        for k, (pose, energy) in enumerate(self._history):
            self.renderer.post(xzx=pose)
            self.renderer.wait()
            self.counter.value = f"iteration {k}/{len(self._history) - 1}, E = {energy:.3g}"

    def _draw_plot(self) -> None:
        energy = np.array([e for _, e in self._history[1:]], float)

        def draw(ax: Any) -> None:
            if energy.size:  # log10 on a linear axis: log-axis tick labels (mathtext) are ~3x slower
                ax.plot(np.arange(1, energy.size + 1), np.log10(np.maximum(energy, 1e-16)), ".-")
            ax.set_xlabel("iteration")
            ax.set_ylabel("log10 E(a)")
            ax.grid(alpha=0.3)

        self.plot.value = _figure_png(draw, size=(4.2, 2.4))


class WeightsWidget(_RigView):
    """Look at skinning weights.

    Top: the chosen bone's weights as a heat map, from the rig's own weights or computed by
    :func:`~kinlab.weights.automatic_weights` (bone heat or envelope).  Bottom: LBS and DQS side
    by side with the chosen bone twisted by ``twist`` degrees (θ1), to show LBS's candy-wrapper
    collapse that DQS avoids.
    """

    def __init__(self, rig: Rig, *, size: tuple[int, int] = (640, 420), **scene_options: Any) -> None:
        if rig.weights is None:
            raise KinlabError(f"rig {rig.name!r} has no skinning weights to show")
        super().__init__(rig, size, dict(scene_options, coloring="heat", skeleton=True))
        skel = rig.skeleton
        half = (size[0] // 2, size[1] * 3 // 4)
        self.lbs_image, _ = self._add_view(half, dict(scene_options, method="lbs", coloring="weights"))
        self.dqs_image, _ = self._add_view(half, dict(scene_options, method="dqs", coloring="weights"))
        weighted = [b for b in range(skel.n_bones) if skel.weight_index[b] >= 0]
        middle = weighted[len(weighted) // 2]
        self.bone = W.Dropdown(description="bone", options=[(skel.names[b], b) for b in weighted], value=middle)
        self.source = W.ToggleButtons(
            options=[("file", "file"), ("bone heat", "heat"), ("envelope", "envelope")], description="weights"
        )
        self.twist = W.FloatSlider(description="twist", min=-180, max=180, step=5, value=0, readout_format=".0f")
        self.twist.add_class("kinlab-drive")
        self._weights = {"file": rig.weights}
        self.bone.observe(lambda _: self._on_bone(), "value")
        self.source.observe(lambda _: self._on_source(), "value")
        self.twist.observe(lambda _: self._post(xzx=self.pose()), "value")
        self._on_bone()
        captioned = [
            W.VBox([W.HTML(f"<b>{text}</b>"), image])
            for text, image in (("linear blend (LBS)", self.lbs_image), ("dual quaternion (DQS)", self.dqs_image))
        ]
        self.children = [
            W.HBox([self.image, W.VBox([self.bone, self.source, self.twist])]),
            W.HBox(captioned),
            self.status,
        ]

    def pose(self) -> np.ndarray:
        """(n, 3): the rest pose with the chosen bone twisted (θ1 = twist, unclamped: a demonstration)."""
        a = np.zeros((self.rig.skeleton.n_bones, 3))
        a[self.bone.value, 0] = self.twist.value
        return a

    def _on_bone(self) -> None:
        self.renderer.post(bone=self.bone.value)
        self._post(xzx=self.pose())

    def _on_source(self) -> None:
        source, rig = self.source.value, self.rig
        if source not in self._weights:
            self.status.value = f"computing {source} weights…"
            self._weights[source] = automatic_weights(rig.vertices, rig.faces, rig.skeleton, method=source)
            self.status.value = ""
        self._post(weights=self._weights[source])
