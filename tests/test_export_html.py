"""``kinlab export-html``: static pages whose live views play without a kernel, with nothing
fetched from outside the site's folder.

A small notebook written here (a timeline, a pose widget, an IK widget, a weights widget and some
math) is
exported through the command line, once run by a kernel and once from its saved widget state
(``--no-execute``).  Each page is opened in Debian's chromium (Playwright) from disk with every
request outside the site's folder refused, and checked: no page errors, every 3D view drawn
(not blank) and turned by a drag, a clip that plays when its play button is pressed (the frame
counter rises), a slider that redraws, the math typeset, and the controls that need a kernel
disabled.  ``test_export_notebooks`` (``KINLAB_EXPORT_NOTEBOOKS=1``: it runs every course
notebook, 4.4 minutes on two busy shared cores) does the same for every course notebook.

``test_embed_is_rebuilt_from_its_sources`` rebuilds the pages' script and stylesheet from js/
with npm and compares bytes (skipped without node; ``KINLAB_REQUIRE_NODE=1`` makes it required).
"""

from __future__ import annotations

import fnmatch
import html.parser
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

pytest.importorskip("nbclient")
pytest.importorskip("anywidget")

import nbformat
import numpy as np
from test_browser import CHROMIUM, _frame, _need, _turns_under_a_drag, chromium_page

import kinlab as kl
from kinlab.cli import main
from kinlab.notebook import export

ROOT = Path(__file__).resolve().parents[1]
STATIC = ROOT / "kinlab" / "notebook" / "static"

CELLS = [
    ("markdown", "# A small page\n\nForward kinematics, $T_i = T_{p(i)} \\, {}^{r}T_i \\, R(\\theta_i)$, and\n\n"
                 "$$E(a) = \\sum_k \\lVert \\mathrm{tip}_k(a) - \\hat x_k \\rVert^2$$\n\n"
                 "within the limits, $a_\\min \\le a \\le a_\\max$ (braces left out, as Jupyter's MathJax allows)"),
    ("code", "import kinlab as kl\nrig = kl.demo_rig('robot-arm')\nkl.TimelineWidget(rig, size=(400, 300))"),
    ("code", "kl.PoseWidget(kl.demo_rig('finger'), size=(400, 300))"),
    ("code", "kl.IKWidget(rig, size=(400, 300))"),
    ("code", "kl.WeightsWidget(kl.demo_rig('finger'), size=(600, 200))"),
]  # fmt: skip
# The controls of the small page's widgets, by label: those that work without a kernel (linked
# in the browser: the time and play, pose angles, the twist) and those that need it (disabled)
CONTROLS = [
    ({"play", "t (s)"},
     {"linearCatmull-RomTCB", "tension", "continuity", "bias", "bone", "key at", "delete", "θ1", "θ2", "θ3",
      "set key at t", "move key to t"}),
    ({"θ1 twist", "θ2 bend", "θ3 twist"}, {"bone", "LBSDQS", "reset pose"}),
    (set(), {"goal", "x", "y", "z", "solver", "iterations", "replay"}),
    ({"twist"}, {"bone", "weights"}),
]  # fmt: skip
# a widget's controls (the outer element of each): [label, needs the kernel]
_CONTROLS = """w => [...w.querySelectorAll('.lm-Widget')].filter(el => el.matches(
    '.widget-slider, .widget-dropdown, .widget-button, .widget-toggle-button, .widget-toggle-buttons, .widget-text'))
  .map(el => [(el.querySelector('.widget-label')?.textContent || el.textContent).trim(),
              el.classList.contains('kinlab-needs-kernel')])"""


def _notebook(path: Path, cells=CELLS) -> Path:
    nb = nbformat.v4.new_notebook()
    make = {"markdown": nbformat.v4.new_markdown_cell, "code": nbformat.v4.new_code_cell}
    nb.cells = [make[kind](src) for kind, src in cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)
    return path


def _saved_with_widget_state(src: Path, dst: Path) -> Path:
    """Run ``src`` and save it with its widget state, as Jupyter's "save widget state" does."""
    from nbclient import NotebookClient

    nb = nbformat.read(src, as_version=4)
    NotebookClient(
        nb, timeout=300, store_widget_state=True, resources={"metadata": {"path": str(src.parent)}}
    ).execute()
    nbformat.write(nb, dst)
    return dst


