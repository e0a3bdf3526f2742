//! One RTDE connection on the controller side, sans-IO: requests in, replies and output data
//! packages out, inputs applied to the simulator. The socket server feeds it bytes.

use std::collections::HashMap;

use rtde::messages::{PROTOCOL_VERSION, encode};
use rtde::{FieldType, NameList, Package, PackageType, Recipe, Request, RtdeError, Value};

use super::fields::{InputField, OutputField, apply_inputs};
use super::sim::UrSim;

/// Who owns each input field across connections (a second owner gets `IN_USE`).
pub type InputOwners = HashMap<InputField, u64>;

#[derive(Debug)]
struct OutputSetup {
    recipe: Recipe,
    fields: Vec<OutputField>,
    every_cycles: u64,
}

#[derive(Debug)]
struct InputSetup {
    recipe: Recipe,
    fields: Vec<InputField>,
}

/// The controller side of one connection.
#[derive(Debug)]
pub struct RtdeSession {
    id: u64,
    output: Option<OutputSetup>,
    inputs: Vec<InputSetup>,
    started: bool,
    values: Vec<Value>,
}

/// Highest output frequency of a CB3, Hz.
pub const MAX_FREQUENCY: f64 = 125.0;

impl RtdeSession {
    /// A session; `id` must be unique among live connections.
    pub fn new(id: u64) -> Self {
        Self {
            id,
            output: None,
            inputs: Vec::new(),
            started: false,
            values: Vec::new(),
        }
    }

    /// Whether data packages flow.
    pub fn started(&self) -> bool {
        self.started
    }

    /// Handles one request; appends the reply (if any) to `out`. An error means the
    /// connection must close.
    pub fn handle(
        &mut self,
        pkg: Package<'_>,
        sim: &mut UrSim,
        owners: &mut InputOwners,
        out: &mut Vec<u8>,
    ) -> Result<(), RtdeError> {
        let mut buf = [0u8; rtde::wire::MAX_PACKAGE_LEN];
        let n = match Request::decode(pkg.ty, pkg.payload)? {
            Request::ProtocolVersion(v) => encode::accepted(
                &mut buf,
                PackageType::RequestProtocolVersion,
                v == PROTOCOL_VERSION,
            )?,
            Request::ControllerVersion => {
                encode::controller_version(&mut buf, &sim.config().version)?
            }
            Request::SetupOutputs { frequency, names } => {
                self.setup_outputs(frequency, &names, &mut buf)?
            }
            Request::SetupInputs(names) => self.setup_inputs(&names, owners, &mut buf)?,
            Request::Start => {
                self.started = self.output.is_some();
                encode::accepted(&mut buf, PackageType::Start, self.started)?
            }
            Request::Pause => {
                self.started = false;
                encode::accepted(&mut buf, PackageType::Pause, true)?
            }
            Request::Data { recipe_id, payload } => {
                self.apply_data(recipe_id, payload, sim)?;
                0
            }
            Request::Text { .. } => 0,
        };
        out.extend_from_slice(&buf[..n]);
        Ok(())
    }

    /// `O`: takes the output recipe when every name is known, the frequency is in range and
    /// no data flows yet; encodes the reply (recipe 1, or 0 when refused) into `buf`.
    fn setup_outputs(
        &mut self,
        frequency: f64,
        names: &NameList<'_>,
        buf: &mut [u8],
    ) -> Result<usize, RtdeError> {
        let fields: Vec<Option<OutputField>> = names.iter().map(OutputField::lookup).collect();
        let types: Vec<FieldType> = fields
            .iter()
            .map(|f| f.map_or(FieldType::NotFound, |f| f.field_type()))
            .collect();
        let ok_freq = frequency.is_finite() && frequency > 0.0 && frequency <= MAX_FREQUENCY;
        let usable =
            !fields.is_empty() && fields.iter().all(Option::is_some) && ok_freq && !self.started;
        let id = if usable {
            self.output = Some(OutputSetup {
                recipe: Recipe::new(1, &types)?,
                fields: fields.into_iter().flatten().collect(),
                every_cycles: (MAX_FREQUENCY / frequency).floor().max(1.0) as u64,
            });
            1
        } else {
            0
        };
        encode::setup_reply(buf, PackageType::SetupOutputs, id, &types)
    }

    /// `I`: adds an input recipe when every name is known and owned by no other connection
    /// (those then belong to this one); encodes the reply (the recipe's id, or 0 when
    /// refused) into `buf`.
    fn setup_inputs(
        &mut self,
        names: &NameList<'_>,
        owners: &mut InputOwners,
        buf: &mut [u8],
    ) -> Result<usize, RtdeError> {
        let fields: Vec<Option<InputField>> = names.iter().map(InputField::lookup).collect();
        let types: Vec<FieldType> = fields
            .iter()
            .map(|f| match f {
                None => FieldType::NotFound,
                Some(f) if owners.get(f).is_some_and(|o| *o != self.id) => FieldType::InUse,
                Some(f) => f.field_type(),
            })
            .collect();
        let usable = !fields.is_empty()
            && types.iter().all(|t| t.size().is_some())
            && self.inputs.len() < 255;
        let id = if usable {
            let fields: Vec<InputField> = fields.into_iter().flatten().collect();
            for f in &fields {
                owners.insert(*f, self.id);
            }
            let id = self.inputs.len() as u8 + 1;
            self.inputs.push(InputSetup {
                recipe: Recipe::new(id, &types)?,
                fields,
            });
            id
        } else {
            0
        };
        encode::setup_reply(buf, PackageType::SetupInputs, id, &types)
    }

    /// `U`: decodes the data of input recipe `recipe_id` and applies it to the simulator now.
    fn apply_data(
        &mut self,
        recipe_id: u8,
        payload: &[u8],
        sim: &mut UrSim,
    ) -> Result<(), RtdeError> {
        let input = recipe_id
            .checked_sub(1)
            .and_then(|i| self.inputs.get(i as usize))
            .ok_or(RtdeError::UnknownRecipe(recipe_id))?;
        self.values.clear();
        self.values.resize(input.fields.len(), Value::Int32(0));
        input.recipe.decode_values(payload, &mut self.values)?;
        let now = sim.now_ns();
        apply_inputs(sim, &input.fields, &self.values, now);
        Ok(())
    }

    /// Whether an output package is due after controller cycle `cycle`.
    pub fn output_due(&self, cycle: u64) -> bool {
        self.started
            && self
                .output
                .as_ref()
                .is_some_and(|o| cycle.is_multiple_of(o.every_cycles))
    }

    /// Encodes the output data package from the simulator's state into `out`.
    pub fn encode_output(&mut self, sim: &UrSim, out: &mut [u8]) -> Result<usize, RtdeError> {
        let o = self
            .output
            .as_ref()
            .ok_or(RtdeError::Unexpected("no output recipe"))?;
        let mut w = o.recipe.writer(out)?;
        for f in &o.fields {
            f.read(sim).write(&mut w)?;
        }
        Ok(w.finish())
    }

    /// Releases this session's inputs.
    pub fn release(&self, owners: &mut InputOwners) {
        owners.retain(|_, o| *o != self.id);
    }
}
