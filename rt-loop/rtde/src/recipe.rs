//! Recipes: the ordered field types a set-up reply assigns to a recipe id, and data packages
//! encoded and decoded against them (fixed capacity, no allocation).

use super::RtdeError;
use super::messages::TypeList;
use super::types::{FieldType, Value};
use super::wire::{PackageType, Reader, Writer};

/// Most fields one recipe may hold.
pub const MAX_RECIPE_FIELDS: usize = 128;

/// A recipe: id and field types, in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recipe {
    /// Recipe id the controller assigned.
    pub id: u8,
    types: heapless::Vec<FieldType, MAX_RECIPE_FIELDS>,
    payload_len: usize,
}

impl Recipe {
    /// A recipe from types; `NOT_FOUND` / `IN_USE` make it unusable (an error naming the
    /// first bad field's index).
    pub fn new(id: u8, types: &[FieldType]) -> Result<Self, RtdeError> {
        let mut v = heapless::Vec::new();
        let mut payload_len = 0;
        for (i, t) in types.iter().enumerate() {
            match t.size() {
                Some(n) => payload_len += n,
                None => return Err(RtdeError::FieldUnavailable { index: i, ty: *t }),
            }
            v.push(*t).map_err(|_| RtdeError::RecipeTooLarge)?;
        }
        Ok(Self {
            id,
            types: v,
            payload_len,
        })
    }

    /// A recipe from a set-up reply's type list.
    pub fn from_reply(id: u8, types: TypeList<'_>) -> Result<Self, RtdeError> {
        let mut v: heapless::Vec<FieldType, MAX_RECIPE_FIELDS> = heapless::Vec::new();
        for t in types.iter() {
            v.push(t?).map_err(|_| RtdeError::RecipeTooLarge)?;
        }
        Self::new(id, &v)
    }

    /// Field types in order.
    pub fn types(&self) -> &[FieldType] {
        &self.types
    }

    /// Bytes of field data in one data package (recipe id byte not included).
    pub fn payload_len(&self) -> usize {
        self.payload_len
    }

    /// Checks that a data package's payload (after the recipe id) fits this recipe exactly and
    /// returns a reader over it.
    pub fn reader<'a>(&self, payload: &'a [u8]) -> Result<Reader<'a>, RtdeError> {
        if payload.len() != self.payload_len {
            return Err(RtdeError::DataLength {
                expected: self.payload_len,
                got: payload.len(),
            });
        }
        Ok(Reader::new(payload))
    }

    /// Starts a data package for this recipe in `out`: write the fields in order, then call
    /// [`Writer::finish`].
    pub fn writer<'a>(&self, out: &'a mut [u8]) -> Result<Writer<'a>, RtdeError> {
        let mut w = Writer::package(out, PackageType::DataPackage)?;
        w.u8(self.id)?;
        Ok(w)
    }

    /// Decodes every field into `out` (which must hold `types().len()` values).
    pub fn decode_values(&self, payload: &[u8], out: &mut [Value]) -> Result<(), RtdeError> {
        let mut r = self.reader(payload)?;
        if out.len() < self.types.len() {
            return Err(RtdeError::BufferTooSmall);
        }
        for (t, v) in self.types.iter().zip(out.iter_mut()) {
            *v = Value::read(*t, &mut r)?;
        }
        r.finish()
    }

    /// Encodes a data package from values (each must match its field's type).
    pub fn encode_values(&self, values: &[Value], out: &mut [u8]) -> Result<usize, RtdeError> {
        if values.len() != self.types.len() {
            return Err(RtdeError::ValueCount {
                expected: self.types.len(),
                got: values.len(),
            });
        }
        let mut w = self.writer(out)?;
        for (t, v) in self.types.iter().zip(values) {
            if v.field_type() != *t {
                return Err(RtdeError::TypeMismatch {
                    expected: *t,
                    got: v.field_type(),
                });
            }
            v.write(&mut w)?;
        }
        Ok(w.finish())
    }
}
