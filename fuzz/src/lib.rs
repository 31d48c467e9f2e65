//! Fuzz harnesses for the RTDE codec. Each takes arbitrary bytes; a panic is a bug.

use skind::rtde::recipe::Recipe;
use skind::rtde::state::decode_state;
use skind::rtde::types::VarType;
use skind::rtde::wire::{FrameBuffer, ProtocolVersion, ServerMsg};
use skind_tools::ursim::controller::{ConnStream, Controller, Flavour};
use skind_tools::ursim::session::ServerSession;

/// Chunk sizes from the first byte, so packets get split across "reads" in every way.
fn chunks(data: &[u8]) -> (usize, &[u8]) {
    match data.split_first() {
        Some((b, rest)) => ((*b as usize % 64) + 1, rest),
        None => (1, data),
    }
}

/// The client side: framing, every controller->client body in v1 and v2, the state decoder and
/// a generic recipe built from the bytes. Decoded messages must re-encode to the same message.
pub fn client_side(data: &[u8]) {
    let (n, rest) = chunks(data);
    for v in [ProtocolVersion::V1, ProtocolVersion::V2] {
        let mut fb = FrameBuffer::with_capacity(16);
        for c in rest.chunks(n) {
            fb.extend(c);
            loop {
                let f = match fb.next_frame() {
                    Ok(Some(f)) => f,
                    Ok(None) => break,
                    Err(_) => return,
                };
                if let Ok(m) = ServerMsg::decode(v, f) {
                    let mut out = Vec::new();
                    if m.encode(v, &mut out).is_ok() {
                        let f2 = skind::rtde::wire::split_frame(&out).expect("own framing").expect("complete").0;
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
    let mut fb = FrameBuffer::with_capacity(16);
    let mut out = Vec::new();
    for c in rest.chunks(n) {
        fb.extend(c);
        loop {
            match fb.next_frame() {
                Ok(Some(f)) => sess.handle(&mut ctl, f, &mut out),
                Ok(None) => break,
                Err(_) => return,
            }
        }
        ctl.tick();
        while rx.try_recv().is_ok() {}
    }
    // Everything the server answered must frame cleanly.
    let mut fb = FrameBuffer::default();
    fb.extend(&out);
    while let Some(f) = fb.next_frame().expect("server output frames") {
        ServerMsg::decode(sess.version, f).ok();
    }
    assert_eq!(fb.pending(), 0);
}
