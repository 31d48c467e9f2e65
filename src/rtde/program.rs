//! The robot program: a URScript file (`skind.urscript`) rendered from the configuration and
//! uploaded over the primary interface (TCP 30001; `[rtde] script_port`). See docs/robot-program.md.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use super::error::RtdeError;
use super::secondary::{MIN_READ_BEFORE_CLOSE, SecondaryMessage, SecondaryReader};
use super::state::RegisterLayout;

/// The template, with `{{NAME}}` placeholders.
pub const PROGRAM_TEMPLATE: &str = include_str!("skind.urscript");

/// What the program is rendered with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProgramParams {
    pub layout: RegisterLayout,
    /// The run watchdog [Hz]: in mode run, the program stops after 1/watchdog_hz s without a new
    /// counter.
    pub watchdog_hz: f64,
    /// `rtde_set_watchdog` min_frequency [Hz], in every mode: the only watchdog while the program
    /// holds (mode 3). At most `watchdog_hz`.
    pub hold_watchdog_hz: f64,
    /// stopj deceleration [rad/s^2] on mode stop (and for an out-of-range acceleration).
    pub stop_deceleration: f64,
}

impl ProgramParams {
    /// From `[rtde]`: run watchdog period = `stale_after_ms`, hold watchdog period =
    /// `hold_watchdog_ms`, stop deceleration = `acceleration`.
    pub fn from_section(s: &super::RtdeParams) -> Result<Self, String> {
        Ok(Self {
            layout: RegisterLayout::new(s.input_register_base, s.output_register_base)?,
            watchdog_hz: 1000.0 / s.stale_after_ms.max(1) as f64,
            hold_watchdog_hz: 1000.0 / s.hold_watchdog_ms.max(1) as f64,
            stop_deceleration: s.acceleration,
        })
    }
}

/// Fills the template.
pub fn render_program(p: &ProgramParams) -> Result<String, String> {
    if !(p.watchdog_hz.is_finite() && p.watchdog_hz > 0.0) {
        return Err(format!("watchdog frequency must be > 0 Hz, got {}", p.watchdog_hz));
    }
    if !(p.hold_watchdog_hz.is_finite() && p.hold_watchdog_hz > 0.0 && p.hold_watchdog_hz <= p.watchdog_hz) {
        return Err(format!(
            "hold watchdog frequency must be > 0 Hz and at most the run watchdog's {} Hz, got {}",
            p.watchdog_hz, p.hold_watchdog_hz
        ));
    }
    let max = crate::model::SPEEDJ_MAX_ACCELERATION;
    if !(p.stop_deceleration.is_finite() && p.stop_deceleration > 0.0 && p.stop_deceleration <= max) {
        return Err(format!("stop deceleration must be in (0, {max}] rad/s^2, got {}", p.stop_deceleration));
    }
    let s = PROGRAM_TEMPLATE
        .replace("{{INPUT_REGISTER_BASE}}", &p.layout.input_base.to_string())
        .replace("{{OUTPUT_REGISTER_BASE}}", &p.layout.output_base.to_string())
        .replace("{{WATCHDOG_HZ}}", &format!("{:.3}", p.watchdog_hz))
        .replace("{{HOLD_WATCHDOG_HZ}}", &format!("{:.3}", p.hold_watchdog_hz))
        .replace("{{STOP_DECELERATION}}", &format!("{:.3}", p.stop_deceleration))
        .replace("{{COUNTER_REGISTER}}", &p.layout.counter_register());
    if let Some(i) = s.find("{{") {
        return Err(format!("unfilled placeholder in the robot program at byte {i}"));
    }
    Ok(s)
}

/// How long an upload listens to the controller after the script went out: a script that does
/// not compile is answered with a runtime exception well within it.
pub const SCRIPT_FEEDBACK_WINDOW: Duration = Duration::from_millis(300);

/// Sends `script` to a script interface (primary or secondary), listens for
/// [`SCRIPT_FEEDBACK_WINDOW`] to what the controller says (UR's script manual: a client reads at
/// least 79 bytes before it closes a connection it sent a script on, or the script may be
/// discarded) and closes the connection. The controller starts the script at once (replacing a
/// running program); a runtime exception in that window is [`RtdeError::ScriptRejected`]. Whether
/// the program plays is seen in the RTDE states ([`super::ProgramOwnership`]). The two halves are
/// [`send_script`] and [`listen_after_upload`].
pub async fn upload_program(host: &str, port: u16, script: &str, timeout: Duration) -> Result<(), RtdeError> {
    let s = send_script(host, port, script, timeout).await?;
    listen_after_upload(s, SCRIPT_FEEDBACK_WINDOW).await
}

