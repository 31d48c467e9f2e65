//! The simulator core: sans-IO, virtual time passed in. [`SkinSim::step`] samples every due cell
//! at `t_ns` for joint positions `q` and appends the interface boxes' frames to an [`Outbox`];
//! [`SkinSim::handle_command`] applies a COMMAND frame and appends the ACKs. Nothing here reads a
//! clock or touches a socket, so the same seed, scenario and call sequence give byte-identical
//! frames.

use nalgebra::{Matrix3, Vector3};
use skin_protocol::{
    ALL_CELLS, ALL_CHANNELS, Ack, AckStatus, CellSample, Command, Event, EventMask, Flags, FrameHeader, Health,
    KeyframeEntry, MAX_FRAME, Modality, Mode, Record, Status,
};
use skind::config::Config;
use skind::model::{DOF, Frames, RobotModel, kinematics::forward_kinematics_into};
use skind::skin::{SkinMode, SkinParams};

use super::geometry::Shape;
use super::outbox::{Outbox, first_flags};
use super::rng::Rng;
use super::scenario::{CellFault, FaultKind, Scenario, ShapeKind};
use super::sensor::{CHANNELS, G0, SensorModel, quantise_fraction, taxel_weights};

/// Per-frame probabilities of link faults on the box -> PC path (all 0 by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkFaults {
    /// A frame is not sent.
    pub loss: f64,
    /// A frame is sent twice.
    pub duplication: f64,
    /// A frame is sent after the next frame of the same box.
    pub reordering: f64,
    /// One bit of a frame is flipped.
    pub corruption: f64,
}

/// Options of one simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Seed of every random stream (baselines, noise, drift, link faults).
    pub seed: u64,
    /// Start mode of every cell; None: the config's `[skin].mode`.
    pub mode: Option<SkinMode>,
    /// Start sample rate of every cell [Hz]; None: the config's `[skin].sample_rate_hz`.
    pub sample_rate_hz: Option<f64>,
    /// Heartbeat (STATUS) period of each box [ns].
    pub heartbeat_ns: u64,
    /// Periodic KEYFRAME snapshot of every cell of a box that has event-mode cells [ns]
    /// (SPEC.md 4.4 recommends 1 s); None: only at start, on mode entry and on request.
    pub keyframe_ns: Option<u64>,
    /// Link faults.
    pub link_faults: LinkFaults,
    /// Cell faults added to the scenario's `[[fault]]` rows (a stuck cell for tuning tests).
    pub cell_faults: Vec<CellFault>,
    /// Sensor model before the scenario's `[sensor]` overrides.
    pub sensor: SensorModel,
    /// Largest frame built [bytes] (the UDP bound serves raw Ethernet too).
    pub max_frame: usize,
    /// When the scenario's clock starts, and whether it plays again from its start after
    /// `duration_s` (the box's own clock, sampling and heartbeats run from the first step
    /// whatever this says).
    pub scenario_clock: ScenarioClock,
}

/// When a scenario's clock starts against the box's ([`SimOptions::scenario_clock`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScenarioClock {
    /// Hold the scenario at its time 0 until the first COMMAND frame arrives (a daemon came up
    /// and commanded the boxes), then play it from there.
    pub on_first_command: bool,
    /// Play it again from its start after each `duration_s`.
    pub repeat: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            mode: None,
            sample_rate_hz: None,
            heartbeat_ns: skin_protocol::HEARTBEAT_PERIOD_MS * 1_000_000,
            keyframe_ns: None,
            link_faults: LinkFaults::default(),
            cell_faults: Vec::new(),
            sensor: SensorModel::default(),
            max_frame: MAX_FRAME,
            scenario_clock: ScenarioClock::default(),
        }
    }
}

/// Why a simulation could not be built.
#[derive(Debug, Clone, PartialEq)]
pub struct SimError(pub String);

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for SimError {}

/// Why a received COMMAND frame was not applied (nothing is acknowledged then).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandError {
    /// Not a decodable frame.
    Malformed(skin_protocol::Error),
    /// The COMMAND flag is not set.
    NotCommand,
    /// No simulated box has this id.
    UnknownBox(u16),
}

impl std::fmt::Display for CommandError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CommandError::Malformed(e) => write!(f, "malformed COMMAND frame: {e}"),
            CommandError::NotCommand => write!(f, "frame without the COMMAND flag"),
            CommandError::UnknownBox(b) => write!(f, "COMMAND frame for box {b}, which is not simulated"),
        }
    }
}

/// The noise-free physical state of a cell at its last sample (for tests and plots).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CellTruth {
    /// Normal force on the cell [N].
    pub force_n: f64,
    /// Distance along the normal to the nearest object [m] (None: nothing in front).
    pub distance_m: Option<f64>,
    /// Normalised proximity 0..=1 before baseline and noise.
    pub proximity: f64,
    /// Cell position in the base frame [m].
    pub position: Vector3<f64>,
    /// Outward normal in the base frame.
    pub normal: Vector3<f64>,
}

