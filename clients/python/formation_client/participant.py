"""Taking a participant's place in a run's lockstep: `formation run <scenario> --external RF2`
starts every participant but RF2 and waits; a `Participant("RF2")` attaches, and each tick k
it waits for RF2's inputs of tick k, hands them to your controller, publishes what that returns
(the `Command`), its snapshot, and its `Ack`, as the Rust follower does (docs/ipc.md, "One
tick"). If the program dies, the run applies RF2's policy; under `wait` (the default) it waits
for a new program to attach, which resumes from the last snapshot.

A controller is any object with

    step(k, inputs) -> list of messages   # inputs: {"state/RF2": RobotState, ...}; None where
                                          # the input's lag gives none (k = 0 for a k-1 input)
    snapshot() -> bytes                   # its whole resumable state after tick k (optional)
    resume(data: bytes)                   # continue from a snapshot (optional)
"""

import ctypes
import json
import os
import time

import iceoryx2 as iox

from . import layouts
from .attach import Attachment, RunGone
from .runs import RunError, RunInfo

# Seconds an input may take before the run is taken for stuck (`formation run --give-up`).
GIVE_UP_S = 30.0


def snapshot_capacity(followers, obstacles):
    """Bytes a snapshot may take (`ipc_types::Snapshot::capacity`)."""
    return 1024 + 48 * (followers + 1) + 8 * obstacles


def wanted_file(info, name):
    return os.path.join(info.run_dir, f"external-{name}.wanted")


def pid_file(info, name):
    return os.path.join(info.run_dir, f"external-{name}.pid")


def _write_atomic(path, text):
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


class _Input:
    def __init__(self, service, lag, sub, struct_type):
        self.service = service
        self.key = service.short_name
        self.lag = lag
        self.sub = sub
        self.struct_type = struct_type
        self.stash = {}
        self.when = None

    def source_tick(self, k):
        if self.when is not None and not self.when(k):
            return None
        if self.lag == "k":
            return k
        return k - 1 if k > 0 else None


