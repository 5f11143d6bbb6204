"""A follower's controller in Python, in the place of the Rust `follower` of a run:

    formation run circle --external RF2 &
    python examples/follower.py RF2

Follower RFi tracks its virtual robot RVi's point P with input-output linearisation (eq 12,
`docs/design.md` §1: P_ref = P_V, feed-forward Ṗ_V from RVi's wheel speeds) and drives its wheels with
the computed-torque PID loop (eq 2, the derivative term resolved as `docs/design.md` §1 says; eq 3 with
the disturbance observer of eq 4 when the scenario turns it on). It has no obstacle planner:
a follower whose scenario gives it one is refused. Every operation is the Rust one in the same
order (services/maths/src/control/, services/tasks/src/participants/follower.rs), so the run's bytes come
out as those of the all-Rust run.
"""

import argparse
import math
import struct
import sys

from formation_client import Command, Diagnostics, Participant, RunError, find_run
from formation_client.layouts import robot_id


class Params:
    """The robot of eq 1 (services/maths/src/model.rs)."""

    def __init__(self, p):
        self.r, self.b, self.d = p["r"], p["b"], p["d"]
        m_c, m_w, i_c, i_w, i_m = p["m_c"], p["m_w"], p["i_c"], p["i_w"], p["i_m"]
        m = m_c + 2.0 * m_w
        i = i_c + m_c * self.d * self.d + 2.0 * m_w * self.b * self.b + 2.0 * i_m
        k = self.r * self.r / (4.0 * self.b * self.b)
        self.m11 = i_w + k * (m * self.b * self.b + i)
        self.m12 = k * (m * self.b * self.b - i)
        self.c = self.r * self.r * m_c * self.d / (2.0 * self.b)

    def body_velocity(self, wr, wl):
        return self.r * (wr + wl) / 2.0, self.r * (wr - wl) / (2.0 * self.b)

    def wheel_speeds(self, v, omega):
        return (v + self.b * omega) / self.r, (v - self.b * omega) / self.r

    def mass_times(self, x, y):
        """M̄ (x, y)."""
        return self.m11 * x + self.m12 * y, self.m12 * x + self.m11 * y


def coriolis_times(ct, x, y):
    """V̄ (x, y) with V̄ = [[0, ct], [−ct, 0]]."""
    return 0.0 * x + ct * y, -ct * x + 0.0 * y


