//! The UR controller simulator: RTDE server, primary and secondary interfaces, dashboard.
//!
//! Use it in-process ([`UrSim::start`], ports 0 for tests) or as the `ur-sim` binary. It follows
//! UR's RTDE guide (see ../shared/reference/rtde.md, "A faithful controller simulator must"):
//! several clients, v1 and v2, CB3 (125 Hz, 3.x) and e-Series (500 Hz, 5.x), the guide's full
//! variable table of inputs and outputs, NOT_FOUND / IN_USE, input recipe ids 1, 2, 3 per
//! connection in request order whether a setup is accepted or refused, a refusal for a setup of
//! more than 2048 bytes of names, nothing unsolicited during setup, timestamp from 40 s advancing
//! one step per cycle, inputs keep their last value, the IO inputs drive the digital and analog
//! outputs and the speed slider, `U` accepted before `S` (docs/ur-sim.md). The secondary interface
//! emulates skind's robot program (speedj, watchdog, stopj).
//!
//! Not emulated: the primary/secondary interfaces' own state messages (the secondary port only
//! takes scripts), URScript other than skind's program (accepted and ended at once), dynamics
//! (the arm follows speedj exactly), the real controller's 1-2.5 s client time-outs.

pub mod arm;
pub mod controller;
pub mod dashboard;
pub mod io;
pub mod server;
pub mod session;

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio::net::TcpListener;
use tokio::task::JoinHandle;

pub use arm::{Arm, SkindProgram};
pub use controller::{Controller, Flavour, ProgramPhase, ScriptException, SimEvent};
use server::Shared;
use skind::rtde::wire::ControllerVersion;

/// How to stand up the simulator.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub rtde_addr: SocketAddr,
    /// `None` = no primary interface (URScript in; version, state and robot messages out: a
    /// script that does not compile is answered with a RUNTIME_EXCEPTION).
    pub primary_addr: Option<SocketAddr>,
    /// `None` = no secondary interface (URScript in; only version and state out).
    pub secondary_addr: Option<SocketAddr>,
    pub dashboard_addr: Option<SocketAddr>,
    pub flavour: Flavour,
    /// Overrides the flavour's controller version.
    pub controller_version: Option<ControllerVersion>,
    /// Highest RTDE protocol version accepted (1 = an old controller).
    pub max_protocol: u16,
    pub initial_q: [f64; 6],
    /// Deceleration of a program stop (watchdog, dashboard `stop`) [rad/s^2].
    pub stop_deceleration: f64,
    /// A fieldbus (EtherNet/IP, PROFINET, MODBUS) claims input registers 0-23: IN_USE.
    pub fieldbus_registers: bool,
    /// Initial faults.
    pub speed_scaling: f64,
    pub latency: Duration,
    pub stalled: bool,
    pub protective_stop: bool,
    /// `actual_q` / `actual_qd` trail the commanded motion by this many controller cycles (a real
    /// arm's servos: a few); 0 = a perfect plant.
    pub lag_cycles: usize,
    /// White noise on `actual_qd` [rad/s, standard deviation]; 0 = none.
    pub qd_noise: f64,
}

impl SimConfig {
    /// All three servers on 127.0.0.1 with ephemeral ports (for tests).
    pub fn loopback(flavour: Flavour) -> Self {
        let any: SocketAddr = "127.0.0.1:0".parse().expect("literal");
        Self {
            rtde_addr: any,
            primary_addr: Some(any),
            secondary_addr: Some(any),
            dashboard_addr: Some(any),
            flavour,
            controller_version: None,
            max_protocol: 2,
            initial_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
            stop_deceleration: 10.0,
            fieldbus_registers: false,
            speed_scaling: 1.0,
            latency: Duration::ZERO,
            stalled: false,
            protective_stop: false,
            lag_cycles: 0,
            qd_noise: 0.0,
        }
    }
}

/// A snapshot of the simulated arm and controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimSnapshot {
    pub timestamp: f64,
    pub cycle: u64,
    pub q: [f64; 6],
    pub qd: [f64; 6],
    pub runtime_state: u32,
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub speed_scaling: f64,
    /// RTDE connections open now.
    pub rtde_clients: usize,
}

/// A running simulator. Dropping it stops every task and closes every connection.
pub struct UrSim {
    shared: Arc<Shared>,
    rtde_addr: SocketAddr,
    primary_addr: Option<SocketAddr>,
    secondary_addr: Option<SocketAddr>,
    dashboard_addr: Option<SocketAddr>,
    tasks: Vec<JoinHandle<()>>,
    /// The controller cycle's thread and its stop flag.
    cycle: Option<(Arc<AtomicBool>, std::thread::JoinHandle<()>)>,
}

