//! Control messages of protocol v2 in both directions: encoders into caller buffers and
//! decoders that borrow from the payload (no allocation either way).

use super::RtdeError;
use super::types::FieldType;
use super::wire::{PackageType, Reader, Writer};

/// The protocol version this codec speaks.
pub const PROTOCOL_VERSION: u16 = 2;

/// Text message level: exception.
pub const MESSAGE_EXCEPTION: u8 = 0;
/// Text message level: error.
pub const MESSAGE_ERROR: u8 = 1;
/// Text message level: warning.
pub const MESSAGE_WARNING: u8 = 2;
/// Text message level: info.
pub const MESSAGE_INFO: u8 = 3;

/// The controller (URControl) version, the reply to `v`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ControllerVersion {
    /// Major (3 = CB3, 5 = e-Series).
    pub major: u32,
    /// Minor.
    pub minor: u32,
    /// Bug fix.
    pub bugfix: u32,
    /// Build.
    pub build: u32,
}

/// A comma-separated list of names as set-up packages carry it; empty names (a trailing comma,
/// as `ur-rtde` sends) are skipped and surrounding white space is trimmed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NameList<'a>(pub &'a str);

impl<'a> NameList<'a> {
    /// The names.
    pub fn iter(&self) -> impl Iterator<Item = &'a str> + 'a {
        self.0.split(',').map(str::trim).filter(|s| !s.is_empty())
    }
    /// How many names.
    pub fn len(&self) -> usize {
        self.iter().count()
    }
    /// No names at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A comma-separated list of type strings from a set-up reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TypeList<'a>(pub &'a str);

impl<'a> TypeList<'a> {
    /// The types; an unknown type string is an error.
    pub fn iter(&self) -> impl Iterator<Item = Result<FieldType, RtdeError>> + 'a {
        self.0
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| FieldType::parse(s).ok_or(RtdeError::UnknownFieldType))
    }
}

fn utf8(b: &[u8]) -> Result<&str, RtdeError> {
    std::str::from_utf8(b).map_err(|_| RtdeError::BadText)
}

/// A package as the controller receives it from a client.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Request<'a> {
    /// `V`.
    ProtocolVersion(u16),
    /// `v`.
    ControllerVersion,
    /// `O`: frequency (Hz) and output names.
    SetupOutputs {
        /// Requested output frequency, Hz.
        frequency: f64,
        /// Output names.
        names: NameList<'a>,
    },
    /// `I`: input names.
    SetupInputs(NameList<'a>),
    /// `S`.
    Start,
    /// `P`.
    Pause,
    /// `U`: data for an input recipe.
    Data {
        /// Recipe id.
        recipe_id: u8,
        /// Field bytes in recipe order.
        payload: &'a [u8],
    },
    /// `M` from a client.
    Text {
        /// Message.
        message: &'a str,
        /// Source.
        source: &'a str,
        /// Level (0 exception … 3 info).
        level: u8,
    },
}

impl<'a> Request<'a> {
    /// Decodes a client package.
    pub fn decode(ty: PackageType, payload: &'a [u8]) -> Result<Self, RtdeError> {
        let mut r = Reader::new(payload);
        let req = match ty {
            PackageType::RequestProtocolVersion => Request::ProtocolVersion(r.u16()?),
            PackageType::GetControllerVersion => Request::ControllerVersion,
            PackageType::SetupOutputs => {
                let frequency = r.f64()?;
                Request::SetupOutputs {
                    frequency,
                    names: NameList(utf8(r.rest())?),
                }
            }
            PackageType::SetupInputs => Request::SetupInputs(NameList(utf8(r.rest())?)),
            PackageType::Start => Request::Start,
            PackageType::Pause => Request::Pause,
            PackageType::DataPackage => Request::Data {
                recipe_id: r.u8()?,
                payload: r.rest(),
            },
            PackageType::TextMessage => {
                let (message, source, level) = decode_text(&mut r)?;
                Request::Text {
                    message,
                    source,
                    level,
                }
            }
        };
        r.finish()?;
        Ok(req)
    }
}

fn decode_text<'a>(r: &mut Reader<'a>) -> Result<(&'a str, &'a str, u8), RtdeError> {
    let n = r.u8()? as usize;
    let message = utf8(r.bytes(n)?)?;
    let n = r.u8()? as usize;
    let source = utf8(r.bytes(n)?)?;
    let level = r.u8()?;
    Ok((message, source, level))
}

/// A package as a client receives it from the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reply<'a> {
    /// Reply to `V`.
    ProtocolVersion(bool),
    /// Reply to `v`.
    ControllerVersion(ControllerVersion),
    /// Reply to `O`: recipe id and one type per name.
    SetupOutputs {
        /// Recipe id (0 when the controller refused the frequency or the set-up).
        recipe_id: u8,
        /// Types.
        types: TypeList<'a>,
    },
    /// Reply to `I`.
    SetupInputs {
        /// Recipe id.
        recipe_id: u8,
        /// Types.
        types: TypeList<'a>,
    },
    /// Reply to `S`.
    Start(bool),
    /// Reply to `P`.
    Pause(bool),
    /// `U`: an output data package.
    Data {
        /// Recipe id.
        recipe_id: u8,
        /// Field bytes in recipe order.
        payload: &'a [u8],
    },
    /// `M`.
    Text {
        /// Message.
        message: &'a str,
        /// Source.
        source: &'a str,
        /// Level (0 exception … 3 info).
        level: u8,
    },
}

