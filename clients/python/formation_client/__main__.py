"""`python -m formation_client {runs,tail,watch}`."""

import argparse
import sys

from .runs import RunError


def parser():
    p = argparse.ArgumentParser(prog="python -m formation_client", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    def common(q):
        q.add_argument("--run", help="run id (or a unique prefix); default: the only live run")
        q.add_argument("--runtime-dir", help="the runtime folder (default: as formation's)")
        q.add_argument("--formation", help="the formation program, for `ps --json` (default: $FORMATION, else on PATH; without one the runtime folder is read)")
        q.add_argument("--wait", type=float, default=0.0, metavar="SECONDS", help="wait this long for a run to start")
        q.add_argument("--poll", type=float, default=0.1, metavar="SECONDS", help="seconds between polls (default 0.1)")

    common(sub.add_parser("runs", help="list the live runs (JSON)"))
    t = sub.add_parser("tail", help="print every robot state as CSV rows until the run ends")
    common(t)
    t.add_argument("--no-flush", dest="flush", action="store_false", help="do not flush after each row")
    w = sub.add_parser("watch", help="draw the formation live (matplotlib)")
    common(w)
    w.add_argument("--png", metavar="DIR", help="write PNG frames to DIR instead of a window")
    w.add_argument("--every", type=float, default=0.5, metavar="SECONDS", help="seconds between frames (default 0.5)")
    return p


def main(argv=None):
    args = parser().parse_args(argv)
    try:
        if args.command == "runs":
            import dataclasses
            import json

            from .runs import find_runs

            print(json.dumps([dataclasses.asdict(r) for r in find_runs(args.runtime_dir, args.formation)], indent=1))
            return 0
        if args.command == "tail":
            from . import tail

            return tail.main(args)
        if args.command == "watch":
            from . import plot

            return plot.main(args)
    except RunError as e:
        print(f"formation_client: error: {e}", file=sys.stderr)
        return 1
    return 1


if __name__ == "__main__":
    sys.exit(main())
