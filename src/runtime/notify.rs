//! systemd's `sd_notify` protocol over `$NOTIFY_SOCKET`, with std's `UnixDatagram`.
//!
//! systemd (with `Type=notify`) passes the path of a datagram socket in `NOTIFY_SOCKET`; a path
//! starting with `@` names a socket in Linux's abstract namespace (the `@` stands for a leading
//! NUL byte). Each message is one datagram of newline-separated `KEY=VALUE` assignments:
//!
//! - `READY=1` once sockets are bound, the robot handshake is done and the control thread runs;
//! - `STATUS=...` a one-line state for `systemctl status` (the supervisor state);
//! - `WATCHDOG=1` the keep-alive, sent every [`watchdog_interval`] (half of `WATCHDOG_USEC`) and
//!   only while the control loop is healthy;
//! - `STOPPING=1` when a controlled stop begins.
//!
//! Without `NOTIFY_SOCKET` (not started by systemd) [`Notifier::from_env`] returns `None` and the
//! daemon simply does not notify. Sending never blocks: the socket is non-blocking and a full
//! socket buffer is an error the caller may ignore.

use std::io;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::Path;
use std::time::Duration;

/// A connected notify socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    target: SocketAddr,
}

/// The address named by a `NOTIFY_SOCKET` value (`@name` = abstract namespace).
pub fn notify_address(value: &str) -> io::Result<SocketAddr> {
    if value.is_empty() {
        return Err(io::Error::new(io::ErrorKind::InvalidInput, "empty NOTIFY_SOCKET"));
    }
    if let Some(name) = value.strip_prefix('@') {
        use std::os::linux::net::SocketAddrExt;
        SocketAddr::from_abstract_name(name.as_bytes())
    } else {
        SocketAddr::from_pathname(Path::new(value))
    }
}

impl Notifier {
    /// From `$NOTIFY_SOCKET`; `None` when it is unset (not run by systemd), `Some(Err)` when it is
    /// set but unusable.
    pub fn from_env() -> Option<io::Result<Self>> {
        let v = std::env::var_os("NOTIFY_SOCKET")?;
        Some(match v.to_str() {
            Some(s) => Self::new(s),
            None => Err(io::Error::new(io::ErrorKind::InvalidInput, "NOTIFY_SOCKET is not UTF-8")),
        })
    }

    /// For a `NOTIFY_SOCKET`-style address (a path or `@abstract`).
    pub fn new(address: &str) -> io::Result<Self> {
        let target = notify_address(address)?;
        let socket = UnixDatagram::unbound()?;
        socket.set_nonblocking(true)?;
        Ok(Self { socket, target })
    }

    /// Sends one message (assignments separated by '\n').
    pub fn send(&self, message: &str) -> io::Result<()> {
        self.socket.send_to_addr(message.as_bytes(), &self.target).map(|_| ())
    }

    pub fn ready(&self) -> io::Result<()> {
        self.send("READY=1")
    }

    /// `STATUS=<line>`; newlines in `line` are replaced by spaces (they would start a new
    /// assignment).
    pub fn status(&self, line: &str) -> io::Result<()> {
        let clean: String = line.chars().map(|c| if c == '\n' || c == '\r' { ' ' } else { c }).collect();
        self.send(&format!("STATUS={clean}"))
    }

    pub fn watchdog(&self) -> io::Result<()> {
        self.send("WATCHDOG=1")
    }

    pub fn stopping(&self) -> io::Result<()> {
        self.send("STOPPING=1")
    }
}

/// The watchdog ping interval from `$WATCHDOG_USEC`/`$WATCHDOG_PID`: half of the timeout, or
/// `None` when no watchdog is configured for this process.
pub fn watchdog_interval() -> Option<Duration> {
    let usec = std::env::var("WATCHDOG_USEC").ok();
    let pid = std::env::var("WATCHDOG_PID").ok();
    watchdog_interval_from(usec.as_deref(), pid.as_deref(), std::process::id())
}

/// [`watchdog_interval`] as a pure function of the two variables and this process id.
/// `WATCHDOG_PID`, when set, must name this process (systemd sets it for the main process only).
pub fn watchdog_interval_from(usec: Option<&str>, pid: Option<&str>, my_pid: u32) -> Option<Duration> {
    if let Some(p) = pid {
        if p.trim().parse::<u32>().ok()? != my_pid {
            return None;
        }
    }
    let us: u64 = usec?.trim().parse().ok()?;
    if us == 0 {
        return None;
    }
    Some(Duration::from_micros(us / 2))
}

/// Whether standard error is systemd's journal: `$JOURNAL_STREAM` (`DEVICE:INODE`, set by
/// systemd for a service whose output goes to the journal) names the file standard error is.
/// The daemon's log then leaves out its own timestamps (the journal stamps every line) and
/// colours.
pub fn stderr_is_journal() -> bool {
    let Some(value) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    let mut st = std::mem::MaybeUninit::<libc::stat>::uninit();
    // SAFETY: fstat fills the stat buffer for a valid descriptor, or fails without touching it.
    if unsafe { libc::fstat(libc::STDERR_FILENO, st.as_mut_ptr()) } != 0 {
        return false;
    }
    // SAFETY: fstat returned 0, so it wrote the whole buffer.
    let st = unsafe { st.assume_init() };
    journal_stream_is(&value.to_string_lossy(), st.st_dev, st.st_ino)
}

/// [`stderr_is_journal`] as a pure function: `value` is `$JOURNAL_STREAM`, `dev`/`ino` those of
/// standard error.
pub fn journal_stream_is(value: &str, dev: u64, ino: u64) -> bool {
    let Some((d, i)) = value.trim().split_once(':') else {
        return false;
    };
    d.parse::<u64>().is_ok_and(|d| d == dev) && i.parse::<u64>().is_ok_and(|i| i == ino)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn journal_stream_names_device_and_inode() {
        assert!(journal_stream_is("8:1234", 8, 1234));
        assert!(journal_stream_is("8:1234\n", 8, 1234), "surrounding white space is ignored");
        assert!(!journal_stream_is("8:12x4", 8, 1234), "not a number");
        assert!(!journal_stream_is("8:1234", 8, 1235), "another file: stderr was redirected");
        assert!(!journal_stream_is("9:1234", 8, 1234));
        assert!(!journal_stream_is("8", 8, 1234));
        assert!(!journal_stream_is("", 8, 1234));
        assert!(!journal_stream_is("x:y", 8, 1234));
    }

    #[test]
    fn watchdog_interval_is_half() {
        assert_eq!(watchdog_interval_from(Some("2000000"), None, 1), Some(Duration::from_millis(1000)));
        assert_eq!(watchdog_interval_from(Some("2000000"), Some("42"), 42), Some(Duration::from_millis(1000)));
        assert_eq!(watchdog_interval_from(Some("2000000"), Some("41"), 42), None, "another process's watchdog");
        assert_eq!(watchdog_interval_from(Some("0"), None, 1), None);
        assert_eq!(watchdog_interval_from(Some("x"), None, 1), None);
        assert_eq!(watchdog_interval_from(None, None, 1), None);
        assert_eq!(watchdog_interval_from(Some("3"), Some("nope"), 1), None);
    }

    #[test]
    fn addresses() {
        use std::os::linux::net::SocketAddrExt;
        let a = notify_address("@skind-test").unwrap();
        assert_eq!(a.as_abstract_name(), Some(&b"skind-test"[..]));
        let p = notify_address("/run/systemd/notify").unwrap();
        assert_eq!(p.as_pathname(), Some(Path::new("/run/systemd/notify")));
        assert!(notify_address("").is_err());
    }
}
