//! One trial of one fault: the rig started afresh, the arm moving under a held touch, the fault
//! injected at t0 and removed, the measurements read from the trace and the robot's log.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde::Serialize;
use skind::config::{Config, load};
use skind::control_socket::ControlHandler;
use skind::daemon::{Daemon, Options, TraceSample};
use skind::runtime::rt::monotonic_ns;
use skind::skin::SkinMode;
use skind_tools::sim::ursim::SimEvent;

use crate::child::{self, Ports, Skind};
use crate::robot::{Robot, RobotLog, event_name, program_state_name};
use crate::sender;
use crate::ticks::{self, Tick, ms};

/// The skin's touch begins this long after the box starts [s]; the fault comes `HOLD_S` later.
const PRESS_S: f64 = 1.5;
/// A child skind takes longer to start (exec, RTDE handshake, program upload).
const PRESS_CHILD_S: f64 = 2.5;
const HOLD_S: f64 = 0.4;
const MS: u64 = 1_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    Stall(u64),
    UrSimKilled,
    ProtectiveStop,
    EmergencyStop,
    DashboardStop,
    SigKill,
    SigStop,
    Silent,
    NoHeartbeats,
    GapStorm,
    Flood,
}

pub struct Spec {
    pub id: &'static str,
    pub name: &'static str,
    pub fault: Fault,
    pub mode: SkinMode,
    /// When the cause becomes observable (the detection is measured from there).
    pub observable: &'static str,
    /// What recovery is measured from.
    pub recovery_from: &'static str,
}

pub const SPECS: [Spec; 13] = [
    Spec {
        id: "1",
        name: "ur-sim stalled 200 ms",
        fault: Fault::Stall(200),
        mode: SkinMode::Data,
        observable: "last robot state + stale_after_ms",
        recovery_from: "stall off",
    },
    Spec {
        id: "2",
        name: "ur-sim stalled 2 s",
        fault: Fault::Stall(2000),
        mode: SkinMode::Data,
        observable: "last robot state + stale_after_ms",
        recovery_from: "stall off",
    },
    Spec {
        id: "3",
        name: "ur-sim killed, started again 1 s later",
        fault: Fault::UrSimKilled,
        mode: SkinMode::Data,
        observable: "t0 (connections closed)",
        recovery_from: "ur-sim started",
    },
    Spec {
        id: "4",
        name: "protective stop, cleared 0.5 s later",
        fault: Fault::ProtectiveStop,
        mode: SkinMode::Data,
        observable: "t0 (next robot state)",
        recovery_from: "`recover`",
    },
    Spec {
        id: "5",
        name: "e-stop, released and powered on 0.5 s later",
        fault: Fault::EmergencyStop,
        mode: SkinMode::Data,
        observable: "t0 (next robot state)",
        recovery_from: "`recover`",
    },
    Spec {
        id: "6",
        name: "program stopped from the dashboard",
        fault: Fault::DashboardStop,
        mode: SkinMode::Data,
        observable: "t0 (next robot state)",
        recovery_from: "`recover`, 0.5 s later",
    },
    Spec {
        id: "7",
        name: "skind SIGKILL, started again 1 s later",
        fault: Fault::SigKill,
        mode: SkinMode::Data,
        observable: "t0: robot side",
        recovery_from: "skind started",
    },
    Spec {
        id: "8",
        name: "skind SIGSTOP, SIGCONT 1 s later",
        fault: Fault::SigStop,
        mode: SkinMode::Data,
        observable: "t0: robot side",
        recovery_from: "SIGCONT",
    },
    Spec {
        id: "9",
        name: "skin box silent 0.5 s",
        fault: Fault::Silent,
        mode: SkinMode::Data,
        observable: "last frame + skin_silence_ms",
        recovery_from: "box sends again",
    },
    Spec {
        id: "10a",
        name: "skin box silent 1 s, event mode",
        fault: Fault::Silent,
        mode: SkinMode::Event,
        observable: "last heartbeat + heartbeat_timeout_ms",
        recovery_from: "box sends again",
    },
    Spec {
        id: "10b",
        name: "heartbeats lost 1 s, event mode",
        fault: Fault::NoHeartbeats,
        mode: SkinMode::Event,
        observable: "last heartbeat + heartbeat_timeout_ms",
        recovery_from: "heartbeats again",
    },
    Spec {
        id: "11",
        name: "gap storm: 10 frames, each 19 sequence numbers ahead",
        fault: Fault::GapStorm,
        mode: SkinMode::Data,
        observable: "the frame that brought the lost frames to the storm limit",
        recovery_from: "the first frame in order after the storm",
    },
    Spec {
        id: "12",
        name: "flood from 127.0.0.2 at the box's port, 2 s",
        fault: Fault::Flood,
        mode: SkinMode::Data,
        observable: "- (no fault expected)",
        recovery_from: "-",
    },
];

