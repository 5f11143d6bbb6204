//! The paper's published MSE values (DESIGN §1 table), by scenario and robot.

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
