"""Finding live runs: from `formation ps --json`, or by reading the runtime folder itself.

A run lives in `<runtime dir>/<run>/` (16 hex digits) while its orchestrator holds the folder's
`lock`; the folder has `scenario.json` (the resolved scenario) and `run.json` (who runs). Each
run is its own iceoryx2 world: root path `<runtime dir>/<run>/`, prefix `f<first 12 hex
digits>_`. See docs/ipc.md.
"""

import fcntl
import json
import os
import shutil
import subprocess
from dataclasses import dataclass, field

from .layouts import PROTOCOL_VERSION

ICEORYX2_VERSION = "0.10.0"


class RunError(Exception):
    """No run to attach to, or one that cannot be read; the message says which and why."""


def _in_memory(folder):
    """Whether `folder` is mounted as tmpfs (the last mount of it in /proc/self/mounts)."""
    kind = None
    try:
        with open("/proc/self/mounts") as mounts:
            for line in mounts:
                fields = line.split()
                if len(fields) > 2 and fields[1] == folder:
                    kind = fields[2]
    except OSError:
        return False
    return kind == "tmpfs"


def default_runtime_dir():
    """`$FORMATION_RUNTIME_DIR`, else `$XDG_RUNTIME_DIR/formation`, else `formation-<uid>` in
    `$TMPDIR` if set, else in /dev/shm where that is tmpfs, else in /tmp: where `formation`
    keeps its runs (services/runtime/src/run_dir.rs says the same)."""
    if os.environ.get("FORMATION_RUNTIME_DIR"):
        return os.environ["FORMATION_RUNTIME_DIR"]
    if os.path.isabs(os.environ.get("XDG_RUNTIME_DIR", "")):
        return os.path.join(os.environ["XDG_RUNTIME_DIR"], "formation")
    own = f"formation-{os.getuid()}"
    if os.path.isabs(os.environ.get("TMPDIR", "")):
        return os.path.join(os.environ["TMPDIR"], own)
    if _in_memory("/dev/shm"):
        return os.path.join("/dev/shm", own)
    return os.path.join("/tmp", own)


@dataclass
class Service:
    """One iceoryx2 service of a run (a row of `formation ps --json`'s `services`)."""

    name: str
    payload: str
    type_name: str
    robot: object
    publishers: list
    consumers: list
    passive: bool
    buffer: int
    notifies: list

    @property
    def short_name(self):
        """`tick`, `state/RL`, … (the name without `formation/<run>/`)."""
        return self.name.split("/", 2)[2]


