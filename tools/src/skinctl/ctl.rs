//! What every socket subcommand shares (`--socket`, `--config`, `--json`), and the small ones:
//! `mode`, `behaviour`, `recover`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use skind::control::behaviour::Preset;
use skind::control_socket::{Client, Reply, Request};
use skind::skin::SkinMode;

/// How to reach the daemon.
#[derive(Debug, Clone, clap::Args)]
pub struct SocketArgs {
    /// The control socket. Default: the config's `runtime.control_socket`, else
    /// /run/skind-<config file stem>/skind.sock, else $RUNTIME_DIRECTORY/skind.sock, else the only
    /// /run/skind-*/skind.sock.
    #[arg(long, global = true)]
    pub socket: Option<PathBuf>,
    /// The arm's config file (for the socket path and, where asked, to write values back).
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// Print the daemon's JSON reply instead of a summary.
    #[arg(long, global = true)]
    pub json: bool,
    /// Seconds to wait for a reply.
    #[arg(long, global = true, default_value_t = 10.0, value_parser = positive_seconds)]
    pub timeout: f64,
}

/// The most seconds a duration argument takes (`--timeout`, `--interval`, `tune --seconds`):
/// about 11.6 days, far below what `Duration::from_secs_f64` can hold even tripled.
pub const MAX_SECONDS: f64 = 1e6;

/// clap value parser for a duration in seconds: a finite number in (0, [`MAX_SECONDS`]]. NaN,
/// infinity, 0, negative or huge values are usage errors (exit 2), never a panic in
/// `Duration::from_secs_f64`.
pub fn positive_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && v > 0.0 && v <= MAX_SECONDS {
        Ok(v)
    } else {
        Err(format!("seconds must be a finite number in (0, {MAX_SECONDS}], got {s}"))
    }
}

impl SocketArgs {
    pub fn socket_path(&self) -> Result<PathBuf, String> {
        if let Some(p) = &self.socket {
            return Ok(p.clone());
        }
        if let Some(cfg) = &self.config {
            return socket_from_config(cfg);
        }
        if let Some(d) = std::env::var_os("RUNTIME_DIRECTORY") {
            return Ok(PathBuf::from(d).join("skind.sock"));
        }
        let found: Vec<PathBuf> = std::fs::read_dir("/run")
            .map(|rd| {
                rd.filter_map(Result::ok)
                    .filter(|e| e.file_name().to_string_lossy().starts_with("skind-"))
                    .map(|e| e.path().join("skind.sock"))
                    .filter(|p| p.exists())
                    .collect()
            })
            .unwrap_or_default();
        match found.as_slice() {
            [one] => Ok(one.clone()),
            [] => Err("no control socket found: give --socket PATH or --config FILE".into()),
            many => Err(format!(
                "several skind instances run ({}); give --socket or --config",
                many.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
            )),
        }
    }

    pub fn connect(&self) -> Result<Client, String> {
        let path = self.socket_path()?;
        Client::connect(&path, Duration::from_secs_f64(self.timeout.clamp(0.1, 3600.0)))
            .map_err(|e| format!("cannot reach skind: {e}"))
    }

    /// One request; the reply or a message. `ok: false` is an error.
    pub fn call(&self, req: &Request) -> Result<Reply, String> {
        self.connect()?.call(req).map_err(|e| e.to_string())
    }
}

/// The socket path a config file implies, from its `[runtime]` table alone (the rest of the file
/// need not be valid for this).
pub fn socket_from_config(cfg: &Path) -> Result<PathBuf, String> {
    let text = skind::config::read_text(cfg, skind::config::FileKind::Config)
        .map_err(|e| format!("{}: {e}", cfg.display()))?;
    let table: toml::Table = text.parse().map_err(|e| format!("{}: {e}", cfg.display()))?;
    if let Some(p) = table.get("runtime").and_then(|r| r.get("control_socket")).and_then(|v| v.as_str()) {
        return Ok(PathBuf::from(p));
    }
    let stem = cfg.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(PathBuf::from(format!("/run/skind-{stem}/skind.sock")))
}

