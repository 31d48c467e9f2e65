//! The ingress task of one interface box: batched receive -> source check -> decode -> the
//! bounded SPSC queue to the control thread.
//!
//! Full-queue policy (described in `runtime::queue`): a frame (its `Frame` marker and its
//! records) is pushed whole or dropped whole (`RecordProducer::push_all`); a dropped frame is
//! counted in the box's `queue_drops` (frames) and, in event mode, answered with a keyframe
//! request. Neither side ever waits.
//!
//! Lost events: in event mode a lost frame is lost skin state (a release that never arrives
//! leaves a cell pushing). Whenever frames may have been lost on the way (a sequence gap, a frame
//! the box flagged OVERFLOW, a datagram the kernel dropped, a queue drop), the ingress asks the
//! box for a KEYFRAME (at most once per 100 ms) and the snapshot restores every cell.
//!
//! Box mode: a box that reboots comes back in its power-on mode, and one that boots after the
//! daemon misses the start's SET_MODE. Its frames show it: DATA records while it was commanded
//! into event mode, EVENT records while in data mode, a KEYFRAME naming the other mode, or a
//! RESTART flag (it forgot every command). The ingress then sends SET_MODE again at once (at most
//! once per 200 ms) and counts it (`mode_resends`).

use std::sync::Arc;
use std::sync::atomic::Ordering;

use skin_protocol::{AckStatus, Health, Record, RecordType};

use super::commands::{AckLog, BoxCommander};
use crate::control_socket::SharedNoise;
use crate::pipeline::accept::counters::BoxCounters;
use crate::pipeline::accept::{FrameAcceptor, MAX_RECORDS};
use crate::pipeline::{SkinInput, SkinState};
use crate::runtime::doorbell::Doorbell;
use crate::runtime::log_limit::{LOG_WINDOW_NS, LogLimiter};
use crate::runtime::net::{AsyncIngress, Source};
use crate::runtime::queue::RecordProducer;
use crate::runtime::rt::monotonic_ns;
use crate::skin::CellIndex;
use crate::skin::SkinMode;

/// At most one keyframe request per this long: a snapshot of 253 cells is 4 frames, and one
/// request answers every loss before it [ns].
pub const KEYFRAME_REQUEST_INTERVAL_NS: u64 = 100_000_000;

/// Each kind of warning of a box (kernel drops, queue drops, malformed frames, a box in the wrong
/// mode, a rejected command) is logged at most once per this long; every occurrence is counted
/// [ns].
pub const WARNING_INTERVAL_NS: u64 = 10_000_000_000;

/// At most one SET_MODE resend per this long, and none this soon after the mode was commanded:
/// the box answers a SET_MODE within milliseconds, and its frames already in flight still show
/// the old mode (a mode switch is no resend) [ns].
pub const MODE_RESEND_INTERVAL_NS: u64 = 200_000_000;

/// At most one event per interval: the first is due at once.
#[derive(Debug, Clone, Copy)]
pub struct Throttle {
    interval_ns: u64,
    last_ns: Option<u64>,
}

impl Throttle {
    pub const fn new(interval_ns: u64) -> Self {
        Self { interval_ns, last_ns: None }
    }

    /// True (and remembered) when nothing was due within the interval before `now_ns`.
    pub fn due(&mut self, now_ns: u64) -> bool {
        if self.last_ns.is_some_and(|t| now_ns.saturating_sub(t) < self.interval_ns) {
            return false;
        }
        self.last_ns = Some(now_ns);
        true
    }
}

/// The ingress task of one box: its socket and its frame handler.
pub struct Ingress {
    pub socket: AsyncIngress,
    pub frames: FrameHandler,
}

