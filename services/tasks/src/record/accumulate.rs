//! What the recorder adds up tick by tick for each robot, and turns into its summary.

use super::summary::*;
use ipc_types::Diagnostics;

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct StatsAcc {
    pub(super) sum_sq: f64,
    pub(super) max: f64,
    pub(super) max_tick: Option<u64>,
}

impl StatsAcc {
    pub(super) fn add(&mut self, e: f64, tick: u64) {
        self.sum_sq += e * e;
        if self.max_tick.is_none() || e > self.max {
            self.max = e;
            self.max_tick = Some(tick);
        }
    }

    pub(super) fn stats(&self, n: u64) -> ErrorStats {
        ErrorStats {
            max: self.max,
            max_tick: self.max_tick,
            rms: (self.sum_sq / n.max(1) as f64).sqrt(),
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SlotAcc {
    pub(super) n: u64,
    /// distance, |Δl|, |Δφ|
    pub(super) e: [StatsAcc; 3],
}

impl SlotAcc {
    pub(super) fn add(&mut self, e: [f64; 3], tick: u64) {
        self.n += 1;
        for (acc, e) in self.e.iter_mut().zip(e) {
            acc.add(e, tick);
        }
    }

    pub(super) fn summary(&self) -> SlotError {
        SlotError {
            ticks: self.n,
            distance: self.e[0].stats(self.n),
            l: self.e[1].stats(self.n),
            phi: self.e[2].stats(self.n),
        }
    }
}

/// What the recorder knows of a robot's slot at one tick.
pub(super) struct SlotSample {
    /// distance, |Δl|, |Δφ|
    pub(super) error: [f64; 3],
    pub(super) avoiding: bool,
    pub(super) wheel: f64,
}

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FormationAcc {
    pub(super) all: SlotAcc,
    pub(super) avoiding: SlotAcc,
    pub(super) otherwise: SlotAcc,
    pub(super) max_wheel_avoiding: Option<f64>,
}

impl FormationAcc {
    pub(super) fn add(&mut self, sample: &SlotSample, tick: u64) {
        self.all.add(sample.error, tick);
        if sample.avoiding {
            self.avoiding.add(sample.error, tick);
            self.max_wheel_avoiding = Some(
                self.max_wheel_avoiding
                    .map_or(sample.wheel, |m| m.max(sample.wheel)),
            );
        } else {
            self.otherwise.add(sample.error, tick);
        }
    }

    pub(super) fn summary(&self) -> FormationError {
        FormationError {
            all: self.all.summary(),
            avoiding: self.avoiding.summary(),
            otherwise: self.otherwise.summary(),
            max_abs_wheel_speed_avoiding: self.max_wheel_avoiding,
        }
    }
}

/// A robot's errors at one tick, as `summary.json` adds them up: kinematic e_x, e_y (its
/// `ex`, `ey`) and wheel e_ωR = η_r,R − ω_R, e_ωL (its `ewr`, `ewl`).
pub fn tracking_errors(diag: &Diagnostics, omega_r: f64, omega_l: f64) -> [f64; 4] {
    [
        diag.e_x,
        diag.e_y,
        diag.eta_ref_r - omega_r,
        diag.eta_ref_l - omega_l,
    ]
}

#[derive(Debug, Clone, Default)]
pub(super) struct Accumulator {
    /// Sums of squared errors e_x, e_y, e_ωR, e_ωL: over the run, over the first second and
    /// over the rest.
    pub(super) se: [Mse; 3],
    pub(super) max_e: [f64; 2],
    pub(super) max_wheel: f64,
    pub(super) min_clear: Option<f64>,
    pub(super) min_body: Option<MinAt>,
    /// The obstacle nearest the body at `min_body`'s tick.
    pub(super) min_body_obstacle: usize,
    pub(super) min_p: Option<MinAt>,
    /// Smallest body gap to another physical robot, with that robot (index into
    /// `physical_names`).
    pub(super) min_gap: Option<(MinAt, usize)>,
    pub(super) formation: Option<FormationAcc>,
    /// Sums of squares and largest |e_x − x_H|, |e_y − y_H| (followers only).
    pub(super) virtual_se: [f64; 2],
    pub(super) virtual_max: [f64; 2],
}

/// A robot's distances at one tick: from the axle midpoint, body and P to the nearest
/// obstacle's edge.
pub(super) struct Clear {
    pub(super) axle: f64,
    pub(super) body: f64,
    /// The obstacle nearest the axle midpoint (and so the body).
    pub(super) obstacle: usize,
    pub(super) point_p: f64,
}

impl Accumulator {
    pub(super) fn add(
        &mut self,
        tick: u64,
        first_second: bool,
        diag: &Diagnostics,
        omega_r: f64,
        omega_l: f64,
        clear: Option<Clear>,
    ) {
        let e = tracking_errors(diag, omega_r, omega_l);
        for part in [0, if first_second { 1 } else { 2 }] {
            let part = &mut self.se[part];
            part.ticks += 1;
            for (s, e) in [&mut part.ex, &mut part.ey, &mut part.ewr, &mut part.ewl]
                .into_iter()
                .zip(e)
            {
                *s += e * e;
            }
        }
        self.max_e[0] = self.max_e[0].max(diag.e_x.abs());
        self.max_e[1] = self.max_e[1].max(diag.e_y.abs());
        self.max_wheel = self.max_wheel.max(omega_r.abs()).max(omega_l.abs());
        if let Some(c) = clear {
            self.min_clear = Some(self.min_clear.map_or(c.axle, |m: f64| m.min(c.axle)));
            if self.min_body.is_none_or(|m| c.body < m.value) {
                self.min_body = Some(MinAt {
                    value: c.body,
                    tick,
                });
                self.min_body_obstacle = c.obstacle;
            }
            MinAt::keep(&mut self.min_p, c.point_p, tick);
        }
    }

    /// A follower's kinematic error against its virtual robot, e − H.
    pub(super) fn add_virtual_error(&mut self, diag: &Diagnostics) {
        let e = [diag.e_x - diag.offset_x, diag.e_y - diag.offset_y];
        for ((se, max), e) in self.virtual_se.iter_mut().zip(&mut self.virtual_max).zip(e) {
            *se += e * e;
            *max = max.max(e.abs());
        }
    }

    pub(super) fn summary(
        &self,
        slot: Option<SlotSummary>,
        follower: bool,
        names: &[String],
    ) -> RobotSummary {
        let mean = |m: &Mse| {
            let n = m.ticks.max(1) as f64;
            Mse {
                ticks: m.ticks,
                ex: m.ex / n,
                ey: m.ey / n,
                ewr: m.ewr / n,
                ewl: m.ewl / n,
            }
        };
        let all = mean(&self.se[0]);
        let n = self.se[0].ticks.max(1) as f64;
        RobotSummary {
            mse_ex: all.ex,
            mse_ey: all.ey,
            mse_ewr: all.ewr,
            mse_ewl: all.ewl,
            max_abs_ex: self.max_e[0],
            max_abs_ey: self.max_e[1],
            mse_first_second: mean(&self.se[1]),
            mse_rest: mean(&self.se[2]),
            max_abs_wheel_speed: self.max_wheel,
            min_obstacle_clearance: self.min_clear,
            clearance: self
                .min_body
                .zip(self.min_p)
                .map(|(body, point_p)| Clearance {
                    body,
                    body_obstacle: self.min_body_obstacle,
                    point_p,
                }),
            closest_robot: self.min_gap.map(|(body_gap, j)| RobotGap {
                body_gap,
                robot: names[j].clone(),
            }),
            slot,
            formation: self.formation.as_ref().map(FormationAcc::summary),
            against_virtual: follower.then(|| VirtualError {
                mse_ex: self.virtual_se[0] / n,
                mse_ey: self.virtual_se[1] / n,
                max_abs_ex: self.virtual_max[0],
                max_abs_ey: self.virtual_max[1],
            }),
        }
    }
}
