"""`formation run --ros2` against ROS 2 software that is not ours (tests/tests/ros2.rs).

A Zenoh router of this script's own on loopback (eclipse-zenoh, mode "router", as ROS 2's
`rmw_zenohd` is), then:
  - pyzeros (an rmw_zenoh node in Python) subscribes to /formation/RL/pose and /clock as a ROS
    node would: by the exact key rmw_zenoh uses (domain, topic, DDS type, type hash);
  - a plain Zenoh subscriber takes every sample of the domain with its attachment (pyzeros
    ignores attachments), and a liveliness subscriber the ROS graph's tokens;
  - rclpy (ros-rclpy, Fast DDS type support: it cannot listen on Zenoh) is the reference for
    the encoding and the type hashes: `deserialize_message` must decode what formation sent, and
    the hash its type support reports must be the one in the key.
Every pose must be trajectory.csv's row bit for bit, at t = tick·dt.

Usage: python ros2_live.py live|flap FORMATION SCENARIO OUT_DIR
  live: one run in real time with the router up throughout;
  flap: the router goes 1.5 s into the run and comes back 1.5 s later: formation says so, goes
        on, and publishes again.
Exit status 0 when every check held; each failure is printed.
"""

import asyncio
import csv
import ctypes
import hashlib
import json
import math
import os
import socket
import struct
import sys
import time

import asyncio_for_robotics as afor
import pyzeros
import xxhash
import zenoh
from ros2_pyterfaces.cyclone.all_msgs import Clock as CyClock
from ros2_pyterfaces.cyclone.all_msgs import PoseStamped as CyPoseStamped
from ros2_pyterfaces.cyclone.geometry_msgs.msg import TransformStamped as CyTransformStamped
from ros2_pyterfaces.cyclone.idl import IdlStruct, types
from dataclasses import dataclass, field


def lttng_files():
    """rclpy's tracing (lttng-ust, in ros-tracetools) makes these in /dev/shm when it loads."""
    return {f for f in os.listdir("/dev/shm") if f.startswith("lttng-ust-wait-")}


LTTNG_BEFORE = lttng_files()

import rclpy.serialization  # noqa: E402 (after the look at /dev/shm)
from geometry_msgs.msg import PoseStamped as RosPoseStamped  # noqa: E402
from rosgraph_msgs.msg import Clock as RosClock  # noqa: E402

DOMAIN = 0
POSE_DDS = "geometry_msgs::msg::dds_::PoseStamped_"
TF_DDS = "tf2_msgs::msg::dds_::TFMessage_"
CLOCK_DDS = "rosgraph_msgs::msg::dds_::Clock_"

problems = []


def check(ok, what):
    if not ok:
        problems.append(what)
        print(f"FAILED: {what}", file=sys.stderr)
    return ok


@dataclass
class CyTFMessage(IdlStruct, typename="tf2_msgs/msg/TFMessage"):
    transforms: types.sequence[CyTransformStamped] = field(default_factory=list)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


SESSIONS = []


def opened(mode, endpoint):
    """A Zenoh session, closed at the end whatever happens (an open one keeps the interpreter
    alive, and one not closed leaves its shared memory in /dev/shm)."""
    session = zenoh.open(config(mode, endpoint))
    SESSIONS.append(session)
    return session


def config(mode, endpoint):
    key = "listen" if mode == "router" else "connect"
    return zenoh.Config.from_json5(json.dumps({
        "mode": mode,
        key: {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }))


def type_hash(cls):
    """RIHS01 of a message type, as its rosidl type support (C) reports it to rcl."""
    cls.__class__.__import_type_support__()
    api = ctypes.pythonapi
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    api.PyCapsule_GetName.restype = ctypes.c_char_p
    api.PyCapsule_GetName.argtypes = [ctypes.py_object]
    capsule = cls._TYPE_SUPPORT
    ptr = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))

    class Hash(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint8), ("value", ctypes.c_uint8 * 32)]

    get = ctypes.CFUNCTYPE(ctypes.POINTER(Hash), ctypes.c_void_p)

    class TypeSupport(ctypes.Structure):  # rosidl_message_type_support_t
        _fields_ = [("identifier", ctypes.c_char_p), ("data", ctypes.c_void_p),
                    ("func", ctypes.c_void_p), ("get_type_hash", get)]

    h = TypeSupport.from_address(ptr).get_type_hash(ptr).contents
    return f"RIHS{h.version:02d}_" + bytes(h.value).hex()


