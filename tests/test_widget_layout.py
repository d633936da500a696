"""The widgets as a student meets them: JupyterLab at 1280x800 with the file browser open, where
the notebook area is about 680 px tall.  Each widget (view and controls) fits that height and the
panel's width, before and after its controls change what they show (an IK solve, the TCB
sliders); no label or button text is cut off; no image shows a broken-image icon.

Uses the JupyterLab + chromium harness of ``test_browser.py`` (skips where it does).
"""

from __future__ import annotations

import os
import time

import pytest
from test_browser import _OVERFLOW, NOTEBOOK_AREA, kernel, notebook_page

VIEWPORT = {"width": 1280, "height": 800}

CELLS = [
    "import numpy as np, kinlab as kl",
    'pose = kl.PoseWidget(kl.demo_rig("character"), coloring="weights")\npose',
    'timeline = kl.TimelineWidget(kl.demo_rig("robot-arm"))\ntimeline',
    'ik_arm = kl.IKWidget(kl.demo_rig("robot-arm"))\nik_arm',
    'ik_character = kl.IKWidget(kl.demo_rig("character"))\nik_character',
    'weights = kl.WeightsWidget(kl.demo_rig("finger"))\nweights',
]
NAMES = ["pose", "timeline", "ik_arm", "ik_character", "weights"]  # the widgets, in page order

# In the page: the widget's box, and its texts that do not fit (cut off with an ellipsis) and its
# images that are shown without a picture (the broken-image icon).
_MEASURE = """el => {
  const r = el.getBoundingClientRect();
  const cut = [], broken = [];
  for (const t of el.querySelectorAll('button, .widget-label, .widget-toggle-button, label')) {
    if (t.offsetParent !== null && t.scrollWidth > t.clientWidth + 1) cut.push(t.textContent.trim());
  }
  for (const img of el.querySelectorAll('img')) {
    if (img.offsetParent !== null && img.naturalWidth === 0) broken.push(img.className || 'img');
  }
  return {width: r.width, height: r.height, cut, broken};
}"""


@pytest.fixture(scope="module")
def lab_page(tmp_path_factory):
    with notebook_page(tmp_path_factory.mktemp("layout"), "layout.ipynb", CELLS, VIEWPORT) as page:
        yield page


def _measure(page, when: str) -> dict[str, dict]:
    """Each widget's size and faults, scrolled into view; screenshots to ``$KINLAB_BROWSER_SHOTS`` if set."""
    shots = os.environ.get("KINLAB_BROWSER_SHOTS")
    widgets = page.locator(".kinlab-widget")
    assert widgets.count() == len(NAMES), f"expected {len(NAMES)} widgets, found {widgets.count()}"
    out = {}
    for name, i in zip(NAMES, range(widgets.count()), strict=True):
        widget = widgets.nth(i)
        widget.evaluate("el => el.scrollIntoView({block: 'start'})")  # the notebook lays out lazily
        time.sleep(0.3)
        out[name] = widget.evaluate(_MEASURE)
        if shots:
            widget.screenshot(path=os.path.join(shots, f"layout-{name}-{when.replace(' ', '-')}.png"))
        overflow = page.evaluate(_OVERFLOW)
        assert not overflow, f"{name}: controls beyond the notebook panel at 1280 px: {overflow[:5]}"
    return out


def _check(sizes: dict[str, dict], when: str) -> None:
    for name, m in sizes.items():
        assert m["height"] <= NOTEBOOK_AREA, f"{name} {when}: {m['height']:.0f} px tall, over {NOTEBOOK_AREA} px"
        assert not m["cut"], f"{name} {when}: text cut off: {m['cut']}"
        assert not m["broken"], f"{name} {when}: images without a picture: {m['broken']}"


def test_every_widget_fits_the_notebook_area(lab_page):
    page = lab_page
    page.wait_for_function(
        "n => [...document.querySelectorAll('.kinlab-live')].filter(e => +e.dataset.kinlabFrame > 0).length >= n",
        arg=len(NAMES) + 2,
        timeout=60_000,
    )  # fmt: skip  (the weights widget has three views)
    _check(_measure(page, "run"), "after Run All")
    out = kernel(
        page,
        "for w in (ik_arm, ik_character):\n"
        "    w.goals = w.goals + [0.05, -0.1, 0.05]\n"
        "    assert w.wait()\n"
        "timeline.interpolation.value = 'tcb'\n"
        "print(ik_arm.result.reason, ik_character.result.reason)",
    )
    assert "Error" not in out, out
    time.sleep(1.0)  # the plots arrive
    _check(_measure(page, "solved"), "after a solve and with the TCB sliders")