class Participant:
    """Participant `name` of run `info`, played by this program (see the module's doc)."""

    def __init__(self, info: RunInfo, name: str, give_up=GIVE_UP_S, attach_wait=30.0, extra=None):
        """`extra`: services beyond the participant's own inputs, each with the ticks it is
        waited for (`{"virtual/RV2": lambda k: k == 0}`: the virtual robot's start at tick 0);
        at other ticks what comes on them is dropped."""
        self.extra = dict(extra or {})
        if name not in info.external:
            raise RunError(
                f"run {info.run} does not leave {name} to an external program "
                f"(start it with `formation run … --external {name}`)"
            )
        self.info = info
        self.name = name
        self.give_up = give_up
        self.rejected = 0
        self.start_tick, self.resume_state = self._claim(attach_wait)
        self.att = Attachment(info, f"ext-{name}-{os.getpid()}")
        try:
            self._open()
            _write_atomic(pid_file(info, name), f"{os.getpid()}\n")
            self._ack(layouts.READY, 0, 0)
        except BaseException:
            self.att.close(quiet=not info.is_live())
            raise

    def _claim(self, wait):
        """Takes the run's call for `name` (the orchestrator writes it at the start, and again
        when a predecessor died, with the resume file to continue from); one program wins."""
        path = wanted_file(self.info, self.name)
        claimed = f"{path}.{os.getpid()}"
        end = time.monotonic() + wait
        while True:
            try:
                os.rename(path, claimed)
                break
            except FileNotFoundError:
                if time.monotonic() > end or not self.info.is_live():
                    raise RunError(
                        f"run {self.info.run} is not waiting for {self.name}: another program "
                        f"plays it (see {pid_file(self.info, self.name)})"
                    ) from None
                time.sleep(0.02)
        with open(claimed) as f:
            resume = f.read().strip()
        os.remove(claimed)
        if not resume:
            return 0, None
        with open(resume, "rb") as f:
            data = f.read()
        if len(data) < 8:
            raise RunError(f"{resume}: a resume file starts with an 8-byte tick")
        return int.from_bytes(data[:8], "little") + 1, data[8:]

    def _open(self):
        info, name, att = self.info, self.name, self.att
        self.inputs = []
        for s in info.services:
            for c in s.consumers:
                if c["participant"] == name and c["waits"]:
                    self.inputs.append(_Input(s, c["lag"], att.subscriber(s, s.buffer), layouts.PAYLOADS[s.payload]))
        for short, when in self.extra.items():
            s = info.service(short)
            i = _Input(s, "k", att.subscriber(s, info.passive_buffer), layouts.PAYLOADS[s.payload])
            i.when = when
            self.inputs.append(i)
        self.outputs = {}
        self.snapshots = None
        self.acks = None
        scenario = info.scenario_config()
        for s in info.services:
            if name not in s.publishers:
                continue
            notifiers = [att.notifier(e) for e in s.notifies]
            if s.payload == "Snapshot":
                cap = snapshot_capacity(info.followers, len(scenario.get("obstacles", [])))
                self.snapshots = (s, att.publisher(s, max_slice_len=cap), cap)
            elif s.payload == "Ack":
                self.acks = (s, att.publisher(s), notifiers)
            else:
                self.outputs[(s.payload, s.robot)] = (s, att.publisher(s), notifiers)
        if self.acks is None:
            raise RunError(f"run {info.run}: {name} publishes no acks")
        self.wake = att.listener(f"formation/{info.run}/wake/{name}")

    def _send(self, entry, message):
        service, pub, notifiers = entry
        pub.send_copy(message)
        for n in notifiers:
            n.notify()

    def send(self, k, message):
        """Publishes `message` (a layouts structure with a `robot`) of tick k on its service."""
        message.header = layouts.Header(self.info.run_id, k)
        key = (type(message).__name__, message.robot.name() if hasattr(message, "robot") else None)
        entry = self.outputs.get(key)
        if entry is None:
            raise RunError(f"{self.name} publishes no {key[0]} about {key[1]} in run {self.info.run}")
        self._send(entry, message)

    def _ack(self, k, compute_ns, wait_ns):
        ack = layouts.Ack(
            layouts.Header(self.info.run_id, k),
            self.info.ack_index[self.name],
            min(self.rejected, 2**32 - 1),
            compute_ns,
            wait_ns,
        )
        self._send(self.acks, ack)

    def _send_snapshot(self, k, data):
        service, pub, cap = self.snapshots
        if len(data) > cap:
            raise RunError(f"{self.name}: a snapshot of {len(data)} bytes; the run allows {cap}")
        sample = pub.loan_slice_uninit(len(data))
        header = layouts.Header(self.info.run_id, k)
        ctypes.memmove(sample.user_header_ptr, ctypes.byref(header), ctypes.sizeof(header))
        if data:
            ctypes.memmove(sample.payload_ptr, data, len(data))
        sample.assume_init().send()

    def wait_inputs(self, k):
        """RF2's inputs of tick k, by service (`state/RF2`, `scan/RF2`, `next/RV2`)."""
        run_id = self.info.run_id
        deadline = time.monotonic() + self.give_up
        next_check = time.monotonic() + 0.5
        while True:
            missing = []
            for i in self.inputs:
                need = i.source_tick(k)
                if need is None:
                    if i.when is not None:
                        # an extra input not wanted at this tick: drop what came
                        while (sample := i.sub.receive()) is not None:
                            sample.delete()
                    continue
                while need not in i.stash:
                    sample = i.sub.receive()
                    if sample is None:
                        break
                    m = layouts.copy(i.struct_type, sample.payload_ptr)
                    sample.delete()
                    if m.header.run_id != run_id or m.header.tick < need:
                        # another run's, or a tick already past (a restart's replay)
                        self.rejected += 1
                        continue
                    i.stash[m.header.tick] = m
                if need not in i.stash:
                    missing.append(i.key)
            if not missing:
                out = {}
                for i in self.inputs:
                    need = i.source_tick(k)
                    out[i.key] = i.stash.pop(need) if need is not None else None
                    for t in [t for t in i.stash if need is not None and t < need]:
                        del i.stash[t]
                return out
            now = time.monotonic()
            if now > deadline:
                raise RunError(f"{self.name}: no {', '.join(missing)} of tick {k} within {self.give_up} s")
            if now > next_check:
                next_check = now + 0.5
                if not self.info.is_live():
                    raise RunGone(f"run {self.info.run} ended while {self.name} waited for tick {k}")
            self._wake_wait()

    def _wake_wait(self):
        # wakes at once when a publisher notifies this participant's wake-up event
        self.wake.timed_wait(iox.Duration.from_millis(5))

    def run(self, controller):
        """Steps `controller` through every tick from the first this program owes; returns
        once it has acked the run's last tick (and says so in its pid file)."""
        if self.resume_state is not None and hasattr(controller, "resume"):
            controller.resume(self.resume_state)
        for k in range(self.start_tick, self.info.ticks):
            t_wait = time.perf_counter_ns()
            inputs = self.wait_inputs(k)
            t0 = time.perf_counter_ns()
            out = controller.step(k, inputs)
            compute = time.perf_counter_ns() - t0
            for m in out or []:
                self.send(k, m)
            if self.snapshots is not None:
                data = controller.snapshot() if hasattr(controller, "snapshot") else b""
                self._send_snapshot(k, data)
            self._ack(k, compute, t0 - t_wait)
        self.done()

    def done(self):
        """Leaves after the last tick: the pid file says so (no death), then the ports close."""
        _write_atomic(pid_file(self.info, self.name), f"{os.getpid()} done\n")
        self.att.close()

    def close(self):
        if self.att.node is not None:
            self.att.close(quiet=not self.info.is_live())
