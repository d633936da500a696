"""The notebooks in a real browser: JupyterLab (default settings) + Debian's chromium + Playwright,
WebGL through SwiftShader (no GPU needed).

One JupyterLab server for all notebooks.  For each: open it at 1280x1000 with the file browser
open, run all cells, check that no cell wrote to stderr, that no control lies beyond the
notebook panel and that no widget (nor a group of bare live views with their controls, as in
notebooks 06 and 07) is taller than a laptop's notebook area; then for every live 3D view check
that it drew (not blank), that a mouse drag turns it, that each key press on its widget's drive
slider draws a new frame (``data-kinlab-frame``), and that the bone matrices the browser
uploaded equal kinlab's FK in the kernel.  IK views: a mouse drag of a goal moves the effector's
tip to it (checked in the kernel).  Timelines: the clip plays in the browser.  In the tour, the
mesh skinned on the GPU (read back) equals kinlab's LBS and DQS.  The server has loaded kinlab's
server extension (kinlab_jupyter).

Figures (latencies, playback rate) go to the JSON file ``$KINLAB_BROWSER_RESULTS`` when set
(benchmarks/bench_widgets.py sets it).  Skips only when chromium truly cannot be had; with
``KINLAB_REQUIRE_BROWSER=1`` (set by ``.ci/run``) a missing browser fails.

``test_bundle_is_rebuilt_from_its_sources`` rebuilds the committed three.js bundle from js/ with
npm and compares bytes (skipped without node; ``KINLAB_REQUIRE_NODE=1`` makes it required).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--use-angle=swiftshader",  # WebGL 2 in software: no GPU on CI machines
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 1000}


def _need(condition: bool, reason: str, env: str = "KINLAB_REQUIRE_BROWSER") -> None:
    if condition:
        return
    if os.environ.get(env) == "1":
        pytest.fail(f"{reason} ({env}=1: this test must run here)")
    pytest.skip(reason)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def need_lab() -> None:
    """Skip (fail where the browser test is required) unless chromium, playwright and JupyterLab are here."""
    _need(os.path.exists(CHROMIUM), f"chromium not found at {CHROMIUM} (apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _need(False, "playwright is not installed (it is in the dev extra)")
    pytest.importorskip("jupyterlab")


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    need_lab()
    with jupyter_lab(tmp_path_factory.mktemp("lab"), NOTEBOOKS) as server:
        yield server


@contextlib.contextmanager
def jupyter_lab(tmp: Path, notebooks: list[Path], server_config: dict | None = None):
    """A JupyterLab server on 127.0.0.1 serving copies of ``notebooks``, with a token and private
    config/runtime dirs (``server_config``: written there as jupyter_server_config.json); killed by
    PID on the way out."""
    work = tmp / "notebooks"
    work.mkdir()
    for nb in notebooks:  # a copy: the browser saves what it runs
        shutil.copy(nb, work / nb.name)
    dirs = {k: tmp / k.lower() for k in ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "IPYTHONDIR")}
    for d in dirs.values():
        d.mkdir()
    if server_config:
        (dirs["JUPYTER_CONFIG_DIR"] / "jupyter_server_config.json").write_text(json.dumps(server_config))
    env = dict(os.environ, **{k: str(v) for k, v in dirs.items()})
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    port, token = _free_port(), secrets.token_hex(16)
    log = open(tmp / "server.log", "w")  # closed below, after the server
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
         f"--LabApp.workspaces_dir={tmp / 'workspaces'}", "--LabApp.news_url=",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
         "--LabApp.expose_app_in_browser=True"]  # window.jupyterapp: the test runs code in the kernel
        + (["--allow-root"] if os.geteuid() == 0 else []),
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=2)
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    log_text = (tmp / "server.log").read_text()[-3000:]
                    raise RuntimeError(f"jupyter lab did not start: {log_text}") from None
                time.sleep(0.3)
        yield {"url": url, "token": token, "tmp": tmp}
    finally:
        _stop(server)
        log.close()


def _stop(server: subprocess.Popen) -> None:
    """Stop the server and the kernels it started (its own process group), by the server's PID."""
    for sig, wait in ((signal.SIGTERM, 15), (signal.SIGKILL, 5)):
        try:
            os.killpg(server.pid, sig)
        except ProcessLookupError:
            return
        try:
            server.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture(scope="module")
def browser_page(lab):
    with chromium_page(lab["tmp"]) as page:
        yield page


