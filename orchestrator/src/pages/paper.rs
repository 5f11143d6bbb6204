//! The paper's published MSE values (`docs/design.md` §1), by scenario and robot.

/// The paper's figures for one robot: e_x, e_y, e_ωR, e_ωL (None where it gives none).
pub type PaperRow = [Option<f64>; 4];

pub fn values(scenario: &str, robot: &str) -> PaperRow {
    match (scenario, robot) {
        ("eight", "RL") => [
            Some(9.29e-10),
            Some(4.18e-10),
            Some(3.2793e-4),
            Some(3.2792e-4),
        ],
        ("eight", "RF1") => [Some(8.8935e-9), Some(6.2992e-9), None, None],
        ("circle", "RL") => [Some(2.9868e-8), Some(3.4276e-8), Some(2.5e-3), Some(4.8e-3)],
        ("circle", "RF2") => [Some(4.4108e-8), Some(4.1978e-8), Some(8e-3), Some(8.1e-3)],
        _ => [None; 4],
    }
}

/// A test's set-up as the paper states it, what of ours matches it and what does not.
pub struct Setup {
    pub paper: &'static str,
    pub matches: &'static str,
    pub differs: &'static str,
}

/// The set-up of the paper's test behind `scenario` (section III), for the like-for-like table
/// of docs/results.md; None for a scenario that is not one of its tests.
pub fn setup(scenario: &str) -> Option<Setup> {
    let (paper, matches, differs) = match scenario {
        "eight" => (
            "8-shaped reference, formula not given; RL gains K=120 set; dt 0.01 s; ±100 rad/s; \
             duration, start state and initial errors not given (the peak error at t = 0.02 s, \
             Fig. 8, points to a start from rest)",
            "gains, dt, wheel limit; no initial error",
            "the formula and the run length are ours; the start from rest is our reading of \
             Fig. 8",
        ),
        "circle" => (
            "x = 4 sin(t/20), y = 4 sin(t/20) (a line: a typo for the circle); 45° initial \
             heading error of RV1 and RV2; ±100 rad/s; duration and start state not given",
            "radius 4 m at t/20, gains, 45° heading error of RV1 and RV2, wheel limit",
            "cos for the first sin (the typo); run length and start from rest are ours",
        ),
        "obstacles" => (
            "8 obstacles, positions not given; 0.8 m sensor; semicircle planner (eq 14), r_ob \
             not given; 0.25 m initial position error of each RV and RF; ±100 rad/s; duration \
             and start state not given",
            "8 obstacles, 0.8 m sensor, eq 14's waypoints, 0.25 m initial errors, wheel limit",
            "obstacle positions and radii, r_ob, the arc's end, run length and start from rest \
             are ours",
        ),
        "obstacles-halfsquare" => (
            "as the obstacles test with the half square, of which one example condition is \
             given",
            "as obstacles",
            "the half square is completed by us (docs/avoidance.md)",
        ),
        "disturbance" => (
            "obstacles with disturbances on RL and the followers (signal not given), observer \
             on; ±35 rad/s; initial errors not stated",
            "obstacles, disturbed RL and followers, observer on, ±35 rad/s",
            "the signal and the observer gain are ours; the followers start on their virtual \
             robots (below)",
        ),
        _ => return None,
    };
    Some(Setup {
        paper,
        matches,
        differs,
    })
}
