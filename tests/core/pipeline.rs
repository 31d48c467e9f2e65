//! The sans-IO control pipeline: supervisor states, the reaction to touch, the fault ramp, the
//! controlled stop, and a whole control-loop tick without allocation.

use skin_protocol::{CellSample, Event, Modality, Record, Status};
use skind::config::{self, Config};
use skind::pipeline::supervisor::{FaultReason, SupervisorState};
use skind::pipeline::{Pipeline, PipelineParams, RobotInput, SkinInput, TickInput};
use skind::skin::SkinMode;

const PERIOD_NS: u64 = 2_000_000;
/// A pose with the forearm well away from every limit.
const Q0: [f64; 6] = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0];

fn config() -> Config {
    config::load("config/minimal.toml").expect("minimal.toml loads")
}

/// minimal.toml with `edit` applied to its text, parsed and validated like the file.
fn config_with(edit: impl FnOnce(String) -> String) -> Config {
    let text = std::fs::read_to_string("config/minimal.toml").unwrap();
    config::parse(&edit(text), "config/minimal.toml").expect("the edited minimal.toml validates")
}

fn robot(now_ns: u64, q: [f64; 6]) -> RobotInput {
    RobotInput { stamp_ns: now_ns, q, qd: [0.0; 6], safety_normal: true, program_playing: true }
}

/// Raw counts that Alg. 1 turns into a clear touch on a cell with the default baseline.
fn pressed(cell: u16, force_per_channel: u16) -> CellSample {
    CellSample { cell, force: [force_per_channel; 3], proximity: 0, accel: [0, 0, 256], temperature: [60, 60] }
}

/// A simple arm: the real robot follows the command exactly (enough for the pipeline's logic).
struct Rig {
    p: Pipeline,
    now: u64,
    q: [f64; 6],
    qd: [f64; 6],
    /// The RTDE link's state passed to every tick.
    connected: bool,
}

impl Rig {
    fn new(cfg: &Config, mode: SkinMode, dry_run: bool) -> Self {
        Self::of(&cfg.pipeline(), mode, dry_run)
    }

    fn of(params: &PipelineParams, mode: SkinMode, dry_run: bool) -> Self {
        Self { p: Pipeline::new(params, mode, dry_run), now: 1_000_000_000, q: Q0, qd: [0.0; 6], connected: true }
    }

    fn frame(&mut self, records: &[Record]) {
        self.p.on_skin(&SkinInput::Frame { box_id: 1, arrival_ns: self.now, gaps: 0, order: self.now });
        for r in records {
            self.p.on_skin(&SkinInput::Record(*r));
        }
    }

    /// One tick with a fresh robot state; returns the command.
    fn tick(&mut self) -> [f64; 6] {
        self.tick_after(PERIOD_NS).qd_cmd
    }

    /// One tick `dt_ns` after the previous one (the real robot follows the command meanwhile).
    fn tick_after(&mut self, dt_ns: u64) -> skind::pipeline::TickOutput {
        self.now += dt_ns;
        let input = TickInput {
            now_ns: self.now,
            robot: Some(RobotInput { qd: self.qd, ..robot(self.now, self.q) }),
            rtde_connected: self.connected,
            overruns: 0,
        };
        let out = self.p.tick(&input);
        for l in 0..6 {
            self.qd[l] = out.qd_cmd[l];
            self.q[l] += out.qd_cmd[l] * PERIOD_NS as f64 * 1e-9;
        }
        out
    }

    fn state(&self) -> SupervisorState {
        self.p.status().state
    }
}

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[test]
fn becomes_active_with_skin_and_robot_and_rests_without_touch() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..50 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        let cmd = rig.tick();
        assert_eq!(norm(&cmd), 0.0, "no touch: no motion");
    }
    assert_eq!(rig.state(), SupervisorState::Active);
}

/// Two interface boxes: the daemon waits for both before Ready, and one box falling silent is a
/// fault even while the other keeps sending (the newest frame over both would hide it).
#[test]
fn every_box_must_be_heard_and_one_silent_box_faults() {
    let mut cfg = config();
    cfg = cfg
        .with_edits(|f| {
            let mut second = f.skin.boxes[0].clone();
            second.id = 2;
            second.listen = Some("127.0.0.1:0".into()); // an address of its own
            f.skin.boxes.push(second);
        })
        .expect("a valid edit");
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    let frame_of = |rig: &mut Rig, box_id: u16| {
        rig.p.on_skin(&SkinInput::Frame { box_id, arrival_ns: rig.now, gaps: 0, order: rig.now });
        rig.p.on_skin(&SkinInput::Record(Record::Data(pressed(1, 4))));
    };
    // Only box 1 talks: connecting, waiting for box 2, for as long as it takes.
    for _ in 0..500 {
        frame_of(&mut rig, 1);
        assert_eq!(norm(&rig.tick()), 0.0);
    }
    let st = rig.p.status();
    assert_eq!((st.state, st.problem), (SupervisorState::Connecting, Some(FaultReason::SkinSilence)));
    assert_eq!(st.problem_text().as_deref(), Some("skin silence (box 2, not heard yet)"));
    // Box 2 speaks: Ready, and at once Active.
    frame_of(&mut rig, 2);
    rig.tick();
    assert_eq!(rig.state(), SupervisorState::Active);
    assert_eq!(rig.p.status().problem, None);
    // Box 2 falls silent while box 1 keeps sending: skin_silence_ms later, a fault naming it.
    let silence_ticks = cfg.runtime().skin_silence_ms * 1_000_000 / PERIOD_NS;
    for _ in 0..=silence_ticks {
        frame_of(&mut rig, 1);
        rig.tick();
    }
    let st = rig.p.status();
    assert_eq!(st.state, SupervisorState::Faulted(FaultReason::SkinSilence));
    assert_eq!(st.problem_text().as_deref(), Some("skin silence (box 2)"));
}

