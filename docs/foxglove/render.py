"""Draws what Foxglove's 3D panel, Plot panels and Log panel show of a formation recording with
docs/foxglove/formation.json, from the recording's own messages: /scene and /paths at one
tick (top-down), the errors of /errors/<robot> over the run, and the lines of /log. This is not
a screenshot of the app (none runs here): it draws the same SceneUpdate primitives (cylinders,
spheres, arrows, lines, texts) the app draws, so it shows what a recording holds.

usage: python3 docs/foxglove/render.py RUN.mcap OUT.png [--at SECONDS]
needs: mcap, protobuf, foxglove-schemas-protobuf, matplotlib
"""
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, FancyArrow
from mcap.reader import make_reader
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def rgba(c, alpha=None):
    return (c.r, c.g, c.b, c.a if alpha is None else alpha)


def yaw(q):
    return 2.0 * math.atan2(q.z, q.w)


def draw_scene(ax, scene, paths):
    for update in (paths, scene):
        for e in update.entities:
            for ln in e.lines:
                ax.plot([p.x for p in ln.points], [p.y for p in ln.points], color=rgba(ln.color), lw=0.9 if e.id.startswith("path/") else 1.2)
            for c in e.cylinders:
                ax.add_patch(Circle((c.pose.position.x, c.pose.position.y), c.size.x / 2, color=rgba(c.color), lw=0))
            for s in e.spheres:
                ax.add_patch(Circle((s.pose.position.x, s.pose.position.y), s.size.x / 2, color=rgba(s.color), lw=0))
            for a in e.arrows:
                th = yaw(a.pose.orientation)
                length = a.shaft_length + a.head_length
                ax.add_patch(FancyArrow(a.pose.position.x, a.pose.position.y, length * math.cos(th), length * math.sin(th), width=a.shaft_diameter, head_width=a.head_diameter, head_length=a.head_length, length_includes_head=True, color=rgba(a.color), lw=0))
            for t in e.texts:
                ax.text(t.pose.position.x + 0.12, t.pose.position.y + 0.12, t.text, color=rgba(t.color), fontsize=7)


def main():
    path, out = sys.argv[1], sys.argv[2]
    at = float(sys.argv[sys.argv.index("--at") + 1]) if "--at" in sys.argv else None
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        errors_class = None
        for c in summary.channels.values():
            s = summary.schemas[c.schema_id]
            if c.topic.startswith("/errors/"):
                fds = descriptor_pb2.FileDescriptorSet.FromString(s.data)
                pool = descriptor_pool.DescriptorPool()
                for fd in fds.file:
                    pool.Add(fd)
                errors_class = message_factory.GetMessageClass(pool.FindMessageTypeByName(s.name))
        end_ns = summary.statistics.message_end_time
        want_ns = end_ns // 2 if at is None else int(at * 1e9)
        scene = paths = None
        series = {}
        log = []
        for _s, channel, m in reader.iter_messages(topics=["/scene", "/paths", "/log"] + [c.topic for c in summary.channels.values() if c.topic.startswith("/errors/")]):
            if channel.topic == "/scene":
                if m.log_time <= want_ns:
                    scene = (m.log_time, m.data)
            elif channel.topic == "/paths":
                if m.log_time <= want_ns:
                    paths = m.data
            elif channel.topic == "/log":
                entry = Log.FromString(m.data)
                log.append((m.log_time / 1e9, entry.message))
            else:
                e = errors_class.FromString(m.data)
                s = series.setdefault(e.robot, {"t": [], "ex": [], "ey": [], "slot": [], "wr": [], "wl": []})
                s["t"].append(e.t)
                s["ex"].append(e.ex)
                s["ey"].append(e.ey)
                s["slot"].append(e.slot_distance)
                s["wr"].append(e.omega_r)
                s["wl"].append(e.omega_l)
    if scene is None:
        raise SystemExit(f"{path}: no /scene message: is it a recording of formation 0.1 with Foxglove channels?")
    shown_t = scene[0] / 1e9
    fig = plt.figure(figsize=(13, 7), facecolor="#15171c")
    grid = fig.add_gridspec(4, 2, width_ratios=[1.25, 1], hspace=0.55, wspace=0.12)
    ax = fig.add_subplot(grid[:, 0])
    ax.set_facecolor("#15171c")
    draw_scene(ax, SceneUpdate.FromString(scene[1]), SceneUpdate.FromString(paths) if paths else SceneUpdate())
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(f"3D panel, top-down: /scene and /paths at t = {shown_t:.2f} s", color="w", fontsize=9)
    ax.tick_params(colors="#888", labelsize=7)
    plots = [("ex", "e_x (m)"), ("slot", "|P - slot| (m)"), ("wr", "omega_R (rad/s)")]
    for i, (key, label) in enumerate(plots):
        p = fig.add_subplot(grid[i, 1])
        p.set_facecolor("#1d2027")
        for robot in sorted(series):
            if key == "slot" and robot == "RL":
                continue
            if key != "slot" and robot.startswith("RV"):
                continue
            p.plot(series[robot]["t"], series[robot][key], lw=0.8, label=robot)
        p.axvline(shown_t, color="#888", lw=0.6)
        p.set_title(f"Plot: /errors/<robot>.{ {'wr': 'omega_r', 'slot': 'slot_distance'}.get(key, key)}", color="w", fontsize=8)
        p.set_ylabel(label, color="#aaa", fontsize=7)
        p.tick_params(colors="#888", labelsize=6)
        p.legend(fontsize=6, loc="upper right")
    text = fig.add_subplot(grid[3, 1])
    text.axis("off")
    lines = [f"{t:8.2f} s  {msg}" for t, msg in log[:9]] or ["(no log lines: no fault, stall or contact in this run)"]
    text.text(0, 1, "Log: /log\n" + "\n".join(lines), va="top", family="monospace", fontsize=6.5, color="#ddd")
    fig.savefig(out, dpi=110, facecolor=fig.get_facecolor())
    print(f"wrote {out} (scene at t = {shown_t:.2f} s, {len(log)} log lines)")


if __name__ == "__main__":
    main()
