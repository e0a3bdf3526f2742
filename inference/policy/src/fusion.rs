//! Fusions of the exported graphs that ONNX Runtime's own optimiser does not find: the
//! tanh-approximated GELU (nine elementwise nodes, plus the bias `Add` of the `MatMul` before
//! it) becomes one `com.microsoft.FastGelu`, and multi-head attention (the three bias `Add`s,
//! the head reshapes and transposes, the scaled score `MatMul`, `Softmax`, the weighted sum and
//! the merge of the heads: fourteen nodes) becomes one `com.microsoft.MultiHeadAttention`.
//!
//! At the policy's sizes (14 tokens of 64) a node costs about as much as the arithmetic inside
//! it, so fewer nodes is what makes a chunk faster; ONNX Runtime's level-2 optimiser matches
//! neither the GELU as the exporter writes it (`x·x·x`, not `Pow`) nor this attention. The
//! patterns are matched exactly, value by value (every constant checked, every intermediate
//! read by its own chain only); anything else is left as it is, so any package loads, fused
//! where it can be. The fused operators compute the same functions in another order of float
//! operations: results move by a few units in the last place (the runner's tests bound the
//! chunk's change), not bit for bit.

use anyhow::Context;
use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::{
    AttributeProto, GraphProto, Message, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
};
use std::collections::{HashMap, HashSet};

/// The domain of ONNX Runtime's contrib operators.
pub const CONTRIB_DOMAIN: &str = "com.microsoft";

/// How many of each pattern a graph had fused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FusionCount {
    /// GELUs now `FastGelu`.
    pub gelu: usize,
    /// Attentions now `MultiHeadAttention`.
    pub attention: usize,
}

/// A graph after [`fuse`].
#[derive(Clone, Debug)]
pub struct Fused {
    /// The model, serialised (the input's bytes when nothing fused).
    pub bytes: Vec<u8>,
    /// What was fused.
    pub count: FusionCount,
    /// Nodes before and after.
    pub nodes: (usize, usize),
}

/// Fuses every GELU and attention of the model in `bytes` (`what` names it in errors).
pub fn fuse(bytes: &[u8], what: &str) -> anyhow::Result<Fused> {
    let mut model = ModelProto::parse_from_bytes(bytes)
        .with_context(|| format!("{what}: not an ONNX model"))?;
    let graph = model
        .graph
        .as_mut()
        .with_context(|| format!("{what}: no graph"))?;
    let before = graph.node.len();
    let count = fuse_graph(graph);
    let after = graph.node.len();
    if count == FusionCount::default() {
        return Ok(Fused {
            bytes: bytes.to_vec(),
            count,
            nodes: (before, after),
        });
    }
    if !model
        .opset_import
        .iter()
        .any(|o| o.domain == CONTRIB_DOMAIN)
    {
        let mut o = OperatorSetIdProto::new();
        o.domain = CONTRIB_DOMAIN.to_owned();
        o.version = 1;
        model.opset_import.push(o);
    }
    Ok(Fused {
        bytes: crate::onnx_graph::to_bytes(&model),
        count,
        nodes: (before, after),
    })
}

/// One fused pattern: the nodes it replaces and the node (and initializer) replacing them, put
/// where the pattern's last node was.
struct Match {
    remove: Vec<usize>,
    at: usize,
    node: NodeProto,
    initializer: Option<TensorProto>,
}