#[test]
fn a_touch_moves_the_arm_and_is_forgotten_on_release() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..10 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        rig.tick();
    }
    let mut peak = 0.0f64;
    for _ in 0..250 {
        rig.frame(&[Record::Data(pressed(1, 150))]); // about 0.44 of full scale: F_z of ~17 N
        peak = peak.max(norm(&rig.tick()));
    }
    assert!(rig.p.status().torque.active_cells == 1);
    assert!(peak > 0.01, "the touch moves the arm: peak |qd| = {peak}");
    let moved = Q0.iter().zip(&rig.q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(moved > 1e-3, "q changed by {moved} rad");
    for _ in 0..1500 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        rig.tick();
    }
    assert!(norm(&rig.qd) < 1e-3, "the reactive behaviour comes to rest after release: |qd| = {}", norm(&rig.qd));
}

#[test]
fn event_mode_reacts_like_data_mode() {
    let cfg = config();
    let mut data = Rig::new(&cfg, SkinMode::Data, false);
    let mut event = Rig::new(&cfg, SkinMode::Event, false);
    let mut max_diff = 0.0f64;
    let mut peak = 0.0f64;
    for k in 0..600 {
        let force = if (100..400).contains(&k) { 150 } else { 4 };
        data.frame(&[Record::Data(pressed(1, force))]);
        // Event mode: a heartbeat every tick, force events only on change.
        let mut recs = vec![Record::Status(Status::default())];
        if k == 0 || k == 100 || k == 400 {
            for ch in 0..3 {
                recs.push(Record::Event(Event {
                    cell: 1,
                    modality: Modality::Force,
                    channel: ch,
                    value: force,
                    time_offset_us: 0,
                }));
            }
        }
        event.frame(&recs);
        let a = data.tick();
        let b = event.tick();
        peak = peak.max(norm(&a));
        let d = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        max_diff = max_diff.max(d);
    }
    assert!(peak > 0.01);
    // F_z,e,th and q_e,th are not zero in minimal.toml: event mode may lag a joint event behind.
    assert!(max_diff <= 0.05 * peak, "event vs data: max |dqd| {max_diff} vs peak {peak}");
}

#[test]
fn skin_silence_faults_ramps_to_zero_and_recovers() {
    let cfg = config();
    let decel = cfg.runtime().fault_deceleration;
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..150 {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        rig.tick();
    }
    let moving = rig.qd;
    assert!(norm(&moving) > 0.01);
    // The box goes quiet: after skin_silence_ms the supervisor faults.
    let silence_ticks = cfg.runtime().skin_silence_ms * 1_000_000 / PERIOD_NS;
    let mut prev = rig.qd;
    let mut faulted_at = None;
    for k in 0..(silence_ticks + 400) {
        let cmd = rig.tick();
        if faulted_at.is_none() {
            if let SupervisorState::Faulted(r) = rig.state() {
                assert_eq!(r, FaultReason::SkinSilence);
                faulted_at = Some(k);
            }
        }
        if faulted_at.is_some() {
            for l in 0..6 {
                let a = (cmd[l] - prev[l]).abs() / (PERIOD_NS as f64 * 1e-9);
                assert!(a <= decel * 1.000001 + 1e-9, "ramp decelerates at most {decel}: {a}");
            }
        }
        prev = cmd;
    }
    let k = faulted_at.expect("skin silence faults");
    assert!((silence_ticks - 2..=silence_ticks + 2).contains(&k), "fault after {k} ticks");
    assert_eq!(norm(&rig.qd), 0.0, "held at zero");
    // Frames again: automatic recovery, Active after the settle time, from a re-initialised
    // virtual robot (no jump).
    for _ in 0..400 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        let cmd = rig.tick();
        assert!(norm(&cmd) < 0.05, "no jump on recovery");
    }
    assert_eq!(rig.state(), SupervisorState::Active);
}

