//! End to end over loopback, in-process: ur-sim (port 0) <-RTDE-> skind <-UDP- skin-sim's
//! real-time runner, for paper-push (and multi-contact, whose pushes are firm enough for force
//! events) in data mode and in event mode. Asserts counts and trajectories with generous
//! tolerances (docs/replay.md), never speed: a loaded 2-core VM only makes the trajectories
//! noisier.

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use skind::config::{Config, load};
use skind::daemon::{Daemon, Options, RunSummary, TraceSample};
use skind::pipeline::supervisor::FaultReason;
use skind::skin::SkinMode;
use skind_tools::sim::generate::cell_pose;
use skind_tools::sim::skinsim::runner::{RunOptions, RunReport, SharedQ, run_realtime};
use skind_tools::sim::skinsim::scenario::{CellFault, FaultKind};
use skind_tools::sim::skinsim::transport::Transport;
use skind_tools::sim::skinsim::{Scenario, SimOptions, SimStats, SkinSim, rtde_q};
use skind_tools::sim::ursim::{Flavour, SimConfig, SimEvent, UrSim};

/// A scenario and how much of it to run.
#[derive(Clone, Copy)]
struct Scene {
    file: &'static str,
    seconds: f64,
}

/// Paper-push through phase V (contact and withdrawal); phase VI is only heartbeats.
const PAPER_PUSH: Scene = Scene { file: "paper-push.toml", seconds: 9.6 };
/// Two pushes at once, each firmer than the arm can evade: force events as well as proximity.
const MULTI_CONTACT: Scene = Scene { file: "multi-contact.toml", seconds: 7.0 };

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

struct Run {
    summary: RunSummary,
    report: RunReport,
    sim: SimStats,
    active_seen_before_push: bool,
    /// ur-sim: input packages in mode hold, and watchdog stops of the robot program.
    hold_packages: u64,
    watchdog_stops: Vec<SimEvent>,
    /// RTDE streams the daemon lost (each new session begins with one neutral Hold command).
    stream_losses: u64,
}

fn run(mode: SkinMode, scene: Scene) -> (Config, Run) {
    run_with_faults(mode, scene, &[])
}