@contextlib.contextmanager
def chromium_page(tmp: Path):
    """A page of Debian's chromium at 1280x1000 (page.errors collects the page's errors)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp / "chromium-profile"), executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True,
            viewport=VIEWPORT,
        )  # fmt: skip
        try:
            page = context.new_page()
            page.errors = []
            page.on("pageerror", lambda e: page.errors.append(str(e)))
            yield page
        finally:
            context.close()


# In the page: run code in the notebook's kernel, return what it printed (or its error).
_KERNEL = """async (code) => {
  const panel = window.jupyterapp.shell.currentWidget;
  const future = panel.sessionContext.session.kernel.requestExecute({code, store_history: false});
  let out = "";
  future.onIOPub = (msg) => {
    const t = msg.header.msg_type;
    if (t === "stream") out += msg.content.text;
    if (t === "error") out += `${msg.content.ename}: ${msg.content.evalue}`;
  };
  await future.done;
  return out;
}"""

# In the page: controls of kinlab widgets whose right edge lies beyond the notebook panel.
_OVERFLOW = """() => {
  const panel = document.querySelector('.jp-NotebookPanel:not(.lm-mod-hidden) .jp-WindowedPanel-outer')
             || document.querySelector('.jp-NotebookPanel .jp-Notebook');
  const right = panel.getBoundingClientRect().right;
  const bad = [];
  const parts = ['.widget-inline-hbox', 'button', 'canvas', 'img', 'select'];
  const controls = ['.kinlab-widget', '.kinlab-group'].flatMap((box) => parts.map((p) => `${box} ${p}`));
  for (const el of document.querySelectorAll(controls.join(', '))) {
    const r = el.getBoundingClientRect();
    if (r.width > 0 && r.right > right + 1) bad.push(`${el.className || el.tagName}: right ${r.right} > ${right}`);
  }
  return bad;
}"""

# In the page: mark the outputs that show live views outside a kinlab widget (notebooks 06 and 07:
# LiveViews with controls of their own) "kinlab-group", to be checked as the widgets are.
_MARK_GROUPS = """() => {
  for (const out of document.querySelectorAll('.jp-OutputArea-output')) {
    if (out.querySelector('.kinlab-live') && !out.querySelector('.kinlab-widget')) out.classList.add('kinlab-group');
  }
}"""

# In the kernel (with `view`): the controls linked to a bare view's clip get the classes a
# TimelineWidget gives its own (its time slider is the one the test drives).
_TAG_LINKED = """for link, cls in zip(getattr(view, "_clip_links", []), ("kinlab-drive", "kinlab-play")):
    link.source[0].add_class(cls)
"""

NOTEBOOK_AREA = 680  # px: the notebook area's height at 1280x800 with the file browser open

# In the page: arm a timer on a view: key press -> the view's frame counter changes.
_ARM = """el => {
  window.__kl = {key: null, frame: null, start: +el.dataset.kinlabFrame};
  document.addEventListener('keydown', e => { if (window.__kl.key === null) window.__kl.key = e.timeStamp; },
                            {capture: true, once: true});
  new MutationObserver((m, obs) => { obs.disconnect(); window.__kl.frame = performance.now(); })
    .observe(el, {attributes: true, attributeFilter: ['data-kinlab-frame']});
}"""


def kernel(page, code: str) -> str:
    """Run ``code`` in the open notebook's kernel; what it printed (or its error)."""
    return page.evaluate(_KERNEL, code)


def _view(page, view_id: str, code: str) -> str:
    """Run ``code`` in the kernel with ``view`` bound to the live view ``view_id``."""
    prelude = (
        "import json, time, numpy as np, kinlab as kl\n"
        "from ipywidgets.widgets.widget import _instances\n"
        f"view = _instances[{view_id!r}]\n"
    )
    out = kernel(page, prelude + code)
    assert "Error" not in out, out
    return out.strip()


@contextlib.contextmanager
def notebook_page(folder: Path, name: str, cells: list[str], viewport: dict | None = None):
    """A notebook of code ``cells`` written to ``folder/name``, opened and run in JupyterLab +
    chromium (``viewport`` {"width", "height"} if given): yields the page."""
    need_lab()
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    path = folder / name
    nbformat.write(nb, path)
    with jupyter_lab(folder, [path]) as lab, chromium_page(folder) as page:
        if viewport:
            page.set_viewport_size(viewport)
        run_all(page, lab, path.name)
        yield page