impl Ingress {
    /// Receives until the control thread is gone. Receive errors are logged and retried; kernel
    /// drops are logged too, at most every [`WARNING_INTERVAL_NS`].
    pub async fn run(mut self) {
        let box_id = self.frames.box_id;
        let mut drop_warning = Throttle::new(WARNING_INTERVAL_NS);
        // A socket that keeps failing fails every 100 ms: one line per window, with the count.
        let mut receive_errors = LogLimiter::new(LOG_WINDOW_NS);
        loop {
            let frames = &mut self.frames;
            match self.socket.recv(|bytes, _source: Source| frames.on_frame(bytes, monotonic_ns())).await {
                Ok(batch) => {
                    BoxCounters::add(&self.frames.counters.foreign_sources, batch.rejected as u64);
                    BoxCounters::add(&self.frames.counters.malformed_frames, batch.malformed as u64);
                    if batch.kernel_drops > 0 {
                        BoxCounters::add(&self.frames.counters.kernel_drops, batch.kernel_drops);
                        let now = monotonic_ns();
                        self.frames.frames_lost(now);
                        if drop_warning.due(now) {
                            tracing::warn!(
                                box_id,
                                dropped_so_far = self.socket.get_ref().kernel_drops_total(),
                                "the kernel dropped skin datagrams (the socket's receive buffer was full): \
                                 a flood on the skin network, or recv_buffer too small for the box's traffic"
                            );
                        }
                    }
                }
                Err(e) => {
                    if let Some(folded) = receive_errors.admit(monotonic_ns()) {
                        tracing::error!(box_id, "skin ingress receive failed: {e}{folded}");
                    }
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
            }
            if self.frames.queue.is_abandoned() {
                return;
            }
        }
    }
}

/// Decodes one box's frames into the queue; everything but the socket.
pub struct FrameHandler {
    pub box_id: u16,
    pub queue: RecordProducer<SkinInput>,
    pub counters: Arc<BoxCounters>,
    /// Which frames are applied and their records (shared with the replay).
    pub accept: FrameAcceptor,
    pub index: Arc<CellIndex>,
    pub noise: Arc<SharedNoise>,
    pub commander: Arc<BoxCommander>,
    /// The command sequences this box ACKed.
    pub acked: Arc<AckLog>,
    /// Rung after records that can change the skin state were queued (ends a rest at once).
    pub doorbell: Arc<Doorbell>,
    keyframe_requests: Throttle,
    mode_resends: Throttle,
    mode_warning: Throttle,
    queue_warning: Throttle,
    rejected_warning: Throttle,
    malformed_warning: Throttle,
    noise_batch: Vec<(usize, [u16; 4])>,
    /// Cells online in the box's newest STATUS.
    cells_online: Option<u16>,
    /// A snapshot is wanted (the number of cells online changed) and not asked for yet.
    snapshot_wanted: bool,
}

impl FrameHandler {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        box_id: u16,
        queue: RecordProducer<SkinInput>,
        counters: Arc<BoxCounters>,
        index: Arc<CellIndex>,
        noise: Arc<SharedNoise>,
        commander: Arc<BoxCommander>,
        acked: Arc<AckLog>,
        doorbell: Arc<Doorbell>,
    ) -> Self {
        Self {
            box_id,
            queue,
            counters,
            accept: FrameAcceptor::new(),
            index,
            noise,
            commander,
            acked,
            doorbell,
            keyframe_requests: Throttle::new(KEYFRAME_REQUEST_INTERVAL_NS),
            mode_resends: Throttle::new(MODE_RESEND_INTERVAL_NS),
            mode_warning: Throttle::new(WARNING_INTERVAL_NS),
            queue_warning: Throttle::new(WARNING_INTERVAL_NS),
            rejected_warning: Throttle::new(WARNING_INTERVAL_NS),
            malformed_warning: Throttle::new(WARNING_INTERVAL_NS),
            noise_batch: Vec::with_capacity(MAX_RECORDS),
            cells_online: None,
            snapshot_wanted: false,
        }
    }

    /// One datagram / Ethernet payload from an accepted source.
    pub fn on_frame(&mut self, bytes: &[u8], arrival_ns: u64) {
        BoxCounters::add(&self.counters.bytes, bytes.len() as u64);
        let (header, records) = match skin_protocol::decode(bytes) {
            Ok(v) => v,
            Err(e) => {
                BoxCounters::add(&self.counters.malformed_frames, 1);
                if self.malformed_warning.due(arrival_ns) {
                    tracing::warn!(
                        box_id = self.box_id,
                        bytes = bytes.len(),
                        malformed_so_far = self.counters.malformed_frames.load(Ordering::Relaxed),
                        "malformed skin frame dropped: {e}"
                    );
                }
                return;
            }
        };
        if header.box_id != self.box_id {
            // A configured source speaking for another box: not ours.
            BoxCounters::add(&self.counters.foreign_sources, 1);
            return;
        }
        let Ok(frame) = self.accept.accept(&header, records, &self.counters, arrival_ns) else {
            return; // a duplicate, out of the sequence window, or too many records: counted
        };
        if frame.frames_lost() {
            self.frames_lost(arrival_ns);
        }
        let commanded = self.commander.commanded_mode();
        let seen = self.accept.other_mode(commanded);
        if frame.restarted || seen.is_some() {
            self.box_mode_differs(arrival_ns, seen, frame.restarted);
        }
        let queued = self.take_link_records(arrival_ns, frame.late);
        let marker = SkinInput::Frame { box_id: self.box_id, arrival_ns, gaps: frame.gaps, order: frame.order };
        let items = self.accept.records().iter().filter(|r| is_queued(r)).map(|r| SkinInput::Record(*r));
        if !self.queue.push_all(queued + 1, std::iter::once(marker).chain(items)) {
            // Dropped whole (runtime::queue's policy): one frame lost.
            BoxCounters::add(&self.counters.queue_drops, 1);
            if self.queue_warning.due(arrival_ns) {
                tracing::warn!(
                    box_id = self.box_id,
                    records = queued,
                    frames_dropped_so_far = self.counters.queue_drops.load(Ordering::Relaxed),
                    "skin frame dropped: the queue to the control thread is full (the box sends more \
                     records than the control loop drains, or the loop was held up)"
                );
            }
            self.frames_lost(arrival_ns);
            return;
        }
        self.ask_snapshot_if_wanted(arrival_ns);
        self.after_queued(arrival_ns);
    }

