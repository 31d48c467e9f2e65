//! Framing and package bodies (UR's RTDE guide, "Protocol"). Sans-IO: bytes in, messages out.
//!
//! Every packet is `uint16 size` (whole packet, header included), `uint8 type`, payload, all
//! big-endian. [`PackageBuffer`] copes with several packets per read and packets split across reads.
//! Bodies differ by direction, so there is one message type per direction: [`ClientMsg`] (what a
//! client sends, what a controller decodes) and [`ServerMsg`] (the other way round).

use super::error::CodecError;
use super::types::Reader;

pub const HEADER_LEN: usize = 3;
/// The controller's limit for a comma-separated name list.
pub const MAX_NAMES_LEN: usize = 2048;

/// Package type bytes.
pub mod ptype {
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    pub const GET_URCONTROL_VERSION: u8 = b'v';
    pub const TEXT_MESSAGE: u8 = b'M';
    pub const DATA_PACKAGE: u8 = b'U';
    pub const CONTROL_PACKAGE_SETUP_OUTPUTS: u8 = b'O';
    pub const CONTROL_PACKAGE_SETUP_INPUTS: u8 = b'I';
    pub const CONTROL_PACKAGE_START: u8 = b'S';
    pub const CONTROL_PACKAGE_PAUSE: u8 = b'P';
}

/// Negotiated protocol version; every connection starts at V1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ProtocolVersion {
    #[default]
    V1,
    V2,
}

impl ProtocolVersion {
    pub fn number(self) -> u16 {
        match self {
            ProtocolVersion::V1 => 1,
            ProtocolVersion::V2 => 2,
        }
    }
}

/// `major.minor.bugfix.build` from GET_URCONTROL_VERSION.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ControllerVersion {
    pub major: u32,
    pub minor: u32,
    pub bugfix: u32,
    pub build: u32,
}

impl std::fmt::Display for ControllerVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}.{}.{}", self.major, self.minor, self.bugfix, self.build)
    }
}

/// TEXT_MESSAGE levels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageLevel {
    Exception,
    Error,
    Warning,
    Info,
    Other(u8),
}

impl MessageLevel {
    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => MessageLevel::Exception,
            1 => MessageLevel::Error,
            2 => MessageLevel::Warning,
            3 => MessageLevel::Info,
            o => MessageLevel::Other(o),
        }
    }
    pub fn to_u8(self) -> u8 {
        match self {
            MessageLevel::Exception => 0,
            MessageLevel::Error => 1,
            MessageLevel::Warning => 2,
            MessageLevel::Info => 3,
            MessageLevel::Other(o) => o,
        }
    }
}

/// A TEXT_MESSAGE. v1 controller messages carry no source (empty here).
#[derive(Clone, Debug, PartialEq)]
pub struct TextMessage<'a> {
    pub message: &'a str,
    pub source: &'a str,
    pub level: MessageLevel,
}

/// One complete packet borrowed from a buffer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Package<'a> {
    pub ptype: u8,
    pub payload: &'a [u8],
}

/// Splits the first complete packet off `buf`: `Ok(None)` = need more bytes.
pub fn split_package(buf: &[u8]) -> Result<Option<(Package<'_>, usize)>, CodecError> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let size = u16::from_be_bytes([buf[0], buf[1]]);
    if (size as usize) < HEADER_LEN {
        return Err(CodecError::BadSize(size));
    }
    let size = size as usize;
    if buf.len() < size {
        return Ok(None);
    }
    Ok(Some((Package { ptype: buf[2], payload: &buf[HEADER_LEN..size] }, size)))
}

/// Accumulates stream bytes and hands out whole packets. `buf[start..end]` holds the bytes not
/// yet handed out; the allocation is reused, so steady streaming does not allocate.
#[derive(Debug, Default)]
pub struct PackageBuffer {
    buf: Vec<u8>,
    start: usize,
    end: usize,
}

impl PackageBuffer {
    pub fn with_capacity(n: usize) -> Self {
        Self { buf: vec![0; n], start: 0, end: 0 }
    }

