//! The trunk split where the condition ends: everything in `trunk.onnx` that depends on the
//! condition tokens but not on the ODE state or time (the condition's projection, each
//! block's cross-attention keys and values, in their head layout) becomes a *context* graph
//! run once per chunk; the rest becomes a *step* graph run at every Euler step on the
//! context's outputs. A chunk then computes the keys and values once instead of N times, with
//! the same operators on the same values, so the hidden states are those of the whole trunk.
//!
//! The split reads any trunk of the package contract (`x`, `t`, `dt`, `cond` → `hidden`):
//! packages already written split as they are, and nothing in a package changes. Each value
//! is classed by what it depends on: constants (initializers and what depends on them only),
//! the condition, or the step (`x`, `t`, `dt`). Condition values read by step nodes are the
//! context's outputs, `ctx0`, `ctx1`, …; constant nodes go wherever they are read. The
//! context's output shapes come from running it once at batch 1 and at batch 2 (their first
//! dimension must be the batch).

use crate::onnx_graph::{Dim, IR_VERSION, value_info};
use anyhow::{Context, bail, ensure};
use onnx_protobuf::{GraphProto, Message, ModelProto, NodeProto};
use std::collections::{HashMap, HashSet};

/// Names of the context's outputs (and the step graph's extra inputs), in order.
pub const CONTEXT_NAMES: [&str; 32] = [
    "ctx0", "ctx1", "ctx2", "ctx3", "ctx4", "ctx5", "ctx6", "ctx7", "ctx8", "ctx9", "ctx10",
    "ctx11", "ctx12", "ctx13", "ctx14", "ctx15", "ctx16", "ctx17", "ctx18", "ctx19", "ctx20",
    "ctx21", "ctx22", "ctx23", "ctx24", "ctx25", "ctx26", "ctx27", "ctx28", "ctx29", "ctx30",
    "ctx31",
];

/// A trunk split into its context and step graphs.
#[derive(Clone, Debug)]
pub struct SplitTrunk {
    /// `cond` → `ctx0 …`, serialised.
    pub context: Vec<u8>,
    /// `x`, `t`, `dt`, `ctx0 …` → `hidden`, serialised.
    pub step: Vec<u8>,
    /// Each context output's shape at batch 1 (the first entry is the batch).
    pub shapes: Vec<Vec<usize>>,
}

/// What a value depends on; a node's class is the largest of its inputs'.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Class {
    Constant,
    Condition,
    Step,
}

/// Splits `trunk.onnx` (its bytes) for condition tokens of `tokens × cond_dim`; `None` when
/// no node depends on the condition alone (nothing to compute once).
pub fn split_trunk(
    trunk: &[u8],
    tokens: usize,
    cond_dim: usize,
) -> anyhow::Result<Option<SplitTrunk>> {
    let model = ModelProto::parse_from_bytes(trunk).context("trunk.onnx: not an ONNX model")?;
    let graph = model.graph.as_ref().context("trunk.onnx: no graph")?;
    let Some(parts) = partition(graph)? else {
        return Ok(None);
    };
    let context = build_context(&model, graph, &parts, None);
    let shapes = probe_shapes(&context, tokens, cond_dim, parts.boundary.len())?;
    let context = build_context(&model, graph, &parts, Some(&shapes));
    let step = build_step(&model, graph, &parts, &shapes);
    Ok(Some(SplitTrunk {
        context: crate::onnx_graph::to_bytes(&context),
        step: crate::onnx_graph::to_bytes(&step),
        shapes,
    }))
}

/// The nodes of each part, by index into the graph's nodes, and the boundary values.
struct Parts {
    context: Vec<usize>,
    step: Vec<usize>,
    boundary: Vec<String>,
}