    /// The records of the accepted frame that end here (ACKs: answers to this daemon's commands;
    /// STATUS: the box's cells online); returns how many of them go to the control thread.
    fn take_link_records(&mut self, arrival_ns: u64, late: bool) -> usize {
        // Only records the control thread uses are queued; ACKs and unknown records end here.
        let mut queued = 0usize;
        for r in self.accept.records() {
            match r {
                Record::Ack(a) if !self.commander.has_sent(a.sequence) => {
                    // Not an answer to anything sent from here: neither an acknowledgement nor a
                    // rejection.
                    BoxCounters::add(&self.counters.unsolicited_acks, 1);
                }
                Record::Ack(a) => {
                    self.acked.record(a.sequence);
                    if a.status != AckStatus::Ok && self.rejected_warning.due(arrival_ns) {
                        // The box's heartbeat counts its rejections (`rejected_commands`).
                        tracing::warn!(
                            box_id = self.box_id,
                            command = ?RecordType::from(a.command),
                            status = ?a.status,
                            "interface box rejected a command: its rate, thresholds or mode may not be what the config says"
                        );
                    }
                }
                Record::Status(_) if late => queued += 1, // a newer STATUS came before
                Record::Status(st) => {
                    queued += 1;
                    // Another number of cells online than before (or missing at the first
                    // STATUS): a cell dropped off the box's network, or came back. In event mode
                    // neither sends anything by itself, so ask for a snapshot: it leaves a
                    // dropped cell out (the skin state then zeroes it) and carries a returning
                    // one's values (a cell that comes back pressed, with the value it last sent,
                    // sends no event).
                    let changed = match self.cells_online {
                        Some(n) => st.cells_online != n,
                        None => st.health.contains(Health::CELLS_MISSING),
                    };
                    self.cells_online = Some(st.cells_online);
                    self.snapshot_wanted |= changed;
                }
                r if is_queued(r) => queued += 1,
                _ => {}
            }
        }
        queued
    }

    /// A keyframe asked for when event-mode state may have been lost, at most once per interval.
    fn ask_snapshot_if_wanted(&mut self, arrival_ns: u64) {
        if !self.snapshot_wanted {
            return;
        }
        if !self.commander.in_event_mode() {
            self.snapshot_wanted = false;
        } else if self.keyframe_requests.due(arrival_ns) {
            self.snapshot_wanted = false;
            BoxCounters::add(&self.counters.keyframe_requests, 1);
            self.commander.request_keyframe();
        }
    }

    /// After a frame was queued: unknown cells counted, the noise collection fed, and a resting
    /// control loop woken when the frame may move the skin state.
    fn after_queued(&mut self, arrival_ns: u64) {
        let collecting = self.noise.is_collecting();
        self.noise_batch.clear();
        let mut news = false;
        for r in self.accept.records() {
            // Unknown cells by the skin state's own rule, so the two counters agree.
            if let Some(cell) = SkinState::addressed_cell(r) {
                match (self.index.get(cell), r) {
                    (None, _) => BoxCounters::add(&self.counters.unknown_cells, 1),
                    (Some(i), Record::Data(s)) if collecting => {
                        self.noise_batch.push((i, [s.force[0], s.force[1], s.force[2], s.proximity]))
                    }
                    _ => {}
                }
            }
            // Heartbeats (STATUS) alone wait for the next tick; anything that may move the
            // skin state wakes a resting control loop.
            news |= matches!(r, Record::Data(_) | Record::Event(_) | Record::Keyframe(_));
        }
        if news {
            self.doorbell.ring();
        }
        if collecting && !self.noise_batch.is_empty() {
            self.noise.push_batch(arrival_ns, self.noise_batch.iter().copied());
        }
    }

    /// The box streams in another mode (`seen`) or restarted: command it again, at most once
    /// per [`MODE_RESEND_INTERVAL_NS`].
    fn box_mode_differs(&mut self, now_ns: u64, seen: Option<SkinMode>, restarted: bool) {
        let just_commanded = now_ns.saturating_sub(self.commander.commanded_ns()) < MODE_RESEND_INTERVAL_NS;
        if just_commanded || !self.commander.has_link() || !self.mode_resends.due(now_ns) {
            return;
        }
        BoxCounters::add(&self.counters.mode_resends, 1);
        self.commander.resend_mode();
        if self.mode_warning.due(now_ns) {
            let commanded = self.commander.commanded_mode();
            match seen {
                Some(seen) => tracing::warn!(
                    box_id = self.box_id,
                    ?seen,
                    ?commanded,
                    "interface box streams in another mode than commanded: SET_MODE sent again"
                ),
                None if restarted => {
                    tracing::info!(box_id = self.box_id, ?commanded, "interface box restarted: SET_MODE sent again")
                }
                None => {}
            }
        }
    }

