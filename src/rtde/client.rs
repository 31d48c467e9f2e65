//! The async RTDE client (tokio): handshake, streaming, stall detection, reconnect with backoff.
//!
//! Handshake ([`RtdeSession::connect`]): TCP connect within `connect_timeout` with TCP_NODELAY;
//! `V` 2, falling back to `V` 1; `v` (controller version); frequency = 125 Hz for major version
//! <= 3 (CB3), 500 Hz otherwise, or the configured value if lower; `O` with the state outputs and
//! the program's registers; `I` with the command registers; `S`. Every reply is awaited with the
//! connect timeout; TEXT_MESSAGEs that arrive meanwhile go to tracing.
//!
//! Stall: [`StateReader::next_state`] reports [`RtdeError::Stalled`] once `stale_after` has passed
//! since the last data package of the session's output recipe, however many other bytes (text
//! messages, other recipes, a partial package) arrive meanwhile.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};

use super::error::RtdeError;
use super::params::RtdeParams;
use super::state::{COMMAND_LEN, RegisterLayout, RobotState, VelocityCommand, decode_state, encode_command};
use super::types::VarType;
use super::wire::{
    ClientMsg, ControllerVersion, MessageLevel, PackageBuffer, ProtocolVersion, ServerMsg, TextMessage, ptype,
};

/// Everything the client needs; [`SessionConfig::from_section`] maps the daemon's `[rtde]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SessionConfig {
    pub host: String,
    pub port: u16,
    /// Requested output frequency [Hz]; capped by the controller (125 CB3 / 500 e-Series).
    pub frequency: f64,
    pub layout: RegisterLayout,
    /// TCP connect and each handshake reply.
    pub connect_timeout: Duration,
    /// No data package for this long = stalled.
    pub stale_after: Duration,
}

impl SessionConfig {
    pub fn from_section(s: &RtdeParams) -> Result<Self, String> {
        Ok(Self {
            host: s.host.clone(),
            port: s.port,
            frequency: s.frequency,
            layout: RegisterLayout::new(s.input_register_base, s.output_register_base)?,
            connect_timeout: Duration::from_millis(s.connect_timeout_ms),
            stale_after: Duration::from_millis(s.stale_after_ms),
        })
    }
}

/// What the handshake settled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionInfo {
    pub protocol: ProtocolVersion,
    pub controller: ControllerVersion,
    /// The output frequency asked for [Hz].
    pub frequency: f64,
    pub output_recipe_id: Option<u8>,
    pub input_recipe_id: u8,
}

/// The controller's maximum output rate for a controller version.
pub fn max_frequency(controller: &ControllerVersion) -> f64 {
    if controller.major <= 3 { 125.0 } else { 500.0 }
}

/// Logs a controller text message at its level.
fn log_text(t: &TextMessage<'_>) {
    match t.level {
        MessageLevel::Exception | MessageLevel::Error => tracing::error!(source = t.source, "RTDE: {}", t.message),
        MessageLevel::Warning => tracing::warn!(source = t.source, "RTDE: {}", t.message),
        _ => tracing::info!(source = t.source, "RTDE: {}", t.message),
    }
}

/// The read side: data packages in order, stall and close detection.
#[derive(Debug)]
pub struct StateReader {
    rd: OwnedReadHalf,
    states: StateBuffer,
    stale_after: Duration,
    /// When the newest data package of our recipe was decoded (the session's start before the
    /// first): the stall deadline counts from here, whatever else arrives meanwhile.
    last_data_at: tokio::time::Instant,
}

/// The bytes a [`StateReader`] has read and not yet handed out, and what it found in them: the
/// session's data packages (its output recipe) in order, text messages logged, other packages
/// counted. No IO, no clock.
#[derive(Debug)]
pub struct StateBuffer {
    fb: PackageBuffer,
    version: ProtocolVersion,
    recipe_id: Option<u8>,
    received: u64,
    ignored: u64,
    /// Bytes of the newest data package, header included (0 before the first).
    package_len: usize,
}

