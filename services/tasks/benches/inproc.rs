//! In-process run of the eight scenario: robot-steps per second (target ≥ 1,000,000 on the
//! 2-core machine, i.e. the 126 s, 5-robot scenario in well under 100 ms).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use formation_tasks::record::Recorder;
use formation_tasks::scenario::Scenario;
use std::path::Path;

fn eight(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/eight.toml");
    let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let robots = 1 + 2 * s.followers.len() as u64;
    let mut group = c.benchmark_group("inproc");
    group.sample_size(20);
    group.throughput(Throughput::Elements(s.ticks() * robots));
    group.bench_function("eight (robot-steps)", |b| {
        b.iter(|| {
            let mut rec = Recorder::new(&s, None).unwrap_or_else(|e| panic!("{e}"));
            formation_tasks::inproc::run(
                &s,
                0,
                &mut rec,
                &std::sync::atomic::AtomicBool::new(false),
                0,
                &mut |_, _| {},
            )
            .unwrap_or_else(|e| panic!("{e}"));
            rec.finish().unwrap_or_else(|e| panic!("{e}"))
        })
    });
    let s8 = s.with_followers(8).unwrap_or_else(|e| panic!("{e}"));
    group.throughput(Throughput::Elements(s8.ticks() * 17));
    group.bench_function("eight, 8 followers (robot-steps)", |b| {
        b.iter(|| {
            let mut rec = Recorder::new(&s8, None).unwrap_or_else(|e| panic!("{e}"));
            formation_tasks::inproc::run(
                &s8,
                0,
                &mut rec,
                &std::sync::atomic::AtomicBool::new(false),
                0,
                &mut |_, _| {},
            )
            .unwrap_or_else(|e| panic!("{e}"));
            rec.finish().unwrap_or_else(|e| panic!("{e}"))
        })
    });
    group.finish();
}

criterion_group!(benches, eight);
criterion_main!(benches);
