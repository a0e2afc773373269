"""ROS recordings in (``kincal_pin.measurements.bag``), on small recordings written here with
rosbags' own writers (rosbag2 MCAP and sqlite3, ROS 1) and its typestores.

The oracle: a UR10 whose truth is a perturbed URDF (``oracle.perturbed_urdf``), measured by
plain Pinocchio; the robot stands still at each pose for a while (a tracker samples it with
noise) and moves in between on a cosine profile (the tracker samples that too). The CSV of
the same poses is written by ``oracle.write_pose_csv`` from the means of the samples taken
at rest (numpy, scipy's rotation mean): a recording must calibrate to the same result.
"""

import json

import numpy as np
import pinocchio as pin
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.errors import MeasurementError
from kincal_pin.measurements import from_bag, read_bag, read_csv
from kincal_pin.measurements.bag import MarkerSource

from oracle import perturbed_urdf, write_pose_csv

LINK = "tool0"
STILL, MOVE = 1.0, 0.6      # [s] at rest at each pose, moving between poses
RATE_J, RATE_M = 50.0, 20.0  # [Hz] joint states, tracker
NOISE = (50e-6, np.deg2rad(0.01))  # tracker noise [m, rad]
N_POSES = 24
B = pin.SE3(pin.exp3(np.array([0.2, -0.1, 0.4])), np.array([1.2, -0.4, 0.3]))
M = pin.SE3(pin.exp3(np.array([0.1, 0.3, -0.2])), np.array([0.03, -0.02, 0.05]))


class Session:
    """A simulated calibration session: joint states and tracker samples in time."""

    def __init__(self, tmp_path, ur10, seed=3, moving_only=False, n_poses=None, rate_j=RATE_J,
                 q_noise=0.0):
        rng = np.random.default_rng(seed)
        n = n_poses or N_POSES
        self.joints = ur10.joint_names
        truth = tmp_path / "true.urdf"
        truth.write_text(perturbed_urdf(ur10.urdf_xml, rng))
        model = pin.buildModelFromUrdf(str(truth))
        data = model.createData()
        fid = model.getFrameId(LINK)
        lo, hi = ur10.joint_limits()
        lo, hi = np.maximum(lo, -3.0), np.minimum(hi, 3.0)
        self.Q = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (n, len(lo)))
        still = 0.0 if moving_only else STILL
        period = still + MOVE
        T = n * period

        def q_at(t):
            """Configuration [rad] and joint velocity [rad/s] at time t [s]."""
            i = min(int(t // period), n - 1)
            s = t - i * period
            a, b = self.Q[i], self.Q[(i + 1) % n]
            if not moving_only and (s < still or i == n - 1):
                return a.copy(), np.zeros_like(a)
            u = (s - still) / MOVE
            return (a + (b - a) * (1 - np.cos(np.pi * u)) / 2,
                    (b - a) * np.pi / (2 * MOVE) * np.sin(np.pi * u))

        def measure(q):
            pin.framesForwardKinematics(model, data, q)
            X = B * data.oMf[fid] * M
            return (X.translation + rng.normal(0, NOISE[0], 3),
                    X.rotation @ pin.exp3(rng.normal(0, NOISE[1], 3)))

        t0 = 1_700_000_000.0  # epoch seconds, as a robot's clock gives
        self.t0 = t0
        tj = np.arange(0.0, T, 1 / rate_j)
        self.js = []
        for t in tj:  # the encoders' noise on the positions (velocities: the controller's)
            q, v = q_at(t)
            self.js.append((t0 + t, q + rng.normal(0, q_noise, len(q)), v))
        # tracker samples: at rest away from the stretch's edges, and while moving
        self.tracker, self.rest = [], [[] for _ in range(n)]
        for i in range(n):
            start = i * period
            for t in np.arange(start + 0.1, start + still - 0.1, 1 / RATE_M):
                p, R = measure(self.Q[i])
                self.tracker.append((t0 + t, p, R))
                self.rest[i].append((p, R))
            if i < n - 1:
                for t in np.arange(start + still + 0.1, start + period - 0.1, 1 / RATE_M):
                    self.tracker.append((t0 + t, *measure(q_at(t)[0])))

    def csv(self, path):
        """The CSV of the same poses: the mean of each pose's samples at rest."""
        P = np.array([np.mean([p for p, _ in r], axis=0) for r in self.rest])
        R = np.array([Rotation.from_matrix(np.array([R for _, R in r])).mean().as_matrix()
                      for r in self.rest])
        write_pose_csv(path, self.joints, self.Q, P, R)
        return path


# ------------------------------------------------------------------ writing recordings

def _time(ts, t):
    sec = int(np.floor(t))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))


