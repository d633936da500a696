"""A one-slot mailbox served by a worker thread: the newest request wins, stale ones are dropped.

Widget callbacks can arrive on any thread (JupyterLab 4.6 with ipykernel 7 handles comm messages
on a subshell thread) and faster than the work they ask for (an IK solve, a render).  They
:meth:`Mailbox.post` and return at once; the worker handles the newest request it finds, so a
fast drag never builds a queue of stale solves.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["Mailbox"]


class Mailbox:
    """A worker thread that handles the newest posted item; items posted while it works replace
    each other (or are combined by ``merge``), never queue.

    handle    called on the worker with each item it takes
    merge     ``merge(pending, new) -> item`` combines an item not yet taken with a newer one
              (default: the newer replaces it, counted in :attr:`dropped`)
    setup     called first on the worker (for objects that must live on one thread, such as
              OpenGL contexts); teardown is called on the worker when it stops
    on_error  called with a message when ``handle`` or ``setup`` raises (the worker keeps going)
    """

    def __init__(
        self,
        handle: Callable[[Any], None],
        *,
        merge: Callable[[Any, Any], Any] | None = None,
        setup: Callable[[], None] | None = None,
        teardown: Callable[[], None] | None = None,
        on_error: Callable[[str], None] | None = None,
        name: str = "kinlab-mailbox",
    ) -> None:
        self._handle, self._merge, self._teardown, self._on_error = handle, merge, teardown, on_error
        self._cond = threading.Condition()
        self._item: Any = None
        self._full = False
        self._posted = 0.0  # perf_counter time of the item in the slot
        self._busy = True  # until setup has run
        self._stop = False
        self.handled = 0
        self.dropped = 0
        self.latencies: list[float] = []  # seconds from each handled item's post to the end of its handling
        self._thread = threading.Thread(target=self._run, args=(setup,), name=name, daemon=True)
        self._thread.start()

    def post(self, item: Any) -> None:
        """Put ``item`` in the slot (replacing or merging with one not yet taken); never blocks."""
        with self._cond:
            if self._full:
                if self._merge is None:
                    self.dropped += 1
                else:
                    item = self._merge(self._item, item)
            self._item, self._full, self._posted = item, True, time.perf_counter()
            self._cond.notify_all()

    def wait(self, timeout: float = 10.0) -> bool:
        """Block until the slot is empty and the worker idle; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while (self._full or self._busy) and not self._stop:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout: float = 10.0) -> None:
        """Stop the worker after the item it is handling (a pending one is dropped)."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self, setup: Callable[[], None] | None) -> None:
        ok = self._guarded(setup) if setup is not None else True
        self._idle()
        try:
            while ok:
                with self._cond:
                    while not self._full and not self._stop:
                        self._cond.wait()
                    if self._stop:
                        break
                    item, posted = self._item, self._posted
                    self._item, self._full, self._busy = None, False, True
                if self._guarded(self._handle, item):
                    self.handled += 1
                    self.latencies.append(time.perf_counter() - posted)
                self._idle()
        finally:
            if self._teardown is not None:
                self._guarded(self._teardown)
            with self._cond:
                self._stop = True
                self._cond.notify_all()

    def _idle(self) -> None:
        with self._cond:
            self._busy = False
            self._cond.notify_all()

    def _guarded(self, fn: Callable[..., None], *args: Any) -> bool:
        try:
            fn(*args)
            return True
        except Exception as exc:  # reported; a dead worker would only hang the view
            if self._on_error is not None:
                self._on_error(f"{type(exc).__name__}: {exc}")
            return False
