//! Each participant's step on its own, at a tick of the obstacles scenario where the
//! followers' planners are at work, so the tick figures of `formation bench` can be read
//! against what the computing costs. Also the bincode encoding of each resumable state, which
//! every process publishes as its snapshot after each tick.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use formation_tasks::inproc::Runner;
use formation_tasks::participants::{Follower, Inputs, Leader, Outputs, Task, VirtualRobot, World};
use formation_tasks::scenario::Scenario;
use formation_tasks::state::{decode, encode};
use formation_tasks::Role;
use ipc_types::Message;
use std::hint::black_box;
use std::path::Path;

/// Participant `role` as it is before tick `k` of `runner`'s run (restored from its snapshot).
fn before<T: Task>(s: &Scenario, runner: &Runner, role: Role) -> T {
    let mut t = T::build(s, 0, role).unwrap_or_else(|e| panic!("{e}"));
    let snapshot = runner
        .task(role)
        .map(|r| r.snapshot())
        .and_then(Result::ok)
        .unwrap_or_else(|| panic!("no {}", role.name()));
    t.resume(decode(&snapshot).unwrap_or_else(|e| panic!("{e}")));
    t
}

fn steps(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/obstacles.toml");
    let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    // halfway: the first obstacle is being passed
    let k = s.ticks() / 2;
    let mut runner = Runner::new(&s, 0);
    for _ in 0..k {
        runner.step();
    }
    let at_k = runner.clone();
    let world: World = before(&s, &runner, Role::World);
    let leader: Leader = before(&s, &runner, Role::Leader);
    let rv: VirtualRobot = before(&s, &runner, Role::Virtual(1));
    let rf: Follower = before(&s, &runner, Role::Follower(1));
    let commands: Vec<_> = runner
        .frame(k - 1)
        .commands()
        .map(|c| Some(Message::Command(*c)))
        .collect();
    runner.step();
    let frame = runner.frame(k);
    let states: Vec<_> = frame.states().copied().collect();
    // what a follower is handed of its virtual robot: its state (as `next/RVi` of the tick before)
    let virtuals: Vec<_> = frame.virtuals().map(|v| v.robot_state()).collect();
    let scans: Vec<_> = frame.scans().copied().collect();
    let mut group = c.benchmark_group("step");
    group.bench_function("world (plant of every robot, scans)", |b| {
        b.iter_batched_ref(
            || (world.clone(), Outputs::default()),
            |(w, out)| Inputs::of(black_box(&commands), |inputs| w.step(k, inputs, out)),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("leader (IOL + CTC)", |b| {
        b.iter_batched_ref(
            || leader.clone(),
            |l| l.command(k, black_box(&states[0])),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("virtual (SBC + CTC + dynamics)", |b| {
        b.iter_batched_ref(
            || rv.clone(),
            |v| v.advance(k, black_box(&states[0])),
            BatchSize::SmallInput,
        )
    });
    group.bench_function("follower (planner + IOL + CTC)", |b| {
        b.iter_batched_ref(
            || rf.clone(),
            |f| {
                f.command(
                    k,
                    black_box(&states[1]),
                    black_box(&virtuals[0]),
                    black_box(&scans[0]),
                )
            },
            BatchSize::SmallInput,
        )
    });
    group.bench_function("whole tick in process (every participant)", |b| {
        b.iter_batched_ref(|| at_k.clone(), |r| r.step(), BatchSize::SmallInput)
    });
    group.finish();

    let mut group = c.benchmark_group("snapshot encode");
    group.bench_function("world", |b| b.iter(|| encode(black_box(world.state()))));
    group.bench_function("leader", |b| b.iter(|| encode(black_box(leader.state()))));
    group.bench_function("virtual", |b| b.iter(|| encode(black_box(rv.state()))));
    group.bench_function("follower", |b| b.iter(|| encode(black_box(rf.state()))));
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
