//! The int8 network as a quantised ONNX graph, so that a second implementation (tract) can run
//! the very integers the firmware runs.
//!
//! Built from a model blob the firmware has validated, layer by layer as `qnet/FORMAT.md`
//! describes its arithmetic:
//!
//! | firmware | ONNX (opset 13) |
//! |---|---|
//! | input `q = round(x / s₀) + z₀` | `QuantizeLinear(state, s₀, z₀)` (int8) |
//! | conv1–conv3, fc1: `acc = bias + Σ w·(x − z_in)`, requantised with `M·2^−n` | `QLinearConv` with per-channel weight scales, int32 bias, `y_scale = s_out` (fc1 as a 1×1 `QLinearConv` over the flattened conv3 output) |
//! | the ReLU as the lower clamp at `z_out` | `DequantizeLinear → Relu → QuantizeLinear` at the same scale and zero point (exact on integers) |
//! | fc2: `raw = acc` (int32) | `ConvInteger` 1×1 plus the int32 bias: output `raw` |
//! | `q = raw · s₄ · s_w` | `Cast` to float, `Mul`: output `q` |
//!
//! Input `state`: f32 `[1, 14, 10, 15]` (planes × window × cells, the float ONNX's input).
//! Outputs: `raw` int32 `[1, 2]` and `q` f32 `[1, 2]`, both `[Transmit, Discard]`.
//!
//! Where the two can differ: the firmware rescales each accumulator by its integer multiplier
//! and shift (`M·2^−n`, rounded to nearest, ties away from zero), ONNX by the real ratio
//! `s_in·s_w/s_out`, which the loader allows to differ from `M·2^−n` by up to `2^−n`; a value
//! that lands within that of a rounding boundary can come out one step apart.

use civs_firmware::qnet::arch::{LayerKind, LayerShape, LAYERS, LAYER_COUNT};
use civs_firmware::qnet::format::{self, Span};
use civs_firmware::qnet::Plan;
use prost::Message;
use tract_onnx::pb::{
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto, type_proto,
    AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto,
};

/// The ONNX operator set the graph declares (per-axis `DequantizeLinear` needs 13).
pub const OPSET: i64 = 13;

fn span_bytes(blob: &[u8], span: Span) -> anyhow::Result<&[u8]> {
    blob.get(span.offset..span.end())
        .ok_or_else(|| anyhow::anyhow!("the blob is shorter than its int8 section"))
}

fn le_f32s(bytes: &[u8]) -> Vec<f32> {
    (bytes.chunks_exact(4))
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn le_i32s(bytes: &[u8]) -> Vec<i32> {
    (bytes.chunks_exact(4))
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn tensor(name: &str, dims: &[i64], data_type: DataType, raw: Vec<u8>) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: data_type as i32,
        raw_data: raw,
        ..TensorProto::default()
    }
}

fn f32_tensor(name: &str, dims: &[i64], values: &[f32]) -> TensorProto {
    let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    tensor(name, dims, DataType::Float, raw)
}

fn i32_tensor(name: &str, dims: &[i64], values: &[i32]) -> TensorProto {
    let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    tensor(name, dims, DataType::Int32, raw)
}

fn i8_tensor(name: &str, dims: &[i64], values: &[i8]) -> TensorProto {
    let raw = values.iter().map(|&v| v as u8).collect();
    tensor(name, dims, DataType::Int8, raw)
}

fn ints(name: &str, values: &[i64]) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Ints as i32,
        ints: values.to_vec(),
        ..AttributeProto::default()
    }
}

fn int(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i: value,
        ..AttributeProto::default()
    }
}

fn node(
    op: &str,
    name: &str,
    input: &[&str],
    output: &[&str],
    attribute: Vec<AttributeProto>,
) -> NodeProto {
    NodeProto {
        op_type: op.into(),
        name: name.into(),
        input: input.iter().map(|s| (*s).into()).collect(),
        output: output.iter().map(|s| (*s).into()).collect(),
        attribute,
        ..NodeProto::default()
    }
}

