//! The skin side of the pipeline: records -> per-cell raw values -> the data-mode (Alg. 3) or
//! event-mode (Alg. 5) torque controller.
//!
//! The wire sends force events per channel, while Alg. 5 takes a new F_c (the sum of the three
//! normalised channels): the last raw value of every channel is kept per cell, and a channel
//! event recomputes F_c from it. The same raw table seeds the other controller when the mode
//! switches, so a switch loses nothing. In event mode a whole cell state (a KEYFRAME, a DATA
//! sample, a seed) sets F_z,i exactly, without Alg. 5's event threshold
//! ([`EventController::on_state`]): keyframes are what repairs lost events.
//!
//! Freshness (SPEC.md 3.3): every frame comes with its box's sending order
//! ([`FrameStamp::order`]), and every cell keeps per channel (three force channels, proximity)
//! the order of the frame that last set it. A record sets a channel only if its frame is not
//! older than that, so a late or replayed frame never overrides newer state: a stale press can
//! never undo a newer release, for DATA samples, events and KEYFRAMEs alike. A box's STATUS is
//! applied only if no newer one was. Records refused so are counted (`stale_records`).

use skin_protocol::{CellSample, Event, EventMask, KeyframeEntry, Modality, Record};

use crate::control::torque::{Algorithm, CellEvent, DataController, EventController, Tau, TorqueStats};
use crate::model::DOF;
use crate::model::RobotModel;
use crate::skin::{Calibration, CellIndex, Fusion};
use crate::skin::{Gains, SkinMode, SkinParams, Thresholds};

/// The event modalities the skin state uses: force and proximity, the two that Alg. 1 fuses
/// into a cell's force. In event mode the boxes are commanded to send only these (SET_MODE's event
/// mask): acceleration and temperature events would be sent, decoded and queued only to be
/// counted in [`SkinCounters::other_events`], and a moving arm makes every cell's accelerometer
/// send.
pub const EVENT_MODALITIES: EventMask = EventMask(EventMask::FORCE.0 | EventMask::PROXIMITY.0);

/// Counters of what the skin state did with records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SkinCounters {
    pub samples: u64,
    pub events: u64,
    pub keyframes: u64,
    pub heartbeats: u64,
    /// Records naming a cell that is not in the table (those [`SkinState::addressed_cell`] names).
    pub unknown_cells: u64,
    /// Events of modalities the torque controller does not use (acceleration, temperature).
    pub other_events: u64,
    /// Force events with a channel above 2.
    pub bad_channels: u64,
    /// Records of a late frame that set nothing: every channel they carry was set by a newer
    /// frame (a STATUS: a newer STATUS was applied).
    pub stale_records: u64,
}

/// Which frame a record came in: its box, its arrival, and its place in the box's sending order
/// (`pipeline::accept::sequence::SeqTracker::order_of`: larger is newer).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStamp {
    pub box_id: u16,
    /// Arrival on the PC's monotonic clock [ns].
    pub arrival_ns: u64,
    pub order: u64,
}

/// The channels a cell keeps a frame order for: force 0..2, then proximity.
const CHANNELS: usize = 4;
const PROXIMITY: usize = 3;

/// What a record or a request changed in a cell's raw values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Change {
    /// One force channel (an event).
    Force,
    /// The proximity channel (an event).
    Proximity,
    /// The whole state: a DATA sample, a KEYFRAME, or the seed of a mode switch or new baselines.
    State,
}

/// What the silent-cell checks keep per configured box: the KEYFRAME snapshot being received
/// (event mode: its id, how many of its cells have come, its generation, +1 per snapshot begun),
/// and when the box's first DATA record came since the start or the last mode switch (data mode:
/// its cells are watched from then on; 0 = none yet).
#[derive(Debug, Clone, Copy, Default)]
struct BoxWatch {
    box_id: u16,
    snapshot: Option<u16>,
    seen: u32,
    generation: u32,
    data_since_ns: u64,
    /// The newest frame order of the box seen, that of its newest STATUS applied, and that of
    /// the newest frame that carried one of its KEYFRAME records.
    newest_order: u64,
    status_order: u64,
    snapshot_order: u64,
}