@dataclass
class RunInfo:
    """Everything a client needs to attach to one run."""

    run: str
    run_id: int
    runtime_dir: str
    run_dir: str
    root_path: str
    prefix: str
    iceoryx2_version: str
    service_type: str
    protocol_version: int
    dt: float
    followers: int
    robots: list
    ack_index: dict
    external: list
    passive_buffer: int
    services: list
    scenario: str = ""
    ticks: int = 0
    last_tick: int = 0
    alive: bool = True
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_ps(cls, row):
        """From one run of `formation ps --json`."""
        missing = [k for k in ("run_id", "root_path", "prefix", "services") if k not in row]
        if missing:
            raise RunError(f"run {row.get('run')}: `formation ps --json` gives no {', '.join(missing)} (is it older than this client?)")
        info = cls(
            run=row["run"],
            run_id=int(row["run_id"]),
            runtime_dir=row["runtime_dir"],
            run_dir=row["run_dir"],
            root_path=row["root_path"],
            prefix=row["prefix"],
            iceoryx2_version=row["iceoryx2_version"],
            service_type=row["service_type"],
            protocol_version=row["protocol_version"],
            dt=row["dt"],
            followers=row["followers"],
            robots=list(row["robots"]),
            ack_index=dict(row["ack_index"]),
            external=list(row["external"]),
            passive_buffer=row["passive_buffer"],
            services=[Service(**s) for s in row["services"]],
            scenario=row.get("scenario") or "",
            alive=row.get("alive", True),
        )
        info.ticks = info._scenario_ticks()
        info.last_tick = row.get("last_tick", info.ticks - 1)
        return info

    @classmethod
    def from_folder(cls, runtime_dir, run):
        """From the run's folder alone, by the rules of docs/ipc.md (no `formation` needed)."""
        run_dir = os.path.join(runtime_dir, run)
        path = os.path.join(run_dir, "scenario.json")
        try:
            with open(path) as f:
                scenario = json.load(f)
        except (OSError, ValueError) as e:
            raise RunError(f"{path}: cannot read the run's scenario: {e}") from e
        n = len(scenario["followers"])
        external = []
        try:
            with open(os.path.join(run_dir, "run.json")) as f:
                external = json.load(f).get("external", [])
        except (OSError, ValueError):
            pass
        ackers = ["world", "RL"] + [f"RV{i}" for i in range(1, n + 1)] + [f"RF{i}" for i in range(1, n + 1)] + ["recorder"]
        dt = scenario["dt"]
        info = cls(
            run=run,
            run_id=int(run, 16),
            runtime_dir=runtime_dir,
            run_dir=run_dir,
            root_path=run_dir + "/",
            prefix=f"f{run[:12]}_",
            iceoryx2_version=ICEORYX2_VERSION,
            service_type="ipc",
            protocol_version=PROTOCOL_VERSION,
            dt=dt,
            followers=n,
            robots=["RL"] + [f"RV{i}" for i in range(1, n + 1)] + [f"RF{i}" for i in range(1, n + 1)],
            ack_index={name: i for i, name in enumerate(ackers)},
            external=external,
            passive_buffer=passive_buffer(dt),
            services=graph_services(run, n),
            scenario=scenario.get("name", ""),
            alive=run_is_live(run_dir),
        )
        info.ticks = round(scenario["duration"] / dt)
        info.last_tick = info.ticks - 1
        return info

    def _scenario_ticks(self):
        try:
            s = self.scenario_config()
        except RunError:
            return 0
        return round(s["duration"] / s["dt"])

    def scenario_config(self):
        """The resolved scenario of the run (`scenario.json` in its folder), as a dict."""
        path = os.path.join(self.run_dir, "scenario.json")
        try:
            with open(path) as f:
                return json.load(f)
        except (OSError, ValueError) as e:
            raise RunError(f"{path}: cannot read the run's scenario: {e}") from e

    def service(self, short_name):
        """The service `tick`, `state/RL`, … of this run."""
        for s in self.services:
            if s.short_name == short_name:
                return s
        raise RunError(f"run {self.run} has no service {short_name!r}")

    def is_live(self):
        return run_is_live(self.run_dir)


# Seconds of ticks the watched services let a passive subscriber buffer
# (`services::runtime::iceoryx::PASSIVE_WINDOW_S`, `passive_buffer`).
PASSIVE_WINDOW_S = 2.5
SUBSCRIBER_BUFFER = 8 + 128
MAX_PASSIVE_BUFFER = 4096


def passive_buffer(dt):
    import math

    ticks = math.ceil(PASSIVE_WINDOW_S / dt)
    return max(SUBSCRIBER_BUFFER, min(MAX_PASSIVE_BUFFER, ticks))


def graph_services(run, n):
    """The services of a run with `n` followers, as the tick graph makes them
    (`services/tasks/src/graph.rs`; the test `test_runs.py` checks it against `ps --json`)."""
    out = []
    base = f"formation/{run}"
    buffer = {"Ack": 3 + 2 * n + 1 + SUBSCRIBER_BUFFER, "Snapshot": 4}

    def add(short, payload, type_name, robot, publishers, consumers, drained=False):
        consumers = consumers + [("recorder", "k", not drained, False)]
        out.append(
            Service(
                name=f"{base}/{short}",
                payload=payload,
                type_name=type_name,
                robot=robot,
                publishers=publishers,
                consumers=[{"participant": c, "lag": lag, "waits": w} for c, lag, w, _ in consumers],
                passive=payload in ("Tick", "RobotState", "VirtualState", "Command"),
                buffer=buffer.get(payload, SUBSCRIBER_BUFFER),
                notifies=[f"{base}/wake/{c}" for c, _, _, wake in consumers if wake],
            )
        )

    # consumers are (participant, lag, waits, woken): a consumer of the tick before (k-1) is
    # not woken, since its message is in before the one of this tick that wakes it (docs/ipc.md)
    v = "formation.v2."
    add("tick", "Tick", v + "Tick", None, ["clock"], [("world", "k", True, True)])
    add("state/RL", "RobotState", v + "RobotState", "RL", ["world"],
        [("RL", "k", True, True)] + [(f"RV{i}", "k", True, True) for i in range(1, n + 1)])
    for i in range(1, n + 1):
        add(f"state/RF{i}", "RobotState", v + "RobotState", f"RF{i}", ["world"], [(f"RF{i}", "k", True, True)])
        add(f"scan/RF{i}", "Scan", v + "Scan", f"RF{i}", ["world"], [(f"RF{i}", "k", True, True)])
    for i in range(1, n + 1):
        add(f"next/RV{i}", "RobotState", v + "RobotState", f"RV{i}", [f"RV{i}"], [(f"RF{i}", "k-1", True, False)])
        add(f"virtual/RV{i}", "VirtualState", v + "VirtualState", f"RV{i}", [f"RV{i}"], [])
    add("command/RL", "Command", v + "Command", "RL", ["RL"], [("world", "k-1", True, False)])
    for i in range(1, n + 1):
        add(f"command/RF{i}", "Command", v + "Command", f"RF{i}", [f"RF{i}"], [("world", "k-1", True, False)])
    ackers = ["world", "RL"] + [f"RV{i}" for i in range(1, n + 1)] + [f"RF{i}" for i in range(1, n + 1)] + ["recorder"]
    add("ack", "Ack", v + "Ack", None, ackers, [("clock", "k", True, True)], drained=True)
    for p in ["clock"] + ackers[:-1]:
        add(f"snapshot/{p}", "Snapshot", "u8", None, [p], [], drained=True)
    return out