/// Every value's class and every node's, in graph order.
fn classify(g: &GraphProto) -> anyhow::Result<(HashMap<&str, Class>, Vec<Class>)> {
    let mut class: HashMap<&str, Class> = HashMap::new();
    for init in &g.initializer {
        class.insert(init.name.as_str(), Class::Constant);
    }
    for input in &g.input {
        let c = match input.name.as_str() {
            "cond" => Class::Condition,
            "x" | "t" | "dt" => Class::Step,
            other => bail!("trunk.onnx: unexpected input {other:?}"),
        };
        class.insert(input.name.as_str(), c);
    }
    let mut node_class = Vec::with_capacity(g.node.len());
    for (i, n) in g.node.iter().enumerate() {
        ensure!(
            n.attribute
                .iter()
                .all(|a| a.g.is_none() && a.graphs.is_empty()),
            "trunk.onnx: node {i} ({}) has a subgraph",
            n.op_type
        );
        let mut c = Class::Constant;
        for input in n.input.iter().filter(|s| !s.is_empty()) {
            let Some(&ci) = class.get(input.as_str()) else {
                bail!(
                    "trunk.onnx: node {i} ({}) reads {input:?} before it is made",
                    n.op_type
                );
            };
            c = c.max(ci);
        }
        for out in &n.output {
            class.insert(out.as_str(), c);
        }
        node_class.push(c);
    }
    Ok((class, node_class))
}

fn partition(g: &GraphProto) -> anyhow::Result<Option<Parts>> {
    let (class, node_class) = classify(g)?;
    // Condition values a step node reads (the context's outputs), in first-use order.
    let mut boundary: Vec<String> = Vec::new();
    for (n, _) in g
        .node
        .iter()
        .zip(&node_class)
        .filter(|(_, c)| **c == Class::Step)
    {
        for input in &n.input {
            if class.get(input.as_str()) == Some(&Class::Condition)
                && !boundary.iter().any(|b| b == input)
            {
                boundary.push(input.clone());
            }
        }
    }
    for out in &g.output {
        ensure!(
            class.get(out.name.as_str()) == Some(&Class::Step),
            "trunk.onnx: output {:?} does not depend on the step",
            out.name
        );
    }
    if !node_class.contains(&Class::Condition) {
        return Ok(None);
    }
    ensure!(
        boundary.len() <= CONTEXT_NAMES.len(),
        "trunk.onnx: {} context values, at most {} are supported",
        boundary.len(),
        CONTEXT_NAMES.len()
    );
    Ok(Some(Parts {
        context: part_nodes(g, &node_class, Class::Condition),
        step: part_nodes(g, &node_class, Class::Step),
        boundary,
    }))
}

/// The indices of the nodes of class `own` plus the constant nodes they read, directly or
/// not, in graph order.
fn part_nodes(g: &GraphProto, node_class: &[Class], own: Class) -> Vec<usize> {
    let mut need: HashSet<&str> = HashSet::new();
    let mut keep = vec![false; g.node.len()];
    for i in (0..g.node.len()).rev() {
        let n = &g.node[i];
        let needed_constant =
            node_class[i] == Class::Constant && n.output.iter().any(|o| need.contains(o.as_str()));
        if node_class[i] == own || needed_constant {
            keep[i] = true;
            need.extend(n.input.iter().map(String::as_str));
        }
    }
    (0..g.node.len()).filter(|&i| keep[i]).collect()
}

/// A model over `nodes` of `g` with the initializers they read.
fn sub_model(model: &ModelProto, g: &GraphProto, name: &str, nodes: Vec<NodeProto>) -> ModelProto {
    let read: HashSet<&str> = nodes
        .iter()
        .flat_map(|n| n.input.iter().map(String::as_str))
        .collect();
    let mut sub = GraphProto::new();
    sub.name = name.to_owned();
    sub.initializer = g
        .initializer
        .iter()
        .filter(|t| read.contains(t.name.as_str()))
        .cloned()
        .collect();
    sub.node = nodes;
    let mut m = ModelProto::new();
    m.ir_version = model.ir_version.max(IR_VERSION);
    m.producer_name = model.producer_name.clone();
    m.producer_version = model.producer_version.clone();
    m.opset_import = model.opset_import.clone();
    m.graph = Some(sub).into();
    m
}

/// `[B, rest…]` for a shape at batch 1.
fn batched(shape: &[usize]) -> Vec<Dim<'static>> {
    std::iter::once(Dim::Named("B"))
        .chain(shape[1..].iter().map(|&s| Dim::Fixed(s as i64)))
        .collect()
}

