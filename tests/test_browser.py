"""The notebooks in a real browser: JupyterLab (default settings) + Debian's chromium + Playwright.

For each notebook: open it, run all cells, check that no cell printed an error or to stderr, then
press a key on the drive slider of every kinlab widget and check that its 3D picture changes and
is not blank.  Latencies (key press -> new picture loaded) are written to the JSON file
``$KINLAB_BROWSER_RESULTS`` when that is set (benchmarks/bench_widgets.py sets it).

Skips only when chromium truly cannot be had (no /usr/bin/chromium and no apt-get run by
``.ci/run``); with ``KINLAB_REQUIRE_BROWSER=1`` (set by ``.ci/run``) a missing browser fails.
"""

from __future__ import annotations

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

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]


def _need(condition: bool, reason: str) -> None:
    if condition:
        return
    if os.environ.get("KINLAB_REQUIRE_BROWSER") == "1":
        pytest.fail(f"{reason} (KINLAB_REQUIRE_BROWSER=1: the browser test must run here)")
    pytest.skip(reason)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server on 127.0.0.1 with a token and private config/runtime dirs; killed by PID."""
    _need(os.path.exists(CHROMIUM), f"chromium not found at {CHROMIUM} (apt-get install -y chromium)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _need(False, "playwright is not installed (it is in the dev extra)")
    pytest.importorskip("jupyterlab")
    tmp = tmp_path_factory.mktemp("lab")
    work = tmp / "notebooks"
    work.mkdir()
    for nb in NOTEBOOKS:  # a copy: the browser saves what it runs
        shutil.copy(nb, work / nb.name)
    dirs = {k: tmp / k.lower() for k in ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "IPYTHONDIR")}
    for d in dirs.values():
        d.mkdir()
    env = dict(os.environ, **{k: str(v) for k, v in dirs.items()})
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    port, token = _free_port(), secrets.token_hex(16)
    log = open(tmp / "server.log", "w")  # closed below, after the server
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={work}",
         f"--LabApp.workspaces_dir={tmp / 'workspaces'}", "--LabApp.news_url=",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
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
                    pytest.fail(f"jupyter lab did not start: {(tmp / 'server.log').read_text()[-3000:]}")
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
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(lab["tmp"] / "chromium-profile"),
            executable_path=CHROMIUM,
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": 1600, "height": 1000},
        )
        try:
            yield context.new_page()
        finally:
            context.close()


# In the page: the pixels of an <img> (is it blank? did it change?).
_IMAGE_STATS = """img => {
  const c = document.createElement('canvas'); c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext('2d'); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let sum = 0, sq = 0, hash = 0;
  for (let i = 0; i < d.length; i += 4) { const v = d[i] + d[i+1] + d[i+2]; sum += v; sq += v * v;
    hash = (hash * 31 + v) | 0; }
  const n = d.length / 4, mean = sum / n;
  return {w: c.width, h: c.height, std: Math.sqrt(sq / n - mean * mean), hash: hash};
}"""

# In the page: press-to-picture latency.  Arms a watcher on the view's <img>; the key press time
# is the keydown event's timestamp, the end is when the new picture has loaded.
_ARM = """img => {
  window.__kl = {key: null, load: null};
  document.addEventListener('keydown', e => { if (window.__kl.key === null) window.__kl.key = e.timeStamp; },
                            {capture: true, once: true});
  const done = () => { if (window.__kl.load === null) window.__kl.load = performance.now(); };
  new MutationObserver((m, obs) => {
    obs.disconnect(); img.complete ? done() : img.addEventListener('load', done, {once: true}); })
    .observe(img, {attributes: true, attributeFilter: ['src']});
}"""


def _run_all(page, lab, name: str) -> None:
    page.goto(f"{lab['url']}/lab/tree/{name}?token={lab['token']}&reset")
    page.locator(".jp-Notebook").first.wait_for(timeout=60_000)
    deadline = time.monotonic() + 60
    while not page.locator(".jp-StatusBar-Widget:has-text('| Idle')").count():
        dialog = page.locator(".jp-Dialog")
        if dialog.count():  # a fresh profile may ask which kernel to start: the notebook's own
            dialog.get_by_role("button", name="Select", exact=True).click()
        if time.monotonic() > deadline:
            pytest.fail(f"{name}: the kernel did not become idle in 60 s")
        time.sleep(0.3)
    page.get_by_role("menuitem", name="Run", exact=True).click()
    page.get_by_role("menuitem", name="Run All Cells", exact=True).click()
    time.sleep(0.5)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        busy = page.locator(".jp-InputPrompt:has-text('[*]')").count()
        idle = page.locator(".jp-StatusBar-Widget:has-text('| Idle')").count()
        if not busy and idle:
            break
        time.sleep(0.5)
    else:
        pytest.fail(f"{name}: cells still running after 120 s")


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_in_browser(browser_page, lab, notebook):
    page, name = browser_page, notebook.name
    _run_all(page, lab, name)
    if os.environ.get("KINLAB_BROWSER_SHOTS"):
        page.screenshot(path=os.path.join(os.environ["KINLAB_BROWSER_SHOTS"], f"{notebook.stem}.png"), full_page=True)
    errors = page.locator("[data-mime-type='application/vnd.jupyter.stderr']")
    assert errors.count() == 0, f"{name}: a cell wrote to stderr:\n" + "\n---\n".join(errors.all_inner_texts())[:4000]
    failed = page.locator(".kinlab-widget .kinlab-error")
    assert failed.count() == 0, f"{name}: a widget reported an error: {failed.all_inner_texts()}"
    widgets = page.locator(".kinlab-widget")
    results = []
    for i in range(widgets.count()):
        widget = widgets.nth(i)
        widget.scroll_into_view_if_needed()
        img = widget.locator("img.kinlab-view").first
        img.wait_for(timeout=30_000)
        page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=img.element_handle(), timeout=30_000)
        before = img.evaluate(_IMAGE_STATS)
        assert before["std"] > 5, f"{name} widget {i}: the first picture is blank ({before})"
        handle = widget.locator(".kinlab-drive .noUi-handle").first
        latencies = []
        for press in range(4):
            handle.focus()
            img.evaluate(_ARM)
            page.keyboard.press("ArrowRight" if press % 2 == 0 else "ArrowLeft")
            page.wait_for_function("() => window.__kl.load !== null", timeout=30_000)
            t = page.evaluate("() => window.__kl")
            latencies.append(t["load"] - t["key"])
            if press == 0:
                after = img.evaluate(_IMAGE_STATS)
                assert after["hash"] != before["hash"], f"{name} widget {i}: the picture did not change"
                assert after["std"] > 5, f"{name} widget {i}: the new picture is blank ({after})"
            time.sleep(0.1)
        results.append({"notebook": notebook.stem, "widget": i, "latency_ms": sorted(latencies)})
        if os.environ.get("KINLAB_BROWSER_SHOTS"):
            widget.screenshot(path=os.path.join(os.environ["KINLAB_BROWSER_SHOTS"], f"{notebook.stem}-widget{i}.png"))
    _record(results)
    page.get_by_role("menuitem", name="Kernel", exact=True).click()
    page.get_by_role("menuitem", name="Shut Down Kernel", exact=True).click()


def _record(results: list[dict]) -> None:
    if not os.environ.get("KINLAB_BROWSER_RESULTS"):
        return
    out = Path(os.environ["KINLAB_BROWSER_RESULTS"])
    old = json.loads(out.read_text()) if out.exists() else {}
    for r in results:
        old[f"{r['notebook']}#{r['widget']}"] = r["latency_ms"]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")
