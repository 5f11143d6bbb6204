"""A live run as `formation ps --json` describes it, and as the client derives it from the
runtime folder alone (the rules of docs/ipc.md): the two must agree on everything a client
uses. Usage: python test_runs.py RUNTIME_DIR FORMATION_PROGRAM"""

import dataclasses
import sys

from formation_client.runs import find_runs


def main():
    runtime_dir, formation = sys.argv[1], sys.argv[2]
    by_ps = find_runs(runtime_dir, formation)
    import os

    os.environ.pop("FORMATION", None)
    from formation_client import runs

    which = runs.shutil.which
    runs.shutil.which = lambda _: None
    try:
        by_folder = find_runs(runtime_dir, None)
    finally:
        runs.shutil.which = which
    assert len(by_ps) == 1 and len(by_folder) == 1, (by_ps, by_folder)
    a, b = dataclasses.asdict(by_ps[0]), dataclasses.asdict(by_folder[0])
    problems = [f"{k}: ps {a[k]!r} / folder {b[k]!r}" for k in a if a[k] != b[k] and k != "extra"]
    for p in problems:
        print(f"mismatch: {p}", file=sys.stderr)
    print(f"run {a['run']}: {len(a['services'])} services, {len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
