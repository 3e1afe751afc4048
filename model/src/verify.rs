//! `civs verify`: the firmware computes what was trained.
//!
//! On states recorded in simulation (not random tensors), tract-onnx runs the trained float ONNX
//! and the firmware runs the model blob:
//! - the firmware's **f32** path must match tract to float rounding: every Q-value within
//!   [`F32_BOUND`] of tract's, relative to the largest |Q| of the state (both sum the same
//!   products in different orders; f32 has 24 bits, and a 3,072-tap sum loses a few);
//! - the firmware's **int8** path must take tract's decision on at least [`MIN_AGREEMENT`] of the
//!   states; the Q-value error (max and mean) is reported relative to the Q range over all states.

use std::path::Path;

use anyhow::Context;
use civs_firmware::config::{CELLS, INPUT_LEN, PLANES, WINDOW};
use civs_firmware::qnet::{Arena, Plan};
use serde::Serialize;
use tract_onnx::prelude::*;

/// The f32 path's bound: |Q_fw − Q_tract| ≤ 1e-4 · max(1, |Q| of the state).
pub const F32_BOUND: f64 = 1e-4;
/// The int8 path's least decision agreement with tract.
pub const MIN_AGREEMENT: f64 = 0.99;

/// The checks' figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Report {
    /// States checked.
    pub states: usize,
    /// tract version.
    pub tract: String,
    /// Largest |Q_f32 − Q_tract| relative to max(1, |Q|) of its state.
    pub f32_max_rel_error: f64,
    /// Largest absolute difference.
    pub f32_max_abs_error: f64,
    /// States where the f32 path decides as tract.
    pub f32_agreement: f64,
    /// States where the int8 path decides as tract.
    pub int8_agreement: f64,
    /// Largest |Q_int8 − Q_tract| over the Q range (max − min of tract's Q over all states).
    pub int8_max_rel_error: f64,
    /// Mean of the same.
    pub int8_mean_rel_error: f64,
    /// tract's Q range.
    pub q_range: f64,
    /// Share of states tract decides Transmit.
    pub transmit_share: f64,
}

impl Report {
    /// Whether every bound holds.
    pub fn passes(&self) -> bool {
        self.states > 0
            && self.f32_max_rel_error <= F32_BOUND
            && self.int8_agreement >= MIN_AGREEMENT
    }
}

/// A runnable float ONNX model with input `[1, 14, 10, 15]`.
pub type Runnable = std::sync::Arc<TypedRunnableModel>;

/// Load `onnx` with tract.
pub fn load(onnx: &Path) -> anyhow::Result<Runnable> {
    tract_onnx::onnx()
        .model_for_path(onnx)
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(|e| anyhow::anyhow!("tract cannot load {}: {e:?}", onnx.display()))
}

/// The two values of the first output of `model` (`what` names the graph in errors) for one state.
fn first_output<T: Datum + Copy>(
    model: &Runnable,
    state: &[f32; INPUT_LEN],
    what: &str,
) -> anyhow::Result<[T; 2]> {
    let input = tract_ndarray::Array4::from_shape_vec((1, PLANES, WINDOW, CELLS), state.to_vec())
        .context("state shape")?;
    let out = model
        .run(tvec!(Tensor::from(input).into()))
        .map_err(|e| anyhow::anyhow!("tract failed on {what}: {e:?}"))?;
    let first = out
        .first()
        .with_context(|| format!("{what} has no output"))?;
    let view = first
        .to_plain_array_view::<T>()
        .map_err(|e| anyhow::anyhow!("{what}'s output is not {:?}: {e:?}", T::datum_type()))?;
    let v: Vec<T> = view.iter().copied().collect();
    anyhow::ensure!(
        v.len() == 2,
        "{what}'s output has {} values, not 2",
        v.len()
    );
    Ok([v[0], v[1]])
}

/// tract's Q-values of one state.
pub fn tract_q(model: &Runnable, state: &[f32; INPUT_LEN]) -> anyhow::Result<[f32; 2]> {
    first_output(model, state, "the ONNX model")
}

/// Run the checks of the module docs on `states`.
pub fn verify(onnx: &Path, blob: &[u8], states: &[[f32; INPUT_LEN]]) -> anyhow::Result<Report> {
    let model = load(onnx)?;
    let plan =
        Plan::from_blob(blob).map_err(|e| anyhow::anyhow!("the firmware refuses the blob: {e}"))?;
    anyhow::ensure!(
        plan.has_float(),
        "the blob has no f32 section: write it with its float weights"
    );
    let mut arena = Arena::new();
    let mut tract_all = Vec::with_capacity(states.len());
    let mut int8_all = Vec::with_capacity(states.len());
    let mut r = Report {
        states: states.len(),
        tract: "0.23.10".into(),
        ..Report::default()
    };
    let (mut f32_agree, mut int8_agree, mut transmit) = (0usize, 0usize, 0usize);
    let decide = |q: [f32; 2]| q[0] > q[1];
    for state in states {
        let t = tract_q(&model, state)?;
        let f = plan
            .forward_f32(state, &mut arena)
            .map_err(|e| anyhow::anyhow!("firmware f32 path: {e}"))?;
        let i = plan.forward_i8(state, &mut arena);
        let scale = f64::from(t[0].abs().max(t[1].abs()).max(1.0));
        for k in 0..2 {
            let abs = f64::from((f[k] - t[k]).abs());
            r.f32_max_abs_error = r.f32_max_abs_error.max(abs);
            r.f32_max_rel_error = r.f32_max_rel_error.max(abs / scale);
        }
        // The firmware decides on its raw accumulators; a tie is Discard, as `decide` reads it.
        let int8_transmit = i.raw[0] > i.raw[1];
        f32_agree += usize::from(decide(f) == decide(t));
        int8_agree += usize::from(int8_transmit == decide(t));
        transmit += usize::from(decide(t));
        tract_all.push(t);
        int8_all.push(i.q);
    }
    let n = states.len().max(1) as f64;
    r.f32_agreement = f32_agree as f64 / n;
    r.int8_agreement = int8_agree as f64 / n;
    r.transmit_share = transmit as f64 / n;
    let (lo, hi) = tract_all
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &q| {
            (lo.min(f64::from(q)), hi.max(f64::from(q)))
        });
    r.q_range = if hi > lo { hi - lo } else { 1.0 };
    let mut sum = 0.0;
    for (t, i) in tract_all.iter().zip(&int8_all) {
        for k in 0..2 {
            let e = f64::from((t[k] - i[k]).abs()) / r.q_range;
            r.int8_max_rel_error = r.int8_max_rel_error.max(e);
            sum += e;
        }
    }
    r.int8_mean_rel_error = sum / (2.0 * n);
    Ok(r)
}

