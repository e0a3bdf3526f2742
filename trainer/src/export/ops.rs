//! Graph pieces shared by the encoder and trunk exports, each mirroring a layer of
//! [`crate::policy::layers`].

use crate::policy::layers::{self, Attention, LayerNorm, Linear};
use policy::onnx_graph::{Attr, GraphBuilder};

/// A [`Linear`] over the last dimension.
pub fn linear(
    g: &mut GraphBuilder,
    name: &str,
    x: &str,
    l: &Linear,
) -> candle_core::Result<String> {
    let (inp, out) = l.dims();
    Ok(g.linear(name, x, &l.weight_vec()?, Some(&l.bias_vec()?), inp, out))
}

/// An affine [`LayerNorm`] over the last dimension.
pub fn layer_norm(
    g: &mut GraphBuilder,
    name: &str,
    x: &str,
    ln: &LayerNorm,
) -> candle_core::Result<String> {
    let w: Vec<f32> = ln.weight.to_vec1()?;
    let b: Vec<f32> = ln.bias.to_vec1()?;
    let scale = g.weight(&format!("{name}.weight"), &[w.len() as i64], &w);
    let bias = g.weight(&format!("{name}.bias"), &[b.len() as i64], &b);
    Ok(g.op(
        "LayerNormalization",
        &[x, &scale, &bias],
        &[Attr::Int("axis", -1), Attr::Float("epsilon", ln.eps as f32)],
    ))
}

/// The non-affine LayerNorm of the DiTX blocks (gain 1, no bias).
pub fn plain_layer_norm(g: &mut GraphBuilder, x: &str, d: usize) -> String {
    let ones = g.weight("ln_ones", &[d as i64], &vec![1.0; d]);
    g.op(
        "LayerNormalization",
        &[x, &ones],
        &[
            Attr::Int("axis", -1),
            Attr::Float("epsilon", layers::BLOCK_LN_EPS as f32),
        ],
    )
}

/// `x · tanh(softplus(x))`.
pub fn mish(g: &mut GraphBuilder, x: &str) -> String {
    let sp = g.op("Softplus", &[x], &[]);
    let th = g.op("Tanh", &[&sp], &[]);
    g.op("Mul", &[x, &th], &[])
}

/// `x · sigmoid(x)`.
pub fn silu(g: &mut GraphBuilder, x: &str) -> String {
    let s = g.op("Sigmoid", &[x], &[]);
    g.op("Mul", &[x, &s], &[])
}

/// `[sin(s·f), cos(s·f)]` for `s [B]` → `[B, dim]`.
pub fn sinusoidal(g: &mut GraphBuilder, s: &str, dim: usize) -> String {
    let f = layers::sinusoidal_frequencies(dim);
    let axes = g.ints("axis1", &[1]);
    let su = g.op("Unsqueeze", &[s, &axes], &[]);
    let freqs = g.weight("freqs", &[f.len() as i64], &f);
    let a = g.op("Mul", &[&su, &freqs], &[]);
    let sn = g.op("Sin", &[&a], &[]);
    let cs = g.op("Cos", &[&a], &[]);
    g.op("Concat", &[&sn, &cs], &[Attr::Int("axis", 1)])
}

fn heads_first(g: &mut GraphBuilder, x: &str, heads: usize, dh: usize, perm: Vec<i64>) -> String {
    let shape = g.ints("heads_shape", &[0, -1, heads as i64, dh as i64]);
    let r = g.op("Reshape", &[x, &shape], &[]);
    g.op("Transpose", &[&r], &[Attr::Ints("perm", perm)])
}

/// Multi-head [`Attention`]: queries from `x [B,S,d]`, keys and values from `ctx [B,T,d]`.
pub fn attention(
    g: &mut GraphBuilder,
    name: &str,
    x: &str,
    ctx: &str,
    a: &Attention,
    d: usize,
) -> candle_core::Result<String> {
    let dh = d / a.heads;
    let q = linear(g, &format!("{name}.q"), x, &a.q)?;
    let k = linear(g, &format!("{name}.k"), ctx, &a.k)?;
    let v = linear(g, &format!("{name}.v"), ctx, &a.v)?;
    let q = heads_first(g, &q, a.heads, dh, vec![0, 2, 1, 3]);
    let kt = heads_first(g, &k, a.heads, dh, vec![0, 2, 3, 1]);
    let v = heads_first(g, &v, a.heads, dh, vec![0, 2, 1, 3]);
    let s = g.op("MatMul", &[&q, &kt], &[]);
    let scale = g.scalar("attn_scale", (1.0 / (dh as f64).sqrt()) as f32);
    let s = g.op("Mul", &[&s, &scale], &[]);
    let p = g.op("Softmax", &[&s], &[Attr::Int("axis", -1)]);
    let y = g.op("MatMul", &[&p, &v], &[]);
    let y = g.op("Transpose", &[&y], &[Attr::Ints("perm", vec![0, 2, 1, 3])]);
    let shape = g.ints("merge_shape", &[0, -1, d as i64]);
    let y = g.op("Reshape", &[&y, &shape], &[]);
    linear(g, &format!("{name}.o"), &y, &a.o)
}
