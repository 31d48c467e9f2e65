//! The simulated controller and what it did: ur-sim in this process (killed and started again
//! on the same ports for the "ur-sim killed" fault), its arm polled every millisecond with
//! CLOCK_MONOTONIC stamps, its events (controller time) kept across restarts.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skind::rtde::state::runtime_state;
use skind::runtime::rt::monotonic_ns;
use skind_tools::sim::ursim::controller::START_TIMESTAMP;
use skind_tools::sim::ursim::{Flavour, SimConfig, SimEvent, UrSim};

/// The arm as one poll saw it.
#[derive(Debug, Clone, Copy)]
pub struct RobotSample {
    pub t_ns: u64,
    /// Which ur-sim (0, then 1 after a restart): controller timestamps start anew with each.
    pub instance: u32,
    pub timestamp: f64,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub runtime_state: u32,
}

impl RobotSample {
    pub fn speed(&self) -> f64 {
        self.qd.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }
    pub fn at_rest(&self) -> bool {
        self.qd.iter().all(|v| *v == 0.0)
    }
}

pub fn program_state_name(s: u32) -> &'static str {
    match s {
        runtime_state::PLAYING => "playing",
        runtime_state::PAUSED => "paused",
        runtime_state::PAUSING => "pausing",
        runtime_state::STOPPING => "stopping",
        runtime_state::STOPPED => "stopped",
        runtime_state::RESUMING => "resuming",
        _ => "unknown",
    }
}

type Holder = Arc<Mutex<Option<(u32, UrSim)>>>;

/// One ur-sim's record: which it was, its events, its input packages (CLOCK_MONOTONIC arrival,
/// the program's velocity registers).
pub struct Instance {
    pub id: u32,
    pub events: Vec<SimEvent>,
    pub packages: Vec<(u64, [f64; 6])>,
}

pub struct Robot {
    holder: Holder,
    samples: Arc<Mutex<Vec<RobotSample>>>,
    stop: Arc<AtomicBool>,
    poller: Option<std::thread::JoinHandle<()>>,
    config: SimConfig,
    /// The instances that were killed.
    past: Vec<Instance>,
    instances: u32,
}

fn lock(h: &Holder) -> std::sync::MutexGuard<'_, Option<(u32, UrSim)>> {
    h.lock().unwrap_or_else(|e| e.into_inner())
}

