//! The simulated controller: arm, registers, safety, program state, and the output streams of
//! every RTDE connection. One `Controller` sits behind a mutex; the tick task steps it once per
//! controller cycle and the connection tasks read/write registers.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use skind::rtde::state::{CommandMode, program_status, robot_mode, runtime_state, safety_bits, safety_mode};
use skind::rtde::types::{Register, RegisterKind, Value, VarType};
use skind::rtde::wire::{ControllerVersion, ProtocolVersion, ServerMsg};

use super::arm::{Arm, Measurement, SkindProgram};
use super::io::{Io, IoField};

/// CB3 (125 Hz, controller 3.x) or e-Series (500 Hz, controller 5.x).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flavour {
    Cb3,
    ESeries,
}

impl Flavour {
    pub fn base_frequency(self) -> f64 {
        match self {
            Flavour::Cb3 => 125.0,
            Flavour::ESeries => 500.0,
        }
    }
    pub fn default_version(self) -> ControllerVersion {
        match self {
            Flavour::Cb3 => ControllerVersion { major: 3, minor: 15, bugfix: 7, build: 0 },
            Flavour::ESeries => ControllerVersion { major: 5, minor: 11, bugfix: 0, build: 0 },
        }
    }
}

/// The control box's supply and the arm's bus [V] (the guide: "Robot voltage (48V)").
const SUPPLY_VOLTAGE: f64 = 48.0;

/// Timestamp of cycle 0 [s] (a real controller reports seconds since boot; clients see >= 40 s).
pub const START_TIMESTAMP: f64 = 40.0;

/// A runtime exception the secondary interface answers a script with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScriptException {
    pub line: i32,
    pub column: i32,
    pub text: String,
}

/// Something that happened, stamped with the controller timestamp.
#[derive(Clone, Debug, PartialEq)]
pub enum SimEvent {
    ProgramStarted {
        timestamp: f64,
        skind: bool,
    },
    /// The RTDE watchdog (`rtde_set_watchdog`, the program's hold watchdog) fired:
    /// `last_update` is when the watched input was last written.
    WatchdogStop {
        timestamp: f64,
        last_update: f64,
    },
    /// The program's run watchdog ended it: in mode run, the counter had not changed since
    /// `last_change` for more than 1/watchdog_hz.
    RunWatchdogStop {
        timestamp: f64,
        last_change: f64,
    },
    /// The program ran `stopj` because the mode register said stop.
    ProgramStopj {
        timestamp: f64,
    },
    /// The arm came to rest after a stop.
    ArmAtRest {
        timestamp: f64,
    },
    ProgramStopped {
        timestamp: f64,
    },
    ScriptRejected {
        timestamp: f64,
        reason: String,
    },
    ProtectiveStop {
        timestamp: f64,
        reason: String,
    },
    EmergencyStop {
        timestamp: f64,
    },
    SafetyCleared {
        timestamp: f64,
    },
    ClientsDisconnected {
        timestamp: f64,
    },
    Overflow {
        timestamp: f64,
        connection: u64,
    },
}

/// Where one output field comes from. What the simulator does not model reads as the zero of
/// its type ([`OutSource::Zero`]); the status fields read as a UR5 at rest that is powered on and
/// in remote control.
#[derive(Clone, Debug, PartialEq)]
pub enum OutSource {
    Timestamp,
    ActualQ,
    ActualQd,
    TargetQ,
    TargetQd,
    SpeedScaling,
    TargetSpeedFraction,
    RobotMode,
    SafetyMode,
    SafetyStatusBits,
    RobotStatusBits,
    RuntimeState,
    ActualExecutionTime,
    JointMode,
    ActualDigitalOutputBits,
    StandardAnalogOutput(usize),
    AnalogIoTypes,
    /// `actual_main_voltage`: the control box's 48 V supply.
    MainVoltage,
    /// `actual_robot_voltage`: 48 V while the arm is powered.
    RobotVoltage,
    /// `actual_joint_voltage`: 48 V at each joint while the arm is powered.
    JointVoltage,
    Reg(Register),
    Bits {
        input: bool,
        high: bool,
    },
    /// A field the simulator does not model: the zero of its type.
    Zero(VarType),
}

impl OutSource {
    pub fn resolve(name: &str) -> Option<OutSource> {
        let t = skind::rtde::types::output_type(name)?;
        Some(match name {
            "timestamp" => OutSource::Timestamp,
            "actual_q" => OutSource::ActualQ,
            "actual_qd" => OutSource::ActualQd,
            "target_q" => OutSource::TargetQ,
            "target_qd" => OutSource::TargetQd,
            "speed_scaling" => OutSource::SpeedScaling,
            "target_speed_fraction" => OutSource::TargetSpeedFraction,
            "robot_mode" => OutSource::RobotMode,
            "safety_mode" | "safety_status" => OutSource::SafetyMode,
            "safety_status_bits" => OutSource::SafetyStatusBits,
            "robot_status_bits" => OutSource::RobotStatusBits,
            "runtime_state" => OutSource::RuntimeState,
            "actual_execution_time" => OutSource::ActualExecutionTime,
            "joint_mode" => OutSource::JointMode,
            "actual_digital_output_bits" => OutSource::ActualDigitalOutputBits,
            "standard_analog_output0" => OutSource::StandardAnalogOutput(0),
            "standard_analog_output1" => OutSource::StandardAnalogOutput(1),
            "analog_io_types" => OutSource::AnalogIoTypes,
            "actual_main_voltage" => OutSource::MainVoltage,
            "actual_robot_voltage" => OutSource::RobotVoltage,
            "actual_joint_voltage" => OutSource::JointVoltage,
            "input_bit_registers0_to_31" => OutSource::Bits { input: true, high: false },
            "input_bit_registers32_to_63" => OutSource::Bits { input: true, high: true },
            "output_bit_registers0_to_31" => OutSource::Bits { input: false, high: false },
            "output_bit_registers32_to_63" => OutSource::Bits { input: false, high: true },
            n => match Register::parse(n) {
                Some(r) => OutSource::Reg(r),
                None => OutSource::Zero(t),
            },
        })
    }
}