/// Counters of one simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    pub frames: u64,
    pub bytes: u64,
    pub samples: u64,
    pub data_records: u64,
    pub event_records: u64,
    pub keyframe_records: u64,
    pub status_records: u64,
    pub ack_records: u64,
    pub commands_rejected: u64,
    pub frames_lost: u64,
    pub frames_duplicated: u64,
    pub frames_reordered: u64,
    pub frames_corrupted: u64,
}

struct CellRt {
    id: u16,
    index: usize,
    link: usize,
    r_ki: Matrix3<f64>,
    t_ki: Vector3<f64>,
    base_force: [f64; 3],
    base_prox: f64,
    ambient_c: [f64; 2],
    drift_omega: [f64; 3],
    drift_phase: [f64; 3],
    rng: Rng,
    temp_c: [f64; 2],
    hist: [(u64, Vector3<f64>); 2],
    hist_len: u8,
    mode: Mode,
    mask: EventMask,
    thresholds: [u16; CHANNELS],
    period_ns: u64,
    next_due_ns: u64,
    led: [u8; 3],
    last_sent: CellSample,
    last_sample: CellSample,
    needs_keyframe: bool,
    fault: Option<CellFault>,
    frozen: Option<CellSample>,
    truth: CellTruth,
    due: bool,
}

struct BoxRt {
    id: u16,
    cells: Vec<usize>,
    next_seq: u32,
    sent_any: bool,
    heartbeat_due_ns: u64,
    keyframe_due_ns: u64,
    snapshot: u16,
    rejected: u32,
    default_rate_hz: u16,
    held: Vec<u8>,
}

/// A world-placed stimulus object.
struct ObjectRt {
    anchor_r: Matrix3<f64>,
    anchor_t: Vector3<f64>,
    stiffness: f64,
    temperature_c: Option<f64>,
}

/// Simulated interface boxes for the cells of one config.
pub struct SkinSim {
    robot: RobotModel,
    scenario: Scenario,
    model: SensorModel,
    options: SimOptions,
    cells: Vec<CellRt>,
    boxes: Vec<BoxRt>,
    objects: Vec<ObjectRt>,
    anchored: bool,
    shapes: Vec<Shape>,
    frames: Frames,
    fault_rng: Rng,
    stats: SimStats,
    order: Vec<usize>,
    /// The box time at which the scenario's time 0 is (None: held at 0 until the first COMMAND).
    scenario_origin_ns: Option<u64>,
}

/// Box id of a COMMAND frame addressed to every box (SPEC.md 3.2).
pub const EVERY_BOX: u16 = 0xFFFF;

const MIN_RATE_HZ: u16 = 1;
const MAX_RATE_HZ: u16 = 1000;

fn mode_of(m: SkinMode) -> Mode {
    match m {
        SkinMode::Data => Mode::Data,
        SkinMode::Event => Mode::Event,
    }
}

fn period_of(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round() as u64
}

impl SkinSim {
    /// One box per `[[skin.box]]` of `config` (boxes without cells included), every cell of the
    /// cell table simulated.
    pub fn new(config: &Config, scenario: Scenario, options: SimOptions) -> Result<SkinSim, SimError> {
        Self::from_params(config.robot(), config.skin(), scenario, options)
    }

