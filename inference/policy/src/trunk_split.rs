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

/// Names of the time part's outputs (the step graph's inputs after the context's), in order.
pub const TIME_NAMES: [&str; 32] = [
    "tm0", "tm1", "tm2", "tm3", "tm4", "tm5", "tm6", "tm7", "tm8", "tm9", "tm10", "tm11", "tm12",
    "tm13", "tm14", "tm15", "tm16", "tm17", "tm18", "tm19", "tm20", "tm21", "tm22", "tm23", "tm24",
    "tm25", "tm26", "tm27", "tm28", "tm29", "tm30", "tm31",
];

/// A trunk split into its context and step graphs, and optionally its time part.
#[derive(Clone, Debug)]
pub struct SplitTrunk {
    /// `cond` → `ctx0 …`, serialised.
    pub context: Vec<u8>,
    /// `x`, `t`, `dt`, `ctx0 …`, then `tm0 …` when there is a time part → `hidden`, serialised.
    pub step: Vec<u8>,
    /// Each context output's shape at batch 1 (the first entry is the batch).
    pub shapes: Vec<Vec<usize>>,
    /// What depends on the flow time and step alone (time embeddings, each block's
    /// modulation): `t`, `dt` → `tm0 …`, when asked for and present. The runner's N steps
    /// use the same N pairs `(t, dt)` in every chunk, so it runs this once per pair.
    pub time: Option<TimePart>,
}

/// The time part of a [`SplitTrunk`].
#[derive(Clone, Debug)]
pub struct TimePart {
    /// `t`, `dt` → `tm0 …`, serialised.
    pub graph: Vec<u8>,
    /// Each output's shape at batch 1 (the first entry is the batch).
    pub shapes: Vec<Vec<usize>>,
}

/// What a value depends on: a set of the trunk's input groups (the empty set: a constant).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Deps(u8);

impl Deps {
    const CONDITION: Self = Self(1);
    const TIME: Self = Self(2);
    const STATE: Self = Self(4);

