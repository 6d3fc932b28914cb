"""A child process's tie to the process that started it, set before the child imports anything
heavy: the kernel kills the child when its parent dies (Linux ``PR_SET_PDEATHSIG``), even by
``kill -9``.

A spawned child first re-imports its parent's main module, then unpickles what it is to run, which
imports that function's module; only then can it set the signal. Importing the service's runs
package alone takes ~1.4 s on a quiet core (tens of seconds under load), and a child whose
parent died in that window lived on until it got there. This module imports nothing of fri_app,
so the pool's initializer and the analysis process set the signal first and import their real
work after.
"""
from __future__ import annotations

import importlib
import os
from typing import Any


def die_with_parent(parent_pid: int) -> None:
    """Have the kernel kill this process when its parent dies; exit now if it already has."""
    try:
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
    except (OSError, AttributeError):  # not Linux: the pipe to the parent closing still ends an idle child
        return
    if os.getppid() != parent_pid:  # the parent died before the signal was set
        os._exit(1)


def tie_then(parent_pid: int, target: str, args: tuple[Any, ...]) -> Any:
    """Die with the parent, then import ``target`` ("package.module:function") and call it with
    ``args``: an initializer or process target whose module is heavy to import."""
    die_with_parent(parent_pid)
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)(*args)