/// Where one input field goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InSink {
    Reg(Register),
    Bits { high: bool },
    Io(IoField),
}

impl InSink {
    /// `None` = not an input (the controller answers NOT_FOUND).
    pub fn resolve(name: &str) -> Option<InSink> {
        skind::rtde::types::input_type(name)?;
        match name {
            "input_bit_registers0_to_31" => Some(InSink::Bits { high: false }),
            "input_bit_registers32_to_63" => Some(InSink::Bits { high: true }),
            n => Register::parse(n).map(InSink::Reg).or_else(|| IoField::parse(n).map(InSink::Io)),
        }
    }
}

/// Register banks (inputs and outputs).
#[derive(Clone, Debug)]
pub struct Registers {
    pub int: [i32; 48],
    pub double: [f64; 48],
    pub bits: u128,
}

impl Default for Registers {
    fn default() -> Self {
        Self { int: [0; 48], double: [0.0; 48], bits: 0 }
    }
}

/// A set-up output recipe.
#[derive(Clone, Debug)]
pub struct OutputStream {
    pub id: u8,
    pub sources: Vec<OutSource>,
    pub decimation: u64,
}

/// One connection's streaming state, as the tick sees it.
#[derive(Debug)]
pub struct ConnStream {
    pub version: ProtocolVersion,
    pub started: bool,
    pub output: Option<OutputStream>,
    /// The last output setup named an unknown variable: START is refused, nothing streams.
    pub output_invalid: bool,
    pub tx: tokio::sync::mpsc::Sender<Outbound>,
    pub sent: u64,
    pub overflows: u64,
}

/// A packet on its way out, with its creation time (for added latency).
#[derive(Debug)]
pub struct Outbound {
    pub bytes: Vec<u8>,
    pub created: Instant,
}

/// Program phases.
#[derive(Clone, Debug, PartialEq)]
pub enum ProgramPhase {
    None,
    /// skind's program is waiting for the first command written after its start.
    Waiting,
    Running,
    /// Decelerating at `a`, then the program ends. `Some(status)`: the program ended itself (its
    /// script writes the status register after its stopj); `None`: it was killed (dashboard
    /// `stop`, the RTDE watchdog's "stop"), and the register keeps what the program last wrote.
    Stopping {
        a: f64,
        status: Option<i32>,
    },
    /// Paused by a protective stop: resumes with dashboard `play`.
    Paused,
    /// A program that is not skind's (a `.urp` loaded and played on the dashboard) plays: it
    /// reads no register and writes none, and holds the arm still, until it is stopped or a
    /// script replaces it.
    Pendant,
}

pub struct Controller {
    /// Tests: the next script is answered with this runtime exception instead of running (a
    /// controller whose URScript does not compile skind's program).
    pub reject_next_script: Option<ScriptException>,
    pub flavour: Flavour,
    pub version: ControllerVersion,
    pub max_protocol: u16,
    pub fieldbus_registers: bool,
    pub cycle: u64,
    pub arm: Arm,
    /// How `actual_q` / `actual_qd` follow the arm (servo lag, velocity noise; none by default).
    pub measurement: Measurement,
    pub speed_scaling: f64,
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub runtime_state: u32,
    pub program: Option<SkindProgram>,
    pub phase: ProgramPhase,
    /// The program's run watchdog: the counter it last saw change, and the cycle it changed in
    /// (while waiting: the counter it found at its start).
    pub run_counter: (i32, u64),
    pub program_name: String,
    /// A `.urp` loaded on the dashboard (`load`): `play` starts it when no program is paused.
    pub loaded_urp: Option<String>,
    pub inputs: Registers,
    /// Digital and analog outputs, speed slider, external wrench, as the IO inputs set them.
    pub io: Io,
    pub outputs: Registers,
    /// Input name -> connection id that holds it.
    pub owners: HashMap<String, u64>,
    /// Input name -> cycle of its last write (for the watchdog).
    pub last_write: HashMap<String, u64>,
    pub conns: HashMap<u64, ConnStream>,
    pub stalled: bool,
    pub latency: Duration,
    pub stop_deceleration: f64,
    pub events: Vec<SimEvent>,
    /// Counter value -> when the U package carrying it arrived (for latency figures).
    pub pending_counter: Option<(i32, Instant)>,
    pub apply_latency: Vec<Duration>,
    /// (counter, when the program applied it), the last 100 000.
    pub applied_log: Vec<(i32, Instant)>,
    /// (CLOCK_MONOTONIC ns, the program's six velocity registers) for every input package that
    /// arrived while the skind program runs, the first 100 000 (touch-to-command figures).
    pub received_log: Vec<(u64, [f64; 6])>,
    /// Input packages received in mode hold while skind's program ran.
    pub hold_packages: u64,
    scratch: Vec<u8>,
}

