//! Every int8 kernel ([`Int8Kernel`], and the host's [`PackedPlan`]) gives the reference kernel's
//! bits: on the recorded states of `model/artifacts/calibration.states`, on random states, on
//! sparse states like the simulator's (mostly empty planes, missing history rows), and on a blob
//! whose weights and activations sit at the bounds the packed kernel's split relies on.

use civs_firmware::config::{CELLS, INPUT_LEN, WINDOW};
use civs_firmware::qnet::format;
use civs_firmware::qnet::{Arena, Int8Kernel, PackedPlan, Plan};
use civs_model::blob::seal_crc;
use civs_model::state::{input_index, random_states};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const FAST: [Int8Kernel; 2] = [Int8Kernel::PackedPairs, Int8Kernel::Wide];

fn assert_kernels_agree(plan: &Plan<'_>, states: &[[f32; INPUT_LEN]]) {
    let mut arena = Box::new(Arena::new());
    let packed = Box::new(PackedPlan::new(*plan));
    for (i, state) in states.iter().enumerate() {
        let reference = plan.forward_i8_with(Int8Kernel::Reference, state, &mut arena);
        for kernel in FAST {
            let fast = plan.forward_i8_with(kernel, state, &mut arena);
            assert_eq!(fast, reference, "state {i}, {kernel:?}");
        }
        assert_eq!(plan.forward_i8(state, &mut arena), reference, "state {i}");
        assert_eq!(packed.forward_i8(state), reference, "state {i}, PackedPlan");
    }
}

#[test]
fn kernels_agree_on_the_shipped_model_and_its_recorded_states() {
    let artifacts = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("artifacts");
    let blob = std::fs::read(artifacts.join("model.blob")).expect("model.blob");
    let plan = Plan::from_blob(&blob).expect("the shipped blob loads");
    let bytes = std::fs::read(artifacts.join("calibration.states")).expect("calibration.states");
    let states: Vec<[f32; INPUT_LEN]> = civs_model::state::compact_states(&bytes)
        .expect("whole states")
        .iter()
        .map(|compact| {
            let window = civs_firmware::window::StateWindow::from_compact(compact).expect("valid");
            let mut input = [0.0; INPUT_LEN];
            window.write_input(&mut input);
            input
        })
        .collect();
    assert!(!states.is_empty());
    assert_kernels_agree(&plan, &states);
}

/// `PackedPlan::forward_window` (what the simulator's drl vehicles run) reads the window's rows
/// instead of the tensor: the reference kernels' bits on the tensor the window writes, for the
/// recorded windows (some with missing rows) and for windows with every tick missing but one.
#[test]
fn the_window_path_gives_the_reference_bits() {
    let artifacts = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("artifacts");
    let blob = std::fs::read(artifacts.join("model.blob")).expect("model.blob");
    let bytes = std::fs::read(artifacts.join("calibration.states")).expect("calibration.states");
    let mut windows: Vec<civs_firmware::window::CompactState> = Vec::new();
    for compact in civs_model::state::compact_states(&bytes).expect("whole states") {
        windows.push(compact);
        // Only the newest tick kept: nine missing rows.
        let mut newest = [0u8; civs_firmware::window::COMPACT_LEN];
        let row = civs_firmware::window::COMPACT_ROW;
        newest[(WINDOW - 1) * row..].copy_from_slice(&compact[(WINDOW - 1) * row..]);
        windows.push(newest);
    }
    let random = civs_model::random_blob(61, 32, false).unwrap();
    for blob in [&blob[..], &random[..]] {
        let plan = Plan::from_blob(blob).unwrap();
        let packed = Box::new(PackedPlan::new(plan));
        let mut arena = Box::new(Arena::new());
        for (i, compact) in windows.iter().enumerate() {
            let window = civs_firmware::window::StateWindow::from_compact(compact).expect("valid");
            let mut input = [0.0; INPUT_LEN];
            window.write_input(&mut input);
            let reference = plan.forward_i8_with(Int8Kernel::Reference, &input, &mut arena);
            assert_eq!(packed.forward_window(&window), reference, "window {i}");
        }
    }
}

/// A state as the simulator builds them: most cells Empty (plane 0), a few of `categories`
/// other planes, the first `missing` ticks all zero, one load level.
fn sparse_state(rng: &mut ChaCha8Rng, categories: usize, missing: usize) -> [f32; INPUT_LEN] {
    let mut state = [0.0f32; INPUT_LEN];
    let load = f32::from(rng.gen_range(0u8..=4)) / 4.0;
    for tick in missing..WINDOW {
        for cell in 0..CELLS {
            let category = if rng.gen_bool(0.8) {
                0
            } else {
                rng.gen_range(1..=categories)
            };
            state[input_index(category, tick, cell)] = 1.0;
            state[input_index(13, tick, cell)] = load;
        }
    }
    state
}

#[test]
fn kernels_agree_on_random_and_sparse_states() {
    let blob = civs_model::random_blob(61, 32, false).unwrap();
    let plan = Plan::from_blob(&blob).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(62);
    let mut states = random_states(&mut rng, 8);
    for (categories, missing) in [(1, 0), (3, 0), (3, 4), (12, 9), (2, 10)] {
        states.push(sparse_state(&mut rng, categories, missing));
    }
    // All zeros (every window row missing) and all ones: every block zero, or none.
    states.push([0.0; INPUT_LEN]);
    states.push([1.0; INPUT_LEN]);
    // Values in [0, 1] other than the window's levels: more distinct conv1 inputs than the
    // sum-of-weights path takes, and rows that need quantising.
    states.push(std::array::from_fn(|_| rng.gen_range(0.0f32..=1.0)));
    states.push(std::array::from_fn(|i| {
        [0.0, 0.2, 0.4, 0.6, 0.8, 1.0][i % 6]
    }));
    assert_kernels_agree(&plan, &states);
}

