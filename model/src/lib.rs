//! # civs-model — the DQN's model tooling
//!
//! The paper's Q-network (Aoki, Higuchi, Altintas, IEEE IV 2020) on the host, in the firmware's
//! layouts: a float model with seeded random initialisation and a plain reference forward pass
//! ([`network`]), random valid input states ([`state`]), post-training int8 quantisation in the
//! firmware's convention ([`mod@quantize`]), the writer of the firmware's model blob ([`blob`])
//! and its bounded file reader ([`blob_file`]).
//!
//! The environment contract between the simulator and the learner is [`env`]; with the `train`
//! feature, [`train`] holds the Double-DQN trainer (burn) and the ONNX export, and with `verify`,
//! [`verify`] checks the firmware against tract-onnx, on the float ONNX and on the int8 network as
//! a quantised ONNX graph ([`qonnx`]).

pub mod blob;
pub mod blob_file;
pub mod env;
pub mod network;
#[cfg(feature = "verify")]
pub mod qonnx;
pub mod quantize;
pub mod state;
#[cfg(feature = "train")]
pub mod train;
#[cfg(feature = "verify")]
pub mod verify;
pub mod weights;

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
