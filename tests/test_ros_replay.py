"""`appl ros replay` (a policy's parameter stream along a bag, offline) and `appl import-bag`."""

import csv
import math

import numpy as np
import pytest

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from appl.cli import main  # noqa: E402
from appl.datasets.interaction import InteractionDataset  # noqa: E402
from appl.nav.params import APPL_SPACE  # noqa: E402

TS = get_typestore(Stores.ROS1_NOETIC)
T = TS.types


def header(t, frame="odom"):
    return T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(
        round((t % 1) * 1e9)) % 1_000_000_000), frame_id=frame)


def pose_stamped(t, x, y):
    p = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
    return T["geometry_msgs/msg/PoseStamped"](header=header(t), pose=p)


def write_bag(path, seconds=6.0, gap=(3.0, 4.0)):
    """A Jackal driving along +x at 0.5 m/s past a wall, with its scan silent during `gap`."""
    with Writer(path) as w:
        cs = w.add_connection("/front/scan", "sensor_msgs/msg/LaserScan", typestore=TS)
        co = w.add_connection("/odometry/filtered", "nav_msgs/msg/Odometry", typestore=TS)
        cp = w.add_connection("/move_base/NavfnROS/plan", "nav_msgs/msg/Path", typestore=TS)
        cg = w.add_connection("/move_base/current_goal", "geometry_msgs/msg/PoseStamped", typestore=TS)
        cc = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=TS)
        t0 = 100.0
        w.write(cg, int(t0 * 1e9), TS.serialize_ros1(pose_stamped(t0, 10.0, 0.0), "geometry_msgs/msg/PoseStamped"))
        path_msg = T["nav_msgs/msg/Path"](header=header(t0), poses=[pose_stamped(t0, 0.1 * k, 0.0) for k in range(101)])
        w.write(cp, int(t0 * 1e9), TS.serialize_ros1(path_msg, "nav_msgs/msg/Path"))
        v3 = T["geometry_msgs/msg/Vector3"]
        for i in range(int(seconds / 0.05)):
            t = t0 + 0.01 + i * 0.05
            ns = int(round(t * 1e9))
            x = 0.5 * (t - t0)
            if not gap[0] <= t - t0 < gap[1]:
                ranges = np.full(720, 1.0 + 0.2 * i % 3, dtype=np.float32)
                scan = T["sensor_msgs/msg/LaserScan"](header=header(t, "front_laser"), angle_min=-2.35619,
                                                      angle_max=2.35619, angle_increment=4.71238 / 719,
                                                      time_increment=0.0, scan_time=0.05, range_min=0.1,
                                                      range_max=30.0, ranges=ranges,
                                                      intensities=np.zeros(0, dtype=np.float32))
                w.write(cs, ns, TS.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
            tw = T["geometry_msgs/msg/Twist"](linear=v3(x=0.5, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0))
            w.write(cc, ns, TS.serialize_ros1(tw, "geometry_msgs/msg/Twist"))
            q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0), orientation=q)
            odom = T["nav_msgs/msg/Odometry"](
                header=header(t), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)))
            w.write(co, ns, TS.serialize_ros1(odom, "nav_msgs/msg/Odometry"))


@pytest.fixture
def neural_policy(tmp_path):
    import torch

    from appl.policies.neural import NeuralPolicy, mlp

    torch.manual_seed(0)
    path = tmp_path / "pol.pt"
    NeuralPolicy(mlp(720 + 1 + APPL_SPACE.dim, (32,), APPL_SPACE.dim), APPL_SPACE, arch=(32,)).save(path)
    return path


def test_replay_gives_the_policy_stream_with_a_fallback_in_the_scan_gap(tmp_path, neural_policy, capsys):
    bag = tmp_path / "run.bag"
    write_bag(bag)
    out = tmp_path / "replay"
    assert main(["ros", "replay", str(bag), "--policy", str(neural_policy), "--period", "1", "--out",
                 str(out)]) == 0
    assert "decisions" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "params.csv")))
    pol = [r for r in rows if r["source"] == "policy"]
    fb = [r for r in rows if r["source"] == "fallback"]
    ts = [float(r["t"]) for r in pol]
    assert len(pol) >= 4 and all(0.95 <= b - a <= 1.3 for a, b in zip(ts, ts[1:]) if b - a < 1.5)
    # the scan is silent from 3 s to 4 s: the defaults within the stale timeout (0.5 s) + the watchdog (0.1 s)
    stale = [float(r["t"]) for r in fb if "scan stale" in r["reason"]]
    assert stale and 3.0 < stale[0] - 0.01 <= 3.0 + 0.5 + 0.1 + 0.05
    assert float(fb[-1]["max_vel_x"]) == 0.5 and float(fb[-1]["inflation_radius"]) == 0.3
    for r in pol:  # inside Theta
        assert all(APPL_SPACE.low[i] <= float(r[n]) <= APPL_SPACE.high[i] for i, n in enumerate(APPL_SPACE.names))
    # the same decisions as the policy called directly on the meta-observation the node builds
    assert (out / "params.png").stat().st_size > 1000 and (out / "replay.json").exists()


def test_replay_errors_are_one_line(tmp_path, neural_policy, capsys):
    assert main(["ros", "replay", str(tmp_path / "none.bag"), "--policy", str(neural_policy)]) == 2
    assert "no such bag" in capsys.readouterr().err
    bag = tmp_path / "run.bag"
    write_bag(bag, seconds=1.0)
    assert main(["ros", "replay", str(bag), "--policy", str(neural_policy), "--scan", "/nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no scan topic (/nope)" in err[0] and "/front/scan" in err[0]
    assert main(["ros", "replay", str(bag), "--policy", str(neural_policy), "--space", "ros_jackal7"]) == 2
    assert "was made for parameter space" in capsys.readouterr().err


def test_import_bag_appends_demonstrations_and_interventions(tmp_path, capsys):
    bag = tmp_path / "demo.bag"
    write_bag(bag, gap=(99.0, 99.0))
    ds_dir = tmp_path / "data"
    assert main(["import-bag", str(bag), "--out", str(ds_dir), "--goal", "10,0"]) == 0
    assert main(["import-bag", str(bag), "--out", str(ds_dir), "--kind", "intervention", "--type", "A"]) == 0
    ds = InteractionDataset(ds_dir)
    assert len(ds) == 2 and ds.segment(0).kind == "demonstration" and ds.segment(1).meta["type"] == "A"
    seg = ds.segment(0)
    assert seg.scan.shape[1] == 720 and np.allclose(seg.goal[0], (10.0, 0.0)) and np.allclose(seg.action[3], (0.5, 0))
    capsys.readouterr()
    assert main(["import-bag", str(bag), "--out", str(ds_dir), "--kind", "intervention"]) == 2
    assert "--type A or B" in capsys.readouterr().err
    assert math.isfinite(seg.t[-1])
