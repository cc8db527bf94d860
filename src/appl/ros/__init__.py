"""appl on a robot: ROS 1 (Noetic) nodes over rospy, and offline tools over rosbags.

* `appl.ros.node` — `appl ros run --policy FILE`: sets move_base's parameters live through dynamic_reconfigure.
* `appl.ros.sim` — `appl ros sim WORLD`: the simulator behind the Jackal's ROS interface, with real
  dynamic_reconfigure servers, so the node (or any ROS tool) runs against it on a real ROS master.
* `appl.ros.replay` — `appl ros replay BAG`: the parameters a policy would have set along a recorded bag.
* `appl.ros.export` — `appl export FILE --onnx`: a policy for robots without this package's Python stack.
* `appl.ros.bridge` / `appl.ros.reconfigure` — what these share, with no ROS import.

rospy is not on PyPI: it comes with ROS (or Debian's python3-rospy for /usr/bin/python3). Run the ROS commands
with an interpreter that has both rospy and appl, e.g. a venv made with `--system-site-packages` on top of the
ROS Python (docs/ros.md). `require_rospy` turns its absence into one line that says so.
"""

from __future__ import annotations

import sys


def require_rospy():
    """The rospy module, or a one-line RosError saying how to get it."""
    try:
        import rospy
    except ImportError:
        from appl.ros.bridge import RosError

        raise RosError(f"rospy is not importable by this Python ({sys.executable}); install ROS Noetic's Python "
                       "client (Debian: apt-get install python3-rospy python3-dynamic-reconfigure python3-sensor-msgs "
                       "python3-nav-msgs python3-geometry-msgs) and run appl from a venv made with "
                       "'/usr/bin/python3 -m venv --system-site-packages' (docs/ros.md)") from None
    return rospy
