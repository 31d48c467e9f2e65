//! A blocking control-socket client: one request line out, one reply line back.

use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Duration;

use super::proto::{Reply, Request};

/// Longest reply accepted [bytes] (a noise report with histograms of 10,000 cells fits).
pub const MAX_REPLY_BYTES: u64 = 256 << 20;

#[derive(Debug)]
pub enum ClientError {
    /// Could not connect, or the connection failed.
    Io(io::Error),
    /// The daemon's reply was not a reply.
    Protocol(String),
    /// The daemon answered `{"ok":false,"error":...}`.
    Refused(String),
}

impl std::fmt::Display for ClientError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClientError::Io(e) => write!(f, "{e}"),
            ClientError::Protocol(e) => write!(f, "bad reply from skind: {e}"),
            // A refused change says so itself ("refused, nothing changed: ..."), once.
            ClientError::Refused(e) => match e.strip_prefix(super::server::REFUSED) {
                Some(why) => write!(f, "skind refused, nothing changed: {why}"),
                None => write!(f, "skind refused: {e}"),
            },
        }
    }
}

impl std::error::Error for ClientError {}

impl From<io::Error> for ClientError {
    fn from(e: io::Error) -> Self {
        ClientError::Io(e)
    }
}

pub struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    /// Connects; every reply must arrive within `timeout`.
    pub fn connect(path: &Path, timeout: Duration) -> Result<Self, ClientError> {
        let s = UnixStream::connect(path)
            .map_err(|e| ClientError::Io(io::Error::new(e.kind(), format!("{}: {e}", path.display()))))?;
        s.set_read_timeout(Some(timeout))?;
        s.set_write_timeout(Some(timeout))?;
        Ok(Self { reader: BufReader::new(s.try_clone()?), writer: s })
    }

    /// Sends one request and returns the reply as it came (`ok` may be false).
    pub fn call_raw(&mut self, req: &Request) -> Result<Reply, ClientError> {
        let mut line = serde_json::to_vec(req).map_err(|e| ClientError::Protocol(e.to_string()))?;
        line.push(b'\n');
        if let Err(e) = self.writer.write_all(&line) {
            // A daemon that turns the connection away (every slot busy) writes its refusal and
            // closes, maybe before this request arrived: the write fails, the refusal waits to be
            // read, and it says more than "Broken pipe".
            if matches!(e.kind(), io::ErrorKind::BrokenPipe | io::ErrorKind::ConnectionReset) {
                if let Ok(Some(reply)) = self.read_reply() {
                    return Ok(reply);
                }
            }
            return Err(e.into());
        }
        self.read_reply()?.ok_or_else(|| ClientError::Protocol("connection closed before a reply".into()))
    }

    /// The next reply line; `None` if the daemon closed the connection first.
    fn read_reply(&mut self) -> Result<Option<Reply>, ClientError> {
        let mut buf = Vec::new();
        let n = (&mut self.reader).take(MAX_REPLY_BYTES).read_until(b'\n', &mut buf)?;
        if n == 0 {
            return Ok(None);
        }
        serde_json::from_slice(&buf).map(Some).map_err(|e| ClientError::Protocol(e.to_string()))
    }

    /// Sends one request; `ok: false` becomes [`ClientError::Refused`].
    pub fn call(&mut self, req: &Request) -> Result<Reply, ClientError> {
        let r = self.call_raw(req)?;
        if r.ok { Ok(r) } else { Err(ClientError::Refused(r.error.unwrap_or_else(|| "no reason given".into()))) }
    }
}
