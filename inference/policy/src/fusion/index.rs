//! Who makes and who reads each value of a graph, and its constants: what the patterns
//! ([`super::patterns`]) walk.

use onnx_protobuf::tensor_proto::DataType;
use onnx_protobuf::{GraphProto, NodeProto, TensorProto};
use std::collections::{HashMap, HashSet};

/// Who makes and who reads each value of a graph, and its constants.
pub(super) struct Index<'g> {
    pub(super) g: &'g GraphProto,
    producer: HashMap<&'g str, usize>,
    readers: HashMap<&'g str, Vec<usize>>,
    outputs: HashSet<&'g str>,
    pub(super) inits: HashMap<&'g str, &'g TensorProto>,
}

/// `|a − b| ≤ 1e-6 · max(1, |b|)`.
pub(super) fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1.0)
}

impl<'g> Index<'g> {
    pub(super) fn new(g: &'g GraphProto) -> Self {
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
    pub(super) fn made_by(&self, value: &str, op: &str) -> Option<(usize, &'g NodeProto)> {
        let &i = self.producer.get(value)?;
        let n = &self.g.node[i];
        (n.op_type == op && n.domain.is_empty()).then_some((i, n))
    }

    /// Whether `value` is read by the nodes in `by` only, and is not a graph output.
    pub(super) fn read_only_by(&self, value: &str, by: &[usize]) -> bool {
        !self.outputs.contains(value)
            && self
                .readers
                .get(value)
                .is_some_and(|r| r.iter().all(|i| by.contains(i)))
    }

    /// The one node reading `value` (not a graph output), if it is a default-domain `op`.
    pub(super) fn sole_reader(&self, value: &str, op: &str) -> Option<(usize, &'g NodeProto)> {
        if self.outputs.contains(value) {
            return None;
        }
        let r = self.readers.get(value)?;
        let &[i] = r.as_slice() else { return None };
        let n = &self.g.node[i];
        (n.op_type == op && n.domain.is_empty()).then_some((i, n))
    }

    /// A float initializer's values.
    pub(super) fn floats(&self, value: &str) -> Option<Vec<f32>> {
        let t = self.inits.get(value)?;
        (t.data_type == DataType::FLOAT as i32)
            .then(|| typed_or_raw(&t.float_data, &t.raw_data, f32::from_le_bytes))?
    }

    /// An int64 initializer's values.
    pub(super) fn ints(&self, value: &str) -> Option<Vec<i64>> {
        let t = self.inits.get(value)?;
        (t.data_type == DataType::INT64 as i32)
            .then(|| typed_or_raw(&t.int64_data, &t.raw_data, i64::from_le_bytes))?
    }

    /// A float initializer of one value.
    pub(super) fn scalar(&self, value: &str) -> Option<f32> {
        match self.floats(value)?.as_slice() {
            &[v] => Some(v),
            _ => None,
        }
    }

    /// A two-input node's input that is the scalar constant `c`, and the other input.
    pub(super) fn with_scalar<'n>(&self, n: &'n NodeProto, c: f32) -> Option<&'n str> {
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
}

/// A tensor's values from its typed field, or else from `raw_data` (little-endian, `N` bytes
/// each); `None` when the raw bytes do not divide into values.
fn typed_or_raw<T: Clone, const N: usize>(
    typed: &[T],
    raw: &[u8],
    from_le: fn([u8; N]) -> T,
) -> Option<Vec<T>> {
    if !typed.is_empty() {
        return Some(typed.to_vec());
    }
    raw.len().is_multiple_of(N).then(|| {
        raw.chunks_exact(N)
            .map(|b| from_le(b.try_into().expect("chunks of N bytes")))
            .collect()
    })
}
