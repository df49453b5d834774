"""Imports MuJoCo MJX without its optional-backend notices.

`mujoco.mjx` tries its optional Warp backend at import and prints "Failed to import warp: ..." and "Failed to
import mujoco_warp: ..." when warp-lang is absent. This project never uses that backend (its renderer and
physics are pure JAX), so on every command the notices read like a broken install. Only those two lines are
dropped; anything else the import prints is passed on.
"""

import contextlib
import io
import sys

_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")

if "mujoco.mjx" not in sys.modules:
    _captured = io.StringIO()
    with contextlib.redirect_stdout(_captured):
        import mujoco.mjx  # noqa: F401
    for _line in _captured.getvalue().splitlines(keepends=True):
        if not _line.startswith(_NOTICES):
            sys.stdout.write(_line)
