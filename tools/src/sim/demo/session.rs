//! One run of the experiment in one skin mode: ur-sim and skin-sim in-process, the real daemon
//! ([`Daemon::start`], trace on) between them over loopback, and the numbers the summary needs.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nalgebra::{Vector3, Vector4};

use crate::sim::skinsim::runner::{RunOptions, RunReport, SharedQ, run_realtime};
use crate::sim::skinsim::transport::Transport;
use crate::sim::skinsim::{Scenario, SimOptions, SkinSim, rtde_q};
use crate::sim::ursim::{Flavour, SimConfig, UrSim};
use skind::config::Config;
use skind::daemon::{Daemon, Options, TraceSample};
use skind::model::{DOF, forward_kinematics};
use skind::pipeline::accept::counters::BoxCountersSnapshot;
use skind::pipeline::supervisor::SupervisorState;
use skind::runtime::histogram::LatencySummary;
use skind::runtime::rt::monotonic_ns;
use skind::skin::{SkinMode, Transport as BoxTransport};

use super::cpu;

/// What the live status line shows (about every 100 ms).
#[derive(Debug, Clone, Default)]
pub struct Live {
    pub mode: &'static str,
    /// Scenario time [s].
    pub t_s: f64,
    pub phase: String,
    pub state: String,
    pub active_cells: usize,
    /// |qd_cmd| [rad/s].
    pub qd_norm: f64,
    /// Largest F_z,i now [N].
    pub fz_max: f64,
    pub frames: u64,
    pub drops: u64,
}

/// Per scenario phase, what the daemon did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PhaseStats {
    pub name: String,
    pub max_active_cells: usize,
    pub peak_fz: f64,
    pub peak_qd: f64,
    pub ticks: usize,
}

/// One traced tick, on the scenario's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TracePoint {
    pub t_s: f64,
    pub sample: TraceSample,
}

/// What one mode's run leaves behind.
#[derive(Debug, Clone)]
pub struct ModeRun {
    pub mode: SkinMode,
    pub scenario_s: f64,
    /// Supervisor states in the order they were first seen.
    pub states_seen: Vec<String>,
    /// Times the supervisor left Active during the scenario, from the per-tick trace (exact,
    /// unlike `states_seen`, which is polled every 20 ms).
    pub faults: usize,
    pub phases: Vec<PhaseStats>,
    /// max over ticks and joints of |tau_skin,i| [Nm].
    pub peak_tau: f64,
    /// max over ticks of max_i F_z,i [N] (the fused force of Alg. 1).
    pub peak_fz: f64,
    /// max over ticks of the most pressed cell's contact and proximity terms of Alg. 1 [N]
    /// (alpha_c F_c, alpha_p F_p).
    pub peak_terms: [f64; 2],
    /// max over ticks of |qd_cmd| [rad/s].
    pub peak_qd: f64,
    /// The cell with the largest F_z,i of the run (config id) and its table index.
    pub most_touched: Option<(u16, usize)>,
    pub q_start: [f64; DOF],
    pub q_end: [f64; DOF],
    /// |q_end - q_start| [rad].
    pub dq_norm: f64,
    /// How far the most-touched cell moved [m], and how far along the push (-n of the cell at
    /// the start) [m]: positive = away from the object.
    pub cell_displacement_m: f64,
    pub moved_away_m: f64,
    /// Summed over the boxes.
    pub counters: BoxCountersSnapshot,
    pub sim: RunReport,
    pub ticks: u64,
    pub overruns: u64,
    pub lateness: LatencySummary,
    /// CPU of the whole process (daemon and both simulators) and of the control thread, per
    /// second of wall time [%] over the scenario.
    pub cpu_process_pct: f64,
    pub cpu_control_pct: f64,
    pub trace: Vec<TracePoint>,
    pub stopped_cleanly: bool,
    pub rt_warnings: Vec<String>,
}

/// A UDP port on 127.0.0.1 that was free a moment ago.
pub fn free_udp_port() -> Result<u16, String> {
    let s = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("no free UDP port: {e}"))?;
    s.local_addr().map(|a| a.port()).map_err(|e| e.to_string())
}

