"""ROS bag import: a bag written with rosbags becomes a segment; a bag without a scan topic is a clear error."""

import math

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from appl.datasets.interaction import DatasetError  # noqa: E402
from appl.datasets.rosbag_import import segment_from_rosbag  # noqa: E402

TS = get_typestore(Stores.ROS1_NOETIC)
T = TS.types


def _header(t):
    stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int((t % 1) * 1e9))
    return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base_link")


def _write_bag(path, with_scan=True, beams=1081):
    with Writer(path) as w:
        cs = w.add_connection("/front/scan", "sensor_msgs/msg/LaserScan", typestore=TS) if with_scan else None
        cc = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=TS)
        co = w.add_connection("/odometry/filtered", "nav_msgs/msg/Odometry", typestore=TS)
        for i in range(60):
            t = 1.0 + i * 0.05
            ns = int(t * 1e9)
            if cs is not None:
                ranges = np.full(beams, 2.0, dtype=np.float32)
                scan = T["sensor_msgs/msg/LaserScan"](header=_header(t), angle_min=-2.35619, angle_max=2.35619,
                                                      angle_increment=4.71238 / (beams - 1), time_increment=0.0,
                                                      scan_time=0.05, range_min=0.1, range_max=30.0, ranges=ranges,
                                                      intensities=np.zeros(0, dtype=np.float32))
                w.write(cs, ns, TS.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
            v3 = T["geometry_msgs/msg/Vector3"]
            tw = T["geometry_msgs/msg/Twist"](linear=v3(x=0.5, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.1))
            w.write(cc, ns, TS.serialize_ros1(tw, "geometry_msgs/msg/Twist"))
            yaw = 0.1 * i * 0.05
            q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.025 * i, y=0.0, z=0.0),
                                               orientation=q)
            odom = T["nav_msgs/msg/Odometry"](
                header=_header(t), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)))
            w.write(co, ns, TS.serialize_ros1(odom, "nav_msgs/msg/Odometry"))


def test_bag_becomes_a_segment(tmp_path):
    bag = tmp_path / "demo.bag"
    _write_bag(bag)
    seg = segment_from_rosbag(bag, goal=(5.0, 0.0))
    assert 50 <= len(seg) <= 60 and seg.scan.shape[1] == 720
    assert np.allclose(seg.scan[0], 2.0) and np.allclose(seg.action[5], (0.5, 0.1))
    assert seg.pose[-1, 0] > seg.pose[0, 0] and np.allclose(seg.goal[0], (5.0, 0.0))


def test_bag_without_a_scan_topic_is_a_clear_error(tmp_path):
    bag = tmp_path / "noscan.bag"
    _write_bag(bag, with_scan=False)
    with pytest.raises(DatasetError, match="no sensor_msgs/msg/LaserScan topic for the scan"):
        segment_from_rosbag(bag)
    with pytest.raises(DatasetError, match="no such bag"):
        segment_from_rosbag(tmp_path / "missing.bag")
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\ngarbage")
    with pytest.raises(DatasetError, match="not a readable ROS bag"):
        segment_from_rosbag(bad)