def tf_message_hash():
    """RIHS01 of tf2_msgs/msg/TFMessage (no tf2_msgs on PyPI) by REP 2011's rule
    (rosidl_generator_type_description.calculate_type_hash), from its one field and
    TransformStamped's type description as ros-geometry-msgs ships it."""
    # where pip puts ros-geometry-msgs' share/ (no ament environment is set up here)
    path = os.path.join(sys.prefix, "share", "geometry_msgs", "msg", "TransformStamped.json")
    with open(path) as f:
        ts = json.load(f)["type_description_msg"]
    refs = sorted([ts["type_description"]] + ts["referenced_type_descriptions"], key=lambda r: r["type_name"])
    full = {"type_description": {"type_name": "tf2_msgs/msg/TFMessage", "fields": [
        # an unbounded sequence of a nested type: 1 + 144
        {"name": "transforms", "type": {"type_id": 145, "capacity": 0, "string_capacity": 0,
                                        "nested_type_name": "geometry_msgs/msg/TransformStamped"}}]},
        "referenced_type_descriptions": refs}
    for r in full["referenced_type_descriptions"]:
        for f in r["fields"]:
            f.pop("default_value", None)
    text = json.dumps(full, separators=(", ", ": "), sort_keys=False)
    return "RIHS01_" + hashlib.sha256(text.encode()).hexdigest()


class Spy:
    """Every sample of the domain (key, payload, attachment) and every graph token."""

    def __init__(self, endpoint):
        self.session = opened("client", endpoint)
        self.samples = []
        self.tokens = {}
        self.session.declare_subscriber(f"{DOMAIN}/**", self._sample)
        self.session.liveliness().declare_subscriber("@ros2_lv/**", self._token, history=True)

    def _sample(self, s):
        att = s.attachment.to_bytes() if s.attachment is not None else None
        self.samples.append((str(s.key_expr), s.payload.to_bytes(), att, time.monotonic()))

    def _token(self, s):
        self.tokens[str(s.key_expr)] = str(s.kind)

    def close(self):
        self.session.close()


def read_rows(out):
    rows = {}
    with open(os.path.join(out, "trajectory.csv")) as f:
        for r in csv.DictReader(f):
            rows[(int(r["tick"]), r["robot"])] = (float(r["t"]), float(r["x"]), float(r["y"]), float(r["theta"]))
    return rows


def check_tokens(spy, robots):
    nodes = [t for t in spy.tokens if "/NN/" in t]
    check(any(t.endswith("/NN/%/%/formation") for t in nodes), f"no token of node /formation among {nodes}")
    pubs = {t.split("/")[9]: t for t in spy.tokens if "/MP/" in t}
    for robot in robots:
        check(f"%formation%{robot}%pose" in pubs, f"no publisher token of /formation/{robot}/pose")
    check("%tf" in pubs and pubs["%tf"].endswith("/::,100:,:,:,,"), f"/tf's token: {pubs.get('%tf')}")
    check("%clock" in pubs and pubs["%clock"].endswith("/2::,1:,:,:,,"), f"/clock's token: {pubs.get('%clock')}")
    ours = [t for t in nodes if t.endswith("/formation")]
    zid = ours[0].split("/")[2] if ours else None
    for t in pubs.values():
        parts = t.split("/")
        check(len(parts) == 13 and parts[2] == zid and parts[3] == "0", f"a publisher token not of the node: {t}")
    return pubs


