"""Scene and widgets in the kernel: in-place updates, pictures, coalescing, threads, no leaks."""

from __future__ import annotations

import threading
import types

import numpy as np
import pytest

import kinlab as kl

pytest.importorskip("pyvista", reason="the 3D views need the jupyter extra: pip install '.[jupyter]'")
pytest.importorskip("ipywidgets", reason="the widgets need the jupyter extra: pip install '.[jupyter]'")

from kinlab import viz, widgets
from kinlab.notebook import cells, look
from kinlab.notebook.live import LiveView, skin_influences
from kinlab.notebook.mailbox import Mailbox


@pytest.fixture
def arm():
    return kl.demo_rig("robot-arm")


def test_scene_updates_points_in_place_and_the_picture_changes(arm):
    with viz.Scene(arm, paths=arm.ik_bones, size=(200, 150), cell_owned=False) as scene:
        actors = dict(scene.actors)
        data = {k: v for k, v in scene.data.items()}
        before = {k: np.array(v.points) for k, v in data.items()}
        img0 = scene.image()
        pose = arm.animation.sample(1.0)
        scene.update(pose)
        img1 = scene.image()
        assert scene.actors == actors and all(scene.actors[k] is actors[k] for k in actors)
        assert all(scene.data[k] is data[k] for k in data)
        assert scene.plotter.renderer.GetActors().GetNumberOfItems() + scene._top.GetActors().GetNumberOfItems() == len(
            actors
        )
        for name in ("mesh", "bones", "joints", "effectors"):
            assert not np.allclose(np.array(data[name].points), before[name]), name
        # the drawn points are exactly kinlab's FK and skinning
        skel = arm.skeleton.at(pose)
        np.testing.assert_allclose(data["joints"].points, kl.tails(skel), atol=1e-6)
        np.testing.assert_allclose(data["effectors"].points, kl.tips(skel, arm.ik_bones), atol=1e-6)
        np.testing.assert_allclose(data["mesh"].points, arm.deform(pose), atol=1e-6)
        assert img0.shape == img1.shape == (150, 200, 3) and img0.dtype == np.uint8
        assert img1.std() > 5 and np.abs(img1.astype(int) - img0).sum() > 0


def test_scene_colorings_methods_and_errors():
    finger = kl.demo_rig("finger")
    with viz.Scene(finger, size=(120, 90), coloring="heat", bone=1, cell_owned=False) as scene:
        rgb = np.array(scene.data["mesh"].point_data["rgb"])
        w = finger.weights[:, 1]
        assert rgb[w.argmax()][0] > rgb[w.argmax()][2]  # red where the weight is 1
        assert rgb[w.argmin()][2] > rgb[w.argmin()][0]  # blue where it is 0
        scene.update(coloring="weights")
        expected = (viz.weight_colors(finger.weights) * 255).astype(np.uint8)
        np.testing.assert_array_equal(scene.data["mesh"].point_data["rgb"], expected)
        twist = np.zeros((4, 3))
        twist[1, 0] = 150
        scene.update(twist, method="dqs")
        T = kl.forward_kinematics(finger.skeleton, twist)
        np.testing.assert_allclose(
            scene.data["mesh"].points,
            kl.dual_quaternion_skinning(finger.vertices, finger.skeleton, T, finger.weights),
            atol=1e-6,
        )
        with pytest.raises(kl.KinlabValueError, match="coloring"):
            scene.update(coloring="rainbow")
        with pytest.raises(kl.KinlabValueError, match="method"):
            scene.update(method="magic")
    with pytest.raises(kl.KinlabValueError, match="closed"):
        scene.update(twist)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_skinned_normals_match_recomputed_normals_for_rigid_parts(arm, method):
    pose = arm.animation.sample(2.0)
    with viz.Scene(arm, size=(64, 48), method=method, cell_owned=False) as scene:
        scene.update(pose)
        N = np.array(scene.data["mesh"].point_data["Normals"])
    # the arm's parts are rigid, so normals turned with the bones equal the posed mesh's own normals
    np.testing.assert_allclose(N, look.vertex_normals(arm.deform(pose, method=method), arm.faces), atol=1e-6)


def test_rerunning_a_cell_closes_the_scene_it_made(arm, monkeypatch):
    monkeypatch.setattr(cells, "_install_cell_hook", lambda: None)
    monkeypatch.setattr(cells, "_CELL_OWNED", {})
    cells._cell_hook(types.SimpleNamespace(cell_id="cell-A"))
    first = keep = other = again = None
    try:
        first = viz.Scene(arm, size=(64, 48))
        keep = [viz.Scene(arm, size=(64, 48)) for _ in range(2)]  # one run may make several
        assert not first.closed and not any(s.closed for s in keep)
        cells._cell_hook(types.SimpleNamespace(cell_id="cell-B"))
        other = viz.Scene(arm, size=(64, 48))
        cells._cell_hook(types.SimpleNamespace(cell_id="cell-A"))  # cell A runs again
        again = viz.Scene(arm, size=(64, 48))
        assert first.closed and all(s.closed for s in keep) and not again.closed and not other.closed
        assert len(cells._CELL_OWNED["cell-A"][1]) == 1
    finally:
        cells._cell_hook(types.SimpleNamespace(cell_id=None))
        for s in (first, *(keep or []), other, again):
            if s is not None:
                s.close()


