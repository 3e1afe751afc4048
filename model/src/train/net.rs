//! The paper's Q-network in burn (conv 32@8×8/2 → conv 64@4×4/2 → conv 64@3×3/1 → FC 512 → FC 2,
//! ReLU between), with the padding of `civs_firmware::qnet::arch`, and its weights to and from
//! the firmware's layouts ([`FloatModel`]).

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor, TensorData};
use civs_firmware::config::{CELLS, PLANES, WINDOW};
use civs_firmware::qnet::arch::{LayerKind, LAYERS};

use crate::network::{FloatLayer, FloatModel};

/// The Q-network: input `[batch, 14, 10, 15]` (planes × time × cells), output
/// `[batch, 2]` = `[Q(Transmit), Q(Discard)]`.
#[derive(Module, Debug)]
pub struct QNet {
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    fc1: Linear,
    fc2: Linear,
}

impl QNet {
    /// Freshly initialised (burn's default Kaiming-uniform initialisation) on `device`.
    pub fn new(device: &Device) -> Self {
        let conv = |i: usize| {
            let l = &LAYERS[i];
            let p = l.pad;
            Conv2dConfig::new([l.in_channels, l.out_channels], [l.kernel_h, l.kernel_w])
                .with_stride([l.stride, l.stride])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .init(device)
        };
        let dense = |i: usize| {
            LinearConfig::new(LAYERS[i].in_channels, LAYERS[i].out_channels).init(device)
        };
        QNet {
            conv1: conv(0),
            conv2: conv(1),
            conv3: conv(2),
            fc1: dense(3),
            fc2: dense(4),
        }
    }

    /// Q-values of a batch of states.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let x = burn::tensor::activation::relu(self.conv1.forward(x));
        let x = burn::tensor::activation::relu(self.conv2.forward(x));
        let x = burn::tensor::activation::relu(self.conv3.forward(x));
        let [batch, c, h, w] = x.dims();
        let x = x.reshape([batch, c * h * w]);
        let x = burn::tensor::activation::relu(self.fc1.forward(x));
        self.fc2.forward(x)
    }

    /// The weights in the firmware's layouts (OIHW; dense `[out][in]`, burn keeps `[in][out]`).
    pub fn to_float_model(&self) -> FloatModel {
        let conv = |c: &Conv2d| FloatLayer {
            weights: values(c.weight.val()),
            bias: c.bias.as_ref().map(|b| values(b.val())).unwrap_or_default(),
        };
        let dense = |l: &Linear| {
            let [inputs, outputs] = l.weight.val().dims();
            let w = values(l.weight.val());
            let mut weights = vec![0.0; inputs * outputs];
            for i in 0..inputs {
                for o in 0..outputs {
                    weights[o * inputs + i] = w[i * outputs + o];
                }
            }
            FloatLayer {
                weights,
                bias: l.bias.as_ref().map(|b| values(b.val())).unwrap_or_default(),
            }
        };
        FloatModel {
            layers: vec![
                conv(&self.conv1),
                conv(&self.conv2),
                conv(&self.conv3),
                dense(&self.fc1),
                dense(&self.fc2),
            ],
        }
    }

    /// A network holding `model`'s weights (checked against the architecture), on `device`.
    pub fn from_float_model(model: &FloatModel, device: &Device) -> anyhow::Result<Self> {
        anyhow::ensure!(
            model.layers.len() == LAYERS.len(),
            "a Q-network has {} layers, the weights hold {}",
            LAYERS.len(),
            model.layers.len()
        );
        let mut net = QNet::new(device);
        for (i, (layer, shape)) in model.layers.iter().zip(LAYERS.iter()).enumerate() {
            anyhow::ensure!(
                layer.weights.len() == shape.weight_len() && layer.bias.len() == shape.out_channels,
                "{}: {} weights and {} biases, the architecture has {} and {}",
                shape.name,
                layer.weights.len(),
                layer.bias.len(),
                shape.weight_len(),
                shape.out_channels
            );
            let bias = Param::from_tensor(Tensor::<1>::from_data(
                TensorData::new(layer.bias.clone(), [shape.out_channels]),
                device,
            ));
            match shape.kind {
                LayerKind::Conv => {
                    let dims = [
                        shape.out_channels,
                        shape.in_channels,
                        shape.kernel_h,
                        shape.kernel_w,
                    ];
                    let w = Param::from_tensor(Tensor::<4>::from_data(
                        TensorData::new(layer.weights.clone(), dims),
                        device,
                    ));
                    let conv = match i {
                        0 => &mut net.conv1,
                        1 => &mut net.conv2,
                        _ => &mut net.conv3,
                    };
                    conv.weight = w;
                    conv.bias = Some(bias);
                }
                LayerKind::Dense => {
                    let (inputs, outputs) = (shape.in_channels, shape.out_channels);
                    let mut t = vec![0.0; inputs * outputs];
                    for o in 0..outputs {
                        for i in 0..inputs {
                            t[i * outputs + o] = layer.weights[o * inputs + i];
                        }
                    }
                    let w = Param::from_tensor(Tensor::<2>::from_data(
                        TensorData::new(t, [inputs, outputs]),
                        device,
                    ));
                    let fc = if i == 3 { &mut net.fc1 } else { &mut net.fc2 };
                    fc.weight = w;
                    fc.bias = Some(bias);
                }
            }
        }
        Ok(net)
    }
}

/// A batch of input tensors (each `INPUT_LEN` long, the firmware's layout) as `[batch, 14, 10, 15]`.
pub fn batch_tensor(flat: Vec<f32>, batch: usize, device: &Device) -> Tensor<4> {
    Tensor::<4>::from_data(
        TensorData::new(flat, [batch, PLANES, WINDOW, CELLS]),
        device,
    )
}

/// A tensor's values, row-major.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("the Q-network's tensors are f32")
}