    /// Some of this box's frames may have been lost: in event mode that is lost skin state, so
    /// ask for a keyframe (at most one request per [`KEYFRAME_REQUEST_INTERVAL_NS`]). In data
    /// mode the next samples replace what was lost.
    pub fn frames_lost(&mut self, now_ns: u64) {
        if self.commander.in_event_mode() && self.keyframe_requests.due(now_ns) {
            BoxCounters::add(&self.counters.keyframe_requests, 1);
            self.commander.request_keyframe();
        }
    }
}

/// The records the control thread uses; ACKs end in the ingress.
fn is_queued(r: &Record) -> bool {
    matches!(r, Record::Data(_) | Record::Event(_) | Record::Status(_) | Record::Keyframe(_))
}

#[cfg(test)]
mod tests {
    use std::net::UdpSocket;
    use std::time::Duration;

    use skin_protocol::{Command, Flags, FrameHeader, Mode, Status};

    use super::*;
    use crate::runtime::logging::logged;
    use crate::runtime::params::MIN_QUEUE_CAPACITY;
    use crate::runtime::queue::{RecordConsumer, record_queue};

    /// A frame handler whose box's command address is `box_rx` (to see its requests).
    fn handler(box_rx: &UdpSocket) -> (FrameHandler, RecordConsumer<SkinInput>) {
        let commander = Arc::new(crate::daemon::commands::tests::commander(box_rx));
        // The smallest queue the config accepts.
        let (producer, consumer) = record_queue::<SkinInput>(MIN_QUEUE_CAPACITY);
        let frames = FrameHandler::new(
            1,
            producer,
            Arc::new(BoxCounters::new()),
            Arc::new(CellIndex::from_ids([1, 2]).unwrap()),
            Arc::new(SharedNoise::new(&[1, 2])),
            commander.clone(),
            commander.acked.clone(),
            Arc::new(Doorbell::new()),
        );
        (frames, consumer)
    }

    /// A heartbeat frame of box 1.
    fn heartbeat(sequence: u32, flags: Flags) -> Vec<u8> {
        let header = FrameHeader { flags, box_id: 1, sequence, timestamp_ns: 0, record_count: 0 };
        let mut buf = [0u8; 256];
        let n = skin_protocol::emit_frame(&header, &[Record::Status(Status::default())], &mut buf).unwrap();
        buf[..n].to_vec()
    }

    /// The keyframe requests that reached the box.
    fn requests_received(box_rx: &UdpSocket) -> usize {
        let mut n = 0;
        let mut buf = [0u8; 1500];
        while let Ok(len) = box_rx.recv(&mut buf) {
            let (_, records) = skin_protocol::decode(&buf[..len]).unwrap();
            n += records.filter(|r| matches!(r, Record::Command(Command::RequestKeyframe { .. }))).count();
        }
        n
    }

    fn box_socket() -> UdpSocket {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        s
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn event_mode_asks_for_a_keyframe_after_a_gap_an_overflow_or_a_kernel_drop() {
        let rx = box_socket();
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Event);
        let t0 = 1_000 * MS;
        h.on_frame(&heartbeat(10, Flags::NONE), t0);
        h.on_frame(&heartbeat(11, Flags::NONE), t0 + 10 * MS);
        assert_eq!(requests_received(&rx), 0, "in order: nothing lost");
        // Frames 12 and 13 lost: the state of any cell they carried is gone.
        h.on_frame(&heartbeat(14, Flags::NONE), t0 + 200 * MS);
        assert_eq!(requests_received(&rx), 1, "a gap");
        // The box dropped records itself.
        h.on_frame(&heartbeat(15, Flags::OVERFLOW), t0 + 400 * MS);
        assert_eq!(requests_received(&rx), 1, "an overflow");
        assert_eq!(h.counters.box_overflows.load(Ordering::Relaxed), 1);
        // The kernel dropped datagrams (reported by the socket layer).
        h.frames_lost(t0 + 600 * MS);
        assert_eq!(requests_received(&rx), 1, "a kernel drop");
        // Losses closer together than the interval share one request.
        h.on_frame(&heartbeat(20, Flags::NONE), t0 + 650 * MS);
        h.on_frame(&heartbeat(22, Flags::OVERFLOW), t0 + 690 * MS);
        assert_eq!(requests_received(&rx), 0, "within 100 ms of the last request");
        h.on_frame(&heartbeat(24, Flags::NONE), t0 + 700 * MS);
        assert_eq!(requests_received(&rx), 1, "100 ms after the last request");
        assert_eq!(h.counters.keyframe_requests.load(Ordering::Relaxed), 4);
        assert_eq!(h.counters.sequence_gaps.load(Ordering::Relaxed), 2 + 4 + 1 + 1);
        assert_eq!(h.counters.box_overflows.load(Ordering::Relaxed), 2);
    }