pub struct SkinState {
    mode: SkinMode,
    index: CellIndex,
    calibration: Calibration,
    /// Last raw force counts and proximity per cell index.
    raw_force: Vec<[u16; 3]>,
    raw_proximity: Vec<u16>,
    /// Per cell, the frame order that set each channel ([`CHANNELS`]); 0: never set.
    set_by: Vec<[u64; CHANNELS]>,
    /// Arrival of each cell's newest record [ns]; 0 until it sends one (data mode watches it from
    /// its box's first DATA record: [`Self::expire_silent_cells`]).
    last_heard_ns: Vec<u64>,
    /// Cells taken for silent: not heard for the silence limit, their force zeroed until they
    /// send again.
    silent: Vec<bool>,
    silent_cells: usize,
    /// The newest cell that fell silent while it pressed (its id).
    silent_pressed: Option<u16>,
    /// Cell id per index.
    ids: Vec<u16>,
    /// A cell that pressed was found offline while records were applied (a snapshot that left it
    /// out, a box with no cell online) since the last tick.
    pressed_silent_pending: bool,
    /// Which box each cell reports through (an index into `boxes`: the config's `box`, then the
    /// box the cell's records came from), the boxes' watch, and per cell the generation of its
    /// box's snapshot it was last in.
    cell_box: Vec<usize>,
    boxes: Vec<BoxWatch>,
    snapshot_mark: Vec<u32>,
    data: DataController,
    event: EventController,
    /// Alg. 1's thresholds and gains as the controllers have them (for [`Self::fusion_terms`]).
    fusion: Fusion,
    counters: SkinCounters,
}

impl SkinState {
    /// The skin state of `skin`'s cells on `robot`, with Alg. 1's thresholds and gains, in `mode`.
    pub fn new(robot: &RobotModel, skin: &SkinParams, thresholds: &Thresholds, gains: &Gains, mode: SkinMode) -> Self {
        let cells = &skin.cells;
        // Config validation guarantees unique ids in range, so the index cannot fail.
        let index = CellIndex::new(cells).unwrap_or_else(|_| CellIndex::from_ids([]).expect("empty index"));
        Self {
            mode,
            index,
            calibration: Calibration::new(cells),
            raw_force: vec![[0; 3]; cells.len()],
            raw_proximity: vec![0; cells.len()],
            set_by: vec![[0; CHANNELS]; cells.len()],
            last_heard_ns: vec![0; cells.len()],
            silent: vec![false; cells.len()],
            silent_cells: 0,
            silent_pressed: None,
            ids: cells.iter().map(|c| c.id).collect(),
            pressed_silent_pending: false,
            cell_box: cells.iter().map(|c| skin.boxes.iter().position(|b| b.id == c.box_id).unwrap_or(0)).collect(),
            boxes: skin.boxes.iter().map(|b| BoxWatch { box_id: b.id, ..Default::default() }).collect(),
            snapshot_mark: vec![0; cells.len()],
            data: DataController::new(robot, cells, thresholds, gains, Algorithm::ComponentWise),
            event: EventController::new(robot, cells, thresholds, gains, Algorithm::ComponentWise),
            fusion: Fusion::new(thresholds, gains),
            counters: SkinCounters::default(),
        }
    }

    pub fn mode(&self) -> SkinMode {
        self.mode
    }