impl StateBuffer {
    /// Bytes of a session at protocol `version` whose output recipe is `recipe_id` (none in v1),
    /// `fb` holding what arrived after the handshake's replies.
    pub fn new(version: ProtocolVersion, recipe_id: Option<u8>, fb: PackageBuffer) -> Self {
        Self { fb, version, recipe_id, received: 0, ignored: 0, package_len: 0 }
    }

    /// Bytes read from the connection.
    pub fn extend(&mut self, bytes: &[u8]) {
        self.fb.extend(bytes);
    }

    /// The next data package of the session's recipe already in the buffer, decoded; `Ok(None)`
    /// when no whole one is left. Text messages are logged, other packages counted
    /// ([`Self::ignored`]); an error means the stream is out of sync or the package is not the
    /// recipe's.
    pub fn next_state(&mut self) -> Result<Option<RobotState>, RtdeError> {
        while let Some(fr) = self.fb.next_package()? {
            match fr.ptype {
                ptype::DATA_PACKAGE => match ServerMsg::decode(self.version, fr)? {
                    ServerMsg::Data { recipe_id, fields } if recipe_id == self.recipe_id => {
                        self.received += 1;
                        self.package_len =
                            super::wire::HEADER_LEN + usize::from(self.recipe_id.is_some()) + fields.len();
                        return Ok(Some(decode_state(fields)?));
                    }
                    _ => self.ignored += 1,
                },
                ptype::TEXT_MESSAGE => {
                    if let Ok(ServerMsg::Text(t)) = ServerMsg::decode(self.version, fr) {
                        log_text(&t);
                    }
                }
                _ => self.ignored += 1,
            }
        }
        Ok(None)
    }

    /// Bytes of one data package of this session (header included; 0 before the first).
    pub fn package_len(&self) -> usize {
        self.package_len
    }

    /// Data packages decoded so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Packages skipped (other recipe, unexpected type).
    pub fn ignored(&self) -> u64 {
        self.ignored
    }
}

/// The write side: commands.
#[derive(Debug)]
pub struct CommandWriter {
    wr: OwnedWriteHalf,
    buf: Vec<u8>,
    recipe_id: u8,
    sent: u64,
}

/// A connected, started RTDE session.
#[derive(Debug)]
pub struct RtdeSession {
    pub reader: StateReader,
    pub writer: CommandWriter,
    pub info: SessionInfo,
}

struct Handshake {
    stream: TcpStream,
    fb: PackageBuffer,
    out: Vec<u8>,
    version: ProtocolVersion,
    timeout: Duration,
}

impl Handshake {
    async fn send(&mut self, m: ClientMsg<'_>) -> Result<(), RtdeError> {
        self.out.clear();
        m.encode(self.version, &mut self.out)?;
        self.stream.write_all(&self.out).await?;
        Ok(())
    }

