//! A whole control-thread tick (queue drain, slots, parameter poll, requests, pipeline, command
//! and status publication) allocates nothing.

use std::sync::Arc;

use crossbeam_channel::Sender;
use skin_protocol::{CellSample, Record};
use skind::config::{self, Config};
use skind::control_socket::{BaselineReader, BaselineSlot, Params, ParamsReader, ParamsSlot};
use skind::daemon::{ControlLoop, ControlRequest, LinkFlags, OutputCommand, TraceSample};
use skind::pipeline::supervisor::{FaultReason, SupervisorState};
use skind::pipeline::{Pipeline, PipelineStatus, SkinInput};
use skind::rtde::RobotState;
use skind::runtime::queue::{RecordConsumer, RecordProducer, record_queue};
use skind::runtime::rt::{LoopStats, TickContext};
use skind::runtime::slot::{SlotReader, SlotWriter, slot};
use skind::skin::SkinMode;

use crate::support::alloc_guard;

/// A control loop on `cfg` in data mode with the daemon's hand-overs, and their other ends.
struct Rig {
    lp: ControlLoop,
    ids: Vec<u16>,
    skin: RecordProducer<SkinInput>,
    robot: SlotWriter<RobotState>,
    command: SlotReader<OutputCommand>,
    status: SlotReader<PipelineStatus>,
    params: Arc<ParamsSlot>,
    requests: Sender<ControlRequest>,
    trace: Option<RecordConsumer<TraceSample>>,
}

impl Rig {
    fn new(cfg: &Config, queue: usize, trace: bool) -> Self {
        Self::in_mode(cfg, queue, trace, SkinMode::Data)
    }

    fn in_mode(cfg: &Config, queue: usize, trace: bool, mode: SkinMode) -> Self {
        let ids: Vec<u16> = cfg.skin().cells.iter().map(|c| c.id).collect();
        let rows: Vec<[f64; 4]> = cfg.skin().cells.iter().map(|c| c.baseline).collect();
        let (skin, consumer) = record_queue::<SkinInput>(queue);
        let (robot, robot_r) = slot::<RobotState>();
        let (command_w, command) = slot::<OutputCommand>();
        let (status_w, status) = slot::<PipelineStatus>();
        let params = Arc::new(ParamsSlot::new(Params { thresholds: cfg.thresholds(), gains: cfg.gains() }));
        let (requests, req_rx) = crossbeam_channel::bounded(8);
        let link = Arc::new(LinkFlags::default());
        link.connected.store(true, std::sync::atomic::Ordering::Relaxed);
        // skind's program plays (the link confirms it by its counter echo).
        link.playing.store(true, std::sync::atomic::Ordering::Relaxed);
        let (trace_tx, trace) = if trace {
            let (p, c) = record_queue::<TraceSample>(1 << 12);
            (Some(p), Some(c))
        } else {
            (None, None)
        };
        let lp = ControlLoop::new(
            Pipeline::new(&cfg.pipeline(), mode, false),
            vec![consumer],
            robot_r,
            command_w,
            status_w,
            ParamsReader::new(params.clone()),
            BaselineReader::new(Arc::new(BaselineSlot::new(&ids, &rows))),
            req_rx,
            link,
            Arc::new(LoopStats::new()),
            trace_tx,
        );
        Self { lp, ids, skin, robot, command, status, params, requests, trace }
    }

    /// One data-mode frame: every cell with force `f(id)` on its three channels.
    fn frame(&mut self, now_ns: u64, f: impl Fn(u16) -> u16) {
        self.skin.push(SkinInput::Frame { box_id: 1, arrival_ns: now_ns, gaps: 0, order: now_ns });
        for &id in &self.ids {
            let force = [f(id); 3];
            self.skin.push(SkinInput::Record(Record::Data(CellSample { cell: id, force, ..Default::default() })));
        }
    }

