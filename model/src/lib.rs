//! # civs-model — the DQN's model tooling
//!
//! The paper's Q-network (Aoki, Higuchi, Altintas, IEEE IV 2020) on the host, in the firmware's
//! layouts: a float model with seeded random initialisation and a plain reference forward pass
//! ([`network`]), random valid input states ([`state`]), post-training int8 quantisation in the
//! firmware's convention ([`mod@quantize`]) and the writer of the firmware's model blob ([`blob`]).
//!
//! Training (Double DQN), ONNX export and equivalence checks with tract come in later issues.

pub mod blob;
pub mod network;
pub mod quantize;
pub mod state;

pub use network::{FloatLayer, FloatModel};
pub use quantize::{quantize, QuantiseError, QuantizedLayer, QuantizedModel};

/// Build a blob from seeded **random** weights, calibrated on `calibration_states` random valid
/// states drawn from the same seed: for tests and bring-up only, never for results.
pub fn random_blob(
    seed: u64,
    calibration_states: usize,
    with_float: bool,
) -> Result<Vec<u8>, QuantiseError> {
    use rand::SeedableRng;
    let model = FloatModel::random(seed);
    // A different stream from the weights', so the states do not depend on the layer sizes.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_57A7_E5ED);
    let states = state::random_states(&mut rng, calibration_states);
    quantize(&model, &states)?.to_blob(with_float)
}