/// `config` pointed at the in-process simulators: RTDE, script and dashboard ports of `ursim`,
/// every box over UDP on loopback (ingress on an ephemeral port, COMMAND on a free port).
pub fn loopback_config(config: &Config, ursim: &UrSim) -> Result<Config, String> {
    let command_ports = config.skin().boxes.iter().map(|_| free_udp_port()).collect::<Result<Vec<_>, _>>()?;
    let cfg = config
        .with_edits(|f| {
            f.rtde.host = "127.0.0.1".into();
            f.rtde.port = ursim.rtde_addr().port();
            f.rtde.script_port = ursim.primary_addr().map_or(0, |a| a.port());
            f.rtde.dashboard_port = ursim.dashboard_addr().map_or(0, |a| a.port());
            for (b, port) in f.skin.boxes.iter_mut().zip(&command_ports) {
                b.transport = BoxTransport::Udp;
                b.interface = None;
                b.source = "127.0.0.1".into();
                b.listen = Some("127.0.0.1:0".into());
                b.command = Some(format!("127.0.0.1:{port}"));
            }
        })
        .map_err(|e| e.to_string())?;
    Ok(cfg)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn mode_name(m: SkinMode) -> &'static str {
    match m {
        SkinMode::Data => "data",
        SkinMode::Event => "event",
    }
}

