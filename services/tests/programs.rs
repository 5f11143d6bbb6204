//! The participant programs as a user (or `formation run`) starts them: each explains itself,
//! and each refuses a run it cannot find with a message naming what is wrong, not a panic.
//!
//! This file is also what makes `cargo test --workspace` build the programs into target/debug,
//! where the end-to-end tests (tests/) start them: cargo builds a package's binaries for its
//! integration tests only.

use std::path::PathBuf;
use std::process::Command;

const PROGRAMS: [(&str, &str); 5] = [
    ("clock", env!("CARGO_BIN_EXE_clock")),
    ("world", env!("CARGO_BIN_EXE_world")),
    ("leader", env!("CARGO_BIN_EXE_leader")),
    ("virtual", env!("CARGO_BIN_EXE_virtual")),
    ("follower", env!("CARGO_BIN_EXE_follower")),
];

fn private_runtime(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fmtprog{}{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn every_program_explains_itself_and_who_starts_it() {
    for (name, exe) in PROGRAMS {
        let out = Command::new(exe).arg("--help").output().unwrap();
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{name} --help: {:?}", out.status);
        assert!(
            help.contains("started by `formation run`") && help.contains("--run <RUN>"),
            "{name} --help does not say who starts it or take --run:\n{help}"
        );
    }
}

#[test]
fn a_run_that_is_not_there_is_refused_naming_the_file() {
    let runtime = private_runtime("absent");
    for (name, exe) in PROGRAMS {
        let mut cmd = Command::new(exe);
        cmd.env("FORMATION_RUNTIME_DIR", &runtime).args([
            "--run",
            "0123456789abcdef",
            "--scenario-hash",
            "abc",
        ]);
        if name == "virtual" || name == "follower" {
            cmd.args(["--index", "1"]);
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        assert!(
            err.contains("0123456789abcdef/scenario.bin") && !err.contains("panicked"),
            "{name} does not name the missing scenario file:\n{err}"
        );
    }
    let left: Vec<_> = std::fs::read_dir(&runtime).unwrap().collect();
    assert!(left.is_empty(), "the programs left {left:?} behind");
    std::fs::remove_dir_all(&runtime).unwrap();
}

#[test]
fn a_run_id_that_is_not_one_is_refused_with_what_one_is() {
    for (name, exe) in PROGRAMS {
        let mut cmd = Command::new(exe);
        cmd.args(["--run", "../elsewhere", "--scenario-hash", "abc"]);
        if name == "virtual" || name == "follower" {
            cmd.args(["--index", "1"]);
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        assert!(err.contains("a run id is 16 hex digits"), "{name}: {err}");
    }
}
