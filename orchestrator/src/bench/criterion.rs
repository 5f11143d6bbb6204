//! The criterion micro-benchmarks of each participant's `step` (`cargo bench -p formation-tasks
//! --bench steps`), read from criterion's own files so the benchmark page can set the tick
//! figures beside what the computing costs.

use serde::{Deserialize, Serialize};
use std::path::Path;

/// One criterion benchmark: its id and the mean time of one iteration.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Micro {
    pub id: String,
    pub mean_ns: f64,
    /// The 95 % confidence interval of the mean.
    pub low_ns: f64,
    pub high_ns: f64,
}

#[derive(Deserialize)]
struct Benchmark {
    full_id: String,
}

#[derive(Deserialize)]
struct Interval {
    lower_bound: f64,
    upper_bound: f64,
}

#[derive(Deserialize)]
struct Estimate {
    point_estimate: f64,
    confidence_interval: Interval,
}

#[derive(Deserialize)]
struct Estimates {
    mean: Estimate,
}

fn read(dir: &Path) -> Option<Micro> {
    let b: Benchmark =
        serde_json::from_str(&std::fs::read_to_string(dir.join("new/benchmark.json")).ok()?)
            .ok()?;
    let e: Estimates =
        serde_json::from_str(&std::fs::read_to_string(dir.join("new/estimates.json")).ok()?)
            .ok()?;
    Some(Micro {
        id: b.full_id,
        mean_ns: e.mean.point_estimate,
        low_ns: e.mean.confidence_interval.lower_bound,
        high_ns: e.mean.confidence_interval.upper_bound,
    })
}

/// The last results of the `steps` benchmark under `root` (criterion's folder, usually
/// target/criterion), sorted by id; empty if it has not been run.
pub fn steps(root: &Path) -> Vec<Micro> {
    let mut found: Vec<Micro> = ["step", "snapshot encode"]
        .iter()
        .filter_map(|group| std::fs::read_dir(root.join(group)).ok())
        .flat_map(|d| d.flatten().filter_map(|e| read(&e.path())))
        .collect();
    found.sort_by(|a, b| a.id.cmp(&b.id));
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_criterion_estimates() {
        struct Removed(std::path::PathBuf);
        impl Drop for Removed {
            fn drop(&mut self) {
                let _ = std::fs::remove_dir_all(&self.0);
            }
        }
        let root = std::env::temp_dir().join(format!("fmc{}", std::process::id()));
        let _removed = Removed(root.clone());
        let dir = root.join("step/leader (IOL + CTC)/new");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("benchmark.json"),
            r#"{"group_id":"step","full_id":"step/leader (IOL + CTC)"}"#,
        )
        .unwrap();
        std::fs::write(
            dir.join("estimates.json"),
            r#"{"mean":{"confidence_interval":{"confidence_level":0.95,"lower_bound":121.0,"upper_bound":124.0},"point_estimate":122.4,"standard_error":0.7}}"#,
        )
        .unwrap();
        let m = steps(&root);
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].id, "step/leader (IOL + CTC)");
        assert!((m[0].mean_ns - 122.4).abs() < 1e-9);
        assert!(steps(&root.join("nothing")).is_empty());
    }
}
