//! The weights of an ONNX model: its graph's initializer tensors, decoded by prost from the few
//! fields of ONNX's protobuf schema (`onnx.proto`) that hold them. Everything else in the file
//! (the graph's nodes, its metadata) is skipped unread.

use std::collections::HashMap;

/// `ModelProto`: only its graph.
#[derive(Clone, PartialEq, prost::Message)]
struct ModelProto {
    #[prost(message, optional, tag = "7")]
    graph: Option<GraphProto>,
}

/// `GraphProto`: only its initializers.
#[derive(Clone, PartialEq, prost::Message)]
struct GraphProto {
    #[prost(message, repeated, tag = "5")]
    initializer: Vec<TensorProto>,
}

/// `TensorProto`: a float tensor's shape and values, held either as `float_data` or as
/// little-endian `raw_data`.
#[derive(Clone, PartialEq, prost::Message)]
struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    data_type: i32,
    #[prost(float, repeated, tag = "4")]
    float_data: Vec<f32>,
    #[prost(string, tag = "8")]
    name: String,
    #[prost(bytes = "vec", tag = "9")]
    raw_data: Vec<u8>,
    #[prost(int32, tag = "14")]
    data_location: i32,
}

/// `TensorProto.DataType.FLOAT`.
const FLOAT: i32 = 1;
/// `TensorProto.DataLocation.EXTERNAL`: the values are in another file.
const EXTERNAL: i32 = 1;

/// A float tensor, row-major.
pub struct Tensor {
    pub dims: Vec<usize>,
    pub data: Vec<f32>,
}

/// The model's float initializers by name; tensors of other types are left out.
pub fn initializers(model: &[u8]) -> Result<HashMap<String, Tensor>, String> {
    let model = <ModelProto as prost::Message>::decode(model)
        .map_err(|e| format!("not an ONNX model ({e})"))?;
    let mut tensors = HashMap::new();
    for t in model.graph.map(|g| g.initializer).unwrap_or_default() {
        if t.data_type != FLOAT {
            continue;
        }
        if t.data_location == EXTERNAL {
            return Err(format!("{}: its values are in an external file", t.name));
        }
        let dims: Vec<usize> = t.dims.iter().map(|&d| d.max(0) as usize).collect();
        let data: Vec<f32> = if t.raw_data.is_empty() {
            t.float_data
        } else {
            t.raw_data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        };
        if data.len() != dims.iter().product::<usize>() {
            return Err(format!(
                "{}: {} values for a {dims:?} tensor",
                t.name,
                data.len()
            ));
        }
        tensors.insert(t.name, Tensor { dims, data });
    }
    Ok(tensors)
}
