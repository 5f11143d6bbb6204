"""A Foxglove WebSocket viewer of a live formation run, as the Foxglove app is one: it speaks
`foxglove.sdk.v1`, subscribes to what the run advertises and decodes each message from the
schema the channel carries. It writes what it saw to DUMP (JSON) when the run closes the
connection; `check` compares a dump with the run's trajectory.csv and summary.json.

usage:
  foxglove_live.py follow URL DUMP [--fault SPEC --at TICK] [--late TICK] [--stalled] [--garbage]
  foxglove_live.py check DUMP RUN_FOLDER [--fault SPEC] [--late TICK --like EARLY_DUMP] [--last]

follow: --fault calls /formation/fault with SPEC once the run's time reaches TICK; --late
subscribes only once the run's time reaches TICK (a viewer that joins late); --stalled
subscribes and then reads nothing until the run is over (a viewer that hangs); --garbage sends
what no viewer should (text that is not JSON, unknown ops, binary frames of every opcode, a
subscription to channels that do not exist) before it follows.
check: every frame seen is where trajectory.csv has the robot; the time is the run's; --last:
the run's last tick was seen; --fault: the service answered with the fault's record, which
summary.json lists, and /log told of it; --late: every robot's errors and the log lines that
the viewer of EARLY_DUMP saw before tick TICK came to this one too (the history).
"""
import asyncio
import base64
import csv
import json
import math
import os
import struct
import sys
import time

import websockets

import foxglove_view as fv

SUBPROTOCOL = "foxglove.sdk.v1"
# a viewer gives up on a run that says nothing for this long
QUIET = 120.0


