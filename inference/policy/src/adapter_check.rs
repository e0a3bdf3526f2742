//! Validation of an adapter package before it may serve: manifest and file hashes, the base
//! policy it was trained for, finite weights, graphs that are exactly the head and gate this
//! project builds (no other operator, shape or constant), and a probe run whose velocities
//! must stay within bounds. Runs off the serving thread, on its own copy of the base policy.

use crate::package::{AdapterPackage, PolicyPackage};
use crate::runner::{Adapter, ChunkMatrix, GateMode, Observation, PolicyRunner, Sample};
use anyhow::{Context, bail, ensure};
use onnx_protobuf::{Message, ModelProto};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};
use shm_types::dims::{ACTION_DIM, H_PRED, K_OBS, PROPRIO_DIM};
use std::path::Path;

/// Default bound on |velocity| in the probe run (normalised units per unit flow time; a
/// straight flow from unit noise to a target in [−1, 1] needs a few units).
pub const DEFAULT_MAX_PROBE_VELOCITY: f32 = 50.0;

/// Checks every float tensor an ONNX model carries is finite: initializers, `Constant` nodes
/// and any tensor-valued node attribute, in f32, f64, f16 and bf16. A tensor whose data lives
/// in an external file is refused outright: a package must hold all of its weights (and an
/// outside file would escape this check and the package's hashes).
pub fn check_onnx_finite(what: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let model = ModelProto::parse_from_bytes(bytes)
        .map_err(|e| anyhow::anyhow!("{what}: not a valid ONNX model: {e}"))?;
    let g = &model.graph;
    let in_nodes = g.node.iter().flat_map(|n| {
        n.attribute.iter().flat_map(move |a| {
            a.t.as_ref()
                .into_iter()
                .chain(a.tensors.iter())
                .map(move |t| (n.name.as_str(), t))
        })
    });
    let initializers = g.initializer.iter().map(|t| (t.name.as_str(), t));
    for (owner, t) in initializers.chain(in_nodes) {
        if let Err(why) = tensor_finite(t) {
            bail!("{what}: tensor {:?} of {owner:?}: {why}", t.name);
        }
    }
    Ok(())
}

/// Whether one tensor's values are all finite (non-float tensors pass).
fn tensor_finite(t: &onnx_protobuf::TensorProto) -> Result<(), &'static str> {
    use onnx_protobuf::tensor_proto::{DataLocation, DataType};
    if t.data_location.enum_value_or_default() == DataLocation::EXTERNAL
        || !t.external_data.is_empty()
    {
        return Err("its data is in an external file");
    }
    let bad = match t.data_type {
        x if x == DataType::FLOAT as i32 => {
            t.float_data.iter().any(|v| !v.is_finite())
                || t.raw_data
                    .chunks_exact(4)
                    .any(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite())
        }
        x if x == DataType::DOUBLE as i32 => {
            t.double_data.iter().any(|v| !v.is_finite())
                || t.raw_data
                    .chunks_exact(8)
                    .any(|b| !f64::from_le_bytes(b.try_into().expect("8 bytes")).is_finite())
        }
        // Half floats: all exponent bits set is infinity or NaN. ONNX keeps them as 16-bit
        // patterns in int32_data, or little-endian in raw_data.
        x if x == DataType::FLOAT16 as i32 || x == DataType::BFLOAT16 as i32 => {
            let exp: u16 = if x == DataType::FLOAT16 as i32 {
                0x7C00
            } else {
                0x7F80
            };
            t.int32_data.iter().any(|v| (*v as u16) & exp == exp)
                || t.raw_data
                    .chunks_exact(2)
                    .any(|b| u16::from_le_bytes([b[0], b[1]]) & exp == exp)
        }
        _ => false,
    };
    if bad {
        Err("holds NaN or infinite values")
    } else {
        Ok(())
    }
}

/// Checks every f32/f64 tensor of a safetensors file is finite.
pub fn check_safetensors_finite(what: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| anyhow::anyhow!("{what}: not a valid safetensors file: {e}"))?;
    for (name, view) in st.tensors() {
        let data = view.data();
        let bad = match view.dtype() {
            safetensors::Dtype::F32 => data
                .chunks_exact(4)
                .any(|b| !f32::from_le_bytes([b[0], b[1], b[2], b[3]]).is_finite()),
            safetensors::Dtype::F64 => data
                .chunks_exact(8)
                .any(|b| !f64::from_le_bytes(b.try_into().expect("8 bytes")).is_finite()),
            _ => false,
        };
        if bad {
            bail!("{what}: tensor {name:?} holds NaN or infinite values");
        }
    }
    Ok(())
}

