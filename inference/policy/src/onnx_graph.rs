//! A small builder of ONNX graphs from weights, over the `onnx-protobuf` messages.
//!
//! The trainer exports every policy and adapter graph through it, and tests build fixtures with
//! it. It writes only standard ONNX operators (default domain), opset [`OPSET`].

use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::tensor_shape_proto::{Dimension, dimension};
use onnx_protobuf::type_proto::{self, Tensor};
use onnx_protobuf::{
    AttributeProto, GraphProto, Message, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto, attribute_proto::AttributeType,
};

/// Opset the builder targets (LayerNormalization needs 17).
pub const OPSET: i64 = 17;
/// ONNX IR version written into models (IR 8 goes with opset 17).
pub const IR_VERSION: i64 = 8;

/// One dimension of a graph input or output.
#[derive(Clone, Copy, Debug)]
pub enum Dim<'a> {
    /// A fixed size.
    Fixed(i64),
    /// A named, free size (for example the batch `B`).
    Named(&'a str),
}

/// A node attribute.
#[derive(Clone, Debug)]
pub enum Attr<'a> {
    /// Integer attribute.
    Int(&'a str, i64),
    /// Float attribute.
    Float(&'a str, f32),
    /// Integer list attribute.
    Ints(&'a str, Vec<i64>),
}

impl Attr<'_> {
    /// The attribute as the graph stores it.
    pub fn proto(&self) -> AttributeProto {
        let mut p = AttributeProto::new();
        match self {
            Attr::Int(name, v) => {
                p.name = (*name).to_owned();
                p.type_ = AttributeType::INT.into();
                p.i = *v;
            }
            Attr::Float(name, v) => {
                p.name = (*name).to_owned();
                p.type_ = AttributeType::FLOAT.into();
                p.f = *v;
            }
            Attr::Ints(name, v) => {
                p.name = (*name).to_owned();
                p.type_ = AttributeType::INTS.into();
                p.ints = v.clone();
            }
        }
        p
    }
}

/// A node of `op` (in `domain`, empty for the default one) named `name`, reading `inputs`,
/// making `outputs`, with `attrs`.
pub fn node(
    op: &str,
    domain: &str,
    name: String,
    inputs: Vec<String>,
    outputs: Vec<String>,
    attrs: &[Attr<'_>],
) -> NodeProto {
    let mut n = NodeProto::new();
    n.op_type = op.to_owned();
    n.domain = domain.to_owned();
    n.name = name;
    n.input = inputs;
    n.output = outputs;
    n.attribute = attrs.iter().map(Attr::proto).collect();
    n
}

/// A float initializer of shape `dims`.
pub fn float_tensor(name: String, dims: Vec<i64>, data: Vec<f32>) -> TensorProto {
    let mut t = TensorProto::new();
    t.name = name;
    t.dims = dims;
    t.data_type = DataType::FLOAT as i32;
    t.float_data = data;
    t
}

/// A one-dimensional int64 initializer (shapes, axes).
pub fn int64_tensor(name: String, data: Vec<i64>) -> TensorProto {
    let mut t = TensorProto::new();
    t.name = name;
    t.dims = vec![data.len() as i64];
    t.data_type = DataType::INT64 as i32;
    t.int64_data = data;
    t
}

/// Builds one ONNX graph; names of intermediate values are generated.
#[derive(Default)]
pub struct GraphBuilder {
    name: String,
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
    inputs: Vec<ValueInfoProto>,
    outputs: Vec<ValueInfoProto>,
    counter: usize,
}

pub(crate) fn value_info(name: &str, dims: &[Dim<'_>]) -> ValueInfoProto {
    let mut shape = TensorShapeProto::new();
    for d in dims {
        let mut dim = Dimension::new();
        dim.value = Some(match d {
            Dim::Fixed(v) => dimension::Value::DimValue(*v),
            Dim::Named(s) => dimension::Value::DimParam((*s).to_owned()),
        });
        shape.dim.push(dim);
    }
    let mut tensor = Tensor::new();
    tensor.elem_type = DataType::FLOAT as i32;
    tensor.shape = Some(shape).into();
    let mut tp = TypeProto::new();
    tp.value = Some(type_proto::Value::TensorType(tensor));
    let mut vi = ValueInfoProto::new();
    vi.name = name.to_owned();
    vi.type_ = Some(tp).into();
    vi
}

impl GraphBuilder {
    /// A builder for a graph called `name`.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            ..Self::default()
        }
    }

    /// Declares a float graph input.
    pub fn input(&mut self, name: &str, dims: &[Dim<'_>]) -> String {
        self.inputs.push(value_info(name, dims));
        name.to_owned()
    }

    /// Declares a float graph output, produced by the value `from` (an Identity node renames it).
    pub fn output(&mut self, name: &str, from: &str, dims: &[Dim<'_>]) {
        self.push_node("Identity", &[from], &[name], &[]);
        self.outputs.push(value_info(name, dims));
    }

    /// Adds a float initializer of the given shape; panics if the data does not fill the shape
    /// (a programming error in an exporter, never input-dependent).
    pub fn weight(&mut self, name: &str, dims: &[i64], data: &[f32]) -> String {
        let n: i64 = dims.iter().product();
        assert_eq!(
            n as usize,
            data.len(),
            "initializer {name}: shape {dims:?} needs {n} values"
        );
        let t = float_tensor(self.unique(name), dims.to_vec(), data.to_vec());
        let out = t.name.clone();
        self.initializers.push(t);
        out
    }

    /// Adds an int64 initializer (shapes, axes).
    pub fn ints(&mut self, name: &str, data: &[i64]) -> String {
        let t = int64_tensor(self.unique(name), data.to_vec());
        let out = t.name.clone();
        self.initializers.push(t);
        out
    }

    /// A float scalar initializer.
    pub fn scalar(&mut self, name: &str, v: f32) -> String {
        self.weight(name, &[], &[v])
    }

    fn unique(&mut self, base: &str) -> String {
        self.counter += 1;
        format!("{base}_{}", self.counter)
    }

    fn push_node(&mut self, op: &str, inputs: &[&str], outputs: &[&str], attrs: &[Attr<'_>]) {
        let n = node(
            op,
            "",
            format!("{op}_{}", self.nodes.len()),
            inputs.iter().map(|s| (*s).to_owned()).collect(),
            outputs.iter().map(|s| (*s).to_owned()).collect(),
            attrs,
        );
        self.nodes.push(n);
    }

    /// Adds a node with one output and returns the output's generated name.
    pub fn op(&mut self, op: &str, inputs: &[&str], attrs: &[Attr<'_>]) -> String {
        let out = self.unique(&op.to_lowercase());
        self.push_node(op, inputs, &[out.as_str()], attrs);
        out
    }

    /// `x · Wᵀ + b` for a PyTorch-layout weight `w[out][in]` (row-major `out × in`) and bias
    /// `b[out]`; `x` has any number of leading dimensions.
    pub fn linear(
        &mut self,
        name: &str,
        x: &str,
        w: &[f32],
        b: Option<&[f32]>,
        inp: usize,
        out: usize,
    ) -> String {
        assert_eq!(
            w.len(),
            inp * out,
            "linear {name}: weight must be {out}×{inp}"
        );
        let mut wt = vec![0.0f32; inp * out];
        for o in 0..out {
            for i in 0..inp {
                wt[i * out + o] = w[o * inp + i];
            }
        }
        let wname = self.weight(&format!("{name}.weight_t"), &[inp as i64, out as i64], &wt);
        let y = self.op("MatMul", &[x, &wname], &[]);
        match b {
            Some(b) => {
                let bname = self.weight(&format!("{name}.bias"), &[out as i64], b);
                self.op("Add", &[&y, &bname], &[])
            }
            None => y,
        }
    }

    /// The finished model, opset [`OPSET`], with the producer name set.
    pub fn finish(self) -> ModelProto {
        let mut g = GraphProto::new();
        g.name = self.name;
        g.node = self.nodes;
        g.initializer = self.initializers;
        g.input = self.inputs;
        g.output = self.outputs;
        let mut m = ModelProto::new();
        m.ir_version = IR_VERSION;
        m.producer_name = "flowcorrect-rs".to_owned();
        m.producer_version = env!("CARGO_PKG_VERSION").to_owned();
        let mut opset = OperatorSetIdProto::new();
        opset.domain = String::new();
        opset.version = OPSET;
        m.opset_import.push(opset);
        m.graph = Some(g).into();
        m
    }
}

/// Serialises a model to ONNX bytes.
pub fn to_bytes(model: &ModelProto) -> Vec<u8> {
    model
        .write_to_bytes()
        .expect("in-memory protobuf serialisation cannot fail")
}