    /// [`SkinSim::new`] for the boxes and cells of `skin` on `robot`.
    pub fn from_params(
        robot: &RobotModel,
        skin: &SkinParams,
        scenario: Scenario,
        options: SimOptions,
    ) -> Result<SkinSim, SimError> {
        let model = options.sensor.with(&scenario.sensor);
        let rate = options.sample_rate_hz.unwrap_or(skin.sample_rate_hz);
        if !(rate >= f64::from(MIN_RATE_HZ) && rate <= f64::from(MAX_RATE_HZ)) {
            return Err(SimError(format!("sample rate {rate} Hz is outside {MIN_RATE_HZ}..={MAX_RATE_HZ} Hz")));
        }
        let mode = mode_of(options.mode.unwrap_or(skin.mode));
        let mut boxes: Vec<BoxRt> = skin
            .boxes
            .iter()
            .map(|b| BoxRt {
                id: b.id,
                cells: Vec::new(),
                next_seq: 0,
                sent_any: false,
                heartbeat_due_ns: 0,
                keyframe_due_ns: options.keyframe_ns.unwrap_or(u64::MAX),
                snapshot: 0,
                rejected: 0,
                default_rate_hz: rate.round() as u16,
                held: Vec::new(),
            })
            .collect();
        let mut faults: Vec<CellFault> = scenario.faults.clone();
        faults.extend(options.cell_faults.iter().copied());
        for f in &faults {
            if !skin.cells.iter().any(|c| c.id == f.cell) {
                return Err(SimError(format!("fault on cell {}, which is not in the cell table", f.cell)));
            }
        }
        let th = model.thresholds;
        let mut cells = Vec::with_capacity(skin.cells.len());
        for (index, c) in skin.cells.iter().enumerate() {
            let box_slot = match boxes.iter().position(|b| b.id == c.box_id) {
                Some(s) => s,
                None => return Err(SimError(format!("cell {} names box {}, which is not configured", c.id, c.box_id))),
            };
            boxes[box_slot].cells.push(index);
            let mut st = Rng::stream(options.seed, u64::from(c.id), 1);
            let base_force = core::array::from_fn(|j| c.baseline[j] + model.baseline_spread_force * st.symmetric());
            let base_prox = c.baseline[3] + model.baseline_spread_proximity * st.symmetric();
            let amb = model.ambient_c + model.ambient_spread_c * st.symmetric();
            let ambient_c = [amb, amb + 0.25 * model.ambient_spread_c * st.symmetric()];
            let [p0, p1] = model.drift_period_s;
            let drift_omega = core::array::from_fn(|_| core::f64::consts::TAU / (p0 + (p1 - p0) * st.uniform()));
            let drift_phase = core::array::from_fn(|_| core::f64::consts::TAU * st.uniform());
            let fault = faults.iter().rev().find(|f| f.cell == c.id).copied();
            cells.push(CellRt {
                id: c.id,
                index,
                link: c.link,
                r_ki: c.pose.fixed_view::<3, 3>(0, 0).into_owned(),
                t_ki: c.translation(),
                base_force,
                base_prox,
                ambient_c,
                drift_omega,
                drift_phase,
                rng: Rng::stream(options.seed, u64::from(c.id), 2),
                temp_c: ambient_c,
                hist: [(0, Vector3::zeros()); 2],
                hist_len: 0,
                mode,
                mask: EventMask::ALL,
                thresholds: [th[0], th[0], th[0], th[1], th[2], th[2], th[2], th[3], th[3]],
                period_ns: period_of(rate),
                next_due_ns: 0,
                led: [0; 3],
                last_sent: CellSample { cell: c.id, ..Default::default() },
                last_sample: CellSample { cell: c.id, ..Default::default() },
                // SPEC 4.4: a snapshot after every RESTART, i.e. with the first samples.
                needs_keyframe: true,
                fault,
                frozen: None,
                truth: CellTruth::default(),
                due: false,
            });
        }
        let objects = scenario
            .objects
            .iter()
            .map(|o| ObjectRt {
                anchor_r: Matrix3::identity(),
                anchor_t: Vector3::zeros(),
                stiffness: o.stiffness.unwrap_or(model.stiffness_n_per_m),
                temperature_c: o.temperature_c,
            })
            .collect();
        let shapes = Vec::with_capacity(scenario.objects.len());
        let scenario_origin_ns = (!options.scenario_clock.on_first_command).then_some(0);
        Ok(SkinSim {
            robot: robot.clone(),
            fault_rng: Rng::stream(options.seed, 0, 3),
            scenario,
            model,
            options,
            cells,
            boxes,
            objects,
            anchored: false,
            shapes,
            frames: Frames::default(),
            stats: SimStats::default(),
            order: Vec::new(),
            scenario_origin_ns,
        })
    }

    /// The scenario's time at box time `t_ns` [ns] ([`SimOptions::scenario_clock`]).
    pub fn scenario_ns(&self, t_ns: u64) -> u64 {
        let Some(origin) = self.scenario_origin_ns else { return 0 };
        let t = t_ns.saturating_sub(origin);
        let period = (self.scenario.duration_s * 1e9) as u64;
        if self.options.scenario_clock.repeat && period > 0 { t % period } else { t }
    }

    /// The scenario being played.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The sensor model in use (options + scenario overrides).
    pub fn sensor_model(&self) -> &SensorModel {
        &self.model
    }

    /// Counters so far.
    pub fn stats(&self) -> SimStats {
        self.stats
    }

    /// Number of simulated cells.
    pub fn cell_count(&self) -> usize {
        self.cells.len()
    }

    /// Step period that hits every cell's sample instant [ns]: the shortest cell period.
    pub fn tick_ns(&self) -> u64 {
        self.cells.iter().map(|c| c.period_ns).min().unwrap_or(4_000_000).min(self.options.heartbeat_ns)
    }

    fn cell_index(&self, id: u16) -> Option<usize> {
        self.cells.iter().position(|c| c.id == id)
    }

    /// Noise-free physical state of cell `id` at its last sample.
    pub fn truth(&self, id: u16) -> Option<CellTruth> {
        self.cell_index(id).map(|i| self.cells[i].truth)
    }

    /// Last sample of cell `id` (raw values, whatever its mode).
    pub fn last_sample(&self, id: u16) -> Option<CellSample> {
        self.cell_index(id).map(|i| self.cells[i].last_sample)
    }

    /// Mode, event mask, thresholds (force 0..2, proximity, accel x..z, temperature 0..1), sample
    /// rate [Hz] and LED colour of cell `id`.
    pub fn cell_settings(&self, id: u16) -> Option<CellSettings> {
        self.cell_index(id).map(|i| {
            let c = &self.cells[i];
            CellSettings {
                mode: c.mode,
                event_mask: c.mask,
                thresholds: c.thresholds,
                rate_hz: 1e9 / c.period_ns as f64,
                led: c.led,
            }
        })
    }

    /// [`Self::step`] with the scenario's own (fixed or scripted) joint positions.
    pub fn step_scripted(&mut self, t_ns: u64, out: &mut Outbox) {
        let q = self.scenario.q_at(self.scenario_ns(t_ns) as f64 * 1e-9);
        self.step(t_ns, &q, out);
    }

