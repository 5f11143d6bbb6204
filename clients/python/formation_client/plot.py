"""`python -m formation_client watch` (this module, so as not to shadow `formation_client.watch`): the formation drawn live with matplotlib: every robot's
path so far and its pose now, the obstacles of the scenario. In a window where there is a
display; with `--png DIR` (or no display) as PNG frames `frame-00000.png`, … in DIR, one every
`--every` seconds of wall time and one at the end.
"""

import math
import os
import sys
import time

from .attach import Watcher
from .runs import find_run

COLORS = {"RL": "black", "RV": "tab:gray", "RF": "tab:blue"}


def main(args):
    try:
        import matplotlib
    except ImportError:
        print(
            "formation_client watch: error: it draws with matplotlib, which is not installed: "
            "`python3 -m pip install 'formation-client[watch]'` (or `pip install matplotlib`)",
            file=sys.stderr,
        )
        return 1

    headless = args.png is not None or not os.environ.get("DISPLAY")
    if headless:
        matplotlib.use("Agg")
        if args.png is None:
            print("formation_client watch: no display; give --png DIR for frames", file=sys.stderr)
            return 1
        try:
            os.makedirs(args.png, exist_ok=True)
        except OSError as e:
            print(f"formation_client watch: error: --png {args.png}: {e.strerror}", file=sys.stderr)
            return 1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import matplotlib.pyplot as plt
    if not headless and matplotlib.get_backend().lower() == "agg":
        # DISPLAY names a display matplotlib could not open: it would draw nowhere
        print(
            f"formation_client watch: error: no display at DISPLAY={os.environ.get('DISPLAY')}; "
            "give --png DIR for frames",
            file=sys.stderr,
        )
        return 1

    info = find_run(args.run, args.runtime_dir, args.formation, wait=args.wait)
    scenario = info.scenario_config()
    watcher = Watcher(info, kinds=("state", "virtual"), poll=args.poll)
    fig, ax = plt.subplots(figsize=(7, 7))
    paths = {r: ([], []) for r in info.robots}
    poses = {}
    frames = 0
    last_tick = [0]

    def draw():
        nonlocal frames
        ax.clear()
        ax.set_aspect("equal")
        ax.set_title(f"run {info.run} ({info.scenario}), t = {last_tick[0] * info.dt:.2f} s")
        for o in scenario.get("obstacles", []):
            ax.add_patch(plt.Circle((o["x"], o["y"]), o["radius"], color="tab:red", alpha=0.4))
        for r, (xs, ys) in paths.items():
            color = COLORS.get(r[:2], "tab:blue")
            dashed = r.startswith("RV")
            ax.plot(xs, ys, color=color, lw=0.8, ls="--" if dashed else "-")
            if r in poses:
                x, y, th = poses[r]
                ax.plot([x], [y], "o", color=color, ms=4)
                ax.plot([x, x + 0.2 * math.cos(th)], [y, y + 0.2 * math.sin(th)], color=color)
                ax.annotate(r, (x, y), fontsize=7)
        if headless:
            fig.savefig(os.path.join(args.png, f"frame-{frames:05d}.png"), dpi=80)
        else:
            plt.pause(0.001)
        frames += 1

    if not headless:
        plt.ion()
        plt.show()
    next_frame = time.monotonic()
    try:
        for s in watcher.samples():
            xs, ys = paths.setdefault(s.robot, ([], []))
            xs.append(s.x)
            ys.append(s.y)
            poses[s.robot] = (s.x, s.y, s.theta)
            last_tick[0] = max(last_tick[0], s.tick)
            if time.monotonic() >= next_frame:
                draw()
                next_frame = time.monotonic() + args.every
    except KeyboardInterrupt:
        watcher.close()
    draw()
    print(
        f"formation_client watch: run {info.run}: {watcher.report.summary()}; {frames} frames"
        + (f" in {args.png}" if headless else ""),
        file=sys.stderr,
    )
    return 2 if watcher.report.missed else 0
