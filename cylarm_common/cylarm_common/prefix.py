"""Where the ament index is looked for when no workspace was sourced.

`ros2 run`, a sourced workspace and `./cylarm` set AMENT_PREFIX_PATH. A user who runs an
installed tool straight from its environment (`.venv/bin/python -m cylarm_tuner.closed_loop`)
has none, and ament_index_python then finds no package at all, not even those installed beside
the interpreter. What looks packages up (ros_processes, bag) calls `include_own_prefix()` first.
"""
from __future__ import annotations

import os
import sys


def include_own_prefix() -> None:
    """Append this interpreter's prefix to AMENT_PREFIX_PATH when it holds an ament index
    (pip installs the packages' index entries there) and is not on the path yet. Appended, so
    that a sourced workspace listed before it still overlays it, as ROS's own setup does."""
    own = sys.prefix
    if not os.path.isdir(os.path.join(own, 'share', 'ament_index')):
        return
    listed = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if own not in listed:
        os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(listed + [own])