    fn make_room(&mut self, min: usize) {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        if self.buf.len() - self.end < min {
            let n = (self.end + min).max(self.buf.len() * 2);
            self.buf.resize(n, 0);
        }
    }

    pub fn extend(&mut self, bytes: &[u8]) {
        self.make_room(bytes.len());
        self.buf[self.end..self.end + bytes.len()].copy_from_slice(bytes);
        self.end += bytes.len();
    }

    /// A free tail of at least `min` bytes for a direct socket read; then [`PackageBuffer::commit`].
    pub fn spare(&mut self, min: usize) -> &mut [u8] {
        self.make_room(min);
        &mut self.buf[self.end..]
    }

    /// Marks `n` bytes of the last [`PackageBuffer::spare`] as received.
    pub fn commit(&mut self, n: usize) {
        self.end = (self.end + n).min(self.buf.len());
    }

    /// Bytes held that are not yet handed out.
    pub fn pending(&self) -> usize {
        self.end - self.start
    }

    /// The next complete packet, if any. An error means the stream is out of sync: close it.
    pub fn next_package(&mut self) -> Result<Option<Package<'_>>, CodecError> {
        match split_package(&self.buf[self.start..self.end])? {
            None => Ok(None),
            Some((_, used)) => {
                let s = self.start;
                self.start += used;
                if self.start == self.end {
                    self.start = 0;
                    self.end = 0;
                }
                let b = &self.buf[s..s + used];
                Ok(Some(Package { ptype: b[2], payload: &b[HEADER_LEN..] }))
            }
        }
    }
}

/// Appends one packet: header, then whatever `body` writes; fails past 65535 bytes.
pub fn write_packet(out: &mut Vec<u8>, ptype: u8, body: impl FnOnce(&mut Vec<u8>)) -> Result<(), CodecError> {
    let start = out.len();
    out.extend_from_slice(&[0, 0, ptype]);
    body(out);
    let size = out.len() - start;
    if size > u16::MAX as usize {
        out.truncate(start);
        return Err(CodecError::TooLarge(size));
    }
    out[start..start + 2].copy_from_slice(&(size as u16).to_be_bytes());
    Ok(())
}

fn utf8(b: &[u8]) -> Result<&str, CodecError> {
    std::str::from_utf8(b).map_err(|_| CodecError::NotUtf8)
}

/// Splits a name list; empty names (a trailing comma, `a,,b`) are ignored.
pub fn split_names(b: &[u8]) -> Result<Vec<&str>, CodecError> {
    if b.len() > MAX_NAMES_LEN {
        return Err(CodecError::NamesTooLong(b.len()));
    }
    Ok(utf8(b)?.split(',').map(str::trim).filter(|s| !s.is_empty()).collect())
}

/// How many names a setup request's list holds (the non-empty pieces between commas, counted on
/// the raw bytes, after a v2 output request's frequency): what a controller needs to refuse,
/// name by name, a list it cannot decode (over [`MAX_NAMES_LEN`], not UTF-8). `None`: not a
/// setup request, or one too short for its frequency.
pub fn setup_name_count(v: ProtocolVersion, f: Package<'_>) -> Option<usize> {
    let names = match f.ptype {
        ptype::CONTROL_PACKAGE_SETUP_INPUTS => f.payload,
        ptype::CONTROL_PACKAGE_SETUP_OUTPUTS if v == ProtocolVersion::V2 => f.payload.get(8..)?,
        ptype::CONTROL_PACKAGE_SETUP_OUTPUTS => f.payload,
        _ => return None,
    };
    Some(names.split(|&b| b == b',').filter(|n| !n.trim_ascii().is_empty()).count())
}

fn join_names(out: &mut Vec<u8>, names: &[&str]) {
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(n.as_bytes());
    }
}

fn names_len(names: &[&str]) -> usize {
    names.iter().map(|n| n.len()).sum::<usize>() + names.len().saturating_sub(1)
}

fn done(r: &Reader<'_>, package: u8) -> Result<(), CodecError> {
    match r.remaining() {
        0 => Ok(()),
        extra => Err(CodecError::TrailingBytes { package, extra }),
    }
}