class _SlowScene:
    """Stands in for a Scene: records the states it is given and on which thread."""

    def __init__(self, gate: threading.Event) -> None:
        self.gate, self.states, self.threads, self.closed = gate, [], set(), False

    def update(self, **state):
        self.gate.wait(5)
        self.states.append(state)
        self.threads.add(threading.get_ident())

    def encode(self, fmt):
        return b"picture"

    def close(self):
        self.closed = True
        self.threads.add(threading.get_ident())


def test_render_thread_draws_only_the_newest_state_on_its_own_thread():
    gate = threading.Event()
    scene = _SlowScene(gate)
    frames = []
    made_on = []

    def make():
        made_on.append(threading.get_ident())
        return scene

    r = widgets.RenderThread(make, lambda picture, state: frames.append(picture))
    r.post(xzx=0)  # the first frame blocks on the gate ...
    posters = [threading.Thread(target=r.post, kwargs={"xzx": v, "bone": v}) for v in range(1, 30)]
    for t in posters:  # ... while other threads (like comm subshells) keep posting
        t.start()
    for t in posters:
        t.join()
    r.post(xzx=99)
    gate.set()
    assert r.wait(10)
    r.close()
    # initial frame, maybe the first post, then one merged frame with the newest xzx
    assert len(scene.states) <= 3 and scene.states[-1]["xzx"] == 99
    assert scene.closed and not r.alive
    assert scene.threads == {made_on[0]} and made_on[0] != threading.get_ident()
    assert frames and all(f == b"picture" for f in frames)


def test_render_thread_reports_errors_and_keeps_going():
    errors = []

    class Failing(_SlowScene):
        def update(self, **state):
            if state.get("bad"):
                raise kl.KinlabValueError("bad state")

    gate = threading.Event()
    gate.set()
    r = widgets.RenderThread(lambda: Failing(gate), lambda picture, state: None, errors.append)
    r.post(bad=True)
    assert r.wait(10)
    r.post(bad=False)
    assert r.wait(10) and r.frames == 2
    r.close()
    assert errors == ["KinlabValueError: bad state"]


def test_pose_widget_moves_the_picture_and_respects_limits(arm):
    w = kl.PoseWidget(arm, size=(160, 120), backend="pyvista")
    try:
        assert w.wait()
        first = w.view.value
        assert first[:2] == b"\xff\xd8"  # a JPEG
        bone = w.bone
        free = [row.slider for row in w.angle_rows if not row.locked]
        assert free and arm.skeleton.xzx_max[bone][[not row.locked for row in w.angle_rows]].min() > 0
        free[0].value = 1e6  # clamped by the slider to the joint limit
        assert w.wait()
        k = w.sliders.index(free[0])
        assert w.pose[bone, k] == min(arm.skeleton.xzx_max[bone, k], 180)
        np.testing.assert_array_equal(w.view.skel.xzx, w.pose)  # the picture shows the widget's pose
        assert w.view.value != first
        w.reset.click()
        assert w.wait() and not w.pose.any() and not w.view.skel.xzx.any()
    finally:
        w.close()
    assert not w.view.renderer.alive


def test_locked_angles_are_shown_as_fixed_not_as_sliders(arm):
    skel = arm.skeleton
    w = kl.PoseWidget(arm, size=(160, 120))
    try:
        for b in range(skel.n_bones):
            w.bone = b
            assert w.bone_picker.value == b
            for k, row in enumerate(w.angle_rows):
                fixed = skel.xzx_max[b, k] <= skel.xzx_min[b, k]
                assert row.locked == fixed and (row.fixed.layout.display == "block") == fixed
                assert ("fixed by the joint limits" in row.fixed.value) == fixed or not fixed
            drive = [row for row in w.angle_rows if "kinlab-drive" in row.slider._dom_classes]
            assert len(drive) == 1 and (not drive[0].locked or all(row.locked for row in w.angle_rows))
    finally:
        w.close()


def test_timeline_widget_edits_keys_and_switches_interpolation(arm):
    w = kl.TimelineWidget(arm, size=(160, 120), backend="pyvista")
    try:
        w.bone = 3
        w.time = 1.25
        assert w.time_slider.value == 1.25
        w.angles[1].value = 33.0
        w.set_key.click()
        assert any(np.isclose(t, 1.25) and np.isclose(v[1], 33) for t, v in w.animation.keys(3))
        np.testing.assert_allclose(w.animation.sample(1.25)[3], [0, 33, 0])
        assert arm.animation.n_keys == 21  # the rig's own animation is untouched
        w.key.value = 1.25
        w.time_slider.value = 1.75
        w.move_key.click()
        times = [t for t, _ in w.animation.keys(3)]
        assert 1.75 in times and 1.25 not in times
        w.key.value = 1.75
        w.delete_key.click()
        assert 1.75 not in [t for t, _ in w.animation.keys(3)]
        w.interpolation.value = "tcb"
        w.tcb[0].value = 0.5
        assert w.animation.interpolation == "tcb" and w.animation.tension == 0.5
        assert w.wait() and w.plot.value[:4] == b"\x89PNG" and w.plot.layout.display == "block"
        # the picture shows the clip at the time on the slider, and the playhead is there on the plot
        w.time = 2.0
        assert w.wait()
        np.testing.assert_allclose(w.view.skel.xzx, w.animation.sample(2.0), atol=1e-9)
        left, right = widgets._TIMELINE_AXES[:2]
        fraction = (2.0 - w.time_slider.min) / (w.time_slider.max - w.time_slider.min)
        assert f"left:{100 * (left + (right - left) * fraction):.2f}%" in w.playhead.value
    finally:
        w.close()