def _header(ts, t, frame):
    H = ts.types["std_msgs/msg/Header"]
    kw = {"seq": 0} if "seq" in H.__dataclass_fields__ else {}
    return H(stamp=_time(ts, t), frame_id=frame, **kw)


def _transform(ts, t, parent, child, p, R):
    """A TransformStamped: the pose (p [m], R) of ``child`` in ``parent`` at t [s]."""
    T = ts.types
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(ts, t, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)))


def _messages(ts, s, kind="pose", velocity=False, drop_joint=None, swap=False, names=None):
    """[(topic, msgtype, log time [ns], message)] of a session, in log-time order.

    kind: the tracker's message, "pose" (PoseStamped), "transform" (TransformStamped), "point"
    (PointStamped) or "tf" (TFMessage on /tf with other edges, the marker's inverted)."""
    T = ts.types
    out = []
    names = names or s.joints
    for n, (t, q, v) in enumerate(s.js):
        nm, pos, vel = list(names), q.copy(), v.copy()
        if drop_joint is not None and n % 7 == 3:
            k = nm.index(drop_joint)
            nm.pop(k)
            pos, vel = np.delete(pos, k), np.delete(vel, k)
        stamp = t
        if swap and n % 10 == 4 and n + 1 < len(s.js):  # this message's stamp is the next's
            stamp, q1, v1 = s.js[n + 1]
            pos, vel = q1.copy(), v1.copy()
        elif swap and n % 10 == 5:
            stamp, q0, v0 = s.js[n - 1]
            pos, vel = q0.copy(), v0.copy()
        msg = T["sensor_msgs/msg/JointState"](
            header=_header(ts, stamp, ""), name=nm, position=pos,
            velocity=vel if velocity else np.array([], float), effort=np.array([], float))
        out.append(("/joint_states", "sensor_msgs/msg/JointState", int(t * 1e9), msg))
    for t, p, R in s.tracker:
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        Pt, Qt = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
        log = int((t + 0.003) * 1e9)  # the tracker's latency: logged after its stamp
        if kind == "pose":
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=_header(ts, t, "tracker"),
                pose=T["geometry_msgs/msg/Pose"](position=Pt(x=p[0], y=p[1], z=p[2]),
                                                 orientation=Qt(x=x, y=y, z=z, w=w)))
            out.append(("/tracker/tool_pose", "geometry_msgs/msg/PoseStamped", log, msg))
        elif kind == "point":
            msg = T["geometry_msgs/msg/PointStamped"](header=_header(ts, t, "tracker"),
                                                      point=Pt(x=p[0], y=p[1], z=p[2]))
            out.append(("/tracker/tool_point", "geometry_msgs/msg/PointStamped", log, msg))
        elif kind == "transform":
            out.append(("/tracker/tool_tf", "geometry_msgs/msg/TransformStamped", log,
                        _transform(ts, t, "tracker", "tool_marker", p, R)))
        else:  # the marker's edge recorded child -> parent, beside another edge
            inv = pin.SE3(R, p).inverse()
            msg = T["tf2_msgs/msg/TFMessage"](transforms=[
                _transform(ts, t, "world", "odom", np.zeros(3), np.eye(3)),
                _transform(ts, t, "/tool_marker", "tracker", inv.translation, inv.rotation)])
            out.append(("/tf", "tf2_msgs/msg/TFMessage", log, msg))
    out.sort(key=lambda m: m[2])
    return out


