//! One RTDE connection on the controller side, sans-IO: packets in, replies out, registers
//! written through the shared [`Controller`].

use skind::rtde::error::CodecError;
use skind::rtde::types::{Register, Value, VarType, input_type};
use skind::rtde::wire::{self, ClientMsg, MessageLevel, Package, ProtocolVersion, ServerMsg, TextMessage, ptype};

use super::controller::{Controller, InSink, OutSource, OutputStream};

/// The most NOT_FOUND a refusal lists: a type list within the guide's 2048 bytes, a limit some
/// clients hold replies to as well as requests (skind's codec does).
const MAX_REPLY_TYPES: usize = (wire::MAX_NAMES_LEN + 1) / "NOT_FOUND,".len();

#[derive(Clone, Debug)]
struct InputRecipe {
    id: u8,
    names: Vec<String>,
    types: Vec<VarType>,
    sinks: Vec<InSink>,
}

/// Per-connection protocol state.
///
/// Input recipe ids: every input setup request on a connection takes the next id, 1, 2, 3 ...,
/// whether the controller accepts it or refuses it (a name NOT_FOUND or IN_USE, a list it
/// cannot decode), and its reply carries that id. Clients hard-code the ids in request order
/// (rtde.md, "I request": "each gets its own id (clients in the wild hard-code ids 1, 2, 3 ...
/// in request order)"; ur_rtde's IO interface writes its 16 recipes as 1 to 16), so a refused
/// recipe must not move the ids of the ones after it. Only an accepted recipe takes data (the
/// guide: "each input recipe that has been successfully configured will get a unique recipe
/// id"): a package for a refused id writes nothing. An id is one byte and 0 names no recipe:
/// the 256th and later setups of a connection are refused with id 0 and every name NOT_FOUND,
/// which also bounds what a connection holds to 255 recipes of at most 2048 bytes of names.
#[derive(Debug)]
pub struct ServerSession {
    pub id: u64,
    pub version: ProtocolVersion,
    inputs: Vec<InputRecipe>,
    /// 0 once all 255 ids are taken.
    next_input_id: u8,
    /// Packets the controller could not use (bad body, unknown recipe ...).
    pub errors: u64,
    pub data_received: u64,
}

/// Int and double registers 24-47, the external RTDE clients' range, exist from controller 3.9
/// (CB3) and 5.3 (e-Series) on (docs: rtde.md); an older controller answers NOT_FOUND for them.
fn missing_on(ctl: &Controller, name: &str) -> bool {
    let v = ctl.version;
    let has_client_registers = (v.major == 3 && v.minor >= 9) || (v.major == 5 && v.minor >= 3) || v.major > 5;
    !has_client_registers
        && matches!(Register::parse(name), Some(r) if r.index >= 24 && r.kind != skind::rtde::types::RegisterKind::Bit)
}

fn is_fieldbus_register(name: &str) -> bool {
    matches!(Register::parse(name), Some(r) if r.input && r.index < 24 && r.kind != skind::rtde::types::RegisterKind::Bit)
}

impl ServerSession {
    pub fn new(id: u64) -> Self {
        Self { id, version: ProtocolVersion::V1, inputs: Vec::new(), next_input_id: 1, errors: 0, data_received: 0 }
    }

    /// The next input recipe id; `None` once 255 are taken.
    fn take_input_id(&mut self) -> Option<u8> {
        let id = self.next_input_id;
        self.next_input_id = id.checked_add(1).unwrap_or(0);
        (id != 0).then_some(id)
    }

    /// Refuses a setup request whose name list the controller cannot decode (over the guide's
    /// 2048 bytes, or not UTF-8): the guide gives no reply for this, so it gets the refusal
    /// every client parses, a setup reply with each of its `names` NOT_FOUND, at most
    /// [`MAX_REPLY_TYPES`] (204) of them so that the type list stays within 2048 bytes. An input
    /// request takes its recipe id; an output request leaves no output recipe, so START is
    /// refused.
    fn refuse_setup(&mut self, ctl: &mut Controller, ptype: u8, names: usize, why: &CodecError, out: &mut Vec<u8>) {
        let types = vec!["NOT_FOUND"; names.min(MAX_REPLY_TYPES)];
        let reply = if ptype == ptype::CONTROL_PACKAGE_SETUP_INPUTS {
            let recipe_id = self.take_input_id().unwrap_or(0);
            tracing::warn!(connection = self.id, recipe_id, "ur-sim: input setup refused: {why}");
            ServerMsg::SetupInputs { recipe_id, types }
        } else {
            tracing::warn!(connection = self.id, "ur-sim: output setup refused: {why}");
            if let Some(c) = ctl.conns.get_mut(&self.id) {
                c.output = None;
                c.output_invalid = true;
            }
            ServerMsg::SetupOutputs { recipe_id: Some(0), types }
        };
        let _ = reply.encode(self.version, out);
    }