def test_timeline_play_turns_into_pause_and_plays_the_clip(arm):
    w = kl.TimelineWidget(arm, size=(120, 90), backend="pyvista")
    try:
        assert (w.play.description, w.play.icon) == ("play", "play")
        times = []
        w.observe(lambda ch: times.append(ch["new"]), "time")
        w.view.loop = False
        w.play.value = True  # the button, the widget's trait and the view's are linked
        assert w.playing and w.view.playing and (w.play.description, w.play.icon) == ("pause", "pause")
        deadline = threading.Event()
        for _ in range(200):  # the picture thread plays to the clip's end, then stops
            if not w.view.playing:
                break
            deadline.wait(0.05)
        assert not w.playing and (w.play.description, w.play.icon) == ("play", "play")
        assert len(times) >= 2 and times == sorted(times) and times[-1] == pytest.approx(w.time_slider.max)
    finally:
        w.close()


def test_ik_widget_reaches_a_moved_goal(arm):
    w = kl.IKWidget(arm, size=(160, 120), backend="pyvista")
    try:
        assert w.wait()  # and the warm-up solve on the solver thread (loading compiled kernels) changed nothing
        np.testing.assert_array_equal(w.pose, arm.skeleton.xzx)
        # before the first solve: no energy of nothing, no empty plot
        assert "nan" not in w.counter.value and "0 iterations" not in w.counter.value
        assert w.plot.layout.display == "none" and w.result is None and w.replay.disabled
        assert w.solver.value == "solve_ik"
        w.xyz[1].value = w.xyz[1].value - 0.3  # the hand starts straight up, at full reach
        w.xyz[0].value = w.xyz[0].value + 0.25
        assert w.wait()
        reached = kl.tips(arm.skeleton.at(w.pose), w.bones)
        np.testing.assert_allclose(reached, w.goals, atol=1e-4)
        assert (w.pose >= arm.skeleton.xzx_min).all() and (w.pose <= arm.skeleton.xzx_max).all()
        assert isinstance(w.result, kl.IKResult) and w.result.reason in w.counter.value
        assert w.plot.layout.display == "block" and not w.replay.disabled
        w.solver.value = "pgd"
        w.iterations.value = 3
        w.xyz[2].value = w.xyz[2].value + 0.05
        assert w.wait() and "after 3 iterations" in w.counter.value
        assert w.result.iterations == 3 and w.result.reason == "max_iters"
        w.goals = np.array([[0.0, 10.0, 0.0]])  # far out of reach: the closest pose, and the reason why
        assert w.wait() and w.result.residual[0] > 1 and w.result.reason in w.counter.value
        assert w.xyz[1].value == w.xyz[1].max  # the sliders show the goal (clipped to their range)
    finally:
        w.close()


def test_ik_widget_refusing_its_bones_closes_cleanly(arm):
    """A refused constructor raises the reason; the half-made widget (registered by ipywidgets,
    which closes it when it is deleted) closes without an error of its own."""
    from ipywidgets.widgets.widget import _instances

    for bones, reason in (([99], "out of range"), ([], "at least one end-effector bone")):
        before = set(_instances)
        with pytest.raises(kl.KinlabValueError, match=reason):
            kl.IKWidget(arm, bones=bones, size=(160, 120), backend="pyvista")
        made = [w for k, w in list(_instances.items()) if k not in before and isinstance(w, kl.IKWidget)]
        assert made
        for w in made:
            w.close()


def test_picture_view_that_cannot_start_closes_cleanly(arm, monkeypatch):
    from ipywidgets.widgets.widget import _instances

    from kinlab.notebook import viz as viz_module

    def no_pyvista() -> None:
        raise kl.KinlabError("pyvista is not installed")

    monkeypatch.setattr(viz_module, "import_pyvista", no_pyvista)
    before = set(_instances)
    with pytest.raises(kl.KinlabError, match="pyvista"):
        widgets.PictureView(arm, size=(160, 120))
    made = [w for k, w in list(_instances.items()) if k not in before and isinstance(w, widgets.PictureView)]
    assert made
    for w in made:
        w.close()


def test_ik_widget_solves_a_moving_slider_in_steps_then_fully_once_it_rests(arm):
    """As a drag: each slider value is solved within a frame's time, and once the slider rests the
    goal is solved fully and reported; replay then holds the steps' iterations too."""
    w = kl.IKWidget(arm, size=(160, 120))
    try:
        w.xyz[1].value = w.xyz[1].value - 0.3  # from the start at full reach to a reachable goal
        assert w.wait()
        limits = []
        solve = w.solve
        w.solve = lambda goals, max_time=None, report=True: limits.append(max_time) or solve(goals, max_time, report)
        for _ in range(5):
            w.xyz[0].value = w.xyz[0].value + 0.02
        assert w.wait()
        assert limits[-1] is None and limits[:-1] and set(limits[:-1]) == {widgets.DRAG_SOLVE_TIME}, limits
        np.testing.assert_allclose(kl.tips(arm.skeleton.at(w.pose), w.bones), w.goals, atol=1e-4)
        assert w.result.reason in w.counter.value and not w.replay.disabled
        assert len(w._history) - 1 >= w.result.iterations  # the full solve's iterations, and the steps'
        np.testing.assert_array_equal(w._history[-1][0], w.pose)
    finally:
        w.close()


