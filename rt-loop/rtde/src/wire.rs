//! Big-endian framing: the 3-byte header (`uint16 size`, `uint8 type`), cursors that read and
//! write packed fields into caller buffers, and a stream [`Framer`] that cuts a byte stream into
//! packages. Nothing here allocates after construction.

use super::RtdeError;

/// Header length: `uint16 size` (whole package) + `uint8 type`.
pub const HEADER_LEN: usize = 3;
/// Largest package this codec accepts or writes (the controller's own limit is 4 KiB-ish).
pub const MAX_PACKAGE_LEN: usize = 4096;

/// Package types of protocol v2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum PackageType {
    /// `V`: request protocol version.
    RequestProtocolVersion = b'V',
    /// `v`: get controller (URControl) version.
    GetControllerVersion = b'v',
    /// `M`: text message.
    TextMessage = b'M',
    /// `U`: data package.
    DataPackage = b'U',
    /// `O`: set up outputs.
    SetupOutputs = b'O',
    /// `I`: set up inputs.
    SetupInputs = b'I',
    /// `S`: start.
    Start = b'S',
    /// `P`: pause.
    Pause = b'P',
}

impl PackageType {
    /// The type for a header byte.
    pub fn from_byte(b: u8) -> Result<Self, RtdeError> {
        Ok(match b {
            b'V' => PackageType::RequestProtocolVersion,
            b'v' => PackageType::GetControllerVersion,
            b'M' => PackageType::TextMessage,
            b'U' => PackageType::DataPackage,
            b'O' => PackageType::SetupOutputs,
            b'I' => PackageType::SetupInputs,
            b'S' => PackageType::Start,
            b'P' => PackageType::Pause,
            other => return Err(RtdeError::UnknownPackageType(other)),
        })
    }
}

/// Reads packed big-endian fields from a payload.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// A reader over `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The unread rest, consuming it.
    pub fn rest(&mut self) -> &'a [u8] {
        let r = &self.buf[self.pos..];
        self.pos = self.buf.len();
        r
    }

    /// Takes `n` bytes.
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8], RtdeError> {
        if self.remaining() < n {
            return Err(RtdeError::Truncated);
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], RtdeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.bytes(N)?);
        Ok(a)
    }

    /// `uint8`.
    pub fn u8(&mut self) -> Result<u8, RtdeError> {
        Ok(self.array::<1>()?[0])
    }
    /// `uint16`.
    pub fn u16(&mut self) -> Result<u16, RtdeError> {
        Ok(u16::from_be_bytes(self.array()?))
    }
    /// `uint32`.
    pub fn u32(&mut self) -> Result<u32, RtdeError> {
        Ok(u32::from_be_bytes(self.array()?))
    }
    /// `int32`.
    pub fn i32(&mut self) -> Result<i32, RtdeError> {
        Ok(i32::from_be_bytes(self.array()?))
    }
    /// `uint64`.
    pub fn u64(&mut self) -> Result<u64, RtdeError> {
        Ok(u64::from_be_bytes(self.array()?))
    }
    /// `double`.
    pub fn f64(&mut self) -> Result<f64, RtdeError> {
        Ok(f64::from_be_bytes(self.array()?))
    }
    /// `VECTOR3D`.
    pub fn vec3(&mut self) -> Result<[f64; 3], RtdeError> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
    /// `VECTOR6D`.
    pub fn vec6(&mut self) -> Result<[f64; 6], RtdeError> {
        let mut v = [0.0; 6];
        for x in &mut v {
            *x = self.f64()?;
        }
        Ok(v)
    }

    /// Fails unless everything was read (a size field that lies about the payload).
    pub fn finish(&self) -> Result<(), RtdeError> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(RtdeError::TrailingBytes(self.remaining()))
        }
    }
}

/// Writes one package (header + packed big-endian fields) into a caller buffer.
#[derive(Debug)]
pub struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    /// Starts a package of type `ty` in `buf` (the size is filled in by [`Writer::finish`]).
    pub fn package(buf: &'a mut [u8], ty: PackageType) -> Result<Self, RtdeError> {
        if buf.len() < HEADER_LEN {
            return Err(RtdeError::BufferTooSmall);
        }
        buf[2] = ty as u8;
        Ok(Self {
            buf,
            pos: HEADER_LEN,
        })
    }

    /// Appends raw bytes.
    pub fn bytes(&mut self, b: &[u8]) -> Result<(), RtdeError> {
        let end = self.pos + b.len();
        if end > self.buf.len() || end > MAX_PACKAGE_LEN {
            return Err(RtdeError::BufferTooSmall);
        }
        self.buf[self.pos..end].copy_from_slice(b);
        self.pos = end;
        Ok(())
    }
    /// `uint8`.
    pub fn u8(&mut self, v: u8) -> Result<(), RtdeError> {
        self.bytes(&[v])
    }
    /// `uint16`.
    pub fn u16(&mut self, v: u16) -> Result<(), RtdeError> {
        self.bytes(&v.to_be_bytes())
    }
    /// `uint32`.
    pub fn u32(&mut self, v: u32) -> Result<(), RtdeError> {
        self.bytes(&v.to_be_bytes())
    }
    /// `int32`.
    pub fn i32(&mut self, v: i32) -> Result<(), RtdeError> {
        self.bytes(&v.to_be_bytes())
    }
    /// `uint64`.
    pub fn u64(&mut self, v: u64) -> Result<(), RtdeError> {
        self.bytes(&v.to_be_bytes())
    }
    /// `double`.
    pub fn f64(&mut self, v: f64) -> Result<(), RtdeError> {
        self.bytes(&v.to_be_bytes())
    }
    /// `VECTOR6D`.
    pub fn vec6(&mut self, v: &[f64; 6]) -> Result<(), RtdeError> {
        v.iter().try_for_each(|x| self.f64(*x))
    }

    /// Writes the size into the header; returns the package length.
    pub fn finish(self) -> usize {
        let n = self.pos as u16;
        self.buf[..2].copy_from_slice(&n.to_be_bytes());
        self.pos
    }
}