    /// Sample every cell due at `t_ns` (virtual box time) with the arm at `q`, append the frames
    /// of every box to `out`: DATA records (data-mode cells), EVENT records (event-mode cells whose
    /// channels moved by more than their threshold), KEYFRAME records (cells that just entered
    /// event mode), a STATUS heartbeat per box every `heartbeat_ns`. Call it at least every
    /// [`Self::tick_ns`] with increasing `t_ns`.
    pub fn step(&mut self, t_ns: u64, q: &[f64; DOF], out: &mut Outbox) {
        forward_kinematics_into(&self.robot, q, &mut self.frames);
        if !self.anchored {
            // Anchor frames are resolved once, at the first joint positions stepped.
            for (o, rt) in self.scenario.objects.iter().zip(self.objects.iter_mut()) {
                let t = self.frames.t[o.anchor_link];
                rt.anchor_r = t.fixed_view::<3, 3>(0, 0).into_owned();
                rt.anchor_t = t.fixed_view::<3, 1>(0, 3).into_owned();
            }
            self.anchored = true;
        }
        let t_s = self.scenario_ns(t_ns) as f64 * 1e-9;
        self.shapes.clear();
        for (o, rt) in self.scenario.objects.iter().zip(self.objects.iter()) {
            let centre = rt.anchor_r * o.position_at(t_s) + rt.anchor_t;
            self.shapes.push(match o.shape {
                ShapeKind::Sphere => Shape::Sphere { centre, radius: o.radius },
                ShapeKind::Capsule => Shape::Capsule {
                    centre,
                    axis: (rt.anchor_r * Vector3::from(o.axis)).normalize(),
                    half_length: o.half_length,
                    radius: o.radius,
                },
            });
        }
        let first_slot = out.slot_count();
        for b in 0..self.boxes.len() {
            self.step_box(b, t_ns, out);
        }
        out.finish();
        self.apply_link_faults(first_slot, out);
        self.count_out(first_slot, out);
    }

    fn count_out(&mut self, first_slot: usize, out: &Outbox) {
        for (_, f) in out.iter().skip(first_slot) {
            self.stats.frames += 1;
            self.stats.bytes += f.len() as u64;
        }
    }