def check_samples(spy, pubs, rows, dt, from_start):
    """Every sample: its key, attachment and payload; the poses against trajectory.csv.
    `from_start`: the spy was there before the first sample (else it joined later)."""
    by_topic = {}
    for key, payload, att, _ in spy.samples:
        by_topic.setdefault(key, []).append((payload, att))
    keyed = {}
    for mangled, token in pubs.items():
        parts = token.split("/")
        data_key = f"{DOMAIN}/{mangled.replace('%', '/').strip('/')}/{parts[10]}/{parts[11]}"
        keyed[data_key] = (mangled, token)
        gid = xxhash.xxh3_128(token.encode()).intdigest().to_bytes(16, "little")
        samples = by_topic.get(data_key, [])
        check(samples, f"nothing on {data_key}")
        first = None
        for i, (_, att) in enumerate(samples):
            if not check(att is not None and len(att) == 33, f"{data_key}: attachment {att!r}"):
                break
            seq, sent = struct.unpack("<qq", att[:16])
            # rmw_zenoh's sequence numbers: from 1, one more each sample
            first = first if first is not None else (1 if from_start else seq)
            ok = seq == first + i and att[16] == 16 and att[17:] == gid and abs(sent - time.time_ns()) < 600e9
            if not check(ok, f"{data_key} sample {i}: seq {seq}, length byte {att[16]}, gid "
                             f"{att[17:].hex()} (want {gid.hex()}), sent {sent}"):
                break
    check(set(by_topic) <= set(keyed), f"samples on keys nobody announced: {set(by_topic) - set(keyed)}")
    poses = 0
    for key, samples in by_topic.items():
        mangled = keyed.get(key, ("",))[0]
        for payload, _ in samples:
            if key.split("/")[-2] == POSE_DDS:
                robot = mangled.split("%")[2]
                ros = rclpy.serialization.deserialize_message(payload, RosPoseStamped)
                cy = CyPoseStamped.deserialize(payload)
                tick = round((ros.header.stamp.sec + ros.header.stamp.nanosec * 1e-9) / dt)
                row = rows.get((tick, robot))
                p, q = ros.pose.position, ros.pose.orientation
                got = (p.x, p.y, 2 * math.atan2(q.z, q.w))
                ok = (row is not None and ros.header.frame_id == "world" and p.z == 0.0
                      and (p.x, p.y) == row[1:3] and abs(got[2] - row[3]) < 1e-12
                      and ros.header.stamp.sec * 10**9 + ros.header.stamp.nanosec == round(tick * dt * 1e9)
                      and cy.pose.position.x == p.x and cy.header.frame_id == "world")
                if not check(ok, f"{robot} tick {tick}: {ros} against the row {row}"):
                    return
                poses += 1
            elif key.split("/")[-2] == CLOCK_DDS:
                ros = rclpy.serialization.deserialize_message(payload, RosClock)
                check(CyClock.deserialize(payload).clock.sec == ros.clock.sec, "the clock decodes differently")
            elif key.split("/")[-2] == TF_DDS:
                tf = CyTFMessage.deserialize(payload)
                for t in tf.transforms:
                    tick = round((t.header.stamp.sec + t.header.stamp.nanosec * 1e-9) / dt)
                    row = rows.get((tick, t.child_frame_id))
                    ok = (row is not None and t.header.frame_id == "world"
                          and (t.transform.translation.x, t.transform.translation.y) == row[1:3])
                    if not check(ok, f"/tf {t.child_frame_id} tick {tick} against {row}"):
                        return
    return poses


def check_hashes(pubs):
    want = {POSE_DDS: type_hash(RosPoseStamped), CLOCK_DDS: type_hash(RosClock), TF_DDS: tf_message_hash()}
    for token in pubs.values():
        parts = token.split("/")
        check(want.get(parts[10]) == parts[11], f"{parts[10]}: hash {parts[11]}, the type support's {want.get(parts[10])}")


async def listen(sub, out):
    async for m in sub.listen_reliable():
        out.append(m)


async def run_formation(argv, router_flap=None):
    proc = await asyncio.create_subprocess_exec(*argv, stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE)
    if router_flap:
        await router_flap()
    out, err = await proc.communicate()
    return proc.returncode, out.decode(), err.decode()