def run_all(page, lab, name: str) -> None:
    """Open notebook ``name`` in JupyterLab, run all its cells, wait until the kernel is idle."""
    page.goto(f"{lab['url']}/lab/tree/{name}?token={lab['token']}&reset")
    page.wait_for_function("() => window.jupyterapp && document.querySelector('.jp-Notebook')", timeout=60_000)
    deadline = time.monotonic() + 60
    while not page.locator(".jp-StatusBar-Widget:has-text('| Idle')").count():
        dialog = page.locator(".jp-Dialog")
        if dialog.count():  # a fresh profile may ask which kernel to start: the notebook's own
            dialog.get_by_role("button", name="Select", exact=True).click()
        if time.monotonic() > deadline:
            raise AssertionError(f"{name}: the kernel did not become idle in 60 s")
        time.sleep(0.3)
    page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
    time.sleep(0.5)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        busy = page.locator(".jp-InputPrompt:has-text('[*]')").count()
        idle = page.locator(".jp-StatusBar-Widget:has-text('| Idle')").count()
        if not busy and idle:
            break
        time.sleep(0.5)
    else:
        raise AssertionError(f"{name}: cells still running after 120 s")


def _frame(view) -> int:
    return int(view.get_attribute("data-kinlab-frame"))


def _turns_under_a_drag(page, view, label: str) -> None:
    before = view.evaluate("el => [el.kinlab.camera(), el.kinlab.pixelStats()]")
    box = view.locator("canvas").bounding_box()
    page.mouse.move(box["x"] + 0.3 * box["width"], box["y"] + 0.85 * box["height"])
    page.mouse.down()
    page.mouse.move(box["x"] + 0.6 * box["width"], box["y"] + 0.75 * box["height"], steps=6)
    page.mouse.up()
    after = view.evaluate("el => [el.kinlab.camera(), el.kinlab.pixelStats()]")
    assert after[0] != before[0] and after[1]["hash"] != before[1]["hash"], f"{label}: a drag did not turn the view"
    assert after[1]["std"] > 5, f"{label}: blank after turning ({after[1]})"
    view.locator(".kinlab-reset").click()


def _frames_per_key(page, widget, view, label: str) -> list[float]:
    """Key presses on the drive slider: each draws a new frame; returns press -> frame ms."""
    handle = widget.locator(".kinlab-drive .noUi-handle").first
    latencies = []
    for press in range(4):
        handle.focus()
        view.evaluate(_ARM)
        page.keyboard.press("ArrowRight" if press % 2 == 0 else "ArrowLeft")
        page.wait_for_function("() => window.__kl.frame !== null", timeout=30_000)
        t = page.evaluate("() => window.__kl")
        latencies.append(t["frame"] - t["key"])
        time.sleep(0.05)
    return latencies


def _matrices_are_fk(page, view, label: str) -> None:
    """What the browser uploaded: FK of the kernel's pose, or of the clip frame it shows.  A pose
    shown from angles: the browser's own FK (double precision) is kinlab's to 1e-6, and the
    kernel has heard of the angles that linked sliders set in the browser.  Read again while a
    pose is on its way (an IK widget's full solve, once its slider has rested)."""
    for _ in range(10):
        M, fk, angles, shown = view.evaluate(
            "el => [el.kinlab.boneMatrices(), el.kinlab.forwardKinematics(), el.kinlab.poseAngles(),"
            " el.kinlab.shownFrame()]"
        )
        errors = _view(
            page,
            view.get_attribute("data-kinlab-id"),
            f"angles = np.array({angles}).reshape(-1, 3)\n"
            "for _ in range(40):  # the sliders' values reach the kernel on their own comms\n"
            f"    if {shown} >= 0 or np.array_equal(view.xzx, angles): break\n"
            "    time.sleep(0.05)\n"
            f"T = kl.forward_kinematics(view.skel, view.xzx) if {shown} < 0 else view.baked.T[{shown}]\n"
            f"M = np.array({M}).reshape(-1, 4, 4).transpose(0, 2, 1)\n"
            f"fk = np.array({fk}).reshape(-1, 4, 4).transpose(0, 2, 1)\n"
            f"fk_err = float(np.abs(fk - T).max()) if {shown} < 0 and not view.matrices else 0.0\n"
            f"angle_err = float(np.abs(view.xzx - angles).max()) if {shown} < 0 else 0.0\n"
            "print(float(np.abs(M - T).max()), fk_err, angle_err)",
        )
        err, fk_err, angle_err = map(float, errors.split())
        if err < 1e-5 and fk_err < 1e-6 and angle_err == 0:
            return
        time.sleep(0.2)
    assert err < 1e-5, f"{label}: the browser's bone matrices differ from kinlab's FK by {err}"
    assert fk_err < 1e-6, f"{label}: the browser's FK differs from kinlab's by {fk_err}"
    assert angle_err == 0, f"{label}: the kernel's angles differ from the browser's by {angle_err}"