    fn step_box(&mut self, b: usize, t_ns: u64, out: &mut Outbox) {
        let n_cells = self.cells.len();
        let scenario_s = self.scenario_ns(t_ns) as f64 * 1e-9;
        let mut keyframes = 0u16;
        for k in 0..self.boxes[b].cells.len() {
            let i = self.boxes[b].cells[k];
            let due = self.cells[i].next_due_ns <= t_ns;
            self.cells[i].due = due;
            if !due {
                continue;
            }
            let c = &mut self.cells[i];
            c.next_due_ns += c.period_ns;
            if c.next_due_ns <= t_ns {
                c.next_due_ns = t_ns + c.period_ns;
            }
            let sample = sample_cell(
                &self.model,
                &self.frames,
                &self.robot.gravity,
                &self.shapes,
                &self.objects,
                &self.scenario,
                c,
                t_ns,
                scenario_s,
                n_cells,
            );
            c.last_sample = sample;
            self.stats.samples += 1;
            if c.needs_keyframe && !self.is_dead(i, t_ns) {
                keyframes += 1;
            }
        }
        let max = self.options.max_frame;
        let snapshot = self.boxes[b].snapshot;
        if keyframes > 0 {
            self.boxes[b].snapshot = snapshot.wrapping_add(1);
        }
        for k in 0..self.boxes[b].cells.len() {
            let i = self.boxes[b].cells[k];
            if !self.cells[i].due || self.is_dead(i, t_ns) {
                continue;
            }
            let c = &mut self.cells[i];
            let s = c.last_sample;
            match c.mode {
                Mode::Event if c.needs_keyframe => {
                    c.needs_keyframe = false;
                    c.last_sent = s;
                    let rec = Record::Keyframe(KeyframeEntry {
                        snapshot,
                        cells_total: keyframes,
                        mode: c.mode,
                        event_mask: c.mask,
                        sample: s,
                    });
                    self.stats.keyframe_records += 1;
                    push(&mut self.boxes[b], out, t_ns, &rec, max);
                }
                Mode::Event => {
                    let (mask, th) = (c.mask, c.thresholds);
                    let mut events = [Event::default(); CHANNELS];
                    let mut n = 0;
                    let sent = &mut c.last_sent;
                    let mut check = |m: Modality, ch: u8, new: i32, old: i32, thr: u16| {
                        if mask.allows(m) && (new - old).unsigned_abs() > u32::from(thr) {
                            events[n] =
                                Event { cell: s.cell, modality: m, channel: ch, value: new as u16, time_offset_us: 0 };
                            n += 1;
                            true
                        } else {
                            false
                        }
                    };
                    for j in 0..3 {
                        if check(Modality::Force, j as u8, i32::from(s.force[j]), i32::from(sent.force[j]), th[j]) {
                            sent.force[j] = s.force[j];
                        }
                    }
                    if check(Modality::Proximity, 0, i32::from(s.proximity), i32::from(sent.proximity), th[3]) {
                        sent.proximity = s.proximity;
                    }
                    for j in 0..3 {
                        if check(
                            Modality::Acceleration,
                            j as u8,
                            i32::from(s.accel[j]),
                            i32::from(sent.accel[j]),
                            th[4 + j],
                        ) {
                            sent.accel[j] = s.accel[j];
                        }
                    }
                    for j in 0..2 {
                        if check(
                            Modality::Temperature,
                            j as u8,
                            i32::from(s.temperature[j]),
                            i32::from(sent.temperature[j]),
                            th[7 + j],
                        ) {
                            sent.temperature[j] = s.temperature[j];
                        }
                    }
                    for e in &events[..n] {
                        self.stats.event_records += 1;
                        push(&mut self.boxes[b], out, t_ns, &Record::Event(*e), max);
                    }
                }
                _ => {
                    if c.needs_keyframe {
                        c.needs_keyframe = false;
                        let rec = Record::Keyframe(KeyframeEntry {
                            snapshot,
                            cells_total: keyframes,
                            mode: c.mode,
                            event_mask: c.mask,
                            sample: s,
                        });
                        self.stats.keyframe_records += 1;
                        push(&mut self.boxes[b], out, t_ns, &rec, max);
                    }
                    c.last_sent = s;
                    self.stats.data_records += 1;
                    push(&mut self.boxes[b], out, t_ns, &Record::Data(s), max);
                }
            }
        }
        if t_ns >= self.boxes[b].keyframe_due_ns {
            let bx = &mut self.boxes[b];
            bx.keyframe_due_ns = t_ns.saturating_add(self.options.keyframe_ns.unwrap_or(u64::MAX));
            if bx.cells.iter().any(|&i| self.cells[i].mode == Mode::Event) {
                let cells = bx.cells.clone();
                self.snapshot(b, &cells, t_ns, out);
            }
        }
        if t_ns >= self.boxes[b].heartbeat_due_ns {
            let bx = &self.boxes[b];
            let known = bx.cells.len() as u16;
            let online = bx.cells.iter().filter(|&&i| !self.is_dead(i, t_ns)).count() as u16;
            let status = Status {
                health: if online < known { Health::CELLS_MISSING } else { Health::OK },
                cells_online: online,
                cells_known: known,
                sample_rate_hz: bx.default_rate_hz,
                uptime_s: (t_ns / 1_000_000_000) as u32,
                dropped_records: 0,
                cell_errors: 0,
                rejected_commands: bx.rejected,
            };
            let bx = &mut self.boxes[b];
            bx.heartbeat_due_ns = t_ns + self.options.heartbeat_ns;
            self.stats.status_records += 1;
            push(bx, out, t_ns, &Record::Status(status), max);
        }
        out.finish();
    }

    fn is_dead(&self, i: usize, t_ns: u64) -> bool {
        let scenario_ns = self.scenario_ns(t_ns);
        matches!(self.cells[i].fault, Some(f) if f.kind == FaultKind::Dead && scenario_ns as f64 >= f.start * 1e9)
    }

    /// Apply one COMMAND frame received at `t_ns`: each record is applied to the addressed cells
    /// of the addressed box and answered by one ACK record (in one or more ACK frames appended to
    /// `out`); a REQUEST_KEYFRAME is followed by the KEYFRAME snapshot. Returns the number of
    /// command records.
    pub fn handle_command(&mut self, t_ns: u64, frame: &[u8], out: &mut Outbox) -> Result<usize, CommandError> {
        self.handle_command_on(t_ns, frame, None, out)
    }

    /// [`Self::handle_command`] for a frame that arrived at box `receiver` (its own socket), or at
    /// any box (`None`, a shared socket). Box id 0xFFFF addresses every box (SPEC.md 3.2): the
    /// receiver only, or every simulated box when `receiver` is None.
    pub fn handle_command_on(
        &mut self,
        t_ns: u64,
        frame: &[u8],
        receiver: Option<u16>,
        out: &mut Outbox,
    ) -> Result<usize, CommandError> {
        let (header, _) = skin_protocol::decode(frame).map_err(CommandError::Malformed)?;
        if !header.flags.contains(Flags::COMMAND) {
            self.stats.commands_rejected += 1;
            return Err(CommandError::NotCommand);
        }
        if self.scenario_origin_ns.is_none() {
            self.scenario_origin_ns = Some(t_ns);
        }
        let targets: Vec<usize> = match (header.box_id, receiver) {
            (EVERY_BOX, Some(r)) => self.boxes.iter().position(|b| b.id == r).into_iter().collect(),
            (EVERY_BOX, None) => (0..self.boxes.len()).collect(),
            (id, Some(r)) if id != r => return Err(CommandError::UnknownBox(id)),
            (id, _) => self.boxes.iter().position(|b| b.id == id).into_iter().collect(),
        };
        if targets.is_empty() {
            return Err(CommandError::UnknownBox(header.box_id));
        }
        let mut n = 0;
        for b in targets {
            n = self.command_box(b, t_ns, frame, out)?;
        }
        Ok(n)
    }

