"""The live 3D views in a real browser: JupyterLab + Debian's chromium (WebGL via SwiftShader).

    python benchmarks/bench_widgets.py            # a benchmark notebook, driven like a student would
    python benchmarks/bench_widgets.py --browser  # also the course notebooks (tests/test_browser.py)

Measures, in one JupyterLab session: slider key press -> new frame drawn (live view; the kernel-
rendered JPEG picture of the same rig measured in the same run as the baseline), mouse drag of an
IK goal -> solved pose drawn (robot arm, character), playback rate of the character's clip, a
60 Hz pose stream from the kernel (fraction delivered), the kernel's resident memory with four
live views (against the same kernel before any view and with the compiled IK kernels loaded),
and how much a saved notebook grows per view.  Then, in two fresh servers, notebook 05's goal
sliders and a drag after them with kinlab's server extension (kinlab_jupyter: no Nagle delay on
kernel websockets) and without it (the baseline).  Prints Markdown for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from test_browser import chromium_page, jupyter_lab, kernel, run_all  # noqa: E402

CELLS = [
    "import os, numpy as np, kinlab as kl\n"
    "def rss_mb():\n"
    "    return int(open('/proc/self/status').read().split('VmRSS:')[1].split()[0]) / 1024\n"
    "before = rss_mb()",
    "import time\n"
    "rig = kl.demo_rig('robot-arm')  # what an IKWidget loads as it is made: numba and the compiled IK kernels\n"
    "t0 = time.perf_counter()\n"
    "kl.widgets.warm_up_solver(rig.skeleton, rig.ik_bones)\n"
    "first_solve, ik = time.perf_counter() - t0, rss_mb()",
    "character, arm = kl.demo_rig('character'), kl.demo_rig('robot-arm')\n"
    "pose = kl.PoseWidget(character, coloring='weights')\npose",
    "timeline = kl.TimelineWidget(character)\ntimeline",
    "ik_arm = kl.IKWidget(arm)\nik_arm",
    "ik_character = kl.IKWidget(character)\nik_character",
    "import gc; gc.collect(); live4 = rss_mb()  # the kernel holding four live views",
    "picture = kl.PoseWidget(character, coloring='weights', backend='pyvista')\npicture",
]

# In the page: arm a timer: key press -> the live view's next frame, or the picture's next load.
_ARM = """([el, kind]) => {
  window.__kl = {key: null, done: null};
  document.addEventListener('keydown', e => { if (window.__kl.key === null) window.__kl.key = e.timeStamp; },
                            {capture: true, once: true});
  const done = () => { if (window.__kl.done === null) window.__kl.done = performance.now(); };
  if (kind === 'live') new MutationObserver((m, o) => { o.disconnect(); done(); })
    .observe(el, {attributes: true, attributeFilter: ['data-kinlab-frame']});
  else new MutationObserver((m, o) => { o.disconnect(); el.complete ? done() : el.addEventListener('load', done,
                                                                                                  {once: true}); })
    .observe(el, {attributes: true, attributeFilter: ['src']});
}"""


def _presses(page, index: int, kind: str, n: int = 30) -> list[float]:
    """Key presses on widget ``index``'s drive slider: press -> frame drawn (or picture loaded), ms."""
    widget = page.locator(".kinlab-widget").nth(index)
    widget.evaluate("el => el.scrollIntoView({block: 'start'})")
    time.sleep(0.3)
    target = widget.locator(".kinlab-live" if kind == "live" else "img.kinlab-view").first
    handle = widget.locator(".kinlab-drive .noUi-handle").first
    out = []
    for i in range(n):
        handle.focus()
        page.evaluate(_ARM, [target.element_handle(), kind])
        page.keyboard.press("ArrowRight" if i % 2 == 0 else "ArrowLeft")
        page.wait_for_function("() => window.__kl.done !== null", timeout=30_000)
        t = page.evaluate("() => window.__kl")
        out.append(t["done"] - t["key"])
        time.sleep(0.06)
    return out


def _view(page, index: int):
    return page.locator(".kinlab-widget").nth(index).locator(".kinlab-live").first