#[test]
fn missed_heartbeats_fault_in_event_mode() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Event, false);
    for _ in 0..20 {
        rig.frame(&[Record::Status(Status::default())]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    // Frames without heartbeats do not count as heartbeats.
    let ticks = cfg.runtime().heartbeat_timeout_ms * 1_000_000 / PERIOD_NS + 5;
    for _ in 0..ticks {
        rig.frame(&[]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Faulted(FaultReason::MissedHeartbeats));
}

#[test]
fn non_finite_robot_state_faults() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..20 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        rig.tick();
    }
    rig.now += PERIOD_NS;
    let mut bad = robot(rig.now, Q0);
    bad.q[2] = f64::NAN;
    let out = rig.p.tick(&TickInput { now_ns: rig.now, robot: Some(bad), rtde_connected: true, overruns: 0 });
    assert!(out.qd_cmd.iter().all(|v| v.is_finite()));
    assert_eq!(rig.state(), SupervisorState::Faulted(FaultReason::NonFinite));
}

#[test]
fn controlled_stop_ramps_to_zero_then_stops_the_program() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..150 {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        rig.tick();
    }
    let v0 = rig.qd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(v0 > 0.01);
    rig.p.request_stop();
    let mut ticks = 0;
    loop {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        rig.tick();
        ticks += 1;
        if rig.p.is_stopped() {
            break;
        }
        assert!(ticks < 10_000);
    }
    let t = ticks as f64 * PERIOD_NS as f64 * 1e-9;
    let bound = skind::pipeline::STOP_TIME_S + 2.0 * PERIOD_NS as f64 * 1e-9;
    assert!(t <= bound, "stopped in {t} s, bound {bound} s (SIGTERM: zero within 100 ms)");
    assert_eq!(norm(&rig.qd), 0.0);
    // The program then stops and the link goes down: the stop's doing, no fault.
    let state = rig.state();
    for playing in [true, false] {
        rig.now += PERIOD_NS;
        let r = RobotInput { program_playing: playing, ..robot(rig.now, rig.q) };
        let out = rig.p.tick(&TickInput { now_ns: rig.now, robot: Some(r), rtde_connected: true, overruns: 0 });
        assert!(out.stop_program && out.qd_cmd == [0.0; 6]);
    }
    rig.now += 200 * PERIOD_NS;
    let out = rig.p.tick(&TickInput { now_ns: rig.now, robot: None, rtde_connected: false, overruns: 0 });
    assert!(out.stop_program && out.qd_cmd == [0.0; 6]);
    assert_eq!(rig.state(), state);
    assert_eq!(rig.p.status().faults.total(), 0, "{:?}", rig.p.status().faults);
}

#[test]
fn dry_run_computes_but_commands_zero() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, true);
    for _ in 0..200 {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        assert_eq!(norm(&rig.tick()), 0.0);
    }
    let s = rig.p.status();
    assert_eq!(s.state, SupervisorState::Active);
    assert!(s.tau_skin.iter().any(|t| t.abs() > 0.1), "the skin torque is still computed");
}

#[test]
fn unknown_cells_are_counted_not_applied() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    rig.frame(&[Record::Data(pressed(999, 500))]);
    rig.tick();
    let s = rig.p.status();
    assert_eq!(s.skin.unknown_cells, 1);
    assert_eq!(s.torque.active_cells, 0);
}