class Follower:
    """RFi's controller: eq 12 → (v, ω) → η_r → eq 2 (eq 3 with the observer)."""

    def __init__(self, scenario, index):
        spec = scenario["followers"][index - 1]
        if spec.get("planner", "none") != "none":
            raise RunError(f"RF{index} has the {spec['planner']} planner; this example has none")
        if scenario.get("ctc_derivative", "resolved") != "resolved":
            raise RunError("this example implements the resolved derivative form only")
        self.index = index
        self.robot = robot_id(f"RF{index}")
        self.params = Params(scenario["robot"])
        self.k = spec["k"]
        self.kp, self.kd, self.ki, self.kr = spec["kp"], spec["kd"], spec["ki"], spec["kr"]
        self.observer = spec["observer_gain"] if spec.get("dob") else None
        self.limit = scenario["wheel_limit"]
        self.dt = scenario["dt"]
        # CtcState, DobState
        self.eta_ref_prev = (0.0, 0.0)
        self.integral = (0.0, 0.0)
        self.e_prev = (0.0, 0.0)
        self.started = False
        self.alpha = (0.0, 0.0)
        self.dob_started = False

    # the whole resumable state, for a successor that takes over after this program died
    FORMAT = "<8d2B"

    def snapshot(self):
        return struct.pack(self.FORMAT, *self.eta_ref_prev, *self.integral, *self.e_prev, *self.alpha,
                           self.started, self.dob_started)

    def resume(self, data):
        v = struct.unpack(self.FORMAT, data)
        self.eta_ref_prev, self.integral, self.e_prev, self.alpha = v[0:2], v[2:4], v[4:6], v[6:8]
        self.started, self.dob_started = bool(v[8]), bool(v[9])

    def drive(self, v, omega, wr, wl):
        """The wheel loop (services/maths/src/control/drive.rs): τ, η_r, τ_es."""
        p, dt = self.params, self.dt
        er, el = (min(max(w, -self.limit), self.limit) for w in p.wheel_speeds(v, omega))
        _, theta_dot = p.body_velocity(wr, wl)
        ct = p.c * theta_dot
        if self.observer is not None:
            bx, by = p.mass_times(wr, wl)
            beta = (self.observer * bx, self.observer * by)
            if not self.dob_started:
                self.alpha = (-beta[0], -beta[1])
                self.dob_started = True
            tau_es = (self.alpha[0] + beta[0], self.alpha[1] + beta[1])
        else:
            tau_es = (0.0, 0.0)
        # eq 2, ė resolved (services/maths/src/control/ctc.rs)
        if self.started:
            dr, dl = (er - self.eta_ref_prev[0]) / dt, (el - self.eta_ref_prev[1]) / dt
        else:
            dr, dl = 0.0, 0.0
        e = (er - wr, el - wl)
        self.integral = (self.integral[0] + e[0] * dt, self.integral[1] + e[1] * dt)
        a = tuple(
            ((self.kr + self.kd) * d + self.kp * ei + self.ki * ii) / (1.0 + self.kd)
            for d, ei, ii in ((dr, e[0], self.integral[0]), (dl, e[1], self.integral[1]))
        )
        self.eta_ref_prev, self.e_prev, self.started = (er, el), e, True
        ma = p.mass_times(*a)
        ce = coriolis_times(ct, wr, wl)
        tau = (ma[0] + ce[0] - tau_es[0], ma[1] + ce[1] - tau_es[1])
        if self.observer is not None:
            g = dt * self.observer
            self.alpha = (
                self.alpha[0] + g * (ce[0] - tau[0] - tau_es[0]),
                self.alpha[1] + g * (ce[1] - tau[1] - tau_es[1]),
            )
        return tau, (er, el), tau_es

    def step(self, k, inputs):
        own = inputs[f"state/RF{self.index}"]
        # RVi at t_k: what it published at tick k − 1, at tick 0 its start
        rv = inputs[f"next/RV{self.index}"] if k > 0 else inputs[f"virtual/RV{self.index}"]
        p, d = self.params, self.params.d
        px, py = own.x + d * math.cos(own.theta), own.y + d * math.sin(own.theta)
        pvx, pvy = rv.x + d * math.cos(rv.theta), rv.y + d * math.sin(rv.theta)
        v_v, omega_v = p.body_velocity(rv.omega_r, rv.omega_l)
        s, c = math.sin(rv.theta), math.cos(rv.theta)
        pvdx, pvdy = v_v * c - d * omega_v * s, v_v * s + d * omega_v * c
        # no planner: the avoidance offset (x_H, y_H) and its rate are zero
        rx, ry = pvx + 0.0, pvy + 0.0
        # eq 12: u = Ṗ_ref + K (P_ref − P), then the closed-form inverse of the decoupling matrix
        ux, uy = (pvdx + 0.0) + self.k * (rx - px), (pvdy + 0.0) + self.k * (ry - py)
        s, c = math.sin(own.theta), math.cos(own.theta)
        v, omega = ux * c + uy * s, (-ux * s + uy * c) / d
        tau, eta_ref, tau_es = self.drive(v, omega, own.omega_r, own.omega_l)
        diag = Diagnostics(rx, ry, rx - px, ry - py, eta_ref[0], eta_ref[1], 0.0, 0.0, tau_es[0], tau_es[1])
        return [Command(robot=self.robot, tau_r=tau[0], tau_l=tau[1], diag=diag)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", help="the follower to play, e.g. RF2 (the run's --external)")
    ap.add_argument("--run", help="run id (default: the only live run)")
    ap.add_argument("--runtime-dir")
    ap.add_argument("--formation", help="the formation program (for ps --json)")
    ap.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the run")
    args = ap.parse_args(argv)
    if not args.name.startswith("RF") or not args.name[2:].isdigit():
        ap.error(f"{args.name}: this example plays a follower (RF<i>)")
    index = int(args.name[2:])
    try:
        info = find_run(args.run, args.runtime_dir, args.formation, wait=args.wait)
        follower = Follower(info.scenario_config(), index)
        participant = Participant(info, args.name, attach_wait=args.wait,
                                  extra={f"virtual/RV{index}": lambda k: k == 0})
        print(f"playing {args.name} in run {info.run} from tick {participant.start_tick}", file=sys.stderr, flush=True)
        try:
            participant.run(follower)
        finally:
            participant.close()
    except RunError as e:
        print(f"follower.py: error: {e}", file=sys.stderr)
        return 1
    print(f"follower.py: {args.name} done ({participant.rejected} messages rejected)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