def _drag(page, index: int, steps: int = 60) -> dict:
    """A mouse drag of goal 0 of widget ``index`` at ~60 Hz: the view's drag latencies (``drag``:
    pointer event -> solved pose drawn, ms; ``trace``: per answered request, page times of the
    pointer event, the send, the answer's arrival and its drawing)."""
    view = _view(page, index)
    view.evaluate("el => el.scrollIntoView({block: 'start'})")
    time.sleep(0.3)
    g = view.evaluate("el => el.kinlab.goalScreen(0)")
    page.mouse.move(g["x"], g["y"])
    page.mouse.down()
    for i in range(1, steps + 1):
        angle = 2 * np.pi * i / steps
        page.mouse.move(g["x"] + 40 * np.sin(angle), g["y"] + 25 * (1 - np.cos(angle)))
        time.sleep(1 / 60)
    page.mouse.up()
    time.sleep(1.0)
    return view.evaluate("el => el.kinlab.latencies()")


# In the kernel: the solver mailbox of the index-th IKWidget; its latencies are, per solve it
# handled, the seconds from the request's arrival in the kernel to the pose sent.
_SOLVES = (
    "import json, kinlab as kl\nfrom ipywidgets.widgets.widget import _instances\n"
    "solves = [w for w in list(_instances.values()) if isinstance(w, kl.IKWidget)][%d]._solves\n"
)
_PRINT_SOLVES = "print(json.dumps([1000 * s for s in solves.latencies]))"


def _nagle(tmp: Path) -> dict[str, dict]:
    """Notebook 05's two IKWidgets (robot arm, character) with kinlab's server extension
    (TCP_NODELAY on kernel websockets) and, as the baseline, with it disabled, each in a fresh
    server: per widget 30 key presses on a goal slider (press -> solved pose drawn, ms), then a
    goal drag (``_drag``, and ``solve``: the kernel's side of each of its steps, ms).  Keyed by
    (setting, widget)."""
    notebook = ROOT / "notebooks" / "05_inverse_kinematics.ipynb"
    out = {}
    for setting, enabled in (("kinlab_jupyter on", True), ("kinlab_jupyter off (Nagle)", False)):
        folder = tmp / f"nagle-{enabled}"
        folder.mkdir()
        config = {"ServerApp": {"jpserver_extensions": {"kinlab_jupyter": enabled}}}
        with jupyter_lab(folder, [notebook], config) as lab, chromium_page(folder) as page:
            run_all(page, lab, notebook.name)
            page.wait_for_function(
                "() => [...document.querySelectorAll('.kinlab-live')].every(e => +e.dataset.kinlabFrame > 0)"
            )
            for index, name in enumerate(("robot arm", "character")):
                keys = _presses(page, index, "live", n=30)
                kernel(page, _SOLVES % index + "solves.latencies.clear()")
                out[setting, name] = {"keys": keys, **_drag(page, index, steps=30)}
                out[setting, name]["solve"] = json.loads(kernel(page, _SOLVES % index + _PRINT_SOLVES))
    return out


def _playback(page, index: int, seconds: float = 4.0) -> dict:
    """Play widget ``index``'s clip for ``seconds``, then an empty canvas of the view's size as
    long, each under Chromium's performance trace: frame rates and where the frames' time went."""
    widget = page.locator(".kinlab-widget").nth(index)
    widget.evaluate("el => el.scrollIntoView({block: 'start'})")
    time.sleep(0.3)
    play = widget.locator(".kinlab-play")

    def playing() -> dict:
        play.click()
        time.sleep(seconds)
        stats = _view(page, index).evaluate("el => el.kinlab.playStats()")
        play.click()
        return stats

    def empty() -> dict:
        return page.evaluate(_EMPTY_LOOP, [_view(page, index).element_handle(), seconds])

    stats, cpu = _cpu_per_frame(playing, lambda stats: stats["frames"])
    out = {"frames": stats["frames"], "fps": 1000 * stats["frames"] / (stats["now"] - stats["started"]), "cpu": cpu}
    base, base_cpu = _cpu_per_frame(empty, lambda r: r["frames"])
    out["empty"] = base | {"cpu": base_cpu}
    stats, events = _traced(page, playing)  # traced apart: tracing costs CPU too
    out["trace"] = where_the_frame_goes(events, stats["frames"])
    base, events = _traced(page, empty)
    out["empty"]["trace"] = where_the_frame_goes(events, base["frames"])
    return out


