//! Fusions of the exported graphs that ONNX Runtime's own optimiser does not find: the
//! tanh-approximated GELU (nine elementwise nodes, plus the bias `Add` of the `MatMul` before
//! it) becomes one `com.microsoft.FastGelu`, and multi-head attention (the three bias `Add`s,
//! the head reshapes and transposes, the scaled score `MatMul`, `Softmax`, the weighted sum and
//! the merge of the heads: fourteen nodes) becomes one `com.microsoft.Attention` where it is a
//! self-attention (with its three projections) or a `com.microsoft.MultiHeadAttention` over
//! keys and values put into the head layout where they are made ([`attention`]).
//!
//! At the policy's sizes (14 tokens of 64) a node costs about as much as the arithmetic inside
//! it, so fewer nodes is what makes a chunk faster; ONNX Runtime's level-2 optimiser matches
//! neither the GELU as the exporter writes it (`x·x·x`, not `Pow`) nor this attention. The
//! patterns are matched exactly, value by value (every constant checked, every intermediate
//! read by its own chain only); anything else is left as it is, so any package loads, fused
//! where it can be. The fused operators compute the same functions in another order of float
//! operations: results move by a few units in the last place (the runner's tests bound the
//! chunk's change), not bit for bit.

mod attention;
mod index;
mod patterns;

use anyhow::Context;
use index::Index;
use onnx_protobuf::{GraphProto, Message, ModelProto, NodeProto, OperatorSetIdProto, TensorProto};
use std::collections::{HashMap, HashSet};

/// The domain of ONNX Runtime's contrib operators.
pub const CONTRIB_DOMAIN: &str = "com.microsoft";

/// How many of each pattern a graph had fused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FusionCount {
    /// GELUs now `FastGelu`.
    pub gelu: usize,
    /// Attentions now `MultiHeadAttention` over keys and values in the head layout.
    pub attention: usize,
    /// Self-attentions now `Attention` (projections included).
    pub self_attention: usize,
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

/// Which pattern a [`Match`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Gelu,
    Attention,
    SelfAttention,
}

/// One fused pattern: the nodes it replaces and the nodes (and initializers) replacing them,
/// put in order where the pattern's last node was.
struct Match {
    kind: Kind,
    remove: Vec<usize>,
    at: usize,
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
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
            match m.kind {
                Kind::Gelu => count.gelu += 1,
                Kind::Attention => count.attention += 1,
                Kind::SelfAttention => count.self_attention += 1,
            }
            found.push(m);
        }
        found
    };
    if matches.is_empty() {
        return count;
    }
    let removed: HashSet<usize> = matches.iter().flat_map(|m| m.remove.clone()).collect();
    let mut replacement: HashMap<usize, Vec<NodeProto>> = HashMap::new();
    for m in matches {
        replacement.insert(m.at, m.nodes);
        g.initializer.extend(m.initializers);
    }
    let old = std::mem::take(&mut g.node);
    for (i, n) in old.into_iter().enumerate() {
        if let Some(r) = replacement.remove(&i) {
            g.node.extend(r);
        } else if !removed.contains(&i) {
            g.node.push(n);
        }
    }
    let read: HashSet<String> = g.node.iter().flat_map(|n| n.input.clone()).collect();
    g.initializer.retain(|t| read.contains(&t.name));
    count
}
