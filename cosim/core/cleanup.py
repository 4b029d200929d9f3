"""What a process removes when it ends: one rule for the folders and workers it leaves."""

from __future__ import annotations

import atexit
import os
import threading
from collections.abc import Callable


def at_exit(fn: Callable, *args) -> None:
    """Call ``fn(*args)`` once when this process ends without being killed: at the
    interpreter's exit (:mod:`atexit`) and at the end of a :mod:`multiprocessing` child (a
    process pool's worker), which ends without running :mod:`atexit`. Only in this process:
    a child forked from it, which inherits the registration, never calls it."""
    from multiprocessing import util

    pid, done, lock = os.getpid(), [], threading.Lock()

    def once() -> None:
        with lock:
            if os.getpid() != pid or done:
                return
            done.append(True)
        fn(*args)

    atexit.register(once)
    util.Finalize(None, once, exitpriority=0)