_EMPTY_LOOP = """async ([view, seconds]) => {
  // the display-rate ceiling here: a WebGL canvas of the view's size and place (over it, in the
  // same page), cleared every animation frame
  const v = view.querySelector('canvas'), r = v.getBoundingClientRect();
  const c = document.createElement('canvas'); c.width = v.width; c.height = v.height;
  c.style.cssText = `position:fixed;left:${r.left}px;top:${r.top}px;width:${r.width}px;height:${r.height}px;z-index:99`;
  document.body.appendChild(c);
  const gl = c.getContext('webgl2', {antialias: false});  // as the view's context
  let n = 0; const t0 = performance.now();
  await new Promise(done => { const step = (t) => { gl.clearColor(n % 2, 0.5, 0.5, 1); gl.clear(gl.COLOR_BUFFER_BIT);
    n++; if (t - t0 < 1000 * seconds) requestAnimationFrame(step); else done(); }; requestAnimationFrame(step); });
  c.remove(); return {fps: 1000 * n / (performance.now() - t0), frames: n, width: v.width, height: v.height};
}"""

# Chromium's own performance trace (what the Performance panel records): renderer, compositor, GPU
TRACE_CATEGORIES = "toplevel,blink,cc,gpu,viz,v8,devtools.timeline,disabled-by-default-devtools.timeline"


def _traced(page, action) -> tuple[object, list[dict]]:
    """Run ``action()`` while Chromium records a performance trace; its result and the events."""
    cdp = page.context.new_cdp_session(page)
    events, done = [], []
    cdp.on("Tracing.dataCollected", lambda e: events.extend(e["value"]))
    cdp.on("Tracing.tracingComplete", lambda e: done.append(True))
    cdp.send("Tracing.start", {"categories": TRACE_CATEGORIES, "transferMode": "ReportEvents"})
    result = action()
    cdp.send("Tracing.end")
    while not done:
        page.wait_for_timeout(100)
    cdp.detach()
    return result, events


def _chromium_cpu() -> dict[str, float]:
    """CPU time (ms) so far of each thread of the chromium processes under this one, keyed
    "process type/thread name" (the trace does not see SwiftShader's workers, "gpu/Thread<NN>")."""
    tick = 1000 / os.sysconf("SC_CLK_TCK")
    parent = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        with contextlib.suppress(OSError):
            parent[int(pid)] = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    out: dict[str, float] = {}
    for pid in parent:
        p = pid
        while p > 1 and p != os.getpid():
            p = parent.get(p, 1)
        with contextlib.suppress(OSError):
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")  # chromium rewrites its argv
            if p != os.getpid() or b"chromium" not in cmd.split(b" ")[0]:
                continue
            kind = re.search(rb"--type=(\S+)", cmd)
            kind = kind[1].decode() if kind else "browser"
            for task in Path(f"/proc/{pid}/task").iterdir():
                stat = (task / "stat").read_text()
                name, fields = stat[stat.index("(") + 1 : stat.rindex(")")], stat.rsplit(")", 1)[1].split()
                key = f"{kind}/{name}"
                out[key] = out.get(key, 0.0) + (int(fields[11]) + int(fields[12])) * tick
    return out


def _cpu_per_frame(action, frames_of) -> tuple[object, list[tuple[str, float]]]:
    """Run ``action()``; its result and chromium's CPU ms per frame (``frames_of(result)``
    frames) by thread, most first."""
    before = _chromium_cpu()
    result = action()
    after = _chromium_cpu()
    n = max(frames_of(result), 1)
    spent = {k: (v - before.get(k, 0.0)) / n for k, v in after.items()}
    return result, sorted(((k, ms) for k, ms in spent.items() if ms > 0.05), key=lambda kv: -kv[1])


def where_the_frame_goes(events: list[dict], frames: int, top: int = 8) -> list[tuple[str, float]]:
    """The trace's events with the most time, per frame drawn (ms; nested events count in
    their parents too), as (thread: event, ms per frame)."""
    threads = {
        (e["pid"], e["tid"]): e["args"]["name"] for e in events if e.get("ph") == "M" and e["name"] == "thread_name"
    }
    total: dict[tuple[str, str], float] = {}
    open_: dict[tuple, list] = {}
    for e in sorted((e for e in events if e.get("ph") in ("X", "B", "E")), key=lambda e: e["ts"]):
        key = (e["pid"], e["tid"])
        if e["ph"] == "B":
            open_.setdefault(key, []).append(e)
            continue
        if e["ph"] == "E":
            if not open_.get(key):
                continue
            begin = open_[key].pop()
            name, ms = begin["name"], (e["ts"] - begin["ts"]) / 1000
        else:
            name, ms = e["name"], e.get("dur", 0) / 1000
        slot = (threads.get(key, "?"), name)
        total[slot] = total.get(slot, 0.0) + ms
    ranked = sorted(total.items(), key=lambda kv: -kv[1])[:top]
    return [(f"{thread}: {name}", ms / max(frames, 1)) for (thread, name), ms in ranked]


