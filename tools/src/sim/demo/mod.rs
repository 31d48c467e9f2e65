//! The demo (skind-tools' `demo` binary): the first paper's paper-push experiment (Sec. III-A,
//! Fig. 7, Table I) against in-process simulators. ur-sim (RTDE, secondary, dashboard on
//! ephemeral loopback ports) and skin-sim (real-time runner over UDP, joint positions live from
//! ur-sim over RTDE) run inside this process; the real daemon ([`Daemon::start`](skind::daemon::Daemon::start),
//! trace on) runs between them, first in data mode and then in event mode, each against a fresh
//! ur-sim. A status line is shown while it runs; a summary and a Fig. 7-like PNG come at the end
//! (docs/demo.md).

pub mod config_file;
pub mod cpu;
pub mod figure;
pub mod session;
pub mod skin;

use std::fmt::Write as _;
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::sim::skinsim::Scenario;
pub use config_file::write_config_file;
pub use session::{Live, ModeRun, PhaseStats, TracePoint, free_udp_port, loopback_config, run_mode};
pub use skin::SkinThread;
use skind::config::Config;
use skind::skin::SkinMode;

/// The default arm configuration and scenario (relative to the repository root).
pub const DEFAULT_CONFIG: &str = "config/tomm-right-arm.toml";
pub const DEFAULT_SCENARIO: &str = "config/scenarios/paper-push.toml";

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Scenario file (default: config/scenarios/paper-push.toml).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Where the plot goes.
    #[arg(long, default_value = "skind-demo.png")]
    pub out: PathBuf,
    /// Cut every run after this many seconds of the scenario (default: the whole scenario).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Run only this mode (default: data, then event).
    #[arg(long, value_parser = ["data", "event"])]
    pub only: Option<String>,
}

/// What a demo needs.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    pub config: Config,
    pub scenario: Scenario,
    pub modes: Vec<SkinMode>,
    /// Scenario seconds per run (None: the scenario's duration).
    pub duration_s: Option<f64>,
    /// The PNG to write (None: no plot).
    pub out: Option<PathBuf>,
}

/// What a demo leaves.
#[derive(Debug, Clone)]
pub struct Demo {
    pub runs: Vec<ModeRun>,
    pub plot: Option<PathBuf>,
}

/// Runs every mode in turn and draws the figure. Needs a multi-threaded tokio runtime.
pub async fn run_demo(opts: &DemoOptions, live: &mut dyn FnMut(&Live)) -> Result<Demo, String> {
    let mut runs = Vec::new();
    for &mode in &opts.modes {
        runs.push(run_mode(&opts.config, &opts.scenario, mode, opts.duration_s, live).await?);
    }
    if let Some(out) = &opts.out {
        figure::draw(&runs, &opts.scenario, out)?;
    }
    Ok(Demo { runs, plot: opts.out.clone() })
}

/// The live status line.
pub fn live_line(l: &Live) -> String {
    format!(
        "[{:<5}] t {:5.1} s  phase {:<3} {:<10} active cells {:>3}  |qd| {:.3} rad/s  F_z {:5.2} N  frames {:>7}  drops {}",
        l.mode, l.t_s, l.phase, l.state, l.active_cells, l.qd_norm, l.fz_max, l.frames, l.drops
    )
}