/// The quantised-ONNX check's figures: tract running [`crate::qonnx`]'s graph of the blob
/// against the firmware's int8 path, on the same states.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct QuantisedReport {
    /// States checked.
    pub states: usize,
    /// States whose two int32 accumulators (fc2's `raw`) tract and the firmware agree on exactly.
    pub raw_exact: usize,
    /// Largest |raw_tract − raw_firmware| over all states and both actions, in fc2's
    /// accumulator steps (one step = `s₄ · s_w`).
    pub raw_max_abs_diff: i64,
    /// The same in units of the Q range of the firmware's Q-values over the states.
    pub q_max_rel_diff: f64,
    /// States where tract's integers decide as the firmware's.
    pub decision_agreement: f64,
}

/// The quantised graph's least share of states with exactly the firmware's integers. Not all:
/// the firmware rescales an accumulator by its integer multiplier and shift, ONNX by the real
/// ratio `s_in·s_w/s_out`; where a value falls within that difference of a rounding boundary one
/// activation comes out one step apart, and fc2 multiplies that step by one of its weights.
pub const MIN_EXACT: f64 = 0.995;

impl QuantisedReport {
    /// The bound `civs verify` enforces: the firmware's integers on at least [`MIN_EXACT`] of
    /// the states.
    pub fn passes(&self) -> bool {
        self.states > 0 && self.raw_exact as f64 >= MIN_EXACT * self.states as f64
    }
}

/// Load a quantised ONNX graph (bytes) with tract.
pub fn load_bytes(onnx: &[u8]) -> anyhow::Result<Runnable> {
    tract_onnx::onnx()
        .model_for_read(&mut &onnx[..])
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .map_err(|e| anyhow::anyhow!("tract cannot load the quantised ONNX: {e:?}"))
}

/// tract's `raw` accumulators of one state through the quantised graph.
pub fn tract_raw(model: &Runnable, state: &[f32; INPUT_LEN]) -> anyhow::Result<[i32; 2]> {
    first_output(model, state, "the quantised ONNX")
}

/// Run the quantised graph of `blob` through tract on `states` against the firmware's int8 path.
pub fn verify_quantised(
    blob: &[u8],
    states: &[[f32; INPUT_LEN]],
) -> anyhow::Result<QuantisedReport> {
    compare_quantised(&crate::qonnx::quantised_onnx(blob)?, blob, states)
}

/// tract running the quantised ONNX `graph` (bytes) against the firmware's int8 path on `blob`.
pub fn compare_quantised(
    graph: &[u8],
    blob: &[u8],
    states: &[[f32; INPUT_LEN]],
) -> anyhow::Result<QuantisedReport> {
    let model = load_bytes(graph)?;
    let plan =
        Plan::from_blob(blob).map_err(|e| anyhow::anyhow!("the firmware refuses the blob: {e}"))?;
    let mut arena = Arena::new();
    let mut r = QuantisedReport {
        states: states.len(),
        ..QuantisedReport::default()
    };
    let (mut agree, mut q_lo, mut q_hi, mut max_q_diff) =
        (0usize, f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
    for state in states {
        let fw = plan.forward_i8(state, &mut arena);
        let t = tract_raw(&model, state)?;
        r.raw_exact += usize::from(t == fw.raw);
        agree += usize::from((t[0] > t[1]) == (fw.raw[0] > fw.raw[1]));
        for (k, &tk) in t.iter().enumerate() {
            let d = (i64::from(tk) - i64::from(fw.raw[k])).abs();
            r.raw_max_abs_diff = r.raw_max_abs_diff.max(d);
            // One accumulator step in real units: q / raw (the same factor for both actions).
            if fw.raw[k] != 0 {
                let step = f64::from(fw.q[k]) / f64::from(fw.raw[k]);
                max_q_diff = max_q_diff.max(d as f64 * step.abs());
            }
            q_lo = q_lo.min(f64::from(fw.q[k]));
            q_hi = q_hi.max(f64::from(fw.q[k]));
        }
    }
    let range = if q_hi > q_lo { q_hi - q_lo } else { 1.0 };
    r.q_max_rel_diff = max_q_diff / range;
    r.decision_agreement = agree as f64 / states.len().max(1) as f64;
    Ok(r)
}
