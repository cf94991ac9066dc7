//! A small builder for ONNX graphs: nodes in the order they are added (which is topological,
//! since a node can only name values that already exist), float32 and int64 constants as
//! initializers, and float32 `[N, width]` inputs and outputs.

use crate::proto::{
    AttributeProto, Dimension, GraphProto, NodeProto, TensorProto, TensorShapeProto,
    TensorTypeProto, TypeProto, ValueInfoProto, ATTR_INT, FLOAT, INT64,
};

/// The symbolic batch dimension of every input and output.
pub const BATCH: &str = "N";

/// Nodes and constants of a graph under construction.
#[derive(Default)]
pub struct Graph {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
}

/// An `INT` attribute.
pub fn int_attr(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: Some(name.into()),
        i: Some(value),
        r#type: Some(ATTR_INT),
        ..AttributeProto::default()
    }
}

impl Graph {
    /// Adds a float32 constant `name` of shape `dims` (row-major values).
    pub fn constant_f32(&mut self, name: &str, dims: &[usize], values: &[f32]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), values.len(), "{name}");
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push_constant(name, dims, FLOAT, raw)
    }

    /// Adds an int64 constant `name` of shape `dims`.
    pub fn constant_i64(&mut self, name: &str, dims: &[usize], values: &[i64]) -> String {
        debug_assert_eq!(dims.iter().product::<usize>(), values.len(), "{name}");
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push_constant(name, dims, INT64, raw)
    }

    fn push_constant(&mut self, name: &str, dims: &[usize], ty: i32, raw: Vec<u8>) -> String {
        self.initializers.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: Some(ty),
            name: Some(name.into()),
            raw_data: Some(raw),
            doc_string: None,
        });
        name.into()
    }

    /// Adds a node `op(inputs) -> outputs` (ai.onnx domain) named after its first output.
    pub fn node_n(
        &mut self,
        op: &str,
        inputs: &[&str],
        outputs: &[&str],
        attributes: Vec<AttributeProto>,
    ) {
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: outputs.iter().map(|s| s.to_string()).collect(),
            name: Some(format!("{op}:{}", outputs[0])),
            op_type: Some(op.into()),
            attribute: attributes,
            doc_string: None,
            domain: Some(String::new()),
        });
    }

    /// Adds a node with one output and returns the output's name.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        output: &str,
        attributes: Vec<AttributeProto>,
    ) -> String {
        self.node_n(op, inputs, &[output], attributes);
        output.into()
    }

    /// The finished graph with float32 `[N, width]` inputs and outputs.
    pub fn finish(
        self,
        name: &str,
        doc: &str,
        inputs: &[(&str, usize, &str)],
        outputs: &[(&str, usize, &str)],
    ) -> GraphProto {
        let values = |list: &[(&str, usize, &str)]| {
            list.iter()
                .map(|&(name, width, doc)| batch_value(name, width, doc))
                .collect()
        };
        GraphProto {
            node: self.nodes,
            name: Some(name.into()),
            initializer: self.initializers,
            doc_string: Some(doc.into()),
            input: values(inputs),
            output: values(outputs),
        }
    }
}

/// A float32 value of shape `[N, width]`.
fn batch_value(name: &str, width: usize, doc: &str) -> ValueInfoProto {
    let dim = vec![
        Dimension {
            dim_value: None,
            dim_param: Some(BATCH.into()),
        },
        Dimension {
            dim_value: Some(width as i64),
            dim_param: None,
        },
    ];
    ValueInfoProto {
        name: Some(name.into()),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: Some(FLOAT),
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
        doc_string: Some(doc.into()),
    }
}
