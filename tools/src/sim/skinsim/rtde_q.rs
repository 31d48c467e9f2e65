//! Live joint positions for the simulator: a read-only RTDE observer (outputs `actual_q` only, no
//! input recipe, so it never competes with skind for the input registers) on its own thread, built
//! on skind's RTDE codec (`skind::rtde::wire`). It reconnects after errors and writes every
//! received q into a [`SharedQ`].

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use skind::rtde::wire::{ClientMsg, PackageBuffer, ProtocolVersion, ServerMsg, ptype};

use super::runner::SharedQ;

/// Counters of the observer thread.
#[derive(Debug, Default)]
pub struct RtdeQStats {
    pub connects: AtomicU64,
    pub states: AtomicU64,
    pub errors: AtomicU64,
}

/// `HOST[:PORT]` (default port 30004).
pub fn rtde_addr(s: &str) -> io::Result<SocketAddr> {
    let with_port = if s.rsplit_once(':').is_some_and(|(_, p)| p.parse::<u16>().is_ok()) {
        s.to_string()
    } else {
        format!("{s}:30004")
    };
    super::transport::resolve(&with_port)
}

/// Start the observer: q from `addr` at up to `frequency` Hz into `q`, until `stop`.
pub fn spawn(
    addr: SocketAddr,
    frequency: f64,
    q: SharedQ,
    stop: Arc<AtomicBool>,
    stats: Arc<RtdeQStats>,
) -> JoinHandle<()> {
    std::thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            match session(addr, frequency, &q, &stop, &stats) {
                Ok(()) => break,
                Err(e) => {
                    stats.errors.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!(%addr, error = %e, "skin-sim: RTDE observer, reconnecting in 0.5 s");
                    std::thread::sleep(Duration::from_millis(500));
                }
            }
        }
    })
}

struct Conn {
    stream: TcpStream,
    fb: PackageBuffer,
    out: Vec<u8>,
    version: ProtocolVersion,
}

fn bad(m: impl Into<String>) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, m.into())
}

impl Conn {
    fn send(&mut self, m: ClientMsg<'_>) -> io::Result<()> {
        self.out.clear();
        m.encode(self.version, &mut self.out).map_err(|e| bad(format!("{e:?}")))?;
        self.stream.write_all(&self.out)
    }

    /// Next packet of type `want` (others skipped), decoded by `f`.
    fn next<T>(&mut self, want: Option<u8>, mut f: impl FnMut(ServerMsg<'_>) -> io::Result<T>) -> io::Result<T> {
        loop {
            while let Some(fr) = self.fb.next_package().map_err(|e| bad(format!("{e:?}")))? {
                if want.is_some_and(|w| w != fr.ptype) || fr.ptype == ptype::TEXT_MESSAGE {
                    continue;
                }
                let m = ServerMsg::decode(self.version, fr).map_err(|e| bad(format!("{e:?}")))?;
                return f(m);
            }
            let buf = self.fb.spare(4096);
            let n = self.stream.read(buf)?;
            if n == 0 {
                return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "controller closed the connection"));
            }
            self.fb.commit(n);
        }
    }
}

fn session(addr: SocketAddr, frequency: f64, q: &SharedQ, stop: &AtomicBool, stats: &RtdeQStats) -> io::Result<()> {
    let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    stream.set_read_timeout(Some(Duration::from_millis(500)))?;
    stream.set_nodelay(true)?;
    let mut c = Conn {
        stream,
        fb: PackageBuffer::with_capacity(8192),
        out: Vec::with_capacity(256),
        version: ProtocolVersion::V1,
    };
    let mut version = None;
    for (n, v) in [(2u16, ProtocolVersion::V2), (1, ProtocolVersion::V1)] {
        c.send(ClientMsg::RequestProtocolVersion(n))?;
        let ok = c.next(Some(ptype::REQUEST_PROTOCOL_VERSION), |m| match m {
            ServerMsg::ProtocolVersion { accepted } => Ok(accepted),
            o => Err(bad(format!("protocol version reply {o:?}"))),
        })?;
        if ok {
            version = Some(v);
            break;
        }
    }
    c.version = version.ok_or_else(|| bad("controller accepts neither RTDE protocol 2 nor 1"))?;
    let freq = (c.version == ProtocolVersion::V2).then_some(frequency);
    c.send(ClientMsg::SetupOutputs { frequency: freq, names: vec!["actual_q"] })?;
    c.next(Some(ptype::CONTROL_PACKAGE_SETUP_OUTPUTS), |m| match m {
        ServerMsg::SetupOutputs { types, .. } if types == ["VECTOR6D"] => Ok(()),
        o => Err(bad(format!("output setup refused: {o:?}"))),
    })?;
    c.send(ClientMsg::Start)?;
    c.next(Some(ptype::CONTROL_PACKAGE_START), |m| match m {
        ServerMsg::Start { accepted: true } => Ok(()),
        o => Err(bad(format!("start refused: {o:?}"))),
    })?;
    stats.connects.fetch_add(1, Ordering::Relaxed);
    while !stop.load(Ordering::Relaxed) {
        let got = c.next(Some(ptype::DATA_PACKAGE), |m| match m {
            ServerMsg::Data { fields, .. } if fields.len() >= 48 => {
                let mut v = [0.0; 6];
                for (l, x) in v.iter_mut().enumerate() {
                    let b: [u8; 8] = fields[8 * l..8 * l + 8].try_into().map_err(|_| bad("short actual_q"))?;
                    *x = f64::from_be_bytes(b);
                }
                Ok(v)
            }
            o => Err(bad(format!("unexpected data package {o:?}"))),
        })?;
        if got.iter().all(|x| x.is_finite())
            && let Ok(mut g) = q.lock()
        {
            *g = Some(got);
            stats.states.fetch_add(1, Ordering::Relaxed);
        }
    }
    let _ = c.send(ClientMsg::Pause);
    Ok(())
}