/// A fixed observation spread over the normalisation bounds, for probe runs.
pub fn probe_observation(policy: &PolicyPackage) -> Observation {
    let m = policy.manifest.dims.points_per_frame;
    let n = &policy.manifest.normalization;
    let mut obs = Observation::zeros(m);
    for (i, p) in obs.points.iter_mut().enumerate() {
        for (c, v) in p.iter_mut().enumerate() {
            let u = ((i * (c + 3) * 7919) % 1000) as f32 / 1000.0;
            *v = n.point_min[c] + u * (n.point_max[c] - n.point_min[c]);
        }
    }
    for (k, pr) in obs.proprio.iter_mut().enumerate() {
        for (c, v) in pr.iter_mut().enumerate().take(PROPRIO_DIM) {
            let u = 0.4 + 0.2 * (k as f32 / K_OBS as f32);
            *v = n.proprio_min[c] + u * (n.proprio_max[c] - n.proprio_min[c]);
        }
    }
    obs
}

/// A fixed Gaussian x0 for probe runs.
pub fn probe_x0() -> ChunkMatrix {
    let mut rng = StdRng::seed_from_u64(0x9e37_79b9);
    let mut x0 = [[0.0f32; ACTION_DIM]; H_PRED];
    x0.iter_mut()
        .flatten()
        .for_each(|v| *v = StandardNormal.sample(&mut rng));
    x0
}

/// Checks that the ONNX model in `bytes` is the graph `expected` up to its float weights: the
/// same nodes (operators, wiring, attributes), inputs, outputs, opsets and metadata, and the
/// same initializers by name, type and shape, with float data allowed to differ. An adapter's
/// graphs are this project's head and gate for the weights they carry, so a graph with any
/// other operator, shape or integer constant — one that could make ONNX Runtime allocate
/// without bound during the probe — is refused before a session is made from it.
pub fn check_graph_structure(
    what: &str,
    bytes: &[u8],
    expected: &ModelProto,
) -> anyhow::Result<()> {
    let mut got = ModelProto::parse_from_bytes(bytes)
        .with_context(|| format!("{what}: not an ONNX model"))?;
    let mut want = expected.clone();
    strip_float_weights(&mut got);
    strip_float_weights(&mut want);
    ensure!(
        got == want,
        "{what}: not the graph this project builds for the policy's sizes (an operator, a shape \
         or a constant differs)"
    );
    Ok(())
}

/// Clears the data of every float initializer (weights), keeping its name, type and shape.
fn strip_float_weights(m: &mut ModelProto) {
    use onnx_protobuf::tensor_proto::DataType;
    if let Some(g) = m.graph.as_mut() {
        for t in g
            .initializer
            .iter_mut()
            .filter(|t| t.data_type == DataType::FLOAT as i32)
        {
            t.raw_data.clear();
            t.float_data.clear();
        }
    }
}

/// The head and gate graphs an adapter for `policy` must have, with zero weights.
fn expected_graphs(policy: &PolicyPackage) -> (ModelProto, ModelProto) {
    use crate::graphs::{
        GATE_HIDDEN_DIM, GATE_TOKEN_DIM, GateWeights, HeadWeights, gate_graph, head_graph,
    };
    let d = &policy.manifest.dims;
    let (h, a, dc) = (d.hidden_dim, ACTION_DIM, d.cond_dim);
    let head = HeadWeights {
        d: h,
        out: a,
        rms_weight: vec![0.0; h],
        w1: vec![0.0; h * h],
        b1: vec![0.0; h],
        w2: vec![0.0; a * h],
        b2: vec![0.0; a],
    };
    let gate = GateWeights {
        d_cond: dc,
        w1: vec![0.0; GATE_TOKEN_DIM * dc],
        b1: vec![0.0; GATE_TOKEN_DIM],
        w2: vec![0.0; GATE_HIDDEN_DIM * GATE_TOKEN_DIM],
        b2: vec![0.0; GATE_HIDDEN_DIM],
        w3: vec![0.0; GATE_HIDDEN_DIM],
        b3: vec![0.0; 1],
    };
    (
        head_graph(&head, d.horizon),
        gate_graph(&gate, d.cond_tokens),
    )
}