    fn command_box(&mut self, b: usize, t_ns: u64, frame: &[u8], out: &mut Outbox) -> Result<usize, CommandError> {
        let (header, records) = skin_protocol::decode(frame).map_err(CommandError::Malformed)?;
        let max = self.options.max_frame;
        let first_slot = out.slot_count();
        let mut keyframe_all = false;
        let mut keyframe_cells: Vec<usize> = Vec::new();
        let mut n = 0;
        for (index, rec) in records.enumerate() {
            n += 1;
            let ack = match rec {
                Record::Command(cmd) => {
                    let status = self.apply(b, &cmd, &mut keyframe_all, &mut keyframe_cells);
                    cmd.ack(header.sequence, index as u8, status)
                }
                Record::Unknown { kind, .. } => Ack {
                    sequence: header.sequence,
                    index: index as u8,
                    command: kind,
                    cell: 0,
                    status: AckStatus::Unsupported,
                },
                other => Ack {
                    sequence: header.sequence,
                    index: index as u8,
                    command: other.kind().into(),
                    cell: 0,
                    status: AckStatus::Unsupported,
                },
            };
            if ack.status != AckStatus::Ok {
                self.boxes[b].rejected = self.boxes[b].rejected.wrapping_add(1);
                self.stats.commands_rejected += 1;
            }
            self.stats.ack_records += 1;
            push(&mut self.boxes[b], out, t_ns, &Record::Ack(ack), max);
        }
        out.finish();
        // SPEC.md 4.4: a snapshot holds every cell online, whatever asked for it (a request for
        // one cell too), so that a cell it leaves out is known to be offline.
        if keyframe_all || !keyframe_cells.is_empty() {
            let cells = self.boxes[b].cells.clone();
            self.snapshot(b, &cells, t_ns, out);
        }
        self.apply_link_faults(first_slot, out);
        self.count_out(first_slot, out);
        Ok(n)
    }

    /// A KEYFRAME snapshot of the last values `cells` (of box `b`) sent.
    fn snapshot(&mut self, b: usize, cells: &[usize], t_ns: u64, out: &mut Outbox) {
        let max = self.options.max_frame;
        let total = cells.iter().filter(|&&i| !self.is_dead(i, t_ns)).count() as u16;
        let snapshot = self.boxes[b].snapshot;
        self.boxes[b].snapshot = snapshot.wrapping_add(1);
        for &i in cells {
            if self.is_dead(i, t_ns) {
                continue;
            }
            // This snapshot is the one a pending keyframe (the start-up's) was waiting for.
            self.cells[i].needs_keyframe = false;
            let c = &self.cells[i];
            let rec = Record::Keyframe(KeyframeEntry {
                snapshot,
                cells_total: total,
                mode: c.mode,
                event_mask: c.mask,
                sample: c.last_sent,
            });
            self.stats.keyframe_records += 1;
            push(&mut self.boxes[b], out, t_ns, &rec, max);
        }
        out.finish();
    }