impl UrSim {
    /// Binds the listeners and starts the controller cycle. Needs a tokio runtime.
    pub async fn start(cfg: SimConfig) -> std::io::Result<UrSim> {
        let version = cfg.controller_version.unwrap_or(cfg.flavour.default_version());
        let mut ctl = Controller::new(cfg.flavour, version, cfg.initial_q);
        ctl.max_protocol = cfg.max_protocol;
        ctl.fieldbus_registers = cfg.fieldbus_registers;
        ctl.stop_deceleration = cfg.stop_deceleration;
        ctl.speed_scaling = cfg.speed_scaling;
        ctl.latency = cfg.latency;
        ctl.stalled = cfg.stalled;
        ctl.measurement = arm::Measurement::new(cfg.lag_cycles, cfg.qd_noise, 0x5EED, ctl.arm);
        if cfg.protective_stop {
            ctl.protective_stop("configured at start");
        }
        let period = Duration::from_secs_f64(ctl.dt());
        let shared = Arc::new(Shared::new(ctl));
        let rl = TcpListener::bind(cfg.rtde_addr).await?;
        let rtde_addr = rl.local_addr()?;
        let mut tasks = vec![tokio::spawn(server::rtde_listener(shared.clone(), rl))];
        let mut primary_addr = None;
        if let Some(a) = cfg.primary_addr {
            let l = TcpListener::bind(a).await?;
            primary_addr = Some(l.local_addr()?);
            tasks.push(tokio::spawn(server::script_listener(shared.clone(), l, server::ScriptInterface::Primary)));
        }
        let mut secondary_addr = None;
        if let Some(a) = cfg.secondary_addr {
            let l = TcpListener::bind(a).await?;
            secondary_addr = Some(l.local_addr()?);
            tasks.push(tokio::spawn(server::script_listener(shared.clone(), l, server::ScriptInterface::Secondary)));
        }
        let mut dashboard_addr = None;
        if let Some(a) = cfg.dashboard_addr {
            let l = TcpListener::bind(a).await?;
            dashboard_addr = Some(l.local_addr()?);
            tasks.push(tokio::spawn(server::dashboard_listener(shared.clone(), l)));
        }
        let stop = Arc::new(AtomicBool::new(false));
        let cycle = server::spawn_cycle_thread(shared.clone(), period, stop.clone())?;
        Ok(UrSim { shared, rtde_addr, primary_addr, secondary_addr, dashboard_addr, tasks, cycle: Some((stop, cycle)) })
    }

    pub fn rtde_addr(&self) -> SocketAddr {
        self.rtde_addr
    }
    pub fn primary_addr(&self) -> Option<SocketAddr> {
        self.primary_addr
    }
    pub fn secondary_addr(&self) -> Option<SocketAddr> {
        self.secondary_addr
    }
    pub fn dashboard_addr(&self) -> Option<SocketAddr> {
        self.dashboard_addr
    }

    pub fn snapshot(&self) -> SimSnapshot {
        let c = self.shared.lock();
        SimSnapshot {
            timestamp: c.timestamp(),
            cycle: c.cycle,
            q: c.arm.q,
            qd: c.arm.qd,
            runtime_state: c.runtime_state,
            robot_mode: c.robot_mode,
            safety_mode: c.safety_mode,
            speed_scaling: c.speed_scaling,
            rtde_clients: c.conns.len(),
        }
    }

    /// Everything that happened so far.
    pub fn events(&self) -> Vec<SimEvent> {
        self.shared.lock().events.clone()
    }

    /// Time from a command's arrival to the program applying it, one sample per new counter.
    pub fn apply_latencies(&self) -> Vec<Duration> {
        self.shared.lock().apply_latency.clone()
    }

    /// Runs `f` on the controller (for tests and tools that need more than the methods below).
    pub fn with_controller<R>(&self, f: impl FnOnce(&mut Controller) -> R) -> R {
        f(&mut self.shared.lock())
    }

    /// Protective stop (safety_mode 3): the arm halts, a running program pauses.
    pub fn protective_stop(&self) {
        self.shared.lock().protective_stop("injected");
    }
    /// Robot emergency stop (safety_mode 7): arm halts and powers off, the program stops.
    pub fn emergency_stop(&self) {
        self.shared.lock().emergency_stop();
    }
    /// Back to safety_mode NORMAL (after an e-stop the arm stays powered off until `power on`
    /// and `brake release` on the dashboard, or [`UrSim::power_on`]).
    pub fn clear_safety(&self) {
        self.shared.lock().clear_safety();
    }
    pub fn power_on(&self) {
        self.shared.lock().robot_mode = skind::rtde::state::robot_mode::RUNNING;
    }
    /// Closes every client connection (RTDE, secondary, dashboard); input ownership is released.
    pub fn disconnect_all(&self) {
        self.shared.disconnect_all();
        let mut c = self.shared.lock();
        let t = c.timestamp();
        c.events.push(SimEvent::ClientsDisconnected { timestamp: t });
    }
    /// Stops (true) or resumes (false) every RTDE output stream; the controller keeps running.
    pub fn set_stall(&self, stalled: bool) {
        self.shared.lock().stalled = stalled;
    }
    /// Speed scaling in [0, 1] (speed slider, reduced mode); speedj targets are scaled by it.
    pub fn set_speed_scaling(&self, s: f64) {
        self.shared.lock().speed_scaling = if s.is_finite() { s.clamp(0.0, 1.0) } else { 1.0 };
    }
    /// Delays every outgoing RTDE packet by `d`.
    pub fn set_latency(&self, d: Duration) {
        self.shared.lock().latency = d;
    }

    /// Stops every task and closes every connection and listener.
    pub async fn shutdown(mut self) {
        self.stop();
        for t in self.tasks.drain(..) {
            let _ = t.await;
        }
    }

    fn stop(&mut self) {
        if let Some((stop, cycle)) = self.cycle.take() {
            stop.store(true, Ordering::Relaxed);
            let _ = cycle.join();
        }
        for t in &self.tasks {
            t.abort();
        }
        self.shared.disconnect_all();
    }
}

impl Drop for UrSim {
    fn drop(&mut self) {
        self.stop();
    }
}