def _skinned_like_kinlab(page, widget, view, label: str) -> None:
    """The GPU's skinned vertices (read back) equal kinlab's LBS, then DQS after pressing DQS."""
    for method in ("lbs", "dqs"):
        if method == "dqs":
            frame = _frame(view)
            widget.get_by_role("button", name="DQS", exact=True).click()
            page.wait_for_function(f"el => +el.dataset.kinlabFrame > {frame}", arg=view.element_handle())
        path = Path(os.environ.get("TMPDIR", "/tmp")) / f"kinlab-skinned-{os.getpid()}.json"
        path.write_text(json.dumps(view.evaluate("el => el.kinlab.skinnedPositions()")))
        err = _view(
            page,
            view.get_attribute("data-kinlab-id"),
            f"P = np.array(json.load(open({str(path)!r})))\n"
            f"print(float(np.abs(P - view.rig.deform(view.skel.xzx, method={method!r})).max()))",
        )
        path.unlink()
        assert float(err) < 1e-4, f"{label}: the GPU's {method} differs from kinlab's by {err}"


def _drag_goal(page, view, label: str) -> dict:
    """Drag goal 0 with the mouse; the kernel's pose then puts the effector's tip on it.  Returns
    the view's drag latencies (``drag``: pointer event -> pose drawn, ms; ``trace``: the page
    times of each answered request's stages)."""
    vid = view.get_attribute("data-kinlab-id")
    before = json.loads(_view(page, vid, "print(json.dumps(kl.tips(view.skel, view._effectors).tolist()))"))
    g = view.evaluate("el => el.kinlab.goalScreen(0)")
    page.mouse.move(g["x"], g["y"])
    page.mouse.down()
    for i in range(1, 25):
        page.mouse.move(g["x"] - 3 * i, g["y"] + 2 * i)
        time.sleep(1 / 60)
    page.mouse.up()
    page.wait_for_function(
        "el => el.kinlab.latencies().drag.length > 0 && el.kinlab.pendingDrags() === 0",
        arg=view.element_handle(), timeout=30_000,
    )  # fmt: skip
    out = _view(
        page,
        vid,
        "goals = np.frombuffer(view.goals, np.float32).reshape(-1, 3)\n"
        f"before = np.linalg.norm(np.array({before})[0] - goals[0])\n"
        "after = np.linalg.norm(kl.tips(view.skel, view._effectors)[0] - goals[0])\n"
        "print(before, after)",
    )
    before_d, after_d = map(float, out.split())
    assert before_d > 0.02, f"{label}: the drag did not move the goal ({before_d})"
    assert after_d < 0.1 * before_d, f"{label}: the tip did not follow the goal ({before_d} -> {after_d})"
    return view.evaluate("el => el.kinlab.latencies()")


def _plays(page, widget, view, label: str) -> float:
    """Press play: the browser plays the baked clip by itself; returns frames per second."""
    play = widget.locator(".kinlab-play")
    play.click()
    time.sleep(2.0)  # at least: the rate is measured over 2 s or more, and 10 frames or more
    try:
        page.wait_for_function("el => el.kinlab.playStats().frames >= 10", arg=view.element_handle(), timeout=30_000)
    finally:
        stats = view.evaluate("el => el.kinlab.playStats()")
        play.click()
    assert stats["frames"] >= 10, f"{label}: the clip did not play ({stats})"
    # playing, the browser tells the kernel the time only now and then; paused, at once: where it stopped
    time.sleep(0.5)
    shown = view.evaluate("el => el.kinlab.shownTime()")
    told = float(_view(page, view.get_attribute("data-kinlab-id"), "print(repr(view.time))"))
    assert told == pytest.approx(shown, abs=1e-9), f"{label}: paused at {shown} s, the kernel heard {told} s"
    return 1000 * stats["frames"] / (stats["now"] - stats["started"])