    /// Tick `k` at `now_ns`: the first ten warm up (first-use paths), every later one must not
    /// allocate.
    fn tick(&mut self, k: u64, now_ns: u64) {
        let ctx =
            TickContext { now_ns, deadline_ns: now_ns, tick_index: k, missed: 0, period_ns: 2_000_000, woken: false };
        if k < 10 {
            self.lp.step(ctx);
        } else {
            alloc_guard::assert_no_alloc(|| self.lp.step(ctx));
        }
        if let Some(t) = self.trace.as_mut() {
            t.drain(usize::MAX, |_| {});
        }
    }
}

fn arm_state() -> RobotState {
    RobotState {
        actual_q: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0],
        safety_mode: 1,
        runtime_state: 2,
        ..RobotState::default()
    }
}

#[test]
fn a_control_loop_tick_allocates_nothing() {
    let cfg = config::load("config/tomm-right-arm.toml").unwrap();
    let mut rig = Rig::new(&cfg, 4096, true);
    let mut now = 1_000_000_000u64;
    for k in 0..2000u64 {
        now += 2_000_000;
        // A data-mode frame of 253 cells per 4 ms, some of them pressed in the middle.
        if k % 2 == 0 {
            rig.frame(now, |id| if (500..1500).contains(&k) && id % 17 == 0 { 200 } else { 4 });
        }
        rig.robot.write(arm_state(), now);
        if k == 1000 {
            let mut p = rig.params.load().1;
            p.thresholds.f_z_th = 0.3;
            rig.params.publish(p);
            rig.requests.send(ControlRequest::SetMode(SkinMode::Event)).unwrap();
        }
        rig.tick(k, now);
    }
    let cmd = rig.command.read().unwrap().value;
    assert!(cmd.qd.iter().all(|v| v.is_finite()));
}

/// `skinctl recover` while the fault's cause is still there (the socket handler forwards it
/// whenever the state is Faulted): the refusal is a typed error on the SCHED_FIFO control thread,
/// never a formatted string.
#[test]
fn a_refused_recovery_allocates_nothing_on_the_control_thread() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let mut rig = Rig::new(&cfg, 256, false);
    let mut state = arm_state();
    let mut now = 1_000_000_000u64;
    for k in 0..200u64 {
        now += 2_000_000;
        rig.frame(now, |_| 4);
        if k == 50 {
            state.safety_mode = 3; // protective stop: the cause stays
        }
        rig.robot.write(state, now);
        if k == 150 {
            rig.requests.send(ControlRequest::Recover).unwrap();
        }
        rig.tick(k, now);
    }
    let st = rig.status.read().unwrap().value;
    assert_eq!(st.state, SupervisorState::Faulted(FaultReason::SafetyModeNotNormal), "the recovery was refused");
}

