//! Floating-point operation counts of one action chunk (encoder once, then N trunk + head
//! steps; or with the trunk's condition part once and its time part kept, as the runner splits
//! it), counting every
//! multiply-add of the Linears and attention products as 2 FLOPs; element-wise operations,
//! norms and softmax are left out (they are a few per cent here).

use super::config::PolicyConfig;

/// FLOPs of the encoder for one observation.
pub fn encoder_flops(cfg: &PolicyConfig) -> u64 {
    let mut macs = 0u64;
    let mut inp = 3u64;
    for &w in &cfg.point_widths {
        macs += inp * w as u64;
        inp = w as u64;
    }
    macs += inp * cfg.point_feature_dim as u64;
    let per_frame_points = macs * cfg.points_per_frame as u64;
    let (ph, po) = (cfg.proprio_widths[0] as u64, cfg.proprio_widths[1] as u64);
    let proprio = PolicyConfig::PROPRIO_DIM as u64 * ph + ph * po;
    2 * PolicyConfig::OBS_FRAMES as u64 * (per_frame_points + proprio)
}

/// FLOPs of one trunk evaluation (including the condition-token projection, which the trunk
/// graph recomputes every step).
pub fn trunk_flops(cfg: &PolicyConfig) -> u64 {
    let (d, h, t) = (
        cfg.hidden_dim as u64,
        PolicyConfig::HORIZON as u64,
        cfg.cond_tokens() as u64,
    );
    let time = time_embedding_macs(cfg);
    let tokens = h * PolicyConfig::ACTION_DIM as u64 * d + t * cfg.cond_dim() as u64 * d;
    let self_attn = 4 * h * d * d + 2 * h * h * d;
    let cross_attn = 2 * h * d * d + 2 * t * d * d + 2 * h * t * d;
    let mlp = 2 * h * d * cfg.mlp_ratio as u64 * d;
    let block = 9 * d * d + self_attn + cross_attn + mlp;
    2 * (time + tokens + cfg.blocks as u64 * block)
}

/// Multiply-adds of the time and step embeddings and their join.
fn time_embedding_macs(cfg: &PolicyConfig) -> u64 {
    let (d, e) = (cfg.hidden_dim as u64, cfg.time_embed_dim as u64);
    2 * (e * 4 * e + 4 * e * d) + 2 * d * d
}

/// FLOPs of the part of the trunk that depends on `t` and `dt` alone: the embeddings and every
/// block's modulation (what the runner computes once per step index, not per chunk).
pub fn trunk_time_flops(cfg: &PolicyConfig) -> u64 {
    let d = cfg.hidden_dim as u64;
    2 * (time_embedding_macs(cfg) + cfg.blocks as u64 * 9 * d * d)
}

/// FLOPs of one head evaluation.
pub fn head_flops(cfg: &PolicyConfig) -> u64 {
    let d = cfg.hidden_dim as u64;
    2 * PolicyConfig::HORIZON as u64 * (d * d + d * PolicyConfig::ACTION_DIM as u64)
}

/// FLOPs of one chunk: encoder once, `steps` × (trunk + head).
pub fn chunk_flops(cfg: &PolicyConfig, steps: usize) -> u64 {
    encoder_flops(cfg) + steps as u64 * (trunk_flops(cfg) + head_flops(cfg))
}

/// FLOPs of the part of the trunk that depends on the condition tokens alone: their
/// projection and every block's cross-attention keys and values (what the runner's split
/// trunk computes once per chunk).
pub fn trunk_condition_flops(cfg: &PolicyConfig) -> u64 {
    let (d, t) = (cfg.hidden_dim as u64, cfg.cond_tokens() as u64);
    let projection = t * cfg.cond_dim() as u64 * d;
    let keys_values = 2 * t * d * d;
    2 * (projection + cfg.blocks as u64 * keys_values)
}

/// FLOPs of one chunk as the runner computes it: the encoder and the trunk's condition part
/// once, `steps` × (the rest of the trunk + head), the time part not at all (its results for
/// the N step indices are kept from one chunk to the next).
pub fn split_chunk_flops(cfg: &PolicyConfig, steps: usize) -> u64 {
    let once = trunk_condition_flops(cfg);
    chunk_flops(cfg, steps)
        - (steps as u64).saturating_sub(1) * once
        - steps as u64 * trunk_time_flops(cfg)
}