    /// Waits for the reply of type `want`; text messages are logged, stray packets skipped.
    async fn reply<T>(
        &mut self,
        want: u8,
        what: &'static str,
        mut f: impl FnMut(ServerMsg<'_>) -> Result<T, RtdeError>,
    ) -> Result<T, RtdeError> {
        let deadline = tokio::time::Instant::now() + self.timeout;
        loop {
            while let Some(fr) = self.fb.next_package()? {
                if fr.ptype == ptype::TEXT_MESSAGE {
                    if let Ok(ServerMsg::Text(t)) = ServerMsg::decode(self.version, fr) {
                        log_text(&t);
                    }
                    continue;
                }
                if fr.ptype != want {
                    tracing::debug!(ptype = fr.ptype, "RTDE: skipping a package during {what}");
                    continue;
                }
                return f(ServerMsg::decode(self.version, fr)?);
            }
            let buf = self.fb.spare(4096);
            let n = match tokio::time::timeout_at(deadline, self.stream.read(buf)).await {
                Err(_) => return Err(RtdeError::Timeout { what, after: self.timeout }),
                Ok(r) => r?,
            };
            if n == 0 {
                return Err(RtdeError::Closed);
            }
            self.fb.commit(n);
        }
    }
}

/// The output setup's reply (`O`) to a request for `outs`: its recipe id (none in v1) when every
/// variable has the type `outs` names.
pub fn output_setup_reply(outs: &[(String, VarType)], m: ServerMsg<'_>) -> Result<Option<u8>, RtdeError> {
    match m {
        ServerMsg::SetupOutputs { recipe_id, types } => {
            check_types(outs, &types, false)?;
            Ok(recipe_id)
        }
        o => Err(RtdeError::BadReply(format!("{o:?}"))),
    }
}

/// The input setup's reply (`I`) to a request for `ins`: its recipe id when every variable has the
/// type `ins` names and the recipe is valid (id 0 is not).
pub fn input_setup_reply(ins: &[(String, VarType)], m: ServerMsg<'_>) -> Result<u8, RtdeError> {
    match m {
        ServerMsg::SetupInputs { recipe_id, types } => {
            check_types(ins, &types, true)?;
            if recipe_id == 0 {
                return Err(RtdeError::BadReply("input recipe id 0 (invalid recipe)".into()));
            }
            Ok(recipe_id)
        }
        o => Err(RtdeError::BadReply(format!("{o:?}"))),
    }
}

/// A setup reply's types against the variables asked for: NOT_FOUND and IN_USE name their
/// variables; otherwise one type per variable, each the one the table says.
fn check_types(names: &[(String, VarType)], types: &[&str], input: bool) -> Result<(), RtdeError> {
    let not_found: Vec<String> =
        names.iter().zip(types).filter(|(_, t)| **t == "NOT_FOUND").map(|(n, _)| n.0.clone()).collect();
    if !not_found.is_empty() {
        return Err(RtdeError::NotFound { names: not_found });
    }
    let in_use: Vec<String> =
        names.iter().zip(types).filter(|(_, t)| **t == "IN_USE").map(|(n, _)| n.0.clone()).collect();
    if !in_use.is_empty() {
        return Err(RtdeError::InUse { names: in_use });
    }
    if types.len() != names.len() {
        return Err(RtdeError::BadReply(format!(
            "{} setup: {} types for {} names",
            if input { "input" } else { "output" },
            types.len(),
            names.len()
        )));
    }
    for ((name, t), got) in names.iter().zip(types) {
        if t.name() != *got {
            return Err(RtdeError::TypeMismatch { name: name.clone(), expected: t.name(), got: got.to_string() });
        }
    }
    Ok(())
}

impl RtdeSession {
    /// Connects and runs the whole handshake (see the module docs).
    pub async fn connect(cfg: &SessionConfig) -> Result<Self, RtdeError> {
        let addr = format!("{}:{}", cfg.host, cfg.port);
        let stream = match tokio::time::timeout(cfg.connect_timeout, TcpStream::connect(&addr)).await {
            Err(_) => return Err(RtdeError::Timeout { what: "connect", after: cfg.connect_timeout }),
            Ok(Err(source)) => return Err(RtdeError::Connect { addr, source }),
            Ok(Ok(s)) => s,
        };
        stream.set_nodelay(true)?;
        let mut h = Handshake {
            stream,
            fb: PackageBuffer::with_capacity(8192),
            out: Vec::with_capacity(2048),
            version: ProtocolVersion::V1,
            timeout: cfg.connect_timeout,
        };

        // Protocol version: 2, else 1.
        let mut protocol = None;
        for (n, v) in [(2u16, ProtocolVersion::V2), (1, ProtocolVersion::V1)] {
            h.send(ClientMsg::RequestProtocolVersion(n)).await?;
            let ok = h
                .reply(ptype::REQUEST_PROTOCOL_VERSION, "protocol version", |m| match m {
                    ServerMsg::ProtocolVersion { accepted } => Ok(accepted),
                    o => Err(RtdeError::BadReply(format!("{o:?}"))),
                })
                .await?;
            if ok {
                protocol = Some(v);
                break;
            }
        }
        h.version = protocol.ok_or(RtdeError::UnsupportedVersion)?;

        h.send(ClientMsg::GetUrcontrolVersion).await?;
        let controller = h
            .reply(ptype::GET_URCONTROL_VERSION, "controller version", |m| match m {
                ServerMsg::UrcontrolVersion(c) => Ok(c),
                o => Err(RtdeError::BadReply(format!("{o:?}"))),
            })
            .await?;
        // v1 has no frequency field: the controller streams at 125 Hz.
        let frequency = match h.version {
            ProtocolVersion::V2 => cfg.frequency.min(max_frequency(&controller)),
            ProtocolVersion::V1 => 125.0,
        };
        // The daemon logs each session's start itself, with repeats folded (a peer that stalls
        // every session is one about every 52 ms).
        tracing::debug!(%controller, protocol = h.version.number(), frequency, "RTDE: controller");

        let outs = cfg.layout.output_names();
        let out_names: Vec<&str> = outs.iter().map(|x| x.0.as_str()).collect();
        let freq = (h.version == ProtocolVersion::V2).then_some(frequency);
        h.send(ClientMsg::SetupOutputs { frequency: freq, names: out_names }).await?;
        let output_recipe_id =
            h.reply(ptype::CONTROL_PACKAGE_SETUP_OUTPUTS, "output setup", |m| output_setup_reply(&outs, m)).await?;

        let ins = cfg.layout.input_names();
        let in_names: Vec<&str> = ins.iter().map(|x| x.0.as_str()).collect();
        h.send(ClientMsg::SetupInputs { names: in_names }).await?;
        let input_recipe_id =
            h.reply(ptype::CONTROL_PACKAGE_SETUP_INPUTS, "input setup", |m| input_setup_reply(&ins, m)).await?;

        h.send(ClientMsg::Start).await?;
        let started = h
            .reply(ptype::CONTROL_PACKAGE_START, "start", |m| match m {
                ServerMsg::Start { accepted } => Ok(accepted),
                o => Err(RtdeError::BadReply(format!("{o:?}"))),
            })
            .await?;
        if !started {
            return Err(RtdeError::StartRefused);
        }

        let info = SessionInfo { protocol: h.version, controller, frequency, output_recipe_id, input_recipe_id };
        let (rd, wr) = h.stream.into_split();
        Ok(RtdeSession {
            reader: StateReader {
                rd,
                states: StateBuffer::new(h.version, output_recipe_id, h.fb),
                stale_after: cfg.stale_after,
                last_data_at: tokio::time::Instant::now(),
            },
            writer: CommandWriter { wr, buf: Vec::with_capacity(COMMAND_LEN + 8), recipe_id: input_recipe_id, sent: 0 },
            info,
        })
    }

