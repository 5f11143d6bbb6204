"""formation-client: watch a live formation run without loss, or take a participant's place in
its lockstep, over iceoryx2 0.10 (service type `ipc`).

    from formation_client import find_run, Watcher
    run = find_run()                      # the only live run (or find_run("3fa2…"))
    for s in Watcher(run).samples():      # every state, virtual state and command
        print(s.tick, s.robot, s.kind, s.x, s.y, s.theta)

See docs/ipc.md of the formation repository for every service and field.
"""

from .attach import Attachment, Report, RunGone, Sample, Watcher, watch
from .layouts import (
    Ack,
    Command,
    Diagnostics,
    Header,
    RobotId,
    RobotState,
    Scan,
    ScanHit,
    Tick,
    VirtualState,
)
from .participant import Participant
from .runs import RunError, RunInfo, default_runtime_dir, find_run, find_runs

__all__ = [
    "Ack", "Attachment", "Command", "Diagnostics", "Header", "Participant", "Report",
    "RobotId", "RobotState", "RunError", "RunGone", "RunInfo", "Sample", "Scan", "ScanHit",
    "Tick", "VirtualState", "Watcher", "default_runtime_dir", "find_run", "find_runs", "watch",
]
