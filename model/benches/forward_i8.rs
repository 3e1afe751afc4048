//! Host timing of the firmware's forward passes on a random-weight blob (tests and bring-up
//! only). `cargo bench -p civs-model --bench forward_i8`.

use civs_firmware::qnet::{Arena, Plan};
use civs_model::state::random_state;
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn forward(c: &mut Criterion) {
    let blob = civs_model::random_blob(1, 64, true).expect("random blob");
    let plan = Plan::from_blob(&blob).expect("valid blob");
    let state = random_state(&mut ChaCha8Rng::seed_from_u64(2));
    let mut arena = Arena::new();
    c.bench_function("forward_i8", |b| {
        b.iter(|| plan.forward_i8(black_box(&state), &mut arena))
    });
    c.bench_function("forward_f32", |b| {
        b.iter(|| plan.forward_f32(black_box(&state), &mut arena))
    });
    c.bench_function("from_blob (int8 + f32, CRC and checks)", |b| {
        b.iter(|| Plan::from_blob(black_box(&blob)).is_ok())
    });
}

criterion_group!(benches, forward);
criterion_main!(benches);