fn value_info(name: &str, elem: DataType, dims: &[i64]) -> ValueInfoProto {
    let dim = dims
        .iter()
        .map(|&d| tensor_shape_proto::Dimension {
            value: Some(tensor_shape_proto::dimension::Value::DimValue(d)),
            ..Default::default()
        })
        .collect();
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: elem as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn conv_attributes(shape: &LayerShape) -> Vec<AttributeProto> {
    let (kh, kw) = (shape.kernel_h as i64, shape.kernel_w as i64);
    let (s, p) = (shape.stride as i64, shape.pad as i64);
    vec![
        ints("kernel_shape", &[kh, kw]),
        ints("strides", &[s, s]),
        ints("pads", &[p, p, p, p]),
        int("group", 1),
    ]
}

/// The quantised ONNX graph (serialised `ModelProto`) of `blob`, which the firmware must accept.
pub fn quantised_onnx(blob: &[u8]) -> anyhow::Result<Vec<u8>> {
    let plan =
        Plan::from_blob(blob).map_err(|e| anyhow::anyhow!("the firmware refuses the blob: {e}"))?;
    let act = plan.header().activations;
    let mut init = Vec::new();
    let mut nodes = Vec::new();
    let scalar_q = |init: &mut Vec<TensorProto>, k: usize| {
        let q = act[k];
        init.push(f32_tensor(&format!("s{k}"), &[], &[q.scale]));
        // The loader checked −128 ≤ zero point ≤ 127.
        init.push(i8_tensor(&format!("z{k}"), &[], &[q.zero_point as i8]));
    };
    scalar_q(&mut init, 0);
    nodes.push(node(
        "QuantizeLinear",
        "quantise_input",
        &["state", "s0", "z0"],
        &["x0"],
        vec![],
    ));
    let mut x = "x0".to_string();
    for (index, shape) in LAYERS.iter().enumerate() {
        let sections = &format::INT8[index];
        let name = shape.name;
        let weights: Vec<i8> = span_bytes(blob, sections.weights)?
            .iter()
            .map(|&b| b as i8)
            .collect();
        let bias = le_i32s(span_bytes(blob, sections.bias)?);
        let weight_scale = le_f32s(span_bytes(blob, sections.weight_scale)?);
        let out = shape.out_channels as i64;
        let is_dense = shape.kind == LayerKind::Dense;
        if is_dense && index == LAYER_COUNT - 2 {
            // fc1 reads conv3's output flattened (C, H, W) as a 1×1 input of 384 channels.
            init.push(TensorProto {
                name: "flat_shape".into(),
                dims: vec![4],
                data_type: DataType::Int64 as i32,
                int64_data: vec![1, shape.in_channels as i64, 1, 1],
                ..TensorProto::default()
            });
            nodes.push(node(
                "Reshape",
                "flatten",
                &[&x, "flat_shape"],
                &["x_flat"],
                vec![],
            ));
            x = "x_flat".into();
        }
        let dims = [
            out,
            shape.in_channels as i64,
            shape.kernel_h as i64,
            shape.kernel_w as i64,
        ];
        init.push(i8_tensor(&format!("{name}_w"), &dims, &weights));
        init.push(f32_tensor(&format!("{name}_ws"), &[out], &weight_scale));
        init.push(i8_tensor(
            &format!("{name}_wz"),
            &[out],
            &vec![0; out as usize],
        ));
        if format::is_requantised(index) {
            // Layers 0–3: record index + 1 is their output's quantisation.
            scalar_q(&mut init, index + 1);
            init.push(i32_tensor(&format!("{name}_b"), &[out], &bias));
            let (s_in, z_in) = (format!("s{index}"), format!("z{index}"));
            let (s_out, z_out) = (format!("s{}", index + 1), format!("z{}", index + 1));
            let y = format!("{name}_q");
            nodes.push(node(
                "QLinearConv",
                name,
                &[
                    &x,
                    &s_in,
                    &z_in,
                    &format!("{name}_w"),
                    &format!("{name}_ws"),
                    &format!("{name}_wz"),
                    &s_out,
                    &z_out,
                    &format!("{name}_b"),
                ],
                &[&y],
                conv_attributes(shape),
            ));
            // The ReLU: the firmware clamps at z_out (real 0).
            let (real, relu, next) = (
                format!("{name}_real"),
                format!("{name}_relu"),
                format!("x{}", index + 1),
            );
            nodes.push(node(
                "DequantizeLinear",
                &format!("{name}_dq"),
                &[&y, &s_out, &z_out],
                &[&real],
                vec![],
            ));
            nodes.push(node(
                "Relu",
                &format!("{name}_relu"),
                &[&real],
                &[&relu],
                vec![],
            ));
            nodes.push(node(
                "QuantizeLinear",
                &format!("{name}_rq"),
                &[&relu, &s_out, &z_out],
                &[&next],
                vec![],
            ));
            x = next;
        } else {
            // fc2: the int32 accumulators, then their real values.
            let z_in = format!("z{index}");
            nodes.push(node(
                "ConvInteger",
                name,
                &[&x, &format!("{name}_w"), &z_in, &format!("{name}_wz")],
                &["fc2_acc"],
                conv_attributes(shape),
            ));
            init.push(i32_tensor("fc2_b", &[1, out, 1, 1], &bias));
            nodes.push(node(
                "Add",
                "fc2_bias",
                &["fc2_acc", "fc2_b"],
                &["fc2_raw4"],
                vec![],
            ));
            init.push(TensorProto {
                name: "out_shape".into(),
                dims: vec![2],
                data_type: DataType::Int64 as i32,
                int64_data: vec![1, out],
                ..TensorProto::default()
            });
            nodes.push(node(
                "Reshape",
                "fc2_flat",
                &["fc2_raw4", "out_shape"],
                &["raw"],
                vec![],
            ));
            nodes.push(node(
                "Cast",
                "fc2_cast",
                &["raw"],
                &["raw_f32"],
                vec![int("to", DataType::Float as i64)],
            ));
            let s_in = act[index].scale;
            let factors: Vec<f32> = weight_scale.iter().map(|&w| s_in * w).collect();
            init.push(f32_tensor("fc2_scale", &[1, out], &factors));
            nodes.push(node(
                "Mul",
                "fc2_dequantise",
                &["raw_f32", "fc2_scale"],
                &["q"],
                vec![],
            ));
        }
    }
    let input = value_info(
        "state",
        DataType::Float,
        &[
            1,
            civs_firmware::config::PLANES as i64,
            civs_firmware::config::WINDOW as i64,
            civs_firmware::config::CELLS as i64,
        ],
    );
    let graph = GraphProto {
        name: "civs_qnet_int8".into(),
        node: nodes,
        initializer: init,
        input: vec![input],
        output: vec![
            value_info("raw", DataType::Int32, &[1, 2]),
            value_info("q", DataType::Float, &[1, 2]),
        ],
        doc_string: "The firmware's int8 Q-network (civs-model qonnx): outputs raw int32 \
                     accumulators and Q = raw · scale, [Transmit, Discard]"
            .into(),
        ..GraphProto::default()
    };
    let model = ModelProto {
        ir_version: 7,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "civs-model".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(graph),
        ..ModelProto::default()
    };
    Ok(model.encode_to_vec())
}
