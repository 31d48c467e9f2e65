//! skin-sim: simulated skin interface boxes for the cells of a skind config, driven by a scenario
//! of physical stimuli (docs/skin-sim.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use clap::{Parser, ValueEnum};
use skind::runtime::net::parse_mac;
use skind::skin::SkinMode;
use skind_tools::skinsim::rtde_q;
use skind_tools::skinsim::runner::{RunOptions, SharedQ, run_realtime, run_virtual};
use skind_tools::skinsim::transport::{Transport, resolve};
use skind_tools::skinsim::{CellFault, FaultKind, LinkFaults, Scenario, ScenarioClock, SimOptions, SkinSim};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    Data,
    Event,
}

#[derive(Parser, Debug)]
#[command(
    name = "skin-sim",
    version,
    about = "Simulated skin interface boxes with physical stimuli",
    after_help = "Examples:
  skin-sim --config config/tomm-right-arm.toml --scenario paper-push --rtde 127.0.0.1 --start-on-command --repeat
                                   the push on the forearm once skind is up, again every 13 s, q from ur-sim
  skin-sim --config arm.toml --scenario idle --mode event --loss 0.01   an idle skin, 1 % of frames lost
  skin-sim --config arm.toml --scenario paper-push --virtual --duration 13   traffic figures, no sockets"
)]
struct Args {
    /// skind configuration (cell table, boxes, ingress addresses).
    #[arg(long)]
    config: PathBuf,
    /// Scenario file, or the name of one in config/scenarios/ (idle, paper-push, ...).
    #[arg(long)]
    scenario: String,
    /// Start mode of every cell (default: the config's [skin].mode).
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// Send every box's frames to this UDP address (default: each box's `listen` address).
    #[arg(long, conflicts_with = "interface")]
    dest: Option<String>,
    /// A box at its default addressing (SPEC 2.1): send to the destination subnet's broadcast
    /// address (127.255.255.255 on loopback) until the first COMMAND frame, then to its source.
    #[arg(long, conflicts_with = "interface")]
    broadcast_until_command: bool,
    /// Send raw Ethernet frames (EtherType 0x88B5) on this interface, e.g. `lo` (needs root).
    #[arg(long)]
    interface: Option<String>,
    /// Destination MAC for --interface (default: broadcast).
    #[arg(long, default_value = "ff:ff:ff:ff:ff:ff")]
    dest_mac: String,
    /// Joint positions live from a UR controller's RTDE interface (ur-sim or a real arm), read-only
    /// (`actual_q` only); default port 30004. Without it: the scenario's fixed or scripted q.
    #[arg(long)]
    rtde: Option<String>,
    /// Seed of every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many seconds (default: run until stopped).
    #[arg(long)]
    duration: Option<f64>,
    /// Hold the scenario at its start until the first COMMAND frame arrives (skind came up and
    /// commanded the boxes), then play it; the boxes send from the start either way.
    #[arg(long)]
    start_on_command: bool,
    /// Play the scenario again from its start after each of its `duration_s`.
    #[arg(long)]
    repeat: bool,
    /// Start sample rate of every cell [Hz] (default: the config's [skin].sample_rate_hz).
    #[arg(long)]
    rate: Option<f64>,
    /// Heartbeat (STATUS) period [ms].
    #[arg(long, default_value_t = 100)]
    heartbeat_ms: u64,
    /// Send a KEYFRAME snapshot of every cell this often in event mode [s] (SPEC.md 4.4
    /// recommends 1 s; default: only at start, on mode entry and on request).
    #[arg(long)]
    keyframe_s: Option<f64>,
    /// Probability that a frame is lost / duplicated / reordered / corrupted (one bit flipped).
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    #[arg(long, default_value_t = 0.0)]
    duplication: f64,
    #[arg(long, default_value_t = 0.0)]
    reordering: f64,
    #[arg(long, default_value_t = 0.0)]
    corruption: f64,
    /// Make a cell misbehave: CELL[:KIND], KIND = stuck-max (default), stuck-zero, frozen, dead.
    #[arg(long, value_name = "CELL[:KIND]")]
    stuck: Vec<String>,
    /// No sockets: run --duration seconds (default 10) of virtual time as fast as possible and
    /// print traffic and speed figures.
    #[arg(long = "virtual")]
    virtual_time: bool,
}

fn scenario_path(arg: &str, config: &Path) -> PathBuf {
    let p = PathBuf::from(arg);
    if p.exists() {
        return p;
    }
    let dir = config.parent().unwrap_or(Path::new(".")).join("scenarios");
    let named = dir.join(format!("{arg}.toml"));
    if named.exists() { named } else { p }
}

