//! Multi-head attention as the trainer's exporter writes it, matched around its `Softmax`, and
//! the contrib operators that replace it.
//!
//! Which operator depends on where the projections come from (measured on the bundled policy's
//! sizes, 14 queries of 64 in 4 heads, one thread; ONNX Runtime's CPU kernels):
//! - **Self-attention** (`q`, `k`, `v` projected from one value by constant weights) becomes one
//!   `com.microsoft.Attention`, which projects all three with one matrix product and attends:
//!   about 10 µs against 22 µs for three `MatMul`s and a `MultiHeadAttention`.
//! - **Any other attention** (the cross-attention, keys and values from the condition) becomes
//!   a `MultiHeadAttention` whose keys and values arrive with their bias added and already in
//!   the head layout `[batch, heads, tokens, head_dim]`: the bias, reshape and transpose run
//!   where the keys are made (once per chunk after [`crate::trunk_split`]) instead of inside the
//!   operator at every step, about 14 µs against 27 µs.

use super::index::Index;
use super::{CONTRIB_DOMAIN, Kind, Match};
use crate::onnx_graph::{Attr, float_tensor, int64_tensor, node};
use onnx_protobuf::attribute_proto::AttributeType;
use onnx_protobuf::{NodeProto, TensorProto};

/// One of the attention's three projections, `Add(MatMul(input, W), bias)`.
struct Projection<'g> {
    /// The `MatMul`.
    matmul: &'g NodeProto,
    /// Its index.
    matmul_at: usize,
    /// The bias's values.
    bias: Vec<f32>,
}

/// What the matched attention is, without its projections.
struct Heads<'n> {
    /// The node merging the heads, whose output the fused operator makes.
    merge: &'n NodeProto,
    heads: i64,
    head_dim: i64,
    scale: f32,
}

impl<'g> Index<'g> {
    /// Multi-head attention around the `Softmax` node `si`, as the trainer's exporter writes
    /// it: `Reshape(Transpose(softmax(scale·q_h·k_hᵀ)·v_h))` with `q`, `k`, `v` each a
    /// `MatMul` by a constant plus a constant bias.
    pub(super) fn attention(&self, si: usize) -> Option<Match> {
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
        let [proj_q, proj_k, proj_v] = self.projections([q, k, v], d as usize, &mut remove)?;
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
        let heads = Heads {
            merge: yr,
            heads: hq,
            head_dim: dq,
            scale,
        };
        Some(self.replacement(&heads, [&proj_q, &proj_k, &proj_v], remove, yri))
    }

    /// The three projections `Add(MatMul(·, W), bias)` ending at `q`, `k`, `v`, each bias of `d`
    /// values; their `Add`s join `remove`.
    fn projections(
        &self,
        ends: [&str; 3],
        d: usize,
        remove: &mut Vec<usize>,
    ) -> Option<[Projection<'g>; 3]> {
        let mut projections = Vec::with_capacity(3);
        for x in ends {
            let (b, mm, ai) = self.bias_of(x)?;
            let bias = self.floats(b)?;
            if bias.len() != d {
                return None;
            }
            let (matmul_at, matmul) = self.made_by(mm, "MatMul")?;
            projections.push(Projection {
                matmul,
                matmul_at,
                bias,
            });
            remove.push(ai);
        }
        projections.try_into().ok()
    }

    /// The fused form of the matched attention: [`Self::packed`] where it applies, else
    /// [`head_layout_attention`], put where the pattern ended (`at`).
    fn replacement(
        &self,
        heads: &Heads,
        p: [&Projection; 3],
        mut remove: Vec<usize>,
        at: usize,
    ) -> Match {
        if let Some((node, initializers)) = self.packed(heads, p, &mut remove) {
            return Match {
                kind: Kind::SelfAttention,
                remove,
                at,
                nodes: vec![node],
                initializers,
            };
        }
        let (nodes, initializers) = head_layout_attention(heads, p);
        Match {
            kind: Kind::Attention,
            remove,
            at,
            nodes,
            initializers,
        }
    }