def test_picture_view_reports_the_drag_it_answers():
    finger = kl.demo_rig("finger")
    view = widgets.PictureView(finger, size=(64, 48))
    try:
        assert isinstance(view, look.View) and not view.draggable
        view.update(np.ones((4, 3)), solved=7)
        assert view.wait() and view.solved == 7
    finally:
        view.close()


def test_weights_widget_views_and_sources():
    finger = kl.demo_rig("finger")
    w = kl.WeightsWidget(finger, size=(300, 100), backend="pyvista")
    try:
        assert w.wait()
        lbs, dqs = w.lbs_view.value, w.dqs_view.value
        w.twist.value = 150
        assert w.wait() and w.lbs_view.value != lbs and w.dqs_view.value != dqs
        w.method_picker.value = "heat"
        assert w.method == "heat"
        assert w.wait() and w.status.value == ""
        heat = kl.automatic_weights(finger.vertices, finger.faces, finger.skeleton, method="heat")
        for view in w.views:  # every view skins and colours with the computed weights
            np.testing.assert_allclose(view.renderer.scene.rig.weights, heat)
    finally:
        w.close()
    assert not any(v.renderer.alive for v in w.views)


def test_cli_demo_and_render_write_animated_gifs(tmp_path, capsys):
    import imageio.v3 as iio

    from kinlab.cli import main

    gif = tmp_path / "arm.gif"
    assert main(["demo", "--out", str(gif), "--render-fps", "4"]) == 0
    out = capsys.readouterr()
    assert (
        "tip path     hand:" in out.out and f"wrote        {gif}" in out.out and "17/17" in out.err
    )  # tqdm progress on stderr
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == 17 and frames.std() > 5
    assert np.abs(frames[0].astype(int) - frames[8]).sum() > 0  # it moves
    kl.write_rig(kl.demo_rig("finger"), tmp_path / "finger.json")
    assert main(["render", str(tmp_path / "finger.json"), "--out", str(tmp_path / "f.gif"), "--render-fps", "2"]) == 0
    assert iio.imread(tmp_path / "f.gif", index=None).shape[0] == 6
    kl.write_rig(kl.Rig(kl.demo_rig("finger").skeleton, name="still"), tmp_path / "still.json")
    assert main(["render", str(tmp_path / "still.json")]) == 1
    assert "no keyframes" in capsys.readouterr().err


# -- the live backend, kernel side ---------------------------------------------------------------


def _matrices(data: bytes, n: int) -> np.ndarray:
    """Bone matrices as the browser receives them: (.., n, 16) float32 column-major -> (.., n, 4, 4)."""
    return np.swapaxes(np.frombuffer(data, np.float32).reshape(-1, n, 4, 4), -1, -2)


def test_mailbox_serves_only_the_newest_request_and_drops_the_rest():
    gate, seen, threads = threading.Event(), [], set()

    def handle(item):
        gate.wait(5)
        seen.append(item)
        threads.add(threading.get_ident())

    box = Mailbox(handle)
    box.post(0)  # taken at once; the worker blocks on the gate ...
    while box._full:  # ... once it has taken item 0
        threading.Event().wait(0.001)
    posters = [threading.Thread(target=box.post, args=(v,)) for v in range(1, 30)]
    for t in posters:  # ... while other threads (like comm subshells) keep posting
        t.start()
    for t in posters:
        t.join()
    box.post(99)
    gate.set()
    assert box.wait(10)
    box.close()
    assert seen == [0, 99] and box.dropped == 29 and box.handled == 2
    assert len(threads) == 1 and threading.get_ident() not in threads and not box.alive


def test_skin_influences_reproduce_linear_blend_skinning():
    """LBS rebuilt from the (bone, weight) slots the GPU gets equals kinlab's, for dense, sparse
    and bbw-like weights with tiny negatives; slot 0 holds the most weighted bone."""
    import scipy.sparse as sp

    rig = kl.demo_rig("character")
    skel, V = rig.skeleton, rig.vertices
    rng = np.random.default_rng(2)
    pose = rng.uniform(np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90))
    T = kl.forward_kinematics(skel, pose)
    noisy = rig.weights + np.where(rig.weights == 0, -1e-4 * rng.random(rig.weights.shape), 0)
    for W in (rig.weights, sp.csr_matrix(rig.weights), noisy):
        bones, weights = skin_influences(W, skel.weight_index)
        assert bones.shape[1] % 4 == 0 and bones.dtype == np.uint16 and weights.dtype == np.float32
        Vh = np.column_stack([V, np.ones(len(V))])
        by_slots = np.einsum("vk,vkij,vj->vi", weights.astype(float), T[bones.astype(int)], Vh)[:, :3]
        expected = kl.linear_blend_skinning(V, skel, T, W, check=False)
        np.testing.assert_allclose(by_slots, expected, atol=1e-5)
        dense = W.toarray() if hasattr(W, "toarray") else W
        pivot = skel.weight_index[bones[:, 0]]
        np.testing.assert_array_equal(pivot, np.argmax(dense, axis=1))