    /// Handles one packet; appends the reply (if any) to `out`.
    pub fn handle(&mut self, ctl: &mut Controller, frame: Package<'_>, out: &mut Vec<u8>) {
        let msg = match ClientMsg::decode(self.version, frame) {
            Ok(m) => m,
            Err(e) => {
                self.errors += 1;
                match (&e, wire::setup_name_count(self.version, frame)) {
                    (CodecError::NamesTooLong(_) | CodecError::NotUtf8, Some(names)) => {
                        self.refuse_setup(ctl, frame.ptype, names, &e, out)
                    }
                    _ => tracing::debug!(connection = self.id, "ur-sim: bad package: {e}"),
                }
                return;
            }
        };
        let v = self.version;
        let reply = |m: ServerMsg<'_>, out: &mut Vec<u8>, v: ProtocolVersion| {
            let _ = m.encode(v, out);
        };
        match msg {
            ClientMsg::RequestProtocolVersion(n) => {
                let ok = (n == 1 || n == 2) && n <= ctl.max_protocol;
                reply(ServerMsg::ProtocolVersion { accepted: ok }, out, v);
                if ok {
                    self.version = if n == 2 { ProtocolVersion::V2 } else { ProtocolVersion::V1 };
                    if let Some(c) = ctl.conns.get_mut(&self.id) {
                        c.version = self.version;
                    }
                }
            }
            ClientMsg::GetUrcontrolVersion => reply(ServerMsg::UrcontrolVersion(ctl.version), out, v),
            ClientMsg::SetupOutputs { frequency, names } => {
                let base = ctl.flavour.base_frequency();
                // v1 streams at 125 Hz; v2 at the requested rate, capped by the flavour.
                let f = frequency.unwrap_or(125.0);
                let f = if f.is_finite() { f.clamp(1.0, base) } else { base };
                let decimation = ((base / f).floor() as u64).max(1);
                let sources: Vec<Option<OutSource>> = names.iter().map(|n| OutSource::resolve(n)).collect();
                let types: Vec<&str> = sources
                    .iter()
                    .zip(&names)
                    .map(|(s, n)| match s {
                        Some(_) if missing_on(ctl, n) => "NOT_FOUND",
                        Some(_) => skind::rtde::types::output_type(n).map(|t| t.name()).unwrap_or("NOT_FOUND"),
                        None => "NOT_FOUND",
                    })
                    .collect();
                let valid = !names.is_empty() && types.iter().all(|t| *t != "NOT_FOUND");
                let stream =
                    valid.then(|| OutputStream { id: 1, sources: sources.into_iter().flatten().collect(), decimation });
                reply(ServerMsg::SetupOutputs { recipe_id: Some(if valid { 1 } else { 0 }), types }, out, v);
                if let Some(c) = ctl.conns.get_mut(&self.id) {
                    c.output = stream;
                    c.output_invalid = !valid;
                }
            }
            ClientMsg::SetupInputs { names } => {
                let Some(id) = self.take_input_id() else {
                    tracing::warn!(connection = self.id, "ur-sim: input setup refused: all 255 recipe ids are taken");
                    self.errors += 1;
                    let types = vec!["NOT_FOUND"; names.len().min(MAX_REPLY_TYPES)];
                    reply(ServerMsg::SetupInputs { recipe_id: 0, types }, out, v);
                    return;
                };
                let types: Vec<&str> = names
                    .iter()
                    .map(|n| match input_type(n) {
                        None => "NOT_FOUND",
                        Some(_) if missing_on(ctl, n) => "NOT_FOUND",
                        Some(_) if ctl.fieldbus_registers && is_fieldbus_register(n) => "IN_USE",
                        Some(_) if ctl.owners.get(*n).is_some_and(|o| *o != self.id) => "IN_USE",
                        Some(t) => t.name(),
                    })
                    .collect();
                let sinks: Option<Vec<InSink>> = names.iter().map(|n| InSink::resolve(n)).collect();
                let refused = types.iter().any(|t| *t == "NOT_FOUND" || *t == "IN_USE");
                match sinks {
                    Some(sinks) if !refused && !names.is_empty() => {
                        for n in &names {
                            ctl.owners.insert(n.to_string(), self.id);
                        }
                        self.inputs.push(InputRecipe {
                            id,
                            names: names.iter().map(|s| s.to_string()).collect(),
                            types: names.iter().filter_map(|n| input_type(n)).collect(),
                            sinks,
                        });
                    }
                    _ => tracing::info!(connection = self.id, recipe_id = id, "ur-sim: input setup refused: {types:?}"),
                }
                reply(ServerMsg::SetupInputs { recipe_id: id, types }, out, v);
            }
            ClientMsg::Start => {
                let ok = ctl.conns.get(&self.id).is_some_and(|c| !c.output_invalid);
                if ok && let Some(c) = ctl.conns.get_mut(&self.id) {
                    c.started = true;
                }
                reply(ServerMsg::Start { accepted: ok }, out, v);
            }
            ClientMsg::Pause => {
                if let Some(c) = ctl.conns.get_mut(&self.id) {
                    c.started = false;
                }
                reply(ServerMsg::Pause { accepted: true }, out, v);
            }
            ClientMsg::Text(t) => {
                tracing::info!(connection = self.id, source = t.source, "ur-sim: client says {}", t.message)
            }
            ClientMsg::Data { recipe_id, fields } => {
                // Accepted whether or not the client sent START.
                let Some(r) = self.inputs.iter().find(|r| r.id == recipe_id) else {
                    self.errors += 1;
                    let taken = recipe_id != 0 && (self.next_input_id == 0 || recipe_id < self.next_input_id);
                    let why = if taken { "was refused at its setup" } else { "was never set up" };
                    tracing::debug!(
                        connection = self.id,
                        "ur-sim: data package for input recipe {recipe_id}, which {why}: ignored"
                    );
                    return;
                };
                let need: usize = r.types.iter().map(|t| t.size()).sum();
                if fields.len() != need {
                    self.errors += 1;
                    return;
                }
                let mut at = 0;
                for ((n, t), s) in r.names.iter().zip(&r.types).zip(&r.sinks) {
                    if let Ok(val) = Value::read(*t, &fields[at..]) {
                        ctl.write_input(n, s, val);
                    }
                    at += t.size();
                }
                ctl.input_package_received();
                self.data_received += 1;
            }
        }
    }

    /// A text message from the controller to this client.
    pub fn text(&self, message: &str, level: MessageLevel, out: &mut Vec<u8>) {
        let _ = ServerMsg::Text(TextMessage { message, source: "ur-sim", level }).encode(self.version, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::ursim::controller::{ConnStream, Flavour, Outbound};

    fn controller() -> (Controller, tokio::sync::mpsc::Receiver<Outbound>) {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        let (tx, rx) = tokio::sync::mpsc::channel(8);
        let conn = ConnStream {
            version: ProtocolVersion::V1,
            started: false,
            output: None,
            output_invalid: false,
            tx,
            sent: 0,
            overflows: 0,
        };
        c.conns.insert(1, conn);
        (c, rx)
    }

    /// Sends one packet and returns the decoded setup reply: (recipe id, types).
    fn input_setup(sess: &mut ServerSession, c: &mut Controller, names: &[u8]) -> (u8, Vec<String>) {
        let mut out = Vec::new();
        sess.handle(c, Package { ptype: ptype::CONTROL_PACKAGE_SETUP_INPUTS, payload: names }, &mut out);
        let (f, used) = wire::split_package(&out).unwrap().expect("a reply");
        assert_eq!(used, out.len(), "one reply");
        let ServerMsg::SetupInputs { recipe_id, types } = ServerMsg::decode(sess.version, f).unwrap() else {
            panic!("not a setup reply")
        };
        (recipe_id, types.into_iter().map(String::from).collect())
    }

    /// Ids 1 to 255 in request order; the 256th setup is refused with id 0 and keeps nothing.
    #[test]
    fn the_256th_input_setup_gets_no_id() {
        let (mut c, _rx) = controller();
        let mut sess = ServerSession::new(1);
        for k in 1..=255u8 {
            let names = format!("input_int_register_{}", 24 + k % 24);
            assert_eq!(input_setup(&mut sess, &mut c, names.as_bytes()), (k, vec!["INT32".to_string()]));
        }
        let (id, types) = input_setup(&mut sess, &mut c, b"input_int_register_24,input_double_register_24");
        assert_eq!((id, types), (0, vec!["NOT_FOUND".to_string(); 2]));
        assert_eq!((sess.inputs.len(), sess.errors), (255, 1));
        // Recipe 255 (register 24 + 255 % 24 = 39) takes data.
        let mut u = vec![255u8];
        u.extend_from_slice(&9i32.to_be_bytes());
        sess.handle(&mut c, Package { ptype: ptype::DATA_PACKAGE, payload: &u }, &mut Vec::new());
        assert_eq!(c.inputs.int[39], 9);
    }

    /// A list far past 2048 bytes: one reply a client decodes (its type list within 2048 bytes),
    /// every type NOT_FOUND, the id taken.
    #[test]
    fn a_list_of_more_names_than_a_reply_holds_is_answered_in_one_packet() {
        let (mut c, _rx) = controller();
        let mut sess = ServerSession::new(1);
        let names = vec!["a"; 20_000].join(",");
        let (id, types) = input_setup(&mut sess, &mut c, names.as_bytes());
        assert_eq!((id, types.len(), MAX_REPLY_TYPES), (1, 204, 204));
        assert!(types.iter().all(|t| t == "NOT_FOUND"));
        assert_eq!(input_setup(&mut sess, &mut c, b"input_int_register_24").0, 2);
    }
}