/// [`run`] with skin-sim's cell faults added to the scenario.
fn run_with_faults(mode: SkinMode, scene: Scene, faults: &[CellFault]) -> (Config, Run) {
    let mut config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    let mut scenario =
        Scenario::load(format!("{}/../config/scenarios/{}", env!("CARGO_MANIFEST_DIR"), scene.file)).expect("scenario");
    scenario.faults.extend_from_slice(faults);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let out = rt.block_on(async {
        let mut sc = SimConfig::loopback(Flavour::ESeries);
        sc.initial_q = scenario.q_at(0.0);
        let ur = UrSim::start(sc).await.expect("ur-sim");
        config = config
            .with_edits(|f| {
                f.rtde.port = ur.rtde_addr().port();
                f.rtde.script_port = ur.primary_addr().unwrap().port();
                f.rtde.dashboard_port = ur.dashboard_addr().unwrap().port();
            })
            .expect("a valid edit");
        // Generous supervisor time-outs: on a loaded 2-core VM a debug build's threads can stall
        // for 100 ms, and this test is about the response, not the fault timing (the supervisor's
        // own tests cover that).
        config = config
            .with_edits(|f| {
                f.runtime.skin_silence_ms = 1000;
                f.runtime.heartbeat_timeout_ms = 2000;
                f.rtde.stale_after_ms = 500;
            })
            .expect("a valid edit");
        let listen = format!("127.0.0.1:{}", free_port());
        config = config
            .with_edits(|f| {
                f.skin.boxes[0].listen = Some(listen.clone());
                f.skin.boxes[0].command = Some(format!("127.0.0.1:{}", free_port()));
            })
            .expect("a valid edit");
        // The box's sockets exist before the daemon starts, so its SET_MODE finds the box.
        let mut transport =
            Transport::udp(&config.skin().boxes, Some(listen.parse().unwrap())).expect("skin-sim sockets");
        let opts = Options { mode: Some(mode), trace: true, ..Options::default() };
        let mut daemon = Daemon::start(&config, &opts).await.expect("daemon");
        assert_eq!(daemon.listen[0].map(|a| a.to_string()), Some(listen));

        // skin-sim with live q from ur-sim, as `skin-sim --rtde` runs it.
        let stop = Arc::new(AtomicBool::new(false));
        let q: SharedQ = Arc::new(Mutex::new(None));
        let observer = rtde_q::spawn(ur.rtde_addr(), 500.0, q.clone(), stop.clone(), Arc::default());
        let sim_cfg = config.clone();
        let sim_stop = stop.clone();
        let skin = std::thread::spawn(move || {
            while q.lock().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(5));
            }
            let mut sim = SkinSim::new(&sim_cfg, scenario, SimOptions::default()).expect("skin-sim");
            let ro =
                RunOptions { duration: Some(Duration::from_secs_f64(scene.seconds)), tick_ns: None, live_q: Some(q) };
            let report = run_realtime(&mut sim, &mut transport, &ro, &AtomicBool::new(false));
            sim_stop.store(true, Ordering::Relaxed);
            (report, sim.stats())
        });
        // Active well before the push (phase III starts at 4.1 s of the scenario).
        let mut active_seen = false;
        let mut trace: Vec<TraceSample> = Vec::new();
        for _ in 0..350 {
            tokio::time::sleep(Duration::from_millis(10)).await;
            active_seen |= daemon.is_ready();
            daemon.drain_trace(&mut trace);
        }
        while !skin.is_finished() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            daemon.drain_trace(&mut trace);
        }
        let (report, sim) = skin.join().unwrap();
        let _ = observer.join();
        // Everything sent is on the loopback socket by now; let the ingress drain it.
        tokio::time::sleep(Duration::from_millis(200)).await;
        daemon.drain_trace(&mut trace);
        let stream_losses = daemon.shared.link.stream_losses.load(Ordering::Relaxed);
        let mut summary = daemon.stop(Duration::from_secs(3)).await;
        trace.append(&mut summary.trace);
        summary.trace = trace;
        let hold_packages = ur.with_controller(|c| c.hold_packages);
        let watchdog_stops: Vec<SimEvent> = ur
            .events()
            .into_iter()
            .filter(|e| matches!(e, SimEvent::WatchdogStop { .. } | SimEvent::RunWatchdogStop { .. }))
            .collect();
        drop(ur);
        Run { summary, report, sim, active_seen_before_push: active_seen, hold_packages, watchdog_stops, stream_losses }
    });
    (config, out)
}