class _Page(html.parser.HTMLParser):
    """A page's references (every src and href) and its <script> elements (type -> text)."""

    def __init__(self, page: Path) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.scripts: dict[str, str] = {}
        self._type: str | None = None
        self.feed(page.read_text(encoding="utf-8"))

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.refs += [attrs[k] for k in ("src", "href") if attrs.get(k)]
        self._type = attrs.get("type") if tag == "script" else None

    def handle_data(self, data):
        if self._type:
            self.scripts.setdefault(self._type, data)
            self._type = None


def _page_state(page: Path, mime: str = export.STATE_MIME) -> dict:
    """The JSON of the page's <script type=mime>."""
    return json.loads(_Page(page).scripts[mime])


@pytest.fixture(scope="module")
def sites(tmp_path_factory):
    """The small notebook exported twice: run here (``executed``) and from its saved state (``saved``)."""
    tmp = tmp_path_factory.mktemp("export")
    src = _notebook(tmp / "small.ipynb")
    assert main(["export-html", str(src), "--out", str(tmp / "executed")]) == 0
    (tmp / "saved").mkdir()
    saved = _saved_with_widget_state(src, tmp / "saved" / "small.ipynb")
    assert main(["export-html", str(saved), "--out", str(tmp / "from-state"), "--no-execute"]) == 0
    return {"executed": tmp / "executed", "saved": tmp / "from-state", "notebook": saved}


def test_site_layout(sites):
    for site in (sites["executed"], sites["saved"]):
        assert sorted(p.name for p in site.iterdir()) == ["_kinlab", "index.html", "small.html"]
        for name in export.SITE_FILES:  # the package's files, as built from js/
            assert (site / export.ASSETS / name).read_bytes() == (STATIC / name).read_bytes()
        assert ".jp-Notebook" in (site / export.ASSETS / "lab.css").read_text(encoding="utf-8")
        banner = export.BANNER.format(name="small.ipynb")
        assert banner in (site / "small.html").read_text(encoding="utf-8")
        index = (site / "index.html").read_text(encoding="utf-8")
        assert '<a href="small.html">A small page</a>' in index
        for page in (site / "index.html", site / "small.html"):
            refs = _Page(page).refs
            outside = [r for r in refs if not r.startswith("#") and not (site / r.split("#")[0]).is_file()]
            assert not outside, f"{page.name} refers to files outside the site: {outside}"
            assert f"{export.ASSETS}/embed.js" in refs or page.name == "index.html"


def test_page_state_is_prepared_for_no_kernel(sites):
    """The three.js bundle is not in the page (the site's script has it); the IK view cannot be
    dragged and is named for the note; the page's size stays small (six views' meshes: 1.1 MB;
    the bundle once more would take it past 1.7 MB)."""
    page = sites["executed"] / "small.html"
    assert page.stat().st_size < 1.4e6, f"{page}: {page.stat().st_size / 1e6:.2f} MB"
    models = _page_state(page)["state"]
    live = {i: m["state"] for i, m in models.items() if "_runtime" in m["state"]}
    assert len(live) == 6
    for s in live.values():
        assert s["_esm"] == export.STATIC_ESM
        runtime = s["_runtime"].removeprefix("IPY_MODEL_")
        assert models[runtime]["state"]["code"] == ""
    goal_views = _page_state(page, export.PAGE_MIME)["goal_views"]
    with_goals = [i for i in live for b in models[i]["buffers"] if b["path"] == ["goals"] and b["data"]]
    assert goal_views == with_goals  # the IK view: the one with goals (binary traits travel as buffers)
    assert all(not s["draggable"] for s in live.values())


def test_no_execute_uses_the_saved_state(sites):
    """--no-execute: the page holds the notebook's saved widget models, the views the same data."""
    saved = nbformat.read(sites["notebook"], as_version=4).metadata.widgets[export.STATE_MIME]["state"]
    page = _page_state(sites["saved"] / "small.html")["state"]
    assert page.keys() == saved.keys()
    for model_id, model in saved.items():
        if "_runtime" in model["state"]:
            assert page[model_id]["buffers"] == model["buffers"]  # meshes, poses and clips as saved