/// Connects to a script interface and writes `script`; the connection stays open for
/// [`listen_after_upload`].
pub async fn send_script(host: &str, port: u16, script: &str, timeout: Duration) -> Result<TcpStream, RtdeError> {
    let addr = format!("{host}:{port}");
    let mut s = match tokio::time::timeout(timeout, TcpStream::connect(&addr)).await {
        Err(_) => return Err(RtdeError::Timeout { what: "script interface connect", after: timeout }),
        Ok(Err(source)) => return Err(RtdeError::Connect { addr, source }),
        Ok(Ok(s)) => s,
    };
    s.set_nodelay(true)?;
    let mut text = script.to_string();
    if !text.ends_with('\n') {
        text.push('\n');
    }
    match tokio::time::timeout(timeout, async {
        s.write_all(text.as_bytes()).await?;
        s.flush().await
    })
    .await
    {
        Err(_) => Err(RtdeError::Timeout { what: "script upload", after: timeout }),
        Ok(r) => r.map(|()| s).map_err(RtdeError::Io),
    }
}

/// Reads the controller's messages on the connection a script went out on for `window`, then
/// closes it: the first runtime exception is the script's rejection; text and error messages are
/// logged. A connection the controller closes, or bytes that do not parse, end the listening,
/// not the upload.
pub async fn listen_after_upload(mut s: TcpStream, window: Duration) -> Result<(), RtdeError> {
    let heard = listen(&mut s, window).await;
    let _ = s.shutdown().await;
    heard
}

async fn listen(s: &mut TcpStream, window: Duration) -> Result<(), RtdeError> {
    let deadline = tokio::time::Instant::now() + window;
    let mut reader = SecondaryReader::default();
    let mut buf = [0u8; 4096];
    loop {
        let n = match tokio::time::timeout_at(deadline, s.read(&mut buf)).await {
            Err(_) | Ok(Ok(0)) => break,
            Ok(Err(e)) => {
                tracing::debug!("script interface after the upload: {e}");
                break;
            }
            Ok(Ok(n)) => n,
        };
        reader.push(&buf[..n]);
        loop {
            match reader.next_message() {
                Ok(None) => break,
                Ok(Some(SecondaryMessage::RuntimeException { line, column, text })) => {
                    return Err(RtdeError::ScriptRejected { line, column, text });
                }
                Ok(Some(SecondaryMessage::Text(t))) => tracing::info!("controller: {t}"),
                Ok(Some(SecondaryMessage::ErrorCode { code, argument, level, text })) => {
                    tracing::warn!(code, argument, level, "controller: {text}")
                }
                Ok(Some(SecondaryMessage::Version { major, minor, bugfix, build, .. })) => {
                    tracing::debug!("script interface of URControl {major}.{minor}.{bugfix}.{build}")
                }
                Ok(Some(SecondaryMessage::Other { .. })) => {}
                Err(e) => {
                    tracing::debug!("script interface after the upload: {e}");
                    return Ok(());
                }
            }
        }
    }
    if reader.received < MIN_READ_BEFORE_CLOSE {
        tracing::debug!(bytes = reader.received, "the script interface sent less than a controller does on connect");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_from_the_default_config() {
        let p = ProgramParams::from_section(&crate::rtde::RtdeParams::default()).unwrap();
        let s = render_program(&p).unwrap();
        assert!(s.contains("rtde_set_watchdog(\"input_int_register_24\", hold_watchdog_hz, \"stop\")"), "{s}");
        assert!(s.contains("watchdog_hz = 20.000"));
        assert!(s.contains("hold_watchdog_hz = 2.000"));
        assert!(s.contains("in_base = 24"));
        assert!(s.contains("stopj(stop_deceleration)"));
        // UR's script manual: a script starts with its `def` in the first column, and every other
        // line is indented (the header comments are inside the function).
        assert!(s.starts_with("def skind_program():\n  # skind-program 5\n"), "{s}");
        assert!(s.lines().skip(1).filter(|l| !l.is_empty() && *l != "end").all(|l| l.starts_with("  ")), "{s}");
        // It starts on a fresh command only, not on whatever the registers held.
        assert!(s.contains("start_counter = read_input_integer_register(in_base)"), "{s}");
        assert!(!s.contains("{{"));
        let bad = ProgramParams { watchdog_hz: 0.0, ..p };
        assert!(render_program(&bad).is_err());
        let faster_hold = ProgramParams { hold_watchdog_hz: 40.0, ..p };
        assert!(render_program(&faster_hold).unwrap_err().contains("at most the run watchdog"));
    }
}