def write_recording(path, fmt, msgs):
    """A recording of ``msgs`` with rosbags' own writers: fmt "mcap", "sqlite3" (rosbag2
    folders) or "ros1" (a .bag)."""
    ros1 = fmt == "ros1"
    ts = _store(ros1)
    if ros1:
        writer = Writer1(path)
    else:
        writer = Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP if fmt == "mcap"
                         else StoragePlugin.SQLITE3)
    with writer as w:
        conns = {}
        for topic, typ, log, msg in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            raw = ts.serialize_ros1(msg, typ) if ros1 else ts.serialize_cdr(msg, typ)
            w.write(conns[topic], log, raw)
    return path


def _store(ros1):
    """rosbags' typestore; ROS 1's given tf2_msgs/TFMessage (Noetic's store lacks it)."""
    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register({"tf2_msgs/msg/TFMessage":
                 get_typestore(Stores.ROS2_HUMBLE).fielddefs["tf2_msgs/msg/TFMessage"]})
    return ts


def _recording(tmp_path, s, fmt, name="rec", **kw):
    ts = _store(fmt == "ros1")
    path = tmp_path / (f"{name}.bag" if fmt == "ros1" else name)
    return write_recording(path, fmt, _messages(ts, s, **kw))


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("session")
    ur10 = kp.load_robot("ur10")
    s = Session(tmp, ur10)
    s.csv_path = s.csv(tmp / "poses.csv")
    s.robot = ur10
    s.csv_fit = kp.calibrate(ur10, read_csv(s.csv_path, {1: LINK}, ur10.joint_names),
                             params="full")
    return s


# ------------------------------------------------------------------ the same result as the CSV

CASES = {  # format: (tracker message, --measure source, with JointState velocities)
    "mcap": ("pose", "/tracker/tool_pose:1=tool0", False),
    "sqlite3": ("transform", "/tracker/tool_tf:1=tool0", False),
    "ros1": ("tf", "/tf:tracker>tool_marker:1=tool0", True),
}


@pytest.mark.parametrize("fmt", list(CASES))
def test_recording_calibrates_as_the_csv_of_the_same_poses(tmp_path, session, fmt):
    kind, spec, velocity = CASES[fmt]
    path = _recording(tmp_path, session, fmt, kind=kind, velocity=velocity)
    got = read_bag(path, session.robot, "/joint_states", [spec])
    meas = got.measurements
    assert len(meas) == N_POSES
    assert meas.ordered and meas.joint_names == session.joints
    np.testing.assert_allclose(meas.q, session.Q, atol=1e-12)
    assert got.counts["still_stretches"] == N_POSES
    assert got.counts["marker1_moving"] > 0 and got.counts["marker1_unpaired"] == 0
    assert ("recorded velocities" if velocity else "finite differences") in meas.notes[0]
    assert (got.samples >= (STILL - 0.1) * RATE_J).all()  # the joint samples at rest
    fit = kp.calibrate(session.robot, meas, params="full")
    diff = np.abs(fit.fit.x - session.csv_fit.fit.x).max()
    print(fmt, "max parameter difference bag vs CSV", diff)
    assert diff < 1e-9
    # and the spread of the samples is the tracker's noise
    rms = np.sqrt(3) * np.array(NOISE)  # RMS of the norm of 3-D Gaussian noise
    assert 0.5 * rms[0] < np.median(got.position_spread[1]) < 1.5 * rms[0]
    assert 0.5 * rms[1] < np.median(got.orientation_spread[1]) < 1.5 * rms[1]


def test_a_bare_mcap_file_and_a_point_topic(tmp_path, session):
    path = _recording(tmp_path, session, "mcap", kind="point")
    bare = next(path.glob("*.mcap"))
    a = from_bag(path, session.robot, measure="/tracker/tool_point:1=tool0")
    b = from_bag(bare, session.robot, measure={"/tracker/tool_point": (1, "tool0")})
    assert a.markers[0].rotation is None and a.markers[0].position.shape == (N_POSES, 3)
    np.testing.assert_array_equal(a.markers[0].position, b.markers[0].position)
    want = np.array([np.mean([p for p, _ in r], axis=0) for r in session.rest])
    np.testing.assert_allclose(a.markers[0].position, want, atol=1e-12)


# ------------------------------------------------------------------ messy recordings