    pub async fn next_state(&mut self) -> Result<RobotState, RtdeError> {
        self.reader.next_state().await
    }

    pub async fn send(&mut self, c: &VelocityCommand) -> Result<(), RtdeError> {
        self.writer.send(c).await
    }

    /// Splits for a reader task and a writer task.
    pub fn into_split(self) -> (StateReader, CommandWriter, SessionInfo) {
        (self.reader, self.writer, self.info)
    }

    /// Reads until `runtime_state == PLAYING` (the robot program runs), or fails after `timeout`
    /// naming the state seen last.
    pub async fn wait_playing(&mut self, timeout: Duration) -> Result<RobotState, RtdeError> {
        let deadline = tokio::time::Instant::now() + timeout;
        let mut last = None;
        loop {
            match tokio::time::timeout_at(deadline, self.reader.next_state()).await {
                Ok(Ok(s)) if s.is_playing() => return Ok(s),
                Ok(Ok(s)) => last = Some(s),
                Ok(Err(e)) => return Err(e),
                Err(_) => {
                    return Err(RtdeError::Program(match last {
                        Some(s) => format!(
                            "not PLAYING after {} ms: runtime_state {}, robot_mode {}, safety_mode {}",
                            timeout.as_millis(),
                            s.runtime_state,
                            s.robot_mode,
                            s.safety_mode
                        ),
                        None => format!("no data package within {} ms", timeout.as_millis()),
                    }));
                }
            }
        }
    }
}

impl StateReader {
    /// The next data package already in the buffer, if any (other packages are counted or
    /// logged on the way).
    fn next_buffered(&mut self) -> Result<Option<RobotState>, RtdeError> {
        let before = self.states.received();
        let state = self.states.next_state();
        if self.states.received() != before {
            self.last_data_at = tokio::time::Instant::now();
        }
        state
    }

