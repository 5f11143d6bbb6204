"""Reads a formation MCAP recording with the Python `mcap` package and checks it against the
run's trajectory.csv and summary.json (beside it): the exact channels (JSON, one message per
robot per tick, states equal to the CSV) and the Foxglove ones, decoded from the schemas the
recording carries and with Foxglove's own (foxglove-schemas-protobuf), as the app decodes them (a frame per robot per tick on /tf at the
CSV's position and heading, the scene, the errors summing to summary.json's, the log).

usage: check_mcap.py RECORDING.mcap trajectory.csv FOLLOWERS TICKS [--acks] [--faults]

With --faults, /faults holds each fault of the run's summary, at the tick it was injected,
and /log a line for each.
"""
import csv
import json
import os
import sys
import tomllib

from mcap.reader import make_reader

import foxglove_view as fv


def main() -> int:
    path, trajectory, followers, ticks = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    want_acks = "--acks" in sys.argv
    run_dir = os.path.dirname(os.path.abspath(trajectory))
    with open(os.path.join(run_dir, "summary.json")) as f:
        run_summary = json.load(f)
    with open(os.path.join(run_dir, "scenario.toml"), "rb") as f:
        obstacles = len(tomllib.load(f).get("obstacles", []))
    dt = run_summary["dt"]
    faults = run_summary["runtime"]["faults"] if "--faults" in sys.argv else []
    robots = ["RL"] + [f"RF{i}" for i in range(1, followers + 1)]
    virtuals = [f"RV{i}" for i in range(1, followers + 1)]
    expected = {"/tick": ticks, "/faults": len(faults)}
    for r in robots:
        expected[f"/state/{r}"] = ticks
        expected[f"/command/{r}"] = ticks
    for v in virtuals:
        expected[f"/virtual/{v}"] = ticks
        expected[f"/next/{v}"] = ticks
    for r in robots[1:]:
        expected[f"/scan/{r}"] = ticks

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.id: c for c in summary.channels.values()}
        counts = {topics[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
        classes = {}
        for c in topics.values():
            schema = summary.schemas[c.schema_id]
            if fv.expected_schema(c.topic):
                assert (schema.encoding, c.message_encoding) == ("protobuf", "protobuf"), c.topic
                assert schema.name == fv.expected_schema(c.topic), (c.topic, schema.name)
                # Foxglove's own schemas decode what the recording holds, as the app does; the
                # schema it carries is the same message
                official = fv.official_class(schema.name)
                carried = fv.message_class(schema.name, schema.data)
                if official is not None:
                    assert carried.DESCRIPTOR.fields_by_name.keys() == official.DESCRIPTOR.fields_by_name.keys(), c.topic
                classes[c.topic] = official or carried
                continue
            assert schema.encoding == "jsonschema", (c.topic, schema.encoding)
            assert c.message_encoding == "json", c.topic
            json.loads(schema.data)
        names = {c.topic for c in topics.values()}
        for r in fv.robots_of(followers):
            expected[f"/errors/{r}"] = ticks
        expected["/tf"] = ticks
        expected["/scene"] = ticks
        for topic, n in expected.items():
            assert topic in names, f"no channel {topic} in {sorted(names)}"
            assert counts.get(topic, 0) == n, f"{topic}: {counts.get(topic, 0)} messages, expected {n}"
        acks = counts.get("/ack", 0)
        if want_acks:
            # every participant but the clock and the recorder acks each tick, the recorder
            # every 8 ticks and the last; the recorder writes the acks that reached it before it
            # wrote the tick, so the last tick's come too late (after a fault there are more: a
            # restarted participant says READY again and acks again the ticks it lost, after a
            # clock restart everyone does, and a stand-in acks for the one it stands in for; and
            # the recorder acks the tick before each kill or stop)
            ackers = 2 + 2 * followers
            own = ticks // 8
            assert ackers * (ticks - 1) + own - 1 <= acks, f"/ack: {acks} messages"
            assert faults or acks <= ackers * (ticks + 1) + own + 2, f"/ack: {acks} messages"
        else:
            assert acks == 0, f"/ack: {acks} messages in an in-process recording"

        states = {}
        for _schema, channel, message in reader.iter_messages(topics=[t for t in names if t.startswith(("/state/", "/virtual/"))]):
            m = json.loads(message.data)
            assert message.log_time == round(m["tick"] * 0.01 * 1e9), (channel.topic, message.log_time)
            states[(m["tick"], m["robot"])] = (m["x"], m["y"], m["theta"], m["omega_r"], m["omega_l"])

        recorded = []
        for _schema, _channel, message in reader.iter_messages(topics=["/faults"]):
            m = json.loads(message.data)
            tick = m.pop("tick")
            assert message.log_time == round(tick * 0.01 * 1e9), (m, message.log_time)
            assert tick == (m["tick_injected"] if m["tick_injected"] is not None else m["tick_detected"]), m
            recorded.append(m)
        key = lambda m: (m["tick_injected"] or -1, m["participant"], m["kind"])
        assert sorted(recorded, key=key) == sorted(faults, key=key), f"/faults {recorded} != summary {faults}"

    rows = 0
    with open(trajectory, newline="") as f:
        for row in csv.DictReader(f):
            key = (int(row["tick"]), row["robot"])
            want = tuple(float(row[k]) for k in ("x", "y", "theta", "omega_r", "omega_l"))
            got = states.get(key)
            assert got == want, f"{key}: recording {got} != trajectory.csv {want}"
            rows += 1
    assert rows == len(states), f"{rows} CSV rows, {len(states)} recorded states"
    logged = check_foxglove(path, classes, states, fv.robots_of(followers), obstacles, dt, run_summary, faults, ticks)
    print(f"ok: {len(names)} channels, {rows} states equal to trajectory.csv and /tf, {acks} acks, {len(recorded)} faults, {logged} log lines")
    return 0


def check_foxglove(path, classes, states, robots, obstacles, dt, run_summary, faults, ticks):
    """The Foxglove channels against the run; returns how many log lines it holds."""
    tick_of_ns = lambda ns: round(ns / (dt * 1e9))
    sums = fv.ErrorSums()
    ticks_seen = set()
    log = []
    paths = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(topics=list(classes)):
            m = classes[channel.topic].FromString(message.data)
            if channel.topic == "/tf":
                ticks_seen.add(fv.check_transforms(m, message.log_time, tick_of_ns, states, robots))
            elif channel.topic == "/scene":
                fv.check_scene(m, robots, obstacles)
            elif channel.topic == "/paths":
                paths += 1
            elif channel.topic == "/log":
                assert fv.ns_of(m.timestamp) == message.log_time, m
                log.append((tick_of_ns(message.log_time), m.message))
            else:
                assert channel.topic == f"/errors/{m.robot}", (channel.topic, m.robot)
                assert message.log_time == round(m.tick * dt * 1e9), (channel.topic, m.tick, message.log_time)
                sums.add(m)
    assert ticks_seen == set(range(ticks)), f"/tf misses ticks {sorted(set(range(ticks)) - ticks_seen)[:5]}"
    assert paths >= ticks // 100, f"/paths: {paths} messages over {ticks} ticks"
    sums.check(run_summary)
    for fault in faults:
        k = fault["tick_injected"] if fault["tick_injected"] is not None else fault["tick_detected"]
        lines = [text for tick, text in log if tick == k and fault["participant"] in text]
        assert lines, f"no /log line at tick {k} for {fault}: {log}"
    return len(log)


if __name__ == "__main__":
    sys.exit(main())
