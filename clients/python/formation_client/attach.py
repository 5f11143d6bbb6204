"""Attaching to a live run: an iceoryx2 node in the run's own configuration, its services
opened (never created: the orchestrator makes every service of a run before it starts), and a
passive watcher that yields typed samples and counts what it missed.
"""

import ctypes
import os
import time
from dataclasses import dataclass

import iceoryx2 as iox

from . import layouts
from .runs import ICEORYX2_VERSION, RunError, RunInfo


class RunGone(RunError):
    """The run ended (or its orchestrator died) while a client was attached."""


def check_versions(info: RunInfo):
    if info.iceoryx2_version != ICEORYX2_VERSION:
        raise RunError(
            f"run {info.run} speaks iceoryx2 {info.iceoryx2_version}; this client is built on "
            f"{ICEORYX2_VERSION} (pip install iceoryx2=={info.iceoryx2_version})"
        )
    if info.protocol_version != layouts.PROTOCOL_VERSION:
        raise RunError(
            f"run {info.run} speaks protocol v{info.protocol_version}; this client knows "
            f"v{layouts.PROTOCOL_VERSION}: install the client of the same formation release"
        )
    if info.service_type != "ipc":
        raise RunError(f"run {info.run}: service type {info.service_type!r}, not 'ipc'")


def run_config(info: RunInfo):
    """iceoryx2's configuration of run `info` (docs/ipc.md): its root path and prefix, a long
    expired-connection buffer, and no cleanup of dead nodes (the orchestrator does that, once,
    before it restarts a participant)."""
    cfg = iox.config.default()
    # the binding hands out views into cfg: setting their fields sets cfg's
    cfg.global_cfg.prefix = iox.FileName.new(info.prefix)
    cfg.global_cfg.root_path = iox.Path.new(info.root_path)
    cfg.global_cfg.node.cleanup_dead_nodes_on_creation = False
    cfg.global_cfg.node.cleanup_dead_nodes_on_destruction = False
    cfg.global_cfg.service.cleanup_dead_nodes_on_open = False
    participants = 4 + 2 * info.followers
    cfg.defaults.publish_subscribe.subscriber_expired_connection_buffer = max(128, 2 * participants)
    return cfg


class Attachment:
    """One node in run `info`'s iceoryx2 world and the ports opened through it."""

    def __init__(self, info: RunInfo, name: str):
        check_versions(info)
        self.info = info
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self._config = run_config(info)
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(name))
            .config(self._config)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        self._ports = []
        self._services = {}

    def _pubsub(self, service):
        if service.name in self._services:
            return self._services[service.name]
        builder = self.node.service_builder(iox.ServiceName.new(service.name))
        if service.payload == "Snapshot":
            ps = builder.publish_subscribe(iox.Slice[ctypes.c_uint8]).user_header(layouts.Header)
        else:
            ps = builder.publish_subscribe(layouts.PAYLOADS[service.payload])
        try:
            opened = ps.open()
        except Exception as e:  # iceoryx2 raises its own error types
            raise RunError(f"cannot open {service.name}: {e!r} (has the run ended?)") from e
        self._services[service.name] = opened
        return opened

    def subscriber(self, service, buffer):
        sub = self._pubsub(service).subscriber_builder().buffer_size(buffer).create()
        self._ports.append(sub)
        return sub

    def publisher(self, service, max_slice_len=None):
        factory = self._pubsub(service).publisher_builder()
        if max_slice_len is not None:
            factory = factory.initial_max_slice_len(max_slice_len)
        pub = factory.create()
        self._ports.append(pub)
        return pub

    def _event(self, name):
        try:
            return self.node.service_builder(iox.ServiceName.new(name)).event().open()
        except Exception as e:
            raise RunError(f"cannot open the event {name}: {e!r}") from e

    def notifier(self, name):
        n = self._event(name).notifier_builder().create()
        self._ports.append(n)
        return n

    def listener(self, name):
        listener = self._event(name).listener_builder().create()
        self._ports.append(listener)
        return listener

    def close(self, quiet=False):
        """Closes every port and the node. `quiet`: the run is gone, its files with it, so
        iceoryx2's complaints about them are not shown."""
        if quiet:
            iox.set_log_level(iox.LogLevel.Fatal)
        for p in reversed(self._ports):
            try:
                p.delete()
            except Exception:
                pass
        self._ports = []
        self._services = {}
        self.node = None


@dataclass
class Sample:
    """One message of a run: which service it came on, its tick, the robot it is about, and
    the message itself (a copy of a `layouts` structure)."""

    service: str
    kind: str
    tick: int
    robot: str
    message: object

    def __getattr__(self, name):
        # x, y, theta, omega_r, omega_l, tau_r, diag, … of the message
        return getattr(self.__dict__["message"], name)


@dataclass
class Report:
    """What a watcher received: per service the first and last tick and the ticks missed."""

    received: int = 0
    missed: int = 0
    duplicates: int = 0
    rejected: int = 0
    final_tick: object = None
    ended: str = ""
    first: dict = None
    last: dict = None
    gaps: dict = None
    # whether the watcher attached before the run's first tick
    from_start: bool = False
    # the first tick every service owed the watcher (Watcher.owed_from), once it finished
    owed_from: object = None

    def summary(self):
        text = (
            f"received {self.received} samples of {len(self.first or {})} services, "
            f"missed {self.missed}"
        )
        if self.final_tick is not None:
            text += f", last tick {self.final_tick}"
        if not self.from_start and self.owed_from:
            text += f"; attached after the run's start (first tick {self.owed_from})"
        if self.duplicates:
            text += f"; {self.duplicates} repeated (a restart's replay)"
        if self.rejected:
            text += f"; {self.rejected} of another run"
        if self.ended:
            text += f"; {self.ended}"
        return text