    /// The next data package in order. `Stalled` once `stale_after` has passed since the last data
    /// package of our recipe (or the session's start), `Closed` when the controller closes the
    /// socket. One deadline: text messages, packages of another recipe or a package trickling in
    /// do not move it.
    pub async fn next_state(&mut self) -> Result<RobotState, RtdeError> {
        loop {
            if let Some(s) = self.next_buffered()? {
                return Ok(s);
            }
            let deadline = self.last_data_at + self.stale_after;
            let buf = self.states.fb.spare(4096);
            let n = match tokio::time::timeout_at(deadline, self.rd.read(buf)).await {
                Err(_) => return Err(RtdeError::Stalled { after: self.stale_after }),
                Ok(r) => r?,
            };
            if n == 0 {
                return Err(RtdeError::Closed);
            }
            self.states.fb.commit(n);
        }
    }

    /// Without waiting: reads everything the socket holds and returns the newest data package
    /// (`None` when none arrived since the last read); the older ones are decoded, counted and
    /// passed over. For a reader that wakes less often than the controller sends (the resting
    /// daemon).
    pub fn newest_available(&mut self) -> Result<Option<RobotState>, RtdeError> {
        use std::os::fd::AsRawFd;
        let fd = self.rd.as_ref().as_raw_fd();
        let mut newest = None;
        loop {
            while let Some(s) = self.next_buffered()? {
                newest = Some(s);
            }
            let buf = self.states.fb.spare(4096);
            // Past tokio's readiness cache: below the low-water mark the socket is not reported
            // readable, yet a woken rest must still find what has queued.
            // SAFETY: reads at most `buf.len()` bytes into `buf`, on our own non-blocking socket.
            let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), libc::MSG_DONTWAIT) };
            let n = match n {
                0 => return Err(RtdeError::Closed),
                n if n > 0 => n as usize,
                _ => {
                    let e = std::io::Error::last_os_error();
                    match e.kind() {
                        std::io::ErrorKind::Interrupted => continue,
                        // Drained: one read through tokio, so that it sees the socket drained
                        // and clears its cached readiness (or takes what arrived meanwhile).
                        std::io::ErrorKind::WouldBlock => match self.rd.try_read(self.states.fb.spare(4096)) {
                            Ok(0) => return Err(RtdeError::Closed),
                            Ok(n) => n,
                            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(newest),
                            Err(e) => return Err(e.into()),
                        },
                        _ => return Err(e.into()),
                    }
                }
            };
            self.states.fb.commit(n);
        }
    }

    /// Waits until the socket is readable (as the kernel's low-water mark decides, see
    /// [`Self::set_low_water`]).
    pub async fn readable(&self) -> Result<(), RtdeError> {
        Ok(self.rd.readable().await?)
    }

    /// SO_RCVLOWAT: the kernel reports the socket readable (and wakes the reader) only once this
    /// many bytes are queued. A resting reader sets it to a rest period's worth of packages, so
    /// that 500 packages a second do not wake it 500 times; 1 restores the default.
    pub fn set_low_water(&self, bytes: usize) -> Result<(), RtdeError> {
        use std::os::fd::AsRawFd;
        let v = libc::c_int::try_from(bytes.max(1)).unwrap_or(libc::c_int::MAX);
        // SAFETY: setsockopt on our own socket with a valid c_int.
        let r = unsafe {
            libc::setsockopt(
                self.rd.as_ref().as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVLOWAT,
                (&v as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if r == 0 { Ok(()) } else { Err(std::io::Error::last_os_error().into()) }
    }

    /// Bytes of one data package of this session (header included; 0 before the first).
    pub fn package_len(&self) -> usize {
        self.states.package_len()
    }

    /// Data packages decoded so far.
    pub fn received(&self) -> u64 {
        self.states.received()
    }

    /// Packages skipped (other recipe, unexpected type).
    pub fn ignored(&self) -> u64 {
        self.states.ignored()
    }
}

impl CommandWriter {
    /// Writes one command as a single DATA_PACKAGE (all registers change in the same cycle).
    pub async fn send(&mut self, c: &VelocityCommand) -> Result<(), RtdeError> {
        self.buf.clear();
        self.buf.extend_from_slice(&[0, (3 + 1 + COMMAND_LEN) as u8, ptype::DATA_PACKAGE, self.recipe_id]);
        encode_command(c, &mut self.buf);
        self.wr.write_all(&self.buf).await?;
        self.sent += 1;
        Ok(())
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// Exponential backoff for reconnects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
    next: Duration,
}

impl Backoff {
    pub fn new(initial: Duration, max: Duration) -> Self {
        Self { initial, max, next: initial }
    }
    /// The delay before the next attempt; doubles up to `max`.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.next;
        self.next = (self.next * 2).min(self.max);
        d
    }
    pub fn reset(&mut self) {
        self.next = self.initial;
    }
}

impl Default for Backoff {
    fn default() -> Self {
        Self::new(Duration::from_millis(100), Duration::from_secs(5))
    }
}

/// Connects with the whole handshake, retrying retryable errors with backoff. `max_attempts =
/// None` retries forever; `on_retry` sees each failure and the delay before the next try (for
/// logging or a supervisor's status). Non-retryable errors (NOT_FOUND, type mismatch, no protocol
/// version) return at once.
pub async fn connect_with_backoff(
    cfg: &SessionConfig,
    backoff: &mut Backoff,
    max_attempts: Option<u32>,
    mut on_retry: impl FnMut(&RtdeError, Duration),
) -> Result<RtdeSession, RtdeError> {
    let mut attempt = 0u32;
    loop {
        attempt += 1;
        match RtdeSession::connect(cfg).await {
            Ok(s) => {
                backoff.reset();
                return Ok(s);
            }
            Err(e) if !e.is_retryable() => return Err(e),
            Err(e) if max_attempts.is_some_and(|m| attempt >= m) => return Err(e),
            Err(e) => {
                let d = backoff.next_delay();
                on_retry(&e, d);
                tokio::time::sleep(d).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_and_caps() {
        let mut b = Backoff::new(Duration::from_millis(100), Duration::from_millis(350));
        let d: Vec<u128> = (0..4).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(d, vec![100, 200, 350, 350]);
        b.reset();
        assert_eq!(b.next_delay().as_millis(), 100);
    }

    #[test]
    fn frequency_choice() {
        let cb3 = ControllerVersion { major: 3, minor: 15, bugfix: 7, build: 0 };
        let e = ControllerVersion { major: 5, minor: 11, bugfix: 0, build: 0 };
        assert_eq!(max_frequency(&cb3), 125.0);
        assert_eq!(max_frequency(&e), 500.0);
    }
}