impl Controller {
    pub fn new(flavour: Flavour, version: ControllerVersion, initial_q: [f64; 6]) -> Self {
        Self {
            reject_next_script: None,
            flavour,
            version,
            max_protocol: 2,
            fieldbus_registers: false,
            cycle: 0,
            arm: Arm { q: initial_q, qd: [0.0; 6] },
            speed_scaling: 1.0,
            robot_mode: robot_mode::RUNNING,
            safety_mode: safety_mode::NORMAL,
            runtime_state: runtime_state::STOPPED,
            program: None,
            phase: ProgramPhase::None,
            run_counter: (0, 0),
            program_name: "<unnamed>".into(),
            loaded_urp: None,
            inputs: Registers::default(),
            io: Io::default(),
            outputs: Registers::default(),
            owners: HashMap::new(),
            last_write: HashMap::new(),
            conns: HashMap::new(),
            stalled: false,
            latency: Duration::ZERO,
            stop_deceleration: 10.0,
            events: Vec::new(),
            pending_counter: None,
            apply_latency: Vec::new(),
            applied_log: Vec::new(),
            received_log: Vec::new(),
            hold_packages: 0,
            scratch: Vec::with_capacity(1024),
            measurement: Measurement::new(0, 0.0, 1, Arm { q: initial_q, qd: [0.0; 6] }),
        }
    }

    pub fn dt(&self) -> f64 {
        1.0 / self.flavour.base_frequency()
    }

    pub fn timestamp(&self) -> f64 {
        START_TIMESTAMP + self.cycle as f64 * self.dt()
    }

    fn at(&self, cycle: u64) -> f64 {
        START_TIMESTAMP + cycle as f64 * self.dt()
    }

    fn event(&mut self, f: impl FnOnce(f64) -> SimEvent) {
        let t = self.timestamp();
        self.events.push(f(t));
    }

    pub fn safety_status_bits(&self) -> u32 {
        use safety_bits::*;
        match self.safety_mode {
            safety_mode::NORMAL => NORMAL_MODE,
            safety_mode::REDUCED => REDUCED_MODE,
            safety_mode::PROTECTIVE_STOP => PROTECTIVE_STOPPED | STOPPED_DUE_TO_SAFETY,
            safety_mode::RECOVERY => RECOVERY_MODE,
            safety_mode::SAFEGUARD_STOP => SAFEGUARD_STOPPED | STOPPED_DUE_TO_SAFETY,
            safety_mode::SYSTEM_EMERGENCY_STOP => SYSTEM_EMERGENCY_STOPPED | EMERGENCY_STOPPED | STOPPED_DUE_TO_SAFETY,
            safety_mode::ROBOT_EMERGENCY_STOP => ROBOT_EMERGENCY_STOPPED | EMERGENCY_STOPPED | STOPPED_DUE_TO_SAFETY,
            safety_mode::VIOLATION => VIOLATION | STOPPED_DUE_TO_SAFETY,
            safety_mode::FAULT => FAULT | STOPPED_DUE_TO_SAFETY,
            _ => 0,
        }
    }

    /// The arm has power (robot_mode POWER_ON, IDLE or RUNNING).
    fn powered(&self) -> bool {
        matches!(self.robot_mode, robot_mode::IDLE | robot_mode::RUNNING | robot_mode::POWER_ON)
    }

    fn robot_status_bits(&self) -> u32 {
        let running = (self.runtime_state == runtime_state::PLAYING) as u32;
        self.powered() as u32 | (running << 1)
    }

    pub fn value(&self, s: &OutSource) -> Value {
        match s {
            OutSource::Timestamp => Value::Double(self.timestamp()),
            OutSource::ActualQ => Value::Vector6d(self.measurement.actual.q),
            OutSource::ActualQd => Value::Vector6d(self.measurement.actual.qd),
            OutSource::TargetQ => Value::Vector6d(self.arm.q),
            OutSource::TargetQd => Value::Vector6d(self.arm.qd),
            OutSource::SpeedScaling => Value::Double(self.effective_speed_scaling()),
            OutSource::TargetSpeedFraction => Value::Double(self.io.speed_slider),
            OutSource::RobotMode => Value::Int32(self.robot_mode),
            OutSource::SafetyMode => Value::Int32(self.safety_mode),
            OutSource::SafetyStatusBits => Value::Uint32(self.safety_status_bits()),
            OutSource::RobotStatusBits => Value::Uint32(self.robot_status_bits()),
            OutSource::RuntimeState => Value::Uint32(self.runtime_state),
            OutSource::ActualExecutionTime => Value::Double(0.2),
            OutSource::JointMode => Value::Vector6Int32([253; 6]),
            OutSource::ActualDigitalOutputBits => Value::Uint64(self.io.digital_output_bits),
            OutSource::StandardAnalogOutput(k) => Value::Double(self.io.standard_analog_output(*k)),
            OutSource::AnalogIoTypes => Value::Uint32(self.io.analog_io_types()),
            OutSource::MainVoltage => Value::Double(SUPPLY_VOLTAGE),
            OutSource::RobotVoltage => Value::Double(if self.powered() { SUPPLY_VOLTAGE } else { 0.0 }),
            OutSource::JointVoltage => Value::Vector6d([if self.powered() { SUPPLY_VOLTAGE } else { 0.0 }; 6]),
            OutSource::Reg(r) => {
                let bank = if r.input { &self.inputs } else { &self.outputs };
                match r.kind {
                    RegisterKind::Int => Value::Int32(bank.int[r.index as usize]),
                    RegisterKind::Double => Value::Double(bank.double[r.index as usize]),
                    RegisterKind::Bit => Value::Bool(bank.bits >> r.index & 1 == 1),
                }
            }
            OutSource::Bits { input, high } => {
                let bank = if *input { &self.inputs } else { &self.outputs };
                Value::Uint32((bank.bits >> if *high { 32 } else { 0 }) as u32)
            }
            OutSource::Zero(t) => Value::zero(*t),
        }
    }