def _stream(page, index: int, n: int = 300) -> dict:
    """The kernel sends n poses at 60 Hz to the view of widget ``index``; how many arrive."""
    view = _view(page, index)
    before = view.evaluate("el => el.kinlab.received()")
    kernel(
        page,
        "import time\nv = pose.view\nskel = character.skeleton\n"
        "t0 = time.perf_counter()\n"
        f"for i in range({n}):\n"
        "    a = np.zeros((skel.n_bones, 3)); a[:, 1] = 20 * np.sin(i / 10)\n"
        "    v.update(a)\n"
        "    time.sleep(max(0.0, t0 + (i + 1) / 60 - time.perf_counter()))\n",
    )
    time.sleep(1.5)
    got = view.evaluate("el => el.kinlab.received()") - before
    return {"sent": n, "received": got}


def _saved_growth(tmp: Path) -> dict:
    """Notebook size with widget state saved (nbclient, as 'save widget state'): 1 vs 4 views."""
    from nbclient import NotebookClient

    sizes = {}
    for k in (1, 4):
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_code_cell("import kinlab as kl\nr = kl.demo_rig('character')")]
        nb.cells += [nbformat.v4.new_code_cell("kl.PoseWidget(r)") for _ in range(k)]
        NotebookClient(nb, timeout=120, kernel_name="python3", store_widget_state=True).execute()
        path = tmp / f"saved{k}.ipynb"
        nbformat.write(nb, path)
        sizes[k] = path.stat().st_size
    bundle = (ROOT / "kinlab" / "notebook" / "static" / "live.js").stat().st_size
    return {"1 view": sizes[1], "4 views": sizes[4], "per view": (sizes[4] - sizes[1]) / 3, "bundle": bundle}


def breakdown(trace: list[dict]) -> str:
    """Medians of the stages of a drag's answered requests, ms."""
    stage = {
        "pointer event -> sent": ("move", "sent"),
        "sent -> answer arrives (server, kernel, solve, back)": ("sent", "arrive"),
        "arrives -> drawn": ("arrive", "drawn"),
    }
    return "; ".join(f"{name} {np.median([t[b] - t[a] for t in trace]):.1f}" for name, (a, b) in stage.items())