/// One arena used by two plans in turn: the weights `Wide` prepared for one are never used for
/// the other (each pass matches that plan's reference pass).
#[test]
fn one_arena_follows_the_plan_it_is_given() {
    let blobs = [61, 71].map(|seed| civs_model::random_blob(seed, 32, false).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(63);
    let states = random_states(&mut rng, 3);
    let mut arena = Box::new(Arena::new());
    for round in 0..3 {
        for blob in &blobs {
            // A new validation of the same bytes each round, too.
            let plan = Plan::from_blob(blob).unwrap();
            for (i, state) in states.iter().enumerate() {
                let reference = plan.forward_i8_with(Int8Kernel::Reference, state, &mut arena);
                let wide = plan.forward_i8_with(Int8Kernel::Wide, state, &mut arena);
                assert_eq!(wide, reference, "round {round}, state {i}");
            }
        }
    }
}

#[test]
fn kernels_agree_with_weights_and_activations_at_their_bounds() {
    // Every int8 weight −128 or 127 and the input zero point −128 with inputs quantised to 127:
    // |x − z| = 255 and |w| = 128 at every tap, the largest products the packed split allows.
    let mut blob = civs_model::random_blob(71, 16, false).unwrap();
    let input_zero = format::OFF_ACTIVATIONS + 4;
    blob[input_zero..input_zero + 4].copy_from_slice(&(-128i32).to_le_bytes());
    for (layer, spans) in format::INT8.iter().enumerate() {
        let weights = &mut blob[spans.weights.offset..spans.weights.end()];
        for (i, w) in weights.iter_mut().enumerate() {
            *w = if (i / 7 + layer) % 3 == 0 { 127 } else { 0x80 };
        }
    }
    seal_crc(&mut blob);
    let plan = Plan::from_blob(&blob).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(72);
    let mut states: Vec<[f32; INPUT_LEN]> = vec![[1.0; INPUT_LEN], [-1.0; INPUT_LEN]];
    // 2.0 saturates the quantiser at 127 (x − z = 255), 0.0 gives −128 (x − z = 0).
    states.push(core::array::from_fn(|i| if i % 3 == 0 { 2.0 } else { 0.0 }));
    states.extend(random_states(&mut rng, 4));
    assert_kernels_agree(&plan, &states);
}

/// Window rows as the simulator builds them (one category per cell, one load level per tick),
/// on conv1 weights at their bounds: the row-by-row conv1 of the host's scatter pass
/// (`firmware/src/qnet/conv1_rows.rs`) sums Empty's weights per row and the other categories'
/// differences from them in 16-bit lanes, and the load plane's row sums per distinct level.
/// Here Empty's weights are −128 and every other category's 127 (differences of 255), the load
/// plane's ±128/127, the input zero point −128; the states put every cell in a category other
/// than Empty, all in one category, all Empty, the four load levels and a fifth value (a row
/// the per-tap path takes), and rows that break the structure (a cell with no category, a cell
/// with two).
#[test]
fn kernels_agree_on_window_rows_with_conv1_weights_at_their_bounds() {
    use civs_firmware::config::CATEGORIES;
    use civs_firmware::qnet::arch::CONV1;
    let mut blob = civs_model::random_blob(81, 16, false).unwrap();
    let input_zero = format::OFF_ACTIVATIONS + 4;
    blob[input_zero..input_zero + 4].copy_from_slice(&(-128i32).to_le_bytes());
    let spans = &format::INT8[0];
    let taps = CONV1.taps();
    let per_plane = CONV1.kernel_h * CONV1.kernel_w;
    for (i, w) in blob[spans.weights.offset..spans.weights.end()]
        .iter_mut()
        .enumerate()
    {
        let (o, plane) = (i / taps, (i % taps) / per_plane);
        *w = match plane {
            0 => 0x80,
            CATEGORIES if o % 2 == 0 => 0x80,
            _ => 127,
        };
    }
    seal_crc(&mut blob);
    let plan = Plan::from_blob(&blob).unwrap();

    let window = |category: &dyn Fn(usize, usize) -> usize, load: &dyn Fn(usize) -> f32| {
        let mut state = [0.0f32; INPUT_LEN];
        for tick in 0..WINDOW {
            for cell in 0..CELLS {
                state[input_index(category(tick, cell), tick, cell)] = 1.0;
                state[input_index(CATEGORIES, tick, cell)] = load(tick);
            }
        }
        state
    };
    let levels = |tick: usize| [0.25, 0.5, 0.75, 1.0][tick % 4];
    let mut states = vec![
        window(&|t, c| 1 + (t + c) % 12, &|_| 1.0),
        window(&|_, _| 12, &|_| 1.0),
        window(&|_, _| 0, &|_| 1.0),
        window(&|t, c| (t * 7 + c) % 13, &levels),
        window(&|t, c| 1 + (t * 3 + c) % 12, &|t| {
            [0.25, 0.5, 0.75, 1.0, 0.6][t % 5]
        }),
    ];
    let mut broken = window(&|t, c| (t + c) % 13, &levels);
    broken[input_index(7, 3, 4)] = 0.0; // tick 3, cell 4 (category (3 + 4) % 13): none left
    broken[input_index(12, 6, 2)] = 1.0; // tick 6, cell 2: a second one
    states.push(broken);
    assert_kernels_agree(&plan, &states);
}