    /// The cell whose values a record sets, which [`on_record`](Self::on_record) looks up and
    /// counts in `unknown_cells` when it is not in the table: DATA, KEYFRAME, and force and
    /// proximity EVENTs (other modalities are counted in `other_events` only). The ingress's
    /// per-box `unknown_cells` counts by the same rule, so the two agree.
    pub fn addressed_cell(record: &Record) -> Option<u16> {
        match record {
            Record::Data(s) => Some(s.cell),
            Record::Keyframe(k) => Some(k.sample.cell),
            Record::Event(e) if matches!(e.modality, Modality::Force | Modality::Proximity) => Some(e.cell),
            _ => None,
        }
    }

    /// Applies one record (Alg. 3 / Alg. 5) of the frame `frame`. Returns true for a heartbeat
    /// (STATUS), also a stale one: it still shows the box alive.
    pub fn on_record(&mut self, record: &Record, frame: &FrameStamp) -> bool {
        let b = self.boxes.iter().position(|w| w.box_id == frame.box_id);
        if let Some(w) = b.map(|b| &mut self.boxes[b]) {
            w.newest_order = w.newest_order.max(frame.order);
        }
        match record {
            Record::Data(s) => {
                self.counters.samples += 1;
                if let Some(w) = b.map(|b| &mut self.boxes[b])
                    && w.data_since_ns == 0
                {
                    w.data_since_ns = frame.arrival_ns.max(1);
                }
                self.on_sample(s, b, frame);
            }
            Record::Keyframe(k) => {
                self.counters.keyframes += 1;
                self.on_sample(&k.sample, b, frame);
                if let (SkinMode::Event, Some(b)) = (self.mode, b) {
                    self.on_snapshot_entry(b, k, frame.order);
                }
            }
            Record::Event(e) => {
                self.counters.events += 1;
                self.on_event(e, b, frame);
            }
            Record::Status(st) => {
                self.counters.heartbeats += 1;
                let Some(b) = b else { return true };
                if frame.order < self.boxes[b].status_order {
                    self.counters.stale_records += 1;
                    return true;
                }
                self.boxes[b].status_order = frame.order;
                // No cell online of those the box knows (the chain torn off the box): no
                // snapshot names a cell and no DATA comes, so neither check would see it; every
                // cell of the box falls silent (a pressed one faults), in either mode.
                if st.cells_online == 0 && st.cells_known > 0 {
                    for i in 0..self.cell_box.len() {
                        if self.cell_box[i] == b {
                            self.pressed_silent_pending |= self.fall_silent(i);
                        }
                    }
                }
                return true;
            }
            Record::Ack(_) | Record::Command(_) | Record::Unknown { .. } => {}
        }
        false
    }

    /// The channels of cell `i` that a record of `frame` through box `b` may set: those no newer
    /// frame set (bit c for channel c of `wanted`). Frame orders are per box: a record through
    /// another box than the cell's (its box is learnt from its records) sets every channel if
    /// its frame is that box's newest, and none if it is a late one (a late frame of the old box
    /// after the cell moved must not set it back either: it is the other box's then).
    fn fresh_channels(&self, i: usize, b: Option<usize>, frame: &FrameStamp, wanted: u8) -> u8 {
        if let Some(b) = b.filter(|&b| b != self.cell_box[i]) {
            return if frame.order >= self.boxes[b].newest_order { wanted } else { 0 };
        }
        let set_by = &self.set_by[i];
        (0..CHANNELS).filter(|&c| wanted & (1 << c) != 0 && frame.order >= set_by[c]).fold(0, |m, c| m | (1 << c))
    }

    fn cell(&mut self, id: u16) -> Option<usize> {
        let i = self.index.get(id);
        if i.is_none() {
            self.counters.unknown_cells += 1;
        }
        i
    }

    /// Cell `i` sent something through box `b` at `arrival_ns`: it is not silent, and it reports
    /// through that box.
    fn heard(&mut self, i: usize, b: Option<usize>, arrival_ns: u64) {
        self.last_heard_ns[i] = arrival_ns.max(1);
        if let Some(b) = b
            && b != self.cell_box[i]
        {
            self.cell_box[i] = b;
            self.set_by[i] = [0; CHANNELS];
        }
        if self.silent[i] {
            self.silent[i] = false;
            self.silent_cells -= 1;
        }
    }