fn mode_name(m: SkinMode) -> &'static str {
    match m {
        SkinMode::Data => "data",
        SkinMode::Event => "event",
    }
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// The end-of-run summary, as printed.
pub fn summary_text(demo: &Demo) -> String {
    let mut s = String::new();
    for r in &demo.runs {
        let _ = writeln!(s, "== {} mode ({:.1} s of the scenario) ==", mode_name(r.mode), r.scenario_s);
        let _ = writeln!(
            s,
            "  supervisor states: {}; left Active {} time(s) during the scenario",
            r.states_seen.join(" -> "),
            r.faults
        );
        let phases: Vec<String> = r
            .phases
            .iter()
            .filter(|p| p.ticks > 0)
            .map(|p| format!("{} ({} act., {:.1} N, {:.3} rad/s)", p.name, p.max_active_cells, p.peak_fz, p.peak_qd))
            .collect();
        let _ = writeln!(s, "  phases seen (max active cells, peak F_z, peak |qd|): {}", phases.join(", "));
        let cell = r.most_touched.map_or("none".to_string(), |(id, _)| format!("cell {id}"));
        let _ = writeln!(
            s,
            "  peak skin torque {:.3} Nm, peak F_z {:.2} N ({cell}; of Alg. 1's terms, contact up to {:.2} N, proximity up to {:.2} N), peak |qd_cmd| {:.3} rad/s",
            r.peak_tau, r.peak_fz, r.peak_terms[0], r.peak_terms[1], r.peak_qd
        );
        let _ = writeln!(
            s,
            "  arm moved away: |dq| {:.3} rad; the most pressed cell moved {:.1} mm, {:.1} mm along the push",
            r.dq_norm,
            r.cell_displacement_m * 1e3,
            r.moved_away_m * 1e3
        );
        let c = &r.counters;
        let _ = writeln!(
            s,
            "  counters: frames {} (sent {}), records {}, queue drops {}, kernel drops {}, sequence gaps {}, malformed {}, unknown cells {}, keyframe requests {}",
            c.frames,
            r.sim.frames_sent,
            c.records,
            c.queue_drops,
            c.kernel_drops,
            c.sequence_gaps,
            c.malformed_frames,
            c.unknown_cells,
            c.keyframe_requests
        );
        let _ = writeln!(s, "  records by kind: {}", c.kinds);
        let l = &r.lateness;
        let _ = writeln!(
            s,
            "  control loop: {} ticks, {} overruns; tick lateness p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms",
            r.ticks,
            r.overruns,
            ms(l.p50_ns),
            ms(l.p99_ns),
            ms(l.max_ns)
        );
        let _ = writeln!(
            s,
            "  CPU: process (daemon + both simulators) {:.1} % of one core, control thread {:.1} %",
            r.cpu_process_pct, r.cpu_control_pct
        );
        let _ = writeln!(s, "  controlled stop: {}", if r.stopped_cleanly { "clean" } else { "timed out" });
        for w in &r.rt_warnings {
            let _ = writeln!(s, "  note: control thread: {w}");
        }
    }
    if let Some(p) = &demo.plot {
        let _ = writeln!(s, "plot (Fig. 7): {}", p.display());
    }
    s
}

/// `demo [--config FILE] [--scenario FILE] [--out PNG]`.
pub fn run(args: Args, config: Option<PathBuf>) -> ExitCode {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("error"));
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
    match demo_main(args, config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skind demo: {e}");
            ExitCode::FAILURE
        }
    }
}

fn demo_main(args: Args, config: Option<PathBuf>) -> Result<(), String> {
    let config_path = config.unwrap_or_else(|| PathBuf::from(DEFAULT_CONFIG));
    let scenario_path = args.scenario.unwrap_or_else(|| PathBuf::from(DEFAULT_SCENARIO));
    let config = skind::config::load(&config_path).map_err(|e| format!("{}: {e}", config_path.display()))?;
    let scenario = Scenario::load(&scenario_path).map_err(|e| format!("{}: {e}", scenario_path.display()))?;
    let modes = match args.only.as_deref() {
        Some("data") => vec![SkinMode::Data],
        Some("event") => vec![SkinMode::Event],
        _ => vec![SkinMode::Data, SkinMode::Event],
    };
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(format!("--duration must be > 0, got {d}"));
    }
    let opts = DemoOptions { config, scenario, modes, duration_s: args.duration, out: Some(args.out.clone()) };
    let secs = opts.duration_s.unwrap_or(opts.scenario.duration_s).min(opts.scenario.duration_s);
    eprintln!(
        "skind demo: scenario {} ({:.0} s per mode), {} cells, ur-sim and skin-sim in-process on loopback",
        opts.scenario.name,
        secs,
        opts.config.skin().cells.len()
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("skind-io")
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let tty = std::io::stderr().is_terminal();
    let mut last_mode = "";
    let mut last_plain = -1.0f64;
    let mut live = |l: &Live| {
        let line = live_line(l);
        let mut err = std::io::stderr().lock();
        if tty {
            if !last_mode.is_empty() && last_mode != l.mode {
                let _ = writeln!(err);
            }
            let _ = write!(err, "\r{line}\x1b[K");
            let _ = err.flush();
        } else if last_mode != l.mode || l.t_s - last_plain >= 1.0 {
            // Not a terminal: one plain line a second.
            let _ = writeln!(err, "{line}");
            last_plain = l.t_s;
        }
        last_mode = l.mode;
    };
    let demo = rt.block_on(run_demo(&opts, &mut live))?;
    if tty {
        eprintln!();
    }
    print!("{}", summary_text(&demo));
    Ok(())
}

/// Reads a PNG's width and height (for checks of the written plot).
pub fn png_size(path: &Path) -> Result<(u32, u32), String> {
    let f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let r = png::Decoder::new(std::io::BufReader::new(f)).read_info().map_err(|e| e.to_string())?;
    let i = r.info();
    Ok((i.width, i.height))
}