fn fuse_graph(g: &mut GraphProto) -> FusionCount {
    let mut count = FusionCount::default();
    let matches: Vec<Match> = {
        let ix = Index::new(g);
        let mut claimed: HashSet<usize> = HashSet::new();
        let mut found = Vec::new();
        for i in 0..g.node.len() {
            let m = match g.node[i].op_type.as_str() {
                "Tanh" => ix.gelu(i),
                "Softmax" => ix.attention(i),
                _ => None,
            };
            let Some(m) = m else { continue };
            if m.remove.iter().any(|r| claimed.contains(r)) {
                continue;
            }
            claimed.extend(m.remove.iter().copied());
            if m.node.op_type == "FastGelu" {
                count.gelu += 1;
            } else {
                count.attention += 1;
            }
            found.push(m);
        }
        found
    };
    if matches.is_empty() {
        return count;
    }
    let removed: HashSet<usize> = matches.iter().flat_map(|m| m.remove.clone()).collect();
    let mut replacement: HashMap<usize, NodeProto> = HashMap::new();
    for m in matches {
        replacement.insert(m.at, m.node);
        g.initializer.extend(m.initializer);
    }
    let old = std::mem::take(&mut g.node);
    for (i, n) in old.into_iter().enumerate() {
        if let Some(r) = replacement.remove(&i) {
            g.node.push(r);
        } else if !removed.contains(&i) {
            g.node.push(n);
        }
    }
    let read: HashSet<String> = g.node.iter().flat_map(|n| n.input.clone()).collect();
    g.initializer.retain(|t| read.contains(&t.name));
    count
}

/// Who makes and who reads each value of a graph, and its constants.
struct Index<'g> {
    g: &'g GraphProto,
    producer: HashMap<&'g str, usize>,
    readers: HashMap<&'g str, Vec<usize>>,
    outputs: HashSet<&'g str>,
    inits: HashMap<&'g str, &'g TensorProto>,
}

/// `|a − b| ≤ 1e-6 · max(1, |b|)`.
fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1.0)
}

