//! `formation bench` in a short form, so it cannot rot; the figures come from full runs.

use formation_tests::{assert_success, Sandbox};

#[test]
fn bench_measures_every_wait_strategy_and_the_baseline() {
    let sb = Sandbox::new("bench");
    let o = sb
        .formation()
        .args(["bench", "--ticks", "300", "--followers", "1,2", "--json"])
        .output()
        .unwrap();
    assert_success(&o, "formation bench");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let configs = r["configs"].as_array().unwrap();
    assert_eq!(
        configs.len(),
        2 * 4,
        "3 waits + in-process, for 1 and 2 followers"
    );
    for c in configs {
        for key in ["p50_ns", "p99_ns", "max_ns"] {
            assert!(c[key].as_u64().unwrap() > 0, "{key} in {c}");
        }
        assert!(c["p50_ns"].as_u64() <= c["p99_ns"].as_u64());
        assert!(c["ticks_per_s"].as_f64().unwrap() > 0.0);
        assert!(c["cpu_ns_per_tick"].as_f64().unwrap() > 0.0);
        assert_eq!(c["ticks"], 300);
    }
    let waits: Vec<&str> = configs
        .iter()
        .map(|c| c["wait"].as_str().unwrap())
        .collect();
    for w in ["block", "spin", "hybrid", "none"] {
        assert!(waits.contains(&w), "{w} missing from {waits:?}");
    }
    let ice = configs
        .iter()
        .find(|c| c["transport"] == "iceoryx2")
        .unwrap();
    // one follower: world, RL, RV1, RF1, recorder
    assert_eq!(ice["participants"].as_object().unwrap().len(), 5);
    assert_eq!(r["ratios"].as_array().unwrap().len(), 6);
    assert!(r["machine"]["cores"].as_u64().unwrap() >= 1);
    assert!(sb.runs().is_empty(), "bench left a run folder behind");
}

#[test]
fn every_wait_strategy_gives_the_same_bits() {
    let sb = Sandbox::new("waits");
    let inproc = sb.run("inproc", &["obstacles", "--mode", "inproc"]);
    for wait in ["spin", "hybrid"] {
        let d = sb.run(wait, &["obstacles", "--wait", wait]);
        formation_tests::assert_same_run(&d, &inproc);
    }
}
