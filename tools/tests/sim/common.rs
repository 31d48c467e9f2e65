//! Helpers shared by the RTDE loopback tests.
#![allow(dead_code)]

use std::time::Duration;

use skind::rtde::{RegisterLayout, SessionConfig};
use skind_tools::ursim::{Flavour, SimConfig, UrSim};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

pub async fn sim(flavour: Flavour) -> UrSim {
    UrSim::start(SimConfig::loopback(flavour)).await.expect("sim starts")
}

/// Generous timeouts: the tests run on a loaded 2-core VM.
pub fn session_config(sim: &UrSim, frequency: f64) -> SessionConfig {
    SessionConfig {
        host: "127.0.0.1".into(),
        port: sim.rtde_addr().port(),
        frequency,
        layout: RegisterLayout::new(24, 24).unwrap(),
        connect_timeout: Duration::from_secs(5),
        stale_after: Duration::from_secs(3),
    }
}

pub fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap()).collect()
}

/// A packet built by hand: size, type, payload.
pub fn packet(ptype: u8, payload: &[u8]) -> Vec<u8> {
    let mut v = ((payload.len() + 3) as u16).to_be_bytes().to_vec();
    v.push(ptype);
    v.extend_from_slice(payload);
    v
}

/// Reads exactly one packet (header first) within 5 s.
pub async fn read_packet(s: &mut TcpStream) -> Vec<u8> {
    tokio::time::timeout(Duration::from_secs(5), async {
        let mut h = [0u8; 3];
        s.read_exact(&mut h).await.unwrap();
        let n = u16::from_be_bytes([h[0], h[1]]) as usize;
        let mut body = vec![0u8; n - 3];
        s.read_exact(&mut body).await.unwrap();
        let mut p = h.to_vec();
        p.extend_from_slice(&body);
        p
    })
    .await
    .expect("a packet within 5 s")
}

/// Writes bytes one at a time (split reads on the other side).
pub async fn write_split(s: &mut TcpStream, bytes: &[u8]) {
    for b in bytes {
        s.write_all(std::slice::from_ref(b)).await.unwrap();
        s.flush().await.unwrap();
    }
}

/// Asserts nothing arrives within `d`.
pub async fn expect_silence(s: &mut TcpStream, d: Duration) {
    let mut b = [0u8; 1];
    match tokio::time::timeout(d, s.read(&mut b)).await {
        Err(_) => {}
        Ok(r) => panic!("expected silence, got {r:?} {b:?}"),
    }
}
