"""kinlab's Jupyter server extension: kernel websockets send each message at once.

Tornado's websockets keep Nagle's algorithm on: a small message sent while an earlier one is not
yet acknowledged waits for that acknowledgement, which the browser may hold back for its
delayed-ACK time (~40 ms on Linux).  A live view's answer (an IK pose a few ms after the kernel's
status messages) then arrives 40 ms late, in some sessions for every step of a drag.  This
extension sets TCP_NODELAY on each kernel websocket, as interactive websocket servers do; it
changes nothing else.  It is a package of its own so that the server does not import kinlab (numpy,
scipy): the kernels do.

``pip install`` enables it (``etc/jupyter/jupyter_server_config.d/kinlab.json`` in the
environment, read by a Jupyter server running there); ``jupyter server extension disable
kinlab_jupyter`` turns it off.  A server in another environment than kinlab (a hub's)
does not load it, and the views work as before, with the delay.
"""

from __future__ import annotations

from typing import Any

__all__ = ["without_nagle"]


def without_nagle(base: type) -> type:
    """A subclass of the kernel websocket connection class ``base`` whose websocket sends without
    Nagle's delay from the moment it connects (whatever ``base`` is: ZMQ channels or a gateway)."""

    class Connection(base):  # type: ignore[misc, valid-type]
        def connect(self) -> Any:
            self.websocket_handler.set_nodelay(True)
            return super().connect()

    Connection.__name__ = Connection.__qualname__ = f"NoDelay{base.__name__}"
    return Connection


def _jupyter_server_extension_points() -> list[dict[str, str]]:
    return [{"module": "kinlab_jupyter"}]


def _load_jupyter_server_extension(serverapp: Any) -> None:
    settings = serverapp.web_app.settings
    base = settings.get("kernel_websocket_connection_class")
    if base is None:  # jupyter_server < 2: no connection class to extend
        serverapp.log.warning("kinlab: this Jupyter server has no kernel_websocket_connection_class; left as it is")
        return
    settings["kernel_websocket_connection_class"] = without_nagle(base)
    serverapp.log.info("kinlab: kernel websockets send without Nagle's delay (TCP_NODELAY)")
