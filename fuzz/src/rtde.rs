//! `rtde_client_side` and `rtde_server_side`: the RTDE codec from both ends.

use skind::rtde::RegisterLayout;
use skind::rtde::client::{StateBuffer, input_setup_reply, output_setup_reply};
use skind::rtde::recipe::Recipe;
use skind::rtde::state::{STATE_LEN, decode_state};
use skind::rtde::types::VarType;
use skind::rtde::wire::{PackageBuffer, ProtocolVersion, ServerMsg, ptype};

use crate::input::chunks;
use skind_tools::ursim::controller::{ConnStream, Controller, Flavour};
use skind_tools::ursim::session::ServerSession;

/// The client side: framing, every controller->client body in v1 and v2, the state decoder and
/// a generic recipe built from the bytes (decoded messages must re-encode to the same message);
/// the handshake's setup replies against the daemon's recipes ([`setup_replies`]) and the
/// session's buffered state reader ([`buffered_states`]).
pub fn client_side(data: &[u8]) {
    let (n, rest) = chunks(data);
    setup_replies(rest, n);
    buffered_states(rest, n);
    for v in [ProtocolVersion::V1, ProtocolVersion::V2] {
        let mut fb = PackageBuffer::with_capacity(16);
        for c in rest.chunks(n) {
            fb.extend(c);
            loop {
                let f = match fb.next_package() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(_) => return,
                };
                if let Ok(m) = ServerMsg::decode(v, f) {
                    let mut out = Vec::new();
                    if m.encode(v, &mut out).is_ok() {
                        let f2 = skind::rtde::wire::split_package(&out).expect("own framing").expect("complete").0;
                        let m2 = ServerMsg::decode(v, f2).expect("own encoding decodes");
                        assert_eq!(m, m2);
                    }
                    if let ServerMsg::Data { fields, .. } = m {
                        let _ = decode_state(fields);
                        let types: Vec<VarType> = fields
                            .iter()
                            .take(8)
                            .map(|b| match b % 10 {
                                0 => VarType::Bool,
                                1 => VarType::Uint8,
                                2 => VarType::Uint32,
                                3 => VarType::Uint64,
                                4 => VarType::Int32,
                                5 => VarType::Double,
                                6 => VarType::Vector3d,
                                7 => VarType::Vector6d,
                                8 => VarType::Vector6Int32,
                                _ => VarType::Vector6Uint32,
                            })
                            .collect();
                        let r = Recipe::new(1, types.iter().map(|t| t.name().to_string()).collect(), types);
                        let _ = r.unpack(fields);
                    }
                }
            }
        }
    }
}

/// The server side: the simulator's per-connection protocol over the bytes, with controller
/// cycles in between (streaming whatever recipe the bytes set up).
pub fn server_side(data: &[u8]) {
    let (n, rest) = chunks(data);
    let mut ctl = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
    let (tx, mut rx) = tokio::sync::mpsc::channel(64);
    ctl.conns.insert(
        1,
        ConnStream {
            version: ProtocolVersion::V1,
            started: false,
            output: None,
            output_invalid: false,
            tx,
            sent: 0,
            overflows: 0,
        },
    );
    let mut sess = ServerSession::new(1);
    let mut fb = PackageBuffer::with_capacity(16);
    let mut out = Vec::new();
    for c in rest.chunks(n) {
        fb.extend(c);
        loop {
            match fb.next_package() {
                Ok(Some(f)) => sess.handle(&mut ctl, f, &mut out),
                Ok(None) => break,
                Err(_) => return,
            }
        }
        ctl.tick();
        while rx.try_recv().is_ok() {}
    }
    // Everything the server answered must frame cleanly.
    let mut fb = PackageBuffer::default();
    fb.extend(&out);
    while let Some(f) = fb.next_package().expect("server output frames") {
        ServerMsg::decode(sess.version, f).ok();
    }
    assert_eq!(fb.pending(), 0);
}