def test_the_server_loads_kinlabs_extension(lab):
    """pip installed the config that enables kinlab_jupyter (kernel websockets without Nagle's
    delay, which held a drag's answers back ~40 ms) in this environment, and the server loaded it."""
    config = Path(sys.prefix) / "etc" / "jupyter" / "jupyter_server_config.d" / "kinlab.json"
    _need(config.exists(), f"kinlab is not pip-installed in this environment ({config} missing)")
    log = (lab["tmp"] / "server.log").read_text()
    assert "kinlab: kernel websockets send without Nagle's delay" in log, log[-3000:]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_in_browser(browser_page, lab, notebook):
    page, name = browser_page, notebook.name
    page.errors.clear()
    run_all(page, lab, name)
    shots = os.environ.get("KINLAB_BROWSER_SHOTS")
    if shots:
        page.screenshot(path=os.path.join(shots, f"{notebook.stem}.png"))
    errors = page.locator("[data-mime-type='application/vnd.jupyter.stderr']")
    assert errors.count() == 0, f"{name}: a cell wrote to stderr:\n" + "\n---\n".join(errors.all_inner_texts())[:4000]
    failed = page.locator(".kinlab-widget .kinlab-error")
    assert failed.count() == 0, f"{name}: a widget reported an error: {failed.all_inner_texts()}"
    page.wait_for_function(
        "n => document.querySelectorAll('.kinlab-widget .kinlab-live[data-kinlab-frame]').length >= n"
        " && [...document.querySelectorAll('.kinlab-live')].every(e => +e.dataset.kinlabFrame > 0)",
        arg=page.locator(".kinlab-widget").count(), timeout=60_000,
    )  # fmt: skip
    page.evaluate(_MARK_GROUPS)
    for view in page.locator(".kinlab-group .kinlab-live").all():
        _view(page, view.get_attribute("data-kinlab-id"), _TAG_LINKED)
    widgets = page.locator(".kinlab-widget, .kinlab-group")  # in page order
    assert widgets.count() > 0, f"{name}: no live view"
    results = []
    for i in range(widgets.count()):
        widget = widgets.nth(i)
        widget.evaluate("el => el.scrollIntoView({block: 'start'})")  # the notebook lays out lazily
        time.sleep(0.3)
        label = f"{name} widget {i}"
        overflow = page.evaluate(_OVERFLOW)
        assert not overflow, f"{label}: controls beyond the notebook panel at 1280 px: {overflow[:5]}"
        height = widget.bounding_box()["height"]
        assert height <= NOTEBOOK_AREA, f"{label}: {height:.0f} px tall, over the {NOTEBOOK_AREA} px notebook area"
        assert widget.locator(".kinlab-drive .noUi-handle").count(), f"{label}: no slider drives its views"
        views = widget.locator(".kinlab-live")
        for j in range(views.count()):
            stats = views.nth(j).evaluate("el => el.kinlab.pixelStats()")
            assert stats["std"] > 5, f"{label} view {j}: blank ({stats})"
        view = views.first
        _turns_under_a_drag(page, view, label)
        result = {"notebook": notebook.stem, "widget": i, "key_to_frame_ms": _frames_per_key(page, widget, view, label)}
        _matrices_are_fk(page, view, label)
        if view.evaluate("el => el.kinlab.draggable()"):
            drag = _drag_goal(page, view, label)
            result["drag_to_pose_ms"], result["drag_trace"] = drag["drag"], drag["trace"]
        if widget.locator(".kinlab-play").count():
            result["playback_fps"] = _plays(page, widget, view, label)
        if notebook.stem.startswith("00") and i == 0:
            _skinned_like_kinlab(page, widget, view, label)
        results.append(result)
        if shots:
            widget.screenshot(path=os.path.join(shots, f"{notebook.stem}-widget{i}.png"))
    assert not page.errors, f"{name}: errors in the page: {page.errors[:3]}"
    _record(results)
    page.evaluate("() => window.jupyterapp.commands.execute('kernelmenu:shutdown')")


def _record(results: list[dict]) -> None:
    if not os.environ.get("KINLAB_BROWSER_RESULTS"):
        return
    out = Path(os.environ["KINLAB_BROWSER_RESULTS"])
    old = json.loads(out.read_text()) if out.exists() else {}
    for r in results:
        old[f"{r['notebook']}#{r['widget']}"] = r
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")