/// Loads and validates the adapter package in `dir` for `policy`. `probe` is a runner of the
/// same policy (its adapter slot is used and left empty). On success the adapter is ready to be
/// swapped into the serving runner; any failure names the package and the check that failed.
pub fn load_adapter(
    dir: &Path,
    policy: &PolicyPackage,
    probe: &mut PolicyRunner,
    threads: usize,
    max_probe_velocity: f32,
) -> anyhow::Result<Adapter> {
    let pkg = AdapterPackage::load(dir)?;
    ensure!(
        pkg.manifest.base_policy_sha256 == policy.sha256,
        "{}: made for base policy {}, this process runs {} (wrong base policy)",
        dir.display(),
        pkg.manifest.base_policy_sha256,
        policy.sha256
    );
    check_onnx_finite("adapter head.onnx", &pkg.head).with_context(|| dir.display().to_string())?;
    check_onnx_finite("adapter gate.onnx", &pkg.gate).with_context(|| dir.display().to_string())?;
    check_safetensors_finite("lora.safetensors", &pkg.lora)
        .with_context(|| dir.display().to_string())?;
    let (head, gate) = expected_graphs(policy);
    check_graph_structure("adapter head.onnx", &pkg.head, &head)
        .with_context(|| dir.display().to_string())?;
    check_graph_structure("adapter gate.onnx", &pkg.gate, &gate)
        .with_context(|| dir.display().to_string())?;
    let adapter = Adapter::new(&pkg, &policy.manifest.dims, threads)
        .with_context(|| dir.display().to_string())?;
    let previous = probe.swap_adapter(Some(adapter));
    let mut out = Sample::default();
    let result = probe.sample_with(
        &probe_observation(policy),
        &probe_x0(),
        GateMode::ForceOpen,
        &mut out,
    );
    let adapter = probe
        .swap_adapter(previous)
        .expect("the probe's adapter slot holds the candidate");
    result.with_context(|| format!("{}: probe run failed", dir.display()))?;
    ensure!(
        (0.0..=1.0).contains(&out.alpha),
        "{}: probe gate α {} outside [0, 1]",
        dir.display(),
        out.alpha
    );
    ensure!(
        out.max_abs_velocity <= max_probe_velocity,
        "{}: probe velocity {} exceeds the bound {max_probe_velocity}",
        dir.display(),
        out.max_abs_velocity
    );
    Ok(adapter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use onnx_protobuf::tensor_proto::{DataLocation, DataType};
    use onnx_protobuf::{AttributeProto, NodeProto, StringStringEntryProto, TensorProto};

    fn model(edit: impl FnOnce(&mut onnx_protobuf::GraphProto)) -> Vec<u8> {
        let mut m = ModelProto::new();
        edit(m.graph.mut_or_insert_default());
        m.write_to_bytes().unwrap()
    }

    fn tensor(name: &str, ty: DataType, raw: Vec<u8>) -> TensorProto {
        let mut t = TensorProto::new();
        t.name = name.into();
        t.data_type = ty as i32;
        t.raw_data = raw;
        t
    }

    #[test]
    fn every_kind_of_non_finite_weight_is_found() {
        let ok = model(|g| {
            g.initializer
                .push(tensor("w", DataType::FLOAT, 1.5f32.to_le_bytes().to_vec()));
            g.initializer.push(tensor(
                "h",
                DataType::FLOAT16,
                0x3C00u16.to_le_bytes().to_vec(),
            ));
        });
        check_onnx_finite("ok", &ok).unwrap();
        let f16_nan = model(|g| {
            g.initializer.push(tensor(
                "h",
                DataType::FLOAT16,
                0x7E00u16.to_le_bytes().to_vec(),
            ))
        });
        let bf16_inf = model(|g| {
            let mut t = tensor("b", DataType::BFLOAT16, Vec::new());
            t.int32_data = vec![0x7F80];
            g.initializer.push(t)
        });
        let f64_nan = model(|g| {
            let mut t = tensor("d", DataType::DOUBLE, Vec::new());
            t.double_data = vec![f64::NAN];
            g.initializer.push(t)
        });
        let constant_nan = model(|g| {
            let mut n = NodeProto::new();
            n.name = "c".into();
            n.op_type = "Constant".into();
            let mut a = AttributeProto::new();
            a.name = "value".into();
            a.t = Some(tensor(
                "v",
                DataType::FLOAT,
                f32::NAN.to_le_bytes().to_vec(),
            ))
            .into();
            n.attribute.push(a);
            g.node.push(n);
        });
        let external = model(|g| {
            let mut t = tensor("x", DataType::FLOAT, Vec::new());
            t.data_location = DataLocation::EXTERNAL.into();
            let mut e = StringStringEntryProto::new();
            e.key = "location".into();
            e.value = "/somewhere/else.bin".into();
            t.external_data.push(e);
            g.initializer.push(t)
        });
        for (name, bytes, why) in [
            ("f16", f16_nan, "NaN"),
            ("bf16", bf16_inf, "NaN"),
            ("f64", f64_nan, "NaN"),
            ("constant", constant_nan, "NaN"),
            ("external", external, "external file"),
        ] {
            let err = check_onnx_finite(name, &bytes).unwrap_err().to_string();
            assert!(err.contains(why), "{name}: {err}");
        }
    }
}