/// The event-mode paths of the tick (from the review's scratch test): EVENT, KEYFRAME and STATUS
/// records, rest ticks, woken ticks, a safety fault and its automatic recovery to Active, a
/// preset switch and a parameter publish while touched, and the controlled stop to its end. After
/// the warm-up (first-use paths, the first keyframe) no tick allocates.
#[test]
fn event_mode_rest_wake_fault_recovery_and_stop_allocate_nothing() {
    use skin_protocol::{Event, KeyframeEntry, Modality, Status};
    use skind::control::behaviour::Preset;
    use skind::runtime::doorbell::TaskBell;
    use skind::runtime::rt::LoopControl;

    assert!(alloc_guard::is_installed(), "the counting allocator counts");
    let cfg = config::load("config/tomm-right-arm.toml").unwrap();
    let Rig { mut lp, ids, mut skin, mut robot, mut command, mut status, params, requests, .. } =
        Rig::in_mode(&cfg, 8192, false, SkinMode::Event);
    lp.link_bell = Some(Arc::new(TaskBell::new().unwrap()));
    lp.status_bell = Some(Arc::new(TaskBell::new().unwrap()));
    lp.rest_periods = 100;
    let touched: Vec<u16> = ids.iter().copied().filter(|i| i % 17 == 0).collect();
    let keyframe = |skin: &mut RecordProducer<SkinInput>| {
        for &cell in &ids {
            let sample = CellSample { cell, force: [4; 3], ..Default::default() };
            skin.push(SkinInput::Record(Record::Keyframe(KeyframeEntry { sample, ..Default::default() })));
        }
    };
    let mut state = arm_state();
    let mut now = 1_000_000_000u64;
    let (mut rests, mut woken, mut stopped) = (0, 0, false);
    // The supervisor's states, in the order they came.
    let mut seen = Vec::new();
    for k in 0..6000u64 {
        now += 2_000_000;
        // A frame marker every tick, a heartbeat every 100 ms.
        skin.push(SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0, order: now });
        if k % 50 == 0 {
            skin.push(SkinInput::Record(Record::Status(Status::default())));
        }
        // The snapshot at the start, and again after the fault (as after a KEYFRAME request).
        if k == 20 || k == 2700 {
            keyframe(&mut skin);
        }
        // Touches by events in 1500..2000 and 3500..3600, released at their end.
        if (1500..2000).contains(&k) || (3500..3600).contains(&k) {
            for &cell in &touched {
                for channel in 0..3u8 {
                    let e = Event { cell, modality: Modality::Force, channel, value: 300, ..Default::default() };
                    skin.push(SkinInput::Record(Record::Event(e)));
                }
                let e = Event { cell, modality: Modality::Proximity, channel: 0, value: 9000, ..Default::default() };
                skin.push(SkinInput::Record(Record::Event(e)));
            }
        }
        if k == 2000 || k == 3600 {
            for &cell in &touched {
                for channel in 0..3u8 {
                    let e = Event { cell, modality: Modality::Force, channel, value: 4, ..Default::default() };
                    skin.push(SkinInput::Record(Record::Event(e)));
                }
            }
        }
        // A protective stop and its end: Faulted, then Recovering, then Active again.
        if k == 2500 {
            state.safety_mode = 3;
        }
        if k == 2600 {
            state.safety_mode = 1;
        }
        // While touched: new parameters and another preset.
        if k == 3550 {
            let mut p = params.load().1;
            p.thresholds.f_z_th *= 1.5;
            params.publish(p);
            requests.send(ControlRequest::SetPreset(Preset::ALL[1])).unwrap();
        }
        if k == 5000 {
            requests.send(ControlRequest::Stop).unwrap();
        }
        robot.write(state, now);
        // Some ticks come early, woken from a rest by the doorbell.
        let ctx = TickContext {
            now_ns: now,
            deadline_ns: now,
            tick_index: k,
            missed: 0,
            period_ns: 2_000_000,
            woken: k % 7 == 0,
        };
        let (control, counts) = alloc_guard::count_allocations(|| lp.step(ctx));
        let st = status.read().unwrap().value;
        assert!(
            k <= 30 || counts.is_zero(),
            "tick {k} ({:?}, resting {}, stopping {}) allocated {counts:?}",
            st.state,
            st.resting,
            st.stopping
        );
        if seen.last() != Some(&st.state) {
            seen.push(st.state);
        }
        rests += u64::from(matches!(control, LoopControl::Rest(_)));
        woken += u64::from(ctx.woken);
        if control == LoopControl::Stop {
            stopped = true;
            break;
        }
    }
    let st = status.read().unwrap().value;
    println!("states {seen:?}, rest ticks {rests}, woken {woken}, faults {:?}", st.faults);
    assert!(stopped, "the controlled stop ended the loop");
    assert!(st.stopped || st.stopping, "{st:?}");
    assert!(rests > 100, "rest ticks: {rests}");
    // Active, faulted by the protective stop, recovering on its own, and Active again.
    let fault = SupervisorState::Faulted(FaultReason::SafetyModeNotNormal);
    let at = |s: SupervisorState, from: usize| seen[from..].iter().position(|x| *x == s).map(|i| i + from);
    let active = at(SupervisorState::Active, 0).expect("Active");
    let faulted = at(fault, active).expect("faulted after Active");
    let recovering = at(SupervisorState::Recovering, faulted).expect("recovering after the fault");
    at(SupervisorState::Active, recovering).unwrap_or_else(|| panic!("not Active again: {seen:?}"));
    assert_eq!(st.preset, Preset::ALL[1], "the preset switch took");
    assert!(command.read().unwrap().value.qd.iter().all(|v| v.is_finite()));
}