/// Every `O` and `I` package in the bytes, decoded at v1 and v2, as the handshake checks it
/// against the daemon's output and input recipes (register bases 24): accepted exactly when it
/// names one type per variable, each the recipe's (and, for inputs, a recipe id other than 0).
fn setup_replies(bytes: &[u8], n: usize) {
    let layout = RegisterLayout::new(24, 24).expect("the default register bases");
    let (outs, ins) = (layout.output_names(), layout.input_names());
    let names = |r: &[(String, VarType)]| -> Vec<&'static str> { r.iter().map(|(_, t)| t.name()).collect() };
    let (out_types, in_types) = (names(&outs), names(&ins));
    for v in [ProtocolVersion::V1, ProtocolVersion::V2] {
        let mut fb = PackageBuffer::with_capacity(16);
        for c in bytes.chunks(n) {
            fb.extend(c);
            loop {
                let f = match fb.next_package() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(_) => return,
                };
                let Ok(m) = ServerMsg::decode(v, f) else { continue };
                match (f.ptype, &m) {
                    (ptype::CONTROL_PACKAGE_SETUP_OUTPUTS, ServerMsg::SetupOutputs { recipe_id, types }) => {
                        let (id, types) = (*recipe_id, types.clone());
                        match output_setup_reply(&outs, m) {
                            Ok(got) => {
                                assert_eq!(types, out_types, "output setup accepted with other types");
                                assert_eq!(got, id);
                            }
                            Err(e) => {
                                assert_ne!(types, out_types, "output setup with the recipe's types refused: {e}");
                                assert!(!e.to_string().is_empty());
                            }
                        }
                    }
                    (ptype::CONTROL_PACKAGE_SETUP_INPUTS, ServerMsg::SetupInputs { recipe_id, types }) => {
                        let (id, types) = (*recipe_id, types.clone());
                        match input_setup_reply(&ins, m) {
                            Ok(got) => {
                                assert_eq!(types, in_types, "input setup accepted with other types");
                                assert!(got == id && id != 0, "input recipe {got}");
                            }
                            Err(e) => {
                                assert!(types != in_types || id == 0, "input setup {id} refused: {e}");
                                assert!(!e.to_string().is_empty());
                            }
                        }
                    }
                    // Any other reply where a setup reply is awaited is a bad reply.
                    _ => {
                        assert!(output_setup_reply(&outs, m.clone()).is_err());
                        assert!(input_setup_reply(&ins, m).is_err());
                    }
                }
            }
        }
    }
}

/// What a session's state reader hands out of the bytes, read all at once and in pieces of `n`:
/// the same states, counted alike, each from a package of the recipe's length.
fn buffered_states(bytes: &[u8], n: usize) {
    let Some((&id, bytes)) = bytes.split_first() else { return };
    for (v, recipe) in [(ProtocolVersion::V1, None), (ProtocolVersion::V2, Some(id % 4))] {
        let whole = states(v, recipe, bytes, bytes.len().max(1));
        let split = states(v, recipe, bytes, n);
        assert_eq!(whole, split, "states read in pieces of {n} differ from reading all at once");
    }
}

/// The states (as text: NaN compares), the first error, and the counts.
fn states(v: ProtocolVersion, recipe: Option<u8>, bytes: &[u8], n: usize) -> (Vec<String>, Option<String>, u64, u64) {
    let mut s = StateBuffer::new(v, recipe, PackageBuffer::with_capacity(16));
    let mut got = Vec::new();
    for c in bytes.chunks(n) {
        s.extend(c);
        loop {
            let before = s.received();
            match s.next_state() {
                Ok(Some(state)) => {
                    assert_eq!(s.received(), before + 1);
                    assert_eq!(s.package_len(), 3 + usize::from(recipe.is_some()) + STATE_LEN);
                    got.push(format!("{state:?}"));
                }
                Ok(None) => break,
                // The reader's caller closes the session here.
                Err(e) => return (got, Some(e.to_string()), s.received(), s.ignored()),
            }
        }
    }
    (got, None, s.received(), s.ignored())
}