def main():
    mode, formation, scenario, out_dir = sys.argv[1:5]
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = opened("router", endpoint)
    spy = Spy(endpoint)
    run_dir = os.path.join(out_dir, f"ros2-{mode}")
    argv = [formation, "run", scenario, "--ros2", endpoint, "--realtime", "1", "--out", run_dir]
    got_poses, got_clock = [], []
    state = {"router": router, "gone_at": None, "back_at": None}

    async def flap():
        await asyncio.sleep(1.5)
        state["router"].close()
        state["gone_at"] = time.monotonic()
        await asyncio.sleep(1.5)
        state["router"] = opened("router", endpoint)
        spy.session.close()
        spy.__init__(endpoint)
        state["back_at"] = time.monotonic()

    @afor.scoped
    async def go():
        subs = [pyzeros.Sub(CyPoseStamped, "/formation/RL/pose"), pyzeros.Sub(CyClock, "/clock")]
        tasks = [asyncio.create_task(listen(s, o)) for s, o in zip(subs, (got_poses, got_clock))]
        await asyncio.sleep(0.5)
        result = await run_formation(argv, flap if mode == "flap" else None)
        await asyncio.sleep(0.5)
        for t in tasks:
            t.cancel()
        return result

    with pyzeros.auto_context(node="ros2_check", zenoh_session=opened("client", endpoint)):
        code, stdout, stderr = asyncio.run(go())
    print(stderr, file=sys.stderr)
    check(code == 0, f"formation run exited {code}")
    if not os.path.exists(os.path.join(run_dir, "trajectory.csv")):
        return 1
    rows = read_rows(run_dir)
    dt = json.load(open(os.path.join(run_dir, "summary.json")))["dt"]
    robots = sorted({r for _, r in rows})
    pubs = check_tokens(spy, robots)
    poses = check_samples(spy, pubs, rows, dt, from_start=mode == "live")
    check_hashes(pubs)
    # pyzeros, as a ROS node: RL's poses as in trajectory.csv
    for m in got_poses:
        tick = round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / dt)
        row = rows.get((tick, "RL"))
        if not check(row is not None and (m.pose.position.x, m.pose.position.y) == row[1:3],
                     f"pyzeros: RL at tick {tick}: {m.pose.position} against {row}"):
            break
    published = [l for l in stdout.splitlines() if l.startswith("ros2: published ")]
    if mode == "live":
        check(published, f"no 'ros2: published' line in {stdout!r}")
        n = int(published[0].split()[2]) if published else -1
        check(len(got_poses) == n, f"pyzeros got {len(got_poses)} of RL's poses, formation published {n}")
        check(len(got_clock) == n, f"pyzeros got {len(got_clock)} clocks, formation published {n}")
        check(poses == n * len(robots), f"{poses} poses on the wire, {n} ticks of {len(robots)} robots published")
        ticks = max(t for t, _ in rows) + 1
        # in real time (10 ms a tick, more than the bridge's 4 ms) every tick goes out, bar a
        # few a busy machine delivers in a burst (a tick held, then the ones after it at once)
        check(n > 0.8 * ticks, f"published {n} of {ticks} ticks in real time")
    else:
        check("ros2: lost the router" in stderr, "formation did not say it lost the router")
        check("ros2: connected to the router" in stderr, "formation did not say the router came back")
        after = [s for s in spy.samples if s[3] > state["back_at"]]
        check(len(after) > 0, "nothing published after the router came back")
    print(f"ros2 {mode}: {len(spy.samples)} samples, {len(got_poses)} poses through pyzeros, "
          f"{len(pubs)} publishers, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    try:
        code = main()
    except BaseException:
        import traceback

        traceback.print_exc()
        code = 1
    for session in reversed(SESSIONS):
        try:
            session.close()
        except Exception:
            pass
    # what this run of rclpy made, not what was there
    for f in lttng_files() - LTTNG_BEFORE:
        try:
            os.remove(os.path.join("/dev/shm", f))
        except OSError:
            pass
    sys.exit(code)