/// Touched cell (largest F_z over the run), peak |qd_cmd|, that cell's displacement along its
/// initial outward normal at the end [m] (negative: away from the object) and the commanded
/// joint travel sum_ticks sum_joints |qd_cmd| dt [rad].
fn response(config: &Config, trace: &[TraceSample]) -> (usize, f64, f64, f64) {
    let (cell, _) = trace.iter().fold((0, 0.0), |b, s| if s.fz_max > b.1 { (s.fz_cell, s.fz_max) } else { b });
    let valid: Vec<&TraceSample> = trace.iter().filter(|s| s.q.iter().all(|v| v.is_finite())).collect();
    let (p0, n0) = cell_pose(config.robot(), config.skin(), cell, &valid.first().expect("robot state").q);
    let (p1, _) = cell_pose(config.robot(), config.skin(), cell, &valid.last().unwrap().q);
    let peak = trace.iter().flat_map(|s| s.qd_cmd.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    (cell, peak, (p1 - p0).dot(&n0), travel(trace))
}

/// The commanded joint travel sum_ticks sum_joints |qd_cmd| dt [rad].
fn travel(trace: &[TraceSample]) -> f64 {
    trace.iter().flat_map(|s| s.qd_cmd.iter()).map(|v| v.abs() * 0.002).sum()
}

fn check_nothing_lost(name: &str, r: &Run) {
    let b = r.summary.boxes[0];
    assert_eq!(r.report.send_errors, 0, "{name}: skin-sim send errors");
    assert_eq!(b.frames, r.report.frames_sent, "{name}: frames received vs sent");
    let s = r.sim;
    let records = s.data_records + s.event_records + s.keyframe_records + s.status_records + s.ack_records;
    assert_eq!(b.records, records, "{name}: records received vs sent");
    // By kind, as the simulator counted them (ACKs are not counted by kind).
    let k = b.kinds;
    assert_eq!(k.data, s.data_records, "{name}: {k:?}");
    assert_eq!(k.force_events + k.proximity_events + k.other_events, s.event_records, "{name}: {k:?}");
    assert_eq!((k.keyframes, k.heartbeats), (s.keyframe_records, s.status_records), "{name}: {k:?}");
    // The boxes were asked for force and proximity events only (the event mask).
    assert_eq!(k.other_events, 0, "{name}: {k:?}");
    assert_eq!((b.malformed_frames, b.queue_drops, b.sequence_gaps, b.foreign_sources), (0, 0, 0, 0), "{name}: {b:?}");
    assert_eq!(b.unknown_cells, 0, "{name}");
    let p = r.summary.pipeline.expect("pipeline status");
    assert_eq!(p.frames, b.frames - b.duplicates, "{name}: frames reaching the pipeline");
}

/// No fault from the first to the last contact tick, and no watchdog stop of the robot program.
/// A fault during the contact (a debug build on the loaded VM overruns or stalls now and then, in
/// either mode) stops the arm while the object pushes on; the reaction after the recovery then
/// answers a larger force, so such a run's response is not comparable with the other mode's. A
/// stall of the whole machine longer than the run watchdog's 50 ms ends the robot program, as it
/// should: such a run is tried again too, and a watchdog stop in every try fails the test.
fn undisturbed(r: &Run) -> bool {
    if !r.watchdog_stops.is_empty() {
        return false;
    }
    let t = &r.summary.trace;
    let first = t.iter().position(|s| s.active_cells > 0);
    let last = t.iter().rposition(|s| s.active_cells > 0);
    match (first, last) {
        (Some(a), Some(b)) => t[a..=b].iter().all(|s| s.is_active()),
        _ => false,
    }
}

/// The faults of a run by reason, for the messages.
fn faults(r: &Run) -> Vec<(String, u64)> {
    r.summary.pipeline.map_or_else(Vec::new, |p| p.faults.counts().map(|(f, n)| (f.to_string(), n)).collect())
}

/// A run whose contact was undisturbed, at the third try at the latest (then whatever it was:
/// the comparisons below fail and say why). Each disturbed try is reported with its faults.
fn comparable_run(mode: SkinMode, scene: Scene) -> (Config, Run) {
    // One run at a time, and no other real-time test meanwhile: two daemons with their control
    // threads on the same core (the config's `runtime.core`, SCHED_FIFO where permitted) would
    // disturb each other's response.
    let _turn = crate::support::whole_machine();
    let mut attempt = 1;
    loop {
        let (config, r) = run(mode, scene);
        if undisturbed(&r) || attempt == 3 {
            return (config, r);
        }
        eprintln!(
            "{mode:?}: try {attempt} disturbed (faults {:?}, robot-program watchdog stops {:?}); running it again",
            faults(&r),
            r.watchdog_stops
        );
        attempt += 1;
    }
}

#[test]
fn paper_push_in_data_and_event_mode_over_loopback() {
    let (config, data) = comparable_run(SkinMode::Data, PAPER_PUSH);
    let (_, event) = comparable_run(SkinMode::Event, PAPER_PUSH);
    for (name, r, mode) in [("data", &data, SkinMode::Data), ("event", &event, SkinMode::Event)] {
        assert!(r.active_seen_before_push, "{name}: the daemon was not Active within 3.5 s");
        check_nothing_lost(name, r);
        let p = r.summary.pipeline.unwrap();
        assert_eq!(p.mode, mode);
        match mode {
            // The box was commanded into event mode: events and keyframes, no data after that.
            SkinMode::Event => assert!(r.sim.event_records > 0 && r.sim.keyframe_records > 0, "{name}: {:?}", r.sim),
            SkinMode::Data => assert_eq!(r.sim.event_records, 0, "{name}"),
        }
        // Event mode rests before the push and after it, and the skin's events woke it; data mode
        // never rests.
        let l = r.summary.loop_stats;
        match mode {
            SkinMode::Event => assert!(p.rests >= 2 && l.rest_sleeps > 0 && l.woken > 0, "{name}: {p:?} {l:?}"),
            SkinMode::Data => assert!(p.rests == 0 && l.rest_sleeps == 0, "{name}: {p:?} {l:?}"),
        }
        // Resting, the robot program was told to hold; and neither of its watchdogs fired.
        match mode {
            SkinMode::Event => assert!(r.hold_packages > 0, "{name}: the program never held"),
            // Data mode never rests; a new RTDE session's first package is a neutral Hold (the
            // controller keeps the last session's registers), counted when the program still ran.
            SkinMode::Data => assert!(
                r.hold_packages <= r.stream_losses,
                "{name}: {} hold packages, {} RTDE sessions after the first",
                r.hold_packages,
                r.stream_losses
            ),
        }
        assert!(
            r.watchdog_stops.is_empty(),
            "{name}: a watchdog of the robot program fired: {:?}; faults {:?}",
            r.watchdog_stops,
            faults(r)
        );
        assert!(r.summary.trace.iter().any(|s| s.active_cells > 0), "{name}: no active cell");
        // The contact ends: the last second of the trace has no active cell (by time: a resting
        // event-mode loop ticks every rest_period_ms).
        let end = r.summary.trace.last().map_or(0, |s| s.t_ns);
        let last_second = r.summary.trace.iter().filter(|s| s.t_ns + 1_000_000_000 > end);
        assert!(last_second.clone().count() > 5, "{name}: ticks in the last second");
        assert!(last_second.clone().all(|s| s.active_cells == 0), "{name}: contact did not end");
    }
    for (name, r) in [("data", &data), ("event", &event)] {
        let t = &r.summary.trace;
        let act = t.iter().filter(|s| s.is_active()).count();
        let cells = t.iter().filter(|s| s.active_cells > 0).count();
        let tau = t.iter().flat_map(|s| s.tau_skin.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
        eprintln!(
            "{name}: ticks {} active-state {act} contact-ticks {cells} max|tau| {tau:.3} {:?}, faults {:?}",
            t.len(),
            r.summary.pipeline.map(|p| (p.state, p.problem)),
            faults(r)
        );
    }
    let (cd, pd, dd, td) = response(&config, &data.summary.trace);
    let (ce, pe, de, te) = response(&config, &event.summary.trace);
    eprintln!(
        "e2e fig7 (data/event): cell {cd}/{ce}, peak |qd| {pd:.4}/{pe:.4} rad/s, displacement {dd:.4}/{de:.4} m, travel {td:.4}/{te:.4} rad"
    );
    assert_eq!(cd, ce, "both modes find the same touched cell");
    // Moving away: the touched cell went against its outward normal (the push's direction).
    assert!(dd < -0.01 && de < -0.01, "displacement along the normal: data {dd} m, event {de} m");
    // Fig. 7: the same response (of runs without a fault during the contact: comparable_run).
    // The integrated quantities (the cell's displacement, the joint travel) agree within 30 %; the peak |qd| is one tick's value, which real-time jitter on a
    // loaded VM moves (a late robot state, a fault ramp), so it only has to agree within a
    // factor of 2.5. The virtual-time comparison in tests/replay_closed_loop.rs is tighter.
    assert!((dd - de).abs() <= 0.3 * dd.abs(), "displacement data {dd} vs event {de}");
    assert!(td > 0.005 && (td - te).abs() <= 0.3 * td, "joint travel data {td} vs event {te}");
    if undisturbed(&data) && undisturbed(&event) {
        assert!(pd > 0.02 && pe > 0.02 && pd.max(pe) <= 2.5 * pd.min(pe), "peak |qd| data {pd} vs event {pe}");
    } else {
        eprintln!("a fault during the contact: the peak |qd| comparison is skipped (data {pd}, event {pe})");
        assert!(pd > 0.02 && pe > 0.02, "peak |qd| data {pd} vs event {pe}");
    }
}

/// The joint displacement from the first to the last valid robot state [rad].
fn joint_displacement(trace: &[TraceSample]) -> [f64; 6] {
    let mut valid = trace.iter().filter(|s| s.q.iter().all(|v| v.is_finite()));
    let first = valid.next().expect("robot state").q;
    let last = valid.next_back().map_or(first, |s| s.q);
    std::array::from_fn(|j| last[j] - first[j])
}

/// Fig. 7 with force events: multi-contact pushes harder than the arm evades (paper-push's
/// contact is proximity only at 253 cells: the arm leaves before the cells are pressed by more
/// than `event_delta_force`), so in event mode the force path of Alg. 5 is in the loop too.
#[test]
fn multi_contact_with_force_events_in_data_and_event_mode_over_loopback() {
    let (_, data) = comparable_run(SkinMode::Data, MULTI_CONTACT);
    let (_, event) = comparable_run(SkinMode::Event, MULTI_CONTACT);
    for (name, r) in [("data", &data), ("event", &event)] {
        check_nothing_lost(name, r);
        assert!(r.summary.trace.iter().any(|s| s.active_cells > 1), "{name}: fewer than two active cells");
    }
    let k = event.summary.boxes[0].kinds;
    assert!(k.force_events > 0 && k.proximity_events > 0, "event mode: {k:?}");
    assert_eq!(data.summary.boxes[0].kinds.force_events, 0, "data mode sends samples, no events");

    let peak_fz = |r: &Run| {
        r.summary.trace.iter().fold((0, 0.0f64), |b, s| if s.fz_max > b.1 { (s.fz_cell, s.fz_max) } else { b })
    };
    let (cd, fd) = peak_fz(&data);
    let (ce, fe) = peak_fz(&event);
    let (td, te) = (travel(&data.summary.trace), travel(&event.summary.trace));
    let (dqd, dqe) = (joint_displacement(&data.summary.trace), joint_displacement(&event.summary.trace));
    let norm = |v: [f64; 6]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let diff = norm(std::array::from_fn(|j| dqd[j] - dqe[j]));
    eprintln!(
        "e2e multi-contact (data/event): cell {cd}/{ce}, peak F_z {fd:.2}/{fe:.2} N, travel {td:.4}/{te:.4} rad, \
         |dq| {:.4}/{:.4} rad, |dq_data - dq_event| {diff:.4} rad, faults {:?}/{:?}",
        norm(dqd),
        norm(dqe),
        faults(&data),
        faults(&event)
    );
    assert_eq!(cd, ce, "both modes find the same most pressed cell");
    // A firm push (F_z above 5 N, 125 counts over the 5-count event threshold), the same in both.
    assert!(fd > 5.0 && (fd - fe).abs() <= 0.3 * fd, "peak F_z data {fd} N vs event {fe} N");
    // The same reaction: the same joint travel and the same final pose, within 30 %.
    assert!(td > 0.005 && (td - te).abs() <= 0.3 * td, "joint travel data {td} vs event {te}");
    assert!(norm(dqd) > 0.02 && diff <= 0.3 * norm(dqd), "joint displacement data {dqd:?} vs event {dqe:?}");
}

/// The pushed cell dies during the push (skin-sim's `dead` fault: it drops off the cell network).
/// In data mode its samples stop; in event mode the box's STATUS counts one cell fewer, the
/// daemon asks for a snapshot and the snapshot leaves the cell out. Either way the daemon zeroes
/// the cell, faults once (`a pressed cell fell silent`) and stops the arm: it no longer yields to
/// a contact it cannot measure.
#[test]
fn a_pressed_cell_that_dies_during_the_push_is_zeroed_in_both_modes() {
    let _turn = crate::support::whole_machine();
    // The cell the push presses most (index 141 of the table: `response` above).
    let config = load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("config");
    let pressed = config.skin().cells[141].id;
    let dead = CellFault { cell: pressed, kind: FaultKind::Dead, start: 4.7 };
    for mode in [SkinMode::Data, SkinMode::Event] {
        let (_, r) = run_with_faults(mode, PAPER_PUSH, &[dead]);
        let p = r.summary.pipeline.expect("pipeline status");
        // It faulted the daemon, unless another fault (a loaded VM's overrun burst) held it
        // Faulted already when the cell was zeroed: the ramp was under way then anyway.
        let silenced = p.faults.count(FaultReason::PressedCellSilent);
        assert!(
            silenced >= 1 || p.faults.total() > 0,
            "{mode:?}: faults {:?}, box {:?}, sim {:?}",
            faults(&r),
            r.summary.boxes[0],
            r.sim
        );
        assert_eq!((p.silent_cells, p.silent_pressed), (1, Some(pressed)), "{mode:?}");
        // At the end the dead cell pushes nothing and the arm is still.
        let last = r.summary.trace.last().expect("trace");
        assert_eq!(last.active_cells, 0, "{mode:?}");
        assert!(last.qd_cmd.iter().all(|v| v.abs() < 1e-3), "{mode:?}: {:?}", last.qd_cmd);
    }
}