    fn apply(&mut self, b: usize, cmd: &Command, kf_all: &mut bool, kf_cells: &mut Vec<usize>) -> AckStatus {
        let cell = cmd.cell();
        let targets: Vec<usize> = if cell == ALL_CELLS {
            self.boxes[b].cells.clone()
        } else {
            match self.boxes[b].cells.iter().find(|&&i| self.cells[i].id == cell) {
                Some(&i) => vec![i],
                None => return AckStatus::UnknownCell,
            }
        };
        // Validate first, then apply to every target (a command is all or nothing).
        match *cmd {
            Command::SetMode { mode, event_mask, .. } => {
                if !matches!(mode, Mode::Data | Mode::Event) {
                    return AckStatus::BadValue;
                }
                // SPEC 4.6 and 5: mask bits 4..7 are reserved, ignored by a receiver.
                let event_mask = EventMask(event_mask.0 & EventMask::ALL.0);
                // A cell entering event mode is announced by a snapshot, at once and of the whole
                // box (SPEC.md 4.4: a snapshot holds every cell online; cells at other rates
                // would otherwise make several partial ones).
                if mode == Mode::Event && targets.iter().any(|&i| self.cells[i].mode != Mode::Event) {
                    *kf_all = true;
                }
                for i in targets {
                    let c = &mut self.cells[i];
                    if mode == Mode::Data {
                        c.needs_keyframe = false;
                    }
                    c.mode = mode;
                    c.mask = event_mask;
                }
            }
            Command::SetThreshold { modality, channel, threshold, .. } => {
                let (first, count) = match modality {
                    Modality::Force => (0, 3),
                    Modality::Proximity => (3, 1),
                    Modality::Acceleration => (4, 3),
                    Modality::Temperature => (7, 2),
                    Modality::Unknown(_) => return AckStatus::BadValue,
                };
                let range = if channel == ALL_CHANNELS {
                    first..first + count
                } else if usize::from(channel) < count {
                    first + usize::from(channel)..first + usize::from(channel) + 1
                } else {
                    return AckStatus::BadValue;
                };
                for i in targets {
                    for ch in range.clone() {
                        self.cells[i].thresholds[ch] = threshold;
                    }
                }
            }
            Command::SetRate { rate_hz, .. } => {
                if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
                    return AckStatus::BadValue;
                }
                for i in targets {
                    self.cells[i].period_ns = period_of(f64::from(rate_hz));
                }
            }
            Command::SetLed { rgb, .. } => {
                for i in targets {
                    self.cells[i].led = rgb;
                }
            }
            Command::RequestKeyframe { .. } => {
                if cell == ALL_CELLS {
                    *kf_all = true;
                } else {
                    kf_cells.extend(targets);
                }
            }
        }
        AckStatus::Ok
    }

    fn apply_link_faults(&mut self, first_slot: usize, out: &mut Outbox) {
        let lf = self.options.link_faults;
        let any = lf.loss > 0.0 || lf.duplication > 0.0 || lf.reordering > 0.0 || lf.corruption > 0.0;
        let held_any = self.boxes.iter().any(|b| !b.held.is_empty());
        if !any && !held_any {
            return;
        }
        let n = out.slot_count();
        // Held frames of the previous call go out after this call's first frame of their box.
        let mut order: Vec<usize> = Vec::with_capacity(n - first_slot + 2);
        let mut release: Vec<(u16, Vec<u8>)> = Vec::new();
        for bx in self.boxes.iter_mut() {
            if !bx.held.is_empty() {
                release.push((bx.id, std::mem::take(&mut bx.held)));
            }
        }
        let mut pending_release: Vec<(u16, Vec<u8>)> = release;
        let mut i = first_slot;
        let mut swap_next: Option<usize> = None;
        while i < n {
            let box_id = out.frame_box(i);
            let r = &mut self.fault_rng;
            if r.uniform() < lf.corruption {
                let bit = (r.next_u64() % (out.frame_bytes(i).len() as u64 * 8).max(1)) as usize;
                out.flip_bit(i, bit);
                self.stats.frames_corrupted += 1;
            }
            let lost = r.uniform() < lf.loss;
            let dup = r.uniform() < lf.duplication;
            let reorder = r.uniform() < lf.reordering;
            if lost {
                self.stats.frames_lost += 1;
            } else if reorder && swap_next.is_none() {
                swap_next = Some(i);
                self.stats.frames_reordered += 1;
            } else {
                order.push(i);
                if dup {
                    order.push(i);
                    self.stats.frames_duplicated += 1;
                }
                if let Some(h) = swap_next.take_if(|&mut h| out.frame_box(h) == box_id) {
                    order.push(h);
                }
            }
            if let Some(pos) = pending_release.iter().position(|(b, _)| *b == box_id) {
                let (_, bytes) = pending_release.remove(pos);
                out.push_frame(box_id, &bytes);
                order.push(out.slot_count() - 1);
            }
            i += 1;
        }
        if let Some(h) = swap_next {
            // No later frame of that box in this call: hold it for the next call.
            let id = out.frame_box(h);
            if let Some(bx) = self.boxes.iter_mut().find(|b| b.id == id) {
                bx.held = out.frame_bytes(h).to_vec();
            }
        }
        for (box_id, bytes) in pending_release {
            out.push_frame(box_id, &bytes);
            order.push(out.slot_count() - 1);
        }
        self.order = order;
        out.reorder_tail(first_slot, &self.order);
    }
}

/// Settings of one cell, as COMMAND frames left them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellSettings {
    pub mode: Mode,
    pub event_mask: EventMask,
    pub thresholds: [u16; CHANNELS],
    pub rate_hz: f64,
    pub led: [u8; 3],
}

fn push(bx: &mut BoxRt, out: &mut Outbox, t_ns: u64, rec: &Record, max: usize) {
    if !out.is_open() || out.open_len() + rec.buffer_len() > max {
        let header = FrameHeader {
            flags: first_flags(!bx.sent_any),
            box_id: bx.id,
            sequence: bx.next_seq,
            timestamp_ns: t_ns,
            record_count: 0,
        };
        bx.sent_any = true;
        bx.next_seq = bx.next_seq.wrapping_add(1);
        out.begin(header);
    }
    // Values come from the sensor model's clamps; a refusal would be a bug, counted as a drop.
    let _ = out.push(rec);
}

