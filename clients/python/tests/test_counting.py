"""How a Watcher counts what it missed (docs/ipc.md, "Passive subscribers"), without a run:
the ticks each service delivered are fed to its bookkeeping as polls would deliver them, and
the count must be what a user lost. Usage: python test_counting.py"""

import sys
from types import SimpleNamespace

from formation_client.attach import Report, Watcher

SERVICES = ["state/RL", "virtual/RV1", "virtual/RV2", "state/RF1", "state/RF2"]


def watcher(from_start):
    w = Watcher.__new__(Watcher)
    w.report = Report(first={}, last={}, gaps={}, from_start=from_start)
    w.from_start = from_start
    w._first_tick = None
    w._subs = [(SimpleNamespace(name=s),) for s in SERVICES]
    w.att = SimpleNamespace(node=None)
    return w


def feed(w, ticks_by_service, final, clock_first=None):
    for service, ticks in ticks_by_service.items():
        for t in ticks:
            w._note(service, t)
    w._first_tick = clock_first
    w.report.final_tick = final
    w._finish()
    return w.report


def check(name, report, missed, gaps=None):
    problems = []
    if report.missed != missed:
        problems.append(f"missed {report.missed}, not {missed}")
    if gaps is not None and report.gaps != gaps:
        problems.append(f"gaps {report.gaps}, not {gaps}")
    print(f"{name}: {'ok' if not problems else '; '.join(problems)}: {report.summary()}")
    return not problems


def main():
    every = range(0, 600)
    late = range(350, 600)
    slow = list(range(0, 16)) + list(late)
    ok = True
    # attached after the start, within the services' history: four services delivered tick 0
    # (a first poll, then a long wait), the fifth only the last 250 ticks of its buffer: it
    # lost 0..349 like the others lost 16..349 (a failure of CI, busy machine)
    r = feed(watcher(False), {s: (late if s == "virtual/RV2" else slow) for s in SERVICES}, 599)
    ok &= check("late attach, one service later", r, 4 * 334 + 350, None)
    ok &= (r.received + r.missed == 3000) or not print("  received + missed != 3000")
    # the same before the start: owed from 0 whatever came
    r = feed(watcher(True), {s: late for s in SERVICES}, 599)
    ok &= check("attached before the start", r, 5 * 350)
    # attached late, every service from the same tick: nothing lost, the start said
    r = feed(watcher(False), {s: late for s in SERVICES}, 599, clock_first=350)
    ok &= check("late, all alike", r, 0, {})
    ok &= ("first tick 350" in r.summary()) or not print("  the summary does not say the start")
    # the clock's service saw tick 200 first: every service owes from 200
    r = feed(watcher(False), {s: late for s in SERVICES}, 599, clock_first=200)
    ok &= check("late, the clock earlier", r, 5 * 150)
    # a service that delivered nothing at all lost every tick it owed
    r = feed(watcher(False), {s: ([] if s == "state/RF2" else every) for s in SERVICES}, 599)
    ok &= check("one service silent", r, 600, {"state/RF2": [(0, 599)]})
    # a gap in the middle and a missing end
    r = feed(watcher(True), {s: (list(range(0, 100)) + list(range(120, 590)) if s == "state/RL" else every) for s in SERVICES}, 599)
    ok &= check("a gap and a short end", r, 20 + 10, {"state/RL": [(100, 119), (590, 599)]})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