def test_outward_faces_repairs_winding_and_rejects_open_meshes():
    trimesh = pytest.importorskip("trimesh")
    rng = np.random.default_rng(3)
    ball = trimesh.creation.icosphere(subdivisions=2)
    box = trimesh.creation.box(extents=(1, 2, 3))
    box.apply_translation([5, 0, 0])
    both = trimesh.util.concatenate([ball, box])
    F = both.faces.copy()
    flipped = rng.random(len(F)) < 0.4
    F[flipped] = F[flipped][:, ::-1]
    fixed = look.outward_faces(both.vertices, F)
    repaired = trimesh.Trimesh(both.vertices, fixed, process=False)
    assert repaired.is_winding_consistent
    assert all(part.volume > 0 for part in repaired.split(only_watertight=False))
    np.testing.assert_array_equal(np.sort(fixed, axis=1), np.sort(F, axis=1))  # the same triangles
    assert look.outward_faces(ball.vertices, ball.faces[1:]) is None  # a hole: back faces show


def test_live_timeline_bakes_the_clip_as_sampled_fk(arm):
    w = kl.TimelineWidget(arm, size=(160, 120))
    try:
        clip, n = w.view.clip, arm.skeleton.n_bones
        assert w.view.source == "clip" and clip["fps"] == widgets.BAKE_FPS
        t = clip["start"] + np.arange(clip["n_frames"]) / clip["fps"]
        assert t[-1] == pytest.approx(w.time_slider.max)
        M = _matrices(clip["matrices"], n)
        np.testing.assert_allclose(M, kl.forward_kinematics(arm.skeleton, w.animation.sample(t)), atol=1e-5)
        w.bone, w.time = 3, 1.25
        w.angles[1].value = 33.0
        w.set_key.click()  # editing a key bakes the clip again
        M = _matrices(w.view.clip["matrices"], n)
        k = round((1.25 - clip["start"]) * clip["fps"])
        np.testing.assert_allclose(M[k], kl.forward_kinematics(arm.skeleton, w.animation.sample(1.25)), atol=1e-5)
        assert w.view.paths["keys"] and len(w.view.paths["points"]) == 4 * 3 * 120 * len(arm.ik_bones)
    finally:
        w.close()


def test_live_timeline_moves_its_angle_sliders_at_the_pause_not_during_playback(arm):
    """While the browser plays, the time it reports moves the playhead only; pausing shows the
    angles at the time playback stopped (the animation's, sampled there)."""
    w = kl.TimelineWidget(arm, size=(160, 120))
    try:
        b = w.bone
        moved = []
        for s in w.angles:
            s.observe(lambda ch: moved.append(ch["new"]), "value")
        playhead = w.playhead.value
        w.play.value = True  # as the browser's play button reports it
        assert w.playing  # (the view plays in the browser: linked there)
        for when in (0.4, 0.9, 1.4):  # the browser's reports of the time (through the linked slider)
            w.time_slider.value = when
        assert not moved and w.playhead.value != playhead
        w.play.value = False
        expected = np.clip(w.animation.sample(1.4)[b], arm.skeleton.xzx_min[b], arm.skeleton.xzx_max[b])
        np.testing.assert_allclose([s.value for s in w.angles], expected, atol=1e-9)
    finally:
        w.close()


def test_live_ik_widget_solves_browser_drags_newest_first():
    rig = kl.demo_rig("character")
    w = kl.IKWidget(rig, size=(160, 120))
    try:
        assert w.view.draggable and len(w.bones) == 2
        goals = w.goals.copy()
        target = goals[1] + [0.05, -0.1, 0.05]
        for seq, s in enumerate(np.linspace(0, 1, 20), start=1):  # a drag arriving faster than solves
            w.view.drag = {"goal": 1, "position": (goals[1] + s * (target - goals[1])).tolist(), "seq": seq}
        w.view.drag = {"goal": 1, "position": target.tolist(), "seq": 21, "done": True}
        assert w.wait()
        assert w.view.solved == 21 and w._solves.handled + w._solves.dropped == 21
        reached = kl.tips(rig.skeleton.at(w.pose), w.bones)
        np.testing.assert_allclose(reached[1], target, atol=1e-4)
        np.testing.assert_allclose(reached[0], goals[0], atol=1e-4)  # the other hand stays
        np.testing.assert_allclose(np.frombuffer(w.view.goals, np.float32).reshape(2, 3)[1], target, atol=1e-6)
        assert w.goal.value == 1 and w.xyz[0].value == pytest.approx(target[0], abs=0.01)
        w.solver.value, w.iterations.value = "pgd", 4
        w.view.drag = {"goal": 0, "position": (goals[0] + [0, -0.05, 0]).tolist(), "seq": 22, "done": True}
        assert w.wait() and "after 4 iterations" in w.counter.value
        w.replay.click()  # the textbook solver's iterations, one clip frame each
        clip = w.view.clip
        assert clip["n_frames"] == 5 and w.view.playing and not w.view.loop
        assert clip["captions"][0].startswith("iteration 0/4")
        M = _matrices(clip["matrices"], rig.skeleton.n_bones)
        np.testing.assert_allclose(M[-1], kl.forward_kinematics(rig.skeleton, w.pose), atol=1e-5)
    finally:
        w.close()