def test_out_of_order_stamps_are_sorted(tmp_path, session):
    plain = read_bag(_recording(tmp_path, session, "mcap", name="a"), session.robot,
                     measure=["/tracker/tool_pose:1=tool0"])
    swapped = read_bag(_recording(tmp_path, session, "mcap", name="b", swap=True),
                       session.robot, measure=["/tracker/tool_pose:1=tool0"])
    n = plain.counts["joint_messages"]
    assert swapped.counts["joint_messages_out_of_order"] == len(range(5, n, 10))
    assert plain.counts["joint_messages_out_of_order"] == 0
    assert any("stamped before an earlier one: sorted" in n for n in swapped.measurements.notes)
    np.testing.assert_array_equal(swapped.measurements.q, plain.measurements.q)
    np.testing.assert_array_equal(swapped.measurements.markers[0].position,
                                  plain.measurements.markers[0].position)


def test_a_joint_missing_from_some_messages_is_dropped_and_counted(tmp_path, session):
    path = _recording(tmp_path, session, "sqlite3", drop_joint="elbow_joint")
    got = read_bag(path, session.robot, measure=["/tracker/tool_pose:1=tool0"])
    n = got.counts["joint_messages"]
    lacking = len(range(3, n, 7))
    assert got.counts["joint_messages_incomplete"] == lacking
    assert got.counts["joint_samples"] == n - lacking
    assert any(f"{lacking} of {n} message(s) lack a joint reading (elbow_joint ({lacking}))"
               in x for x in got.measurements.notes), got.measurements.notes
    np.testing.assert_allclose(got.measurements.q, session.Q, atol=1e-12)


def test_foreign_joints_are_ignored_with_a_note(tmp_path, session):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    msgs = _messages(ts, session, names=session.joints)
    for _, typ, _, m in msgs:  # a gripper joint in the same messages
        if typ.endswith("JointState"):
            m.name.append("gripper_finger_joint")
            m.position = np.r_[m.position, 0.02]
    got = from_bag(write_recording(tmp_path / "g", "mcap", msgs), session.robot,
                   measure=["/tracker/tool_pose:1=tool0"])
    assert any("gripper_finger_joint are not the robot's readings: ignored" in n
               for n in got.notes)
    assert got.joint_names == session.joints


def test_a_missing_topic_names_it_and_the_topics_present(tmp_path, session):
    path = _recording(tmp_path, session, "mcap")
    with pytest.raises(MeasurementError) as e:
        from_bag(path, session.robot, measure=["/camera/tool_pose:1=tool0"])
    msg = str(e.value)
    assert "topic /camera/tool_pose (marker 1) is not in the recording" in msg
    assert "/joint_states (sensor_msgs/msg/JointState)" in msg
    assert "/tracker/tool_pose (geometry_msgs/msg/PoseStamped)" in msg
    with pytest.raises(MeasurementError, match="topic /js .joint states. is not in"):
        from_bag(path, session.robot, "/js", measure=["/tracker/tool_pose:1=tool0"])
    with pytest.raises(MeasurementError, match="carries sensor_msgs/msg/JointState; expected "
                       "geometry_msgs/msg/PoseStamped"):
        from_bag(path, session.robot, measure=["/joint_states:1=tool0"])


def test_a_tf_edge_that_is_not_there_lists_the_edges(tmp_path, session):
    path = _recording(tmp_path, session, "ros1", kind="tf")
    with pytest.raises(MeasurementError, match="no transform between world and tool_marker "
                       "on /tf; the edges there: tool_marker>tracker, world>odom"):
        from_bag(path, session.robot, measure=["/tf:world>tool_marker:1=tool0"])
    with pytest.raises(MeasurementError, match="is a TF topic: name the two frames"):
        from_bag(path, session.robot, measure=["/tf:1=tool0"])


def test_a_moving_robot_with_no_still_stretch(tmp_path, session, ur10):
    s = Session(tmp_path, ur10, moving_only=True)
    path = _recording(tmp_path, s, "mcap")
    with pytest.raises(MeasurementError) as e:
        from_bag(path, ur10, measure=["/tracker/tool_pose:1=tool0"])
    assert "the robot never stands still on /joint_states" in str(e.value)
    assert "the longest still run lasts" in str(e.value)
    assert main(["bag2csv", "ur10", str(path), "--measure", "/tracker/tool_pose:1=tool0",
                 "-o", str(tmp_path / "p.csv")]) == 2
    assert not (tmp_path / "p.csv").exists()