impl<'g> Index<'g> {
    fn new(g: &'g GraphProto) -> Self {
        let mut producer = HashMap::new();
        let mut readers: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, n) in g.node.iter().enumerate() {
            for o in &n.output {
                producer.insert(o.as_str(), i);
            }
            for input in &n.input {
                let r = readers.entry(input.as_str()).or_default();
                if r.last() != Some(&i) {
                    r.push(i);
                }
            }
        }
        Self {
            g,
            producer,
            readers,
            outputs: g.output.iter().map(|o| o.name.as_str()).collect(),
            inits: g.initializer.iter().map(|t| (t.name.as_str(), t)).collect(),
        }
    }

    /// The node making `value` if it is a default-domain `op`.
    fn made_by(&self, value: &str, op: &str) -> Option<(usize, &'g NodeProto)> {
        let &i = self.producer.get(value)?;
        let n = &self.g.node[i];
        (n.op_type == op && n.domain.is_empty()).then_some((i, n))
    }

    /// Whether `value` is read by the nodes in `by` only, and is not a graph output.
    fn read_only_by(&self, value: &str, by: &[usize]) -> bool {
        !self.outputs.contains(value)
            && self
                .readers
                .get(value)
                .is_some_and(|r| r.iter().all(|i| by.contains(i)))
    }

    /// The one node reading `value` (not a graph output), if it is a default-domain `op`.
    fn sole_reader(&self, value: &str, op: &str) -> Option<(usize, &'g NodeProto)> {
        if self.outputs.contains(value) {
            return None;
        }
        let r = self.readers.get(value)?;
        let &[i] = r.as_slice() else { return None };
        let n = &self.g.node[i];
        (n.op_type == op && n.domain.is_empty()).then_some((i, n))
    }

    /// A float initializer's values.
    fn floats(&self, value: &str) -> Option<Vec<f32>> {
        let t = self.inits.get(value)?;
        if t.data_type != DataType::FLOAT as i32 {
            return None;
        }
        if !t.float_data.is_empty() {
            return Some(t.float_data.clone());
        }
        (t.raw_data.len() % 4 == 0).then(|| {
            t.raw_data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        })
    }

    /// An int64 initializer's values.
    fn ints(&self, value: &str) -> Option<Vec<i64>> {
        let t = self.inits.get(value)?;
        if t.data_type != DataType::INT64 as i32 {
            return None;
        }
        if !t.int64_data.is_empty() {
            return Some(t.int64_data.clone());
        }
        (t.raw_data.len() % 8 == 0).then(|| {
            t.raw_data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes")))
                .collect()
        })
    }

    /// A float initializer of one value.
    fn scalar(&self, value: &str) -> Option<f32> {
        match self.floats(value)?.as_slice() {
            &[v] => Some(v),
            _ => None,
        }
    }

    /// A two-input node's input that is the scalar constant `c`, and the other input.
    fn with_scalar<'n>(&self, n: &'n NodeProto, c: f32) -> Option<&'n str> {
        let [a, b] = n.input.as_slice() else {
            return None;
        };
        if self.scalar(b).is_some_and(|v| close(v, c)) && !self.inits.contains_key(a.as_str()) {
            Some(a)
        } else if self.scalar(a).is_some_and(|v| close(v, c))
            && !self.inits.contains_key(b.as_str())
        {
            Some(b)
        } else {
            None
        }
    }

    /// `y = 0.5·x·(1 + tanh(0.7978846·(x + 0.044715·x·x·x)))` around the `Tanh` node `ti`, as
    /// [`crate::graphs::gelu_tanh_node`] writes it; with the `Add` of a bias before it folded in.
    fn gelu(&self, ti: usize) -> Option<Match> {
        let t = &self.g.node[ti];
        if !t.domain.is_empty() || t.input.len() != 1 {
            return None;
        }
        let (si, s) = self.made_by(&t.input[0], "Mul")?;
        let inner = self.with_scalar(s, 0.797_884_6)?;
        let (ii, inner_n) = self.made_by(inner, "Add")?;
        let [a, b] = inner_n.input.as_slice() else {
            return None;
        };
        // One input of the inner sum is 0.044715·x³ of the other, x.
        let cubic = |x: &str, kx3: &str| -> Option<[usize; 3]> {
            let (ki, k) = self.made_by(kx3, "Mul")?;
            let x3 = self.with_scalar(k, 0.044_715)?;
            let (ci, c) = self.made_by(x3, "Mul")?;
            let (qi, q) = self.made_by(c.input.first()?, "Mul")?;
            let ok = c.input.len() == 2 && c.input[1] == x && q.input.iter().all(|i| i == x);
            ok.then_some([ki, ci, qi])
        };
        let (x, [ki, ci, qi]) = match (cubic(a, b), cubic(b, a)) {
            (Some(c), _) => (a.as_str(), c),
            (None, Some(c)) => (b.as_str(), c),
            (None, None) => return None,
        };
        let (oi, onep) = self.sole_reader(&t.output[0], "Add")?;
        self.with_scalar(onep, 1.0)?;
        let (fi, fin) = self.sole_reader(&onep.output[0], "Mul")?;
        let [fa, fb] = fin.input.as_slice() else {
            return None;
        };
        let hx = if *fa == onep.output[0] { fb } else { fa };
        let (hi, h) = self.made_by(hx, "Mul")?;
        if self.with_scalar(h, 0.5)? != x {
            return None;
        }
        let mut remove = vec![ti, si, ii, ki, ci, qi, oi, fi, hi];
        let chain = [
            s.output[0].as_str(),
            inner,
            &self.g.node[ki].output[0],
            &self.g.node[ci].output[0],
            &self.g.node[qi].output[0],
            &t.output[0],
            &onep.output[0],
            hx,
        ];
        if !chain.iter().all(|v| self.read_only_by(v, &remove)) {
            return None;
        }
        let mut inputs = vec![x.to_owned()];
        if let Some((bias, mm, ai)) = self.bias_of(x)
            && self.read_only_by(x, &remove)
        {
            inputs = vec![mm.to_owned(), bias.to_owned()];
            remove.push(ai);
        }
        let mut node = NodeProto::new();
        node.op_type = "FastGelu".into();
        node.domain = CONTRIB_DOMAIN.into();
        node.name = format!("{}/FastGelu", fin.name);
        node.input = inputs;
        node.output = vec![fin.output[0].clone()];
        Some(Match {
            remove,
            at: fi,
            node,
            initializer: None,
        })
    }

    /// `value = Add(mm, bias)` with `mm = MatMul(·, W)`, `W` a constant `[in, out]` and `bias` a
    /// constant of `out` values: `(bias, mm, the Add's index)`.
    fn bias_of(&self, value: &str) -> Option<(&'g str, &'g str, usize)> {
        let (ai, add) = self.made_by(value, "Add")?;
        let [a, b] = add.input.as_slice() else {
            return None;
        };
        let (bias, mm) = if self.inits.contains_key(b.as_str()) {
            (b, a)
        } else {
            (a, b)
        };
        let bias_t = self.inits.get(bias.as_str())?;
        let (_, m) = self.made_by(mm, "MatMul")?;
        let w = self.inits.get(m.input.get(1)?.as_str())?;
        let ok = bias_t.dims.len() == 1
            && w.dims.len() == 2
            && bias_t.dims[0] == w.dims[1]
            && self.floats(bias).is_some();
        ok.then_some((bias.as_str(), mm.as_str(), ai))
    }

    /// `Reshape(v, [0, -1, H, dh])` then `Transpose(perm)`, ending at `value`: `(H, dh, v, the
    /// two nodes' indices)`.
    fn heads(&self, value: &str, perm: &[i64]) -> Option<(i64, i64, &'g str, [usize; 2])> {
        let (ti, t) = self.made_by(value, "Transpose")?;
        let p = t.attribute.iter().find(|a| a.name == "perm")?;
        if p.ints != perm || t.attribute.len() != 1 {
            return None;
        }
        let (ri, r) = self.made_by(t.input.first()?, "Reshape")?;
        if r.input.len() != 2 || !r.attribute.is_empty() {
            return None;
        }
        let &[0, -1, h, dh] = self.ints(&r.input[1])?.as_slice() else {
            return None;
        };
        if !self.read_only_by(&r.output[0], &[ti]) || h <= 0 || dh <= 0 {
            return None;
        }
        Some((h, dh, r.input[0].as_str(), [ri, ti]))
    }

    /// The softmax's input `Mul(MatMul(q_h, k_hᵀ), scale)`: `(the Mul's index, the Mul, scale,
    /// the MatMul's index, the MatMul)`.
    #[allow(clippy::type_complexity)]
    fn scaled_scores(
        &self,
        sm: &NodeProto,
    ) -> Option<(usize, &'g NodeProto, f32, usize, &'g NodeProto)> {
        let (mi, mul) = self.made_by(sm.input.first()?, "Mul")?;
        let [a, b] = mul.input.as_slice() else {
            return None;
        };
        let (scale, scores) = match (self.scalar(a), self.scalar(b)) {
            (None, Some(s)) => (s, a),
            (Some(s), None) => (s, b),
            _ => return None,
        };
        let (qki, qk) = self.made_by(scores, "MatMul")?;
        Some((mi, mul, scale, qki, qk))
    }

    /// Multi-head attention around the `Softmax` node `si`, as the trainer's exporter writes
    /// it: `Reshape(Transpose(softmax(scale·q_h·k_hᵀ)·v_h))` with `q`, `k`, `v` each a
    /// `MatMul` plus a bias.
    fn attention(&self, si: usize) -> Option<Match> {
        let sm = &self.g.node[si];
        let axis_ok = sm
            .attribute
            .iter()
            .all(|a| a.name == "axis" && a.i == -1 && a.type_ == AttributeType::INT.into());
        if !sm.domain.is_empty() || sm.attribute.len() != 1 || !axis_ok {
            return None;
        }
        let (mi, mul, scale, qki, qk) = self.scaled_scores(sm)?;
        let (hq, dq, q, qn) = self.heads(qk.input.first()?, &[0, 2, 1, 3])?;
        let (hk, dk, k, kn) = self.heads(qk.input.get(1)?, &[0, 2, 3, 1])?;
        let (pvi, pv) = self.sole_reader(&sm.output[0], "MatMul")?;
        if pv.input.first()? != &sm.output[0] {
            return None;
        }
        let (hv, dv, v, vn) = self.heads(pv.input.get(1)?, &[0, 2, 1, 3])?;
        let (yti, yt) = self.sole_reader(&pv.output[0], "Transpose")?;
        let perm_ok = yt.attribute.len() == 1
            && yt
                .attribute
                .iter()
                .all(|a| a.name == "perm" && a.ints == [0, 2, 1, 3]);
        let (yri, yr) = self.sole_reader(&yt.output[0], "Reshape")?;
        let merged = self.ints(yr.input.get(1)?)?;
        let d = hq * dq;
        let shapes_ok = perm_ok
            && [hk, hv] == [hq, hq]
            && [dk, dv] == [dq, dq]
            && merged == [0, -1, d]
            && yr.attribute.is_empty();
        if !shapes_ok {
            return None;
        }
        let mut remove = vec![si, mi, qki, pvi, yti, yri];
        remove.extend(qn.iter().chain(&kn).chain(&vn));
        let mut mms = Vec::with_capacity(3);
        let mut bias = Vec::with_capacity(3 * d as usize);
        for x in [q, k, v] {
            let (b, mm, ai) = self.bias_of(x)?;
            let b = self.floats(b)?;
            if b.len() != d as usize {
                return None;
            }
            bias.extend(b);
            mms.push(mm.to_owned());
            remove.push(ai);
        }
        let inner = [
            &mul.output[0],
            &qk.output[0],
            &sm.output[0],
            &pv.output[0],
            &yt.output[0],
        ];
        if !inner.iter().all(|v| self.read_only_by(v, &remove))
            || ![q, k, v].iter().all(|x| self.read_only_by(x, &remove))
            || !qn
                .iter()
                .chain(&kn)
                .chain(&vn)
                .all(|&i| self.read_only_by(&self.g.node[i].output[0], &remove))
        {
            return None;
        }
        let (node, init) = attention_node(yr, mms, bias, hq, scale);
        Some(Match {
            remove,
            at: yri,
            node,
            initializer: Some(init),
        })
    }
}