    /// Cell `i` is taken for silent: its force is zeroed until it sends again. True when it
    /// pressed.
    fn fall_silent(&mut self, i: usize) -> bool {
        if self.silent[i] {
            return false;
        }
        self.silent[i] = true;
        self.silent_cells += 1;
        let pressed = self.fz_all().get(i).is_some_and(|f| *f > 0.0);
        if pressed {
            self.silent_pressed = Some(self.ids[i]);
        }
        self.raw_force[i] = [0; 3];
        self.raw_proximity[i] = 0;
        // Only frames newer than this decision bring the cell back.
        let newest = self.boxes.get(self.cell_box[i]).map_or(0, |w| w.newest_order);
        self.set_by[i] = [newest; CHANNELS];
        self.feed(i, Change::State);
        pressed
    }

    /// One KEYFRAME record of box `b` (event mode). A snapshot holds the cells online
    /// (SPEC.md 4.4): once all of its records have come, a cell of the box it left out has
    /// dropped off the cell network and falls silent; one that pressed faults the supervisor
    /// at the next tick ([`Self::take_pressed_silent`]). A snapshot cut short by a lost frame
    /// never completes, and the next one starts afresh.
    fn on_snapshot_entry(&mut self, b: usize, k: &KeyframeEntry, order: u64) {
        let w = &mut self.boxes[b];
        if w.snapshot != Some(k.snapshot) && order < w.snapshot_order {
            return; // a late frame of an older snapshot: it neither begins nor ends one
        }
        w.snapshot_order = w.snapshot_order.max(order);
        if w.snapshot != Some(k.snapshot) {
            w.snapshot = Some(k.snapshot);
            w.seen = 0;
            w.generation = w.generation.wrapping_add(1).max(1);
        }
        let generation = w.generation;
        // Distinct cells: a late duplicate of one of the snapshot's frames must not complete it
        // early (records of cells not in the table count as they come).
        match self.index.get(k.sample.cell) {
            Some(i) if self.snapshot_mark[i] == generation => return,
            Some(i) => self.snapshot_mark[i] = generation,
            None => {}
        }
        let w = &mut self.boxes[b];
        w.seen += 1;
        if w.seen < u32::from(k.cells_total) {
            return;
        }
        w.snapshot = None;
        for i in 0..self.cell_box.len() {
            if self.cell_box[i] == b && self.snapshot_mark[i] != generation {
                self.pressed_silent_pending |= self.fall_silent(i);
            }
        }
    }

    /// Whether a cell that pressed was found offline while records were applied since the last
    /// call ([`Self::on_record`]: a snapshot that left it out, a box with no cell online).
    pub fn take_pressed_silent(&mut self) -> bool {
        std::mem::take(&mut self.pressed_silent_pending)
    }

    fn on_sample(&mut self, s: &CellSample, b: Option<usize>, frame: &FrameStamp) {
        let Some(i) = self.cell(s.cell) else { return };
        let fresh = self.fresh_channels(i, b, frame, 0b1111);
        if fresh == 0 {
            self.counters.stale_records += 1;
            return;
        }
        self.heard(i, b, frame.arrival_ns);
        for c in 0..CHANNELS {
            if fresh & (1 << c) != 0 {
                match c {
                    PROXIMITY => self.raw_proximity[i] = s.proximity,
                    c => self.raw_force[i][c] = s.force[c],
                }
                self.set_by[i][c] = frame.order;
            }
        }
        self.feed(i, Change::State);
    }