DEFAULT_KINDS = ("state", "virtual", "command")


class Watcher:
    """A passive subscriber of a run: polls its services every `poll` seconds and yields every
    sample, tick by tick; stops after the last tick (when every service has delivered it) or
    when the run goes. Never holds the run: nobody waits for a passive subscriber, and the
    watched services let it buffer `info.passive_buffer` ticks (2.5 s at dt = 10 ms) between
    polls before it loses one; a loss is counted in `report.missed`."""

    def __init__(self, info: RunInfo, kinds=DEFAULT_KINDS, poll=0.1, name=None, end_grace=5.0):
        self.info = info
        self.poll = poll
        self.end_grace = end_grace
        self.report = Report(first={}, last={}, gaps={})
        self.att = Attachment(info, name or f"watch-{os.getpid()}")
        self._subs = []
        try:
            tick = info.service("tick")
            self._tick = (tick, self.att.subscriber(tick, info.passive_buffer))
            for s in info.services:
                kind = s.short_name.split("/")[0]
                if kind in kinds:
                    if not s.passive:
                        raise RunError(f"{s.name} is not open to passive subscribers")
                    self._subs.append((s, kind, layouts.PAYLOADS[s.payload], self.att.subscriber(s, info.passive_buffer)))
        except BaseException:
            self.att.close(quiet=not info.is_live())
            raise
        # the clock makes `started` just before Tick{0}: if it is not there now that every
        # subscriber exists, each is owed every tick from 0, and a later first tick is a loss
        self.from_start = not os.path.exists(os.path.join(info.run_dir, "started"))
        self.report.from_start = self.from_start
        # the first tick the clock's service gave this watcher
        self._first_tick = None

    def _drain(self, sub, struct_type):
        while True:
            sample = sub.receive()
            if sample is None:
                return
            msg = layouts.copy(struct_type, sample.payload_ptr)
            sample.delete()
            yield msg

    def _note(self, service, tick):
        """Counts `tick` on `service`; False if it is a repeat."""
        r = self.report
        last = r.last.get(service)
        if last is None:
            # what came before a service's first tick is counted at the end (_finish), when
            # the first tick the watcher was owed is known
            r.first[service] = tick
        elif tick <= last:
            r.duplicates += 1
            return False
        elif tick > last + 1:
            r.missed += tick - last - 1
            r.gaps.setdefault(service, []).append((last + 1, tick - 1))
        r.last[service] = tick
        r.received += 1
        return True

    def _done(self):
        final = self.report.final_tick
        return final is not None and all(self.report.last.get(s.name, -1) >= final for s, *_ in self._subs)

    def samples(self):
        """Every sample of the watched services as it comes, in tick order within each poll."""
        run_id = self.info.run_id
        order = {name: i for i, name in enumerate(self.info.robots)}
        gone_at = None
        final_at = None
        next_check = 0.0
        try:
            while True:
                batch = []
                for tick in self._drain(self._tick[1], layouts.Tick):
                    if tick.header.run_id != run_id:
                        self.report.rejected += 1
                        continue
                    if self._first_tick is None:
                        self._first_tick = tick.header.tick
                    if tick.last:
                        self.report.final_tick = tick.header.tick
                for service, kind, struct_type, sub in self._subs:
                    for msg in self._drain(sub, struct_type):
                        if msg.header.run_id != run_id:
                            self.report.rejected += 1
                            continue
                        if self._note(service.name, msg.header.tick):
                            batch.append(Sample(service.short_name, kind, msg.header.tick, msg.robot.name(), msg))
                batch.sort(key=lambda s: (s.tick, order.get(s.robot, 0), s.kind))
                yield from batch
                if self._done():
                    self.report.ended = "the run's last tick"
                    return
                now = time.monotonic()
                if now >= next_check:
                    next_check = now + 0.25
                    if not self.info.is_live():
                        # what it published before it went is read first
                        if gone_at is None:
                            gone_at = now
                        elif not batch:
                            self.report.ended = "the run went"
                            return
                if self.report.final_tick is not None:
                    final_at = final_at or now
                    if now - final_at > self.end_grace and not batch:
                        self.report.ended = "the last tick came, but not on every service"
                        return
                time.sleep(self.poll)
        finally:
            self._finish()

    def owed_from(self):
        """The first tick every watched service owes the watcher: 0 if it attached before the
        run began; else the earliest tick it received on any service (the clock's included),
        since each service keeps the same history, so a service that began later lost what it
        lacks. None if it received nothing."""
        if self.from_start:
            return 0
        seen = list(self.report.first.values())
        if self._first_tick is not None:
            seen.append(self._first_tick)
        return min(seen) if seen else None

    def _finish(self):
        r = self.report
        final = r.final_tick
        owed = self.owed_from()
        for s, *_ in self._subs:
            first, last = r.first.get(s.name), r.last.get(s.name)
            lost = []
            if owed is not None and first is not None and first > owed:
                lost.append((owed, first - 1))
            if final is not None:
                if last is None and owed is not None:
                    lost.append((owed, final))
                elif last is not None and last < final:
                    lost.append((last + 1, final))
            for a, b in lost:
                r.missed += b - a + 1
                r.gaps.setdefault(s.name, []).append((a, b))
            if s.name in r.gaps:
                r.gaps[s.name].sort()
        r.owed_from = owed
        self.close()

    def close(self):
        if self.att.node is not None:
            self.att.close(quiet=not self.info.is_live())


def watch(run=None, runtime_dir=None, kinds=DEFAULT_KINDS, poll=0.1, formation=None):
    """Attaches to run `run` (or the only live run) and returns its Watcher."""
    from .runs import find_run

    return Watcher(find_run(run, runtime_dir, formation), kinds=kinds, poll=poll)
