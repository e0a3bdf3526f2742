//! RTDE field types (the type strings of the setup replies) and typed values.

use super::RtdeError;
use super::wire::{Reader, Writer};

/// A field type as RTDE names it in setup replies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum FieldType {
    /// `BOOL`, 1 byte.
    Bool,
    /// `UINT8`, 1 byte.
    Uint8,
    /// `UINT32`, 4 bytes.
    Uint32,
    /// `INT32`, 4 bytes.
    Int32,
    /// `UINT64`, 8 bytes.
    Uint64,
    /// `DOUBLE`, 8 bytes.
    Double,
    /// `VECTOR3D`, 3 doubles.
    Vector3d,
    /// `VECTOR6D`, 6 doubles.
    Vector6d,
    /// `VECTOR6INT32`, 6 int32.
    Vector6Int32,
    /// `VECTOR6UINT32`, 6 uint32.
    Vector6Uint32,
    /// `NOT_FOUND`: the controller does not know the name; the recipe is unusable.
    NotFound,
    /// `IN_USE`: the input is owned by another client or a fieldbus; the recipe is unusable.
    InUse,
}

impl FieldType {
    /// Every type, in the order of the RTDE guide.
    pub const ALL: [FieldType; 12] = [
        FieldType::Bool,
        FieldType::Uint8,
        FieldType::Uint32,
        FieldType::Int32,
        FieldType::Uint64,
        FieldType::Double,
        FieldType::Vector3d,
        FieldType::Vector6d,
        FieldType::Vector6Int32,
        FieldType::Vector6Uint32,
        FieldType::NotFound,
        FieldType::InUse,
    ];

    /// The type string on the wire.
    pub fn name(self) -> &'static str {
        match self {
            FieldType::Bool => "BOOL",
            FieldType::Uint8 => "UINT8",
            FieldType::Uint32 => "UINT32",
            FieldType::Int32 => "INT32",
            FieldType::Uint64 => "UINT64",
            FieldType::Double => "DOUBLE",
            FieldType::Vector3d => "VECTOR3D",
            FieldType::Vector6d => "VECTOR6D",
            FieldType::Vector6Int32 => "VECTOR6INT32",
            FieldType::Vector6Uint32 => "VECTOR6UINT32",
            FieldType::NotFound => "NOT_FOUND",
            FieldType::InUse => "IN_USE",
        }
    }

    /// Parses a type string (exact, upper case as the controller sends it).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s)
    }

    /// Encoded size in bytes; `None` for `NOT_FOUND` and `IN_USE`, which carry no data.
    pub fn size(self) -> Option<usize> {
        Some(match self {
            FieldType::Bool | FieldType::Uint8 => 1,
            FieldType::Uint32 | FieldType::Int32 => 4,
            FieldType::Uint64 | FieldType::Double => 8,
            FieldType::Vector3d => 24,
            FieldType::Vector6d => 48,
            FieldType::Vector6Int32 | FieldType::Vector6Uint32 => 24,
            FieldType::NotFound | FieldType::InUse => return None,
        })
    }
}

/// One typed value of a data package.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// `BOOL`.
    Bool(bool),
    /// `UINT8`.
    Uint8(u8),
    /// `UINT32`.
    Uint32(u32),
    /// `INT32`.
    Int32(i32),
    /// `UINT64`.
    Uint64(u64),
    /// `DOUBLE`.
    Double(f64),
    /// `VECTOR3D`.
    Vector3d([f64; 3]),
    /// `VECTOR6D`.
    Vector6d([f64; 6]),
    /// `VECTOR6INT32`.
    Vector6Int32([i32; 6]),
    /// `VECTOR6UINT32`.
    Vector6Uint32([u32; 6]),
}

impl Value {
    /// The value's type.
    pub fn field_type(&self) -> FieldType {
        match self {
            Value::Bool(_) => FieldType::Bool,
            Value::Uint8(_) => FieldType::Uint8,
            Value::Uint32(_) => FieldType::Uint32,
            Value::Int32(_) => FieldType::Int32,
            Value::Uint64(_) => FieldType::Uint64,
            Value::Double(_) => FieldType::Double,
            Value::Vector3d(_) => FieldType::Vector3d,
            Value::Vector6d(_) => FieldType::Vector6d,
            Value::Vector6Int32(_) => FieldType::Vector6Int32,
            Value::Vector6Uint32(_) => FieldType::Vector6Uint32,
        }
    }

    /// The zero value of a type; `None` for `NOT_FOUND` / `IN_USE`.
    pub fn zero(ty: FieldType) -> Option<Self> {
        Some(match ty {
            FieldType::Bool => Value::Bool(false),
            FieldType::Uint8 => Value::Uint8(0),
            FieldType::Uint32 => Value::Uint32(0),
            FieldType::Int32 => Value::Int32(0),
            FieldType::Uint64 => Value::Uint64(0),
            FieldType::Double => Value::Double(0.0),
            FieldType::Vector3d => Value::Vector3d([0.0; 3]),
            FieldType::Vector6d => Value::Vector6d([0.0; 6]),
            FieldType::Vector6Int32 => Value::Vector6Int32([0; 6]),
            FieldType::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
            FieldType::NotFound | FieldType::InUse => return None,
        })
    }

    /// Reads a value of type `ty`.
    pub fn read(ty: FieldType, r: &mut Reader<'_>) -> Result<Self, RtdeError> {
        Ok(match ty {
            FieldType::Bool => Value::Bool(r.u8()? != 0),
            FieldType::Uint8 => Value::Uint8(r.u8()?),
            FieldType::Uint32 => Value::Uint32(r.u32()?),
            FieldType::Int32 => Value::Int32(r.i32()?),
            FieldType::Uint64 => Value::Uint64(r.u64()?),
            FieldType::Double => Value::Double(r.f64()?),
            FieldType::Vector3d => Value::Vector3d(r.vec3()?),
            FieldType::Vector6d => Value::Vector6d(r.vec6()?),
            FieldType::Vector6Int32 => {
                let mut v = [0i32; 6];
                for x in &mut v {
                    *x = r.i32()?;
                }
                Value::Vector6Int32(v)
            }
            FieldType::Vector6Uint32 => {
                let mut v = [0u32; 6];
                for x in &mut v {
                    *x = r.u32()?;
                }
                Value::Vector6Uint32(v)
            }
            FieldType::NotFound | FieldType::InUse => return Err(RtdeError::UnusableRecipe),
        })
    }

    /// Writes the value.
    pub fn write(&self, w: &mut Writer<'_>) -> Result<(), RtdeError> {
        match *self {
            Value::Bool(b) => w.u8(b as u8),
            Value::Uint8(v) => w.u8(v),
            Value::Uint32(v) => w.u32(v),
            Value::Int32(v) => w.i32(v),
            Value::Uint64(v) => w.u64(v),
            Value::Double(v) => w.f64(v),
            Value::Vector3d(v) => v.iter().try_for_each(|x| w.f64(*x)),
            Value::Vector6d(v) => w.vec6(&v),
            Value::Vector6Int32(v) => v.iter().try_for_each(|x| w.i32(*x)),
            Value::Vector6Uint32(v) => v.iter().try_for_each(|x| w.u32(*x)),
        }
    }
}