/// Prints the reply (JSON or `text`) and maps the outcome to an exit code.
pub fn finish(args: &SocketArgs, result: Result<Reply, String>, text: impl FnOnce(&Reply) -> String) -> ExitCode {
    match result {
        Ok(reply) => {
            if args.json {
                println!("{}", serde_json::to_string_pretty(&reply).unwrap_or_default());
            } else {
                println!("{}", text(&reply));
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            if args.json {
                println!("{}", serde_json::to_string(&Reply::error(e.clone())).unwrap_or_default());
            }
            eprintln!("skinctl: {e}");
            ExitCode::FAILURE
        }
    }
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ModeArg {
    Data,
    Event,
}

/// `skinctl mode data|event`.
#[derive(Debug, clap::Args)]
pub struct ModeArgs {
    pub mode: ModeArg,
    #[command(flatten)]
    pub socket: SocketArgs,
}

pub fn run_mode(a: ModeArgs) -> ExitCode {
    let mode = match a.mode {
        ModeArg::Data => SkinMode::Data,
        ModeArg::Event => SkinMode::Event,
    };
    let r = a.socket.call(&Request::SetMode { mode });
    finish(&a.socket, r, |_| format!("skin mode: {}", mode_name(mode)))
}

pub fn mode_name(m: SkinMode) -> &'static str {
    match m {
        SkinMode::Data => "data",
        SkinMode::Event => "event",
    }
}

/// `skinctl behaviour NAME`.
#[derive(Debug, clap::Args)]
pub struct BehaviourArgs {
    /// reactive, joint-compliant, joint-spline or kinesthetic.
    #[arg(value_parser = |s: &str| s.parse::<Preset>())]
    pub behaviour: Preset,
    #[command(flatten)]
    pub socket: SocketArgs,
}

pub fn run_behaviour(a: BehaviourArgs) -> ExitCode {
    let r = a.socket.call(&Request::SetBehaviour { behaviour: a.behaviour });
    finish(&a.socket, r, |_| format!("behaviour: {}", a.behaviour.name()))
}

/// `skinctl recover`.
#[derive(Debug, clap::Args)]
pub struct RecoverArgs {
    #[command(flatten)]
    pub socket: SocketArgs,
}

pub fn run_recover(a: RecoverArgs) -> ExitCode {
    let r = a.socket.call(&Request::Recover);
    finish(&a.socket, r, |r| r.message.clone().unwrap_or_else(|| "recovering".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn socket_path_follows_the_config() {
        let example = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml"));
        assert_eq!(socket_from_config(example).unwrap(), PathBuf::from("/run/skind-tomm-right-arm/skind.sock"));
        let dir = std::env::temp_dir().join(format!("skinctl-ctl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cfg = dir.join("left.toml");
        std::fs::write(&cfg, "[runtime]\ncontrol_socket = \"/tmp/left.sock\"\n").unwrap();
        assert_eq!(socket_from_config(&cfg).unwrap(), PathBuf::from("/tmp/left.sock"));
        std::fs::write(&cfg, "[robot]\nmodel = \"ur5\"\n").unwrap();
        assert_eq!(socket_from_config(&cfg).unwrap(), PathBuf::from("/run/skind-left/skind.sock"));
        let args = SocketArgs { socket: Some("/x.sock".into()), config: Some(cfg), json: false, timeout: 1.0 };
        assert_eq!(args.socket_path().unwrap(), PathBuf::from("/x.sock"));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn seconds_are_positive_finite_and_bounded() {
        assert_eq!(positive_seconds("2.5"), Ok(2.5));
        assert_eq!(positive_seconds(" 1e6 "), Ok(1e6));
        for bad in ["nan", "NaN", "inf", "-inf", "0", "-1", "1e300", "1000001", "soon", ""] {
            assert!(positive_seconds(bad).is_err(), "{bad} accepted");
        }
        // What the callers compute from the largest value still makes a Duration.
        let _ = Duration::from_secs_f64(MAX_SECONDS * 3.0 + 10.0);
    }
}