def run_is_live(run_dir):
    """Whether the run's orchestrator is alive: it holds the run folder's `lock`."""
    try:
        fd = os.open(os.path.join(run_dir, "lock"), os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        return False
    except OSError:
        # a lock we cannot open proves nothing
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def _is_run_name(name):
    return len(name) == 16 and all(c in "0123456789abcdef" for c in name)


def _formation(formation):
    if formation:
        return formation
    if os.environ.get("FORMATION"):
        return os.environ["FORMATION"]
    return shutil.which("formation")


def find_runs(runtime_dir=None, formation=None):
    """The live runs: from `formation ps --json` when a `formation` program is found (argument,
    `$FORMATION`, or on PATH), else from the runtime folder."""
    runtime_dir = runtime_dir or default_runtime_dir()
    exe = _formation(formation)
    if exe:
        try:
            done = subprocess.run(
                [exe, "--runtime-dir", runtime_dir, "ps", "--json"],
                capture_output=True, text=True, timeout=30,
            )
        except (OSError, subprocess.SubprocessError) as e:
            raise RunError(f"`{exe} ps --json` failed: {e}") from e
        if done.returncode != 0:
            # formation's own reason (a refused runtime folder, say) is its last line
            reason = done.stderr.strip().splitlines()[-1:] or [f"exit status {done.returncode}"]
            raise RunError(f"`{exe} ps --json` failed: {reason[0]}")
        try:
            rows = json.loads(done.stdout)
        except json.JSONDecodeError:
            raise RunError(f"`{exe} ps --json` printed no JSON: is {exe} the formation program?") from None
        return [RunInfo.from_ps(r) for r in rows if r.get("alive") and "run_id" in r]
    runs = []
    try:
        names = sorted(os.listdir(runtime_dir))
    except FileNotFoundError:
        return []
    for name in names:
        path = os.path.join(runtime_dir, name)
        if not _is_run_name(name) or os.path.islink(path) or not os.path.isdir(path):
            continue
        if os.stat(path).st_uid != os.getuid() or not run_is_live(path):
            continue
        # run.json is written once the run's services exist
        if not os.path.exists(os.path.join(path, "run.json")):
            continue
        runs.append(RunInfo.from_folder(runtime_dir, name))
    return runs


def find_run(run=None, runtime_dir=None, formation=None, wait=0.0):
    """The live run `run` (its id, or a unique prefix of it), or the only live run; waits up
    to `wait` seconds for one to start."""
    import time

    end = time.monotonic() + wait
    while True:
        runs = find_runs(runtime_dir, formation)
        if run:
            runs = [r for r in runs if r.run.startswith(run)]
        if runs or time.monotonic() >= end:
            break
        time.sleep(0.01)
    if not runs:
        where = runtime_dir or default_runtime_dir()
        raise RunError(f"no live run{' ' + run if run else ''} in {where}")
    if len(runs) > 1:
        raise RunError(f"{len(runs)} live runs ({', '.join(r.run for r in runs)}): choose one with --run")
    return runs[0]