def test_no_execute_without_widget_state_says_so(browser, sites, tmp_path, capsys):
    nb = nbformat.read(sites["notebook"], as_version=4)
    del nb.metadata["widgets"]
    src = tmp_path / "stateless.ipynb"
    nbformat.write(nb, src)
    assert main(["export-html", str(src), "--out", str(tmp_path / "site"), "--no-execute"]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "stateless.ipynb: saved without widget state, so its 4 widget(s) are left out" in err
    assert export.STATE_MIME not in _Page(tmp_path / "site" / "stateless.html").scripts
    browser.errors.clear()
    assert not _open_offline(browser, tmp_path / "site", "stateless.html")
    assert browser.locator(".kinlab-static-missing").count() == 4 and not browser.errors  # where each widget was
    assert "LiveView object" not in (tmp_path / "site" / "stateless.html").read_text(encoding="utf-8")


def _state(models: dict) -> dict:
    return {"version_major": 2, "version_minor": 0, "state": models}


def _model(name: str, module: str = "@jupyter-widgets/controls", **state) -> dict:
    return {"model_name": name, "model_module": module, "model_module_version": "2.0.0", "state": state}


def test_static_state_disables_only_what_needs_the_kernel():
    bundle = (STATIC / "live.js").read_text(encoding="utf-8")
    models = {
        "rt": _model("WidgetModel", "@jupyter-widgets/base", code=bundle),
        "rt2": _model("WidgetModel", "@jupyter-widgets/base", code="another kinlab's bundle"),
        "view": _model("AnyModel", "anywidget", _runtime="IPY_MODEL_rt", _esm="loader", draggable=True),
        "old": _model("AnyModel", "anywidget", _runtime="IPY_MODEL_rt2", _esm="loader", draggable=False),
        "time": _model("FloatSliderModel", disabled=False),
        "play": _model("ToggleButtonModel", disabled=False),
        "picker": _model("DropdownModel", disabled=False, _dom_classes=["x"]),
        "button": _model("ButtonModel", disabled=False),
        "follower": _model("IntSliderModel", disabled=False),
        "leader": _model("IntSliderModel", disabled=False),
        "link": _model("LinkModel", source=["IPY_MODEL_time", "value"], target=["IPY_MODEL_view", "time"]),
        "link2": _model("LinkModel", source=["IPY_MODEL_play", "value"], target=["IPY_MODEL_view", "playing"]),
        "dlink": _model(
            "DirectionalLinkModel", source=["IPY_MODEL_leader", "value"], target=["IPY_MODEL_follower", "value"]
        ),
        "label": _model("HTMLModel", value="status"),
    }  # fmt: skip
    state = _state(models)
    page = export.static_state(state)
    s = {i: m["state"] for i, m in state["state"].items()}
    assert page == {"goal_views": ["view"]}
    assert s["rt"]["code"] == "" and s["view"]["_esm"] == export.STATIC_ESM and not s["view"]["draggable"]
    assert s["rt2"]["code"] == "another kinlab's bundle" and s["old"]["_esm"] == "loader"  # runs its own bundle
    assert {i for i, v in s.items() if v.get("disabled")} == {"picker", "button", "follower"}
    for i in ("picker", "button", "follower"):
        assert s[i]["tooltip"] == export.NEEDS_KERNEL and "kinlab-needs-kernel" in s[i]["_dom_classes"]
    assert s["picker"]["_dom_classes"][0] == "x" and "disabled" not in s["label"]


def test_bad_sources(tmp_path):
    with pytest.raises(export.ExportError, match="does not exist"):
        export.export_html(tmp_path / "missing.ipynb", tmp_path / "out")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(export.ExportError, match=r"notes\.txt is not a notebook"):
        export.export_html(tmp_path / "notes.txt", tmp_path / "out")
    with pytest.raises(export.ExportError, match=r"no \.ipynb notebooks in the folder"):
        export.export_html(tmp_path, tmp_path / "out")
    (tmp_path / "broken.ipynb").write_text("{not json")
    with pytest.raises(export.ExportError, match=r"broken\.ipynb: not a readable notebook"):
        export.export_html(tmp_path / "broken.ipynb", tmp_path / "out", execute=False)
    with pytest.raises(export.KinlabValueError, match="timeout"):
        export.export_html(tmp_path / "broken.ipynb", tmp_path / "out", timeout=0)


def test_a_failing_cell_names_the_notebook(tmp_path, capsys):
    src = _notebook(tmp_path / "fails.ipynb", [("code", "1 / 0")])
    assert main(["export-html", str(src), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "kinlab export-html: error:" in err and "fails.ipynb: a cell failed" in err and "ZeroDivisionError" in err
    assert not (tmp_path / "out" / "fails.html").exists()


# -- in the browser -------------------------------------------------------------------------------


def _open_offline(page, site: Path, name: str) -> list[str]:
    """Open ``site/name`` from disk with every request outside ``site`` refused; returns the
    refused requests (checked empty by the caller once the page has been used)."""
    inside = site.resolve().as_uri() + "/"
    refused: list[str] = []

    def route(r):
        if r.request.url.startswith(inside):
            r.continue_()
        else:
            refused.append(r.request.url)
            r.abort()

    page.unroute("**/*")
    page.route("**/*", route)
    page.goto(inside + name)
    page.wait_for_function("document.body.dataset.kinlabWidgets", timeout=120_000)
    assert page.evaluate("document.body.dataset.kinlabWidgets") in ("rendered", "none"), page.errors
    return refused


# the inputs of a control element (itself included): whether each is disabled
_DISABLED = """el => [el, ...el.querySelectorAll('*')].filter(e => e.matches('input, button, select, .noUi-target'))
  .map(e => e.disabled === true || e.hasAttribute('disabled'))"""


def _check_page(page, site: Path, name: str) -> dict:
    """The offline checks of one page; returns what it found (views, clips played, sliders)."""
    page.errors.clear()
    refused = _open_offline(page, site, name)
    page.wait_for_function(
        "() => [...document.querySelectorAll('.kinlab-live')].every(e => +e.dataset.kinlabFrame > 0)", timeout=120_000
    )
    assert page.locator(".katex-error").count() == 0, page.locator(".katex-error").all_inner_texts()
    found = {"views": 0, "played": 0, "slid": 0, "math": page.locator(".katex").count()}
    widgets = page.locator(".kinlab-widget")
    for i in range(widgets.count()):
        widget, label = widgets.nth(i), f"{name} widget {i}"
        widget.evaluate("el => el.scrollIntoView({block: 'start'})")
        views = widget.locator(".kinlab-live")
        for j in range(views.count()):
            stats = views.nth(j).evaluate("el => el.kinlab.pixelStats()")
            assert stats["std"] > 5, f"{label} view {j}: blank ({stats})"
            _turns_under_a_drag(page, views.nth(j), f"{label} view {j}")
            found["views"] += 1
        view = views.first
        for k, control in enumerate(widget.locator(".kinlab-needs-kernel").all()):  # greyed out, saying why
            disabled = control.evaluate(_DISABLED)
            assert disabled and all(disabled), f"{label}: a control that needs the kernel is not disabled"
            if k == 0:
                control.hover()
                hint = control.evaluate("el => getComputedStyle(el, '::after').content")
                assert hint == json.dumps(export.NEEDS_KERNEL), f"{label}: the hint says {hint}"
        if view.evaluate("el => el.kinlab.draggable()"):
            raise AssertionError(f"{label}: goals can be dragged without a kernel")
        if widget.locator(".kinlab-static-note").count():
            assert export.NEEDS_KERNEL in widget.locator(".kinlab-static-note").inner_text()
        play = widget.locator(".kinlab-play:not(.kinlab-needs-kernel)")
        if play.count():
            frame = _frame(view)
            play.click()
            time.sleep(1.5)
            played = view.evaluate("el => el.kinlab.playStats().frames")
            play.click()
            assert played >= 5 and _frame(view) > frame, f"{label}: the clip did not play ({played} frames)"
            found["played"] += 1
        drive = widget.locator(".kinlab-drive:not(.kinlab-needs-kernel) .noUi-handle")
        if drive.count():
            frame, before = _frame(view), view.evaluate("el => el.kinlab.boneMatrices()")
            drive.first.focus()
            page.keyboard.press("ArrowRight")
            page.wait_for_function(f"el => +el.dataset.kinlabFrame > {frame}", arg=view.element_handle())
            assert view.evaluate("el => el.kinlab.boneMatrices()") != before, f"{label}: the slider drew the same pose"
            found["slid"] += 1
    assert not page.errors, f"{name}: errors in the page: {page.errors[:3]}"
    assert not refused, f"{name}: requested outside the site: {refused[:5]}"
    return found


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    _need(os.path.exists(CHROMIUM), f"chromium not found at {CHROMIUM} (apt-get install -y chromium)")
    pytest.importorskip("playwright.sync_api")
    with chromium_page(tmp_path_factory.mktemp("chromium")) as page:
        yield page


@pytest.mark.parametrize("which", ["executed", "saved"])
def test_pages_play_offline(browser, sites, which):
    found = _check_page(browser, sites[which], "small.html")
    assert found["views"] == 6 and found["played"] == 1 and found["slid"] == 3 and found["math"] == 3, found
    widgets = browser.locator(".kinlab-widget")
    for i, (works, needs) in enumerate(CONTROLS):
        controls = widgets.nth(i).evaluate(_CONTROLS)
        got = ({label for label, kernel in controls if not kernel}, {label for label, kernel in controls if kernel})
        assert got == (works, needs), f"widget {i}: (without a kernel, needing one) = {got}"
    # the pose widget's slider moved the finger, posed by the browser's FK: kinlab's, without a kernel
    view = browser.locator(".kinlab-widget").nth(1).locator(".kinlab-live")
    angles, fk = view.evaluate("el => [el.kinlab.poseAngles(), el.kinlab.forwardKinematics()]")
    skel = kl.demo_rig("finger").skeleton
    assert np.abs(np.reshape(angles, (-1, 3))).max() > 0, "the slider left the finger at rest"
    T = kl.forward_kinematics(skel, np.reshape(angles, (-1, 3)))
    np.testing.assert_allclose(np.reshape(fk, (-1, 4, 4)).transpose(0, 2, 1), T, atol=1e-6)


@pytest.mark.skipif(
    os.environ.get("KINLAB_EXPORT_NOTEBOOKS") != "1", reason="slow (runs every notebook): KINLAB_EXPORT_NOTEBOOKS=1"
)
def test_export_notebooks(browser, tmp_path):
    """``kinlab export-html notebooks --out site``: every page passes the offline checks; some play
    a clip and some redraw on a slider."""
    shutil.copytree(ROOT / "notebooks", tmp_path / "notebooks")  # they write files beside themselves
    assert main(["export-html", str(tmp_path / "notebooks"), "--out", str(tmp_path / "site")]) == 0
    pages = sorted(p.name for p in (tmp_path / "site").glob("[0-9]*.html"))
    assert pages == sorted(p.with_suffix(".html").name for p in (ROOT / "notebooks").glob("[0-9]*.ipynb"))
    found = {name: _check_page(browser, tmp_path / "site", name) for name in pages}
    for name in pages:
        size = (tmp_path / "site" / name).stat().st_size
        assert size < 2e6, f"{name}: {size / 1e6:.2f} MB"
    assert sum(f["played"] > 0 for f in found.values()) >= 2, found
    assert sum(f["slid"] > 0 for f in found.values()) >= 3, found


def test_site_files_are_package_data():
    """pip installs what a site needs: every shared file matches the notebook layer's package data."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for name in export.SITE_FILES:
        assert any(fnmatch.fnmatch(f"static/{name}", pattern) for pattern in data["kinlab.notebook"]), name


def test_embed_is_rebuilt_from_its_sources(tmp_path):
    """The committed static/embed.js and embed.css are what js/ builds (npm ci: the lockfile's
    versions; esbuild's output is deterministic)."""
    npm, node = shutil.which("npm"), shutil.which("node")
    _need(bool(npm and node), "node and npm are needed to rebuild the bundle", env="KINLAB_REQUIRE_NODE")
    src = tmp_path / "js"
    shutil.copytree(ROOT / "js", src, ignore=shutil.ignore_patterns("node_modules"))
    subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=src, check=True, capture_output=True, timeout=600)
    subprocess.run([node, "build.mjs", str(tmp_path / "out")], cwd=src, check=True, capture_output=True, timeout=300)
    for name in export.SITE_FILES:
        built = (tmp_path / "out" / name).read_bytes()
        assert built == (STATIC / name).read_bytes(), f"{name} differs from js/: run npm run build in js/"