/// One sample of cell `c` at box time `t_ns`, scenario time `scenario_s` (noise and drift drawn
/// whatever the mode, so data and event runs of one seed see identical values).
#[allow(clippy::too_many_arguments)]
#[inline]
fn sample_cell(
    m: &SensorModel,
    frames: &Frames,
    gravity: &[f64; 3],
    shapes: &[Shape],
    objects: &[ObjectRt],
    scenario: &Scenario,
    c: &mut CellRt,
    t_ns: u64,
    scenario_s: f64,
    n_cells: usize,
) -> CellSample {
    let t_s = t_ns as f64 * 1e-9;
    let tk = &frames.t[c.link];
    let r_0k: Matrix3<f64> = tk.fixed_view::<3, 3>(0, 0).into_owned();
    let o_k: Vector3<f64> = tk.fixed_view::<3, 1>(0, 3).into_owned();
    let r_0i = r_0k * c.r_ki;
    let p = r_0k * c.t_ki + o_k;
    let n: Vector3<f64> = r_0i.column(2).into_owned();

    // Stimuli: objects (penetration -> force, normal ray -> proximity), then fields.
    let mut force = 0.0;
    let mut offset = [0.0; 2];
    let mut distance: Option<f64> = None;
    let mut contact_temp: Option<f64> = None;
    for (shape, o) in shapes.iter().zip(objects) {
        if let Some(pen) = shape.penetration(&p) {
            let cos = (-n.dot(&pen.normal)).max(0.0);
            let f = o.stiffness * pen.depth * cos;
            if f > 0.0 {
                let d = pen.core - p;
                let (ox, oy) = (r_0i.column(0).dot(&d), r_0i.column(1).dot(&d));
                offset[0] = (offset[0] * force + ox * f) / (force + f);
                offset[1] = (offset[1] * force + oy * f) / (force + f);
                force += f;
            }
            if o.temperature_c.is_some() {
                contact_temp = o.temperature_c;
            }
        }
        if let Some(d) = shape.ray_distance(&p, &n) {
            distance = Some(distance.map_or(d, |b: f64| b.min(d)));
        }
    }
    let mut prox = m.proximity(distance);
    for f in &scenario.fields {
        if f.covers(c.link) {
            let w = f.weight(scenario_s, c.index, n_cells);
            force += f.force_n * w;
            prox = prox.max(f.proximity * w);
        }
    }

    // Acceleration of the cell: second difference of its last three positions.
    let mut acc = Vector3::zeros();
    if c.hist_len >= 2 {
        let (t1, p1) = c.hist[0];
        let (t2, p2) = c.hist[1];
        let (dt0, dt1) = ((t_ns - t1) as f64 * 1e-9, (t1 - t2) as f64 * 1e-9);
        if dt0 > 0.0 && dt1 > 0.0 {
            acc = ((p - p1) / dt0 - (p1 - p2) / dt1) * (2.0 / (dt0 + dt1));
        }
    }
    if c.hist_len == 0 || c.hist[0].0 != t_ns {
        c.hist[1] = c.hist[0];
        c.hist[0] = (t_ns, p);
        c.hist_len = (c.hist_len + 1).min(2);
    }
    let specific = r_0i.transpose() * (acc - Vector3::from(*gravity)) * (256.0 / G0);

    // Temperature: relax towards the touching object's temperature, else the cell's ambient.
    let dt = c.hist[1].0.abs_diff(t_ns) as f64 * 1e-9;
    for j in 0..2 {
        let target = contact_temp.unwrap_or(c.ambient_c[j]);
        let err = target - c.temp_c[j];
        if err.abs() > 1e-9 && c.hist_len >= 2 {
            c.temp_c[j] += err * (1.0 - (-dt / m.thermal_tau_s).exp());
        }
    }

    // Noise (three draws of three) and drift.
    let nf = c.rng.noise3();
    let npa = c.rng.noise3();
    let nat = c.rng.noise3();
    let drift = |k: usize| (c.drift_omega[k] * t_s + c.drift_phase[k]).sin();
    let (df, dp, dtc) = (m.drift_force * drift(0), m.drift_proximity * drift(1), m.drift_temperature_c * drift(2));
    let w = if force > 0.0 { taxel_weights(offset, m.taxel_radius_m) } else { [1.0 / 3.0; 3] };
    let f_norm = force / m.force_full_scale_n;
    let mut s = CellSample { cell: c.id, ..Default::default() };
    for j in 0..3 {
        s.force[j] = quantise_fraction(1024.0 * (c.base_force[j] + w[j] * f_norm) + m.noise_force * nf[j] + df, 1023);
    }
    s.proximity = quantise_fraction(
        65536.0 * (c.base_prox + (1.0 - c.base_prox) * prox) + m.noise_proximity * npa[0] + dp,
        65535,
    );
    let accel_noise = [npa[1], npa[2], nat[0]];
    for j in 0..3 {
        s.accel[j] = (specific[j] + m.noise_accel * accel_noise[j]).round().clamp(-512.0, 511.0) as i16;
    }
    let temp_noise = [nat[1], nat[2]];
    for j in 0..2 {
        s.temperature[j] =
            ((c.temp_c[j] + m.noise_temperature_c * temp_noise[j] + dtc) / 0.5).round().clamp(-128.0, 127.0) as i8;
    }
    c.truth = CellTruth { force_n: force, distance_m: distance, proximity: prox, position: p, normal: n };

    // Faults replace what the electronics report.
    if let Some(f) = c.fault
        && scenario_s >= f.start
    {
        match f.kind {
            FaultKind::StuckZero => {
                s.force = [0; 3];
                s.proximity = 0;
            }
            FaultKind::StuckMax => {
                s.force = [1023; 3];
                s.proximity = u16::MAX;
            }
            FaultKind::Frozen => s = *c.frozen.get_or_insert(s),
            FaultKind::Dead => {}
        }
    }
    s
}
