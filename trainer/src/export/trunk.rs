//! The DiTX trunk as an ONNX graph: `x f32[B,H,A]`, `t f32[B]`, `dt f32[B]`,
//! `cond f32[B,T,D_c]` → `hidden f32[B,H,d]`, the same arithmetic as
//! [`crate::policy::trunk::Trunk`].

use super::ops::{attention, linear, mish, plain_layer_norm, silu, sinusoidal};
use crate::policy::config::PolicyConfig;
use crate::policy::trunk::{DitxBlock, TimeEmbedding, Trunk};
use onnx_protobuf::ModelProto;
use policy::onnx_graph::{Attr, Dim, GraphBuilder};

fn time_embedding(
    g: &mut GraphBuilder,
    name: &str,
    s: &str,
    te: &TimeEmbedding,
) -> candle_core::Result<String> {
    let e = sinusoidal(g, s, te.dim);
    let h = linear(g, &format!("{name}.linear1"), &e, &te.linear1)?;
    let h = mish(g, &h);
    linear(g, &format!("{name}.linear2"), &h, &te.linear2)
}

fn modulate(g: &mut GraphBuilder, x: &str, shift: &str, scale: &str) -> String {
    let one = g.scalar("one", 1.0);
    let s1 = g.op("Add", &[scale, &one], &[]);
    let y = g.op("Mul", &[x, &s1], &[]);
    g.op("Add", &[&y, shift], &[])
}

fn block(
    g: &mut GraphBuilder,
    i: usize,
    b: &DitxBlock,
    x: &str,
    ctx: &str,
    c_silu: &str,
    d: usize,
) -> candle_core::Result<String> {
    let name = format!("block.{i}");
    let m = linear(g, &format!("{name}.modulation"), c_silu, &b.modulation)?;
    let shape = g.ints("mod_shape", &[0, 9, d as i64]);
    let m = g.op("Reshape", &[&m, &shape], &[]);
    let parts: Vec<String> = (0..9)
        .map(|k| {
            let idx = g.ints("mod_index", &[k]);
            g.op("Gather", &[&m, &idx], &[Attr::Int("axis", 1)])
        })
        .collect();
    let h = plain_layer_norm(g, x, d);
    let h = modulate(g, &h, &parts[0], &parts[1]);
    let a = attention(g, &format!("{name}.self_attn"), &h, &h, &b.self_attn, d)?;
    let a = g.op("Mul", &[&a, &parts[2]], &[]);
    let x = g.op("Add", &[x, &a], &[]);
    let h = plain_layer_norm(g, &x, d);
    let h = modulate(g, &h, &parts[3], &parts[4]);
    let a = attention(g, &format!("{name}.cross_attn"), &h, ctx, &b.cross_attn, d)?;
    let a = g.op("Mul", &[&a, &parts[5]], &[]);
    let x = g.op("Add", &[&x, &a], &[]);
    let h = plain_layer_norm(g, &x, d);
    let h = modulate(g, &h, &parts[6], &parts[7]);
    let y = linear(g, &format!("{name}.mlp1"), &h, &b.mlp1)?;
    let y = policy::graphs::gelu_tanh_node(g, &y);
    let y = linear(g, &format!("{name}.mlp2"), &y, &b.mlp2)?;
    let y = g.op("Mul", &[&y, &parts[8]], &[]);
    Ok(g.op("Add", &[&x, &y], &[]))
}

/// Builds `trunk.onnx` from the trained layers.
pub fn trunk_graph(tr: &Trunk, cfg: &PolicyConfig) -> candle_core::Result<ModelProto> {
    let (h, a, d) = (
        PolicyConfig::HORIZON as i64,
        PolicyConfig::ACTION_DIM as i64,
        cfg.hidden_dim,
    );
    let (tn, dc) = (cfg.cond_tokens() as i64, cfg.cond_dim() as i64);
    let mut g = GraphBuilder::new("trunk");
    let x = g.input("x", &[Dim::Named("B"), Dim::Fixed(h), Dim::Fixed(a)]);
    let t = g.input("t", &[Dim::Named("B")]);
    let dt = g.input("dt", &[Dim::Named("B")]);
    let cond = g.input("cond", &[Dim::Named("B"), Dim::Fixed(tn), Dim::Fixed(dc)]);
    let te = time_embedding(&mut g, "time", &t, &tr.time)?;
    let se = time_embedding(&mut g, "step", &dt, &tr.step)?;
    let c = g.op("Concat", &[&te, &se], &[Attr::Int("axis", 1)]);
    let c = linear(&mut g, "time_join", &c, &tr.time_join)?;
    let c_silu = silu(&mut g, &c);
    let cpos: Vec<f32> = tr.cond_pos.flatten_all()?.to_vec1()?;
    let cpos = g.weight("cond_pos", &[tn, d as i64], &cpos);
    let ctx = linear(&mut g, "cond_in", &cond, &tr.cond_in)?;
    let ctx = g.op("Add", &[&ctx, &cpos], &[]);
    let apos: Vec<f32> = tr.action_pos.flatten_all()?.to_vec1()?;
    let apos = g.weight("action_pos", &[h, d as i64], &apos);
    let hx = linear(&mut g, "action_in", &x, &tr.action_in)?;
    let mut hx = g.op("Add", &[&hx, &apos], &[]);
    for (i, b) in tr.blocks.iter().enumerate() {
        hx = block(&mut g, i, b, &hx, &ctx, &c_silu, d)?;
    }
    g.output(
        "hidden",
        &hx,
        &[Dim::Named("B"), Dim::Fixed(h), Dim::Fixed(d as i64)],
    );
    Ok(g.finish())
}