/// What one trial measured [ms, rad/s]. None: not seen.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Trial {
    pub fault: String,
    pub rep: usize,
    /// The daemon commanded a velocity in the last tick before t0.
    pub moving: bool,
    pub cmd_speed0: Option<f64>,
    pub robot_speed0: Option<f64>,
    /// From the observable instant to the first Faulted tick.
    pub detect_ms: Option<f64>,
    /// From t0 to the first Faulted tick.
    pub detect_from_t0_ms: Option<f64>,
    pub reason: Option<String>,
    /// From the first Faulted tick to the first zero command.
    pub zero_ms: Option<f64>,
    /// The ramp's own time at `fault_deceleration` from the command at detection, plus one period.
    pub ramp_ms: Option<f64>,
    pub recover_ms: Option<f64>,
    /// The first non-zero command after Active again, from the same instant as `recover_ms`.
    pub follow_ms: Option<f64>,
    /// From t0: the robot program's watchdog stopped it (SIGKILL / SIGSTOP).
    pub watchdog_ms: Option<f64>,
    /// The run watchdog's stop after the last command the program applied, and the arm at rest
    /// after that stop, both in controller time [ms].
    pub watchdog_after_last_command_ms: Option<f64>,
    pub rest_after_watchdog_ms: Option<f64>,
    /// From t0: the arm at rest.
    pub rest_ms: Option<f64>,
    /// From the recovery's start: the arm moving again.
    pub moving_again_ms: Option<f64>,
    /// Every supervisor state the trace went through after t0, with its reason [ms from t0].
    pub states: Vec<String>,
    /// The supervisor's failing check whenever it changed after t0 (what a fault waited for).
    pub problems: Vec<String>,
    pub robot: String,
    pub extra: BTreeMap<String, f64>,
    pub note: String,
}

/// The instants one injection produced.
#[derive(Default)]
struct Marks {
    t0: u64,
    /// The cause became observable (None: computed from the trace or not defined).
    observable: Option<u64>,
    /// Recovery is measured from here.
    from: Option<u64>,
    extra: BTreeMap<String, f64>,
    note: String,
    /// The trial's end (the box stops; events after it are the end's, not the fault's).
    end: u64,
    problems: Vec<(u64, Option<String>)>,
}

pub async fn run(spec: &Spec, rep: usize) -> Trial {
    match spec.fault {
        Fault::SigKill | Fault::SigStop => child_trial(spec, rep).await,
        _ => in_process_trial(spec, rep).await,
    }
}

fn example_config() -> Config {
    load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config")
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr()).map(|a| a.port()).expect("a free port")
}

/// The in-process daemon, its trace drained as it goes, and the arrivals of robot states at its
/// state slot (polled every 0.5 ms).
struct InProcess {
    daemon: Daemon,
    trace: Vec<TraceSample>,
    /// The supervisor's failing check whenever it changed (polled with the trace).
    problems: Vec<(u64, Option<String>)>,
    state_stamps: Arc<Mutex<Vec<u64>>>,
    stop: Arc<AtomicBool>,
    poller: std::thread::JoinHandle<()>,
}