@pytest.mark.parametrize("spec, match", [
    ("/tracker/tool_pose", "expected TOPIC:K=LINK"),
    ("/tf:world", "an unquoted > is the shell's"),
    ("/tf:world>:1=tool0", "two different frame names"),
    ("/tracker/tool_pose:x=tool0", "expected TOPIC:K=LINK"),
])
def test_bad_marker_sources(spec, match):
    with pytest.raises(MeasurementError, match=match):
        MarkerSource.parse(spec)


def test_damaged_and_wrong_inputs_are_one_error(tmp_path, session):
    bad = tmp_path / "junk.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    with pytest.raises(MeasurementError, match="junk.mcap: cannot be read as a ROS recording"):
        from_bag(bad, session.robot, measure=["/t:1=tool0"])
    (tmp_path / "folder").mkdir()
    with pytest.raises(MeasurementError, match="without metadata.yaml"):
        from_bag(tmp_path / "folder", session.robot, measure=["/t:1=tool0"])
    with pytest.raises(MeasurementError, match="unknown recording format '.txt'"):
        (tmp_path / "x.txt").write_text("x")
        from_bag(tmp_path / "x.txt", session.robot, measure=["/t:1=tool0"])



@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_truncated_and_flipped_recordings_are_one_error(tmp_path, session, fmt):
    rec = _recording(tmp_path, session, fmt)
    f = rec if fmt == "ros1" else next(p for p in rec.iterdir() if p.suffix in (".db3", ".mcap"))
    raw = f.read_bytes()
    flipped = bytearray(raw)
    flipped[len(raw) // 2::97] = bytes(b ^ 0x5A for b in flipped[len(raw) // 2::97])
    for name, data in (("cut", raw[: len(raw) * 2 // 3]), ("flipped", bytes(flipped))):
        bad = tmp_path / f"{name}{f.suffix}"
        bad.write_bytes(data)
        with pytest.raises(MeasurementError, match=f"{bad.name}: cannot be read as a ROS "
                           "recording"):
            from_bag(bad, session.robot, measure=["/tracker/tool_pose:1=tool0"])


# ------------------------------------------------------------------ the command line

def test_cli_calibrate_from_a_bag_and_bag2csv(tmp_path, session, capsys):
    path = _recording(tmp_path, session, "ros1", kind="pose")
    spec = "/tracker/tool_pose:1=tool0"
    assert main(["calibrate", "ur10", "--bag", str(path), "--joints", "/joint_states",
                 "--measure", spec, "--params", "full", "--quiet",
                 "--json", str(tmp_path / "bag.json")]) == 0
    out = capsys.readouterr().out
    assert f"read {path} (ROS 1 bag)" in out
    csv = tmp_path / "poses.csv"
    assert main(["bag2csv", "ur10", str(path), "--measure", spec, "-o", str(csv)]) == 0
    header = csv.read_text().splitlines()[0].split(",")
    assert header[-5:] == ["time_s", "samples", "spread_q_rad", "spread_pos1_m",
                           "spread_rot1_rad"]
    assert main(["calibrate", "ur10", str(csv), "--marker", "1=tool0", "--params", "full",
                 "--quiet", "--json", str(tmp_path / "csv.json")]) == 0
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("bag.json", "csv.json"))
    pa = {p["name"]: p["value"] for p in a["parameters"]}
    pb = {p["name"]: p["value"] for p in b["parameters"]}
    assert pa.keys() == pb.keys()
    assert max(abs(pa[k] - pb[k]) for k in pa) < 1e-9
    want = {p["name"]: p["value"] for p in session.csv_fit.parameters()}
    assert max(abs(pa[k] - want[k]) for k in pa) < 1e-9
    # the output never replaces the recording; a bad option is one error line
    assert main(["bag2csv", "ur10", str(path), "--measure", spec, "-o", str(path),
                 "--overwrite"]) == 2
    assert main(["calibrate", "ur10", str(csv), "--bag", str(path), "--measure", spec]) == 2
    err = capsys.readouterr().err
    assert err.count("kincal: error:") == 2
    assert "give a CSV or --bag, not both" in err


def test_a_folder_recording_on_the_command_line(tmp_path, session, capsys):
    path = _recording(tmp_path, session, "sqlite3", kind="pose")
    csv = tmp_path / "f.csv"
    assert main(["bag2csv", "ur10", str(path), "--measure", "/tracker/tool_pose:1=tool0",
                 "-o", str(csv)]) == 0
    meas = read_csv(csv, {1: LINK}, session.joints)
    assert meas.ordered and len(meas) == N_POSES
    np.testing.assert_allclose(meas.q, session.Q, atol=1e-12)
    capsys.readouterr()
    assert main(["calibrate", "ur10", "--bag", str(path), "--validate-bag", str(path),
                 "--measure", "/tracker/tool_pose:1=tool0", "--params", "full", "--quiet",
                 "--json", str(tmp_path / "v.json")]) == 0
    assert json.loads((tmp_path / "v.json").read_text())["n_validation_poses"] == N_POSES
    capsys.readouterr()
    assert main(["calibrate", "ur10", "--bag", str(path), "--measure", "/camera/pose:1=tool0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("kincal: error: ") and "/camera/pose" in err[0]


def test_a_tracker_on_another_clock_pairs_nothing(tmp_path, session):
    ts = _store(False)
    msgs = _messages(ts, session)
    for _, typ, _, m in msgs:
        if typ.endswith("PoseStamped"):
            m.header.stamp.sec += 100
    with pytest.raises(MeasurementError, match="none of its .* samples lies in a still stretch"):
        from_bag(write_recording(tmp_path / "c", "mcap", msgs), session.robot,
                 measure=["/tracker/tool_pose:1=tool0"])


def test_a_nonstandard_type_definition_is_refused_and_never_registered(tmp_path, session):
    import sys
    ts = _store(False)
    path = tmp_path / "h"
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        msgdef, _ = ts.generate_msgdef("sensor_msgs/msg/JointState", ros_version=2)
        c = w.add_connection("/joint_states", "sensor_msgs/msg/JointState",
                             msgdef=msgdef, rihs01="RIHS01_" + "0" * 64)
        for _, typ, log, m in _messages(ts, session)[:5]:
            w.write(c, log, ts.serialize_cdr(m, typ))
    sys.modules.pop("rosbags.usertypes", None)
    with pytest.raises(MeasurementError, match="definition differs from the standard one"):
        from_bag(path, session.robot, measure=["/joint_states:1=tool0"])
    ok = _recording(tmp_path, session, "mcap")
    from_bag(ok, session.robot, measure=["/tracker/tool_pose:1=tool0"])
    assert "rosbags.usertypes" not in sys.modules  # no definition of the file registered


def test_noisy_encoders_at_a_high_rate_still_stand_still(tmp_path, ur10):
    """Differences over +-window/10, not neighbour to neighbour: 1e-5 rad of encoder noise at
    500 Hz would read as motion between neighbours."""
    from kincal_pin.measurements.still import joint_speed
    s = Session(tmp_path, ur10, n_poses=4, rate_j=500.0, q_noise=1e-5)
    got = read_bag(_recording(tmp_path, s, "mcap"), ur10,
                   measure=["/tracker/tool_pose:1=tool0"])
    assert got.counts["still_stretches"] == 4 and got.counts["short_stretches"] == 0
    np.testing.assert_allclose(got.measurements.q, s.Q, atol=5e-6)  # 1e-5 / sqrt(~450)
    assert np.median(got.joint_spread) == pytest.approx(1e-5, rel=0.2)
    t = np.array([j[0] for j in s.js]) - s.t0
    q = np.array([j[1] for j in s.js])
    rest = t < STILL - 0.1  # the first pose, at rest
    neighbours = joint_speed(t[rest], q[rest], span=0.0)
    spanned = joint_speed(t[rest], q[rest], span=0.05)
    print("speed at rest [rad/s]: neighbours median", np.median(neighbours), "max",
          neighbours.max(), "; over +-0.05 s median", np.median(spanned), "max", spanned.max())
    assert neighbours.max() > 0.01 > 10 * spanned.max()
