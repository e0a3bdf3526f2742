//! An ONNX Runtime session with its inputs and outputs bound once to preallocated tensors
//! (`IoBinding`), so a run copies nothing in or out and allocates no tensor.
//!
//! Callers write inputs in place ([`BoundSession::input_mut`]), call [`BoundSession::run`] and
//! read outputs in place ([`BoundSession::output`]). Shapes are fixed at construction (batch 1).
//! A run goes straight to ONNX Runtime's `RunWithBinding`, so it allocates nothing on the Rust
//! side (ONNX Runtime's own arena allocations are outside Rust's allocator).

use anyhow::{Context, bail};
use ort::AsPointer;
use ort::memory::Allocator;
use ort::session::{IoBinding, Session};
use ort::value::{Tensor, ValueType};

/// A session plus its bound, preallocated input and output tensors.
pub struct BoundSession {
    session: Session,
    binding: IoBinding,
    inputs: Vec<Tensor<f32>>,
    outputs: Vec<Tensor<f32>>,
    what: &'static str,
}

/// The expected name and shape of one graph input or output; `None` in a shape is the batch
/// dimension (free or 1), every other entry must match exactly.
#[derive(Clone, Debug)]
pub struct Port {
    /// Value name in the graph.
    pub name: &'static str,
    /// Concrete shape used at run time (batch 1).
    pub shape: Vec<usize>,
}

impl Port {
    /// A port with a name and a concrete shape (first entry is the batch, 1).
    pub fn new(name: &'static str, shape: &[usize]) -> Self {
        Self {
            name,
            shape: shape.to_vec(),
        }
    }
}

/// Checks that a graph declares exactly `want` (names, element type f32, ranks, fixed sizes);
/// free (symbolic or -1) dimensions are accepted anywhere.
fn check_ports(
    what: &str,
    kind: &str,
    got: &[ort::value::Outlet],
    want: &[Port],
) -> anyhow::Result<()> {
    if got.len() != want.len() {
        let names: Vec<&str> = got.iter().map(|o| o.name()).collect();
        bail!(
            "{what}: {} {kind}s {names:?}, the contract needs {}",
            got.len(),
            want.len()
        );
    }
    for p in want {
        let Some(o) = got.iter().find(|o| o.name() == p.name) else {
            let names: Vec<&str> = got.iter().map(|o| o.name()).collect();
            bail!("{what}: no {kind} named {:?} (has {names:?})", p.name);
        };
        let ValueType::Tensor { ty, shape, .. } = o.dtype() else {
            bail!("{what}: {kind} {:?} is not a tensor", p.name);
        };
        if *ty != ort::value::TensorElementType::Float32 {
            bail!(
                "{what}: {kind} {:?} has element type {ty:?}, needs f32",
                p.name
            );
        }
        if shape.len() != p.shape.len() {
            bail!(
                "{what}: {kind} {:?} has shape {shape:?}, needs rank {} ({:?})",
                p.name,
                p.shape.len(),
                p.shape
            );
        }
        for (i, (&g, &w)) in shape.iter().zip(p.shape.iter()).enumerate() {
            let batch_ok = i == 0 && (g == 1 || g < 0);
            if g >= 0 && g as usize != w && !batch_ok {
                bail!(
                    "{what}: {kind} {:?} has shape {shape:?}, needs {:?} (dimension {i})",
                    p.name,
                    p.shape
                );
            }
        }
    }
    Ok(())
}

impl BoundSession {
    /// Builds a session over `bytes`, checks its declared inputs and outputs against the
    /// contract and binds preallocated tensors to every one of them.
    pub fn new(
        what: &'static str,
        bytes: &[u8],
        threads: usize,
        inputs: &[Port],
        outputs: &[Port],
    ) -> anyhow::Result<Self> {
        let session = crate::runtime::session_from_memory(bytes, threads)
            .with_context(|| format!("{what}: not a loadable ONNX model"))?;
        check_ports(what, "input", session.inputs(), inputs)?;
        check_ports(what, "output", session.outputs(), outputs)?;
        let alloc = Allocator::default();
        let mut binding = session
            .create_binding()
            .with_context(|| format!("{what}: binding"))?;
        let mut ins = Vec::with_capacity(inputs.len());
        for p in inputs {
            let mut t = Tensor::<f32>::new(&alloc, p.shape.clone())
                .with_context(|| format!("{what}: input {}", p.name))?;
            t.extract_tensor_mut().1.fill(0.0);
            binding
                .bind_input(p.name, &t)
                .with_context(|| format!("{what}: bind input {}", p.name))?;
            ins.push(t);
        }
        let mut outs = Vec::with_capacity(outputs.len());
        for p in outputs {
            let mut t = Tensor::<f32>::new(&alloc, p.shape.clone())
                .with_context(|| format!("{what}: output {}", p.name))?;
            t.extract_tensor_mut().1.fill(0.0);
            binding
                .bind_output(p.name, &mut t)
                .with_context(|| format!("{what}: bind output {}", p.name))?;
            outs.push(t);
        }
        Ok(Self {
            session,
            binding,
            inputs: ins,
            outputs: outs,
            what,
        })
    }

    /// Input `i` (in the order given at construction), to write in place.
    pub fn input_mut(&mut self, i: usize) -> &mut [f32] {
        self.inputs[i].extract_tensor_mut().1
    }

    /// Output `i` of the last run.
    pub fn output(&self, i: usize) -> &[f32] {
        self.outputs[i].extract_tensor().1
    }

    /// How many outputs the graph has.
    pub fn output_count(&self) -> usize {
        self.outputs.len()
    }

    /// Runs the graph on the bound inputs into the bound outputs. Calls ONNX Runtime's
    /// `RunWithBinding` directly: the outputs already live in the bound tensors, so the output
    /// handles `Session::run_binding` would wrap (two heap allocations per output) are not needed.
    pub fn run(&mut self) -> anyhow::Result<()> {
        let api = ort::api();
        // SAFETY: both pointers come from live, owned ort objects (`self.session`,
        // `self.binding`) of the same session; every bound value is kept alive by `self` and by
        // the binding itself; the run options may be null per the C API.
        let status = unsafe {
            (api.RunWithBinding)(
                self.session.ptr().cast_mut(),
                std::ptr::null(),
                self.binding.ptr(),
            )
        };
        if status.0.is_null() {
            return Ok(());
        }
        // SAFETY: a non-null status is a valid OrtStatus owned by us; its message is a
        // NUL-terminated string valid until the status is released, which happens after copying.
        let message = unsafe {
            let m = std::ffi::CStr::from_ptr((api.GetErrorMessage)(status.0))
                .to_string_lossy()
                .into_owned();
            (api.ReleaseStatus)(status.0);
            m
        };
        Err(anyhow::anyhow!("{}: run failed: {message}", self.what))
    }
}