fn decode_text_v2<'a>(r: &mut Reader<'a>) -> Result<TextMessage<'a>, CodecError> {
    let n = r.u8()? as usize;
    let message = utf8(r.take(n)?)?;
    let n = r.u8()? as usize;
    let source = utf8(r.take(n)?)?;
    let level = MessageLevel::from_u8(r.u8()?);
    Ok(TextMessage { message, source, level })
}

fn encode_text_v2(out: &mut Vec<u8>, t: &TextMessage<'_>) {
    let m = &t.message.as_bytes()[..t.message.len().min(255)];
    let s = &t.source.as_bytes()[..t.source.len().min(255)];
    out.push(m.len() as u8);
    out.extend_from_slice(m);
    out.push(s.len() as u8);
    out.extend_from_slice(s);
    out.push(t.level.to_u8());
}

/// Client -> controller.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientMsg<'a> {
    RequestProtocolVersion(u16),
    GetUrcontrolVersion,
    /// `frequency` is present in v2 only.
    SetupOutputs {
        frequency: Option<f64>,
        names: Vec<&'a str>,
    },
    SetupInputs {
        names: Vec<&'a str>,
    },
    Start,
    Pause,
    /// Clients send the v2 layout (length-prefixed message and source, level).
    Text(TextMessage<'a>),
    /// Input data: recipe id + fields packed in recipe order (the id is present in v1 too: a
    /// client may hold several input recipes).
    Data {
        recipe_id: u8,
        fields: &'a [u8],
    },
}

impl<'a> ClientMsg<'a> {
    /// Decodes one packet as a controller does at protocol version `v`.
    pub fn decode(v: ProtocolVersion, f: Package<'a>) -> Result<Self, CodecError> {
        let mut r = Reader::new(f.payload);
        let m = match f.ptype {
            ptype::REQUEST_PROTOCOL_VERSION => ClientMsg::RequestProtocolVersion(r.u16()?),
            ptype::GET_URCONTROL_VERSION => ClientMsg::GetUrcontrolVersion,
            ptype::CONTROL_PACKAGE_SETUP_OUTPUTS => {
                let frequency = match v {
                    ProtocolVersion::V2 => Some(r.f64()?),
                    ProtocolVersion::V1 => None,
                };
                ClientMsg::SetupOutputs { frequency, names: split_names(r.rest())? }
            }
            ptype::CONTROL_PACKAGE_SETUP_INPUTS => ClientMsg::SetupInputs { names: split_names(r.rest())? },
            ptype::CONTROL_PACKAGE_START => ClientMsg::Start,
            ptype::CONTROL_PACKAGE_PAUSE => ClientMsg::Pause,
            ptype::TEXT_MESSAGE => ClientMsg::Text(decode_text_v2(&mut r)?),
            ptype::DATA_PACKAGE => ClientMsg::Data { recipe_id: r.u8()?, fields: r.rest() },
            t => return Err(CodecError::UnknownType(t)),
        };
        done(&r, f.ptype)?;
        Ok(m)
    }

    /// Appends the packet as a client sends it at protocol version `v`.
    pub fn encode(&self, v: ProtocolVersion, out: &mut Vec<u8>) -> Result<(), CodecError> {
        match self {
            ClientMsg::RequestProtocolVersion(n) => {
                write_packet(out, ptype::REQUEST_PROTOCOL_VERSION, |o| o.extend_from_slice(&n.to_be_bytes()))
            }
            ClientMsg::GetUrcontrolVersion => write_packet(out, ptype::GET_URCONTROL_VERSION, |_| {}),
            ClientMsg::SetupOutputs { frequency, names } => {
                check_names(names)?;
                write_packet(out, ptype::CONTROL_PACKAGE_SETUP_OUTPUTS, |o| {
                    if v == ProtocolVersion::V2 {
                        o.extend_from_slice(&frequency.unwrap_or(125.0).to_be_bytes());
                    }
                    join_names(o, names);
                })
            }
            ClientMsg::SetupInputs { names } => {
                check_names(names)?;
                write_packet(out, ptype::CONTROL_PACKAGE_SETUP_INPUTS, |o| join_names(o, names))
            }
            ClientMsg::Start => write_packet(out, ptype::CONTROL_PACKAGE_START, |_| {}),
            ClientMsg::Pause => write_packet(out, ptype::CONTROL_PACKAGE_PAUSE, |_| {}),
            ClientMsg::Text(t) => write_packet(out, ptype::TEXT_MESSAGE, |o| encode_text_v2(o, t)),
            ClientMsg::Data { recipe_id, fields } => write_packet(out, ptype::DATA_PACKAGE, |o| {
                o.push(*recipe_id);
                o.extend_from_slice(fields);
            }),
        }
    }
}