    /// Writes one input field (from a data package of connection `conn`).
    pub fn write_input(&mut self, name: &str, sink: &InSink, v: Value) {
        match (sink, v) {
            (InSink::Reg(r), Value::Int32(x)) if r.kind == RegisterKind::Int => self.inputs.int[r.index as usize] = x,
            (InSink::Reg(r), Value::Double(x)) if r.kind == RegisterKind::Double => {
                self.inputs.double[r.index as usize] = x
            }
            (InSink::Reg(r), Value::Bool(b)) if r.kind == RegisterKind::Bit => {
                let m = 1u128 << r.index;
                self.inputs.bits = if b { self.inputs.bits | m } else { self.inputs.bits & !m };
            }
            (InSink::Bits { high }, Value::Uint32(x)) => {
                let shift = if *high { 32 } else { 0 };
                self.inputs.bits = (self.inputs.bits & !(0xffff_ffffu128 << shift)) | ((x as u128) << shift);
            }
            (InSink::Io(f), v) => self.io.write(*f, v),
            _ => {}
        }
        self.last_write.insert(name.to_string(), self.cycle);
        if let Some(p) = &self.program
            && name == p.watchdog_variable
            && let Value::Int32(c) = v
        {
            let prev = self.outputs.int[p.out_base as usize];
            // The newest command supersedes one not yet applied.
            if c != prev && self.pending_counter.map(|p| p.0) != Some(c) {
                self.pending_counter = Some((c, Instant::now()));
            }
        }
    }

    /// One whole input package was written: logs the program's velocity registers with the time,
    /// and counts the packages that told a running program to hold (not one that reached it
    /// while it waited for its first command: a new session's neutral Hold can arrive after the
    /// upload when the two connections race).
    pub fn input_package_received(&mut self) {
        self.io.apply();
        if let Some(p) = &self.program
            && self.phase == ProgramPhase::Running
            && self.inputs.int[p.in_base as usize + 1] == CommandMode::Hold.register()
        {
            self.hold_packages += 1;
        }
        if let Some(p) = &self.program
            && self.received_log.len() < 100_000
        {
            let ib = p.in_base as usize;
            let mut qd = [0.0; 6];
            qd.copy_from_slice(&self.inputs.double[ib..ib + 6]);
            self.received_log.push((skind::runtime::rt::monotonic_ns(), qd));
        }
    }

    /// Can a program start now?
    fn can_run(&self) -> Result<(), String> {
        if self.robot_mode != robot_mode::RUNNING {
            return Err(format!("robot_mode is {} (not RUNNING): power on and release the brakes", self.robot_mode));
        }
        if !matches!(self.safety_mode, safety_mode::NORMAL | safety_mode::REDUCED) {
            return Err(format!("safety_mode is {}", self.safety_mode));
        }
        Ok(())
    }

    /// Takes a script from the secondary interface. `Err` is a runtime exception the interface
    /// answers with: skind's program (`def skind_program():`) whose parameters do not parse
    /// stands for a script that does not compile (at the line of its `def`).
    pub fn load_script(&mut self, script: &str) -> Result<(), ScriptException> {
        if let Some(e) = self.reject_next_script.take() {
            tracing::warn!("ur-sim: script does not compile (as told): {}", e.text);
            self.event(|timestamp| SimEvent::ScriptRejected { timestamp, reason: e.text.clone() });
            return Err(e);
        }
        if let Err(reason) = self.can_run() {
            tracing::warn!("ur-sim: script rejected: {reason}");
            self.event(|timestamp| SimEvent::ScriptRejected { timestamp, reason });
            return Ok(());
        }
        // A controller with a paused program (after a protective stop, or booted and not yet
        // started) only stops it on a script and does not start the script (UR Client
        // Library issue #123, reproduced in URSim): a second script then starts.
        if self.phase == ProgramPhase::Paused {
            tracing::info!("ur-sim: a script stopped the paused program and was not started");
            self.stop_program_now();
            self.event(|timestamp| SimEvent::ProgramStopped { timestamp });
            return Ok(());
        }
        match SkindProgram::parse(script) {
            Some(p) => {
                tracing::info!("ur-sim: skind program started ({p})");
                // Arming the watchdog counts as a write: it fires 1/f after the last one.
                self.last_write.insert(p.watchdog_variable.clone(), self.cycle);
                self.outputs.int[p.out_base as usize + 1] = 1;
                // The counter the program finds at its start: it waits for another one.
                self.run_counter = (self.inputs.int[p.in_base as usize], self.cycle);
                self.program = Some(p);
                self.phase = ProgramPhase::Waiting;
                self.program_name = "skind_program".into();
                self.runtime_state = runtime_state::PLAYING;
                self.event(|timestamp| SimEvent::ProgramStarted { timestamp, skind: true });
            }
            None if let Some(line) = script.lines().position(|l| l.trim() == "def skind_program():") => {
                let text = "skind_program: a parameter is missing or out of range".to_string();
                tracing::warn!("ur-sim: script does not compile: {text}");
                self.event(|timestamp| SimEvent::ScriptRejected { timestamp, reason: text.clone() });
                return Err(ScriptException { line: line as i32 + 1, column: 1, text });
            }
            None => {
                // Any other script: accepted, "runs" for no time and ends.
                let name = script
                    .lines()
                    .find_map(|l| l.trim().strip_prefix("def ").map(|r| r.split('(').next().unwrap_or("").to_string()))
                    .unwrap_or_else(|| "<script>".into());
                tracing::info!("ur-sim: script {name} accepted (not skind's program: not emulated, ends at once)");
                self.stop_program_now();
                self.program_name = name;
                self.event(|timestamp| SimEvent::ProgramStarted { timestamp, skind: false });
                self.event(|timestamp| SimEvent::ProgramStopped { timestamp });
            }
        }
        Ok(())
    }