def test_live_weights_widget_sends_colours_once_per_choice():
    finger = kl.demo_rig("finger")
    w = kl.WeightsWidget(finger, size=(200, 140))
    try:
        heat, lbs, dqs = w.views
        assert (lbs.method, dqs.method) == ("lbs", "dqs")
        sent = []
        heat.observe(lambda ch: sent.append(ch["new"]), "colors")
        w.twist.value = 150  # a pose: no colours
        assert not sent
        w.bone_picker.value = next(b for _, b in w.bone_picker.options if b != w.bone)
        col = finger.skeleton.weight_index[w.bone]
        expected = (look.heat_colors(finger.weights[:, col]) * 255).astype(np.uint8)
        assert len(sent) == 1 and np.array_equal(np.frombuffer(sent[0], np.uint8).reshape(-1, 3), expected)
        w.method = "envelope"  # new weights: new influences, colours again
        envelope = kl.automatic_weights(finger.vertices, finger.faces, finger.skeleton, method="envelope")
        _, weights = skin_influences(envelope, finger.skeleton.weight_index)
        assert lbs.mesh["influence_weights"] == weights.tobytes()
    finally:
        w.close()


def test_live_weights_widget_twists_in_the_browser():
    """The twist slider is linked to the chosen bone's θ1 in every view (no pose from the kernel
    while it moves); choosing another bone relinks it and sends the pose that untwists the old one."""
    finger = kl.demo_rig("finger")
    w = kl.WeightsWidget(finger, size=(200, 140))
    try:
        sent = [view.pose_id for view in w.views]
        assert all(view.pose_links == [[w.twist, w.bone, 0]] for view in w.views)
        w.twist.value = 150  # as the browser reports the slider it moved
        assert [view.pose_id for view in w.views] == sent  # the browser drew it: nothing sent
        expected = np.zeros((finger.skeleton.n_bones, 3))
        expected[w.bone, 0] = 150
        for view in w.views:
            np.testing.assert_array_equal(view.xzx, expected)  # the kernel hears of it all the same
        for view in w.views:  # the browser reports the pose it shows
            view.set_state({"pose": memoryview(expected.tobytes())})
        old = w.bone
        w.bone = next(b for _, b in w.bone_picker.options if b != old)
        expected[old, 0], expected[w.bone, 0] = 0, 150
        for view, first in zip(w.views, sent, strict=True):
            assert view.pose_links == [[w.twist, w.bone, 0]] and view.pose_id == first + 1
            np.testing.assert_array_equal(np.frombuffer(view.pose, np.float64).reshape(-1, 3), expected)
    finally:
        w.close()


def test_no_webgl_in_the_browser_switches_to_pictures(arm):
    w = kl.PoseWidget(arm, size=(160, 120))
    try:
        w.sliders[1].value = 30.0
        live = w.view
        live.webgl = False  # what the browser reports when it cannot make a WebGL 2 context
        assert isinstance(w.view, widgets.PictureView) and w.backend == "pyvista"
        assert w._slot(0).children == (w.view,)
        assert w.wait() and w.view.value[:2] == b"\xff\xd8"
        np.testing.assert_array_equal(w.view.renderer.scene.skel.xzx, w.pose)  # the same pose, now a picture
    finally:
        w.close()


def test_live_views_import_no_vtk():
    import subprocess
    import sys

    code = (
        "import sys, kinlab as kl; r = kl.demo_rig('character'); "
        "ws = [kl.PoseWidget(r), kl.TimelineWidget(kl.demo_rig('robot-arm')), kl.IKWidget(r), "
        "kl.WeightsWidget(kl.demo_rig('finger'))]; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pyvista', 'vtk', 'vtkmodules')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# -- one protocol, two backends -------------------------------------------------------------------


def _drawn_by_picture(view: widgets.PictureView) -> dict:
    """What a picture view's Scene was asked to draw."""
    assert view.wait()
    data, scene = view.renderer.scene.data, view.renderer.scene
    return {
        "joints": np.array(data["joints"].points),
        "mesh": np.array(data["mesh"].points),
        "rgb": np.array(data["mesh"].point_data["rgb"]),
        "goals": np.array(data["goal_points"].points),
        "paths": np.array(data["paths"].points),
        "keys": np.array(data["keys"].points),
        "camera": scene.camera,
    }


def _drawn_by_browser(view: LiveView) -> dict:
    """What a live view sent the browser, posed as the browser poses it: FK of the angles sent
    (or the matrices, when sent instead), applied to the rest mesh by linear blend skinning."""
    assert view.wait()
    n, rig = view.skel.n_bones, view.rig
    if view.matrices:
        T = _matrices(view.matrices, n)[0].astype(float)
    else:
        T = kl.forward_kinematics(view.skel, np.frombuffer(view.pose, np.float64).reshape(n, 3))
    f32 = lambda b: np.frombuffer(b, np.float32).reshape(-1, 3)
    return {
        "joints": kl.tails(view.skel, T=T),
        "mesh": kl.linear_blend_skinning(rig.vertices, view.skel, T, rig.weights),  # as the GPU skins
        "rgb": np.frombuffer(view.colors, np.uint8).reshape(-1, 3),
        "goals": f32(view.goals),
        "paths": f32(view.paths["points"]),
        "keys": f32(view.paths["keys"]),
        "camera": view.camera,
    }


def test_both_backends_draw_the_same_scripted_sequence(arm):
    """Pose, colour by weights, new key paths, reset: each step through the View protocol, on
    both backends; what each was asked to draw agrees (to float32)."""
    rng = np.random.default_rng(4)
    skel = arm.skeleton
    options = dict(size=(64, 48), paths=arm.ik_bones, effectors=arm.ik_bones, goals=kl.tips(skel, arm.ik_bones))
    picture, live = widgets.make_view("pyvista", arm, **options), widgets.make_view("live", arm, **options)
    edited = arm.animation.copy()
    edited.set_key(3, 1.3, [0.0, 40.0, 0.0])
    pose = rng.uniform(np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90))
    script = [
        {"xzx": pose},
        {"coloring": "weights", "goals": kl.tips(skel, arm.ik_bones) + 0.1},
        {"animation": edited},
        {"xzx": np.zeros_like(pose), "coloring": "skin"},
    ]
    try:
        assert isinstance(picture, look.View) and isinstance(live, look.View)
        for step in script:
            for view in (picture, live):
                view.update(**step)
            a, b = _drawn_by_picture(picture), _drawn_by_browser(live)
            assert a["camera"].keys() == b["camera"].keys()
            for key, value in a["camera"].items():
                np.testing.assert_allclose(value, b["camera"][key], rtol=1e-12, err_msg=key)
            for key in ("joints", "mesh", "goals", "paths", "keys"):
                np.testing.assert_allclose(a[key], b[key], atol=1e-5, err_msg=f"{key} after {sorted(step)}")
            np.testing.assert_array_equal(a["rgb"], b["rgb"])
        assert len(a["keys"]) == len(arm.ik_bones) * len({t for bn in edited.bones for t, _ in edited.keys(bn)})
    finally:
        picture.close()
        live.close()


