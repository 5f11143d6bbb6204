//! A run whose values stop being finite numbers has diverged: the recorder refuses such a frame
//! and names the robot, the tick and the quantity.

use ipc_types::{Command, Diagnostics, RobotState, VirtualState};

/// Why a run could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// A value of the run is not a finite number: the simulation has diverged.
    #[error(
        "{robot} diverged at tick {tick} (t = {t} s): its {quantity} is {value}; the run is \
         stopped (are the gains or the time step unstable?)"
    )]
    Diverged {
        robot: String,
        tick: u64,
        t: f64,
        quantity: &'static str,
        value: f64,
    },
    /// A figure of the summary is not a finite number, though every state was (the squares of
    /// errors of huge but finite values overflow).
    #[error(
        "{robot}'s {figure} over the run is {value}: the run's errors are too large to measure \
         (is a start, an offset or a gain of the scenario absurdly large?)"
    )]
    NotFinite {
        robot: String,
        figure: &'static str,
        value: f64,
    },
    #[error("interrupted")]
    Interrupted,
}

/// The first value of a robot's message that is not finite, with its name.
#[inline]
pub(super) fn first_non_finite(values: &[(&'static str, f64)]) -> Option<(&'static str, f64)> {
    values.iter().copied().find(|(_, v)| !v.is_finite())
}

#[inline]
fn diag_values(d: &Diagnostics) -> [(&'static str, f64); 10] {
    [
        ("reference x", d.ref_x),
        ("reference y", d.ref_y),
        ("kinematic error e_x", d.e_x),
        ("kinematic error e_y", d.e_y),
        ("wheel reference η_r,R", d.eta_ref_r),
        ("wheel reference η_r,L", d.eta_ref_l),
        ("avoidance offset x_H", d.offset_x),
        ("avoidance offset y_H", d.offset_y),
        ("observer estimate τ_es,R", d.tau_es_r),
        ("observer estimate τ_es,L", d.tau_es_l),
    ]
}

#[inline]
fn state_values(
    x: f64,
    y: f64,
    theta: f64,
    omega_r: f64,
    omega_l: f64,
) -> [(&'static str, f64); 5] {
    [
        ("x", x),
        ("y", y),
        ("heading θ", theta),
        ("wheel speed ω_R", omega_r),
        ("wheel speed ω_L", omega_l),
    ]
}

/// Refuses a frame holding a value that is not finite, naming the robot and the quantity.
/// The states, virtual states and commands of one tick (`tick`, time `t`).
#[inline]
pub(super) fn check_finite<'a>(
    tick: u64,
    t: f64,
    states: &[RobotState],
    virtuals: &[VirtualState],
    commands: impl Iterator<Item = &'a Command>,
) -> Result<(), RecordError> {
    let diverged = |robot: String, (quantity, value): (&'static str, f64)| RecordError::Diverged {
        robot,
        tick,
        t,
        quantity,
        value,
    };
    for s in states {
        if let Some(bad) = first_non_finite(&state_values(s.x, s.y, s.theta, s.omega_r, s.omega_l))
        {
            return Err(diverged(s.robot.name(), bad));
        }
    }
    for v in virtuals {
        let torques = [("torque τ_R", v.tau_r), ("torque τ_L", v.tau_l)];
        if let Some(bad) = first_non_finite(&state_values(v.x, v.y, v.theta, v.omega_r, v.omega_l))
            .or_else(|| first_non_finite(&torques))
            .or_else(|| first_non_finite(&diag_values(&v.diag)))
        {
            return Err(diverged(v.robot.name(), bad));
        }
    }
    for c in commands {
        let torques = [("torque τ_R", c.tau_r), ("torque τ_L", c.tau_l)];
        if let Some(bad) =
            first_non_finite(&torques).or_else(|| first_non_finite(&diag_values(&c.diag)))
        {
            return Err(diverged(c.robot.name(), bad));
        }
    }
    Ok(())
}
