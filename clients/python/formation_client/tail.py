"""`python -m formation_client tail`: every robot state of a live run as CSV rows, live.

The columns are those of trajectory.csv's first eight (`tick,t,robot,x,y,theta,omega_r,omega_l`):
one row per robot per tick, from `state/RL`, `state/RFi` and `virtual/RVi`. Numbers are
printed with `repr()`, the shortest text that reads back as the same double, so a row
round-trips exactly. At the end a line on stderr says what was received and missed; the exit
status is 2 if any state was missed.
"""

import sys

from .attach import Watcher
from .runs import find_run

HEADER = "tick,t,robot,x,y,theta,omega_r,omega_l"


def row(sample, dt):
    m = sample.message
    return ",".join(
        [str(sample.tick), repr(sample.tick * dt), sample.robot]
        + [repr(v) for v in (m.x, m.y, m.theta, m.omega_r, m.omega_l)]
    )


def main(args):
    info = find_run(args.run, args.runtime_dir, args.formation, wait=args.wait)
    watcher = Watcher(info, kinds=("state", "virtual"), poll=args.poll)
    out = sys.stdout
    try:
        out.write(HEADER + "\n")
        for s in watcher.samples():
            out.write(row(s, info.dt) + "\n")
            if args.flush:
                out.flush()
        out.flush()
    except KeyboardInterrupt:
        watcher.close()
    except BrokenPipeError:
        # the reader went away (`| head`): nothing more to print, and not an error
        watcher.close()
        sys.stdout = None
        return 0
    print(f"formation_client tail: run {info.run}: {watcher.report.summary()}", file=sys.stderr)
    for service, gaps in sorted(watcher.report.gaps.items()):
        print(f"  missed on {service}: ticks {gaps}", file=sys.stderr)
    return 2 if watcher.report.missed else 0