    fn stop_program_now(&mut self) {
        self.program = None;
        self.phase = ProgramPhase::None;
        self.runtime_state = runtime_state::STOPPED;
    }

    /// Dashboard `play` of a loaded `.urp`: a program that is not skind's starts (it replaces
    /// nothing: `play` fails while a program plays).
    pub fn play_pendant(&mut self, name: &str) -> Result<(), String> {
        self.can_run()?;
        if self.runtime_state == runtime_state::PLAYING {
            return Err("a program is playing".into());
        }
        self.program = None;
        self.phase = ProgramPhase::Pendant;
        self.program_name = name.to_string();
        self.runtime_state = runtime_state::PLAYING;
        self.event(|timestamp| SimEvent::ProgramStarted { timestamp, skind: false });
        Ok(())
    }

    /// Dashboard `stop` / watchdog "stop": decelerate, then end the program.
    pub fn stop_program(&mut self, a: f64) {
        if self.phase == ProgramPhase::Pendant {
            self.stop_program_now();
            self.event(|timestamp| SimEvent::ProgramStopped { timestamp });
            return;
        }
        // Killed during its own final stopj: the status it wrote for the stop (5 / 6) stays.
        if let ProgramPhase::Stopping { a: own, status: Some(_) } = self.phase {
            self.phase = ProgramPhase::Stopping { a: own.max(a), status: None };
            return;
        }
        if self.program.is_some() && !matches!(self.phase, ProgramPhase::Stopping { .. } | ProgramPhase::None) {
            // Killed: the script's own status write after its stopj never runs.
            self.phase = ProgramPhase::Stopping { a, status: None };
            self.runtime_state = runtime_state::STOPPING;
        }
    }

    pub fn protective_stop(&mut self, reason: &str) {
        self.safety_mode = safety_mode::PROTECTIVE_STOP;
        self.arm.halt();
        if self.program.is_some() && self.phase != ProgramPhase::None {
            self.phase = ProgramPhase::Paused;
            self.runtime_state = runtime_state::PAUSED;
        }
        let reason = reason.to_string();
        self.event(|timestamp| SimEvent::ProtectiveStop { timestamp, reason });
    }

    pub fn emergency_stop(&mut self) {
        self.safety_mode = safety_mode::ROBOT_EMERGENCY_STOP;
        self.robot_mode = robot_mode::POWER_OFF;
        self.arm.halt();
        self.stop_program_now();
        self.event(|timestamp| SimEvent::EmergencyStop { timestamp });
    }

    /// Clears a protective stop (`unlock protective stop`) or releases an e-stop (the arm is
    /// then powered off: `power on`, `brake release`).
    pub fn clear_safety(&mut self) {
        self.safety_mode = safety_mode::NORMAL;
        self.event(|timestamp| SimEvent::SafetyCleared { timestamp });
    }

    /// Dashboard `play`: resume a paused program.
    pub fn play(&mut self) -> bool {
        if self.phase == ProgramPhase::Paused && self.can_run().is_ok() {
            self.phase = ProgramPhase::Running;
            self.runtime_state = runtime_state::PLAYING;
            return true;
        }
        false
    }

    /// Dashboard `pause`.
    pub fn pause(&mut self) -> bool {
        if self.runtime_state == runtime_state::PLAYING {
            self.arm.halt();
            self.phase = ProgramPhase::Paused;
            self.runtime_state = runtime_state::PAUSED;
            return true;
        }
        false
    }

    /// The speed slider an RTDE client set (`speed_slider_mask` bit 0 moves it to
    /// `speed_slider_fraction`), times the injected speed scaling.
    pub fn effective_speed_scaling(&self) -> f64 {
        self.io.speed_slider * self.speed_scaling
    }

    /// One controller cycle: program, watchdog, kinematics, then the output streams.
    pub fn tick(&mut self) {
        self.cycle += 1;
        let dt = self.dt();
        self.step_program(dt);
        self.measurement.observe(&self.arm);
        if !self.stalled {
            self.stream();
        }
    }