fn check_names(names: &[&str]) -> Result<(), CodecError> {
    match names_len(names) {
        n if n > MAX_NAMES_LEN => Err(CodecError::NamesTooLong(n)),
        _ => Ok(()),
    }
}

/// Controller -> client.
#[derive(Clone, Debug, PartialEq)]
pub enum ServerMsg<'a> {
    ProtocolVersion {
        accepted: bool,
    },
    UrcontrolVersion(ControllerVersion),
    Text(TextMessage<'a>),
    /// Types in request order (or `NOT_FOUND`); the recipe id is present in v2 only.
    SetupOutputs {
        recipe_id: Option<u8>,
        types: Vec<&'a str>,
    },
    /// Types (or `NOT_FOUND` / `IN_USE`) and the recipe's id. A refused recipe also has an id
    /// (ur-sim: the next one in request order, as for an accepted one); 0 names no recipe.
    SetupInputs {
        recipe_id: u8,
        types: Vec<&'a str>,
    },
    Start {
        accepted: bool,
    },
    Pause {
        accepted: bool,
    },
    /// Output data; the recipe id is present in v2 only.
    Data {
        recipe_id: Option<u8>,
        fields: &'a [u8],
    },
}

impl<'a> ServerMsg<'a> {
    /// Decodes one packet as a client does at protocol version `v`.
    pub fn decode(v: ProtocolVersion, f: Package<'a>) -> Result<Self, CodecError> {
        let mut r = Reader::new(f.payload);
        let v2 = v == ProtocolVersion::V2;
        let m = match f.ptype {
            ptype::REQUEST_PROTOCOL_VERSION => ServerMsg::ProtocolVersion { accepted: r.u8()? != 0 },
            ptype::GET_URCONTROL_VERSION => ServerMsg::UrcontrolVersion(ControllerVersion {
                major: r.u32()?,
                minor: r.u32()?,
                bugfix: r.u32()?,
                build: r.u32()?,
            }),
            ptype::TEXT_MESSAGE if v2 => ServerMsg::Text(decode_text_v2(&mut r)?),
            ptype::TEXT_MESSAGE => {
                let level = MessageLevel::from_u8(r.u8()?);
                ServerMsg::Text(TextMessage { message: utf8(r.rest())?, source: "", level })
            }
            ptype::CONTROL_PACKAGE_SETUP_OUTPUTS => {
                let recipe_id = if v2 { Some(r.u8()?) } else { None };
                ServerMsg::SetupOutputs { recipe_id, types: split_names(r.rest())? }
            }
            ptype::CONTROL_PACKAGE_SETUP_INPUTS => {
                ServerMsg::SetupInputs { recipe_id: r.u8()?, types: split_names(r.rest())? }
            }
            ptype::CONTROL_PACKAGE_START => ServerMsg::Start { accepted: r.u8()? != 0 },
            ptype::CONTROL_PACKAGE_PAUSE => ServerMsg::Pause { accepted: r.u8()? != 0 },
            ptype::DATA_PACKAGE => {
                let recipe_id = if v2 { Some(r.u8()?) } else { None };
                ServerMsg::Data { recipe_id, fields: r.rest() }
            }
            t => return Err(CodecError::UnknownType(t)),
        };
        done(&r, f.ptype)?;
        Ok(m)
    }

