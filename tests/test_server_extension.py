"""kinlab's Jupyter server extension (kinlab_jupyter): kernel websockets without Nagle's delay.
That a real server loads it is checked where one runs (tests/test_browser.py)."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import kinlab_jupyter

ROOT = Path(__file__).resolve().parents[1]


class _Handler:
    def __init__(self, log: list) -> None:
        self.log = log

    def set_nodelay(self, value: bool) -> None:
        self.log.append(("nodelay", value))


class _Connection:
    """A stand-in connection class: what the server calls (connect) and what it uses (the handler)."""

    def __init__(self, websocket_handler: _Handler) -> None:
        self.websocket_handler = websocket_handler

    def connect(self) -> str:
        self.websocket_handler.log.append(("connect", None))
        return "the base's future"


def test_the_connection_turns_nagle_off_before_it_connects():
    cls = kinlab_jupyter.without_nagle(_Connection)
    log: list = []
    assert issubclass(cls, _Connection) and cls.__name__ == "NoDelay_Connection"
    assert cls(_Handler(log)).connect() == "the base's future"
    assert log == [("nodelay", True), ("connect", None)]


def test_an_async_connection_class_stays_async():
    """A gateway's connection class connects with a coroutine: the subclass hands it back."""

    class _AsyncConnection(_Connection):
        async def connect(self) -> str:
            self.websocket_handler.log.append(("connect", None))
            return "connected"

    log: list = []
    pending = kinlab_jupyter.without_nagle(_AsyncConnection)(_Handler(log)).connect()
    assert log == [("nodelay", True)]  # before the coroutine runs: at once
    assert asyncio.run(pending) == "connected" and log == [("nodelay", True), ("connect", None)]


def test_loading_wraps_whatever_connection_class_the_server_has():
    messages: list[str] = []
    server = SimpleNamespace(
        web_app=SimpleNamespace(settings={"kernel_websocket_connection_class": _Connection}),
        log=SimpleNamespace(info=messages.append, warning=messages.append),
    )
    kinlab_jupyter._load_jupyter_server_extension(server)
    wrapped = server.web_app.settings["kernel_websocket_connection_class"]
    assert issubclass(wrapped, _Connection) and wrapped is not _Connection
    assert messages == ["kinlab: kernel websockets send without Nagle's delay (TCP_NODELAY)"]
    old = SimpleNamespace(web_app=SimpleNamespace(settings={}), log=server.log)
    kinlab_jupyter._load_jupyter_server_extension(old)  # a server without the setting: left alone
    assert old.web_app.settings == {} and "left as it is" in messages[-1]


def test_pip_installs_the_config_that_enables_it():
    text = (ROOT / "pyproject.toml").read_text()
    config = ROOT / "jupyter-config" / "jupyter_server_config.d" / "kinlab.json"
    assert '"etc/jupyter/jupyter_server_config.d" = ["jupyter-config/jupyter_server_config.d/kinlab.json"]' in text
    assert json.loads(config.read_text()) == {"ServerApp": {"jpserver_extensions": {"kinlab_jupyter": True}}}
    assert kinlab_jupyter._jupyter_server_extension_points() == [{"module": "kinlab_jupyter"}]


def test_the_server_does_not_import_kinlab_or_numpy():
    code = "import sys, kinlab_jupyter; print(sorted({'kinlab', 'numpy', 'scipy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