/// Runs `scenario` (cut at `duration_s` when given) in `mode`; `live` is called about every
/// 100 ms. Needs a multi-threaded tokio runtime.
pub async fn run_mode(
    config: &Config,
    scenario: &Scenario,
    mode: SkinMode,
    duration_s: Option<f64>,
    live: &mut dyn FnMut(&Live),
) -> Result<ModeRun, String> {
    let mut sim_cfg = SimConfig::loopback(Flavour::ESeries);
    if let Some(q) = scenario.robot.q {
        sim_cfg.initial_q = q;
    }
    let ursim = UrSim::start(sim_cfg).await.map_err(|e| format!("ur-sim: {e}"))?;
    let cfg = loopback_config(config, &ursim)?;
    let opts = Options {
        mode: Some(mode),
        dry_run: false,
        require_rt: false,
        control_socket: false,
        trace: true,
        record: None,
    };
    let mut daemon = Daemon::start(&cfg, &opts).await.map_err(|e| format!("daemon: {e}"))?;
    let rt_warnings: Vec<String> =
        daemon.rt_applied.warnings.iter().chain(&daemon.link_applied.warnings).cloned().collect();

    // The robot program plays before the skin starts (phase I is idle anyway).
    let mut states_seen: Vec<String> = Vec::new();
    let mut note_state = |daemon: &Daemon| {
        if let Some(p) = daemon.status() {
            let name = match (p.state, p.problem) {
                (SupervisorState::Faulted(r), _) => format!("faulted ({r})"),
                (s, Some(r)) if s != SupervisorState::Active => format!("{} ({r})", s.name()),
                (s, _) => s.name().to_string(),
            };
            if !states_seen.contains(&name) {
                states_seen.push(name);
            }
        }
    };
    let t_wait = Instant::now();
    while !daemon.shared.link.playing.load(Ordering::Relaxed) {
        note_state(&daemon);
        if t_wait.elapsed() > Duration::from_secs(10) {
            return Err("the daemon did not get the robot program playing on ur-sim within 10 s".into());
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }

    // skin-sim: the boxes send to the daemon's actual ingress addresses.
    let listen = daemon
        .listen
        .iter()
        .map(|addr| addr.ok_or("a UDP box without a local address").map(|a: SocketAddr| a.to_string()))
        .collect::<Result<Vec<_>, _>>()?;
    let skin_cfg = cfg
        .with_edits(|f| {
            for (b, a) in f.skin.boxes.iter_mut().zip(listen) {
                b.listen = Some(a);
            }
        })
        .map_err(|e| e.to_string())?;
    let sim_opts = SimOptions { mode: Some(mode), ..SimOptions::default() };
    let mut skin = SkinSim::new(&skin_cfg, scenario.clone(), sim_opts).map_err(|e| format!("skin-sim: {e}"))?;
    let mut transport = Transport::udp(&skin_cfg.skin().boxes, None).map_err(|e| format!("skin-sim: {e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    let shared_q: SharedQ = Arc::new(Mutex::new(None));
    let observer = rtde_q::spawn(
        ursim.rtde_addr(),
        cfg.rtde().frequency,
        shared_q.clone(),
        stop.clone(),
        Arc::new(rtde_q::RtdeQStats::default()),
    );
    let t_wait = Instant::now();
    while shared_q.lock().map(|g| g.is_none()).unwrap_or(true) {
        if t_wait.elapsed() > Duration::from_secs(5) {
            stop.store(true, Ordering::Relaxed);
            return Err("skin-sim: no joint positions from ur-sim within 5 s".into());
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }

    let scenario_s = duration_s.unwrap_or(scenario.duration_s).min(scenario.duration_s.max(0.0));
    let q_start = ursim.snapshot().q;
    let run_opts = RunOptions {
        duration: Some(Duration::from_secs_f64(scenario_s)),
        tick_ns: None,
        live_q: Some(shared_q.clone()),
    };
    let (cpu0, ctl0) = (cpu::process_s(), cpu::threads_s("skind-control"));
    let t0_ns = monotonic_ns();
    let wall0 = Instant::now();
    let runner_stop = stop.clone();
    let runner = std::thread::Builder::new()
        .name("skin-sim".into())
        .spawn(move || run_realtime(&mut skin, &mut transport, &run_opts, &runner_stop))
        .map_err(|e| format!("skin-sim thread: {e}"))?;

    let mut raw: Vec<TraceSample> = Vec::with_capacity((scenario_s * 600.0) as usize + 1024);
    let mut last_live = Instant::now() - Duration::from_secs(1);
    while !runner.is_finished() {
        tokio::time::sleep(Duration::from_millis(20)).await;
        daemon.drain_trace(&mut raw);
        note_state(&daemon);
        let p = daemon.status();
        if last_live.elapsed() >= Duration::from_millis(100) {
            last_live = Instant::now();
            let t_s = (monotonic_ns().saturating_sub(t0_ns)) as f64 * 1e-9;
            let counters = sum_counters(&daemon);
            live(&Live {
                mode: mode_name(mode),
                t_s,
                phase: phase_at(scenario, t_s).unwrap_or("-").to_string(),
                state: p.map_or("-".into(), |p| p.state.name().to_string()),
                active_cells: p.map_or(0, |p| p.torque.active_cells),
                qd_norm: p.map_or(0.0, |p| norm(&p.qd_cmd)),
                fz_max: raw.last().map_or(0.0, |s| s.fz_max),
                frames: counters.frames,
                drops: counters.queue_drops,
            });
        }
    }
    let sim = runner.join().map_err(|_| "the skin-sim thread panicked".to_string())?;
    let wall = wall0.elapsed().as_secs_f64().max(1e-9);
    let (cpu1, ctl1) = (cpu::process_s(), cpu::threads_s("skind-control"));
    let q_end = ursim.snapshot().q;
    let summary = daemon.stop(Duration::from_secs(2)).await;
    raw.extend_from_slice(&summary.trace);
    stop.store(true, Ordering::Relaxed);
    let _ = tokio::task::spawn_blocking(move || observer.join()).await;
    ursim.shutdown().await;

    let trace: Vec<TracePoint> = raw
        .iter()
        .filter(|s| s.t_ns >= t0_ns)
        .map(|s| TracePoint { t_s: (s.t_ns - t0_ns) as f64 * 1e-9, sample: *s })
        .filter(|p| p.t_s <= scenario_s)
        .collect();
    let mut counters = BoxCountersSnapshot::default();
    for b in &summary.boxes {
        add_counters(&mut counters, b);
    }
    let (mut peak_tau, mut peak_fz, mut peak_qd, mut touched) = (0.0f64, 0.0f64, 0.0f64, None);
    let mut peak_terms = [0.0f64; 2];
    for p in &trace {
        let s = &p.sample;
        peak_terms = [peak_terms[0].max(s.fz_terms[0]), peak_terms[1].max(s.fz_terms[1])];
        peak_tau = s.tau_skin.iter().fold(peak_tau, |m, t| m.max(t.abs()));
        peak_qd = peak_qd.max(norm(&s.qd_cmd));
        if s.fz_max > peak_fz {
            peak_fz = s.fz_max;
            touched = Some(s.fz_cell);
        }
    }
    let phases = scenario
        .phases
        .iter()
        .map(|ph| {
            let mut st = PhaseStats { name: ph.name.clone(), ..PhaseStats::default() };
            for p in trace.iter().filter(|p| p.t_s >= ph.start && p.t_s < ph.end) {
                st.ticks += 1;
                st.max_active_cells = st.max_active_cells.max(p.sample.active_cells);
                st.peak_fz = st.peak_fz.max(p.sample.fz_max);
                st.peak_qd = st.peak_qd.max(norm(&p.sample.qd_cmd));
            }
            st
        })
        .collect();
    let most_touched = touched.and_then(|i| cfg.skin().cells.get(i).map(|c| (c.id, i)));
    let (cell_displacement_m, moved_away_m) = match most_touched {
        Some((_, i)) => displacement(&cfg, i, &q_start, &q_end),
        None => (0.0, 0.0),
    };
    let faults = trace.windows(2).filter(|w| w[0].sample.is_active() && !w[1].sample.is_active()).count();
    let dq: Vec<f64> = q_end.iter().zip(&q_start).map(|(a, b)| a - b).collect();
    Ok(ModeRun {
        mode,
        scenario_s,
        states_seen,
        faults,
        phases,
        peak_tau,
        peak_fz,
        peak_terms,
        peak_qd,
        most_touched,
        q_start,
        q_end,
        dq_norm: norm(&dq),
        cell_displacement_m,
        moved_away_m,
        counters,
        sim,
        ticks: summary.loop_stats.ticks,
        overruns: summary.loop_stats.overruns,
        lateness: summary.loop_stats.lateness,
        cpu_process_pct: 100.0 * (cpu1 - cpu0) / wall,
        cpu_control_pct: 100.0 * (ctl1 - ctl0) / wall,
        trace,
        stopped_cleanly: summary.stopped_cleanly,
        rt_warnings,
    })
}

/// Where cell `i` is in the base frame at `q_start` and `q_end`: how far it moved, and how far
/// along its start normal's opposite (the direction the object pushes it).
fn displacement(cfg: &Config, i: usize, q_start: &[f64; DOF], q_end: &[f64; DOF]) -> (f64, f64) {
    let cell = &cfg.skin().cells[i];
    let at = |q: &[f64; DOF]| {
        let f = forward_kinematics(cfg.robot(), q);
        let pose = f.t[cell.link.min(DOF)] * cell.pose;
        let p: Vector4<f64> = pose.column(3).into_owned();
        let n: Vector3<f64> = pose.fixed_view::<3, 1>(0, 2).into_owned();
        (Vector3::new(p.x, p.y, p.z), n)
    };
    let (p0, n0) = at(q_start);
    let (p1, _) = at(q_end);
    let d = p1 - p0;
    (d.norm(), -d.dot(&n0))
}

fn phase_at(scenario: &Scenario, t: f64) -> Option<&str> {
    scenario.phases.iter().find(|p| t >= p.start && t < p.end).map(|p| p.name.as_str())
}

fn add_counters(sum: &mut BoxCountersSnapshot, b: &BoxCountersSnapshot) {
    sum.frames += b.frames;
    sum.records += b.records;
    sum.bytes += b.bytes;
    sum.malformed_frames += b.malformed_frames;
    sum.foreign_sources += b.foreign_sources;
    sum.unknown_cells += b.unknown_cells;
    sum.sequence_gaps += b.sequence_gaps;
    sum.duplicates += b.duplicates;
    sum.reordered += b.reordered;
    sum.restarts += b.restarts;
    sum.queue_drops += b.queue_drops;
    sum.kernel_drops += b.kernel_drops;
    sum.box_overflows += b.box_overflows;
    sum.keyframe_requests += b.keyframe_requests;
    sum.mode_resends += b.mode_resends;
    let (k, o) = (&mut sum.kinds, &b.kinds);
    k.data += o.data;
    k.force_events += o.force_events;
    k.proximity_events += o.proximity_events;
    k.other_events += o.other_events;
    k.keyframes += o.keyframes;
    k.heartbeats += o.heartbeats;
}

fn sum_counters(d: &Daemon) -> BoxCountersSnapshot {
    let mut sum = BoxCountersSnapshot::default();
    for b in &d.shared.boxes {
        add_counters(&mut sum, &b.counters.snapshot(b.id));
    }
    sum
}