    /// Appends the packet as a controller sends it at protocol version `v`.
    pub fn encode(&self, v: ProtocolVersion, out: &mut Vec<u8>) -> Result<(), CodecError> {
        let v2 = v == ProtocolVersion::V2;
        match self {
            ServerMsg::ProtocolVersion { accepted } => {
                write_packet(out, ptype::REQUEST_PROTOCOL_VERSION, |o| o.push(*accepted as u8))
            }
            ServerMsg::UrcontrolVersion(c) => write_packet(out, ptype::GET_URCONTROL_VERSION, |o| {
                for x in [c.major, c.minor, c.bugfix, c.build] {
                    o.extend_from_slice(&x.to_be_bytes());
                }
            }),
            ServerMsg::Text(t) => write_packet(out, ptype::TEXT_MESSAGE, |o| {
                if v2 {
                    encode_text_v2(o, t)
                } else {
                    o.push(t.level.to_u8());
                    o.extend_from_slice(t.message.as_bytes());
                }
            }),
            ServerMsg::SetupOutputs { recipe_id, types } => {
                write_packet(out, ptype::CONTROL_PACKAGE_SETUP_OUTPUTS, |o| {
                    if v2 {
                        o.push(recipe_id.unwrap_or(0));
                    }
                    join_names(o, types);
                })
            }
            ServerMsg::SetupInputs { recipe_id, types } => {
                write_packet(out, ptype::CONTROL_PACKAGE_SETUP_INPUTS, |o| {
                    o.push(*recipe_id);
                    join_names(o, types);
                })
            }
            ServerMsg::Start { accepted } => {
                write_packet(out, ptype::CONTROL_PACKAGE_START, |o| o.push(*accepted as u8))
            }
            ServerMsg::Pause { accepted } => {
                write_packet(out, ptype::CONTROL_PACKAGE_PAUSE, |o| o.push(*accepted as u8))
            }
            ServerMsg::Data { recipe_id, fields } => write_packet(out, ptype::DATA_PACKAGE, |o| {
                if v2 {
                    o.push(recipe_id.unwrap_or(0));
                }
                o.extend_from_slice(fields);
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
    }

    #[test]
    fn guide_example_bytes() {
        let mut o = Vec::new();
        ClientMsg::RequestProtocolVersion(2).encode(ProtocolVersion::V1, &mut o).unwrap();
        assert_eq!(o, hex("00 05 56 00 02"));
        o.clear();
        ClientMsg::GetUrcontrolVersion.encode(ProtocolVersion::V2, &mut o).unwrap();
        assert_eq!(o, hex("00 03 76"));
        o.clear();
        ClientMsg::SetupOutputs { frequency: Some(500.0), names: vec!["timestamp", "actual_q"] }
            .encode(ProtocolVersion::V2, &mut o)
            .unwrap();
        let mut want = hex("00 1d 4f 407f400000000000");
        want.extend_from_slice(b"timestamp,actual_q");
        assert_eq!(o, want);
        o.clear();
        ServerMsg::SetupOutputs { recipe_id: Some(1), types: vec!["DOUBLE", "VECTOR6D"] }
            .encode(ProtocolVersion::V2, &mut o)
            .unwrap();
        let mut want = hex("00 13 4f 01");
        want.extend_from_slice(b"DOUBLE,VECTOR6D");
        assert_eq!(o, want);
        o.clear();
        ServerMsg::UrcontrolVersion(ControllerVersion { major: 5, minor: 11, bugfix: 0, build: 0 })
            .encode(ProtocolVersion::V2, &mut o)
            .unwrap();
        assert_eq!(o, hex("00 13 76 00000005 0000000b 00000000 00000000"));
    }

    #[test]
    fn framing_batched_and_split() {
        let mut all = Vec::new();
        ServerMsg::ProtocolVersion { accepted: true }.encode(ProtocolVersion::V1, &mut all).unwrap();
        ServerMsg::Start { accepted: true }.encode(ProtocolVersion::V2, &mut all).unwrap();
        // one byte at a time
        let mut fb = PackageBuffer::default();
        let mut got = Vec::new();
        for b in &all {
            fb.extend(std::slice::from_ref(b));
            while let Some(f) = fb.next_package().unwrap() {
                got.push((f.ptype, f.payload.to_vec()));
            }
        }
        assert_eq!(got, vec![(b'V', vec![1]), (b'S', vec![1])]);
        // all at once
        let mut fb = PackageBuffer::default();
        fb.extend(&all);
        assert_eq!(fb.next_package().unwrap().unwrap().ptype, b'V');
        assert_eq!(fb.next_package().unwrap().unwrap().ptype, b'S');
        assert!(fb.next_package().unwrap().is_none());
    }

    #[test]
    fn bad_bytes_are_errors() {
        assert_eq!(split_package(&[0, 2, b'V']), Err(CodecError::BadSize(2)));
        let f = Package { ptype: b'V', payload: &[0] };
        assert!(ClientMsg::decode(ProtocolVersion::V1, f).is_err());
        let f = Package { ptype: b'x', payload: &[] };
        assert_eq!(ServerMsg::decode(ProtocolVersion::V1, f), Err(CodecError::UnknownType(b'x')));
        let f = Package { ptype: b'S', payload: &[1, 2] };
        assert!(matches!(ServerMsg::decode(ProtocolVersion::V1, f), Err(CodecError::TrailingBytes { .. })));
        let f = Package { ptype: b'O', payload: &[1, 0xff, 0xfe] };
        assert_eq!(ServerMsg::decode(ProtocolVersion::V2, f), Err(CodecError::NotUtf8));
    }

    #[test]
    fn setup_name_count_counts_raw_names() {
        let f = |ptype, payload| Package { ptype, payload };
        let long = vec![b'a'; 3000];
        assert_eq!(setup_name_count(ProtocolVersion::V1, f(b'I', &long)), Some(1));
        assert_eq!(setup_name_count(ProtocolVersion::V1, f(b'I', b"a,,\xff\xfe, ,b,")), Some(3));
        let mut o = 500.0f64.to_be_bytes().to_vec();
        o.extend_from_slice(b"x,y");
        assert_eq!(setup_name_count(ProtocolVersion::V2, f(b'O', &o)), Some(2));
        assert_eq!(setup_name_count(ProtocolVersion::V1, f(b'O', &o)), Some(2));
        assert_eq!(setup_name_count(ProtocolVersion::V2, f(b'O', &o[..7])), None);
        assert_eq!(setup_name_count(ProtocolVersion::V2, f(b'U', b"a")), None);
    }

    #[test]
    fn empty_names_are_ignored() {
        assert_eq!(split_names(b"a,b,").unwrap(), vec!["a", "b"]);
        assert_eq!(split_names(b",,a").unwrap(), vec!["a"]);
        assert!(split_names(&[b'a'; 2049]).is_err());
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(data in proptest::collection::vec(proptest::num::u8::ANY, 0..600), split in 1usize..64) {
            for v in [ProtocolVersion::V1, ProtocolVersion::V2] {
                let mut fb = PackageBuffer::with_capacity(8);
                'outer: for c in data.chunks(split) {
                    fb.extend(c);
                    loop {
                        match fb.next_package() {
                            Ok(Some(f)) => {
                                let _ = ServerMsg::decode(v, f);
                                let _ = ClientMsg::decode(v, f);
                                let _ = crate::rtde::state::decode_state(f.payload);
                            }
                            Ok(None) => break,
                            Err(_) => break 'outer,
                        }
                    }
                }
            }
        }

        #[test]
        fn setup_round_trips(names in proptest::collection::vec("[a-z_0-9]{1,24}", 1..20), f in 1.0f64..500.0) {
            let names: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
            for v in [ProtocolVersion::V1, ProtocolVersion::V2] {
                let m = ClientMsg::SetupOutputs { frequency: (v == ProtocolVersion::V2).then_some(f), names: names.clone() };
                let mut out = Vec::new();
                m.encode(v, &mut out).unwrap();
                let (fr, used) = split_package(&out).unwrap().unwrap();
                proptest::prop_assert_eq!(used, out.len());
                proptest::prop_assert_eq!(ClientMsg::decode(v, fr).unwrap(), m);
            }
        }
    }
}
