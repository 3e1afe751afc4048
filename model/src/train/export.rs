//! The trained float network as ONNX (burn-onnx's exporter).
//!
//! The graph: input `[1, 14, 10, 15]` float32 (planes × time × cells, the firmware's tensor
//! layout, `DESIGN.md` §3), `Conv, Relu, Conv, Relu, Conv, Relu, Reshape, MatMul, Add, Relu,
//! MatMul, Add`, output `[1, 2]` = `[Q(Transmit), Q(Discard)]`. burn names the tensors itself;
//! readers take the graph's only input and only output, whatever their names.

use std::path::Path;

use anyhow::Context;
use burn::module::Module;
use burn::tensor::Device;
use civs_firmware::config::INPUT_LEN;

use super::net::{batch_tensor, QNet};

/// Write `net` as ONNX to `path`.
pub fn export_onnx(net: &QNet, path: &Path) -> anyhow::Result<()> {
    let device = Device::flex();
    let net = net.clone().to_device(&device);
    let sample = batch_tensor(vec![0.0; INPUT_LEN], 1, &device);
    let model = burn_onnx::export::OnnxExporter::new()
        .export(&net, sample, |m: &QNet, x| m.forward(x))
        .map_err(|e| anyhow::anyhow!("ONNX export failed: {e:?}"))?;
    let bytes = model.as_bytes().to_vec();
    super::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))
}

/// Write the float network of `weights` (a `weights.bin` file's model) as ONNX to `path`: how a
/// checkpoint other than the last is shipped.
pub fn export_weights_onnx(weights: &crate::FloatModel, path: &Path) -> anyhow::Result<()> {
    let net = QNet::from_float_model(weights, &Device::flex())?;
    export_onnx(&net, path)
}
