//! The firmware's int8 forward pass against tract-onnx on the same float network and the same
//! states, in one process (issue 9; `DESIGN.md` §5: a speed claim is a ratio measured in one run).
//!
//! `cargo bench -p civs-model --features verify --bench tract` reads `model/artifacts/model.onnx`
//! (tract, optimised plan), `model/artifacts/model.blob` (the firmware) and the recorded states
//! of `model/artifacts/calibration.states`, then times, in alternating rounds over all states:
//! tract (one `run` per state, as `civs verify` calls it), the firmware's `Plan::forward_i8` (the
//! kernels a single OBU runs, one arena) and `PackedPlan::forward_i8` (the simulator's: weights
//! prepared once). It prints the median time per pass of each and the ratios to tract's.
//! `BENCH_ROUNDS` sets the rounds (default 15).

use std::path::Path;
use std::time::Instant;

use civs_firmware::config::INPUT_LEN;
use civs_firmware::policy::decide;
use civs_firmware::qnet::{Arena, PackedPlan, Plan};
use civs_firmware::window::StateWindow;
use civs_model::state::compact_states;
use civs_model::verify;

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; there are no other options.
    let artifacts = Path::new(env!("CARGO_MANIFEST_DIR")).join("artifacts");
    let blob = std::fs::read(artifacts.join("model.blob"))?;
    let plan = Plan::from_blob(&blob).map_err(|e| anyhow::anyhow!("model.blob: {e}"))?;
    let packed = Box::new(PackedPlan::new(plan));
    let tract = verify::load(&artifacts.join("model.onnx"))?;
    let bytes = std::fs::read(artifacts.join("calibration.states"))?;
    let states: Vec<[f32; INPUT_LEN]> = compact_states(&bytes)
        .map_err(|e| anyhow::anyhow!("calibration.states: {e}"))?
        .iter()
        .map(|compact| {
            let mut input = [0.0f32; INPUT_LEN];
            if let Ok(window) = StateWindow::from_compact(compact) {
                window.write_input(&mut input);
            }
            input
        })
        .collect();
    anyhow::ensure!(!states.is_empty(), "calibration.states holds no state");
    let rounds: usize = std::env::var("BENCH_ROUNDS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(15)
        .max(1);

    let mut arena = Box::new(Arena::new());
    // Same decisions from both firmware kernels, and how often tract agrees (a sanity check:
    // `civs verify` is the real one).
    let mut agree = 0;
    for state in &states {
        let a = plan.forward_i8(state, &mut arena);
        let b = packed.forward_i8(state);
        anyhow::ensure!(a == b, "the packed kernels differ from the firmware's");
        let [t, d] = verify::tract_q(&tract, state)?;
        agree += usize::from((t > d) == (decide(&a) == civs_firmware::policy::Action::Transmit));
    }

    // `BENCH_ONLY=tract`, `plan` or `packed` times that pass alone, for a profiler or `perf stat`.
    if let Ok(only) = std::env::var("BENCH_ONLY") {
        let clock = Instant::now();
        let mut sink = 0i64;
        for _ in 0..rounds {
            for state in &states {
                let state = std::hint::black_box(state);
                sink += match only.as_str() {
                    "tract" => {
                        let q = verify::tract_q(&tract, state)?;
                        i64::from(q[0] > q[1])
                    }
                    "plan" => i64::from(plan.forward_i8(state, &mut arena).raw[0]),
                    _ => i64::from(packed.forward_i8(state).raw[0]),
                };
            }
        }
        std::hint::black_box(sink);
        let per_pass = clock.elapsed().as_secs_f64() / (rounds * states.len()) as f64;
        println!("{only}: {:.1} µs per pass", per_pass * 1e6);
        return Ok(());
    }

    let (mut tract_s, mut plan_s, mut packed_s) = (Vec::new(), Vec::new(), Vec::new());
    let mut sink = 0i64;
    for _ in 0..rounds {
        let clock = Instant::now();
        for state in &states {
            let q = verify::tract_q(&tract, std::hint::black_box(state))?;
            sink += i64::from(q[0] > q[1]);
        }
        tract_s.push(clock.elapsed().as_secs_f64() / states.len() as f64);
        let clock = Instant::now();
        for state in &states {
            let q = plan.forward_i8(std::hint::black_box(state), &mut arena);
            sink += i64::from(q.raw[0]);
        }
        plan_s.push(clock.elapsed().as_secs_f64() / states.len() as f64);
        let clock = Instant::now();
        for state in &states {
            let q = packed.forward_i8(std::hint::black_box(state));
            sink += i64::from(q.raw[0]);
        }
        packed_s.push(clock.elapsed().as_secs_f64() / states.len() as f64);
    }
    std::hint::black_box(sink);
    let (t, p, k) = (median(tract_s), median(plan_s), median(packed_s));
    println!(
        "{} recorded states, {rounds} alternating rounds; tract takes the int8 path's decision on {agree} of them",
        states.len(),
    );
    println!(
        "tract-onnx (f32, optimised)      {:8.1} µs per pass",
        t * 1e6
    );
    println!(
        "firmware int8, Plan::forward_i8  {:8.1} µs per pass  ({:.2}× faster than tract)",
        p * 1e6,
        t / p
    );
    println!(
        "firmware int8, PackedPlan        {:8.1} µs per pass  ({:.2}× faster than tract)",
        k * 1e6,
        t / k
    );
    Ok(())
}