impl<'a> Reply<'a> {
    /// Decodes a controller package.
    pub fn decode(ty: PackageType, payload: &'a [u8]) -> Result<Self, RtdeError> {
        let mut r = Reader::new(payload);
        let rep = match ty {
            PackageType::RequestProtocolVersion => Reply::ProtocolVersion(r.u8()? != 0),
            PackageType::GetControllerVersion => Reply::ControllerVersion(ControllerVersion {
                major: r.u32()?,
                minor: r.u32()?,
                bugfix: r.u32()?,
                build: r.u32()?,
            }),
            PackageType::SetupOutputs => Reply::SetupOutputs {
                recipe_id: r.u8()?,
                types: TypeList(utf8(r.rest())?),
            },
            PackageType::SetupInputs => Reply::SetupInputs {
                recipe_id: r.u8()?,
                types: TypeList(utf8(r.rest())?),
            },
            PackageType::Start => Reply::Start(r.u8()? != 0),
            PackageType::Pause => Reply::Pause(r.u8()? != 0),
            PackageType::DataPackage => Reply::Data {
                recipe_id: r.u8()?,
                payload: r.rest(),
            },
            PackageType::TextMessage => {
                let (message, source, level) = decode_text(&mut r)?;
                Reply::Text {
                    message,
                    source,
                    level,
                }
            }
        };
        r.finish()?;
        Ok(rep)
    }
}

fn names(w: &mut Writer<'_>, names: &[&str]) -> Result<(), RtdeError> {
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            w.u8(b',')?;
        }
        w.bytes(n.as_bytes())?;
    }
    Ok(())
}

/// Encoders; each writes one whole package into `out` and returns its length.
pub mod encode {
    use super::*;

    /// `V` with a version.
    pub fn request_protocol_version(out: &mut [u8], version: u16) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, PackageType::RequestProtocolVersion)?;
        w.u16(version)?;
        Ok(w.finish())
    }
    /// `v`.
    pub fn get_controller_version(out: &mut [u8]) -> Result<usize, RtdeError> {
        Ok(Writer::package(out, PackageType::GetControllerVersion)?.finish())
    }
    /// `O` with frequency and names.
    pub fn setup_outputs(
        out: &mut [u8],
        frequency: f64,
        list: &[&str],
    ) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, PackageType::SetupOutputs)?;
        w.f64(frequency)?;
        names(&mut w, list)?;
        Ok(w.finish())
    }
    /// `I` with names.
    pub fn setup_inputs(out: &mut [u8], list: &[&str]) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, PackageType::SetupInputs)?;
        names(&mut w, list)?;
        Ok(w.finish())
    }
    /// `S` or `P` request (no payload).
    pub fn start(out: &mut [u8]) -> Result<usize, RtdeError> {
        Ok(Writer::package(out, PackageType::Start)?.finish())
    }
    /// `P` request.
    pub fn pause(out: &mut [u8]) -> Result<usize, RtdeError> {
        Ok(Writer::package(out, PackageType::Pause)?.finish())
    }
    /// A reply carrying one `accepted` byte (`V`, `S`, `P`).
    pub fn accepted(out: &mut [u8], ty: PackageType, ok: bool) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, ty)?;
        w.u8(ok as u8)?;
        Ok(w.finish())
    }
    /// Reply to `v`.
    pub fn controller_version(out: &mut [u8], v: &ControllerVersion) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, PackageType::GetControllerVersion)?;
        for x in [v.major, v.minor, v.bugfix, v.build] {
            w.u32(x)?;
        }
        Ok(w.finish())
    }
    /// Reply to `O` or `I`: recipe id and types.
    pub fn setup_reply(
        out: &mut [u8],
        ty: PackageType,
        recipe_id: u8,
        types: &[FieldType],
    ) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, ty)?;
        w.u8(recipe_id)?;
        for (i, t) in types.iter().enumerate() {
            if i > 0 {
                w.u8(b',')?;
            }
            w.bytes(t.name().as_bytes())?;
        }
        Ok(w.finish())
    }
    /// `M` text message (fields longer than 255 bytes are cut at a character boundary).
    pub fn text(
        out: &mut [u8],
        message: &str,
        source: &str,
        level: u8,
    ) -> Result<usize, RtdeError> {
        let mut w = Writer::package(out, PackageType::TextMessage)?;
        for s in [message, source] {
            let mut n = s.len().min(255);
            while !s.is_char_boundary(n) {
                n -= 1;
            }
            w.u8(n as u8)?;
            w.bytes(&s.as_bytes()[..n])?;
        }
        w.u8(level)?;
        Ok(w.finish())
    }
}