#[test]
fn switching_to_event_mode_does_not_fault_on_missing_heartbeats() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..50 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    rig.p.set_mode(SkinMode::Event);
    // Heartbeats start with the box's switch; within the timeout nothing faults.
    for _ in 0..20 {
        rig.tick();
    }
    rig.frame(&[Record::Status(Status::default())]);
    for _ in 0..50 {
        rig.frame(&[Record::Status(Status::default())]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    assert_eq!(rig.p.status().mode, SkinMode::Event);
}

fn force_events(value: u16) -> Vec<Record> {
    (0..3)
        .map(|ch| Record::Event(Event { cell: 1, modality: Modality::Force, channel: ch, value, time_offset_us: 0 }))
        .collect()
}

/// Event mode: a quiet arm rests (command exactly zero, the caller may tick every rest period,
/// heartbeats keep it healthy), and a touch ends the rest with the same response, tick for tick,
/// as a pipeline that never rests.
#[test]
fn event_mode_rests_when_quiet_and_a_touch_gets_the_same_response_as_without_rest() {
    let cfg = config();
    let never = cfg.with_edits(|f| f.runtime.rest_period_ms = 0).expect("a valid edit");
    let rest_ns = cfg.runtime().rest_period_ms * 1_000_000;
    let mut resting = Rig::new(&cfg, SkinMode::Event, false);
    let mut awake = Rig::new(&never, SkinMode::Event, false);
    // Quiet: heartbeats only, 2 ms ticks until the rest begins.
    let mut rested_at = None;
    for k in 0..200 {
        for rig in [&mut resting, &mut awake] {
            rig.frame(&[Record::Status(Status::default())]);
        }
        let a = resting.tick_after(PERIOD_NS);
        let b = awake.tick_after(PERIOD_NS);
        assert!(!b.resting, "rest_period_ms = 0 never rests");
        if a.resting && rested_at.is_none() {
            rested_at = Some(k);
        }
    }
    let k = rested_at.expect("the quiet arm rests");
    let quiet_ticks = (cfg.runtime().rest_after_ms * 1_000_000 / PERIOD_NS) as usize;
    assert!((quiet_ticks..quiet_ticks + 5).contains(&k), "rested after {k} ticks");
    assert_eq!(resting.state(), SupervisorState::Active);
    // Resting: one tick per rest period for 2 s; heartbeats still arrive; nothing moves.
    for _ in 0..(2_000_000_000 / rest_ns) {
        resting.frame(&[Record::Status(Status::default())]);
        let out = resting.tick_after(rest_ns);
        assert!(out.resting);
        assert_eq!(out.qd_cmd, [0.0; 6], "resting commands exactly zero");
        for _ in 0..(rest_ns / PERIOD_NS) {
            awake.frame(&[Record::Status(Status::default())]);
            awake.tick_after(PERIOD_NS);
        }
    }
    assert_eq!(resting.state(), SupervisorState::Active, "heartbeats keep a resting loop healthy");
    assert!(resting.p.status().resting && resting.p.status().rests == 1);
    // A touch: the resting rig is woken and ticks at once, then every period, like the other.
    let mut peak = 0.0f64;
    let mut max_diff = 0.0f64;
    for k in 0..600 {
        let mut recs = vec![Record::Status(Status::default())];
        if k == 0 {
            recs.extend(force_events(150));
        }
        if k == 300 {
            recs.extend(force_events(4));
        }
        resting.frame(&recs);
        awake.frame(&recs);
        let a = resting.tick_after(PERIOD_NS);
        let b = awake.tick_after(PERIOD_NS);
        if k < 300 {
            assert!(!a.resting, "a touched arm does not rest (tick {k})");
        }
        peak = peak.max(norm(&b.qd_cmd));
        let d = a.qd_cmd.iter().zip(&b.qd_cmd).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        max_diff = max_diff.max(d);
    }
    assert!(peak > 0.01, "the touch moves the arm: peak {peak}");
    assert!(max_diff <= 1e-6 * peak, "rest changes the response by {max_diff} (peak {peak})");
}

#[test]
fn data_mode_never_rests() {
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..500 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        assert!(!rig.tick_after(PERIOD_NS).resting);
    }
    assert_eq!(rig.p.status().rests, 0);
}

/// A request that changes the behaviour (a preset) or the mode ends a rest at the next tick.
#[test]
fn a_preset_or_mode_change_ends_the_rest() {
    use skind::control::behaviour::Preset;
    let cfg = config();
    let mut rig = Rig::new(&cfg, SkinMode::Event, false);
    let settle = |rig: &mut Rig| {
        for _ in 0..200 {
            rig.frame(&[Record::Status(Status::default())]);
            rig.tick_after(PERIOD_NS);
        }
        assert!(rig.p.status().resting);
    };
    settle(&mut rig);
    rig.p.set_preset(Preset::Kinesthetic);
    rig.frame(&[Record::Status(Status::default())]);
    assert!(!rig.tick_after(PERIOD_NS).resting, "a preset change wakes the behaviour");
    settle(&mut rig);
    rig.p.set_mode(SkinMode::Data);
    rig.frame(&[Record::Data(pressed(1, 4))]);
    assert!(!rig.tick_after(PERIOD_NS).resting, "data mode does not rest");
}