    fn on_event(&mut self, e: &Event, b: Option<usize>, frame: &FrameStamp) {
        let (c, change) = match e.modality {
            Modality::Force => (usize::from(e.channel), Change::Force),
            Modality::Proximity => (PROXIMITY, Change::Proximity),
            _ => {
                self.counters.other_events += 1;
                return;
            }
        };
        let Some(i) = self.cell(e.cell) else { return };
        if change == Change::Force && c >= 3 {
            self.heard(i, b, frame.arrival_ns);
            self.counters.bad_channels += 1;
            return;
        }
        if self.fresh_channels(i, b, frame, 1 << c) == 0 {
            self.counters.stale_records += 1;
            return;
        }
        self.heard(i, b, frame.arrival_ns);
        match c {
            PROXIMITY => self.raw_proximity[i] = e.value,
            c => self.raw_force[i][c] = e.value,
        }
        self.set_by[i][c] = frame.order;
        self.feed(i, change);
    }

    /// Normalises cell `i`'s raw values and hands them to the active controller.
    fn feed(&mut self, i: usize, change: Change) {
        let fc = self.calibration.force(i, self.raw_force[i]).unwrap_or(0.0);
        let fp = self.calibration.proximity(i, self.raw_proximity[i]).unwrap_or(0.0);
        match (self.mode, change) {
            (SkinMode::Data, _) => {
                self.data.on_sample(i, fc, fp); // Alg. 3
            }
            // Alg. 5, for the modality that changed.
            (SkinMode::Event, Change::Force) => {
                self.event.on_event(i, CellEvent::Force(fc));
            }
            (SkinMode::Event, Change::Proximity) => {
                self.event.on_event(i, CellEvent::Proximity(fp));
            }
            // The whole state, without Alg. 5's event threshold: a keyframe repairs lost events.
            (SkinMode::Event, Change::State) => {
                self.event.on_state(i, fc, fp);
            }
        }
    }

    /// tau_skin at joint positions q (Alg. 4 / Alg. 6).
    pub fn update(&mut self, q: &[f64; DOF]) -> Tau {
        match self.mode {
            SkinMode::Data => self.data.update(q),
            SkinMode::Event => self.event.update(q),
        }
    }

    /// Data mode sends every cell at the box's rate, so a cell not heard for `max_age_ns` while
    /// its box still sends has dropped off the cell network (a connector torn by the push). Its
    /// force is zeroed, or a pressed cell that went silent would push the arm for good (a
    /// review's probe: the base turned 3.3 rad in 5 s, away from a contact that was gone).
    /// Returns true when a cell that pressed fell silent (the supervisor faults: the arm was
    /// reacting to something no longer measured). A cell is watched from its box's first DATA
    /// record since the start or a switch into data mode (a box that takes the switch late, or
    /// still sends heartbeats only, is not its cells' silence). Event mode sends nothing for a
    /// cell held still, so there silence says nothing; this does nothing then.
    pub fn expire_silent_cells(&mut self, now_ns: u64, max_age_ns: u64) -> bool {
        if self.mode != SkinMode::Data {
            return false;
        }
        let mut pressed = false;
        for i in 0..self.last_heard_ns.len() {
            let since = self.boxes.get(self.cell_box[i]).map_or(0, |w| w.data_since_ns);
            if since == 0 || self.silent[i] {
                continue;
            }
            if now_ns.saturating_sub(self.last_heard_ns[i].max(since)) > max_age_ns {
                pressed |= self.fall_silent(i);
            }
        }
        pressed
    }

    /// Cells taken for silent now ([`Self::expire_silent_cells`]).
    pub fn silent_cells(&self) -> usize {
        self.silent_cells
    }

    /// The newest cell that fell silent while it pressed.
    pub fn silent_pressed(&self) -> Option<u16> {
        self.silent_pressed
    }

    /// Switches the controller; the new one is seeded from the last raw value of every cell.
    /// Into data mode every cell is watched for silence afresh.
    pub fn set_mode(&mut self, mode: SkinMode) {
        if mode == self.mode {
            return;
        }
        self.mode = mode;
        self.last_heard_ns.fill(0);
        self.silent.fill(false);
        self.silent_cells = 0;
        self.pressed_silent_pending = false;
        for w in &mut self.boxes {
            w.snapshot = None;
            w.data_since_ns = 0;
        }
        for i in 0..self.raw_force.len() {
            self.feed(i, Change::State);
        }
    }