    fn union(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// Where a node goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    /// Reads constants only: goes wherever it is read.
    Constant,
    /// The condition alone: once per chunk.
    Context,
    /// `t`, `dt` alone: once per `(t, dt)` (only when the time part is asked for).
    Time,
    /// Everything else: every step.
    Step,
}

fn part_of(d: Deps, time: bool) -> Part {
    match d {
        Deps(0) => Part::Constant,
        Deps::CONDITION => Part::Context,
        Deps::TIME if time => Part::Time,
        _ => Part::Step,
    }
}

/// Splits `trunk.onnx` (its bytes) for condition tokens of `tokens × cond_dim`, and with `time`
/// its part that depends on `t` and `dt` alone as well; `None` when no node depends on the
/// condition alone (nothing to compute once).
pub fn split_trunk(
    trunk: &[u8],
    tokens: usize,
    cond_dim: usize,
    time: bool,
) -> anyhow::Result<Option<SplitTrunk>> {
    let model = ModelProto::parse_from_bytes(trunk).context("trunk.onnx: not an ONNX model")?;
    let graph = model.graph.as_ref().context("trunk.onnx: no graph")?;
    let Some(parts) = partition(graph, time)? else {
        return Ok(None);
    };
    let cond_dims = [tokens, cond_dim];
    let ctx = Prefix {
        name: "trunk_context",
        nodes: &parts.context,
        inputs: &[("cond", &cond_dims)],
        boundary: &parts.boundary,
        names: &CONTEXT_NAMES,
    };
    let shapes = probe_shapes(&ctx.build(&model, graph, None), &ctx)?;
    let context = ctx.build(&model, graph, Some(&shapes));
    let time = if parts.time_boundary.is_empty() {
        None
    } else {
        let tm = Prefix {
            name: "trunk_time",
            nodes: &parts.time,
            inputs: &[("t", &[]), ("dt", &[])],
            boundary: &parts.time_boundary,
            names: &TIME_NAMES,
        };
        let shapes = probe_shapes(&tm.build(&model, graph, None), &tm)?;
        let graph = crate::onnx_graph::to_bytes(&tm.build(&model, graph, Some(&shapes)));
        Some(TimePart { graph, shapes })
    };
    let time_shapes = time.as_ref().map_or(&[][..], |t| t.shapes.as_slice());
    let step = build_step(&model, graph, &parts, &shapes, time_shapes);
    Ok(Some(SplitTrunk {
        context: crate::onnx_graph::to_bytes(&context),
        step: crate::onnx_graph::to_bytes(&step),
        shapes,
        time,
    }))
}

/// The nodes of each part, by index into the graph's nodes, and the boundary values (what the
/// step graph reads from the context and from the time part).
struct Parts {
    context: Vec<usize>,
    time: Vec<usize>,
    step: Vec<usize>,
    boundary: Vec<String>,
    time_boundary: Vec<String>,
}

/// Every value's dependencies and every node's part, in graph order.
fn classify(g: &GraphProto, time: bool) -> anyhow::Result<(HashMap<&str, Deps>, Vec<Part>)> {
    let mut deps: HashMap<&str, Deps> = HashMap::new();
    for init in &g.initializer {
        deps.insert(init.name.as_str(), Deps::default());
    }
    for input in &g.input {
        let d = match input.name.as_str() {
            "cond" => Deps::CONDITION,
            "t" | "dt" => Deps::TIME,
            "x" => Deps::STATE,
            other => bail!("trunk.onnx: unexpected input {other:?}"),
        };
        deps.insert(input.name.as_str(), d);
    }
    let mut parts = Vec::with_capacity(g.node.len());
    for (i, n) in g.node.iter().enumerate() {
        ensure!(
            n.attribute
                .iter()
                .all(|a| a.g.is_none() && a.graphs.is_empty()),
            "trunk.onnx: node {i} ({}) has a subgraph",
            n.op_type
        );
        let mut d = Deps::default();
        for input in n.input.iter().filter(|s| !s.is_empty()) {
            let Some(&di) = deps.get(input.as_str()) else {
                bail!(
                    "trunk.onnx: node {i} ({}) reads {input:?} before it is made",
                    n.op_type
                );
            };
            d = d.union(di);
        }
        for out in &n.output {
            deps.insert(out.as_str(), d);
        }
        parts.push(part_of(d, time));
    }
    Ok((deps, parts))
}

fn partition(g: &GraphProto, time: bool) -> anyhow::Result<Option<Parts>> {
    let (deps, node_part) = classify(g, time)?;
    let part = |v: &str| deps.get(v).map(|&d| part_of(d, time));
    // Context and time values a step node reads, in first-use order.
    let mut boundary: Vec<String> = Vec::new();
    let mut time_boundary: Vec<String> = Vec::new();
    for (n, _) in g
        .node
        .iter()
        .zip(&node_part)
        .filter(|(_, p)| **p == Part::Step)
    {
        for input in &n.input {
            let list = match part(input) {
                Some(Part::Context) => &mut boundary,
                Some(Part::Time) => &mut time_boundary,
                _ => continue,
            };
            if !list.iter().any(|b| b == input) {
                list.push(input.clone());
            }
        }
    }
    for out in &g.output {
        ensure!(
            part(&out.name) == Some(Part::Step),
            "trunk.onnx: output {:?} does not depend on the step",
            out.name
        );
    }
    if !node_part.contains(&Part::Context) {
        return Ok(None);
    }
    for (list, names) in [(&boundary, &CONTEXT_NAMES), (&time_boundary, &TIME_NAMES)] {
        ensure!(
            list.len() <= names.len(),
            "trunk.onnx: {} values cross into the step graph from one part, at most {} are supported",
            list.len(),
            names.len()
        );
    }
    Ok(Some(Parts {
        context: part_nodes(g, &node_part, Part::Context),
        time: part_nodes(g, &node_part, Part::Time),
        step: part_nodes(g, &node_part, Part::Step),
        boundary,
        time_boundary,
    }))
}

/// The indices of the nodes of part `own` plus the constant nodes they read, directly or
/// not, in graph order.
fn part_nodes(g: &GraphProto, node_part: &[Part], own: Part) -> Vec<usize> {
    let mut need: HashSet<&str> = HashSet::new();
    let mut keep = vec![false; g.node.len()];
    for i in (0..g.node.len()).rev() {
        let n = &g.node[i];
        let needed_constant =
            node_part[i] == Part::Constant && n.output.iter().any(|o| need.contains(o.as_str()));
        if node_part[i] == own || needed_constant {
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

/// A part that runs before the step graph (the context, the time part): its nodes, the trunk
/// inputs it reads (each with its shape after the batch), and the values it hands over under
/// `names`.
struct Prefix<'a> {
    name: &'static str,
    nodes: &'a [usize],
    inputs: &'a [(&'static str, &'a [usize])],
    boundary: &'a [String],
    names: &'a [&'static str; 32],
}

impl Prefix<'_> {
    /// Its model; without `shapes` its outputs have no shape (the probe run finds them).
    fn build(
        &self,
        model: &ModelProto,
        g: &GraphProto,
        shapes: Option<&[Vec<usize>]>,
    ) -> ModelProto {
        let mut nodes: Vec<NodeProto> = self.nodes.iter().map(|&i| g.node[i].clone()).collect();
        for (k, b) in self.boundary.iter().enumerate() {
            let mut id = NodeProto::new();
            id.op_type = "Identity".into();
            id.name = format!("{}_out_{k}", self.name);
            id.input.push(b.clone());
            id.output.push(self.names[k].into());
            nodes.push(id);
        }
        let mut m = sub_model(model, g, self.name, nodes);
        let sub = m.graph.as_mut().expect("just set");
        sub.input = g
            .input
            .iter()
            .filter(|v| self.inputs.iter().any(|(name, _)| *name == v.name))
            .cloned()
            .collect();
        sub.output = (0..self.boundary.len())
            .map(|k| match shapes {
                Some(s) => value_info(self.names[k], &batched(&s[k])),
                None => {
                    let mut v = value_info(self.names[k], &[]);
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
}

fn build_step(
    model: &ModelProto,
    g: &GraphProto,
    parts: &Parts,
    shapes: &[Vec<usize>],
    time_shapes: &[Vec<usize>],
) -> ModelProto {
    let rename: HashMap<&str, &str> = parts
        .boundary
        .iter()
        .zip(CONTEXT_NAMES)
        .chain(parts.time_boundary.iter().zip(TIME_NAMES))
        .map(|(b, name)| (b.as_str(), name))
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
    // `x`, `t`, `dt` stay inputs even when only the time part reads `t` and `dt`: the runner
    // binds the same ports either way.
    sub.input = g
        .input
        .iter()
        .filter(|v| v.name != "cond")
        .cloned()
        .collect();
    for (k, s) in shapes.iter().enumerate() {
        sub.input.push(value_info(CONTEXT_NAMES[k], &batched(s)));
    }
    for (k, s) in time_shapes.iter().enumerate() {
        sub.input.push(value_info(TIME_NAMES[k], &batched(s)));
    }
    sub.output = g.output.clone();
    m
}

/// Runs a prefix part at batch 1 and 2 on zero inputs; each output's shape at batch 1,
/// checked to have the batch first.
fn probe_shapes(model: &ModelProto, part: &Prefix<'_>) -> anyhow::Result<Vec<Vec<usize>>> {
    let bytes = crate::onnx_graph::to_bytes(model);
    let what = part.name;
    let mut session = crate::runtime::session_from_memory(&bytes, 1)
        .with_context(|| format!("{what}: not a loadable ONNX model"))?;
    let mut at = |b: usize| -> anyhow::Result<Vec<Vec<usize>>> {
        let mut feeds: Vec<(String, ort::value::DynValue)> = Vec::new();
        for &(name, dims) in part.inputs {
            let shape: Vec<usize> = std::iter::once(b).chain(dims.iter().copied()).collect();
            let n: usize = shape.iter().product();
            let t = ort::value::Tensor::from_array((shape, vec![0f32; n]))?;
            feeds.push((name.to_owned(), t.into_dyn()));
        }
        let out = session.run(feeds)?;
        (0..part.boundary.len())
            .map(|k| {
                let (shape, _) = out[part.names[k]].try_extract_tensor::<f32>()?;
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
            "{what} output {k}: shape {a:?} at batch 1, {b:?} at 2: the batch is not its first dimension"
        );
    }
    Ok(one)
}
