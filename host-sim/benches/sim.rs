//! Simulated seconds per wall second of the whole loop (traffic, sensing, protocol, channel,
//! metrics): town02, 200 connected vehicles, the periodic baseline — the figure of issue 3's
//! "Speed" (goal ≥ 50× real time on 2 cores). Run `cargo bench -p civs-sim --bench sim`;
//! criterion's throughput is in ticks per second: divide by 10 for simulated s per wall s.
//! `civs bench sim` measures a whole 160 s run and prints the machine.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

use civs_sim::config::RunConfig;
use civs_sim::sim::{build_world, ProtocolFactory, Simulation};

const TICKS: u64 = 50;

fn sim(c: &mut Criterion) {
    let config = RunConfig {
        duration: TICKS as f64 / 10.0,
        ..RunConfig::default()
    };
    let obu = civs_sim::sim::obu_config(&config);
    let mut group = c.benchmark_group("sim");
    group.sample_size(10);
    group.throughput(Throughput::Elements(TICKS));
    group.bench_function("town02_200_periodic_5s", |b| {
        b.iter_batched(
            || {
                let world = build_world(&config).expect("town02 builds");
                let factory =
                    ProtocolFactory::new(config.protocol, &config, obu, None).expect("periodic");
                (world, factory)
            },
            |(world, factory)| {
                let mut sim =
                    Simulation::new(&world.map, world.traffic, &config, factory).expect("sim");
                for _ in 0..TICKS {
                    sim.step().expect("tick");
                }
                sim.metrics().summary()
            },
            criterion::BatchSize::LargeInput,
        );
    });
    group.finish();
}

criterion_group!(benches, sim);
criterion_main!(benches);