def test_camera_constants_live_once_and_frame_the_rig(arm):
    """Both backends start from look.camera_state: the constants, and a sphere that holds the rig."""
    with viz.Scene(arm, size=(120, 60), cell_owned=False) as scene:
        cam, live = scene.camera, LiveView(arm).camera
        assert cam.keys() == live.keys() and all(np.allclose(cam[k], live[k], rtol=1e-12) for k in cam)
        assert (cam["fov"], cam["margin"], cam["up"]) == (look.CAMERA_FOV, look.CAMERA_MARGIN, list(look.CAMERA_UP))
        np.testing.assert_allclose(
            cam["direction"], np.array(look.CAMERA_DIRECTION) / np.linalg.norm(look.CAMERA_DIRECTION)
        )
        points = np.vstack([arm.vertices, kl.tips(arm.skeleton), kl.tails(arm.skeleton)])
        lo, hi = points.min(axis=0), points.max(axis=0)  # the centre of the box, the farthest point
        np.testing.assert_allclose(cam["center"], (lo + hi) / 2, atol=1e-12)
        assert np.linalg.norm(points - cam["center"], axis=1).max() == pytest.approx(cam["radius"])
        # the picture's camera stands where camera_position says, looking at the centre
        np.testing.assert_allclose(scene.plotter.camera.position, look.camera_position(cam, 2.0), atol=1e-9)
        np.testing.assert_allclose(scene.plotter.camera.focal_point, cam["center"], atol=1e-9)
        # the sphere just fits the narrower (vertical) field of view, with the margin
        distance = np.linalg.norm(look.camera_position(cam, 2.0) - cam["center"])
        assert np.degrees(np.arcsin(cam["margin"] * cam["radius"] / distance)) == pytest.approx(cam["fov"] / 2)
    with pytest.warns(DeprecationWarning, match="size"):
        viz.Scene(arm, window_size=(40, 30), cell_owned=False).close()


def test_scene_keeps_one_skin_binding_per_mesh():
    finger = kl.demo_rig("finger")
    with viz.Scene(finger, size=(64, 48), cell_owned=False) as scene:
        skin = scene._skin
        rng = np.random.default_rng(5)
        for method in ("lbs", "dqs", "lbs"):
            pose = rng.uniform(-60, 60, (4, 3))
            scene.update(pose, method=method)
            T = kl.forward_kinematics(finger.skeleton, pose)
            expected = getattr(kl, {"lbs": "linear_blend_skinning", "dqs": "dual_quaternion_skinning"}[method])
            np.testing.assert_allclose(
                scene.data["mesh"].points, expected(finger.vertices, finger.skeleton, T, finger.weights), atol=1e-6
            )
        assert scene._skin is skin  # the same binding, frame after frame and method after method
        scene.update(weights=np.eye(4)[finger.weights.argmax(axis=1)])
        assert scene._skin is not skin  # new weights: a new binding


def test_live_view_wait_waits_for_an_update_in_progress(arm):
    view = LiveView(arm)
    started, release = threading.Event(), threading.Event()

    def slow_update():  # holds the view as an update from another thread does
        with view._lock:
            started.set()
            release.wait(5)

    worker = threading.Thread(target=slow_update)
    worker.start()
    started.wait(5)
    assert not view.wait(0.05)
    release.set()
    worker.join()
    assert view.wait(1)


# -- widget state as traitlets ----------------------------------------------------------------------