/// One package cut out of a stream: type and payload (header removed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Package<'a> {
    /// Package type.
    pub ty: PackageType,
    /// Payload after the header.
    pub payload: &'a [u8],
}

/// Cuts a byte stream into packages, with a fixed buffer (no allocation after `new`).
///
/// Feed bytes with [`Framer::space`] + [`Framer::commit`] (read straight from a socket into the
/// buffer) or [`Framer::push`]; take packages with [`Framer::next_package`]. A header whose
/// size is below 3 or above [`MAX_PACKAGE_LEN`], or an unknown type byte, is an error: the
/// stream cannot be resynchronised and the connection must close.
#[derive(Debug)]
pub struct Framer {
    buf: Box<[u8]>,
    start: usize,
    end: usize,
    last: Option<(PackageType, usize, usize)>,
}

impl Default for Framer {
    fn default() -> Self {
        Self::new()
    }
}

impl Framer {
    /// A framer holding up to two maximal packages.
    pub fn new() -> Self {
        Self {
            buf: vec![0u8; 2 * MAX_PACKAGE_LEN].into_boxed_slice(),
            start: 0,
            end: 0,
            last: None,
        }
    }

    /// Bytes buffered and not yet returned as packages.
    pub fn buffered(&self) -> usize {
        self.end - self.start
    }

    fn compact(&mut self) {
        self.last = None;
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
    }

    /// Free space to read into (compacts first); follow with [`Framer::commit`].
    pub fn space(&mut self) -> &mut [u8] {
        self.compact();
        &mut self.buf[self.end..]
    }

    /// Marks `n` bytes written into [`Framer::space`] as received.
    pub fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    /// Copies in as much of `bytes` as fits; returns how many were taken.
    pub fn push(&mut self, bytes: &[u8]) -> usize {
        let space = self.space();
        let n = space.len().min(bytes.len());
        space[..n].copy_from_slice(&bytes[..n]);
        self.commit(n);
        n
    }

    /// Whether a complete package (or a header that is an error) is buffered, so that
    /// [`Framer::next_package`] returns without more bytes.
    pub fn has_package(&self) -> bool {
        let avail = &self.buf[self.start..self.end];
        if avail.len() < HEADER_LEN {
            return false;
        }
        let size = u16::from_be_bytes([avail[0], avail[1]]) as usize;
        !(HEADER_LEN..=MAX_PACKAGE_LEN).contains(&size) || avail.len() >= size
    }

    /// The next complete package, `Ok(None)` if more bytes are needed.
    pub fn next_package(&mut self) -> Result<Option<Package<'_>>, RtdeError> {
        let avail = &self.buf[self.start..self.end];
        if avail.len() < HEADER_LEN {
            return Ok(None);
        }
        let size = u16::from_be_bytes([avail[0], avail[1]]) as usize;
        if !(HEADER_LEN..=MAX_PACKAGE_LEN).contains(&size) {
            return Err(RtdeError::BadSize(size));
        }
        let ty = PackageType::from_byte(avail[2])?;
        if avail.len() < size {
            return Ok(None);
        }
        let s = self.start;
        self.start += size;
        self.last = Some((ty, s + HEADER_LEN, s + size));
        Ok(Some(Package {
            ty,
            payload: &self.buf[s + HEADER_LEN..s + size],
        }))
    }

    /// The package [`Framer::next_package`] returned last, while no bytes were fed since.
    pub fn last_package(&self) -> Option<Package<'_>> {
        self.last.map(|(ty, a, b)| Package {
            ty,
            payload: &self.buf[a..b],
        })
    }

    /// At end of stream: an error if a partial package is left.
    pub fn finish(&self) -> Result<(), RtdeError> {
        if self.buffered() == 0 {
            Ok(())
        } else {
            Err(RtdeError::Truncated)
        }
    }
}