def stats(ms: list[float]) -> str:
    a = np.array(ms, float)
    return f"median {np.median(a):.0f} ms, p90 {np.percentile(a, 90):.0f} ms (n = {a.size})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--browser", action="store_true", help="also run tests/test_browser.py and summarise it")
    args = parser.parse_args()
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_code_cell(c) for c in CELLS]
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nbformat.write(nb, tmp / "bench.ipynb")
        (tmp / "lab").mkdir()
        with jupyter_lab(tmp / "lab", [tmp / "bench.ipynb"]) as lab, chromium_page(tmp / "lab") as page:
            run_all(page, lab, "bench.ipynb")
            page.wait_for_function(
                "() => [...document.querySelectorAll('.kinlab-live')].length >= 4 &&"
                " [...document.querySelectorAll('.kinlab-live')].every(e => +e.dataset.kinlabFrame > 0)",
                timeout=60_000,
            )
            rss = kernel(page, "print(before, ik, live4, rss_mb())").split()
            first_solve = float(kernel(page, "print(first_solve)"))
            draw = [_view(page, i).evaluate("el => el.kinlab.drawTime(20)") for i in range(4)]
            slider_live = _presses(page, 0, "live")
            slider_pictures = _presses(page, 4, "pictures")
            drag_arm, drag_character = _drag(page, 2), _drag(page, 3)
            play = _playback(page, 1)
            ceiling = play["empty"]
            stream = _stream(page, 0)
            assert not page.errors, page.errors
        saved = _saved_growth(tmp)
        nagle = _nagle(tmp)
    print(f"load average during the run: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} (2 cores, shared)\n")
    print("| measured (headless chromium, SwiftShader WebGL) | result | target |\n| --- | --- | --- |")
    print(f"| slider -> frame drawn, live view (character, 800x600) | {stats(slider_live)} | ≤ 20 ms |")
    print(f"| baseline: slider -> JPEG picture loaded (same rig, pyvista backend) | {stats(slider_pictures)} | |")
    ratio = np.median(slider_pictures) / np.median(slider_live)
    print(f"| ratio picture / live (medians) | {ratio:.1f}x | |")
    print(f"| drag goal -> IK pose drawn, robot arm | {stats(drag_arm['drag'])} | ≤ 80 ms |")
    print(f"| drag goal -> IK pose drawn, character (two hands) | {stats(drag_character['drag'])} | ≤ 80 ms |")
    for name, drag in (("robot arm", drag_arm), ("character", drag_character)):
        print(f"| drag stages, {name} (medians, ms) | {breakdown(drag['trace'])} | |")
    for (setting, name), r in nagle.items():
        print(f"| notebook 05, {name}: goal slider -> IK pose drawn, {setting} | {stats(r['keys'])} | ≤ 50 ms |")
        drag = f"{stats(r['drag'])}; stages {breakdown(r['trace'])}; in the kernel: arrival -> pose sent"
        drag += f" {stats(r['solve'])}"
        print(f"| notebook 05, {name}: then a drag -> IK pose drawn, {setting} | {drag} | ≤ 80 ms |")
    size = f"{ceiling['width']}x{ceiling['height']}"
    print(f"| playback, character clip ({size}) | {play['fps']:.0f} frames/s ({play['frames']} frames) | |")
    print(f"| baseline: an empty {size} WebGL canvas cleared each animation frame | {ceiling['fps']:.0f} frames/s | |")
    print(f"| ratio playback / empty canvas | {play['fps'] / ceiling['fps']:.2f} | ≥ 0.90 |")
    print(f"| draw one frame (pose, 800x600), per view | {', '.join(f'{d:.1f}' for d in draw)} ms | |")
    delivered = stream["received"] / stream["sent"]
    print(f"| 60 Hz pose stream from the kernel | {stream['received']}/{stream['sent']} ({delivered:.0%}) | ≥ 95% |")
    before, ik, live4, picture = map(float, rss)
    print(f"| kernel RSS with four live views (imports, rigs, widgets, IK kernels) | {live4:.0f} MB | ≤ 150 MB |")
    print(f"| baseline: the same kernel before any view; with the compiled IK kernels loaded (numba); "
          f"after one more pyvista picture view | {before:.0f} MB; {ik:.0f} MB; {picture:.0f} MB | |")  # fmt: skip
    print(f"| the four live views' own share (RSS with them - RSS with the IK kernels) | {live4 - ik:.0f} MB | |")
    print(f"| a kernel's first IK solve (loads numba and the IK kernels: IKWidget's warm-up) | {first_solve:.2f} s | |")
    print(
        f"| saved notebook with widget state: 1 view, 4 views, growth per view | {saved['1 view'] / 1e3:.0f} kB, "
        f"{saved['4 views'] / 1e3:.0f} kB, {saved['per view'] / 1e3:.0f} kB (bundle {saved['bundle'] / 1e3:.0f} kB) "
        "| < bundle |"
    )
    print("\nCPU per frame drawn by chromium's threads (ms; /proc, untraced: the same run, without tracing):\n")
    print("| thread (process/name) | playback | empty canvas |\n| --- | --- | --- |")
    empty_cpu = dict(ceiling["cpu"])
    for thread, ms in play["cpu"][:10]:
        print(f"| {thread} | {ms:.1f} | {empty_cpu.get(thread, 0.0):.1f} |")
    total = (sum(ms for _, ms in play["cpu"]), sum(empty_cpu.values()))
    print(f"| all threads | {total[0]:.1f} | {total[1]:.1f} |")
    for name, trace in (("playback", play["trace"]), ("empty canvas", ceiling["trace"])):
        print(f"\nWhere a frame goes, {name} (Chromium trace, ms per frame drawn; nested events count twice):\n")
        print("| thread: event | ms per frame |\n| --- | --- |")
        for event, ms in trace:
            print(f"| {event} | {ms:.2f} |")
    if args.browser:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "browser.json"
            env = dict(os.environ, KINLAB_BROWSER_RESULTS=str(out))
            test = str(ROOT / "tests" / "test_browser.py")
            subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test], env=env, check=True)
            print(
                "\n| notebook#widget | key press -> frame | drag -> pose | drag stages (medians, ms) | playback |"
                "\n| --- | --- | --- | --- | --- |"
            )
            for key, r in sorted(json.loads(out.read_text()).items()):
                drag = stats(r["drag_to_pose_ms"]) if "drag_to_pose_ms" in r else ""
                stages = breakdown(r["drag_trace"]) if r.get("drag_trace") else ""
                fps = f"{r['playback_fps']:.0f} fps" if "playback_fps" in r else ""
                print(f"| {key} | {stats(r['key_to_frame_ms'])} | {drag} | {stages} | {fps} |")


if __name__ == "__main__":
    main()