/// Resting, the link reads robot states in batches a rest exchange apart, so the newest state can
/// be ~100 ms old when the rest ends (a mode switch, a touch). The ticks after the end keep the
/// rest's slack until a state from after the end arrives; without one, the state still goes stale.
#[test]
fn leaving_a_rest_keeps_the_slack_until_a_fresh_robot_state_arrives() {
    let cfg = config();
    let tick_with_state = |rig: &mut Rig, dt_ns: u64, stamp_ns: u64| {
        rig.now += dt_ns;
        rig.p.tick(&TickInput {
            now_ns: rig.now,
            robot: Some(robot(stamp_ns, rig.q)),
            rtde_connected: true,
            overruns: 0,
        })
    };
    for leave in ["mode switch", "touch"] {
        let mut rig = Rig::new(&cfg, SkinMode::Event, false);
        for _ in 0..200 {
            rig.frame(&[Record::Status(Status::default())]);
            rig.tick_after(PERIOD_NS);
        }
        assert!(rig.p.status().resting, "{leave}");
        // The newest state is the last batch's, 90 ms old.
        let batch = rig.now + 110_000_000;
        rig.frame(&[Record::Status(Status::default())]);
        assert!(tick_with_state(&mut rig, 200_000_000, batch).resting, "{leave}");
        match leave {
            "mode switch" => {
                rig.p.set_mode(SkinMode::Data);
                rig.frame(&[Record::Data(pressed(1, 4))]);
            }
            _ => rig.frame(&force_events(150)),
        }
        assert!(!tick_with_state(&mut rig, 1_000_000, batch).resting, "{leave}: the rest ends");
        // 2 ms later the link has not published a fresh state yet: no stale-state fault.
        let data = |rig: &mut Rig| rig.frame(&[Record::Data(pressed(1, 4)), Record::Status(Status::default())]);
        data(&mut rig);
        tick_with_state(&mut rig, PERIOD_NS, batch);
        assert_eq!(rig.state(), SupervisorState::Active, "{leave}: {:?}", rig.p.status().problem);
        // A fresh state, then the normal limit again: 51 ms without a new one is a fault.
        data(&mut rig);
        let fresh = rig.now + PERIOD_NS;
        tick_with_state(&mut rig, PERIOD_NS, fresh);
        assert_eq!(rig.state(), SupervisorState::Active, "{leave}");
        for _ in 0..26 {
            data(&mut rig);
            tick_with_state(&mut rig, PERIOD_NS, fresh);
        }
        assert_eq!(rig.state(), SupervisorState::Faulted(FaultReason::StaleRobotState), "{leave}: 52 ms old");
    }
    // No fresh state after the rest: the slack runs out like a resting one's.
    let mut rig = Rig::new(&cfg, SkinMode::Event, false);
    for _ in 0..200 {
        rig.frame(&[Record::Status(Status::default())]);
        rig.tick_after(PERIOD_NS);
    }
    let batch = rig.now;
    rig.p.set_mode(SkinMode::Data);
    let mut faulted_at = None;
    for k in 0..100u64 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        tick_with_state(&mut rig, PERIOD_NS, batch);
        if faulted_at.is_none() && rig.state() == SupervisorState::Faulted(FaultReason::StaleRobotState) {
            faulted_at = Some((k + 1) * PERIOD_NS / 1_000_000);
        }
    }
    let slack_ms =
        cfg.rtde().stale_after_ms + cfg.rtde().hold_exchange_period(cfg.runtime().rest_period_ms).as_millis() as u64;
    assert_eq!(faulted_at, Some(slack_ms + 2), "stale once older than stale_after + the exchange period");
}

/// The tick that ends a rest integrates one nominal period, however long the rest tick was ago:
/// woken 7 ms after the last rest tick, its command equals the first reaction of a pipeline that
/// ticked every period.
#[test]
fn the_tick_that_ends_a_rest_integrates_one_nominal_period() {
    let cfg = config();
    let never = cfg.with_edits(|f| f.runtime.rest_period_ms = 0).expect("a valid edit");
    let mut resting = Rig::new(&cfg, SkinMode::Event, false);
    let mut awake = Rig::new(&never, SkinMode::Event, false);
    for _ in 0..200 {
        for rig in [&mut resting, &mut awake] {
            rig.frame(&[Record::Status(Status::default())]);
            rig.tick_after(PERIOD_NS);
        }
    }
    assert!(resting.p.status().resting);
    let mut touch = vec![Record::Status(Status::default())];
    touch.extend(force_events(150));
    resting.frame(&touch);
    let woken = resting.tick_after(7 * PERIOD_NS / 2);
    awake.frame(&touch);
    let first = awake.tick_after(PERIOD_NS);
    assert!(!woken.resting);
    assert!(norm(&first.qd_cmd) > 0.0, "the first touched tick already commands");
    let d = woken.qd_cmd.iter().zip(&first.qd_cmd).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    assert!(d <= 1e-9 * norm(&first.qd_cmd), "woken {:?} vs awake {:?}", woken.qd_cmd, first.qd_cmd);
}

/// A `fault_deceleration` above speedj's 40 rad/s^2 (the validation rejects it, a config built in
/// code need not be validated): the controlled stop used to call `clamp(fault_deceleration, 40)`
/// with min > max and panic on the control thread, even at rest. It must ramp to zero at no more
/// than 40 rad/s^2 and stop the program.
#[test]
fn controlled_stop_with_a_large_fault_deceleration_does_not_panic() {
    let mut params = config().pipeline();
    params.fault_deceleration = 50.0;
    let mut rig = Rig::of(&params, SkinMode::Data, false);
    for _ in 0..150 {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    assert!(norm(&rig.qd) > 0.01, "the arm moves when the stop comes");
    let stop = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| rig.p.request_stop()));
    assert!(stop.is_ok(), "request_stop panicked");
    let mut prev = rig.qd;
    for _ in 0..100 {
        rig.frame(&[Record::Data(pressed(1, 150))]);
        let cmd = rig.tick();
        for j in 0..6 {
            let a = (cmd[j] - prev[j]).abs() / (PERIOD_NS as f64 * 1e-9);
            assert!(a <= skind::pipeline::MAX_STOP_DECELERATION * (1.0 + 1e-9), "joint {j} brakes at {a} rad/s^2");
        }
        prev = cmd;
        if rig.p.is_stopped() {
            break;
        }
    }
    assert!(rig.p.is_stopped(), "the stop ended in a hold");
    assert_eq!(rig.qd, [0.0; 6]);
}

