"""Reads a formation MCAP recording with the Python `mcap` package and checks it against the
run's trajectory.csv: channels, one message per robot per tick, and states equal to the CSV.

usage: check_mcap.py RECORDING.mcap trajectory.csv FOLLOWERS TICKS [--acks] [--faults summary.json]

With --faults, /faults holds each fault of the run's summary, at the tick it was injected.
"""
import csv
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    path, trajectory, followers, ticks = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    want_acks = "--acks" in sys.argv
    faults = []
    if "--faults" in sys.argv:
        with open(sys.argv[sys.argv.index("--faults") + 1]) as f:
            faults = json.load(f)["runtime"]["faults"]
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
        for c in topics.values():
            schema = summary.schemas[c.schema_id]
            assert schema.encoding == "jsonschema", (c.topic, schema.encoding)
            assert c.message_encoding == "json", c.topic
            json.loads(schema.data)
        names = {c.topic for c in topics.values()}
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
    print(f"ok: {len(names)} channels, {rows} states equal to trajectory.csv, {acks} acks, {len(recorded)} faults")
    return 0


if __name__ == "__main__":
    sys.exit(main())