    fn step_program(&mut self, dt: f64) {
        let Some(p) = self.program.clone() else {
            if !self.arm.is_at_rest() {
                self.arm.stop_step(self.stop_deceleration, dt);
            }
            return;
        };
        // The RTDE watchdog (the program's hold watchdog): no write of the variable for more
        // than 1/f -> stop the program.
        // Armed for as long as the program runs, its own stopj included (a kill then leaves the
        // status register as it was).
        if matches!(
            self.phase,
            ProgramPhase::Waiting | ProgramPhase::Running | ProgramPhase::Stopping { status: Some(_), .. }
        ) {
            let last = self.last_write.get(&p.watchdog_variable).copied().unwrap_or(0);
            let quiet = (self.cycle - last.min(self.cycle)) as f64 * dt;
            if quiet > 1.0 / p.hold_watchdog_hz + 1e-9 {
                let last_update = self.at(last);
                tracing::warn!("ur-sim: RTDE watchdog on {} fired: program stopped", p.watchdog_variable);
                self.events.push(SimEvent::WatchdogStop { timestamp: self.timestamp(), last_update });
                match self.phase {
                    ProgramPhase::Stopping { a, .. } => self.phase = ProgramPhase::Stopping { a, status: None },
                    _ => self.stop_program(self.stop_deceleration),
                }
            }
        }
        let ib = p.in_base as usize;
        let mode = self.inputs.int[ib + 1];
        let counter = self.inputs.int[ib];
        match self.phase.clone() {
            ProgramPhase::Waiting => {
                // The program it replaced may have left the arm moving: the controller stops that
                // one (decelerating at its program-stop deceleration), and a waiting program
                // commands nothing.
                if !self.arm.is_at_rest() {
                    self.arm.stop_step(self.stop_deceleration, dt);
                }
                // A fresh command: the counter moved since the program started, mode not 0 (the
                // inputs keep whatever an earlier session or program left in them).
                if counter != self.run_counter.0 && mode != 0 {
                    self.phase = ProgramPhase::Running;
                    self.run_counter = (counter, self.cycle);
                    self.outputs.int[p.out_base as usize + 1] = 2;
                    self.step_program(dt); // the first command runs in this cycle
                }
            }
            ProgramPhase::Running => {
                if mode != 1 && mode != 3 {
                    self.events.push(SimEvent::ProgramStopj { timestamp: self.timestamp() });
                    self.phase =
                        ProgramPhase::Stopping { a: p.stop_deceleration, status: Some(program_status::STOPPED) };
                    self.runtime_state = runtime_state::PLAYING;
                    self.step_program(dt);
                    return;
                }
                if counter != self.run_counter.0 {
                    self.run_counter = (counter, self.cycle);
                }
                let quiet = (self.cycle - self.run_counter.1.min(self.cycle)) as f64 * dt;
                if mode == 1 && quiet > 1.0 / p.watchdog_hz + 1e-9 {
                    let last_change = self.at(self.run_counter.1);
                    tracing::warn!(
                        "ur-sim: the program's run watchdog fired: no new command for {:.0} ms (the last at t = {last_change:.3} s)",
                        quiet * 1e3
                    );
                    self.events.push(SimEvent::RunWatchdogStop { timestamp: self.timestamp(), last_change });
                    self.phase = ProgramPhase::Stopping {
                        a: p.stop_deceleration,
                        status: Some(program_status::STOPPED_BY_WATCHDOG),
                    };
                    self.step_program(dt);
                    return;
                }
                let mut qd = [0.0; 6];
                if mode == 1 {
                    qd.copy_from_slice(&self.inputs.double[ib..ib + 6]);
                }
                let mut a = self.inputs.double[ib + 6];
                if !(a > 0.0 && a <= 40.0) {
                    a = p.stop_deceleration;
                }
                self.outputs.int[p.out_base as usize] = counter;
                if let Some((c, at)) = self.pending_counter
                    && c == counter
                {
                    let now = Instant::now();
                    if self.apply_latency.len() < 100_000 {
                        self.apply_latency.push(now - at);
                        self.applied_log.push((c, now));
                    }
                    self.pending_counter = None;
                }
                if self.arm.speedj_step(&qd, a, self.effective_speed_scaling(), dt) {
                    self.protective_stop("joint position limit");
                }
            }
            ProgramPhase::Stopping { a, status } => {
                // The program's own stop says it is stopping while its stopj runs (3 -> 5, 4 -> 6;
                // a kill then leaves that), and its final status once the stopj has ended; a
                // killed program writes nothing.
                if let Some(status) = status {
                    self.outputs.int[p.out_base as usize + 1] = status + 2;
                }
                if self.arm.stop_step(a, dt) {
                    self.events.push(SimEvent::ArmAtRest { timestamp: self.timestamp() });
                    if let Some(status) = status {
                        self.outputs.int[p.out_base as usize + 1] = status;
                    }
                    self.stop_program_now();
                    self.events.push(SimEvent::ProgramStopped { timestamp: self.timestamp() });
                }
            }
            ProgramPhase::Paused | ProgramPhase::None | ProgramPhase::Pendant => {}
        }
    }