def test_widget_state_is_observable_and_linkable(arm):
    import ipywidgets

    rig = kl.demo_rig("character")
    pose_w, other = kl.PoseWidget(rig), kl.PoseWidget(rig)
    timeline, ik, weights = kl.TimelineWidget(arm), kl.IKWidget(arm), kl.WeightsWidget(kl.demo_rig("finger"))
    seen: dict[str, list] = {}

    def watch(widget, name):
        seen[name] = []
        widget.observe(lambda ch: seen[name].append(ch["new"]), name)

    try:
        for widget, name in ((pose_w, "pose"), (timeline, "time"), (timeline, "playing"), (ik, "goals"),
                             (ik, "result"), (weights, "bone"), (weights, "method")):  # fmt: skip
            watch(widget, name)
        ipywidgets.link((pose_w, "pose"), (other, "pose"))
        free = next(row.slider for row in pose_w.angle_rows if not row.locked)
        free.value = free.max  # a slider moves: the pose changes, and the linked one
        assert len(seen["pose"]) == 1 and np.array_equal(other.pose, pose_w.pose)
        np.testing.assert_array_equal(other.view.skel.xzx, pose_w.pose)  # the linked widget's view follows
        timeline.time_slider.value = 1.5
        timeline.play.value = True
        assert seen["time"] == [1.5] and seen["playing"] == [True]
        goals = ik.goals + [[0.0, -0.2, 0.1]]
        ik.goals = goals
        assert ik.wait() and len(seen["goals"]) == 1 and len(seen["result"]) == 1
        np.testing.assert_allclose(seen["result"][0].tips, goals, atol=1e-4)
        bone = next(b for _, b in weights.bone_picker.options if b != weights.bone)
        weights.bone_picker.value = bone
        weights.method_picker.value = "envelope"
        assert seen["bone"] == [bone] and seen["method"] == ["envelope"]
        # the synced traits link in the browser too
        for widget, name in ((pose_w, "bone"), (pose_w, "method"), (timeline, "time"), (timeline, "playing"),
                             (weights, "bone"), (weights, "method")):  # fmt: skip
            assert name in widget.keys
            ipywidgets.jslink(
                (widget, name), (ipywidgets.Text() if name == "method" else ipywidgets.FloatText(), "value")
            )
    finally:
        for w in (pose_w, other, timeline, ik, weights):
            w.close()


def test_widgets_raise_specific_errors(arm):
    cases = [
        (lambda: kl.PoseWidget("robot-arm"), kl.KinlabTypeError, "rig: expected a kinlab.Rig"),
        (lambda: kl.PoseWidget(arm, backend="opengl"), kl.KinlabValueError, "backend"),
        (lambda: kl.IKWidget(arm, bones=[]), kl.KinlabValueError, "bones"),
        (lambda: kl.WeightsWidget(kl.Rig(arm.skeleton, name="bare")), kl.WeightsError, "no skinning weights"),
    ]
    for make, error, message in cases:
        with pytest.raises(error, match=message) as info:
            make()
        assert isinstance(info.value, (ValueError, TypeError)) and type(info.value) is not kl.KinlabError
    w = kl.PoseWidget(arm)
    try:
        with pytest.raises(kl.KinlabValueError, match="bone"):
            w.bone = 99
        with pytest.raises(kl.KinlabTypeError, match="bone"):
            w.bone = 1.5
        with pytest.raises(kl.ShapeError, match="pose"):
            w.pose = np.zeros((2, 3))
        with pytest.raises(kl.KinlabValueError, match="method"):
            w.method = "magic"
    finally:
        w.close()


def test_cameras_link_in_the_browser_and_a_picture_turns_with_its_orbit():
    import ipywidgets

    finger = kl.demo_rig("finger")
    a, b = (widgets.PictureView(finger, size=(64, 48)) for _ in range(2))
    live = [LiveView(finger), LiveView(finger)]
    try:
        links = widgets.link_cameras(a, b)
        assert [(ln.source, ln.target) for ln in links] == [((a, "orbit"), (b, "orbit"))]
        assert isinstance(links[0], ipywidgets.widgets.widget_link.Link)  # a link in the browser
        widgets.link_cameras(*live)
        assert a.wait()
        before = a.value
        orbit = {"position": [0.0, 3.0, 0.5], "target": [0.5, 0.0, 0.0], "up": [1.0, 0.0, 0.0]}
        a.orbit = orbit
        assert a.wait() and a.value != before
        cam = a.renderer.scene.plotter.camera
        np.testing.assert_allclose([cam.position, cam.focal_point], [orbit["position"], orbit["target"]])
        a.orbit = {}  # back to the framing camera
        assert a.wait()
        np.testing.assert_allclose(a.renderer.scene.plotter.camera.focal_point, a.renderer.scene.camera["center"])
        with pytest.raises(kl.KinlabValueError, match="orbit"):
            a.renderer.scene.update(orbit={"position": [0, 0, 1]})
        with pytest.raises(kl.KinlabValueError, match="two views"):
            widgets.link_cameras(a)
    finally:
        for v in (a, b, *live):
            v.close()


def test_frozen_arrays_compare_whole_and_slice_to_plain_arrays():
    rng = np.random.default_rng(6)
    a = rng.normal(size=(5, 3))
    frozen = widgets.FrozenArray(a)
    assert frozen == a and not (frozen != a) and frozen != a + 1e-12 and frozen != a[:4]
    assert frozen != a.tolist()  # only arrays compare equal: a list is another kind of value
    row = frozen[2]
    assert type(row) is np.ndarray and (row == a[2]).all()  # element by element again
    assert type(frozen * 2) is np.ndarray and np.array_equal(frozen * 2, 2 * a)
    assert float(frozen.sum()) == pytest.approx(a.sum())
    with pytest.raises(ValueError, match="read-only"):
        frozen[0, 0] = 1.0
    copy = frozen.copy()
    copy[0, 0] = 1.0  # a copy is the caller's to change, and to assign back
    assert copy != frozen