impl Robot {
    /// An e-Series ur-sim on loopback (ephemeral ports) with the arm at `q`.
    pub async fn start(q: [f64; 6]) -> Robot {
        let mut config = SimConfig::loopback(Flavour::ESeries);
        config.initial_q = q;
        let ur = UrSim::start(config.clone()).await.expect("ur-sim");
        // A restart takes the same ports.
        config.rtde_addr = ur.rtde_addr();
        config.primary_addr = ur.primary_addr();
        config.secondary_addr = ur.secondary_addr();
        config.dashboard_addr = ur.dashboard_addr();
        let holder: Holder = Arc::new(Mutex::new(Some((0, ur))));
        let samples = Arc::new(Mutex::new(Vec::with_capacity(1 << 15)));
        let stop = Arc::new(AtomicBool::new(false));
        let (h, s, st) = (holder.clone(), samples.clone(), stop.clone());
        let poller = std::thread::Builder::new()
            .name("robot-poll".into())
            .spawn(move || {
                while !st.load(Ordering::Relaxed) {
                    let snap = lock(&h).as_ref().map(|(i, ur)| (*i, ur.snapshot()));
                    if let Some((instance, x)) = snap {
                        let t_ns = monotonic_ns();
                        s.lock().unwrap().push(RobotSample {
                            t_ns,
                            instance,
                            timestamp: x.timestamp,
                            q: x.q,
                            qd: x.qd,
                            runtime_state: x.runtime_state,
                        });
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
            })
            .expect("the poller");
        Robot { holder, samples, stop, poller: Some(poller), config, past: Vec::new(), instances: 1 }
    }

    pub fn rtde_addr(&self) -> SocketAddr {
        self.config.rtde_addr
    }
    pub fn primary_addr(&self) -> SocketAddr {
        self.config.primary_addr.expect("primary")
    }
    pub fn dashboard_addr(&self) -> SocketAddr {
        self.config.dashboard_addr.expect("dashboard")
    }

    /// Runs `f` on the running ur-sim (None while it is killed).
    pub fn with<R>(&self, f: impl FnOnce(&UrSim) -> R) -> Option<R> {
        lock(&self.holder).as_ref().map(|(_, ur)| f(ur))
    }

    /// Kills ur-sim: every connection and listener closed, the controller gone. Returns the
    /// CLOCK_MONOTONIC instant just before.
    pub async fn kill(&mut self) -> u64 {
        let t0 = monotonic_ns();
        let taken = lock(&self.holder).take();
        if let Some((i, ur)) = taken {
            let (events, packages) = (ur.events(), ur.with_controller(|c| c.received_log.clone()));
            ur.shutdown().await;
            self.past.push(Instance { id: i, events, packages });
        }
        t0
    }

    /// A new ur-sim on the same ports, the arm where the killed one left it.
    pub async fn restart(&mut self) -> u64 {
        let mut config = self.config.clone();
        if let Some(last) = self.samples.lock().unwrap().last() {
            config.initial_q = last.q;
        }
        let t = monotonic_ns();
        let ur = UrSim::start(config).await.expect("ur-sim on its old ports");
        *lock(&self.holder) = Some((self.instances, ur));
        self.instances += 1;
        t
    }

    /// Stops polling; the samples, and every instance's events and input packages.
    pub async fn finish(mut self) -> RobotLog {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(p) = self.poller.take() {
            let _ = p.join();
        }
        let taken = lock(&self.holder).take();
        if let Some((i, ur)) = taken {
            let (events, packages) = (ur.events(), ur.with_controller(|c| c.received_log.clone()));
            ur.shutdown().await;
            self.past.push(Instance { id: i, events, packages });
        }
        let samples = std::mem::take(&mut *self.samples.lock().unwrap());
        RobotLog { samples, instances: std::mem::take(&mut self.past) }
    }
}

/// What the robot did over one trial.
pub struct RobotLog {
    pub samples: Vec<RobotSample>,
    pub instances: Vec<Instance>,
}

impl RobotLog {
    /// The last poll at or before `t_ns`.
    pub fn at(&self, t_ns: u64) -> Option<&RobotSample> {
        self.samples.iter().rev().find(|s| s.t_ns <= t_ns)
    }

    /// The first poll after `t_ns` that finds the arm at rest.
    pub fn rest_after(&self, t_ns: u64) -> Option<&RobotSample> {
        self.samples.iter().find(|s| s.t_ns >= t_ns && s.at_rest())
    }

    /// The first poll after `t_ns` that finds the arm moving.
    pub fn moving_after(&self, t_ns: u64) -> Option<&RobotSample> {
        self.samples.iter().find(|s| s.t_ns >= t_ns && !s.at_rest())
    }

    /// CLOCK_MONOTONIC of controller time `timestamp` of `instance`. ur-sim steps its cycles
    /// on a CLOCK_MONOTONIC grid (`start + n * period`), and a poll always comes after its
    /// cycle's deadline: the poll closest to its deadline gives the grid's origin.
    pub fn mono_of(&self, instance: u32, timestamp: f64) -> Option<u64> {
        let grid = |ts: f64| (ts - START_TIMESTAMP) * 1e9;
        let origin = self
            .samples
            .iter()
            .filter(|s| s.instance == instance)
            .map(|s| s.t_ns as f64 - grid(s.timestamp))
            .fold(f64::INFINITY, f64::min);
        origin.is_finite().then(|| (origin + grid(timestamp)).max(0.0) as u64)
    }

    /// Every event after `t_ns`, with its CLOCK_MONOTONIC instant.
    pub fn events_after(&self, t_ns: u64) -> Vec<(u64, SimEvent)> {
        let mut out = Vec::new();
        for i in &self.instances {
            for e in &i.events {
                if let Some(t) = event_timestamp(e).and_then(|ts| self.mono_of(i.id, ts))
                    && t >= t_ns
                {
                    out.push((t, e.clone()));
                }
            }
        }
        out.sort_by_key(|(t, _)| *t);
        out
    }

    /// The input packages of every instance, in arrival order.
    pub fn packages(&self) -> Vec<(u64, [f64; 6])> {
        let mut all: Vec<(u64, [f64; 6])> = self.instances.iter().flat_map(|i| i.packages.iter().copied()).collect();
        all.sort_by_key(|(t, _)| *t);
        all
    }
}

pub fn event_timestamp(e: &SimEvent) -> Option<f64> {
    Some(match e {
        SimEvent::ProgramStarted { timestamp, .. }
        | SimEvent::WatchdogStop { timestamp, .. }
        | SimEvent::RunWatchdogStop { timestamp, .. }
        | SimEvent::ProgramStopj { timestamp }
        | SimEvent::ArmAtRest { timestamp }
        | SimEvent::ProgramStopped { timestamp }
        | SimEvent::ScriptRejected { timestamp, .. }
        | SimEvent::ProtectiveStop { timestamp, .. }
        | SimEvent::EmergencyStop { timestamp }
        | SimEvent::SafetyCleared { timestamp }
        | SimEvent::ClientsDisconnected { timestamp }
        | SimEvent::Overflow { timestamp, .. } => *timestamp,
    })
}

/// A short name for the log line of what the robot did.
pub fn event_name(e: &SimEvent) -> &'static str {
    match e {
        SimEvent::ProgramStarted { skind: true, .. } => "skind program started",
        SimEvent::ProgramStarted { .. } => "other program started",
        SimEvent::WatchdogStop { .. } => "hold watchdog stop",
        SimEvent::RunWatchdogStop { .. } => "run watchdog stop",
        SimEvent::ProgramStopj { .. } => "stopj (mode stop)",
        SimEvent::ArmAtRest { .. } => "arm at rest",
        SimEvent::ProgramStopped { .. } => "program stopped",
        SimEvent::ScriptRejected { .. } => "script rejected",
        SimEvent::ProtectiveStop { .. } => "protective stop",
        SimEvent::EmergencyStop { .. } => "e-stop",
        SimEvent::SafetyCleared { .. } => "safety cleared",
        SimEvent::ClientsDisconnected { .. } => "clients disconnected",
        SimEvent::Overflow { .. } => "output overflow",
    }
}
