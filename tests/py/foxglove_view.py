"""What the tests read of formation's Foxglove channels, live or recorded: message classes
built from the schema a channel carries (a protobuf FileDescriptorSet, as the Foxglove app
decodes it), and the checks both kinds of test make of what they decoded."""
import math

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

# every Foxglove channel of a run, beside /errors/<robot>
CHANNELS = {
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/paths": "foxglove.SceneUpdate",
    "/log": "foxglove.Log",
}
ERRORS_SCHEMA = "roboterrors.RobotErrors"


def message_class(schema_name, descriptor_set):
    """The class of `schema_name` from a serialized FileDescriptorSet (dependencies first)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def official_class(schema_name):
    """Foxglove's own class of `schema_name` (the foxglove-schemas-protobuf package), or None
    for a schema of formation's own."""
    try:
        import foxglove_schemas_protobuf  # noqa: F401
    except ImportError:
        raise SystemExit("foxglove-schemas-protobuf is needed: python3 -m pip install foxglove-schemas-protobuf")
    if not schema_name.startswith("foxglove."):
        return None
    short = schema_name.removeprefix("foxglove.")
    module = __import__(f"foxglove_schemas_protobuf.{short}_pb2", fromlist=[short])
    return getattr(module, short)


def robots_of(followers):
    return ["RL"] + [f"RV{i}" for i in range(1, followers + 1)] + [f"RF{i}" for i in range(1, followers + 1)]


def expected_schema(topic):
    if topic.startswith("/errors/"):
        return ERRORS_SCHEMA
    return CHANNELS.get(topic)


def ns_of(stamp):
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def yaw_of(q):
    """The heading of a rotation about z, in (-pi, pi]."""
    assert abs(q.x) < 1e-15 and abs(q.y) < 1e-15, f"not a rotation about z: {q}"
    return 2.0 * math.atan2(q.z, q.w)


def same_angle(a, b, tol=1e-12):
    d = math.remainder(a - b, 2.0 * math.pi)
    return abs(d) <= tol


def check_transforms(msg, log_time, tick_of_ns, states, robots):
    """One FrameTransforms at `log_time` against the trajectory's states {(tick, robot): (x, y,
    theta, ...)}: a frame per robot, parent world, at exactly the axle midpoint, heading theta.
    Returns the tick."""
    tick = tick_of_ns(log_time)
    names = [t.child_frame_id for t in msg.transforms]
    assert names == robots, f"tick {tick}: frames {names}, expected {robots}"
    for t in msg.transforms:
        assert t.parent_frame_id == "world", t
        assert ns_of(t.timestamp) == log_time, (tick, t.child_frame_id, ns_of(t.timestamp), log_time)
        want = states.get((tick, t.child_frame_id))
        assert want is not None, f"tick {tick}: no state of {t.child_frame_id} in trajectory.csv"
        got = (t.translation.x, t.translation.y, t.translation.z)
        assert got == (want[0], want[1], 0.0), f"tick {tick} {t.child_frame_id}: frame at {got}, trajectory.csv {want[:2]}"
        assert same_angle(yaw_of(t.rotation), want[2]), f"tick {tick} {t.child_frame_id}: heading {yaw_of(t.rotation)} != {want[2]}"
    return tick


def check_scene(msg, robots, obstacles):
    """One SceneUpdate of /scene: an entity per robot (its kind in metadata) and the obstacles."""
    ids = [e.id for e in msg.entities]
    for r in robots:
        assert f"robot/{r}" in ids, f"no robot/{r} in the scene: {ids}"
    for e in msg.entities:
        if e.id.startswith("robot/"):
            kind = {m.key: m.value for m in e.metadata}.get("kind")
            want = {"L": "leader", "V": "virtual", "F": "follower"}[e.id[len("robot/R")]]
            assert kind == want, (e.id, kind)
            assert e.cylinders or e.cubes or e.spheres, f"{e.id} has no body"
            assert e.arrows, f"{e.id} has no heading"
    if obstacles:
        drawn = [e for e in msg.entities if e.id == "obstacles"]
        assert drawn and len(drawn[0].cylinders) == obstacles, f"{obstacles} obstacles, drawn {drawn}"


class ErrorSums:
    """The errors of /errors/<robot>, summed as summary.json sums them."""

    def __init__(self):
        self.n, self.sq, self.slot_max = {}, {}, {}

    def add(self, m):
        r = m.robot
        self.n[r] = self.n.get(r, 0) + 1
        sq = self.sq.setdefault(r, [0.0, 0.0, 0.0, 0.0])
        for i, v in enumerate((m.ex, m.ey, m.ewr, m.ewl)):
            sq[i] += v * v
        best = self.slot_max.get(r)
        if best is None or m.slot_distance > best[0]:
            self.slot_max[r] = (m.slot_distance, m.tick)

    def check(self, summary):
        for r, n in self.n.items():
            want = summary["robots"][r]
            for i, k in enumerate(("mse_ex", "mse_ey", "mse_ewr", "mse_ewl")):
                got = self.sq[r][i] / n
                assert math.isclose(got, want[k], rel_tol=1e-9, abs_tol=1e-300), f"{r} {k}: /errors gives {got}, summary.json {want[k]}"
            slot = (want.get("formation") or {}).get("all")
            if slot and slot["distance"]["max_tick"] is not None:
                got, tick = self.slot_max[r]
                assert math.isclose(got, slot["distance"]["max"], rel_tol=1e-12), f"{r}: slot distance max {got} != {slot['distance']['max']}"
                assert tick == slot["distance"]["max_tick"], f"{r}: slot distance max at {tick}, summary {slot['distance']['max_tick']}"