/// The `MultiHeadAttention` node that ends where the merge of the heads `merge` did, over the
/// three projections `mms` and their biases (concatenated, as its `bias` input).
fn attention_node(
    merge: &NodeProto,
    mms: Vec<String>,
    bias: Vec<f32>,
    heads: i64,
    scale: f32,
) -> (NodeProto, TensorProto) {
    let out = merge.output[0].clone();
    let mut init = TensorProto::new();
    init.name = format!("{out}/qkv_bias");
    init.dims = vec![bias.len() as i64];
    init.data_type = DataType::FLOAT as i32;
    init.float_data = bias;
    let mut node = NodeProto::new();
    node.op_type = "MultiHeadAttention".into();
    node.domain = CONTRIB_DOMAIN.into();
    node.name = format!("{}/MultiHeadAttention", merge.name);
    node.input = mms;
    node.input.push(init.name.clone());
    node.output = vec![out];
    node.attribute.push(int_attr("num_heads", heads));
    let mut s = AttributeProto::new();
    s.name = "scale".into();
    s.type_ = AttributeType::FLOAT.into();
    s.f = scale;
    node.attribute.push(s);
    (node, init)
}

fn int_attr(name: &str, v: i64) -> AttributeProto {
    let mut a = AttributeProto::new();
    a.name = name.to_owned();
    a.type_ = AttributeType::INT.into();
    a.i = v;
    a
}