    fn stream(&mut self) {
        let cycle = self.cycle;
        let ids: Vec<u64> = self.conns.keys().copied().collect();
        for id in ids {
            let Some(c) = self.conns.get(&id) else { continue };
            let Some(out) = c.output.as_ref().filter(|_| c.started) else { continue };
            if cycle % out.decimation != 0 {
                continue;
            }
            let mut fields = std::mem::take(&mut self.scratch);
            fields.clear();
            for s in &out.sources {
                self.value(s).write(&mut fields);
            }
            let version = c.version;
            let rid = out.id;
            let mut bytes = Vec::with_capacity(fields.len() + 4);
            let ok = ServerMsg::Data { recipe_id: Some(rid), fields: &fields }.encode(version, &mut bytes).is_ok();
            self.scratch = fields;
            if !ok {
                continue;
            }
            let c = self.conns.get_mut(&id).expect("present");
            match c.tx.try_send(Outbound { bytes, created: Instant::now() }) {
                Ok(()) => c.sent += 1,
                // The client closed the connection; its task is about to drop it. Not an overflow.
                Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => {}
                Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => {
                    c.overflows += 1;
                    if c.overflows == 1 || c.overflows.is_power_of_two() {
                        tracing::warn!(connection = id, "ur-sim: Pipeline producer overflowed");
                        let t = self.timestamp();
                        self.events.push(SimEvent::Overflow { timestamp: t, connection: id });
                    }
                }
            }
        }
    }

    /// Releases everything a connection held.
    pub fn drop_connection(&mut self, id: u64) {
        self.conns.remove(&id);
        self.owners.retain(|_, o| *o != id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A streaming connection over a channel of `capacity` packages.
    fn connect(c: &mut Controller, id: u64, capacity: usize) -> tokio::sync::mpsc::Receiver<Outbound> {
        let (tx, rx) = tokio::sync::mpsc::channel(capacity);
        let output = OutputStream { id: 1, sources: vec![OutSource::Timestamp], decimation: 1 };
        let conn = ConnStream {
            version: Default::default(),
            started: true,
            output: Some(output),
            output_invalid: false,
            tx,
            sent: 0,
            overflows: 0,
        };
        c.conns.insert(id, conn);
        rx
    }

    /// A client that does not read overflows its queue (a real controller logs "Pipeline
    /// producer overflowed"); one that has closed its connection is not an overflow.
    #[test]
    fn only_a_client_that_stops_reading_overflows() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        let _slow = connect(&mut c, 1, 2);
        drop(connect(&mut c, 2, 2));
        for _ in 0..5 {
            c.tick();
        }
        assert_eq!((c.conns[&1].sent, c.conns[&1].overflows), (2, 3));
        assert_eq!((c.conns[&2].sent, c.conns[&2].overflows), (0, 0));
        let overflows: Vec<u64> = c
            .events
            .iter()
            .filter_map(|e| if let SimEvent::Overflow { connection, .. } = e { Some(*connection) } else { None })
            .collect();
        assert_eq!(overflows, [1, 1], "the first overflow and the second (powers of two)");
    }

    /// As on a real controller, the input registers outlive the RTDE connection that wrote them;
    /// skind's program, started on such leftovers (mode run, 0.5 rad/s), waits for a counter
    /// written after its start instead of replaying them, and then runs that command.
    /// A killed program (dashboard `stop`) never runs its script's last lines: the status
    /// register keeps RUNNING. Only the program's own stop (mode 2) writes STOPPED.
    #[test]
    fn a_killed_program_leaves_its_status_register_as_it_was() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        let _rx = connect(&mut c, 1, 8);
        let p = skind::rtde::ProgramParams::from_section(&skind::rtde::RtdeParams::default()).unwrap();
        for (kill, status) in [(true, program_status::RUNNING), (false, program_status::STOPPED)] {
            c.load_script(&skind::rtde::render_program(&p).unwrap()).unwrap();
            c.inputs.int[24] += 1;
            c.inputs.int[25] = CommandMode::Run.register();
            c.tick();
            assert_eq!(c.outputs.int[25], program_status::RUNNING);
            if kill {
                c.stop_program(4.0);
            } else {
                c.inputs.int[25] = CommandMode::Stop.register();
            }
            for _ in 0..50 {
                c.inputs.int[24] += 1;
                c.last_write.insert("input_int_register_24".into(), c.cycle);
                c.tick();
            }
            assert_eq!((c.phase.clone(), c.outputs.int[25]), (ProgramPhase::None, status), "kill {kill}");
        }
    }

    #[test]
    fn leftover_inputs_persist_and_a_new_program_waits_for_a_fresh_counter() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        let _rx = connect(&mut c, 1, 8);
        let (ib, ob) = (24usize, 24usize);
        c.inputs.double[ib] = 0.5;
        c.inputs.double[ib + 6] = 4.0;
        c.inputs.int[ib] = 7;
        c.inputs.int[ib + 1] = CommandMode::Run.register();
        c.drop_connection(1);
        assert_eq!((c.inputs.int[ib], c.inputs.int[ib + 1], c.inputs.double[ib]), (7, 1, 0.5));

        let p = skind::rtde::ProgramParams::from_section(&skind::rtde::RtdeParams::default()).unwrap();
        c.load_script(&skind::rtde::render_program(&p).unwrap()).unwrap();
        for _ in 0..20 {
            c.tick();
            // Writes of the same counter feed the hold watchdog but are no new command.
            c.last_write.insert("input_int_register_24".into(), c.cycle);
        }
        assert_eq!(c.phase, ProgramPhase::Waiting);
        assert_eq!((c.arm.qd[0], c.outputs.int[ob + 1]), (0.0, program_status::WAITING));

