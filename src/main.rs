//! skind: the daemon. `skind --config FILE` runs it against the arm in the file (the demo
//! against the simulators is skind-tools' `demo` binary).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, ValueEnum};
use skind::daemon::{self, Options};
use skind::skin::SkinMode;

#[derive(Parser)]
#[command(
    name = "skind",
    version,
    about = "Real-time tactile skin controller for a UR arm",
    after_help = "Examples:
  skind --config config/tomm-right-arm.toml     run the arm of that file (as root, as the systemd unit)
  skind --config arm.toml --dry-run             first bring-up: everything runs, zero velocity commanded
  skind --config arm.toml --mode event --record run.csv   event mode, every tick into a CSV file"
)]
struct Cli {
    /// The arm's configuration file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Skin mode; overrides the config. The daemon commands the boxes into it at start.
    #[arg(long)]
    mode: Option<Mode>,
    /// Run everything but command zero velocity (first bring-up on a real arm).
    #[arg(long)]
    dry_run: bool,
    /// Refuse to start without SCHED_FIFO, pinning and locked memory.
    #[arg(long)]
    require_rt: bool,
    /// Write every tick's trace (state, skin force, q, qd, commands, torques) to this CSV file.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// With --record: one row per this many milliseconds (rounded up to whole control periods)
    /// instead of every tick.
    #[arg(long, value_name = "MS", default_value_t = 0, requires = "record")]
    record_every_ms: u64,
    /// Log format.
    #[arg(long, default_value = "text")]
    log_format: LogFormat,
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    Data,
    Event,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let mode = cli.mode.map(|m| match m {
        Mode::Data => SkinMode::Data,
        Mode::Event => SkinMode::Event,
    });
    skind::runtime::logging::init(match cli.log_format {
        LogFormat::Text => skind::runtime::logging::LogFormat::Text,
        LogFormat::Json => skind::runtime::logging::LogFormat::Json,
    });
    let Some(path) = cli.config else {
        eprintln!("skind: --config FILE is required (try config/tomm-right-arm.toml; the demo is skind-tools' `demo`)");
        return ExitCode::from(2);
    };
    let config = match skind::config::load(&path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let record = cli
        .record
        .map(|path| daemon::RecordOptions { path, interval: std::time::Duration::from_millis(cli.record_every_ms) });
    let opts =
        Options { mode, dry_run: cli.dry_run, require_rt: cli.require_rt, control_socket: true, trace: false, record };
    // One I/O thread (this one) for every task: the ingress, the RTDE link and the control
    // socket each wake it only when they have work, and no second worker is woken to steal it
    // (a multi-thread runtime woke two threads for many single wake-ups). The control thread is
    // its own OS thread. Its blocking pool (control-socket replies, host-name lookups, the stop's
    // joins) gets small stacks and a bound: with memory locked, every thread's stack is resident.
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .thread_stack_size(512 << 10)
        .max_blocking_threads(16)
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("skind: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = rt.block_on(async {
        // SIGTERM (systemd), SIGINT (Ctrl-C), SIGHUP (the terminal or SSH session of a daemon
        // started by hand went away) and SIGQUIT all make the controlled stop; their default
        // actions would end the process at once, with the arm left to the RTDE watchdog.
        // Registered before the start, so that one during the start is not fatal either.
        use tokio::signal::unix::{Signal, SignalKind, signal};
        let handle = |kind: SignalKind, name: &str| match signal(kind) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!("cannot handle {name}: {e}");
                None
            }
        };
        async fn received(s: &mut Option<Signal>) {
            match s {
                Some(s) => {
                    s.recv().await;
                }
                None => std::future::pending().await,
            }
        }
        let mut term = handle(SignalKind::terminate(), "SIGTERM");
        let mut int = handle(SignalKind::interrupt(), "SIGINT");
        // Started under `nohup` (SIGHUP ignored, so that a commissioning run survives the SSH
        // session): a handler would replace the ignored disposition, and logging out would stop
        // the arm. Keep it ignored.
        let mut hup = if signal_ignored(libc::SIGHUP) {
            tracing::info!("SIGHUP ignored (nohup): a hang-up does not stop skind");
            None
        } else {
            handle(SignalKind::hangup(), "SIGHUP")
        };
        let mut quit = handle(SignalKind::quit(), "SIGQUIT");
        let shutdown = async move {
            let name = tokio::select! {
                _ = received(&mut term) => "SIGTERM",
                _ = received(&mut int) => "SIGINT",
                _ = received(&mut hup) => "SIGHUP",
                _ = received(&mut quit) => "SIGQUIT",
            };
            tracing::info!("{name}: controlled stop");
        };
        daemon::run(&config, &opts, shutdown).await
    });
    match result {
        Ok(summary) => {
            tracing::info!(
                ticks = summary.loop_stats.ticks,
                overruns = summary.loop_stats.overruns,
                clean = summary.stopped_cleanly,
                "stopped"
            );
            // A dead control thread, link thread or ingress task, or an unfinished stop, exits
            // with a failure status, so that systemd (Restart=on-failure) starts the daemon again.
            match summary.failure() {
                Some(why) => {
                    tracing::error!("exiting with a failure status: {why}");
                    ExitCode::FAILURE
                }
                None => ExitCode::SUCCESS,
            }
        }
        Err(e) => {
            eprintln!("skind: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Whether `sig`'s disposition is SIG_IGN (inherited, e.g. from `nohup`).
fn signal_ignored(sig: libc::c_int) -> bool {
    // SAFETY: a null new action only reads the current one into `old`.
    unsafe {
        let mut old: libc::sigaction = std::mem::zeroed();
        libc::sigaction(sig, std::ptr::null(), &mut old) == 0 && old.sa_sigaction == libc::SIG_IGN
    }
}
