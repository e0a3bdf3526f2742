//! The encoder as an ONNX graph: `points f32[B,K,M,3]`, `proprio f32[B,K,P]` →
//! `cond f32[B,K·M,D_c]`, the same arithmetic as [`crate::policy::encoder::PointEncoder`].

use super::ops::{layer_norm, linear};
use crate::policy::config::PolicyConfig;
use crate::policy::encoder::PointEncoder;
use onnx_protobuf::ModelProto;
use policy::onnx_graph::{Attr, Dim, GraphBuilder};

/// Builds `encoder.onnx` from the trained layers.
pub fn encoder_graph(enc: &PointEncoder, cfg: &PolicyConfig) -> candle_core::Result<ModelProto> {
    let (k, m) = (PolicyConfig::OBS_FRAMES as i64, cfg.points_per_frame as i64);
    let mut g = GraphBuilder::new("encoder");
    let points = g.input(
        "points",
        &[Dim::Named("B"), Dim::Fixed(k), Dim::Fixed(m), Dim::Fixed(3)],
    );
    let proprio = g.input(
        "proprio",
        &[
            Dim::Named("B"),
            Dim::Fixed(k),
            Dim::Fixed(PolicyConfig::PROPRIO_DIM as i64),
        ],
    );
    let mut x = points;
    for (i, (lin, ln)) in enc.point_layers.iter().enumerate() {
        let y = linear(&mut g, &format!("point.{i}"), &x, lin)?;
        let y = layer_norm(&mut g, &format!("point.{i}.norm"), &y, ln)?;
        x = g.op("Relu", &[&y], &[]);
    }
    let y = linear(&mut g, "point.out", &x, &enc.point_out)?;
    let feat = layer_norm(&mut g, "point.out.norm", &y, &enc.point_out_norm)?;
    let p = linear(&mut g, "proprio.0", &proprio, &enc.proprio_in)?;
    let p = g.op("Relu", &[&p], &[]);
    let p = linear(&mut g, "proprio.1", &p, &enc.proprio_out)?;
    let axes = g.ints("axis2", &[2]);
    let pu = g.op("Unsqueeze", &[&p, &axes], &[]);
    let reps = g.ints("expand", &[1, 1, m, 1]);
    let pe = g.op("Expand", &[&pu, &reps], &[]);
    let c = g.op("Concat", &[&feat, &pe], &[Attr::Int("axis", 3)]);
    let dc = cfg.cond_dim() as i64;
    let shape = g.ints("cond_shape", &[0, k * m, dc]);
    let cond = g.op("Reshape", &[&c, &shape], &[]);
    g.output(
        "cond",
        &cond,
        &[Dim::Named("B"), Dim::Fixed(k * m), Dim::Fixed(dc)],
    );
    Ok(g.finish())
}
