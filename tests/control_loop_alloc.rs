//! A whole control-thread tick (queue drain, slots, parameter poll, requests, pipeline, command
//! and status publication) allocates nothing.

use std::sync::Arc;

use skin_protocol::{CellSample, Record};
use skind::config::{self, SkinMode};
use skind::pipeline::supervisor::{FaultReason, SupervisorState};
use skind::pipeline::{Pipeline, PipelineStatus, SkinInput};
use skind::rtde::RobotState;
use skind::runtime::alloc_guard::{self, CountingAlloc};
use skind::runtime::control_socket::{BaselineReader, BaselineSlot, Params, ParamsReader, ParamsSlot};
use skind::runtime::daemon::{ControlLoop, ControlRequest, LinkFlags, OutputCommand, TraceSample};
use skind::runtime::queue::record_queue;
use skind::runtime::rt::{LoopStats, TickContext};
use skind::runtime::slot::slot;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc::new();

#[test]
fn a_control_loop_tick_allocates_nothing() {
    let cfg = config::load("config/tomm-right-arm.toml").unwrap();
    let ids: Vec<u16> = cfg.skin.cells.iter().map(|c| c.id).collect();
    let (mut producer, consumer) = record_queue::<SkinInput>(4096);
    let (mut robot_w, robot_r) = slot::<RobotState>();
    let (command_w, mut command_r) = slot::<OutputCommand>();
    let (status_w, _status_r) = slot::<PipelineStatus>();
    let params = Arc::new(ParamsSlot::new(Params { thresholds: cfg.thresholds, gains: cfg.gains }));
    let rows: Vec<[f64; 4]> = cfg.skin.cells.iter().map(|c| c.baseline).collect();
    let baselines = Arc::new(BaselineSlot::new(&ids, &rows));
    let (req_tx, req_rx) = crossbeam_channel::bounded(8);
    let link = Arc::new(LinkFlags::default());
    link.connected.store(true, std::sync::atomic::Ordering::Relaxed);
    let (trace_tx, mut trace_rx) = record_queue::<TraceSample>(1 << 12);
    let mut lp = ControlLoop::new(
        Pipeline::new(&cfg, SkinMode::Data, false),
        vec![consumer],
        robot_r,
        command_w,
        status_w,
        ParamsReader::new(params.clone()),
        BaselineReader::new(baselines),
        req_rx,
        link,
        Arc::new(LoopStats::new()),
        Some(trace_tx),
    );
    let state = RobotState {
        actual_q: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0],
        safety_mode: 1,
        runtime_state: 2,
        ..RobotState::default()
    };
    let mut now = 1_000_000_000u64;
    for k in 0..2000u64 {
        now += 2_000_000;
        // A data-mode frame of 253 cells per 4 ms, some of them pressed in the middle.
        if k % 2 == 0 {
            producer.push(SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0 });
            for &id in &ids {
                let f = if (500..1500).contains(&k) && id % 17 == 0 { 200 } else { 4 };
                producer.push(SkinInput::Record(Record::Data(CellSample {
                    cell: id,
                    force: [f; 3],
                    ..Default::default()
                })));
            }
        }
        robot_w.write(state, now);
        if k == 1000 {
            let mut p = params.load().1;
            p.thresholds.f_z_th = 0.3;
            params.publish(p);
            req_tx.send(ControlRequest::SetMode(SkinMode::Event)).unwrap();
        }
        let ctx =
            TickContext { now_ns: now, deadline_ns: now, tick_index: k, missed: 0, period_ns: 2_000_000, woken: false };
        if k < 10 {
            lp.step(ctx); // warm-up (first-use paths)
        } else {
            alloc_guard::assert_no_alloc(|| lp.step(ctx));
        }
        trace_rx.drain(usize::MAX, |_| {});
    }
    let cmd = command_r.read().unwrap().value;
    assert!(cmd.qd.iter().all(|v| v.is_finite()));
}

/// `skinctl recover` while the fault's cause is still there (the socket handler forwards it
/// whenever the state is Faulted): the refusal is a typed error on the SCHED_FIFO control thread,
/// never a formatted string.
#[test]
fn a_refused_recovery_allocates_nothing_on_the_control_thread() {
    let cfg = config::load("config/minimal.toml").unwrap();
    let ids: Vec<u16> = cfg.skin.cells.iter().map(|c| c.id).collect();
    let rows: Vec<[f64; 4]> = cfg.skin.cells.iter().map(|c| c.baseline).collect();
    let (mut producer, consumer) = record_queue::<SkinInput>(256);
    let (mut robot_w, robot_r) = slot::<RobotState>();
    let (command_w, _command_r) = slot::<OutputCommand>();
    let (status_w, mut status_r) = slot::<PipelineStatus>();
    let (req_tx, req_rx) = crossbeam_channel::bounded(8);
    let link = Arc::new(LinkFlags::default());
    link.connected.store(true, std::sync::atomic::Ordering::Relaxed);
    let mut lp = ControlLoop::new(
        Pipeline::new(&cfg, SkinMode::Data, false),
        vec![consumer],
        robot_r,
        command_w,
        status_w,
        ParamsReader::new(Arc::new(ParamsSlot::new(Params { thresholds: cfg.thresholds, gains: cfg.gains }))),
        BaselineReader::new(Arc::new(BaselineSlot::new(&ids, &rows))),
        req_rx,
        link,
        Arc::new(LoopStats::new()),
        None,
    );
    let mut state = RobotState {
        actual_q: [0.0, -1.2, 1.4, -1.8, -1.57, 0.0],
        safety_mode: 1,
        runtime_state: 2,
        ..RobotState::default()
    };
    let mut now = 1_000_000_000u64;
    for k in 0..200u64 {
        now += 2_000_000;
        producer.push(SkinInput::Frame { box_id: 1, arrival_ns: now, gaps: 0 });
        for &id in &ids {
            producer.push(SkinInput::Record(Record::Data(CellSample {
                cell: id,
                force: [4; 3],
                ..Default::default()
            })));
        }
        if k == 50 {
            state.safety_mode = 3; // protective stop: the cause stays
        }
        robot_w.write(state, now);
        if k == 150 {
            req_tx.send(ControlRequest::Recover).unwrap();
        }
        let ctx =
            TickContext { now_ns: now, deadline_ns: now, tick_index: k, missed: 0, period_ns: 2_000_000, woken: false };
        if k < 10 {
            lp.step(ctx);
        } else {
            alloc_guard::assert_no_alloc(|| lp.step(ctx));
        }
    }
    let st = status_r.read().unwrap().value;
    assert_eq!(st.state, SupervisorState::Faulted(FaultReason::SafetyModeNotNormal), "the recovery was refused");
}