class Viewer:
    def __init__(self, args):
        self.args = args
        self.channels, self.subs, self.classes = {}, {}, {}
        self.services = {}
        self.info = None
        self.dt = None
        self.times = []
        self.frames = []  # (log_time, [(robot, x, y, yaw)])
        self.errors = {}  # robot -> sorted ticks
        self.log = []  # (log_time, level, text)
        self.answers = []
        self.parameters = {}
        self.subscribed = False
        self.fault_sent = False
        self.warnings = []

    def tick_now(self):
        if not self.times or self.dt is None:
            return -1
        return round(self.times[-1] / (self.dt * 1e9))

    async def subscribe(self, ws, channels):
        subs = []
        for c in channels:
            sid = len(self.subs) + 1
            self.subs[sid] = c["id"]
            subs.append({"id": sid, "channelId": c["id"]})
        if subs:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    async def on_text(self, ws, j):
        op = j.get("op")
        if op == "serverInfo":
            self.info = j
            await ws.send(json.dumps({"op": "getParameters", "parameterNames": ["dt", "name"], "id": "p"}))
        elif op == "advertise":
            fresh = []
            for c in j["channels"]:
                self.channels[c["id"]] = c
                if c.get("schemaEncoding") == "protobuf":
                    self.classes[c["id"]] = fv.message_class(c["schemaName"], base64.b64decode(c["schema"]))
                fresh.append(c)
            if self.subscribed:
                await self.subscribe(ws, fresh)
        elif op == "advertiseServices":
            for s in j["services"]:
                self.services[s["name"]] = s["id"]
        elif op == "parameterValues":
            for p in j["parameters"]:
                self.parameters[p["name"]] = p["value"]
            if "dt" in self.parameters:
                self.dt = float(self.parameters["dt"])
        elif op == "serviceCallFailure":
            self.answers.append({"error": j.get("message")})
        elif op == "status":
            self.warnings.append(j.get("message"))

    def on_binary(self, m):
        opcode = m[0]
        if opcode == 0x01:
            sub, log_time = struct.unpack_from("<IQ", m, 1)
            c = self.channels[self.subs[sub]]
            cls = self.classes.get(c["id"])
            if cls is None:
                return
            msg = cls.FromString(m[13:])
            topic = c["topic"]
            if topic == "/tf":
                self.frames.append((log_time, [(t.child_frame_id, t.translation.x, t.translation.y, fv.yaw_of(t.rotation), fv.ns_of(t.timestamp)) for t in msg.transforms]))
            elif topic.startswith("/errors/"):
                assert log_time == round(msg.tick * self.dt * 1e9), (topic, msg.tick, log_time)
                self.errors.setdefault(msg.robot, []).append(msg.tick)
            elif topic == "/log":
                self.log.append((log_time, msg.level, msg.message))
        elif opcode == 0x02:
            (t,) = struct.unpack_from("<Q", m, 1)
            self.times.append(t)
        elif opcode == 0x03:
            _service, _call, enc_len = struct.unpack_from("<III", m, 1)
            self.answers.append(json.loads(m[13 + enc_len:]))

    async def maybe_act(self, ws):
        a = self.args
        if not self.subscribed and self.tick_now() >= a.get("late", -1) and self.dt is not None:
            self.subscribed = True
            await self.subscribe(ws, list(self.channels.values()))
            if a.get("stalled"):
                return "stall"
        if a.get("fault") and not self.fault_sent and self.tick_now() >= a["at"] and "/formation/fault" in self.services:
            self.fault_sent = True
            payload = json.dumps({"fault": a["fault"]}).encode()
            frame = struct.pack("<BIII", 0x02, self.services["/formation/fault"], 1, 4) + b"json" + payload
            await ws.send(frame)
        return None

    async def garbage(self, ws):
        await ws.send("this is not json")
        await ws.send(json.dumps({"op": "no such op"}))
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 9999, "channelId": 123456789}]}))
        await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [424242]}))
        for opcode in range(0, 8):
            await ws.send(bytes([opcode]) + os.urandom(7))
        await ws.send(struct.pack("<BIII", 0x02, 77, 1, 4) + b"json" + b"{}")
        await ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "dt", "value": 5}]}))

    async def follow(self, url):
        async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=QUIET) as ws:
            assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
            if self.args.get("garbage"):
                await self.garbage(ws)
            while True:
                try:
                    m = await asyncio.wait_for(ws.recv(), QUIET)
                except websockets.ConnectionClosed:
                    return
                if isinstance(m, str):
                    await self.on_text(ws, json.loads(m))
                else:
                    self.on_binary(m)
                if await self.maybe_act(ws) == "stall":
                    # read nothing more; the run must go on and close this connection at its end
                    try:
                        await asyncio.wait_for(ws.wait_closed(), QUIET * 5)
                    except asyncio.TimeoutError:
                        pass
                    return

    def dump(self):
        return {
            "capabilities": (self.info or {}).get("capabilities", []),
            "dt": self.dt,
            "topics": sorted(c["topic"] for c in self.channels.values()),
            "services": sorted(self.services),
            "times": self.times,
            "frames": self.frames,
            "errors": self.errors,
            "log": self.log,
            "answers": self.answers,
            "parameters": self.parameters,
            "subscribed": self.subscribed,
        }