    /// A cell that drops off the box's network in event mode sends nothing more: a STATUS with
    /// fewer cells online asks for the snapshot that leaves it out (once, and again only when
    /// the count changes again, a cell coming back included); data mode asks for nothing.
    #[test]
    fn a_change_in_cells_online_in_event_mode_asks_for_a_snapshot() {
        let status = |online: u16| {
            let health = if online < 4 { Health::CELLS_MISSING } else { Health::OK };
            vec![Record::Status(Status { health, cells_online: online, cells_known: 4, ..Default::default() })]
        };
        let rx = box_socket();
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Event);
        let t0 = 1_000 * MS;
        h.on_frame(&frame(1, Flags::NONE, &status(4)), t0);
        assert_eq!(requests_received(&rx), 0, "all cells online");
        h.on_frame(&frame(2, Flags::NONE, &status(3)), t0 + 100 * MS);
        assert_eq!(requests_received(&rx), 1, "a cell dropped off");
        h.on_frame(&frame(3, Flags::NONE, &status(3)), t0 + 120 * MS);
        assert_eq!(requests_received(&rx), 0, "the same cells missing");
        // Another cell drops off within 100 ms of the request: asked at the next frame after.
        h.on_frame(&frame(4, Flags::NONE, &status(2)), t0 + 150 * MS);
        h.on_frame(&frame(5, Flags::NONE, &status(2)), t0 + 160 * MS);
        assert_eq!(requests_received(&rx), 0, "within 100 ms of the last request");
        h.on_frame(&frame(6, Flags::NONE, &status(2)), t0 + 250 * MS);
        assert_eq!(requests_received(&rx), 1, "the wanted snapshot, once the interval passed");
        // A cell comes back: its values come with a snapshot too.
        h.on_frame(&frame(7, Flags::NONE, &status(3)), t0 + 400 * MS);
        assert_eq!(requests_received(&rx), 1, "a cell came back");
        // A box whose first STATUS already misses cells is asked too.
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Event);
        h.on_frame(&frame(1, Flags::NONE, &status(3)), t0);
        assert_eq!(requests_received(&rx), 1, "missing at the first STATUS");
        // Data mode sends every cell: nothing to ask.
        let (mut h, _queue) = handler(&rx);
        h.on_frame(&frame(1, Flags::NONE, &status(4)), t0);
        h.on_frame(&frame(2, Flags::NONE, &status(3)), t0 + 100 * MS);
        h.on_frame(&frame(3, Flags::NONE, &status(3)), t0 + 300 * MS);
        assert_eq!(requests_received(&rx), 0, "data mode");
    }

    /// A frame of box 1 with `records`.
    fn frame(sequence: u32, flags: Flags, records: &[Record]) -> Vec<u8> {
        let header = FrameHeader { flags, box_id: 1, sequence, timestamp_ns: 0, record_count: 0 };
        let mut buf = [0u8; 1500];
        let n = skin_protocol::emit_frame(&header, records, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    /// The SET_MODE commands that reached the box, in order.
    fn modes_commanded(box_rx: &UdpSocket) -> Vec<Mode> {
        let mut modes = Vec::new();
        let mut buf = [0u8; 1500];
        while let Ok(len) = box_rx.recv(&mut buf) {
            let (_, records) = skin_protocol::decode(&buf[..len]).unwrap();
            modes.extend(records.filter_map(|r| match r {
                Record::Command(Command::SetMode { mode, .. }) => Some(mode),
                _ => None,
            }));
        }
        modes
    }

    fn data(cell: u16) -> Record {
        Record::Data(skin_protocol::CellSample { cell, ..Default::default() })
    }

    fn event(cell: u16) -> Record {
        Record::Event(skin_protocol::Event { cell, ..Default::default() })
    }

    fn keyframe(cell: u16, mode: Mode) -> Record {
        let sample = skin_protocol::CellSample { cell, ..Default::default() };
        Record::Keyframe(skin_protocol::KeyframeEntry {
            snapshot: 1,
            cells_total: 2,
            mode,
            sample,
            ..Default::default()
        })
    }

    #[test]
    fn records_are_counted_by_kind() {
        let box_rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, _c) = handler(&box_rx);
        let event = |modality| Record::Event(skin_protocol::Event { cell: 1, modality, ..Default::default() });
        let records = [
            Record::Data(skin_protocol::CellSample { cell: 1, ..Default::default() }),
            Record::Data(skin_protocol::CellSample { cell: 2, ..Default::default() }),
            event(skin_protocol::Modality::Force),
            event(skin_protocol::Modality::Proximity),
            event(skin_protocol::Modality::Acceleration),
            Record::Status(Status::default()),
        ];
        h.on_frame(&frame(0, Flags::NONE, &records), 1);
        let k = h.counters.kinds();
        assert_eq!((k.data, k.force_events, k.proximity_events, k.other_events), (2, 1, 1, 1));
        assert_eq!((k.keyframes, k.heartbeats), (0, 1));
        assert_eq!(h.counters.snapshot(1).kinds, k);
    }

    #[test]
    fn a_box_streaming_in_the_other_mode_is_commanded_again() {
        let rx = box_socket();
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Event);
        // Right after the command, frames on the way still show the old mode: no resend.
        let commanded = h.commander.commanded_ns();
        h.on_frame(&frame(0, Flags::NONE, &[data(1)]), commanded + 10 * MS);
        assert_eq!(modes_commanded(&rx), [], "a mode switch in progress");
        let t0 = commanded + MODE_RESEND_INTERVAL_NS;
        // Commanded into event mode, the box still sends DATA (it booted after the daemon).
        h.on_frame(&frame(1, Flags::NONE, &[data(1), data(2)]), t0);
        assert_eq!(modes_commanded(&rx), [Mode::Event], "SET_MODE event at once");
        // Its next frames, already on the way: within 200 ms no second command.
        h.on_frame(&frame(2, Flags::NONE, &[data(1)]), t0 + 2 * MS);
        h.on_frame(&frame(3, Flags::NONE, &[data(1)]), t0 + 150 * MS);
        assert_eq!(modes_commanded(&rx), []);
        // Still DATA 200 ms later (the command was lost): commanded again.
        h.on_frame(&frame(4, Flags::NONE, &[data(2)]), t0 + 210 * MS);
        assert_eq!(modes_commanded(&rx), [Mode::Event]);
        // Now in event mode: events and heartbeats, nothing more to say.
        h.on_frame(&frame(5, Flags::NONE, &[event(1), Record::Status(Status::default())]), t0 + 500 * MS);
        h.on_frame(&frame(6, Flags::NONE, &[keyframe(1, Mode::Event)]), t0 + 800 * MS);
        assert_eq!(modes_commanded(&rx), []);
        assert_eq!(h.counters.mode_resends.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn a_box_that_restarted_or_names_the_other_mode_in_a_snapshot_is_commanded_again() {
        let rx = box_socket();
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Data);
        let t0 = h.commander.commanded_ns() + MODE_RESEND_INTERVAL_NS;
        h.on_frame(&frame(7, Flags::NONE, &[data(1)]), t0);
        assert_eq!(modes_commanded(&rx), [], "data mode as commanded");
        // EVENT records in data mode.
        h.on_frame(&frame(8, Flags::NONE, &[event(2)]), t0 + 10 * MS);
        assert_eq!(modes_commanded(&rx), [Mode::Data]);
        // A snapshot that says the cells are in event mode.
        h.on_frame(&frame(9, Flags::NONE, &[keyframe(1, Mode::Event)]), t0 + 300 * MS);
        assert_eq!(modes_commanded(&rx), [Mode::Data]);
        // The box rebooted (RESTART): it forgot every command, whatever mode it wakes in.
        h.on_frame(&frame(0, Flags::RESTART, &[Record::Status(Status::default())]), t0 + 600 * MS);
        assert_eq!(modes_commanded(&rx), [Mode::Data]);
        assert_eq!(h.counters.mode_resends.load(Ordering::Relaxed), 3);
        // Its sequence starts afresh: 1..=9 again are neither duplicates nor late, 0 no gap.
        for seq in 1..=9 {
            h.on_frame(&frame(seq, Flags::NONE, &[data(1)]), t0 + 600 * MS + u64::from(seq) * MS);
        }
        let c = &h.counters;
        let seq_counts =
            [&c.restarts, &c.duplicates, &c.reordered, &c.sequence_gaps].map(|a| a.load(Ordering::Relaxed));
        assert_eq!(seq_counts, [1, 0, 0, 0], "restarts, duplicates, reordered, gaps");
        assert_eq!(c.frames.load(Ordering::Relaxed), 13, "every frame counted");
    }

    /// SPEC.md 5: unknown record types are skipped by their length, "It does not drop the
    /// frame". 161 two-byte records of a future type plus one DATA record is a 358-byte valid v1
    /// frame; its DATA record reaches the queue.
    #[test]
    fn frame_with_many_small_unknown_records_keeps_its_good_records() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, mut queue) = handler(&rx);
        let mut records = vec![Record::Unknown { kind: 0x7E, len: 2 }; 161];
        records.push(data(1));
        let bytes = frame(0, Flags::NONE, &records);
        assert_eq!(bytes.len(), 20 + 161 * 2 + 16);
        assert!(skin_protocol::decode(&bytes).is_ok(), "the frame is valid v1");
        h.on_frame(&bytes, 1_000 * MS);
        let mut got = Vec::new();
        queue.drain(usize::MAX, |i| got.push(i));
        assert_eq!(h.counters.malformed_frames.load(Ordering::Relaxed), 0, "a valid frame counted as malformed");
        assert_eq!(h.counters.frames.load(Ordering::Relaxed), 1);
        assert_eq!(h.counters.records.load(Ordering::Relaxed), 162, "every record counted");
        assert_eq!(got.len(), 2, "the Frame marker and the DATA record: {got:?}");
        assert_eq!(got[1], SkinInput::Record(data(1)));
    }

    /// SPEC.md 5's forward-compatibility vector (flags 0x84: OVERFLOW and reserved bit 7; a
    /// record of unknown type 0x7E; an extended DATA record; an EVENT) counts one frame with
    /// unknown flags and one unknown record, the two counters the spec names, and queues the
    /// DATA and the EVENT.
    #[test]
    fn the_forward_compat_vector_counts_one_unknown_record_and_one_frame_with_unknown_flags() {
        let spec = include_str!("../../protocol/SPEC.md");
        let block = spec.split("```hex name=frame-forward-compat").nth(1).and_then(|b| b.split("```").next()).unwrap();
        let bytes: Vec<u8> = block.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap()).collect();
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, mut queue) = handler(&rx);
        h.on_frame(&bytes, 1_000 * MS);
        let s = h.counters.snapshot(1);
        assert_eq!((s.frames, s.records, s.unknown_records, s.unknown_flags), (1, 3, 1, 1), "{s:?}");
        assert_eq!((s.malformed_frames, s.box_overflows), (0, 1));
        let mut got = Vec::new();
        queue.drain(usize::MAX, |i| got.push(i));
        assert!(
            matches!(
                got[..],
                [SkinInput::Frame { .. }, SkinInput::Record(Record::Data(_)), SkinInput::Record(Record::Event(_))]
            ),
            "{got:?}"
        );
    }

    /// The box counter `unknown_cells` counts KEYFRAME records of cells not in the table as it
    /// counts DATA and EVENT records (a keyframe goes into the skin state the same way).
    #[test]
    fn keyframe_of_an_unknown_cell_is_counted_as_an_unknown_cell() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, _queue) = handler(&rx);
        h.on_frame(&frame(0, Flags::NONE, &[data(99)]), 1_000 * MS);
        assert_eq!(h.counters.unknown_cells.load(Ordering::Relaxed), 1, "DATA of cell 99");
        h.on_frame(&frame(1, Flags::NONE, &[keyframe(99, Mode::Data)]), 1_004 * MS);
        assert_eq!(h.counters.unknown_cells.load(Ordering::Relaxed), 2, "KEYFRAME of cell 99");
    }

    /// The ingress's `unknown_cells` and the skin state's count the same records: every kind of
    /// record of an unknown cell, fed to both.
    #[test]
    fn the_ingress_and_the_skin_state_count_the_same_unknown_cells() {
        use skin_protocol::Modality;
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, mut queue) = handler(&rx);
        let ev = |cell, modality| Record::Event(skin_protocol::Event { cell, modality, ..Default::default() });
        let records = [
            data(99),
            data(1),
            keyframe(98, Mode::Event),
            keyframe(2, Mode::Event),
            ev(97, Modality::Force),
            ev(96, Modality::Proximity),
            ev(95, Modality::Acceleration),
            ev(94, Modality::Temperature),
            ev(1, Modality::Proximity),
            Record::Status(Status::default()),
        ];
        h.on_frame(&frame(0, Flags::NONE, &records), 1_000 * MS);
        let cfg = crate::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/config/minimal.toml")).unwrap();
        let mut skin_params = cfg.skin().clone();
        skin_params.cells.retain(|c| c.id == 1 || c.id == 2);
        let mut skin = SkinState::new(cfg.robot(), &skin_params, &cfg.thresholds(), &cfg.gains(), SkinMode::Data);
        queue.drain(usize::MAX, |i| {
            if let SkinInput::Record(r) = i {
                skin.on_record(&r, &crate::pipeline::FrameStamp { box_id: 1, arrival_ns: 1, order: 1 });
            }
        });
        assert_eq!(skin.counters().unknown_cells, 4, "DATA, KEYFRAME, force and proximity EVENT of unknown cells");
        assert_eq!(h.counters.unknown_cells.load(Ordering::Relaxed), skin.counters().unknown_cells);
    }

    /// A frame the queue cannot take is dropped whole: nothing of it is queued, `queue_drops`
    /// counts one frame (the queue's own counter its 91 items), and in event mode the box is
    /// asked for a keyframe.
    #[test]
    fn a_frame_the_queue_cannot_take_is_dropped_whole_and_counted_as_one_frame() {
        let rx = box_socket();
        let (mut h, mut queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Event);
        let records: Vec<Record> = (0..90).map(|i| data(1 + i % 2)).collect();
        let fit = h.queue.capacity() / 91;
        for seq in 0..=fit as u32 {
            h.on_frame(&frame(seq, Flags::NONE, &records), 1_000 * MS + u64::from(seq) * 4 * MS);
        }
        assert_eq!(h.counters.queue_drops.load(Ordering::Relaxed), 1, "one frame dropped");
        assert_eq!(h.counters.frames.load(Ordering::Relaxed), fit as u64 + 1);
        assert_eq!(h.queue.counters().dropped(), 91, "its marker and its 90 records");
        assert_eq!(requests_received(&rx), 1, "event mode: a keyframe asked for");
        let mut markers = 0;
        let n = queue.drain(usize::MAX, |i| markers += usize::from(matches!(i, SkinInput::Frame { .. })));
        assert_eq!((n, markers), (fit * 91, fit), "the frames that fitted, whole");
    }

    /// A frame needs its records + 1 free slots, so the smallest queue the config accepts
    /// (`runtime.queue_capacity`, config/validate.rs) must take full frames even when it holds
    /// others: here the three frames of a 253-cell data tick (90 + 90 + 73 DATA records, SPEC.md
    /// 3.2) and the fullest frame there is (148 EVENTs in 1500 bytes), without a drain between.
    #[test]
    fn a_full_data_frame_reaches_an_empty_queue_of_a_valid_capacity() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut h, mut queue) = handler(&rx);
        assert_eq!(h.queue.capacity(), 596);
        let records = |n: u16| -> Vec<Record> { (0..n).map(|i| data(1 + i % 2)).collect() };
        let events = vec![event(1); 148];
        let frames = [records(90), records(90), records(73), events];
        for (seq, f) in frames.iter().enumerate() {
            h.on_frame(&frame(seq as u32, Flags::NONE, f), 1_000 * MS + seq as u64 * MS);
        }
        assert_eq!(h.counters.queue_drops.load(Ordering::Relaxed), 0, "frames dropped by a queue with room");
        assert_eq!(queue.drain(usize::MAX, |_| {}), 91 + 91 + 74 + 149);
    }

    #[test]
    fn throttle_lets_one_event_through_per_interval() {
        let mut t = Throttle::new(10 * MS);
        assert!(t.due(5 * MS), "the first is due at once");
        assert!(!t.due(6 * MS));
        assert!(!t.due(14 * MS));
        assert!(t.due(15 * MS), "one interval after the last");
        assert!(!t.due(24 * MS));
        assert!(t.due(40 * MS));
    }

    #[test]
    fn data_mode_does_not_ask_for_keyframes() {
        // In data mode the next samples replace whatever was lost.
        let rx = box_socket();
        let (mut h, _queue) = handler(&rx);
        h.commander.mark_mode(SkinMode::Data);
        h.on_frame(&heartbeat(1, Flags::NONE), 1_000 * MS);
        h.on_frame(&heartbeat(5, Flags::OVERFLOW), 1_200 * MS);
        h.frames_lost(1_400 * MS);
        assert_eq!(requests_received(&rx), 0);
        assert_eq!(h.counters.keyframe_requests.load(Ordering::Relaxed), 0);
        assert_eq!(h.counters.sequence_gaps.load(Ordering::Relaxed), 3);
    }

    #[test]
    fn malformed_frames_are_counted_and_logged_with_what_was_wrong_once_per_interval() {
        let box_rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (mut frames, _queue) = handler(&box_rx);
        let t0 = 1_000_000_000;
        let mut bad_magic = heartbeat(1, Flags::NONE);
        bad_magic[0] ^= 0xff;
        let log = logged(|| {
            frames.on_frame(&bad_magic, t0);
            frames.on_frame(b"short", t0 + 1_000_000);
            frames.on_frame(b"short", t0 + WARNING_INTERVAL_NS + 1);
        });
        assert_eq!(frames.counters.malformed_frames.load(Ordering::Relaxed), 3);
        let lines: Vec<&str> = log.lines().collect();
        assert_eq!(lines.len(), 2, "{log}");
        assert!(lines[0].contains("malformed skin frame dropped: not a skin frame (bad magic)"), "{log}");
        assert!(lines[0].contains("malformed_so_far=1") && lines[1].contains("malformed_so_far=3"), "{log}");
        assert!(lines[1].contains("malformed skin frame dropped: truncated frame"), "{log}");
        assert!(lines[0].contains("box_id=1") && lines[0].contains(&format!("bytes={}", bad_magic.len())), "{log}");
    }

    /// An ACK naming a COMMAND sequence the daemon never sent is unsolicited: counted, not
    /// logged as a rejection and not taken for an acknowledgement; one of a sent command is.
    #[test]
    fn an_ack_of_a_command_never_sent_is_unsolicited() {
        let box_rx = box_socket();
        let (mut frames, _queue) = handler(&box_rx);
        let sent = frames.commander.send(&[Command::RequestKeyframe { cell: skin_protocol::ALL_CELLS }]).unwrap();
        let ack = |sequence: u32| {
            Record::Ack(skin_protocol::Ack {
                sequence,
                index: 0,
                command: 0x14,
                cell: skin_protocol::ALL_CELLS,
                status: AckStatus::UnknownCell,
            })
        };
        let t0 = 1_000_000_000;
        let log = logged(|| {
            frames.on_frame(&frame(1, Flags::NONE, &[ack(sent + 5000)]), t0);
            frames.on_frame(&frame(2, Flags::NONE, &[ack(0)]), t0 + MS);
        });
        assert_eq!(frames.counters.unsolicited_acks.load(Ordering::Relaxed), 2);
        assert!(!log.contains("rejected"), "{log}");
        assert!(!frames.acked.contains(sent + 5000));
        let log = logged(|| frames.on_frame(&frame(3, Flags::NONE, &[ack(sent)]), t0 + 2 * MS));
        assert_eq!(frames.counters.unsolicited_acks.load(Ordering::Relaxed), 2);
        assert!(frames.acked.contains(sent));
        assert!(log.contains("interface box rejected a command"), "{log}");
    }
}
