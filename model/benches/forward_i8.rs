//! Host timing of the firmware's forward passes on a random-weight blob (tests and bring-up
//! only). `cargo bench -p civs-model --bench forward_i8`.
//!
//! The int8 pass runs with each kernel set in the same process, so their ratio is measured in
//! one run: `reference` (one plain dot product per output, the kernels before `int8_wide`),
//! `wide` (the host's, what `forward_i8` runs here: the scatter kernels of `PackedPlan` on
//! weights prepared into the arena) and `packed_pairs` (the Cortex-M4F's,
//! compiled for the host), and `PackedPlan::forward_i8` (the simulator's: weights prepared once,
//! every layer scattered from its nonzero inputs). Two states: a random one (every cell a uniformly drawn category, the
//! densest input) and a sparse one like the simulator's (80 % of cells Empty, three other
//! categories, the oldest three ticks missing).

use civs_firmware::config::{CELLS, INPUT_LEN, WINDOW};
use civs_firmware::qnet::{Arena, Int8Kernel, PackedPlan, Plan};
use civs_model::state::{input_index, random_state};
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sparse_state(rng: &mut ChaCha8Rng) -> [f32; INPUT_LEN] {
    let mut state = [0.0f32; INPUT_LEN];
    for tick in 3..WINDOW {
        for cell in 0..CELLS {
            let category = if rng.gen_bool(0.8) {
                0
            } else {
                rng.gen_range(1..=3)
            };
            state[input_index(category, tick, cell)] = 1.0;
            state[input_index(13, tick, cell)] = 0.5;
        }
    }
    state
}

fn forward(c: &mut Criterion) {
    let blob = civs_model::random_blob(1, 64, true).expect("random blob");
    let plan = Plan::from_blob(&blob).expect("valid blob");
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let states = [
        ("random", random_state(&mut rng)),
        ("sparse", sparse_state(&mut rng)),
    ];
    let mut arena = Arena::new();
    let kernels = [
        ("reference", Int8Kernel::Reference),
        ("wide", Int8Kernel::Wide),
        ("packed_pairs", Int8Kernel::PackedPairs),
    ];
    for (state_name, state) in &states {
        for (kernel_name, kernel) in kernels {
            c.bench_function(&format!("forward_i8/{kernel_name}/{state_name}"), |b| {
                b.iter(|| plan.forward_i8_with(kernel, black_box(state), &mut arena))
            });
        }
    }
    let packed = Box::new(PackedPlan::new(plan));
    for (state_name, state) in &states {
        c.bench_function(&format!("forward_i8/packed_plan/{state_name}"), |b| {
            b.iter(|| packed.forward_i8(black_box(state)))
        });
    }
    c.bench_function("forward_f32", |b| {
        b.iter(|| plan.forward_f32(black_box(&states[0].1), &mut arena))
    });
    c.bench_function("from_blob (int8 + f32, CRC and checks)", |b| {
        b.iter(|| Plan::from_blob(black_box(&blob)).is_ok())
    });
}

criterion_group!(benches, forward);
criterion_main!(benches);