        c.inputs.int[ib] = 8;
        c.inputs.double[ib] = 0.1;
        c.tick();
        assert_eq!(c.phase, ProgramPhase::Running);
        assert_eq!((c.outputs.int[ob], c.outputs.int[ob + 1]), (8, program_status::RUNNING));
        // speedj towards 0.1 rad/s at 4 rad/s^2: one 2 ms cycle adds 0.008 rad/s.
        assert!((c.arm.qd[0] - 0.008).abs() < 1e-12, "{}", c.arm.qd[0]);
    }

    /// A program uploaded while another one moves the arm replaces it: the arm decelerates at the
    /// program-stop deceleration (10 rad/s^2 here) while the new program waits, and its position
    /// goes on integrating on the way.
    #[test]
    fn a_replaced_program_brings_the_arm_to_rest_while_the_new_one_waits() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        let p = skind::rtde::ProgramParams::from_section(&skind::rtde::RtdeParams::default()).unwrap();
        let script = skind::rtde::render_program(&p).unwrap();
        c.load_script(&script).unwrap();
        c.inputs.double[24] = 0.5;
        c.inputs.double[30] = 40.0;
        c.inputs.int[24] = 1;
        c.inputs.int[25] = CommandMode::Run.register();
        for _ in 0..10 {
            c.tick();
            c.last_write.insert("input_int_register_24".into(), c.cycle);
        }
        assert_eq!(c.arm.qd[0], 0.5);
        c.load_script(&script).unwrap();
        let q0 = c.arm.q[0];
        // 0.5 rad/s at 10 rad/s^2: 25 cycles of 2 ms, 0.002 * (0.48 + 0.46 + ... + 0) = 0.012 rad.
        for _ in 0..25 {
            c.tick();
            c.last_write.insert("input_int_register_24".into(), c.cycle);
        }
        assert_eq!(c.phase, ProgramPhase::Waiting);
        assert!(c.arm.is_at_rest(), "{:?}", c.arm.qd);
        let moved = c.arm.q[0] - q0;
        assert!((moved - 0.012).abs() < 1e-9, "{moved}");
    }

    /// Every output of the table streams a value of its type; the status fields read as a UR5 at
    /// rest that is powered on with no program (the guide's codes), the unmodelled ones zero.
    #[test]
    fn every_output_has_its_type_and_a_ur5_at_rest_reads_as_one() {
        use skind::rtde::types::{all_output_names, output_type};
        let q0 = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), q0);
        for n in all_output_names() {
            let s = OutSource::resolve(&n).unwrap_or_else(|| panic!("{n}"));
            assert_eq!(Some(c.value(&s).var_type()), output_type(&n), "{n}");
        }
        let v = |c: &Controller, n: &str| c.value(&OutSource::resolve(n).expect(n));
        for (n, want) in [
            ("timestamp", Value::Double(START_TIMESTAMP)),
            ("actual_q", Value::Vector6d(q0)),
            ("robot_mode", Value::Int32(robot_mode::RUNNING)),
            ("safety_mode", Value::Int32(safety_mode::NORMAL)),
            ("safety_status", Value::Int32(safety_mode::NORMAL)),
            ("runtime_state", Value::Uint32(runtime_state::STOPPED)),
            ("robot_status_bits", Value::Uint32(1)), // power on, no program running
            ("safety_status_bits", Value::Uint32(safety_bits::NORMAL_MODE)),
            ("joint_mode", Value::Vector6Int32([253; 6])), // JOINT_RUNNING
            ("speed_scaling", Value::Double(1.0)),
            ("target_speed_fraction", Value::Double(1.0)),
            ("actual_main_voltage", Value::Double(48.0)),
            ("actual_robot_voltage", Value::Double(48.0)),
            ("actual_joint_voltage", Value::Vector6d([48.0; 6])),
            ("actual_digital_output_bits", Value::Uint64(0)),
            ("analog_io_types", Value::Uint32(0b1111)),
            ("standard_analog_output0", Value::Double(0.0)),
            ("tcp_offset", Value::Vector6d([0.0; 6])),
            ("encoder0_raw", Value::Int32(0)),
        ] {
            assert_eq!(v(&c, n), want, "{n}");
        }
        c.emergency_stop();
        assert_eq!(v(&c, "actual_robot_voltage"), Value::Double(0.0));
        assert_eq!(v(&c, "robot_status_bits"), Value::Uint32(0));
        assert_eq!(v(&c, "actual_main_voltage"), Value::Double(48.0));
    }

    #[test]
    fn speed_slider_scales_speedj() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        assert_eq!(c.effective_speed_scaling(), 1.0);
        let slider = |c: &mut Controller, mask: u32, fraction: f64| {
            for (n, v) in
                [("speed_slider_mask", Value::Uint32(mask)), ("speed_slider_fraction", Value::Double(fraction))]
            {
                c.write_input(n, &InSink::resolve(n).unwrap(), v);
            }
            c.input_package_received();
        };
        slider(&mut c, 0, 0.3);
        assert_eq!(c.effective_speed_scaling(), 1.0); // mask not set
        slider(&mut c, 1, 0.3);
        c.speed_scaling = 0.5;
        assert!((c.effective_speed_scaling() - 0.15).abs() < 1e-12);
        assert_eq!(c.value(&OutSource::SpeedScaling), Value::Double(c.effective_speed_scaling()));
    }
}