/// Event mode, F_z,e,th = 0.5 N (every other value minimal.toml's): a hand hovers over cell 1
/// (proximity: F_z = alpha_p F_p = 1.2 N), backs off (0.3 N, a change of 0.9 N: applied), then
/// leaves (a change of 0.3 N < F_z,e,th, which Alg. 5 l. 13 alone would drop). The release turns
/// the cell off and is applied; and a keyframe, the recovery for lost events, restores the true
/// state of a cell whatever F_z,e,th is.
#[test]
fn a_keyframe_clears_a_cell_whose_release_fell_under_the_event_threshold() {
    use skin_protocol::KeyframeEntry;
    let cfg = config_with(|t| t.replace("f_z_e_th = 0.05", "f_z_e_th = 0.5 "));
    let cell = &cfg.skin().cells[0];
    let raw = |fz: f64| (((fz / cfg.gains().alpha_p) / cell.scale[3] + cell.baseline[3]) * 65536.0).round() as u16;
    let prox = |v: u16| {
        Record::Event(Event { cell: cell.id, modality: Modality::Proximity, channel: 0, value: v, time_offset_us: 0 })
    };
    let keyframe = |proximity: u16| {
        Record::Keyframe(KeyframeEntry {
            sample: CellSample { cell: cell.id, proximity, ..Default::default() },
            ..Default::default()
        })
    };
    let mut rig = Rig::new(&cfg, SkinMode::Event, false);
    for _ in 0..20 {
        rig.frame(&[Record::Status(Status::default())]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    let fz = |rig: &Rig| rig.p.skin().fz_all()[0];
    for (v, want) in [(raw(1.2), 1.2), (raw(0.3), 0.3)] {
        rig.frame(&[Record::Status(Status::default()), prox(v)]);
        rig.tick();
        assert!((fz(&rig) - want).abs() < 1e-3, "F_z = {} N, expected {want} N", fz(&rig));
    }
    // A keyframe with the same touch changes nothing; one a little off (0.1 N < F_z,e,th) sets
    // the stored F_z to the box's value: it is the cell's state, not a change.
    rig.frame(&[Record::Status(Status::default()), keyframe(raw(0.4))]);
    rig.tick();
    assert!((fz(&rig) - 0.4).abs() < 1e-3, "the keyframe's F_z, got {} N", fz(&rig));
    // The release event: lost or not, the keyframes that follow end the touch.
    let release_lost = [true, false];
    for lost in release_lost {
        rig.frame(&[Record::Status(Status::default()), keyframe(raw(0.4))]);
        rig.tick();
        if !lost {
            rig.frame(&[Record::Status(Status::default()), prox(0)]);
            rig.tick();
            assert_eq!(rig.p.status().torque.active_cells, 0, "the release event itself is applied");
        }
        for _ in 0..200 {
            rig.frame(&[Record::Status(Status::default()), keyframe(0)]);
            rig.tick();
        }
        let st = rig.p.status();
        assert_eq!(
            (st.torque.active_cells, st.tau_skin),
            (0, [0.0; 6]),
            "released (event lost: {lost}) and keyframed, still active; the arm moves at {:?} rad/s",
            rig.qd
        );
        assert!(norm(&rig.qd) < 1e-3, "the arm comes to rest, {:?} rad/s", rig.qd);
    }
}

/// minimal.toml with soft joint limits 0.05 rad either side of [`Q0`] and `fault_deceleration`.
fn soft_limits_config(fault_deceleration: f64) -> Config {
    let lo: Vec<String> = Q0.iter().map(|q| format!("{:.6}", q - 0.05)).collect();
    let hi: Vec<String> = Q0.iter().map(|q| format!("{:.6}", q + 0.05)).collect();
    let table = format!("\n[control.limits]\nq_min = [{}]\nq_max = [{}]\n", lo.join(", "), hi.join(", "));
    config_with(|t| {
        t.replace("period_us = 2000", &format!("period_us = 2000\nfault_deceleration = {fault_deceleration:?}"))
            + &table
    })
}

/// How a fault comes in [`run_to_limit`].
#[derive(Clone, Copy, PartialEq, Debug)]
enum Fault {
    None,
    /// The RTDE link drops (the robot's q still comes in).
    LinkDown,
    /// Every robot state from then on is rejected (non-finite q): the ramp's limit stage goes on
    /// from the last good q advanced by the commands sent since.
    BadState,
    /// The arm follows at half the command (a speed slider at 50 %) and the first 40 states of
    /// the fault are rejected: the dead-reckoned q runs ahead of the arm, and the first good state
    /// after them loosens the limit stage's cap.
    SlowArmBadStates,
}

/// How far the arm got past a soft limit, the hardest per-tick braking of the command in the
/// fault (rad/s^2), and the most any joint's |command| rose from one fault tick to the next
/// (rad/s), when cell 1 pushes it towards its limits for `press_ticks` and then `fault` comes.
fn run_to_limit(cfg: &Config, press_ticks: usize, fault: Fault) -> (f64, f64, f64) {
    let (q_min, q_max) = cfg.file().control.limits.soft_position_limits([(-7.0, 7.0); 6]);
    let mut rig = Rig::new(cfg, SkinMode::Data, false);
    for _ in 0..10 {
        rig.frame(&[Record::Data(pressed(1, 4))]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    let (mut past, mut braking, mut rise) = (0.0f64, 0.0f64, 0.0f64);
    let slow = fault == Fault::SlowArmBadStates;
    for k in 0..press_ticks + 300 {
        let faulted = fault != Fault::None && k >= press_ticks;
        let rejected = faulted && (fault == Fault::BadState || (slow && k < press_ticks + 40));
        rig.connected = !(faulted && fault == Fault::LinkDown);
        let before = rig.qd;
        rig.frame(&[Record::Data(pressed(1, 400))]);
        let cmd = if rejected || (slow && faulted) {
            rig.now += PERIOD_NS;
            let q = if rejected { [f64::NAN; 6] } else { rig.q };
            let r = RobotInput { q, ..robot(rig.now, rig.q) };
            let cmd =
                rig.p.tick(&TickInput { now_ns: rig.now, robot: Some(r), rtde_connected: true, overruns: 0 }).qd_cmd;
            rig.qd = cmd;
            let follows = if slow { 0.5 } else { 1.0 };
            for (q, v) in rig.q.iter_mut().zip(&cmd) {
                *q += follows * v * PERIOD_NS as f64 * 1e-9;
            }
            cmd
        } else {
            rig.tick()
        };
        if faulted {
            if slow && !rejected && rig.state() == SupervisorState::Active {
                break; // the states are good again and the supervisor recovered: the fault is over
            }
            assert_ne!(rig.state(), SupervisorState::Active, "{fault:?}");
            for j in 0..6 {
                if cmd[j].abs() < before[j].abs() {
                    braking = braking.max((cmd[j] - before[j]).abs() / (PERIOD_NS as f64 * 1e-9));
                }
                rise = rise.max(cmd[j].abs() - before[j].abs());
            }
        }
        past = (0..6).fold(past, |m, j| m.max(rig.q[j] - q_max[j]).max(q_min[j] - rig.q[j]));
    }
    (past, braking, rise)
}

/// While active, the conditioning lets a joint approach a soft limit on the braking curve of
/// accel_max, counting on braking at accel_max. A fault's ramp brakes at `fault_deceleration`:
/// below accel_max (3 < 4 rad/s^2 by default; 1 here too) it used to carry the arm past the limit
/// (2.5 mrad with the defaults, 57 mrad at 1 rad/s^2). The ramp's output goes through the same
/// position-limit stage, also when the robot states stop being usable (then at the last good q
/// advanced by the commands): no excursion past a soft limit at any deceleration, braking harder than
/// the ramp only as the limit needs and never harder than accel_max (the stage follows the same
/// braking curve; 4 rad/s^2 here, where a sqrt(2 a d) cap brakes at up to twice it). A ramp
/// the stage slowed goes on from the slowed value: the command never rises in the fault, also
/// when a good state after dead reckoning loosens the cap.
#[test]
fn a_fault_ramp_keeps_the_arm_inside_the_soft_position_limits() {
    for decel in [1.0, 3.0, 4.0, 6.0] {
        let cfg = soft_limits_config(decel);
        let a_max = cfg.file().control.limits.accel_max.iter().fold(0.0f64, |m, a| m.max(*a));
        let (no_fault, _, _) = run_to_limit(&cfg, 600, Fault::None);
        assert!(no_fault <= 1e-9, "without a fault the conditioning keeps the limits: {no_fault} rad");
        for fault in [Fault::LinkDown, Fault::BadState, Fault::SlowArmBadStates] {
            let mut worst = (0.0f64, 0);
            let mut hardest = 0.0f64;
            for press in (5..300).step_by(7) {
                let (past, braking, rise) = run_to_limit(&cfg, press, fault);
                assert!(rise <= 1e-12, "fault_deceleration {decel}, {fault:?}: the command rose by {rise} rad/s");
                if past > worst.0 {
                    worst = (past, press);
                }
                hardest = hardest.max(braking);
            }
            assert!(
                worst.0 <= 1e-9,
                "fault_deceleration {decel}, {fault:?}: a fault after {} ticks of pressing carries the arm {:.5} rad \
                 past a soft limit",
                worst.1,
                worst.0
            );
            let bound = a_max.max(decel);
            assert!(hardest >= decel * (1.0 - 1e-9), "fault_deceleration {decel}, {fault:?}: braking {hardest}");
            assert!(hardest <= bound * (1.0 + 1e-9), "fault_deceleration {decel}, {fault:?}: braking at {hardest}");
        }
    }
}

/// Preset and mode switches, rests and a fault and recovery while touched never step the command
/// faster than accel_max, nor past qd_max.
#[test]
fn switches_and_recovery_keep_the_rate_and_velocity_limits() {
    use skind::control::behaviour::Preset;
    let cfg = config();
    let a_max = cfg.file().control.limits.accel_max;
    let v_max = cfg.file().control.limits.qd_max;
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    let mut prev = [0.0; 6];
    let (mut worst_a, mut worst_v) = (0.0f64, 0.0f64);
    let mut recovered = false;
    for k in 0..6000usize {
        if k % 400 == 100 {
            rig.p.set_preset(Preset::ALL[(k / 400) % 4]);
        }
        if k % 1000 == 500 {
            let m = if rig.p.status().mode == SkinMode::Data { SkinMode::Event } else { SkinMode::Data };
            rig.p.set_mode(m);
        }
        rig.connected = !(3000..3010).contains(&k);
        let f = if (k / 700) % 2 == 0 { 300 } else { 4 };
        rig.frame(&[Record::Status(Status::default()), Record::Data(pressed(1 + (k / 1500) as u16 % 4, f))]);
        let cmd = rig.tick();
        recovered |= k > 3010 && rig.state() == SupervisorState::Active;
        for j in 0..6 {
            worst_a = worst_a.max((cmd[j] - prev[j]).abs() / (PERIOD_NS as f64 * 1e-9) / a_max[j]);
            worst_v = worst_v.max(cmd[j].abs() / v_max[j]);
        }
        prev = cmd;
    }
    assert_eq!(rig.p.status().faults.count(FaultReason::RtdeLost), 1);
    assert!(recovered, "the fault recovered");
    assert!(worst_a <= 1.0 + 1e-9, "|dv/dt| reached {worst_a} accel_max");
    assert!(worst_v <= 1.0 + 1e-12, "|v| reached {worst_v} qd_max");
    assert!(worst_v > 0.1, "the test moved the arm: |v| <= {worst_v} qd_max");
}

/// The robot state stream stalls while the arm moves (ur-sim's `set_stall`, a switch that drops
/// the controller's packets): the supervisor faults and ramps, but no command reaches the robot
/// meanwhile (the link sends one per state), and the robot program brings the arm (nearly) to rest
/// on its own (the reconnect's neutral hold, or its run watchdog). When states come again, the
/// ramp goes on from what the arm does where that is slower: the command never asks the arm to
/// speed up again in the fault. The fault matrix's 200 ms stall (docs/BENCHMARKS.md) is the case:
/// the ramp's 0.43 rad/s would go to an arm the hold has slowed to 0.10 rad/s.
#[test]
fn after_a_stalled_state_stream_the_ramp_never_commands_more_than_the_arm_does() {
    // A slow ramp (1 rad/s^2), so that it is still under way when the stall ends.
    let cfg = config_with(|t| t.replace("period_us = 2000", "period_us = 2000\nfault_deceleration = 1.0"));
    let mut rig = Rig::new(&cfg, SkinMode::Data, false);
    for _ in 0..150 {
        rig.frame(&[Record::Data(pressed(1, 400))]);
        rig.tick();
    }
    assert_eq!(rig.state(), SupervisorState::Active);
    let moving = rig.qd;
    let peak = moving.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(peak > 0.05, "the touch moves the arm: {moving:?}");
    // The stall: the last state again and again, for stale_after_ms plus half the ramp.
    let last = RobotInput { qd: rig.qd, ..robot(rig.now, rig.q) };
    let stall_ns = cfg.rtde().stale_after_ms * 1_000_000 + (0.5 * peak / 1.0 * 1e9) as u64;
    let mut ramp = [0.0; 6];
    for _ in 0..stall_ns / PERIOD_NS {
        rig.frame(&[Record::Data(pressed(1, 400))]);
        rig.now += PERIOD_NS;
        ramp = rig.p.tick(&TickInput { now_ns: rig.now, robot: Some(last), rtde_connected: true, overruns: 0 }).qd_cmd;
    }
    assert_eq!(rig.state(), SupervisorState::Faulted(FaultReason::StaleRobotState));
    assert!(norm(&ramp) > 0.3 * norm(&moving), "the ramp is still under way: {ramp:?}");
    // The program held the arm meanwhile: it moves at a tenth of its speed when states return.
    rig.qd = moving.map(|v| 0.1 * v);
    let mut prev = rig.qd;
    for k in 0..100 {
        rig.frame(&[Record::Data(pressed(1, 400))]);
        let cmd = rig.tick();
        for j in 0..6 {
            assert!(
                cmd[j].abs() <= prev[j].abs() + 1e-12,
                "tick {k} after the stall, joint {j}: the arm moves at {} rad/s, the ramp commands {} rad/s",
                prev[j],
                cmd[j]
            );
        }
        prev = cmd;
    }
    assert_eq!(norm(&rig.qd), 0.0, "the ramp ended");
}