def follow(argv):
    url, out = argv[0], argv[1]
    args = {}
    rest = argv[2:]
    for i, a in enumerate(rest):
        if a == "--fault":
            args["fault"] = rest[i + 1]
        elif a == "--at":
            args["at"] = int(rest[i + 1])
        elif a == "--late":
            args["late"] = int(rest[i + 1])
        elif a == "--stalled":
            args["stalled"] = True
        elif a == "--garbage":
            args["garbage"] = True
    v = Viewer(args)
    deadline = time.monotonic() + QUIET
    while True:
        try:
            asyncio.run(v.follow(url))
            break
        except (ConnectionRefusedError, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    with open(out, "w") as f:
        json.dump(v.dump(), f)
    print(f"followed: {len(v.frames)} frames, {len(v.times)} times, {len(v.log)} log lines")
    return 0


def check(argv):
    dump_path, run = argv[0], argv[1]
    rest = argv[2:]
    with open(dump_path) as f:
        d = json.load(f)
    with open(os.path.join(run, "summary.json")) as f:
        summary = json.load(f)
    dt, ticks, followers = summary["dt"], summary["ticks"], summary["followers"]
    assert "time" in d["capabilities"], d["capabilities"]
    assert "/formation/fault" in d["services"], d["services"]
    for t in ["/tf", "/scene", "/paths", "/log"] + [f"/errors/{r}" for r in fv.robots_of(followers)]:
        assert t in d["topics"], f"{t} not advertised: {d['topics']}"
    assert math.isclose(d["parameters"].get("dt", -1), dt), d["parameters"]
    states = {}
    with open(os.path.join(run, "trajectory.csv"), newline="") as f:
        for row in csv.DictReader(f):
            states[(int(row["tick"]), row["robot"])] = (float(row["x"]), float(row["y"]), float(row["theta"]))
    # the time is the run's: tick * dt from 0, never going back
    times = d["times"]
    assert times and times == sorted(times), "the time went back"
    for t in times:
        k = round(t / (dt * 1e9))
        assert t == round(k * dt * 1e9) and 0 <= k < ticks, t
    robots = fv.robots_of(followers)
    last = -1
    for log_time, frame in d["frames"]:
        k = round(log_time / (dt * 1e9))
        assert k > last, f"frame of tick {k} after tick {last}"
        last = k
        assert [r for r, *_ in frame] == robots, frame
        for r, x, y, yaw, ns in frame:
            want = states[(k, r)]
            assert (x, y) == want[:2], f"tick {k} {r}: viewer saw ({x}, {y}), trajectory.csv {want[:2]}"
            assert fv.same_angle(yaw, want[2]), f"tick {k} {r}: heading {yaw} != {want[2]}"
            assert ns == log_time, (k, r, ns, log_time)
    assert d["frames"], "no frame seen"
    if "--last" in rest:
        assert last == ticks - 1, f"the last frame seen is of tick {last}, the run has {ticks}"
    if "--fault" in rest:
        spec = rest[rest.index("--fault") + 1]
        kind, who = spec.split(":")[0], spec.split(":")[1].split("+")[0]
        assert len(d["answers"]) == 1 and "record" in d["answers"][0], d["answers"]
        record = d["answers"][0]["record"]
        assert record["participant"] == who, record
        listed = [f for f in summary["runtime"]["faults"] if f["participant"] == who and f["tick_injected"] == record["tick_injected"]]
        assert listed, f"{record} not in summary.json {summary['runtime']['faults']}"
        told = [text for _, _, text in d["log"] if who in text and kind in text]
        assert told, f"/log said nothing of the {kind} of {who}: {d['log']}"
    if "--late" in rest:
        # what was published before the late viewer joined, as a viewer there from the start
        # saw it (at real time every tick, unless the publisher fell behind), came to it too
        late = int(rest[rest.index("--late") + 1])
        with open(rest[rest.index("--like") + 1]) as f:
            early = json.load(f)
        for r in robots:
            published = {k for k in early["errors"].get(r, []) if k < late}
            seen = set(d["errors"].get(r, []))
            assert published and 0 in published, f"{r}: the early viewer saw {sorted(published)[:5]}..."
            missing = sorted(published - seen)
            assert not missing, f"{r}: the history before tick {late} lacks ticks {missing[:10]}"
        early_log = [tuple(x) for x in early["log"] if x[0] < late * dt * 1e9]
        missing = [x for x in early_log if tuple(x) not in {tuple(y) for y in d["log"]}]
        assert not missing, f"the late viewer's /log lacks {missing}"
    print(f"ok: {len(d['frames'])} frames equal to trajectory.csv, {len(times)} times, {len(d['log'])} log lines")
    return 0


if __name__ == "__main__":
    mode = sys.argv[1]
    sys.exit({"follow": follow, "check": check}[mode](sys.argv[2:]))