    /// New Alg. 1 / Alg. 5 / Alg. 6 parameters, at a tick boundary.
    pub fn set_params(&mut self, thresholds: &Thresholds, gains: &Gains) {
        self.fusion = Fusion::new(thresholds, gains);
        self.data.set_params(thresholds, gains);
        self.event.set_params(thresholds, gains);
    }

    /// New per-cell baselines (from `skinctl tune --apply`), at a tick boundary.
    pub fn set_baselines(&mut self, baselines: &[[f64; 4]]) {
        self.calibration.set_baselines(baselines);
        for i in 0..self.raw_force.len() {
            self.feed(i, Change::State);
        }
    }

    pub fn torque_stats(&self) -> TorqueStats {
        match self.mode {
            SkinMode::Data => self.data.stats(),
            SkinMode::Event => self.event.stats(),
        }
    }

    pub fn counters(&self) -> SkinCounters {
        self.counters
    }

    /// F_z,i of every cell (diagnostics, Fig. 7).
    pub fn fz_all(&self) -> &[f64] {
        match self.mode {
            SkinMode::Data => self.data.fz_all(),
            SkinMode::Event => self.event.fz_all(),
        }
    }

    /// Alg. 1's two terms of cell `i` from its last raw values: the contact force alpha_c F_c and
    /// the proximity force alpha_p F_p [N], each zero below its threshold (l. 1-7; their sum is
    /// F_z when it reaches F_z,th). The first paper's Fig. 7c shows them beside F_z.
    pub fn fusion_terms(&self, i: usize) -> [f64; 2] {
        let (Some(force), Some(&proximity)) = (self.raw_force.get(i), self.raw_proximity.get(i)) else {
            return [0.0; 2];
        };
        let fc = self.calibration.force(i, *force).unwrap_or(0.0);
        let fp = self.calibration.proximity(i, proximity).unwrap_or(0.0);
        let f = &self.fusion;
        let term = |v: f64, th: f64, alpha: f64| if v.is_finite() && v >= th { alpha * v } else { 0.0 };
        [term(fc, f.f_c_th, f.alpha_c), term(fp, f.f_p_th, f.alpha_p)]
    }

    /// The cell table index of a cell id.
    pub fn index_of(&self, id: u16) -> Option<usize> {
        self.index.get(id)
    }

    /// Cells in the table.
    pub fn cells(&self) -> usize {
        self.ids.len()
    }

    /// The last raw values of cell index `i`: force channels 0..2 (counts of 1/1024), then
    /// proximity (counts of 1/65536); `None` past the table.
    pub fn raw_channels(&self, i: usize) -> Option<[u16; CHANNELS]> {
        let f = self.raw_force.get(i)?;
        Some([f[0], f[1], f[2], *self.raw_proximity.get(i)?])
    }

    /// Per channel of cell index `i` (as [`Self::raw_channels`]), the order of the frame that
    /// last set it (SPEC.md 3.3, freshness; a cell that fell silent: the newest order of its box
    /// then); 0: never set.
    pub fn channel_orders(&self, i: usize) -> Option<[u64; CHANNELS]> {
        self.set_by.get(i).copied()
    }

    /// Whether cell index `i` is taken for silent now (its force zeroed until it sends again).
    pub fn is_silent(&self, i: usize) -> bool {
        self.silent.get(i).copied().unwrap_or(false)
    }

    /// The configured box (its id) whose frame orders cell index `i`'s channel orders are in: the
    /// config's `box`, then the box its records came through.
    pub fn cell_box(&self, i: usize) -> Option<u16> {
        self.boxes.get(*self.cell_box.get(i)?).map(|w| w.box_id)
    }
}