    /// The self-attention form: when the three projections read one value and their
    /// `MatMul`s are read by their bias `Add`s only, one `Attention` over that value with the
    /// weights side by side (`[in, 3·d]`, q then k then v) and the biases concatenated; the
    /// `MatMul`s join `remove`.
    fn packed(
        &self,
        h: &Heads,
        p: [&Projection; 3],
        remove: &mut Vec<usize>,
    ) -> Option<(NodeProto, Vec<TensorProto>)> {
        let input = p[0].matmul.input.first()?;
        if p.iter().any(|x| x.matmul.input.first() != Some(input)) {
            return None;
        }
        let mut with = remove.clone();
        with.extend(p.iter().map(|x| x.matmul_at));
        if !p
            .iter()
            .all(|x| self.read_only_by(&x.matmul.output[0], &with))
        {
            return None;
        }
        let d = (h.heads * h.head_dim) as usize;
        let mut ws = Vec::with_capacity(3);
        for x in p {
            let name = x.matmul.input.get(1)?;
            let t = self.inits.get(name.as_str())?;
            if t.dims.len() != 2 || t.dims[1] != d as i64 {
                return None;
            }
            ws.push(self.floats(name)?);
        }
        let rows = ws[0].len() / d;
        if ws.iter().any(|w| w.len() != rows * d) {
            return None;
        }
        let mut packed = Vec::with_capacity(3 * rows * d);
        for r in 0..rows {
            for w in &ws {
                packed.extend_from_slice(&w[r * d..(r + 1) * d]);
            }
        }
        let out = &h.merge.output[0];
        let w = float_tensor(
            format!("{out}/qkv_weight"),
            vec![rows as i64, 3 * d as i64],
            packed,
        );
        let bias: Vec<f32> = p.iter().flat_map(|x| x.bias.iter().copied()).collect();
        let b = float_tensor(format!("{out}/qkv_bias"), vec![3 * d as i64], bias);
        let node = contrib_node(
            "Attention",
            h,
            vec![input.clone(), w.name.clone(), b.name.clone()],
        );
        *remove = with;
        Some((node, vec![w, b]))
    }
}

/// The general form: `k` and `v` each get their bias added and are put into the head layout
/// (`Add`, `Reshape [0, -1, H, dh]`, `Transpose [0, 2, 1, 3]`); a `MultiHeadAttention` takes
/// the query's projection, those keys and values, and the query's bias (the keys' and values'
/// parts of its bias input zero: theirs is already added).
fn head_layout_attention(h: &Heads, p: [&Projection; 3]) -> (Vec<NodeProto>, Vec<TensorProto>) {
    let out = &h.merge.output[0];
    let d = (h.heads * h.head_dim) as usize;
    let shape = int64_tensor(
        format!("{out}/head_layout"),
        vec![0, -1, h.heads, h.head_dim],
    );
    let mut nodes = Vec::with_capacity(7);
    let mut kv = Vec::with_capacity(2);
    let mut inits = Vec::with_capacity(4);
    for (which, x) in [("k", p[1]), ("v", p[2])] {
        let bias = float_tensor(
            format!("{out}/{which}_bias"),
            vec![d as i64],
            x.bias.clone(),
        );
        let name = |step: &str| format!("{out}/{which}_{step}");
        let (biased, split, heads) = (name("biased"), name("split_heads"), name("heads"));
        nodes.extend([
            node(
                "Add",
                "",
                name("bias_add"),
                vec![x.matmul.output[0].clone(), bias.name.clone()],
                vec![biased.clone()],
                &[],
            ),
            node(
                "Reshape",
                "",
                name("reshape"),
                vec![biased, shape.name.clone()],
                vec![split.clone()],
                &[],
            ),
            node(
                "Transpose",
                "",
                name("transpose"),
                vec![split],
                vec![heads.clone()],
                &[Attr::Ints("perm", vec![0, 2, 1, 3])],
            ),
        ]);
        kv.push(heads);
        inits.push(bias);
    }
    let mut bias = p[0].bias.clone();
    bias.resize(3 * d, 0.0);
    let b = float_tensor(format!("{out}/q_bias"), vec![3 * d as i64], bias);
    let [k, v] = <[String; 2]>::try_from(kv).expect("keys and values");
    nodes.push(contrib_node(
        "MultiHeadAttention",
        h,
        vec![p[0].matmul.output[0].clone(), k, v, b.name.clone()],
    ));
    inits.extend([shape, b]);
    (nodes, inits)
}

/// A contrib `op` over `inputs` making the merged heads' output, with its head count and scale.
fn contrib_node(op: &str, h: &Heads, inputs: Vec<String>) -> NodeProto {
    node(
        op,
        CONTRIB_DOMAIN,
        format!("{}/{op}", h.merge.name),
        inputs,
        vec![h.merge.output[0].clone()],
        &[
            Attr::Int("num_heads", h.heads),
            Attr::Float("scale", h.scale),
        ],
    )
}