fn build_context(
    model: &ModelProto,
    g: &GraphProto,
    parts: &Parts,
    shapes: Option<&[Vec<usize>]>,
) -> ModelProto {
    let mut nodes: Vec<NodeProto> = parts.context.iter().map(|&i| g.node[i].clone()).collect();
    for (k, b) in parts.boundary.iter().enumerate() {
        let mut id = NodeProto::new();
        id.op_type = "Identity".into();
        id.name = format!("context_out_{k}");
        id.input.push(b.clone());
        id.output.push(CONTEXT_NAMES[k].into());
        nodes.push(id);
    }
    let mut m = sub_model(model, g, "trunk_context", nodes);
    let sub = m.graph.as_mut().expect("just set");
    sub.input = g
        .input
        .iter()
        .filter(|v| v.name == "cond")
        .cloned()
        .collect();
    sub.output = (0..parts.boundary.len())
        .map(|k| match shapes {
            Some(s) => value_info(CONTEXT_NAMES[k], &batched(&s[k])),
            None => {
                let mut v = value_info(CONTEXT_NAMES[k], &[]);
                // No shape at all (not rank 0): the probe run finds it.
                if let Some(onnx_protobuf::type_proto::Value::TensorType(t)) =
                    v.type_.as_mut().and_then(|t| t.value.as_mut())
                {
                    t.shape = None.into();
                }
                v
            }
        })
        .collect();
    m
}

fn build_step(
    model: &ModelProto,
    g: &GraphProto,
    parts: &Parts,
    shapes: &[Vec<usize>],
) -> ModelProto {
    let rename: HashMap<&str, &str> = parts
        .boundary
        .iter()
        .enumerate()
        .map(|(k, b)| (b.as_str(), CONTEXT_NAMES[k]))
        .collect();
    let nodes: Vec<NodeProto> = parts
        .step
        .iter()
        .map(|&i| {
            let mut n = g.node[i].clone();
            for input in n.input.iter_mut() {
                if let Some(r) = rename.get(input.as_str()) {
                    *input = (*r).to_owned();
                }
            }
            n
        })
        .collect();
    let mut m = sub_model(model, g, "trunk_step", nodes);
    let sub = m.graph.as_mut().expect("just set");
    sub.input = g
        .input
        .iter()
        .filter(|v| v.name != "cond")
        .cloned()
        .collect();
    for (k, s) in shapes.iter().enumerate() {
        sub.input.push(value_info(CONTEXT_NAMES[k], &batched(s)));
    }
    sub.output = g.output.clone();
    m
}

/// Runs the context at batch 1 and 2 on zero condition tokens; each output's shape at batch 1,
/// checked to have the batch first.
fn probe_shapes(
    context: &ModelProto,
    tokens: usize,
    cond_dim: usize,
    outputs: usize,
) -> anyhow::Result<Vec<Vec<usize>>> {
    let bytes = crate::onnx_graph::to_bytes(context);
    let mut session = crate::runtime::session_from_memory(&bytes, 1)
        .context("trunk context: not a loadable ONNX model")?;
    let mut at = |b: usize| -> anyhow::Result<Vec<Vec<usize>>> {
        let cond = ort::value::Tensor::from_array((
            [b, tokens, cond_dim],
            vec![0f32; b * tokens * cond_dim],
        ))?;
        let out = session.run(ort::inputs!["cond" => cond])?;
        (0..outputs)
            .map(|k| {
                let (shape, _) = out[CONTEXT_NAMES[k]].try_extract_tensor::<f32>()?;
                Ok(shape.iter().map(|&d| d as usize).collect())
            })
            .collect()
    };
    let one = at(1)?;
    let two = at(2)?;
    for (k, (a, b)) in one.iter().zip(&two).enumerate() {
        let batch_first = !a.is_empty() && a[0] == 1 && b[0] == 2 && a[1..] == b[1..];
        ensure!(
            batch_first,
            "trunk context output {k}: shape {a:?} at batch 1, {b:?} at 2: the batch is not its first dimension"
        );
    }
    Ok(one)
}