impl InProcess {
    async fn start(config: &Config, mode: SkinMode) -> InProcess {
        let daemon = Daemon::start(config, &Options { mode: Some(mode), trace: true, ..Options::default() })
            .await
            .expect("the daemon");
        let stop = Arc::new(AtomicBool::new(false));
        let state_stamps = Arc::new(Mutex::new(Vec::with_capacity(1 << 15)));
        let (shared, st, stamps) = (daemon.shared.clone(), stop.clone(), state_stamps.clone());
        let poller = std::thread::spawn(move || {
            let mut last = 0;
            while !st.load(Ordering::Relaxed) {
                if let Some(s) = shared.robot_state.lock().ok().and_then(|mut r| r.read().ok())
                    && s.stamp_ns != last
                {
                    last = s.stamp_ns;
                    stamps.lock().unwrap().push(last);
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        });
        InProcess { daemon, trace: Vec::with_capacity(1 << 14), problems: Vec::new(), state_stamps, stop, poller }
    }

    /// Sleeps until `until_ns` (CLOCK_MONOTONIC), draining the trace.
    async fn idle(&mut self, until_ns: u64) {
        loop {
            self.daemon.drain_trace(&mut self.trace);
            let problem = self.daemon.status().and_then(|p| p.problem_text());
            if self.problems.last().is_none_or(|(_, p)| *p != problem) {
                self.problems.push((monotonic_ns(), problem));
            }
            let now = monotonic_ns();
            if now >= until_ns {
                return;
            }
            tokio::time::sleep(Duration::from_nanos((until_ns - now).min(5 * MS))).await;
        }
    }

    /// Polls the status every 5 ms until `done` (at most `timeout_ms`); true if it came.
    async fn until(&mut self, timeout_ms: u64, done: impl Fn(&skind::control_socket::StatusReport) -> bool) -> bool {
        let end = monotonic_ns() + timeout_ms * MS;
        while monotonic_ns() < end {
            if done(&self.daemon.handler.status()) {
                return true;
            }
            let next = monotonic_ns() + 5 * MS;
            self.idle(next).await;
        }
        false
    }

    /// Active again (at most `timeout_ms`), then 300 ms more for the command to follow the skin.
    async fn recovered(&mut self, timeout_ms: u64) -> bool {
        let ok = self.until(timeout_ms, |s| s.state == "active").await;
        let next = monotonic_ns() + 300 * MS;
        self.idle(next).await;
        ok
    }

    async fn finish(
        mut self,
    ) -> (Vec<Tick>, Vec<u64>, Vec<(u64, Option<String>)>, skind::pipeline::accept::counters::BoxCountersSnapshot) {
        self.idle(monotonic_ns() + 20 * MS).await;
        let counters = self.daemon.shared.boxes[0].counters.snapshot(self.daemon.shared.boxes[0].id);
        let summary = self.daemon.stop(Duration::from_secs(2)).await;
        self.trace.extend(summary.trace.iter().copied());
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.poller.join();
        let stamps = std::mem::take(&mut *self.state_stamps.lock().unwrap());
        let problems = std::mem::take(&mut self.problems);
        (self.trace.iter().map(Tick::from_trace).collect(), stamps, problems, counters)
    }
}

/// `config` pointed at `robot`, box 1 on loopback (ingress on an ephemeral port).
fn loopback(mut config: Config, robot: &Robot) -> Config {
    config = config
        .with_edits(|f| {
            f.rtde.host = "127.0.0.1".into();
            f.rtde.port = robot.rtde_addr().port();
            f.rtde.script_port = robot.primary_addr().port();
            f.rtde.dashboard_port = robot.dashboard_addr().port();
            let b = &mut f.skin.boxes[0];
            b.source = "127.0.0.1".into();
            b.listen = Some("127.0.0.1:0".into());
            b.command = Some(format!("127.0.0.1:{}", free_udp_port()));
        })
        .expect("a valid edit");
    config
}

/// The arm where the held touch's scenario fixes it (paper-push's q).
fn q0() -> [f64; 6] {
    sender::held_touch(PRESS_S).q_at(0.0)
}

async fn in_process_trial(spec: &Spec, rep: usize) -> Trial {
    let mut robot = Robot::start(q0()).await;
    let config = loopback(example_config(), &robot);
    let limits = config.supervisor();
    let mut d = InProcess::start(&config, spec.mode).await;
    let dest = d.daemon.listen[0].expect("a UDP box");
    let box_start = monotonic_ns();
    let (ctl, box_thread) = sender::spawn(&config, spec.mode, dest, PRESS_S);
    ctl.storm_limit.store(limits.gap_storm_limit, Ordering::Relaxed);
    d.idle(box_start + (PRESS_S * 1e9) as u64).await;
    while ctl.pressed_ns.load(Ordering::Relaxed) == 0 && monotonic_ns() < box_start + 10_000 * MS {
        d.idle(monotonic_ns() + MS).await;
    }
    d.idle(ctl.pressed_ns.load(Ordering::Relaxed) + (HOLD_S * 1e9) as u64).await;
    let mut m = Marks::default();
    match spec.fault {
        Fault::Stall(stall_ms) => {
            m.t0 = monotonic_ns();
            robot.with(|u| u.set_stall(true));
            d.idle(m.t0 + stall_ms * MS).await;
            m.from = Some(monotonic_ns());
            robot.with(|u| u.set_stall(false));
            d.recovered(10_000).await;
        }
        Fault::UrSimKilled => {
            m.t0 = robot.kill().await;
            m.observable = Some(m.t0);
            d.idle(m.t0 + 1000 * MS).await;
            m.from = Some(robot.restart().await);
            d.recovered(10_000).await;
        }
        Fault::ProtectiveStop | Fault::EmergencyStop | Fault::DashboardStop => {
            let mut dashboard = None;
            if spec.fault == Fault::DashboardStop {
                let s = std::net::TcpStream::connect(robot.dashboard_addr()).expect("the dashboard");
                let mut r = BufReader::new(s.try_clone().expect("socket"));
                let mut greeting = String::new();
                let _ = r.read_line(&mut greeting);
                dashboard = Some((s, r));
            }
            m.t0 = monotonic_ns();
            match spec.fault {
                Fault::ProtectiveStop => robot.with(|u| u.protective_stop()).unwrap_or(()),
                Fault::EmergencyStop => robot.with(|u| u.emergency_stop()).unwrap_or(()),
                _ => {
                    if let Some((s, r)) = dashboard.as_mut() {
                        let _ = s.write_all(b"stop\n");
                        let mut answer = String::new();
                        let _ = r.read_line(&mut answer);
                        m.note = format!("dashboard: {}", answer.trim());
                    }
                }
            }
            m.observable = Some(m.t0);
            d.idle(m.t0 + 500 * MS).await;
            match spec.fault {
                Fault::ProtectiveStop => robot.with(|u| u.clear_safety()).unwrap_or(()),
                Fault::EmergencyStop => robot
                    .with(|u| {
                        u.clear_safety();
                        u.power_on();
                    })
                    .unwrap_or(()),
                _ => {}
            }
            // The operator's `recover` is accepted once the program is all that is missing.
            let waiting = d.until(3000, |s| s.reason.as_deref() == Some("robot program not playing")).await;
            m.from = Some(monotonic_ns());
            match d.daemon.handler.recover() {
                Ok(_) if waiting => {}
                Ok(_) => m.note += " recover accepted late",
                Err(e) => m.note += &format!(" recover refused: {e}"),
            }
            d.recovered(10_000).await;
        }
        Fault::Silent | Fault::NoHeartbeats => {
            let (hold_ms, code) = match (spec.fault, spec.mode) {
                (Fault::Silent, SkinMode::Data) => (500, sender::SILENT),
                (Fault::Silent, SkinMode::Event) => (1000, sender::SILENT),
                _ => (1000, sender::NO_HEARTBEATS),
            };
            m.t0 = monotonic_ns();
            ctl.fault.store(code, Ordering::Relaxed);
            d.idle(m.t0 + hold_ms * MS).await;
            let limit_ns = match spec.mode {
                SkinMode::Data => limits.skin_silence_ns,
                SkinMode::Event => limits.heartbeat_timeout_ns,
            };
            let last = match spec.mode {
                SkinMode::Data => ctl.last_frame_ns.load(Ordering::Relaxed),
                SkinMode::Event => ctl.last_heartbeat_ns.load(Ordering::Relaxed),
            };
            m.observable = Some(last + limit_ns);
            m.extra.insert("last_signal_before_t0_ms".into(), ms(last, m.t0));
            m.from = Some(monotonic_ns());
            ctl.fault.store(sender::NORMAL, Ordering::Relaxed);
            m.extra.insert("frames_withheld".into(), ctl.frames_withheld.load(Ordering::Relaxed) as f64);
            d.recovered(10_000).await;
        }
        Fault::GapStorm => {
            ctl.storm_frames.store(10, Ordering::Relaxed);
            m.t0 = monotonic_ns();
            ctl.fault.store(sender::STORM, Ordering::Relaxed);
            let t = m.t0;
            let ok = d.until(1000, |_| ctl.storm_end_ns.load(Ordering::Relaxed) != 0).await;
            let trip = ctl.storm_trip_ns.load(Ordering::Relaxed);
            m.observable = (trip != 0).then_some(trip);
            m.from = ok.then(|| ctl.storm_end_ns.load(Ordering::Relaxed));
            m.extra.insert("storm_ms".into(), ms(t, ctl.storm_end_ns.load(Ordering::Relaxed).max(t)));
            d.recovered(10_000).await;
        }
        Fault::Flood => {
            m.t0 = monotonic_ns();
            let until = m.t0 + 2000 * MS;
            let flood = std::thread::spawn(move || sender::flood("127.0.0.2", dest, until));
            d.idle(until + 10 * MS).await;
            let sent = flood.join().unwrap_or(0);
            m.extra.insert("flood_sent".into(), sent as f64);
            m.extra.insert("flood_per_s".into(), sent as f64 / 2.0);
            d.idle(monotonic_ns() + 200 * MS).await;
        }
        Fault::SigKill | Fault::SigStop => unreachable!("a child's fault"),
    }
    m.end = monotonic_ns();
    ctl.stop.store(true, Ordering::Relaxed);
    let _ = box_thread.join();
    let (ticks, stamps, problems, counters) = d.finish().await;
    m.problems = problems;
    for (k, v) in [
        ("sequence_gaps", counters.sequence_gaps),
        ("resyncs", counters.resyncs),
        ("out_of_window", counters.out_of_window),
        ("kernel_drops", counters.kernel_drops),
        ("keyframe_requests", counters.keyframe_requests),
    ] {
        m.extra.insert(k.into(), v as f64);
    }
    let log = robot.finish().await;
    if let Fault::Stall(_) = spec.fault {
        // The last robot state the daemon had before the stall, plus the stale-state limit.
        let last = stamps.iter().rev().find(|&&s| s <= m.t0 + 2 * MS).copied();
        m.observable = last.map(|s| s + limits.stale_robot_ns);
    }
    if spec.fault == Fault::Flood {
        let sent = ctl.frames_sent.load(Ordering::Relaxed);
        m.extra.insert("box_frames_sent".into(), sent as f64);
        m.extra.insert("box_frames_counted".into(), counters.frames as f64);
        m.extra.insert("foreign_counted".into(), counters.foreign_sources as f64);
        m.extra.insert("queue_drops".into(), counters.queue_drops as f64);
        let flood_ticks: Vec<&Tick> = ticks.iter().filter(|t| t.t_ns >= m.t0 && t.t_ns <= m.t0 + 2010 * MS).collect();
        let min = flood_ticks.iter().map(|t| t.speed()).fold(f64::INFINITY, f64::min);
        m.extra.insert("min_cmd_speed_during_flood".into(), if flood_ticks.is_empty() { f64::NAN } else { min });
        m.extra.insert("ticks_during_flood".into(), flood_ticks.len() as f64);
    }
    analyse(spec, rep, &config, m, &ticks, &log)
}

/// The figures of one trial from its trace and the robot's log.
fn analyse(spec: &Spec, rep: usize, config: &Config, m: Marks, ticks: &[Tick], log: &RobotLog) -> Trial {
    let period_ms = config.runtime().period_us as f64 * 1e-3;
    let mut t = Trial { fault: spec.id.to_string(), rep, extra: m.extra, note: m.note, ..Trial::default() };
    // The trial's end (the box stops, the daemon stops) is no part of the fault.
    let ticks = &ticks[..ticks.partition_point(|x| x.t_ns <= m.end)];
    if std::env::var("FAULT_TRACE").is_ok_and(|v| v == "1") {
        for x in ticks.iter().step_by(25) {
            eprintln!("  tick {:+.1} ms {} {:?} speed {:.3}", ms(m.t0, x.t_ns), x.state, x.fault, x.speed());
        }
    }
    let last = ticks::before(ticks, m.t0);
    t.moving = last.is_some_and(|l| !l.is_zero() && l.active());
    t.cmd_speed0 = last.map(Tick::speed);
    t.robot_speed0 = log.at(m.t0).map(|s| s.speed());
    if let Some(det) = ticks::first_after(ticks, m.t0, Tick::faulted) {
        t.reason = det.fault.clone();
        t.detect_from_t0_ms = Some(ms(m.t0, det.t_ns));
        t.detect_ms = m.observable.map(|o| ms(o, det.t_ns));
        let v = ticks::before(ticks, det.t_ns).map_or(0.0, Tick::speed);
        t.ramp_ms = Some(v / config.runtime().fault_deceleration * 1e3 + period_ms);
        t.zero_ms = ticks::first_after(ticks, m.t0, Tick::is_zero).map(|z| ms(det.t_ns, z.t_ns));
    }
    if let Some(from) = m.from {
        let active = ticks::first_after(ticks, from, Tick::active);
        t.recover_ms = active.map(|a| ms(from, a.t_ns));
        t.follow_ms =
            active.and_then(|a| ticks::first_after(ticks, a.t_ns, |x| !x.is_zero())).map(|x| ms(from, x.t_ns));
        t.moving_again_ms = log.moving_after(from).map(|s| ms(from, s.t_ns));
    }
    // The supervisor's path after t0.
    for (at, p) in m.problems.iter().filter(|(at, _)| *at >= m.t0 && *at <= m.end) {
        t.problems.push(format!("{} +{:.0}", p.as_deref().unwrap_or("none"), ms(m.t0, *at)));
    }
    let mut prev = String::new();
    for x in ticks.iter().filter(|x| x.t_ns >= m.t0 && x.t_ns <= m.end) {
        let s = match &x.fault {
            Some(r) => format!("faulted ({r})"),
            None => x.state.clone(),
        };
        if s != prev {
            t.states.push(format!("{s} +{:.1}", ms(m.t0, x.t_ns)));
            prev = s;
        }
    }
    robot_side(&mut t, m.t0, m.end, log);
    // How much the arm sped up in the fault (the ramp must never make it): the most its speed
    // rose above the lowest it had reached, from the detection (for a dead or frozen daemon,
    // the signal) until Active again (the daemon started again, SIGCONT).
    let (since, until) = match spec.fault {
        Fault::SigKill | Fault::SigStop => (m.t0, m.from.unwrap_or(m.end)),
        _ => (
            ticks::first_after(ticks, m.t0, Tick::faulted).map_or(m.end, |d| d.t_ns),
            m.from.and_then(|f| ticks::first_after(ticks, f, Tick::active)).map_or(m.end, |a| a.t_ns),
        ),
    };
    let mut lowest = f64::INFINITY;
    let mut rise = 0.0f64;
    for s in log.samples.iter().filter(|s| s.t_ns >= since && s.t_ns <= until) {
        lowest = lowest.min(s.speed());
        rise = rise.max(s.speed() - lowest);
    }
    if spec.fault != Fault::Flood {
        t.extra.insert("robot_speed_rise_in_fault".into(), rise);
    } else {
        t.rest_ms = None; // no fault: the arm moves on until the trial's end
    }
    if spec.fault == Fault::UrSimKilled {
        // The killed controller's arm is not simulated; the figure would be the new one's.
        t.rest_ms = None;
        t.robot = format!("controller gone, its arm not simulated; {}", t.robot);
    }
    t
}

/// What the robot did after t0: the arm at rest, the program's watchdog, its events.
fn robot_side(t: &mut Trial, t0: u64, end: u64, log: &RobotLog) {
    if std::env::var("FAULT_TRACE").is_ok_and(|v| v == "1") {
        for s in log.samples.iter().filter(|s| s.t_ns + 20 * MS >= t0 && s.t_ns <= t0 + 600 * MS).step_by(10) {
            eprintln!(
                "  robot {:+.1} ms speed {:.3} program {}",
                ms(t0, s.t_ns),
                s.speed(),
                program_state_name(s.runtime_state)
            );
        }
        for (at, qd) in log.packages().iter().filter(|(at, _)| *at + 10 * MS >= t0 && *at <= t0 + 600 * MS) {
            eprintln!("  package {:+.1} ms qd {:.3}", ms(t0, *at), qd.iter().fold(0.0f64, |m, v| m.max(v.abs())));
        }
    }
    let rest = log.rest_after(t0);
    t.rest_ms = rest.map(|s| ms(t0, s.t_ns));
    let mut events = log.events_after(t0.saturating_sub(2 * MS));
    events.retain(|(at, _)| *at <= end);
    t.watchdog_ms = events
        .iter()
        .find(|(_, e)| matches!(e, SimEvent::RunWatchdogStop { .. } | SimEvent::WatchdogStop { .. }))
        .map(|(at, _)| ms(t0, *at));
    if let Some((at_stop, stop)) = events.iter().find_map(|(_, e)| match e {
        SimEvent::RunWatchdogStop { timestamp, last_change } => Some((*timestamp, *last_change)),
        _ => None,
    }) {
        t.watchdog_after_last_command_ms = Some((at_stop - stop) * 1e3);
        t.rest_after_watchdog_ms = events.iter().find_map(|(_, e)| match e {
            SimEvent::ArmAtRest { timestamp } if *timestamp >= at_stop => Some((*timestamp - at_stop) * 1e3),
            _ => None,
        });
    }
    let mut parts: Vec<String> =
        events.iter().take(8).map(|(at, e)| format!("{} +{:.0}", event_name(e), ms(t0, *at))).collect();
    if let Some(s) = rest {
        parts.push(format!("program {} at rest", program_state_name(s.runtime_state)));
    }
    t.robot = parts.join(", ");
}

/// SIGKILL / SIGSTOP: skind as a child on this process's ur-sim and skin box.
async fn child_trial(spec: &Spec, rep: usize) -> Trial {
    let dir = std::env::temp_dir().join(format!("fault-matrix-{}-{}-{rep}", std::process::id(), spec.id));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a work directory");
    let robot = Robot::start(q0()).await;
    let ports = Ports {
        rtde: robot.rtde_addr().port(),
        script: robot.primary_addr().port(),
        dashboard: robot.dashboard_addr().port(),
        listen: free_udp_port(),
        command: free_udp_port(),
    };
    let config_path = child::write_config(&dir, &ports);
    let config = load(&config_path).expect("the child's config");
    let offset = ticks::realtime_minus_mono_s();
    let first = Skind::start(&config_path, dir.join("first.csv"));
    let box_start = monotonic_ns();
    let dest = format!("127.0.0.1:{}", ports.listen).parse().expect("address");
    let (ctl, box_thread) = sender::spawn(&config, SkinMode::Data, dest, PRESS_CHILD_S);
    while ctl.pressed_ns.load(Ordering::Relaxed) == 0 && monotonic_ns() < box_start + 10_000 * MS {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let hold_until = ctl.pressed_ns.load(Ordering::Relaxed) + (HOLD_S * 1e9) as u64;
    tokio::time::sleep(Duration::from_nanos(hold_until.saturating_sub(monotonic_ns()))).await;
    let mut m = Marks::default();
    let moving_again = |robot: &Robot| robot.with(|u| u.snapshot().qd.iter().any(|v| *v != 0.0)).unwrap_or(false);
    let running = match spec.fault {
        Fault::SigKill => {
            m.t0 = first.signal(libc::SIGKILL);
            first.wait();
            tokio::time::sleep(Duration::from_millis(1000)).await;
            m.from = Some(monotonic_ns());
            Skind::start(&config_path, dir.join("second.csv"))
        }
        _ => {
            m.t0 = first.signal(libc::SIGSTOP);
            tokio::time::sleep(Duration::from_millis(1000)).await;
            m.from = Some(first.signal(libc::SIGCONT));
            first
        }
    };
    let deadline = monotonic_ns() + 10_000 * MS;
    // The arm stopped (the watchdog) before the recovery started; wait until it moves again.
    while monotonic_ns() < deadline && !moving_again(&robot) {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let end = monotonic_ns();
    running.stop();
    ctl.stop.store(true, Ordering::Relaxed);
    let _ = box_thread.join();
    let log = robot.finish().await;
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();
    let mut all = ticks::from_recording(&read("first.csv"), offset);
    if spec.fault == Fault::SigKill {
        all.extend(ticks::from_recording(&read("second.csv"), offset));
    }
    let mut t = analyse(
        spec,
        rep,
        &config,
        Marks { t0: m.t0, observable: None, from: m.from, end, ..Marks::default() },
        &all,
        &log,
    );
    // The daemon does not detect its own death: the robot program's watchdog does. A SIGSTOPped
    // daemon's first faulted tick after SIGCONT is its own detection.
    t.detect_ms = t.watchdog_ms;
    t.detect_from_t0_ms = t.watchdog_ms;
    t.reason = Some("robot program's run watchdog".into());
    t.zero_ms = None;
    t.ramp_ms = None;
    if let Some(from) = m.from
        && let Some(f) = ticks::first_after(&all, from, Tick::faulted)
    {
        t.extra.insert("daemon_faulted_after_recovery_start_ms".into(), ms(from, f.t_ns));
        t.note = format!("after the recovery's start: {}", f.fault.clone().unwrap_or_default());
    }
    // The last command that reached ur-sim before t0.
    if let Some((at, _)) = log.packages().iter().rev().find(|(at, _)| *at <= m.t0) {
        t.extra.insert("last_command_before_t0_ms".into(), ms(*at, m.t0));
    }
    let _ = std::fs::remove_dir_all(&dir);
    t
}

/// The limits the aims are judged against, from the example config.
pub struct Limits {
    pub stale_after_ms: f64,
    /// The controller cycle (e-Series: 2 ms).
    pub cycle_ms: f64,
    /// The program's stopj deceleration (`[rtde] acceleration`).
    pub program_accel: f64,
}

pub fn limits() -> Limits {
    let c = example_config();
    Limits {
        stale_after_ms: c.rtde().stale_after_ms as f64,
        cycle_ms: 1e3 / skind_tools::sim::ursim::Flavour::ESeries.base_frequency(),
        program_accel: c.rtde().acceleration,
    }
}