# node: the browser's FK module (js/src/fk.js) posing skeletons given as LiveView sends them.
_NODE_FK = """
import { Kinematics } from %s;
const chunks = [];
for await (const c of process.stdin) chunks.push(c);
const b64 = (s) => Buffer.from(s, "base64");
const typed = (Type, s) => {
  const b = b64(s);
  return new Type(b.buffer, b.byteOffset, b.length / Type.BYTES_PER_ELEMENT);
};
const out = JSON.parse(Buffer.concat(chunks).toString()).map(({ parents, rest, rest_inverse, poses }) => {
  const kin = new Kinematics(typed(Int32Array, parents), typed(Float64Array, rest), typed(Float64Array, rest_inverse));
  return poses.map((a) => Array.from(kin.pose(Float64Array.from(a))));
});
process.stdout.write(JSON.stringify(out));
"""


def _random_skeleton(rng, n: int):
    """A random tree of n bones whose parents are listed after their children (and some roots)."""
    import kinlab as kl

    parent = np.array([-1] + [int(rng.integers(0, i)) if rng.random() > 0.1 else -1 for i in range(1, n)])
    perm = rng.permutation(n)[::-1]  # new index of bone i: a parent tends to land after its children
    new_of = np.empty(n, int)
    new_of[perm] = np.arange(n)
    new_parent = np.where(parent[perm] < 0, -1, new_of[np.maximum(parent[perm], 0)])
    tails, tips = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    twists = rng.uniform(-90, 90, n)
    rest = np.stack([kl.rest_transform(a, b, twist=w) for a, b, w in zip(tails, tips, twists, strict=True)])
    return kl.Skeleton(new_parent, rest, np.linalg.norm(tips - tails, axis=1))


def test_browser_forward_kinematics_is_kinlabs(tmp_path):
    """The FK module the view runs (js/src/fk.js, under node) gives kinlab's forward_kinematics to
    1e-6 from the state LiveView sends (parents, rest transforms, angles): on the demo rigs and on
    random trees with parents listed after their children."""
    import base64

    import kinlab as kl
    from kinlab.notebook.live import LiveView

    node = shutil.which("node")
    _need(bool(node), "node is needed to run the browser's FK module", env="KINLAB_REQUIRE_NODE")
    rng = np.random.default_rng(7)
    skeletons = [kl.demo_rig(name).skeleton for name in kl.demo_rigs()]
    skeletons += [_random_skeleton(rng, int(n)) for n in rng.integers(2, 40, 12)]
    assert any((s.parent > np.arange(s.n_bones)).any() for s in skeletons)  # parents after children
    cases, expected = [], []
    for skel in skeletons:
        state = LiveView(kl.Rig(skel), mesh=False, skeleton=False).skeleton
        lo, hi = np.maximum(skel.xzx_min, -180), np.minimum(skel.xzx_max, 180)
        poses = np.concatenate([rng.uniform(-180, 180, (3, skel.n_bones, 3)), rng.uniform(lo, hi, (2, *lo.shape))])
        cases.append({k: base64.b64encode(state[k]).decode() for k in ("parents", "rest", "rest_inverse")})
        cases[-1]["poses"] = poses.reshape(len(poses), -1).tolist()
        expected.append(kl.forward_kinematics(skel, poses))
    script = tmp_path / "fk.mjs"
    script.write_text(_NODE_FK % json.dumps((ROOT / "js" / "src" / "fk.js").as_uri()))
    run = subprocess.run([node, str(script)], input=json.dumps(cases), capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    for got, T, skel in zip(json.loads(run.stdout), expected, skeletons, strict=True):
        M = np.array(got).reshape(len(T), skel.n_bones, 4, 4).transpose(0, 1, 3, 2)  # column-major
        np.testing.assert_allclose(M, T, atol=1e-6, err_msg=f"{skel}")


def test_bundle_is_rebuilt_from_its_sources(tmp_path):
    """The committed kinlab/notebook/static/*.js are what js/ builds (npm ci: the lockfile's
    versions; esbuild's output is deterministic)."""
    npm, node = shutil.which("npm"), shutil.which("node")
    _need(bool(npm and node), "node and npm are needed to rebuild the bundle", env="KINLAB_REQUIRE_NODE")
    src = tmp_path / "js"
    shutil.copytree(ROOT / "js", src, ignore=shutil.ignore_patterns("node_modules"))
    subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=src, check=True, capture_output=True, timeout=300)
    out = tmp_path / "out"
    subprocess.run([node, "build.mjs", str(out)], cwd=src, check=True, capture_output=True, timeout=120)
    static = ROOT / "kinlab" / "notebook" / "static"
    for name in ("live.js", "loader.js"):
        assert (out / name).read_bytes() == (static / name).read_bytes(), f"{name} differs from js/: run npm run build"