fn parse_stuck(s: &str) -> Result<CellFault, String> {
    let (cell, kind) = s.split_once(':').unwrap_or((s, "stuck-max"));
    let cell: u16 = cell.parse().map_err(|_| format!("--stuck {s}: cell id must be a number"))?;
    let kind = match kind {
        "stuck-max" => FaultKind::StuckMax,
        "stuck-zero" => FaultKind::StuckZero,
        "frozen" => FaultKind::Frozen,
        "dead" => FaultKind::Dead,
        k => return Err(format!("--stuck {s}: unknown kind {k} (stuck-max, stuck-zero, frozen, dead)")),
    };
    Ok(CellFault { cell, kind, start: 0.0 })
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("skin-sim: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    let config = skind::config::load(&args.config).map_err(|e| e.to_string())?;
    let scenario = Scenario::load(scenario_path(&args.scenario, &args.config)).map_err(|e| e.to_string())?;
    for (name, p) in [
        ("loss", args.loss),
        ("duplication", args.duplication),
        ("reordering", args.reordering),
        ("corruption", args.corruption),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(format!("--{name} {p}: a probability in 0..=1"));
        }
    }
    let cell_faults = args.stuck.iter().map(|s| parse_stuck(s)).collect::<Result<Vec<_>, _>>()?;
    let options = SimOptions {
        seed: args.seed,
        mode: args.mode.map(|m| match m {
            ModeArg::Data => SkinMode::Data,
            ModeArg::Event => SkinMode::Event,
        }),
        sample_rate_hz: args.rate,
        heartbeat_ns: args.heartbeat_ms.max(1) * 1_000_000,
        keyframe_ns: args.keyframe_s.map(|s| (s.max(0.001) * 1e9) as u64),
        link_faults: LinkFaults {
            loss: args.loss,
            duplication: args.duplication,
            reordering: args.reordering,
            corruption: args.corruption,
        },
        cell_faults,
        scenario_clock: ScenarioClock { on_first_command: args.start_on_command, repeat: args.repeat },
        ..Default::default()
    };
    let mut sim = SkinSim::new(&config, scenario, options).map_err(|e| e.to_string())?;
    let name = sim.scenario().name.clone();

    if args.virtual_time {
        let seconds = args.duration.unwrap_or(10.0);
        let r = run_virtual(&mut sim, seconds, None);
        let phases: Vec<String> = r
            .phases
            .iter()
            .map(|(n, secs, bytes, frames)| {
                let rate = if *secs > 0.0 { *bytes as f64 / secs } else { 0.0 };
                let ip = if *secs > 0.0 { (*bytes + 28 * frames) as f64 / secs } else { 0.0 };
                format!("{{\"phase\":\"{n}\",\"s\":{secs:.2},\"bytes_per_s\":{rate:.1},\"ip_bytes_per_s\":{ip:.1}}}")
            })
            .collect();
        println!(
            "{{\"scenario\":\"{name}\",\"cells\":{},\"simulated_s\":{:.3},\"frames\":{},\"bytes\":{},\"bytes_per_s\":{:.1},\"ip_bytes_per_s\":{:.1},\"event_records\":{},\"samples\":{},\"wall_s\":{:.3},\"samples_per_s\":{:.0},\"phases\":[{}]}}",
            sim.cell_count(),
            r.simulated_s,
            r.frames,
            r.bytes,
            r.bytes_per_s(),
            r.ip_bytes_per_s(),
            r.event_records,
            r.samples,
            r.wall_s,
            r.samples_per_wall_s(),
            phases.join(",")
        );
        return Ok(());
    }

    let mut transport = match &args.interface {
        Some(ifname) => {
            let mac = parse_mac(&args.dest_mac).map_err(|_| format!("--dest-mac {}: not a MAC", args.dest_mac))?;
            Transport::ethernet(ifname, &config.skin().boxes, mac).map_err(|e| e.to_string())?
        }
        None => {
            let dest = args.dest.as_deref().map(resolve).transpose().map_err(|e| e.to_string())?;
            let mut t = Transport::udp(&config.skin().boxes, dest).map_err(|e| e.to_string())?;
            if args.broadcast_until_command {
                t.broadcast_until_command().map_err(|e| format!("--broadcast-until-command: {e}"))?;
            }
            t
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        let _ = ctrlc_hook(move || stop.store(true, Ordering::Relaxed));
    }
    let mut live_q = None;
    if let Some(host) = &args.rtde {
        let addr = rtde_q::rtde_addr(host).map_err(|e| format!("--rtde {host}: {e}"))?;
        let shared: SharedQ = Arc::new(Mutex::new(None));
        let stats = Arc::new(rtde_q::RtdeQStats::default());
        rtde_q::spawn(addr, config.rtde().frequency, shared.clone(), stop.clone(), stats);
        // Objects anchored to links are placed at the first q stepped: wait for the live one.
        let t0 = std::time::Instant::now();
        while shared.lock().map(|g| g.is_none()).unwrap_or(true) {
            if t0.elapsed() > Duration::from_secs(5) {
                return Err(format!("--rtde {addr}: no joint positions within 5 s"));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        eprintln!("skin-sim: joint positions live from RTDE {addr}");
        live_q = Some(shared);
    }
    let opts = RunOptions { duration: args.duration.map(Duration::from_secs_f64), tick_ns: None, live_q };
    eprintln!(
        "skin-sim: {} cells on {} box(es), scenario {name}, seed {}",
        sim.cell_count(),
        config.skin().boxes.len(),
        args.seed
    );
    let r = run_realtime(&mut sim, &mut transport, &opts, &stop);
    println!(
        "{{\"scenario\":\"{name}\",\"steps\":{},\"late_steps\":{},\"frames\":{},\"bytes\":{},\"bytes_per_s\":{:.1},\"wire_bytes_per_s\":{:.1},\"send_errors\":{},\"commands\":{},\"command_errors\":{},\"samples\":{},\"elapsed_s\":{:.3}}}",
        r.steps,
        r.late_steps,
        r.frames_sent,
        r.bytes_sent,
        r.bytes_sent as f64 / r.elapsed_s.max(1e-9),
        (r.bytes_sent + r.overhead_bytes) as f64 / r.elapsed_s.max(1e-9),
        r.send_errors,
        r.commands,
        r.command_errors,
        r.samples,
        r.elapsed_s
    );
    Ok(())
}

/// Stop on SIGINT / SIGTERM: a thread waits for the signal with tokio's signal support.
fn ctrlc_hook(f: impl FnOnce() + Send + 'static) -> std::io::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    std::thread::spawn(move || {
        rt.block_on(async {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(_) => return,
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        });
        f();
    });
    Ok(())
}
