//! Each participant's `step` on its own, at a tick of the obstacles scenario where the
//! followers' planners are at work, so the tick figures of `formation bench` can be read
//! against what the computing costs. Also the bincode encoding of each resumable state, which
//! every process publishes as its snapshot after each tick.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use services::inproc::Lane;
use services::participants::{build, Team};
use services::runtime::session::encode;
use services::scenario::Scenario;
use std::hint::black_box;
use std::path::Path;

/// The team and the messages of the tick before `k`, stepped in process.
fn at_tick(s: &Scenario, k: u64) -> (Team, Lane) {
    let mut team = build(s, 0);
    let mut lane = Lane::new(&team);
    for t in 0..k {
        lane.step(&mut team, t);
    }
    (team, lane)
}

fn steps(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/obstacles.toml");
    let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    // halfway: the first obstacle is being passed
    let k = s.ticks() / 2;
    let (team, lane) = at_tick(&s, k);
    let mut group = c.benchmark_group("step");
    group.bench_function("world (plant of every robot, scans)", |b| {
        b.iter_batched_ref(
            || (team.world.clone(), lane.world.clone()),
            |(w, out)| w.step(k, black_box(&lane.commands), out),
            BatchSize::SmallInput,
        )
    });
    let leader_state = lane.world.states[0];
    group.bench_function("leader (IOL + CTC)", |b| {
        b.iter_batched_ref(
            || team.leader.clone(),
            |l| l.step(k, black_box(&leader_state)),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("virtual (SBC + CTC + dynamics)", |b| {
        b.iter_batched_ref(
            || team.virtuals[0].clone(),
            |v| v.step(k, black_box(&leader_state)),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("follower (planner + IOL + CTC)", |b| {
        b.iter_batched_ref(
            || team.followers[0].clone(),
            |f| {
                f.step(
                    k,
                    black_box(&lane.world.states[1]),
                    black_box(&lane.virtuals[0]),
                    black_box(&lane.world.scans[0]),
                )
            },
            BatchSize::SmallInput,
        )
    });
    group.bench_function("whole tick in process (every participant)", |b| {
        b.iter_batched_ref(
            || (team.clone(), lane.clone()),
            |(t, l)| l.step(t, k),
            BatchSize::SmallInput,
        )
    });
    group.finish();

    let mut group = c.benchmark_group("snapshot encode");
    group.bench_function("world", |b| {
        b.iter(|| encode(black_box(team.world.state())))
    });
    group.bench_function("leader", |b| {
        b.iter(|| encode(black_box(team.leader.state())))
    });
    group.bench_function("virtual", |b| {
        b.iter(|| encode(black_box(team.virtuals[0].state())))
    });
    group.bench_function("follower", |b| {
        b.iter(|| encode(black_box(team.followers[0].state())))
    });
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
